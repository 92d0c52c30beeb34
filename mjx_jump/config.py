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
        _check(n, "damping", self.damping, 0.0, 1.0)
        return self


@dataclasses.dataclass(frozen=True)
class StackConfig:
    """Everything the 500 Hz stack (physics + estimator + WBC + motors) needs."""

    sim: SimConfig = SimConfig()
    motor: MotorConfig = MotorConfig()
    estimator: EstimatorConfig = EstimatorConfig()
    wbc: WBCConfig = WBCConfig()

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
    # More solver iterations and elliptic cones: the reference physics for sim2sim-style checks.
    "accurate_physics": StackConfig(sim=SimConfig(solver_iterations=4, ls_iterations=8)),
}


def stack_preset(name: str = "default", **overrides) -> StackConfig:
    if name not in STACK_PRESETS:
        raise ConfigError(f"stack preset {name!r} unknown; allowed: {sorted(STACK_PRESETS)}")
    return replace(STACK_PRESETS[name], **overrides).validate()
