"""The physical limit of this Go1 model, independent of our controller: the longest forward jump, the longest
sideways jump and the largest yaw per jump that an open-loop push can make under the model's torque, speed and
friction limits.

    python experiments/physical_limit.py [--size tiny|cpu|gpu]
        [--objective forward|displacement|yaw|lateral|lateral_displacement]
        [--iterations N] [--samples N] [--restarts R] [--degree D] [--seed S] [--time-limit SECONDS]
        [--out experiments/results/physical_limit_forward.json] [--plot PATH] [--no-crosscheck]

The plant is the env's: the MJX model of `StackConfig().sim` (same timestep, solver, contact pairs and friction),
stepped with mjx_jump.physics.sense/advance, the joint torques from `robot.motor_torque` with the env's motor
gains, torque limits and torque-speed fade. There is no estimator, acceleration controller or whole-body
controller: the motors track open-loop joint targets.

The push (`PushConfig`, parameters in [-1, 1] mapped to physical ranges): from the stand pose, each leg pair
(front, rear) follows a Bezier curve of joint-target offsets over its own push duration (the target's time
derivative is the motors' velocity target), then switches to a fixed landing posture (per pair hip and knee
angles) that it holds through flight, touch-down and after. Forward and displacement objectives use left-right
mirror-symmetric curves (hip, knee per pair); the yaw objective adds an antisymmetric hip twist (left legs
against right) and a common abduction shift per pair (front feet against rear feet sideways). The sideways
objectives need the left and right legs to push differently, so their curves are grouped by side instead of by
pair: each side (right legs, left legs) has its own push duration, abduction, hip and knee curves and landing
posture (abduction, hip, knee), the abduction counted outward (away from the body) so that swapping the two sides'
parameters gives the mirror-image push.

The search is CEM with `restarts` independent populations, every sample of an iteration simulated in one jitted,
vmapped call. A rollout is feasible when the trunk leaves the ground with all four feet (a flight of at least
`min_flight`), lands on its feet, has come to rest `settle` s after touch-down (horizontal trunk speed below
`rest_speed`, yaw rate below `rest_yaw_rate`), and over the whole rollout never has a non-foot body touching the
ground, a trunk below the env's `min_height` or tilted past its `min_upright`. (Without the rest test, pushes that
land at speed and slide or run on before tumbling pass a short upright window.) Objectives: forward, the trunk's
forward travel from lift-off to touch-down (flight distance); displacement, its forward travel from the start to
the end of the settle window or to the end of the rollout, whichever is less; yaw, likewise the (unwrapped)
heading change; lateral and lateral_displacement, the same as forward and displacement along the start
heading's left (+y) axis.

For the best feasible push: lift-off velocity of the trunk and of the centre of mass (and its sideways part), yaw
rate, flight time, flight distance (forward and sideways), apex, displacement, yaw change, the roll at touch-down
and the largest roll, whether it stayed upright, peak joint torques and speeds against
the limits, and friction use (tangential over normal force against the floor's coefficient); the ballistic
flight implied by the centre of mass's lift-off velocity and the range at that speed at the best angle. The same
push is replayed in the `accurate_physics` preset (more solver iterations) to show it does not live on solver
artefacts. The JSON is rewritten after every iteration, so a run cut short keeps its best.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402
from mjx_jump import physics, robot  # noqa: E402
from mjx_jump.config import ConfigError, EnvConfig, StackConfig, stack_preset  # noqa: E402
from mjx_jump.evaluate import _git_revision  # noqa: E402
from mjx_jump.robot import GRAVITY, SPEED_LIMIT, TORQUE_LIMIT  # noqa: E402
from mjx_jump.stack import Stack, full_precision  # noqa: E402

SCRIPT = "physical_limit.py"
OBJECTIVES = ("forward", "displacement", "yaw", "lateral", "lateral_displacement")
PAIR_OF_LEG = np.array([0, 0, 1, 1])  # FR, FL front; RR, RL rear
SIDE_OF_LEG = np.array([-1.0, 1.0, -1.0, 1.0])  # right legs -1, left legs +1
SIDE_GROUP_OF_LEG = np.array([0, 1, 0, 1])  # right legs, left legs
# Push curves: (name, joint of the leg (0 abduction, 1 hip, 2 knee), left-right pattern). "mirror": the same offset
# on both sides (a sagittal push); "twist": opposite offsets on the left and right legs (fore-aft forces that turn
# the trunk); "shift": the same abduction angle on both sides, which moves both feet the same way sideways;
# "outward": an abduction angle counted away from the body (positive moves a left foot to +y, a right foot to -y).
SAGITTAL_CURVES = (("hip", 1, "mirror"), ("knee", 2, "mirror"))
YAW_CURVES = SAGITTAL_CURVES + (("hip_twist", 1, "twist"), ("abduction_shift", 0, "shift"))
# Grouped by side (right legs, left legs) rather than by pair: each side's legs share these curves.
LATERAL_CURVES = (("abduction", 0, "outward"), ("hip", 1, "mirror"), ("knee", 2, "mirror"))
SIDE_WEIGHTED = ("twist", "outward")  # kinds whose offset is multiplied by SIDE_OF_LEG


@dataclasses.dataclass(frozen=True)
class PushConfig:
    """The open-loop push, its feasibility test and the rollout length."""

    objective: str = "forward"  # one of OBJECTIVES
    degree: int = 3  # Bezier degree of every push curve (its first control point is the stand pose)
    push_duration: tuple[float, float] = (0.15, 0.6)  # s, range of each pair's push duration
    offset_range: tuple[float, float, float] = (0.5, 1.5, 1.0)  # rad, max |offset| of push targets (abd, hip, knee)
    twist_range: float = 0.8  # rad, max |offset| of the antisymmetric hip twist
    landing_range: tuple[float, float] = (0.8, 0.8)  # rad, max |offset| of the landing posture (hip, knee)
    landing_abduction_range: float = 0.4  # rad, max |outward offset| of the sideways objectives' landing abduction
    horizon: float = 1.8  # s simulated per rollout
    settle: float = 0.5  # s after touch-down by which the robot must be at rest
    rest_speed: float = 0.5  # m/s, horizontal trunk speed at the end of the settle window
    rest_yaw_rate: float = 1.0  # rad/s, at the end of the settle window
    min_flight: float = 0.04  # s with all four feet off the floor for a flight to count
    init_height: float = EnvConfig().init_height
    min_height: float = EnvConfig().min_height
    min_upright: float = EnvConfig().min_upright

    @property
    def lateral(self) -> bool:
        return self.objective in ("lateral", "lateral_displacement")

    @property
    def curves(self) -> tuple:
        if self.lateral:
            return LATERAL_CURVES
        return YAW_CURVES if self.objective == "yaw" else SAGITTAL_CURVES

    @property
    def group_of_leg(self) -> np.ndarray:
        """Which of the two parameter groups (durations, curves, landing) drives each leg: pairs (front, rear),
        or sides (right, left) for the sideways objectives."""
        return SIDE_GROUP_OF_LEG if self.lateral else PAIR_OF_LEG

    @property
    def landing_joints(self) -> tuple:
        """Joints of the leg that the landing posture sets (the others go back to the stand pose)."""
        return (0, 1, 2) if self.lateral else (1, 2)

    @property
    def n_params(self) -> int:
        return 2 + 2 * len(self.curves) * self.degree + 2 * len(self.landing_joints)

    def validate(self) -> "PushConfig":
        n = type(self).__name__
        if self.objective not in OBJECTIVES:
            raise ConfigError(f"{n}.objective = {self.objective!r}: allowed values are {OBJECTIVES}")
        if isinstance(self.degree, bool) or not isinstance(self.degree, int) or not 1 <= self.degree <= 10:
            raise ConfigError(f"{n}.degree = {self.degree!r}: must be an integer in [1, 10]")
        lo, hi = self.push_duration
        if not 0.02 <= lo < hi <= self.horizon:
            raise ConfigError(f"{n}.push_duration = {self.push_duration}: need 0.02 <= lo < hi <= horizon")
        for f in ("offset_range", "landing_range"):
            if any(not 0.0 <= v <= 3.0 for v in getattr(self, f)):
                raise ConfigError(f"{n}.{f} = {getattr(self, f)}: every entry must be in [0, 3] rad")
        for f in ("twist_range", "landing_abduction_range"):
            if not 0.0 <= getattr(self, f) <= 3.0:
                raise ConfigError(f"{n}.{f} = {getattr(self, f)}: allowed range is [0, 3] rad")
        if not 0.0 < self.settle < self.horizon or not 0.0 < self.min_flight < self.horizon:
            raise ConfigError(f"{n}.settle / min_flight = {self.settle} / {self.min_flight}: must lie in (0, horizon)")
        if not self.rest_speed > 0.0 or not self.rest_yaw_rate > 0.0:
            raise ConfigError(f"{n}.rest_speed / rest_yaw_rate = {self.rest_speed} / {self.rest_yaw_rate}: must be > 0")
        return self


@dataclasses.dataclass(frozen=True)
class CEMConfig:
    """Cross-entropy search over the push parameters (normalised to [-1, 1])."""

    samples: int = 4096  # per iteration, over all restarts
    restarts: int = 4  # independent populations (samples are split evenly)
    elite_fraction: float = 0.1
    init_std: float = 0.5
    min_std: float = 0.02
    smoothing: float = 0.7  # new mean/std = smoothing * elite statistics + (1 - smoothing) * old
    # Extra exploration noise, added in quadrature to the sampling std and decaying linearly to 0 over the planned
    # iterations: a refit from a few hundred elites shrinks the std geometrically, which would stop the search
    # long before the iteration budget is spent.
    extra_std: float = 0.2

    def validate(self) -> "CEMConfig":
        n = type(self).__name__
        if self.restarts < 1 or self.samples % self.restarts or self.samples // self.restarts < 2:
            raise ConfigError(f"{n}.samples = {self.samples}: must be a multiple of restarts = {self.restarts}, with "
                              f"at least 2 per restart")
        if self.elites < 1:
            raise ConfigError(f"{n}.elite_fraction = {self.elite_fraction}: leaves no elite per restart")
        if not 0.0 <= self.extra_std <= 1.0:
            raise ConfigError(f"{n}.extra_std = {self.extra_std}: allowed range is [0, 1]")
        for f, lo, hi in (("elite_fraction", 0.0, 1.0), ("init_std", 1e-3, 2.0), ("min_std", 0.0, 1.0),
                          ("smoothing", 0.0, 1.0)):
            if not lo < getattr(self, f) <= hi:
                raise ConfigError(f"{n}.{f} = {getattr(self, f)}: allowed range is ({lo}, {hi}]")
        return self

    @property
    def per_restart(self) -> int:
        return self.samples // self.restarts

    @property
    def elites(self) -> int:
        return int(self.elite_fraction * self.per_restart)


SIZES = {  # (PushConfig overrides, CEMConfig, iterations)
    "tiny": ({"push_duration": (0.05, 0.15), "horizon": 0.3, "settle": 0.05, "min_flight": 0.02, "rest_speed": 2.0},
             CEMConfig(samples=8, restarts=1, elite_fraction=0.25), 2),
    "cpu": ({}, CEMConfig(samples=128, restarts=2, elite_fraction=0.125), 15),
    "gpu": ({"degree": 4}, CEMConfig(samples=8192, restarts=4), 110),
}


# ----------------------------------------------------------------------------------------------- the push
@struct.dataclass
class Push:
    """Decoded push parameters of one rollout."""

    duration: jax.Array  # (2,) s, per group (front and rear pair, or right and left side)
    control: jax.Array  # (2, C, degree) Bezier control points after the first (offsets, rad)
    landing: jax.Array  # (2, L) landing posture offsets per group (of cfg.landing_joints), rad


def decode(cfg: PushConfig, z) -> Push:
    """Push of a parameter vector z in [-1, 1]^n_params (clipped)."""
    z = jnp.clip(z, -1.0, 1.0)
    lo, hi = cfg.push_duration
    c, n = len(cfg.curves), cfg.degree
    duration = lo + 0.5 * (z[0:2] + 1.0) * (hi - lo)
    scale = jnp.array([cfg.twist_range if kind == "twist" else cfg.offset_range[j] for _, j, kind in cfg.curves])
    control = z[2:2 + 2 * c * n].reshape(2, c, n) * scale[None, :, None]
    land_scale = ((cfg.landing_abduction_range,) if cfg.lateral else ()) + tuple(cfg.landing_range)
    landing = z[2 + 2 * c * n:].reshape(2, len(cfg.landing_joints)) * jnp.asarray(land_scale)
    return Push(duration=duration, control=control, landing=landing)


def bezier(control, u):
    """Value and d/du of the Bezier curve with control points (0, control...) at u in [0, 1]; control (..., n)."""
    n = control.shape[-1]
    pts = jnp.concatenate([jnp.zeros(control.shape[:-1] + (1,)), control], axis=-1)

    def bernstein(deg):
        i = np.arange(deg + 1)
        coef = np.array([math.comb(deg, k) for k in i], np.float32)
        return coef * u ** i * (1.0 - u) ** (deg - i)

    value = jnp.sum(pts * bernstein(n), axis=-1)
    slope = n * jnp.sum((pts[..., 1:] - pts[..., :-1]) * bernstein(n - 1), axis=-1)
    return value, slope


def joint_targets(cfg: PushConfig, push: Push, stand_q, t):
    """(q_des, qd_des) of the 12 motors at time t: each group's push curves, then its landing posture."""
    u = jnp.clip(t / push.duration, 0.0, 1.0)  # (2,)
    val, slope = bezier(push.control, u[:, None, None])  # (2, C)
    rate = slope / push.duration[:, None]
    pushing = t < push.duration  # (2,)
    off = jnp.zeros((4, 3))
    doff = jnp.zeros((4, 3))
    group, side = cfg.group_of_leg, jnp.asarray(SIDE_OF_LEG)
    for ci, (_, joint, kind) in enumerate(cfg.curves):
        w = side if kind in SIDE_WEIGHTED else jnp.ones(4)
        off = off.at[:, joint].add(w * val[group, ci])
        doff = doff.at[:, joint].add(w * rate[group, ci])
    joints = list(cfg.landing_joints)
    land_w = jnp.ones((4, 3)).at[:, 0].set(side)[:, joints]  # a landing abduction is outward
    land = jnp.zeros((4, 3)).at[:, joints].set(push.landing[group] * land_w)
    use_push = pushing[group][:, None]
    off = jnp.where(use_push, off, land)
    doff = jnp.where(use_push, doff, 0.0)
    return stand_q + off.reshape(12), doff.reshape(12)


# ----------------------------------------------------------------------------------------------- the rollout
@struct.dataclass
class Track:
    """Running summary of one rollout (the state of step k, before its physics step)."""

    phase: jax.Array  # () 0 on the ground before the flight, 1 in flight, 2 landed
    ended: jax.Array  # () bool: the settle window after touch-down is over
    at_rest: jax.Array  # () bool: slow enough at the end of the settle window
    failed: jax.Array  # () bool: fell, body touched the ground, or non-finite
    alive_steps: jax.Array  # () steps before the first failure
    t_lo: jax.Array
    pos_lo: jax.Array  # (3,)
    vel_lo: jax.Array  # (3,) trunk world velocity at lift-off
    yaw_rate_lo: jax.Array
    yaw_lo: jax.Array
    t_td: jax.Array
    pos_td: jax.Array
    yaw_td: jax.Array
    pos_end: jax.Array  # at the end of the settle window
    yaw_end: jax.Array
    pos_last: jax.Array  # at the end of the rollout (the final heading is `yaw`)
    apex: jax.Array  # highest trunk in flight
    yaw: jax.Array  # unwrapped heading
    prev_yaw: jax.Array  # wrapped heading of the previous step
    tau_ratio: jax.Array  # (12,) peak |tau| / torque limit
    speed_ratio: jax.Array  # (12,) peak |qd| / speed limit


def _wrap(a):
    return (a + jnp.pi) % (2.0 * jnp.pi) - jnp.pi


class Plant:
    """The env's MJX Go1 with our motor model, driven by open-loop pushes."""

    def __init__(self, cfg: PushConfig = PushConfig(), stack_cfg: StackConfig = StackConfig()):
        self.cfg = cfg.validate()
        self.stack = Stack(stack_cfg)
        self.motor = self.stack.cfg.motor
        self.dt = self.stack.dt
        self.steps = int(round(cfg.horizon / self.dt))
        self.settle_steps = int(round(cfg.settle / self.dt))
        self.min_flight_steps = int(round(cfg.min_flight / self.dt))
        self.qpos0 = np.asarray(self.stack.stand_qpos(cfg.init_height), np.float32)
        self.total_mass = float(np.sum(self.stack.mj_model.body_mass))

    def initial_data(self):
        return self.stack.init(self.qpos0).data

    def _observe(self, d):
        """Quantities of a sensed state that the tracker and trace read."""
        R = robot.quat_to_rot(d.qpos[3:7])
        rpy = robot.rot_to_rpy(R)
        foot_z = d.geom_xpos[self.stack.foot_geoms, 2]
        clearance = jnp.min(self.stack.ground.clearance(d.geom_xpos, d.geom_xmat))
        return {"pos": d.qpos[0:3], "vel": d.qvel[0:3], "yaw": rpy[2], "rpy": rpy, "upright": R[2, 2],
                "yaw_rate": (R @ d.qvel[3:6])[2], "on": robot.foot_touching(foot_z), "clearance": clearance,
                "finite": jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))}

    def _step(self, push, d, k):
        """Sense, motor torques toward the push's targets, physics. Returns (sensed data, next data, tau, q_des,
        qd_des)."""
        m = self.stack.mjx_model
        ds = physics.sense(m, d)
        q_des, qd_des = joint_targets(self.cfg, push, jnp.asarray(self.qpos0[7:]), k * self.dt)
        tau = robot.motor_torque(self.motor, ds.qpos[7:], ds.qvel[6:], q_des, qd_des, jnp.zeros(12))
        return ds, physics.advance(m, ds, tau), tau, q_des, qd_des

    def _update(self, tr: Track, o: dict, k, tau, qd) -> Track:
        cfg, dt = self.cfg, self.dt
        t = k * dt
        all_off = ~jnp.any(o["on"])
        lift = (tr.phase == 0) & all_off
        land = (tr.phase == 1) & ~all_off
        long_enough = (t - tr.t_lo) >= self.min_flight_steps * dt - 0.5 * dt
        touchdown = land & long_enough
        phase = jnp.where(lift, 1, jnp.where(touchdown, 2, jnp.where(land, 0, tr.phase)))  # a scuff resets
        yaw = tr.yaw + _wrap(o["yaw"] - tr.prev_yaw)
        t_td = jnp.where(touchdown, t, tr.t_td)
        end_now = (phase == 2) & ~tr.ended & (t >= t_td + self.settle_steps * dt - 0.5 * dt)
        bad = ((o["clearance"] < 0.0) | (o["upright"] < cfg.min_upright) | (o["pos"][2] < cfg.min_height)
               | ~o["finite"])
        failed = tr.failed | bad
        rest = (jnp.linalg.norm(o["vel"][:2]) < cfg.rest_speed) & (jnp.abs(o["yaw_rate"]) < cfg.rest_yaw_rate)
        sel = lambda c, new, old: jnp.where(c, new, old)
        return Track(
            phase=phase, ended=tr.ended | end_now, at_rest=sel(end_now, rest, tr.at_rest), failed=failed,
            alive_steps=tr.alive_steps + (~failed).astype(jnp.int32),
            t_lo=sel(lift, t, tr.t_lo), pos_lo=sel(lift, o["pos"], tr.pos_lo), vel_lo=sel(lift, o["vel"], tr.vel_lo),
            yaw_rate_lo=sel(lift, o["yaw_rate"], tr.yaw_rate_lo), yaw_lo=sel(lift, yaw, tr.yaw_lo),
            t_td=t_td, pos_td=sel(touchdown, o["pos"], tr.pos_td), yaw_td=sel(touchdown, yaw, tr.yaw_td),
            pos_end=sel(end_now, o["pos"], tr.pos_end), yaw_end=sel(end_now, yaw, tr.yaw_end), pos_last=o["pos"],
            apex=jnp.where(phase == 1, jnp.maximum(tr.apex, o["pos"][2]), tr.apex),
            yaw=yaw, prev_yaw=o["yaw"],
            tau_ratio=jnp.maximum(tr.tau_ratio, jnp.abs(tau) / jnp.asarray(TORQUE_LIMIT)),
            speed_ratio=jnp.maximum(tr.speed_ratio, jnp.abs(qd) / jnp.asarray(SPEED_LIMIT)))

    def _track0(self) -> Track:
        z, z3 = jnp.zeros(()), jnp.zeros(3)
        p0 = jnp.asarray(self.qpos0[0:3])
        return Track(phase=jnp.zeros((), jnp.int32), ended=jnp.zeros((), bool), at_rest=jnp.zeros((), bool),
                     failed=jnp.zeros((), bool),
                     alive_steps=jnp.zeros((), jnp.int32), t_lo=z, pos_lo=p0, vel_lo=z3, yaw_rate_lo=z, yaw_lo=z,
                     t_td=z, pos_td=p0, yaw_td=z, pos_end=p0, yaw_end=z, pos_last=p0, apex=z, yaw=z, prev_yaw=z,
                     tau_ratio=jnp.zeros(12), speed_ratio=jnp.zeros(12))

    @full_precision
    def rollout(self, z, trace: bool = False):
        """Simulate the push of parameters z: (Track, per-step trace dict or None)."""
        push = decode(self.cfg, z)

        def body(carry, k):
            d, tr = carry
            ds, dn, tau, q_des, qd_des = self._step(push, d, k)
            o = self._observe(ds)
            tr = self._update(tr, o, k, tau, ds.qvel[6:])
            rec = None
            if trace:
                forces = jnp.stack([self._contact_force(dn, i) for i in range(4)])
                rec = {**o, "tau": tau, "q": ds.qpos[7:], "qd": ds.qvel[6:], "q_des": q_des, "qd_des": qd_des,
                       "force": forces,
                       "com": ds.subtree_com[1]}
            return (dn, tr), rec

        (_, tr), rec = jax.lax.scan(body, (self.initial_data(), self._track0()), jnp.arange(self.steps))
        return tr, rec

    def _contact_force(self, d, i):
        """(normal, tangential magnitude) of contact i (the scene's foot-floor pairs, in leg order), N."""
        from mujoco.mjx._src import support
        f = support.contact_force(self.stack.mjx_model, d, i)
        return jnp.array([f[0], jnp.linalg.norm(f[1:3])])

    def score(self, tr: Track):
        """(objective value, feasible, search score): the objective when feasible, else a penalty graded by how
        long the rollout survived (no flight ranks below a failed landing)."""
        obj = objective_value(self.cfg.objective, tr, self.qpos0)
        feasible = (tr.phase == 2) & tr.ended & tr.at_rest & ~tr.failed & jnp.isfinite(obj)
        survived = tr.alive_steps / self.steps
        flew = tr.phase >= 1
        penalty = jnp.where(flew, -10.0, -20.0) + survived
        return obj, feasible, jnp.where(feasible, obj, penalty)


def left_axis(qpos0) -> np.ndarray:
    """The start heading's left axis in the world's horizontal plane (x, y)."""
    w, x, y, z = (float(v) for v in np.asarray(qpos0)[3:7])
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([-math.sin(yaw), math.cos(yaw)], np.float32)


def objective_value(objective: str, tr: Track, qpos0):
    if objective == "forward":
        return tr.pos_td[0] - tr.pos_lo[0]
    if objective == "displacement":
        # what it keeps: a landing that rocks back after the settle window gives back that travel
        return jnp.minimum(tr.pos_end[0], tr.pos_last[0]) - qpos0[0]
    if objective in ("lateral", "lateral_displacement"):
        left = jnp.asarray(left_axis(qpos0))
        if objective == "lateral":
            return jnp.dot(tr.pos_td[:2] - tr.pos_lo[:2], left)
        start = jnp.dot(jnp.asarray(qpos0[0:2]), left)
        return jnp.minimum(jnp.dot(tr.pos_end[:2], left), jnp.dot(tr.pos_last[:2], left)) - start
    return jnp.minimum(jnp.abs(tr.yaw_end), jnp.abs(tr.yaw))


# ----------------------------------------------------------------------------------------------- the search
@struct.dataclass
class CEMState:
    mean: jax.Array  # (R, P)
    std: jax.Array  # (R, P)
    best_z: jax.Array  # (P,) best feasible-or-not sample so far (by search score)
    best_score: jax.Array  # ()
    best_per_restart: jax.Array  # (R,)


def cem_init(cem: CEMConfig, n_params: int) -> CEMState:
    r, f = cem.restarts, jnp.float32  # explicit dtypes: weakly typed leaves would recompile the 2nd iteration
    return CEMState(mean=jnp.zeros((r, n_params), f), std=jnp.full((r, n_params), cem.init_std, f),
                    best_z=jnp.zeros(n_params, f), best_score=jnp.array(-jnp.inf, f),
                    best_per_restart=jnp.full((r,), -jnp.inf, f))


def make_iteration(plant: Plant, cem: CEMConfig):
    """One jitted CEM iteration: sample, simulate every sample (vmapped), refit each restart's Gaussian."""
    r, n, k = cem.restarts, cem.per_restart, cem.elites

    def evaluate(z):
        tr, _ = plant.rollout(z)
        obj, feasible, score = plant.score(tr)
        return score, obj, feasible, tr

    @jax.jit
    def iteration(state: CEMState, key, progress):
        """progress: () fraction of the planned iterations done (sets the extra exploration noise)."""
        p = state.mean.shape[-1]
        eps = jax.random.normal(key, (r, n, p))
        extra = cem.extra_std * jnp.clip(1.0 - progress, 0.0, 1.0)
        sample_std = jnp.sqrt(state.std ** 2 + extra ** 2)
        z = jnp.clip(state.mean[:, None] + sample_std[:, None] * eps, -1.0, 1.0)
        score, obj, feasible, tr = jax.vmap(evaluate)(z.reshape(r * n, p))
        score = jnp.where(jnp.isfinite(score), score, -1e9).reshape(r, n)
        order = jnp.argsort(-score, axis=1)[:, :k]
        elite = jnp.take_along_axis(z, order[..., None], axis=1)  # (R, k, P)
        a = cem.smoothing
        mean = a * elite.mean(1) + (1 - a) * state.mean
        std = jnp.maximum(a * elite.std(1) + (1 - a) * state.std, cem.min_std)
        flat = score.reshape(-1)
        i = jnp.argmax(flat)
        better = flat[i] > state.best_score
        new = CEMState(mean=mean, std=std, best_z=jnp.where(better, z.reshape(r * n, p)[i], state.best_z),
                       best_score=jnp.maximum(flat[i], state.best_score),
                       best_per_restart=jnp.maximum(state.best_per_restart, score.max(1)))
        stats = {"best_score": flat[i], "feasible_fraction": feasible.mean(), "elite_mean_score":
                 jnp.take_along_axis(score, order, axis=1).mean(), "mean_std": std.mean(),
                 "best_objective": jnp.max(jnp.where(feasible, obj, -jnp.inf))}
        return new, stats

    return iteration


# ----------------------------------------------------------------------------------------------- the report
def best_angle_range(speed: float, drop: float) -> float:
    """Longest ballistic range at lift-off speed `speed` landing `drop` m below the lift-off height (optimal angle):
    (v^2 / g) sqrt(1 + 2 g h / v^2)."""
    if speed <= 0.0:
        return 0.0
    return speed ** 2 / GRAVITY * math.sqrt(max(1.0 + 2.0 * GRAVITY * drop / speed ** 2, 0.0))


def compile_trace(plant: Plant):
    """The compiled single-rollout replay with its per-step trace (compiled ahead, so that the search knows how
    much time the replays after it need)."""
    z = jax.ShapeDtypeStruct((plant.cfg.n_params,), jnp.float32)
    return jax.jit(lambda zz: plant.rollout(zz, trace=True)).lower(z).compile()


def report(plant: Plant, z, replay=None) -> tuple[dict, dict]:
    """Replay push z with a per-step trace (`replay`: compile_trace(plant), compiled here if None); (summary
    dict, trace arrays)."""
    replay = replay or compile_trace(plant)
    tr, rec = jax.device_get(replay(jnp.asarray(z, jnp.float32)))
    obj, feasible, score = (np.asarray(v) for v in jax.device_get(plant.score(tr)))
    rec = {k: np.asarray(v) for k, v in rec.items()}
    dt, cfg = plant.dt, plant.cfg
    t = np.arange(plant.steps) * dt
    flew, landed = int(tr.phase) >= 1, int(tr.phase) == 2
    k_lo, k_td = int(round(float(tr.t_lo) / dt)), int(round(float(tr.t_td) / dt))
    com = rec["com"]
    com_vel = np.gradient(com, dt, axis=0)
    out = {
        "feasible": bool(feasible), "objective": cfg.objective, "objective_value": float(obj),
        "search_score": float(score), "flew": flew, "landed_on_feet": landed and not bool(tr.failed),
        "stayed_upright_whole_rollout": not bool(tr.failed), "at_rest_after_settle": bool(tr.at_rest),
        "push": {k: np.asarray(v).tolist() for k, v in dataclasses.asdict(decode(cfg, jnp.asarray(z))).items()},
        "params": np.asarray(z).tolist(),
    }
    if flew:
        v = np.asarray(tr.vel_lo)
        vc = com_vel[k_lo]
        flight_t = float(tr.t_td - tr.t_lo) if landed else None
        z_lo, z_td = float(com[k_lo, 2]), float(com[k_td, 2]) if landed else float(com[k_lo, 2])
        t_ball = (vc[2] + math.sqrt(max(vc[2] ** 2 + 2 * GRAVITY * (z_lo - z_td), 0.0))) / GRAVITY
        speed = float(np.linalg.norm(vc))
        stance = np.arange(plant.steps) < k_lo
        fz, ft = rec["force"][..., 0], rec["force"][..., 1]
        loaded = stance[:, None] & (fz > 5.0)
        mu = plant.stack.cfg.sim.floor_friction
        use = np.where(loaded, ft / np.maximum(fz, 1e-6), 0.0) / mu
        left = left_axis(plant.qpos0)
        roll = rec["rpy"][:, 0]
        out.update({
            "liftoff_time_s": float(tr.t_lo),
            "liftoff_trunk_velocity_m_s": v.tolist(), "liftoff_com_velocity_m_s": vc.tolist(),
            "liftoff_yaw_rate_rad_s": float(tr.yaw_rate_lo),
            "liftoff_speed_com_m_s": speed, "liftoff_angle_deg": math.degrees(math.atan2(vc[2], math.hypot(vc[0], vc[1]))),
            "flight_time_s": flight_t,
            "flight_distance_m": float(tr.pos_td[0] - tr.pos_lo[0]) if landed else None,
            "flight_distance_com_m": float(com[k_td, 0] - com[k_lo, 0]) if landed else None,
            "liftoff_lateral_velocity_m_s": float(v[:2] @ left), "liftoff_lateral_com_velocity_m_s": float(vc[:2] @ left),
            "lateral_flight_distance_m": float((tr.pos_td[:2] - tr.pos_lo[:2]) @ left) if landed else None,
            "lateral_displacement_m": float((tr.pos_end[:2] - plant.qpos0[0:2]) @ left) if tr.ended else None,
            "roll_at_liftoff_rad": float(roll[k_lo]),
            "roll_at_touchdown_rad": float(roll[k_td]) if landed else None,
            "max_abs_roll_in_flight_rad": float(np.abs(roll[k_lo:k_td + 1]).max()) if landed else None,
            "max_abs_roll_rad": float(np.abs(roll).max()),
            "lateral_what": "along the start heading's left (+y) axis; roll from the trunk's roll-pitch-yaw",
            "apex_trunk_m": float(tr.apex),
            "displacement_m": float(tr.pos_end[0] - plant.qpos0[0]) if tr.ended else None,
            "lateral_drift_m": float(tr.pos_end[1] - plant.qpos0[1]) if tr.ended else None,
            "displacement_final_m": float(tr.pos_last[0] - plant.qpos0[0]),
            "yaw_change_rad": float(tr.yaw_end) if tr.ended else None,
            "yaw_change_final_rad": float(tr.yaw),
            "yaw_change_before_liftoff_rad": float(tr.yaw_lo),
            "yaw_change_in_flight_rad": float(tr.yaw_td - tr.yaw_lo) if landed else None,
            "yaw_change_after_touchdown_rad": float(tr.yaw_end - tr.yaw_td) if tr.ended else None,
            "flight_mean_yaw_rate_rad_s": float((tr.yaw_td - tr.yaw_lo) / flight_t) if landed and flight_t else None,
            "ballistic_com": {"flight_time_s": t_ball, "distance_m": float(math.hypot(vc[0], vc[1]) * t_ball),
                              "range_at_best_angle_m": best_angle_range(speed, z_lo - z_td),
                              "drop_m": z_lo - z_td,
                              "what": "centre-of-mass flight from its lift-off velocity down to its touch-down "
                                      "height; range_at_best_angle: the same lift-off speed and drop at the "
                                      "angle that maximises the range"},
            "friction_use_peak": use.max(0).tolist(),
            "friction_limited_fraction_of_stance": (np.sum(use >= 0.99, 0) / np.maximum(np.sum(loaded, 0), 1)).tolist(),
            "friction_use_what": f"per foot, over the loaded stance steps (normal force > 5 N) before lift-off: "
                                 f"|tangential|/normal / {mu} (1 = on the friction cone), its peak and the fraction of "
                                 f"steps at >= 0.99",
        })
    tau, qd = rec["tau"], rec["qd"]
    out.update({
        "torque_peak_ratio": np.abs(tau).max(0) / TORQUE_LIMIT, "speed_peak_ratio": np.abs(qd).max(0) / SPEED_LIMIT,
        "torque_saturated_fraction_before_liftoff": float(np.mean(np.abs(tau[: max(k_lo, 1)]) >= 0.99 * TORQUE_LIMIT)),
        "torque_limit_nm": TORQUE_LIMIT, "speed_limit_rad_s": SPEED_LIMIT,
    })
    out = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in out.items()}
    trace = {"time": t, **{k: rec[k] for k in ("pos", "rpy", "vel", "tau", "qd", "q", "q_des", "qd_des", "force",
                                               "com", "on", "clearance")}}
    return out, trace


def plot(trace: dict, path: str, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = trace["time"]
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    ax[0].plot(t, trace["pos"][:, 0], label="trunk x")
    ax[0].plot(t, trace["pos"][:, 1], label="trunk y")
    ax[0].plot(t, trace["rpy"][:, 0], label="roll (rad)")
    ax[0].plot(t, trace["pos"][:, 2], label="trunk z")
    ax[0].plot(t, np.unwrap(trace["rpy"][:, 2]), label="yaw (rad)")
    air = ~trace["on"].any(1)
    ax[0].fill_between(t, 0, 1, where=air, color="0.9", transform=ax[0].get_xaxis_transform(), label="flight")
    ax[0].legend(fontsize=7)
    ax[0].set_title(title, fontsize=9)
    ax[1].plot(t, trace["tau"] / TORQUE_LIMIT, lw=0.7)
    ax[1].set_ylabel("tau / limit")
    ax[2].plot(t, trace["qd"] / SPEED_LIMIT, lw=0.7)
    ax[2].set_ylabel("qd / speed limit")
    ax[2].set_xlabel("time (s)")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------------------------- CLI
def out_of_time(elapsed: float, iteration_s: list[float], limit: float | None) -> bool:
    """Whether another iteration (twice the slowest of the last three, with margin) and the replays and writes
    after the search (20 s; the replays are compiled before the search) could overrun `limit` s."""
    if limit is None:
        return False
    expected = 2.0 * max(iteration_s[-3:]) if iteration_s else 0.0
    return elapsed + expected + 20.0 > limit


def main(argv=None) -> dict:
    return run(argv)[0]


def run(argv=None) -> tuple[dict, dict]:
    """The CLI: (the JSON written, the best push's per-step trace)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", choices=sorted(SIZES), default="cpu")
    p.add_argument("--objective", choices=OBJECTIVES, default="forward")
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--samples", type=int, default=None, help="per iteration, over all restarts")
    p.add_argument("--restarts", type=int, default=None)
    p.add_argument("--degree", type=int, default=None, help="Bezier degree of the push curves (default: the size's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--time-limit", type=float, default=None, help="s: stop before this wall time and write results")
    p.add_argument("--out", default=None, help="JSON (default experiments/results/physical_limit_OBJECTIVE.json)")
    p.add_argument("--plot", default=None, help="PNG of the best push (default: next to --out; 'none': no plot)")
    p.add_argument("--no-crosscheck", action="store_true", help="skip the replay in the accurate_physics preset")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    push_over, cem, iters = SIZES[a.size]
    push_over = {**push_over, **({} if a.degree is None else {"degree": a.degree})}
    cfg = dataclasses.replace(PushConfig(objective=a.objective), **push_over).validate()
    cem = dataclasses.replace(cem, **{k: v for k, v in (("samples", a.samples), ("restarts", a.restarts))
                                      if v is not None}).validate()
    iters = iters if a.iterations is None else a.iterations
    out_path = a.out or os.path.join(T.RESULTS_DIR, f"physical_limit_{a.objective}.json")
    plot_path = None if a.plot == "none" else (a.plot or os.path.splitext(out_path)[0] + ".png")

    plant = Plant(cfg)
    iteration = make_iteration(plant, cem)
    replay = compile_trace(plant)
    acc = None if a.no_crosscheck else Plant(cfg, stack_preset("accurate_physics"))
    acc_replay = None if acc is None else compile_trace(acc)
    t_replays = time.perf_counter() - t0
    state = cem_init(cem, cfg.n_params)
    key = jax.random.PRNGKey(a.seed)
    header = {"command": T.command_line(SCRIPT, argv), "git_revision": _git_revision(), "device": T.device_label(),
              "date": time.strftime("%Y-%m-%d"), "what": __doc__.split("\n\n")[0].replace("\n", " "),
              "size": a.size, "push_config": dataclasses.asdict(cfg), "cem_config": dataclasses.asdict(cem),
              "n_params": cfg.n_params, "iterations_requested": iters, "horizon_steps": plant.steps,
              "sim": dataclasses.asdict(plant.stack.cfg.sim), "motor": dataclasses.asdict(plant.motor)}
    history: list[dict] = []
    stopped = None
    t_iter = []
    for it in range(iters):
        if out_of_time(time.perf_counter() - t0, t_iter, a.time_limit):
            stopped = f"time limit: stopped after {it} of {iters} iterations"
            break
        key, sub = jax.random.split(key)
        ti = time.perf_counter()
        state, stats = iteration(state, sub, jnp.float32(it / iters))
        stats = jax.device_get(stats)
        t_iter.append(time.perf_counter() - ti)
        row = {"iteration": it, "wall_s": round(t_iter[-1], 3), **{k: float(v) for k, v in stats.items()},
               "best_score_so_far": float(state.best_score)}
        history.append(row)
        print(f"[physical_limit] it {it}: best {row['best_score']:.3f} (so far {row['best_score_so_far']:.3f}), "
              f"feasible {row['feasible_fraction']:.2f}, best objective {row['best_objective']:.3f}, "
              f"std {row['mean_std']:.3f}, {t_iter[-1]:.1f} s", flush=True)
        T.write_json(out_path, {**header, "status": "running", "history": history,
                                "best_params": np.asarray(state.best_z).tolist()})
    steps = plant.steps * cem.samples
    timing = {"iterations_run": len(history), "replay_compile_s": round(t_replays, 1),
              "first_iteration_s_including_compile": t_iter[0] if t_iter else None,
              "steady_iteration_s": float(np.median(t_iter[1:])) if len(t_iter) > 1 else None,
              "env_steps_per_iteration": steps}
    if timing["steady_iteration_s"]:
        timing["env_steps_per_s"] = steps / timing["steady_iteration_s"]
    best, trace = report(plant, np.asarray(state.best_z), replay)
    result = {**header, "status": stopped or "done", "timing": timing, "best": best,
              "best_per_restart": np.asarray(state.best_per_restart).tolist(), "history": history}
    if acc is not None:
        result["crosscheck_accurate_physics"] = {"sim": dataclasses.asdict(acc.stack.cfg.sim),
                                                 **report(acc, np.asarray(state.best_z), acc_replay)[0]}
    result["wall_s_including_compile"] = round(time.perf_counter() - t0, 1)
    if plot_path:
        plot(trace, plot_path, f"{a.objective}: {best['objective_value']:.3f} (feasible {best['feasible']})")
        result["plot"] = plot_path
    T.write_json(out_path, result)
    b = best
    print(f"[physical_limit] best {a.objective}: {b['objective_value']:.3f}, feasible {b['feasible']}; lift-off "
          f"{b.get('liftoff_com_velocity_m_s')}, flight {b.get('flight_time_s')} s, flight distance "
          f"{b.get('flight_distance_m')} m, sideways {b.get('lateral_flight_distance_m')} m, yaw "
          f"{b.get('yaw_change_rad')}; wrote {out_path}", flush=True)
    return result, trace


if __name__ == "__main__":
    main()
