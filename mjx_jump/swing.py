"""Swing controller: Raibert-heuristic landing points, a smooth flight trajectory for each foot, and the trunk's
flight attitude through the legs."""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from mjx_jump import centroidal, kinematics
from mjx_jump.config import SwingConfig
from mjx_jump.robot import FOOT_RADIUS, GRAVITY, quat_to_rot, rot_log, rpy_to_rot, skew


def raibert_landing(cfg: SwingConfig, vel_yaw, vel_des_yaw, R_rp=None):
    """Landing points in the trunk yaw frame (4, 3): hip + v T + k (v - v_des) (Raibert).

    Raibert's neutral point is v t_stance / 2; a pronk's 0.5 s stance is mostly crouch and push, and placing the
    feet 0.25 m ahead at 1 m/s folds the calves flat on landing, so T = `raibert_time` (default 0.08 s, the
    touch-down impact) replaces t_stance / 2.

    vel_yaw: base velocity in the yaw frame; vel_des_yaw: the velocity the jump asked for (the foot is placed
    further ahead when the body flies faster than planned, which brakes it in the next stance).
    R_rp: trunk roll/pitch relative to the frame the landing points are expressed in (3, 3). Each foot is placed `landing_height` below its
    own hip as the hip is now (not below the trunk origin), so a pitched body still lands on straight legs.
    With cfg.inward_max < 1 each foot's sideways offset is clipped toward the midline (`inward_clip`).
    """
    offset = vel_yaw[0:2] * cfg.raibert_time + cfg.raibert_gain * (vel_yaw[0:2] - vel_des_yaw[0:2])
    if cfg.raibert_lateral_scale != 1.0:  # static config: the sideways sweep's extent (SwingConfig)
        offset = offset.at[1].multiply(cfg.raibert_lateral_scale)
    if any(c > 0.0 for c in cfg.capture_gain):  # static config (off: Raibert's offset alone)
        offset = capture_offset(cfg, offset, vel_yaw)
    hips = kinematics.hip_points()
    per_leg = jnp.broadcast_to(offset, (4, 2))
    if cfg.inward_max < 1.0:  # static config (1: off, every foot takes the same offset)
        per_leg = per_leg.at[:, 1].set(inward_clip(cfg.inward_max, offset[1], hips[:, 1]))
    if R_rp is not None:
        hips = hips @ R_rp.T
    feet = hips.at[:, 2].add(-cfg.landing_height + FOOT_RADIUS)
    return feet.at[:, 0:2].add(per_leg)


def inward_clip(inward_max: float, offset_y, hip_y):
    """Each foot's sideways landing offset (4,) from the shared one: a foot moved toward the body's midline, past
    its own hip, by at most inward_max (m); outward offsets are kept. hip_y: the hips' sideways positions (4,).

    Why: a sideways landing's offset moves the far side's feet under the trunk. That side lands last and high, on a
    steeply inclined leg, and its calf follows the foot onto the floor (a body contact) when the trunk comes down
    over it."""
    side = jnp.sign(hip_y)
    return side * jnp.maximum(side * offset_y, -inward_max)


def capture_offset(cfg: SwingConfig, raibert_offset, vel_yaw):
    """The landing offset (2,) with, on each swing-frame axis k whose cfg.capture_gain[k] = c > 0, the blend
    (1 - c) x Raibert's offset + c x the capture point's v_k / omega (omega = sqrt(g / landing_height), the linear
    inverted pendulum of a trunk landing at that height), clipped to +-cfg.capture_max; axes with c = 0 keep
    Raibert's offset exactly.

    Why: a foot placed at the capture point lets the stance stop the landing velocity without the trunk tipping
    over its feet; Raibert's short neutral offset leaves a fast sideways landing with its capture point beyond the
    support, where the stance's brake can only roll the trunk toward the jump's side."""
    c = jnp.asarray(cfg.capture_gain)
    capture = vel_yaw[0:2] * jnp.sqrt(cfg.landing_height / GRAVITY)
    blended = jnp.clip((1.0 - c) * raibert_offset + c * capture, -cfg.capture_max, cfg.capture_max)
    on = jnp.asarray([g > 0.0 for g in cfg.capture_gain])
    return jnp.where(on, blended, raibert_offset)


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


@struct.dataclass
class FlightAttitude:
    """The swing feet's targets under the flight attitude task (`flight_attitude`), trunk frame."""

    foot_pos: jax.Array  # (4, 3)
    foot_vel: jax.Array  # (4, 3)
    rotation: jax.Array  # (3,) the legs' counter-rotation after this step (rotation vector, trunk frame)
    # (3,) the trunk-frame angular velocity the targets' joint rates leave the trunk with the whole robot's angular
    # momentum unchanged (what a flight without contacts gives it, joints tracking their rates)
    trunk_rate: jax.Array


def _rotation(v):
    """Rotation matrix of a rotation vector (3,) (Rodrigues; series near zero)."""
    a2 = jnp.dot(v, v)
    small = a2 < 1e-8
    a = jnp.sqrt(jnp.where(small, 1.0, a2))
    s = jnp.where(small, 1.0 - a2 / 6.0, jnp.sin(a) / a)
    c = jnp.where(small, 0.5 - a2 / 24.0, (1.0 - jnp.cos(a)) / (a * a))
    K = skew(v)
    return jnp.eye(3) + s * K + c * (K @ K)


def _solve3(cols, r):
    """x with cols[0] x0 + cols[1] x1 + cols[2] x2 = r (3 columns of 3): closed form (Cramer), no pivot loop."""
    a, b, c = cols
    det = jnp.dot(a, jnp.cross(b, c))
    return jnp.stack([jnp.dot(r, jnp.cross(b, c)), jnp.dot(r, jnp.cross(c, a)), jnp.dot(r, jnp.cross(a, b))]) / det


def flight_attitude(cfg: SwingConfig, mass_matrix, base_quat, gyro, q, qd, rpy_des, foot_pos, foot_vel, rotation,
                    dt: float, active, damping: float = 1e-6) -> FlightAttitude:
    """The swing feet's targets (trunk frame, (4, 3) each) turned about the robot's centre of mass by the legs'
    counter-rotation, so that on each trunk axis with cfg.flight_attitude_share s > 0 (roll, pitch, yaw) the trunk
    turns at (1 - s) x the rate the swing alone would leave it plus s x cfg.flight_attitude_kp x its attitude error
    toward rpy_des, while the feet keep their trajectory's shape.

    In flight nothing but gravity acts, so the whole robot's angular momentum about its centre of mass, L = C_w w +
    C_j qd (`centroidal.momentum_matrix`), is conserved: whatever the legs' joint rates do not carry, the trunk's
    rate does. Each step, with the feet at foot_pos / foot_vel turned by the current counter-rotation, three
    unknowns make the joint rates of the turned targets (their leg-Jacobian solve) and the trunk's rate carry
    today's L: per axis, the counter-rotation's rate where the trunk's is commanded, else the trunk's rate. The
    counter-rotation (rotation, a rotation vector, trunk frame; 0 on free axes) is integrated over dt where `active`
    and held elsewhere, each axis within +-cfg.flight_attitude_max. The joint position targets (the WBC's IK of
    foot_pos) then carry it, so the motors' joint stiffness does not resist it.

    mass_matrix, base_quat, gyro, q, qd: the controller's view (RobotView); damping: the leg solves' (WBCConfig).
    """
    R = quat_to_rot(base_quat)
    C = centroidal.momentum_matrix(mass_matrix, base_quat)
    C_w, C_j = C[:, 3:6], C[:, 6:]
    pivot = R.T @ centroidal.com_offset(mass_matrix, R)  # trunk frame
    R_c = _rotation(rotation)
    pos = foot_pos + (foot_pos - pivot) @ (R_c - jnp.eye(3)).T  # (no counter-rotation: foot_pos to the bit)
    arm = pos - pivot
    J = kinematics.leg_jacobians(q)
    rates = lambda v: kinematics.solve_legs(J, v, damping).reshape(12)
    vel0 = foot_vel @ R_c.T
    # the joint rates of a unit counter-rotation rate about each trunk axis carry C_j @ per_axis of momentum
    per_axis = jnp.stack([rates(jnp.cross(e[None, :], arm)) for e in jnp.eye(3)], axis=1)  # (12, 3)
    B = C_j @ per_axis
    w_des = cfg.flight_attitude_kp * (R.T @ rot_log(rpy_to_rot(rpy_des) @ R.T))
    L = C_w @ gyro + C_j @ qd
    rhs = L - C_j @ rates(vel0)
    w_free = _solve3((C_w[:, 0], C_w[:, 1], C_w[:, 2]), rhs)  # the trunk's rate without a counter-rotation
    share = cfg.flight_attitude_share
    w_target = (1.0 - jnp.asarray(share)) * w_free + jnp.asarray(share) * w_des
    # per trunk axis the unknown is the counter-rotation's rate (a commanded axis: the trunk at w_target) or the
    # trunk's rate (a free axis, share 0: no counter-rotation)
    held = [k for k in range(3) if share[k] > 0.0]  # static config
    cols = tuple(B[:, k] if k in held else C_w[:, k] for k in range(3))
    u = _solve3(cols, rhs - sum(C_w[:, k] * w_target[k] for k in held))
    u = u * jnp.array([1.0 if k in held else 0.0 for k in range(3)])
    lim = cfg.flight_attitude_max
    new = jnp.clip(rotation + dt * u, -lim, lim)
    new = jnp.where(active, new, rotation)
    vel = vel0 + jnp.cross(((new - rotation) / dt)[None, :], arm)
    trunk_rate = _solve3((C_w[:, 0], C_w[:, 1], C_w[:, 2]), L - C_j @ rates(vel))
    return FlightAttitude(foot_pos=pos, foot_vel=vel, rotation=new, trunk_rate=trunk_rate)
