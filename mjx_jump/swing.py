"""Swing controller: Raibert-heuristic landing points and a smooth flight trajectory for each foot."""
from __future__ import annotations

import jax.numpy as jnp

from mjx_jump import kinematics
from mjx_jump.config import SwingConfig
from mjx_jump.robot import FOOT_RADIUS, GRAVITY, rpy_to_rot


def raibert_landing(cfg: SwingConfig, vel_yaw, vel_des_yaw, R_rp=None):
    """Landing points in the trunk yaw frame (4, 3): hip + v T + k (v - v_des) (Raibert).

    Raibert's neutral point is v t_stance / 2; a pronk's 0.5 s stance is mostly crouch and push, and placing the
    feet 0.25 m ahead at 1 m/s folds the calves flat on landing, so T = `raibert_time` (default 0.08 s, the
    touch-down impact) replaces t_stance / 2.

    vel_yaw: base velocity in the yaw frame; vel_des_yaw: the velocity the jump asked for (the foot is placed
    further ahead when the body flies faster than planned, which brakes it in the next stance).
    R_rp: trunk roll/pitch relative to the frame the landing points are expressed in (3, 3). Each foot is placed `landing_height` below its
    own hip as the hip is now (not below the trunk origin), so a pitched body still lands on straight legs.
    """
    offset = vel_yaw[0:2] * cfg.raibert_time + cfg.raibert_gain * (vel_yaw[0:2] - vel_des_yaw[0:2])
    hips = kinematics.hip_points()
    if R_rp is not None:
        hips = hips @ R_rp.T
    feet = hips.at[:, 2].add(-cfg.landing_height + FOOT_RADIUS)
    return feet.at[:, 0:2].add(offset[None, :])


def raibert_velocity(cfg: SwingConfig, base_vel, Rz, R_s):
    """The base velocity (3,) the Raibert offset reads, in the swing frame (R_s relative to the yaw frame Rz): the
    whole velocity, or with cfg.raibert_horizontal its horizontal part (the yaw frame's vertical component zeroed)."""
    if not cfg.raibert_horizontal:  # static config
        return R_s.T @ Rz.T @ base_vel
    return R_s.T @ (Rz.T @ base_vel).at[2].set(0.0)


def swing_frame(cfg: SwingConfig, roll, pitch):
    """Orientation of the swing frame relative to the yaw frame (3, 3): the yaw frame tilted by the part of the
    trunk's roll/pitch that the swing legs do NOT compensate, (1 - attitude_compensation) * (roll, pitch).

    Why not always compensate fully: the legs are ~60 % of the Go1's mass. Feet held fixed in the yaw frame while
    the trunk rotates in flight leave the whole lift-off angular momentum of trunk + legs to the light trunk,
    which then spins several times faster than at lift-off (measured: a 0.5 rad/s lift-off roll rate grows to
    ~1.7 rad/s in flight on the 0.2 m sideways jumps). Legs that move with the trunk keep the rate at its
    lift-off value, at the price of feet that land slightly off the vertical below the hips.
    """
    k = 1.0 - cfg.attitude_compensation
    return rpy_to_rot(jnp.stack([k * roll, k * pitch, jnp.zeros_like(roll)]))


def predicted_flight(cfg: SwingConfig, height, vz, t_swing: float):
    """The flight time (s) predicted at lift-off: the ballistic time for the trunk, at `height` (above the floor)
    rising at `vz`, to come back down to `landing_height` (the trunk height at which straight legs touch down),
    clipped to [min_flight, t_swing]. A trunk already below that height and falling gives min_flight.

    Why the prediction and not the schedule: the scheduled flight t_swing is what the acceleration controller
    plans for, but the push rarely reaches the planned vertical speed, so the real flight is shorter; a swing
    timed to t_swing is then still on its way, feet retracted, at the real touch-down."""
    drop = height - cfg.landing_height
    disc = jnp.maximum(vz * vz + 2.0 * GRAVITY * drop, 0.0)
    return jnp.clip((vz + jnp.sqrt(disc)) / GRAVITY, cfg.min_flight, t_swing)


def _min_jerk(s):
    """Minimum-jerk blend 10s^3 - 15s^4 + 6s^5 and its derivative, s in [0, 1]."""
    s = jnp.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) ** 2


def swing_trajectory(cfg: SwingConfig, liftoff_feet, landing_feet, phase_time, t_swing):
    """Foot positions and velocities (trunk yaw frame, (4, 3) each) during flight.

    Minimum-jerk interpolation from the lift-off positions to the landing points over `reach_fraction` of the
    flight (then held, legs ready for touch-down), with a sin-shaped extra retraction of `clearance` at
    mid-flight so the feet clear the ground while the legs swing. t_swing: the flight the swing is timed to, the
    scheduled one (a float) or, with cfg.flight_timing, `predicted_flight` (a traced scalar).
    """
    T = cfg.reach_fraction * t_swing
    s, ds = _min_jerk(phase_time / T)
    pos = liftoff_feet + (landing_feet - liftoff_feet) * s
    vel = (landing_feet - liftoff_feet) * ds / T
    tau = jnp.clip(phase_time / t_swing, 0.0, 1.0)
    lift = cfg.clearance * jnp.sin(jnp.pi * tau)
    dlift = cfg.clearance * jnp.pi / t_swing * jnp.cos(jnp.pi * tau) * (phase_time < t_swing)
    pos = pos.at[:, 2].add(lift)
    vel = vel.at[:, 2].add(dlift)
    return pos, vel
