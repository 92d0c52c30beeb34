"""Typed, validated configuration dataclasses and named presets for the whole stack."""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

ASSET_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets", "go1")


class ConfigError(ValueError):
    """A configuration field is out of its allowed range (raised before anything compiles)."""


def _check(cls_name: str, name: str, value: Any, lo: float, hi: float, *, integer: bool = False) -> None:
    """Raise ConfigError naming the field, the value and the allowed range unless lo <= value <= hi."""
    values = value if isinstance(value, (tuple, list)) else (value,)
    for v in values:
        ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
        if isinstance(v, bool) or not ok_type:
            kind = "an integer" if integer else "a number"
            raise ConfigError(f"{cls_name}.{name} = {value!r}: must be {kind} in [{lo}, {hi}]")
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ConfigError(f"{cls_name}.{name} = {value!r}: allowed range is [{lo}, {hi}]")


def _check_len(cls_name: str, name: str, value: Any, n: int) -> None:
    if not isinstance(value, (tuple, list)) or len(value) != n:
        raise ConfigError(f"{cls_name}.{name} = {value!r}: must be a tuple of {n} numbers")


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """MuJoCo/MJX model and solver settings (defaults as in assets/go1/scene.xml; see its comment for why)."""

    scene: str = os.path.join(ASSET_DIR, "scene.xml")
    timestep: float = 0.002
    solver_iterations: int = 1
    ls_iterations: int = 5
    cone: str = "pyramidal"  # or "elliptic"
    floor_friction: float = 0.8  # sliding friction of the foot-floor pairs

    def validate(self) -> "SimConfig":
        n = type(self).__name__
        if not os.path.isfile(self.scene):
            raise ConfigError(f"{n}.scene = {self.scene!r}: file does not exist")
        _check(n, "timestep", self.timestep, 1e-4, 0.01)
        _check(n, "solver_iterations", self.solver_iterations, 1, 100, integer=True)
        _check(n, "ls_iterations", self.ls_iterations, 1, 100, integer=True)
        if self.cone not in ("pyramidal", "elliptic"):
            raise ConfigError(f"{n}.cone = {self.cone!r}: allowed values are 'pyramidal', 'elliptic'")
        _check(n, "floor_friction", self.floor_friction, 0.05, 3.0)
        return self


@dataclasses.dataclass(frozen=True)
class MotorConfig:
    """Impedance gains per joint of a leg (abduction, hip, knee); the same for all four legs."""

    kp: tuple[float, float, float] = (100.0, 100.0, 100.0)
    kd: tuple[float, float, float] = (2.0, 2.0, 2.0)
    # Fraction of the speed limit above which torque in the direction of motion fades linearly to 0.
    speed_fade_start: float = 0.8

    def validate(self) -> "MotorConfig":
        n = type(self).__name__
        _check_len(n, "kp", self.kp, 3)
        _check_len(n, "kd", self.kd, 3)
        _check(n, "kp", self.kp, 0.0, 500.0)
        _check(n, "kd", self.kd, 0.0, 20.0)
        _check(n, "speed_fade_start", self.speed_fade_start, 0.0, 0.99)
        return self


@dataclasses.dataclass(frozen=True)
class EstimatorConfig:
    """Linear Kalman filter noise settings (standard deviations, SI units)."""

    accel_noise: float = 0.5  # process noise on velocity from the accelerometer, m/s^2
    position_process_noise: float = 0.005  # m/s^(1/2)-ish random walk on base position
    foot_process_noise: float = 0.002  # stance foot position random walk, m
    swing_foot_process_noise: float = 1.0  # swing feet are free: large random walk
    foot_position_noise: float = 0.005  # leg-kinematics position measurement, m
    foot_velocity_noise: float = 0.05  # leg-odometry velocity measurement, m/s
    foot_height_noise: float = 0.005  # stance foot at floor height, m
    swing_measurement_scale: float = 1e4  # noise multiplier for measurements of swing feet
    use_ground_truth: bool = False  # tests/ablations only: controllers see the true state

    def validate(self) -> "EstimatorConfig":
        n = type(self).__name__
        for f in ("accel_noise", "position_process_noise", "foot_process_noise", "swing_foot_process_noise",
                  "foot_position_noise", "foot_velocity_noise", "foot_height_noise"):
            _check(n, f, getattr(self, f), 1e-6, 100.0)
        _check(n, "swing_measurement_scale", self.swing_measurement_scale, 1.0, 1e8)
        return self


QP_POLISH = ("none", "active_set")  # WBCConfig.qp_polish values (their QPOptions: mjx_jump.wbc.QP_POLISH)


@dataclasses.dataclass(frozen=True)
class WBCConfig:
    """Whole-body controller gains, QP weights and limits."""

    # Task-space PD on the base (world frame) added to the commanded acceleration.
    kp_base_lin: tuple[float, float, float] = (100.0, 100.0, 100.0)
    kd_base_lin: tuple[float, float, float] = (20.0, 20.0, 20.0)
    kp_base_ang: tuple[float, float, float] = (150.0, 150.0, 100.0)
    kd_base_ang: tuple[float, float, float] = (20.0, 20.0, 15.0)
    # Swing-foot PD (base frame) for the joint-acceleration command of swing legs.
    kp_swing: float = 400.0
    kd_swing: float = 40.0
    # QP: min w_base_lin |d_lin|^2 + w_base_ang |d_ang|^2 + w_force |F - F_des|^2   (d: base accel deviation)
    w_base_lin: float = 1.0
    w_base_ang: float = 1.0
    w_force: float = 1e-4
    friction_coef: float = 0.5  # friction pyramid used by the controller (sim floor is 0.8)
    f_min: float = 1.0  # minimal normal force of a stance foot, N
    f_max: float = 250.0  # maximal normal force of a stance foot, N
    qp_iterations: int = 20
    # QP implementation (mjx_jump.qp.solve impl). "admm" (default since 2026-12-14) = mjx_jump.qp.admm (OSQP-style
    # ADMM, one factorisation, qp_iterations cheap iterations): 2.4x the stack's GPU throughput of the interior
    # point, the same Table 1 (BENCHMARKS.md), but only approximate on impact QPs. The interior point (accurate to
    # OSQP's tolerance on every WBC QP; stack preset "interior_point_qp"): "auto" = the library-call solver on CPU,
    # the fused one on GPU; or "library" / "fused" explicitly.
    qp_impl: str = "admm"
    # Warm-start each 500 Hz QP from the previous control step's solution (x, y), kept in StackState.qp_x/qp_y
    # (cold start at reset); meant for qp_impl="admm" (the interior-point impls gain little from it).
    qp_warm_start: bool = True
    # With the warm start, also carry ADMM's penalty rho from step to step (StackState.qp_rho; OSQP's rule applied
    # across solves) instead of re-estimating it mid-solve: one factorisation per QP instead of two.
    qp_rho_carry: bool = True
    # ADMM's polish (qp_impl="admm" only; mjx_jump.wbc.QP_POLISH maps the name to qp.QPOptions): "none" = the
    # ADMM iterate as it is; "active_set" = after the iterations, primal-dual active-set passes from ADMM's guess
    # and single-change active-set iterations (add the most violated row, drop the most wrong-signed multiplier),
    # each an equality-QP solve on its working set (BENCHMARKS.md: the in-loop QPs against float64 OSQP).
    qp_polish: str = "none"
    damping: float = 1e-6  # damped least squares for leg Jacobian inverses, m^2

    def validate(self) -> "WBCConfig":
        n = type(self).__name__
        for f in ("kp_base_lin", "kd_base_lin", "kp_base_ang", "kd_base_ang"):
            _check_len(n, f, getattr(self, f), 3)
            _check(n, f, getattr(self, f), 0.0, 1e4)
        _check(n, "kp_swing", self.kp_swing, 0.0, 1e5)
        _check(n, "kd_swing", self.kd_swing, 0.0, 1e4)
        _check(n, "w_base_lin", self.w_base_lin, 1e-6, 1e6)
        _check(n, "w_base_ang", self.w_base_ang, 1e-6, 1e6)
        _check(n, "w_force", self.w_force, 1e-9, 1e3)
        _check(n, "friction_coef", self.friction_coef, 0.05, 2.0)
        _check(n, "f_min", self.f_min, 0.0, 100.0)
        _check(n, "f_max", self.f_max, 1.0, 2000.0)
        if self.f_min >= self.f_max:
            raise ConfigError(f"{n}.f_min = {self.f_min} must be below {n}.f_max = {self.f_max}")
        _check(n, "qp_iterations", self.qp_iterations, 1, 200, integer=True)
        if self.qp_impl not in ("auto", "library", "fused", "admm"):
            raise ConfigError(f"{n}.qp_impl = {self.qp_impl!r}: allowed values are 'auto', 'library', 'fused', "
                              f"'admm'")
        if not isinstance(self.qp_warm_start, bool):
            raise ConfigError(f"{n}.qp_warm_start = {self.qp_warm_start!r}: must be True or False")
        if not isinstance(self.qp_rho_carry, bool):
            raise ConfigError(f"{n}.qp_rho_carry = {self.qp_rho_carry!r}: must be True or False")
        if self.qp_polish not in QP_POLISH:
            raise ConfigError(f"{n}.qp_polish = {self.qp_polish!r}: allowed values are {QP_POLISH}")
        _check(n, "damping", self.damping, 0.0, 1.0)
        return self


def _check_range(cls_name: str, name: str, value: Any, lo: float, hi: float) -> None:
    """None (off) or a (low, high) pair with lo <= low <= high <= hi."""
    if value is None:
        return
    _check_len(cls_name, name, value, 2)
    _check(cls_name, name, value, lo, hi)
    if value[0] > value[1]:
        raise ConfigError(f"{cls_name}.{name} = {value!r}: low must not exceed high")


@dataclasses.dataclass(frozen=True)
class RandomizationConfig:
    """Domain randomisation, sampled per env and per episode (mjx_jump.randomize); every factor off by default.

    Ranges are (low, high) for a uniform draw, None = off. The whole-body controller keeps reading the mass matrix
    of the simulated (randomised) body; the acceleration controller and the WBC's force distribution use the
    nominal total mass; the estimator and the controllers see the noisy sensors, rewards and terminations the truth.
    """

    friction: tuple[float, float] | None = None  # foot-floor sliding friction coefficient, e.g. (0.4, 1.0)
    mass_scale: tuple[float, float] | None = None  # factor on each link's mass and inertia (one per link)
    com_shift: float = 0.0  # trunk centre of mass moved by uniform [-c, c] per axis, m
    motor_strength: tuple[float, float] | None = None  # factor on each motor's torque (one per motor)
    kp_scale: tuple[float, float] | None = None  # factor on all position gains (one per episode)
    kd_scale: tuple[float, float] | None = None  # factor on all velocity gains (one per episode)
    latency: tuple[float, float] | None = None  # s, delay of the motor commands, rounded to control steps
    gyro_noise: float = 0.0  # rad/s, Gaussian std per axis per step
    accel_noise: float = 0.0  # m/s^2
    orientation_noise: float = 0.0  # rad, small-angle tilt of the sensed orientation per axis per step
    joint_pos_noise: float = 0.0  # rad (encoders)
    joint_vel_noise: float = 0.0  # rad/s
    push_velocity: float = 0.0  # m/s, largest horizontal base velocity change of a push (uniform direction)
    push_interval: float = 1.0  # s between pushes (first at push_interval)

    MAX_LATENCY = 0.02  # s

    @property
    def physics(self) -> bool:
        return self.friction is not None or self.mass_scale is not None or self.com_shift > 0.0

    @property
    def sensors(self) -> bool:
        return any(getattr(self, f) > 0.0 for f in ("gyro_noise", "accel_noise", "orientation_noise",
                                                     "joint_pos_noise", "joint_vel_noise"))

    @property
    def enabled(self) -> bool:
        return (self.physics or self.sensors or self.push_velocity > 0.0 or self.latency is not None
                or any(getattr(self, f) is not None for f in ("motor_strength", "kp_scale", "kd_scale")))

    def latency_steps(self, dt: float) -> int:
        """Static length of the command delay line: the largest delay in control steps."""
        return 0 if self.latency is None else int(round(self.latency[1] / dt))

    def validate(self) -> "RandomizationConfig":
        n = type(self).__name__
        _check_range(n, "friction", self.friction, 0.05, 2.0)
        _check_range(n, "mass_scale", self.mass_scale, 0.5, 2.0)
        _check(n, "com_shift", self.com_shift, 0.0, 0.05)
        _check_range(n, "motor_strength", self.motor_strength, 0.3, 1.5)
        _check_range(n, "kp_scale", self.kp_scale, 0.3, 3.0)
        _check_range(n, "kd_scale", self.kd_scale, 0.3, 3.0)
        _check_range(n, "latency", self.latency, 0.0, self.MAX_LATENCY)
        for f, hi in (("gyro_noise", 1.0), ("accel_noise", 5.0), ("orientation_noise", 0.2),
                      ("joint_pos_noise", 0.1), ("joint_vel_noise", 5.0), ("push_velocity", 2.0)):
            _check(n, f, getattr(self, f), 0.0, hi)
        _check(n, "push_interval", self.push_interval, 0.01, 100.0)
        return self


@dataclasses.dataclass(frozen=True)
class StackConfig:
    """Everything the 500 Hz stack (physics + estimator + WBC + motors) needs."""

    sim: SimConfig = SimConfig()
    motor: MotorConfig = MotorConfig()
    estimator: EstimatorConfig = EstimatorConfig()
    wbc: WBCConfig = WBCConfig()
    randomization: RandomizationConfig = RandomizationConfig()

    def validate(self) -> "StackConfig":
        for f in dataclasses.fields(self):
            sub = getattr(self, f.name)
            if not hasattr(sub, "validate"):
                raise ConfigError(f"StackConfig.{f.name} = {sub!r}: must be a {f.type}")
            sub.validate()
        return self


def replace(cfg, **overrides):
    """dataclasses.replace with nested 'section.field' keys, e.g. replace(cfg, **{'wbc.qp_iterations': 10})."""
    nested: dict[str, dict[str, Any]] = {}
    flat = {}
    for k, v in overrides.items():
        head, _, tail = k.partition(".")
        if tail:
            nested.setdefault(head, {})[tail] = v
        else:
            flat[k] = v
    names = {f.name for f in dataclasses.fields(cfg)}
    for k in list(flat) + list(nested):
        if k not in names:
            raise ConfigError(f"{type(cfg).__name__} has no field {k!r}; fields are {sorted(names)}")
    for head, sub in nested.items():
        flat[head] = replace(getattr(cfg, head), **sub)
    return dataclasses.replace(cfg, **flat)


STACK_PRESETS: dict[str, StackConfig] = {
    "default": StackConfig(),
    # More solver iterations (pyramidal cones as the scene; sim2sim.py adds elliptic cones): a reference physics.
    "accurate_physics": StackConfig(sim=SimConfig(solver_iterations=4, ls_iterations=8)),
    # The interior-point QP (the default until 2026-12-14; the committed residual policy was trained with it).
    "interior_point_qp": StackConfig(wbc=WBCConfig(qp_impl="auto", qp_warm_start=False)),
    # ADMM with the active-set polish: meets the in-loop accuracy bar (BENCHMARKS.md), costs more launches per QP.
    "admm_active_set": StackConfig(wbc=WBCConfig(qp_polish="active_set")),
}

# Fields whose default changed after configs were stored without them (train.py's config.json, checkpoints): a
# stored config that lacks the field was written when the field did not exist, i.e. with this value.
STORED_DEFAULTS: dict[str, object] = {
    "stack.wbc.qp_impl": "auto",  # before qp_impl existed the WBC used the interior-point QP
    "stack.wbc.qp_warm_start": False,
    "stack.wbc.qp_rho_carry": False,  # added 2026-12-15: before, rho was re-estimated within each solve
}


def stack_preset(name: str = "default", **overrides) -> StackConfig:
    if name not in STACK_PRESETS:
        raise ConfigError(f"stack preset {name!r} unknown; allowed: {sorted(STACK_PRESETS)}")
    return replace(STACK_PRESETS[name], **overrides).validate()


# ---------------------------------------------------------------------------------------------------------------
# Jumping: gait schedule, acceleration controller, swing controller, environment.

@dataclasses.dataclass(frozen=True)
class GaitConfig:
    """Open-loop pronking schedule: every cycle is `stance` s with all feet down, then `swing` s in the air."""

    stance: float = 0.5
    swing: float = 0.5

    def validate(self) -> "GaitConfig":
        n = type(self).__name__
        _check(n, "stance", self.stance, 0.1, 2.0)
        _check(n, "swing", self.swing, 0.1, 2.0)
        return self


@dataclasses.dataclass(frozen=True)
class AccelConfig:
    """Point-mass acceleration controller (paper, Manually-designed Acceleration Controller)."""

    min_time_left: float = 0.05  # s; a_des = (v_liftoff - v) / max(t_left, min_time_left)
    max_lin_acc: tuple[float, float, float] = (15.0, 15.0, 25.0)  # |a_des| clip per axis, m/s^2
    max_yaw_acc: float = 60.0  # rad/s^2
    # Kinematic bounding box for the predicted lift-off position, relative to the centre of the stance feet.
    box_xy: tuple[float, float] = (0.12, 0.08)
    box_z: tuple[float, float] = (0.14, 0.32)  # top below full leg extension (0.385 m): legs keep pushing
    prep_height: float = 0.17  # low-standing preparation pose, m
    prep_kp: float = 100.0
    prep_kd: float = 20.0
    # False (the paper): a predicted lift-off point outside the box sends ALL axes to the preparation pose. True:
    # the horizontal axes (and yaw) fall back only when the horizontal prediction leaves box_xy, the vertical axis
    # only when the vertical one leaves box_z, so the horizontal push can use the whole stance.
    per_axis_fallback: bool = False
    # How the predicted lift-off point is judged feasible. "box" (the paper): inside box_xy x box_z around the
    # stance feet's centre. "reach": every stance foot within `reach` x (thigh + calf) of its hip with the trunk
    # at the predicted point, level, and the point at least box_z[0] above the feet (box_xy and box_z's top
    # unused): the push starts as soon as a constant-acceleration push to the lift-off velocity ends inside the
    # legs' workspace, so it spans the whole leg stroke instead of the box's.
    feasibility: str = "box"
    # s; the preparation pose's horizontal position is the stance feet's centre minus prep_lean x the desired lift-off
    # velocity (0, the paper: above the centre).
    prep_lean: float = 0.0
    # Fraction of the full leg length (thigh + calf) the "reach" test allows; the knee's joint limit stops the leg at
    # 0.904 of it.
    reach: float = 0.85

    def validate(self) -> "AccelConfig":
        n = type(self).__name__
        _check(n, "min_time_left", self.min_time_left, 0.002, 0.5)
        _check_len(n, "max_lin_acc", self.max_lin_acc, 3)
        _check(n, "max_lin_acc", self.max_lin_acc, 0.1, 200.0)
        _check(n, "max_yaw_acc", self.max_yaw_acc, 0.1, 1000.0)
        _check_len(n, "box_xy", self.box_xy, 2)
        _check(n, "box_xy", self.box_xy, 0.0, 0.5)
        _check_len(n, "box_z", self.box_z, 2)
        _check(n, "box_z", self.box_z, 0.05, 0.5)
        if self.box_z[0] >= self.box_z[1]:
            raise ConfigError(f"{n}.box_z = {self.box_z}: lower bound must be below upper bound")
        _check(n, "prep_height", self.prep_height, self.box_z[0], self.box_z[1])
        _check(n, "prep_kp", self.prep_kp, 0.0, 1e4)
        _check(n, "prep_kd", self.prep_kd, 0.0, 1e3)
        if not isinstance(self.per_axis_fallback, bool):
            raise ConfigError(f"{n}.per_axis_fallback = {self.per_axis_fallback!r}: must be True or False")
        if self.feasibility not in ("box", "reach"):
            raise ConfigError(f"{n}.feasibility = {self.feasibility!r}: allowed values are 'box', 'reach'")
        _check(n, "reach", self.reach, 0.3, 0.9)
        _check(n, "prep_lean", self.prep_lean, 0.0, 0.2)
        return self


@dataclasses.dataclass(frozen=True)
class SwingConfig:
    """Raibert-heuristic foot placement and the swing trajectory (trunk yaw frame)."""

    landing_height: float = 0.30  # hip height above the feet planned for touch-down (long landing stroke), m
    raibert_time: float = 0.08  # s; neutral foot offset v * raibert_time (see swing.raibert_landing)
    raibert_gain: float = 0.05  # s; foot offset k (v - v_des) on top of the neutral offset
    clearance: float = 0.04  # extra retraction of the foot at mid-flight, m
    reach_fraction: float = 0.6  # the foot reaches its landing point after this fraction of the flight
    # Fraction of the trunk's roll/pitch the swing trajectory compensates (see swing.swing_frame): 1 keeps the
    # swing feet fixed in the yaw frame, 0 (default) moves them rigidly with the trunk. Controller-only CPU episodes
    # completed, `python experiments/controller_only.py ...`: with 0, `--episodes 16 --seed 0` 16/16 and
    # `--episodes 32 --seed 1` 32/32; with 1 (`--set swing.attitude_compensation=1.0`), `--episodes 16 --seed 0`
    # 12/16 and `--episodes 16 --seed 1` 14/16.
    attitude_compensation: float = 0.0

    def validate(self) -> "SwingConfig":
        n = type(self).__name__
        _check(n, "landing_height", self.landing_height, 0.15, 0.36)
        _check(n, "raibert_time", self.raibert_time, 0.0, 1.0)
        _check(n, "raibert_gain", self.raibert_gain, 0.0, 1.0)
        _check(n, "clearance", self.clearance, 0.0, 0.15)
        _check(n, "reach_fraction", self.reach_fraction, 0.1, 1.0)
        _check(n, "attitude_compensation", self.attitude_compensation, 0.0, 1.0)
        return self


@dataclasses.dataclass(frozen=True)
class TaskSpaceConfig:
    """The space of jump tasks (dx, dy, dyaw) an episode's jumps are drawn from (mjx_jump.tasks.sample).

    Per episode: with probability `fixed_sequence_prob` the env's configured `tasks` (default: the paper's
    sequence), else one independent draw per jump: in place with probability `in_place_fraction`, a pure turn
    (in place, yaw uniform in +-max_yaw) with probability `turn_fraction`, otherwise a jump in a uniformly random
    direction of the heading frame, its distance uniform in [min_distance, max_distance] and its yaw uniform in
    +-max_yaw (0 unless `turn_while_moving`). `enabled` False: the env keeps its configured sequence.
    """

    enabled: bool = False
    max_distance: float = 1.0  # m
    min_distance: float = 0.0  # m, for the moving jumps
    max_yaw: float = math.pi / 2  # rad per jump
    turn_while_moving: bool = True
    fixed_sequence_prob: float = 0.0
    in_place_fraction: float = 0.0
    turn_fraction: float = 0.0

    def validate(self) -> "TaskSpaceConfig":
        n = type(self).__name__
        for f in ("enabled", "turn_while_moving"):
            if not isinstance(getattr(self, f), bool):
                raise ConfigError(f"{n}.{f} = {getattr(self, f)!r}: must be True or False")
        _check(n, "max_distance", self.max_distance, 0.0, 2.0)
        _check(n, "min_distance", self.min_distance, 0.0, self.max_distance)
        _check(n, "max_yaw", self.max_yaw, 0.0, 3.2)
        for f in ("fixed_sequence_prob", "in_place_fraction", "turn_fraction"):
            _check(n, f, getattr(self, f), 0.0, 1.0)
        if self.in_place_fraction + self.turn_fraction > 1.0:
            raise ConfigError(f"{n}.in_place_fraction + turn_fraction = "
                              f"{self.in_place_fraction + self.turn_fraction:g}: must be at most 1")
        return self


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The paper's jumping environment."""

    stack: StackConfig = StackConfig()
    gait: GaitConfig = GaitConfig()
    accel: AccelConfig = AccelConfig()
    swing: SwingConfig = SwingConfig()
    # Jump sequence: (dx forward, dy left, dyaw) per jump, in the trunk's yaw frame at the start of the jump.
    tasks: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (-0.5, 0.0, 0.0),
                                                     (0.0, 0.2, 0.0), (0.0, -0.2, 0.0))
    # When enabled, env.reset(rng) without explicit tasks draws the episode's len(tasks) jumps from this space.
    task_space: TaskSpaceConfig = TaskSpaceConfig()
    use_controller: bool = True  # False: the action is the whole 6-D stance command (policy-only ablation)
    # Stance body command's desired yaw rate (roll/pitch rates stay 0). "zero", the paper's interface: the WBC's
    # task-space PD (kd_base_ang) and the stance legs' joint velocity targets (IK of the body velocity) both damp a
    # commanded turn. "current": the current yaw rate, as the desired linear velocity is the current one (no yaw
    # damping at all). "liftoff": the acceleration controller's lift-off yaw rate (damping toward the turn it
    # asks for; in non-turning jumps that is ~0, as in the paper). Measured in experiments/turn_limit.py.
    desired_yaw_rate: str = "zero"
    # "stance": the action drives the stance controller (residual / policy-only). "e2e": end-to-end baseline,
    # the action is 12 joint position targets (stand pose + e2e_scale * action) at e2e_rate_hz through the
    # motors' PD loop (feed-forward torque 0), no acceleration/swing/whole-body controller.
    control: str = "stance"
    e2e_rate_hz: float = 50.0
    e2e_scale: float = 0.5  # rad
    # Residual/command scale: action in [-1, 1]^6 times this = (ax, ay, az [m/s^2], yaw acc [rad/s^2], roll, pitch [rad])
    action_scale: tuple[float, ...] = (5.0, 5.0, 5.0, 10.0, 0.2, 0.2)
    init_height: float = 0.27
    init_joint_noise: float = 0.05  # rad, uniform per joint at reset
    init_yaw_range: float = 3.14159  # rad, uniform initial heading
    # Reward (paper): alive 4, w_p 1, w_o 5, w_c 0.4.
    alive_bonus: float = 4.0
    w_position: float = 1.0
    w_orientation: float = 5.0
    w_contact: float = 0.4
    min_jump_distance: float = 0.2  # m; normaliser of the position term for short (in-place) jumps
    # Early termination (paper).
    min_height: float = 0.08
    min_upright: float = 0.6

    @property
    def episode_steps(self) -> int:
        cycle = self.gait.stance + self.gait.swing
        return int(round((len(self.tasks) * cycle + self.gait.stance) / self.stack.sim.timestep))

    def validate(self) -> "EnvConfig":
        n = type(self).__name__
        if not isinstance(self.task_space, TaskSpaceConfig):
            raise ConfigError(f"{n}.task_space = {self.task_space!r}: must be a TaskSpaceConfig")
        for sub in (self.stack, self.gait, self.accel, self.swing, self.task_space):
            sub.validate()
        if not isinstance(self.tasks, tuple) or len(self.tasks) < 1:
            raise ConfigError(f"{n}.tasks = {self.tasks!r}: must be a non-empty tuple of (dx, dy, dyaw)")
        for i, t in enumerate(self.tasks):
            _check_len(n, f"tasks[{i}]", t, 3)
            _check(n, f"tasks[{i}][0:2]", tuple(t[:2]), -2.0, 2.0)
            _check(n, f"tasks[{i}][2]", t[2], -3.2, 3.2)
        if self.desired_yaw_rate not in ("zero", "current", "liftoff"):
            raise ConfigError(f"{n}.desired_yaw_rate = {self.desired_yaw_rate!r}: allowed values are 'zero', "
                              f"'current', 'liftoff'")
        if self.control not in ("stance", "e2e"):
            raise ConfigError(f"{n}.control = {self.control!r}: allowed values are 'stance', 'e2e'")
        _check(n, "e2e_rate_hz", self.e2e_rate_hz, 1.0, 1.0 / self.stack.sim.timestep)
        k = 1.0 / (self.e2e_rate_hz * self.stack.sim.timestep)
        if abs(k - round(k)) > 1e-6:
            raise ConfigError(f"{n}.e2e_rate_hz = {self.e2e_rate_hz}: must divide the {1 / self.stack.sim.timestep:g} Hz "
                              f"control rate")
        _check(n, "e2e_scale", self.e2e_scale, 0.0, 3.0)
        _check_len(n, "action_scale", self.action_scale, 6)
        _check(n, "action_scale", self.action_scale, 0.0, 100.0)
        _check(n, "init_height", self.init_height, 0.18, 0.34)
        _check(n, "init_joint_noise", self.init_joint_noise, 0.0, 0.3)
        _check(n, "init_yaw_range", self.init_yaw_range, 0.0, 3.2)
        for f in ("alive_bonus", "w_position", "w_orientation", "w_contact"):
            _check(n, f, getattr(self, f), 0.0, 100.0)
        _check(n, "min_jump_distance", self.min_jump_distance, 0.01, 2.0)
        _check(n, "min_height", self.min_height, 0.0, 0.3)
        _check(n, "min_upright", self.min_upright, -1.0, 1.0)
        for step_ratio, name in ((self.gait.stance, "gait.stance"), (self.gait.swing, "gait.swing")):
            k = step_ratio / self.stack.sim.timestep
            if abs(k - round(k)) > 1e-6:
                raise ConfigError(f"{n}.{name} = {step_ratio}: must be a multiple of the timestep "
                                  f"{self.stack.sim.timestep}")
        return self


ENV_PRESETS: dict[str, EnvConfig] = {
    # The hand-designed controller alone (zero residual): evaluation baseline.
    "controller_only": EnvConfig(),
    # Controller + learned residual (the paper's method); same env, the policy's action is the residual.
    "residual": EnvConfig(),
    # Ablation: no acceleration controller, the policy outputs the 6-D stance command alone.
    "policy_only": EnvConfig(use_controller=False),
    # Baseline: end-to-end policy, 12 joint position targets at 50 Hz (same observation and reward).
    "e2e": EnvConfig(control="e2e", use_controller=False),
    # Ours beyond the paper: controller + residual with the WBC's desired yaw rate = the acceleration controller's
    # lift-off yaw rate instead of 0 (controller alone: 74 deg per jump at a 90 deg command instead of 34 deg, same
    # forward jumps; experiments/turn_limit.py, capability_controller_only_plus.json).
    "residual_plus": EnvConfig(desired_yaw_rate="liftoff"),
    # Ours beyond the paper, for versatile jumps: residual_plus with the acceleration controller's push over the
    # legs' whole stroke (feasibility "reach", per-axis fallback) instead of the last ~0.1 s of stance that the
    # paper's box leaves it, the WBC's friction pyramid closer to the floor's (experiments/RESULTS.md, "maximum
    # forward distance"; experiments/push_diagnosis.py), and training on the whole task space (any direction up to
    # 1 m, +-90 deg of yaw per jump; a fifth of the episodes the paper's fixed sequence so Table 1 stays covered,
    # some in-place jumps and pure turns on their own). The task space only changes `reset(rng)` without tasks.
    "versatile": EnvConfig(desired_yaw_rate="liftoff",
                           accel=AccelConfig(feasibility="reach", per_axis_fallback=True),
                           stack=StackConfig(wbc=WBCConfig(friction_coef=0.7)),
                           task_space=TaskSpaceConfig(enabled=True, fixed_sequence_prob=0.2, in_place_fraction=0.1,
                                                      turn_fraction=0.2)),
}


def env_preset(name: str = "residual", **overrides) -> EnvConfig:
    if name not in ENV_PRESETS:
        raise ConfigError(f"env preset {name!r} unknown; allowed: {sorted(ENV_PRESETS)}")
    return replace(ENV_PRESETS[name], **overrides).validate()
