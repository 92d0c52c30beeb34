"""Typed, validated configuration dataclasses and named presets for the whole stack, and their round-trip through
JSON and --set overrides (`to_json`, `from_json`, `parse_overrides`). Each field's allowed range (or values) sits
beside it; `fields.check_fields` validates them."""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

ASSET_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets", "go1")


# ConfigError is imported from here by every module.
from mjx_jump import fields
from mjx_jump.fields import Checked, ConfigError, _check, _check_len, bounded, choice, flag, interval  # noqa: F401
from mjx_jump.fields import PROJECT_DIR, coerce, field_value, parse_overrides, parse_value, to_json  # noqa: F401


@dataclasses.dataclass(frozen=True)
class SimConfig(Checked):
    """MuJoCo/MJX model and solver settings (defaults as in assets/go1/scene.xml; see its comment for why)."""

    scene: str = os.path.join(ASSET_DIR, "scene.xml")
    timestep: float = bounded(0.002, 1e-4, 0.01)
    solver_iterations: int = bounded(1, 1, 100, integer=True)
    ls_iterations: int = bounded(5, 1, 100, integer=True)
    cone: str = choice(("pyramidal", "elliptic"), "pyramidal")
    floor_friction: float = bounded(0.8, 0.05, 3.0)  # sliding friction of the foot-floor pairs

    def validate(self) -> "SimConfig":
        if not os.path.isfile(self.scene):
            raise ConfigError(f"{type(self).__name__}.scene = {self.scene!r}: file does not exist")
        return super().validate()


@dataclasses.dataclass(frozen=True)
class MotorConfig(Checked):
    """Impedance gains per joint of a leg (abduction, hip, knee); the same for all four legs."""

    kp: tuple[float, float, float] = bounded((100.0, 100.0, 100.0), 0.0, 500.0, length=3)
    kd: tuple[float, float, float] = bounded((2.0, 2.0, 2.0), 0.0, 20.0, length=3)
    # Fraction of the speed limit above which torque in the direction of motion fades linearly to 0.
    speed_fade_start: float = bounded(0.8, 0.0, 0.99)



@dataclasses.dataclass(frozen=True)
class EstimatorConfig(Checked):
    """Linear Kalman filter noise settings (standard deviations, SI units)."""

    accel_noise: float = bounded(0.5, 1e-6, 100.0)  # process noise on velocity from the accelerometer, m/s^2
    position_process_noise: float = bounded(0.005, 1e-6, 100.0)  # m/s^(1/2)-ish random walk on base position
    foot_process_noise: float = bounded(0.002, 1e-6, 100.0)  # stance foot position random walk, m
    swing_foot_process_noise: float = bounded(1.0, 1e-6, 100.0)  # swing feet are free: large random walk
    foot_position_noise: float = bounded(0.005, 1e-6, 100.0)  # leg-kinematics position measurement, m
    foot_velocity_noise: float = bounded(0.05, 1e-6, 100.0)  # leg-odometry velocity measurement, m/s
    foot_height_noise: float = bounded(0.005, 1e-6, 100.0)  # stance foot at floor height, m
    swing_measurement_scale: float = bounded(1e4, 1.0, 1e8)  # noise multiplier for measurements of swing feet
    # s; 0: a foot's leg-odometry row (its velocity measurement) counts from its first step of contact. > 0: only
    # once the foot has been in contact this long, since at touch-down it is still moving (estimator module note).
    touchdown_velocity_delay: float = bounded(0.0, 0.0, 0.5)
    # m/s; 0: off. > 0: a foot's odometry row is also left out where it differs from the predicted velocity by more
    # than this (a foot that slides or bounces; the row's noise, foot_velocity_noise, assumes it does not). An
    # estimate that has drifted past the gate on every foot is pulled back only by the position rows, slowly.
    odometry_gate: float = bounded(0.0, 0.0, 100.0)
    use_ground_truth: bool = flag(False)  # tests/ablations only: controllers see the true state



# WBCConfig.qp_polish values (their QPOptions: mjx_jump.wbc.QP_POLISH)
QP_POLISH = ("none", "active_set", "active_set_fast", "dual")


@dataclasses.dataclass(frozen=True)
class WBCConfig(Checked):
    """Whole-body controller gains, QP weights and limits."""

    # Task-space PD on the base (world frame) added to the commanded acceleration.
    kp_base_lin: tuple[float, float, float] = bounded((100.0, 100.0, 100.0), 0.0, 1e4, length=3)
    kd_base_lin: tuple[float, float, float] = bounded((20.0, 20.0, 20.0), 0.0, 1e4, length=3)
    kp_base_ang: tuple[float, float, float] = bounded((150.0, 150.0, 100.0), 0.0, 1e4, length=3)
    kd_base_ang: tuple[float, float, float] = bounded((20.0, 20.0, 15.0), 0.0, 1e4, length=3)
    # Swing-foot PD (base frame) for the joint-acceleration command of swing legs.
    kp_swing: float = bounded(400.0, 0.0, 1e5)
    kd_swing: float = bounded(40.0, 0.0, 1e4)
    # QP: min w_base_lin |d_lin|^2 + w_base_ang |d_ang|^2 + w_force |F - F_des|^2   (d: base accel deviation)
    w_base_lin: float = bounded(1.0, 1e-6, 1e6)
    w_base_ang: float = bounded(1.0, 1e-6, 1e6)
    w_force: float = bounded(1e-4, 1e-9, 1e3)
    friction_coef: float = bounded(0.5, 0.05, 2.0)  # friction pyramid used by the controller (sim floor is 0.8)
    f_min: float = bounded(1.0, 0.0, 100.0)  # minimal normal force of a stance foot, N
    f_max: float = bounded(250.0, 1.0, 2000.0)  # maximal normal force of a stance foot, N
    qp_iterations: int = bounded(20, 1, 200, integer=True)
    # QP implementation (mjx_jump.qp.solve impl). "admm" (the default) = mjx_jump.qp.admm (OSQP-style
    # ADMM, one factorisation, qp_iterations cheap iterations): 2.4x the stack's GPU throughput of the interior
    # point, the same Table 1 (BENCHMARKS.md), but only approximate on impact QPs. The interior point (accurate to
    # OSQP's tolerance on every WBC QP; stack preset "interior_point_qp"): "auto" = the library-call solver on CPU,
    # the fused one on GPU; or "library" / "fused" explicitly. "admm_kernel" = the same ADMM (and qp_polish) as one
    # Pallas (Triton) kernel per batch of envs (mjx_jump.qp.kernel): for GPUs; on a CPU Pallas's interpreter runs it.
    qp_impl: str = choice(("auto", "library", "fused", "admm", "admm_kernel"), "admm")
    # Warm-start each 500 Hz QP from the previous control step's solution (x, y), kept in StackState.qp_x/qp_y
    # (cold start at reset); meant for qp_impl="admm" (the interior-point impls gain little from it).
    qp_warm_start: bool = flag(True)
    # With the warm start, also carry ADMM's penalty rho from step to step (StackState.qp_rho; OSQP's rule applied
    # across solves) instead of re-estimating it mid-solve: one factorisation per QP instead of two.
    qp_rho_carry: bool = flag(True)
    # ADMM's polish (qp_impl="admm", or "admm_kernel" but for "active_set_fast"; wbc.QP_POLISH maps the name
    # to qp.QPOptions): "none" = the ADMM iterate as it is; "active_set" = after the iterations, primal-dual
    # active-set passes from ADMM's guess and single-change active-set iterations (add the most violated row, drop the
    # most wrong-signed multiplier), each an equality-QP solve on its working set (BENCHMARKS.md: the in-loop QPs
    # against float64 OSQP); "active_set_fast" = the same finish with fewer solves, each single change a rank-one
    # update of the equality-QP inverse instead of a new factorisation (fewer kernel launches, the same accuracy bar);
    # "dual" = after the iterations, a dual active-set method (Goldfarb-Idnani, mjx_jump.qp.dual) from the cost's
    # minimiser, whose working sets stay linearly independent.
    qp_polish: str = choice(QP_POLISH, "none")
    # With qp_rho_carry, keep the carried penalty within a factor of the options' rho (qp.QPOptions.rho_carry_band):
    # while no constrained row is active, OSQP's rule applied across solves reads a primal residual near rounding
    # level (in float64 far more than in float32) and walks rho toward its lower bound, so the next QP with active
    # rows starts with almost no constraint penalty (BENCHMARKS.md, "the carried ADMM penalty"). 0 = no band (the
    # carried rho anywhere in ADMM's bounds); 1 = rho pinned to the options' value.
    qp_rho_band: float = bounded(0.0, 0.0, 1e6)
    damping: float = bounded(1e-6, 0.0, 1.0)  # damped least squares for leg Jacobian inverses, m^2
    # Factors on the motors' position (kp) and velocity (kd) gains of the legs in contact (the WBC's stance mask),
    # on top of any randomised gain factor; swing legs keep their gains. The stance legs' joint targets are the
    # IK of the commanded pose, so at full gain they pull the trunk back to it against the QP's feed-forward
    # torques; lower factors leave the stance to the planned forces (WBIC's torque-controlled stance). 1 = off.
    stance_kp_scale: float = bounded(1.0, 0.0, 1.0)
    stance_kd_scale: float = bounded(1.0, 0.0, 1.0)
    # The attitude the stance legs' joint targets are the IK of: "command" = the body command's; "planned" = the
    # attitude the trunk reaches `stance_attitude_horizon` s ahead at its current rate and the commanded angular
    # acceleration (feed-forward + attitude PD, which the QP plans), with the rate it has then as the velocity
    # target. The joints then follow the planned rotation instead of holding the commanded pose against it; the
    # attitude feedback stays in the commanded acceleration. A lead h > 0 puts the position target ahead of the
    # joints' motion, so kp adds kp h of negative damping along it (against kd); h = 0 neither holds nor drives it.
    stance_attitude: str = choice(("command", "planned"), "command")
    stance_attitude_horizon: float = bounded(0.02, 0.0, 0.2)

    def relations(self):
        return ((self.f_min < self.f_max, f"f_min = {self.f_min} must be below WBCConfig.f_max = {self.f_max}"),
                (self.qp_rho_band == 0.0 or self.qp_rho_band >= 1.0,
                 f"qp_rho_band = {self.qp_rho_band}: must be 0 (no band) or a factor >= 1"))

    @property
    def stance_gains(self) -> bool:
        """Whether the stance legs' motor gains are scaled (the motor command then carries per-joint gains)."""
        return self.stance_kp_scale != 1.0 or self.stance_kd_scale != 1.0


MAX_LATENCY = 0.02  # s, the longest command delay RandomizationConfig.latency may draw


@dataclasses.dataclass(frozen=True)
class RandomizationConfig(Checked):
    """Domain randomisation, sampled per env and per episode (mjx_jump.randomize); every factor off by default.

    Ranges are (low, high) for a uniform draw, None = off. The whole-body controller keeps reading the mass matrix
    of the simulated (randomised) body; the acceleration controller and the WBC's force distribution use the
    nominal total mass; the estimator and the controllers see the noisy sensors, rewards and terminations the truth.
    """

    friction: tuple[float, float] | None = interval(0.05, 2.0)  # foot-floor sliding friction, e.g. (0.4, 1.0)
    mass_scale: tuple[float, float] | None = interval(0.5, 2.0)  # factor on each link's mass and inertia (per link)
    com_shift: float = bounded(0.0, 0.0, 0.05)  # trunk centre of mass moved by uniform [-c, c] per axis, m
    motor_strength: tuple[float, float] | None = interval(0.3, 1.5)  # factor on each motor's torque (per motor)
    kp_scale: tuple[float, float] | None = interval(0.3, 3.0)  # factor on all position gains (one per episode)
    kd_scale: tuple[float, float] | None = interval(0.3, 3.0)  # factor on all velocity gains (one per episode)
    latency: tuple[float, float] | None = interval(0.0, MAX_LATENCY)  # s, motor command delay (control steps)
    gyro_noise: float = bounded(0.0, 0.0, 1.0)  # rad/s, Gaussian std per axis per step
    accel_noise: float = bounded(0.0, 0.0, 5.0)  # m/s^2
    orientation_noise: float = bounded(0.0, 0.0, 0.2)  # rad, small-angle tilt of the sensed orientation per step
    joint_pos_noise: float = bounded(0.0, 0.0, 0.1)  # rad (encoders)
    joint_vel_noise: float = bounded(0.0, 0.0, 5.0)  # rad/s
    push_velocity: float = bounded(0.0, 0.0, 2.0)  # m/s, largest horizontal push (uniform direction)
    push_interval: float = bounded(1.0, 0.01, 100.0)  # s between pushes (first at push_interval)

    MAX_LATENCY = MAX_LATENCY  # s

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
    # The interior-point QP (the default before ADMM; the committed residual policy was trained with it).
    "interior_point_qp": StackConfig(wbc=WBCConfig(qp_impl="auto", qp_warm_start=False)),
    # ADMM with the active-set polish: meets the in-loop accuracy bar (BENCHMARKS.md), costs more launches per QP.
    "admm_active_set": StackConfig(wbc=WBCConfig(qp_polish="active_set")),
}

# Fields whose default changed after configs were stored without them (train.py's config.json, checkpoints): a
# stored config that lacks the field was written when the field did not exist, i.e. with this value.
STORED_DEFAULTS: dict[str, object] = {
    "stack.wbc.qp_impl": "auto",  # before qp_impl existed the WBC used the interior-point QP
    "stack.wbc.qp_warm_start": False,
    "stack.wbc.qp_rho_carry": False,  # before the field, rho was re-estimated within each solve
}


def stack_preset(name: str = "default", **overrides) -> StackConfig:
    if name not in STACK_PRESETS:
        raise ConfigError(f"stack preset {name!r} unknown; allowed: {sorted(STACK_PRESETS)}")
    return replace(STACK_PRESETS[name], **overrides).validate()


# ---------------------------------------------------------------------------------------------------------------
# Jumping: gait schedule, acceleration controller, swing controller, environment.

@dataclasses.dataclass(frozen=True)
class GaitConfig(Checked):
    """Open-loop pronking schedule: every cycle is `stance` s with all feet down, then `swing` s in the air."""

    stance: float = bounded(0.5, 0.1, 2.0)
    swing: float = bounded(0.5, 0.1, 2.0)
    # Fraction of the flight (`swing`) after which a foot that touches the ground counts as in stance (early
    # touch-down, Controller.contact). A jump that lands before this point of its scheduled flight keeps its legs
    # held as swing legs at impact; 0 counts any touch during the flight.
    early_touchdown_from: float = bounded(0.5, 0.0, 1.0)
    # False (the paper): the schedule runs on the step count alone. True: the schedule runs on a gait clock that
    # jumps to the next cycle's first step at a flight's touch-down (at least `touchdown_feet` feet touching once
    # early_touchdown_from of the flight has passed), so the stance lasts `stance` from the actual touch-down and
    # the next lift-off comes that much sooner instead of waiting out the scheduled flight.
    touchdown_reset: bool = flag(False)
    # How many feet on the ground make a touch-down for touchdown_reset (1: the first foot, as the acceleration
    # controller's early stance; 4: every foot).
    touchdown_feet: int = bounded(1, 1, 4, integer=True)
    # s; with touchdown_reset, the clock moves to this long before the next cycle's start instead of onto it (never
    # back): the touch-down's landing (the early touch-down's stance, its heading hold, the jump not yet scored)
    # lasts at least this long before the next jump's stance starts.
    touchdown_hold: float = bounded(0.0, 0.0, 1.0)



@dataclasses.dataclass(frozen=True)
class AccelConfig(Checked):
    """Point-mass acceleration controller (paper, Manually-designed Acceleration Controller)."""

    min_time_left: float = bounded(0.05, 0.002, 0.5)  # s; a_des = (v_liftoff - v) / max(t_left, min_time_left)
    # s; 0: the lift-off velocity's planar part covers the remaining displacement in the scheduled flight (the paper's
    # p / t_swing). > 0: in this flight instead: a push that cannot reach the paper's vertical speed g t_swing / 2
    # flies shorter than scheduled, and the planar speed planned for the schedule then lands short.
    plan_flight: float = bounded(0.0, 0.0, 2.0)
    # m/s; 0: no cap. > 0 (with plan_flight): the planar lift-off speed plan_flight gives is capped at this
    # (direction kept): the long jumps' landings, not their push, are what limits them.
    plan_speed_max: float = bounded(0.0, 0.0, 10.0)
    max_lin_acc: tuple[float, float, float] = bounded((15.0, 15.0, 25.0), 0.1, 200.0, length=3)  # clip, m/s^2
    max_yaw_acc: float = bounded(60.0, 0.1, 1000.0)  # rad/s^2
    # Kinematic bounding box for the predicted lift-off position, relative to the centre of the stance feet.
    box_xy: tuple[float, float] = bounded((0.12, 0.08), 0.0, 0.5, length=2)
    # top below full leg extension (0.385 m): legs keep pushing
    box_z: tuple[float, float] = bounded((0.14, 0.32), 0.05, 0.5, length=2)
    prep_height: float = 0.17  # low-standing preparation pose, m; inside box_z
    prep_kp: float = bounded(100.0, 0.0, 1e4)
    prep_kd: float = bounded(20.0, 0.0, 1e3)
    # False (the paper): a predicted lift-off point outside the box sends ALL axes to the preparation pose. True:
    # the horizontal axes (and yaw) fall back only when the horizontal prediction leaves box_xy, the vertical axis
    # only when the vertical one leaves box_z, so the horizontal push can use the whole stance.
    per_axis_fallback: bool = flag(False)
    # How the predicted lift-off point is judged feasible. "box" (the paper): inside box_xy x box_z around the
    # stance feet's centre. "reach": every stance foot within `reach` x (thigh + calf) of its hip with the trunk
    # at the predicted point, level, and the point at least box_z[0] above the feet (box_xy and box_z's top
    # unused): the push starts as soon as a constant-acceleration push to the lift-off velocity ends inside the
    # legs' workspace, so it spans the whole leg stroke instead of the box's.
    feasibility: str = choice(("box", "reach"), "box")
    # s; the preparation pose's horizontal position is the stance feet's centre minus prep_lean x the desired lift-off
    # velocity (0, the paper: above the centre; > 0 behind it, against the jump; < 0 ahead of it, into the jump).
    prep_lean: float = bounded(0.0, -0.2, 0.2)
    # Fraction of the full leg length (thigh + calf) the "reach" test allows; the knee's joint limit stops the leg at
    # 0.904 of it.
    reach: float = bounded(0.85, 0.3, 0.9)
    # Friction-aware clip of the push (0: off, the paper). > 0: the planar part of the commanded linear acceleration
    # is scaled down to at most friction_clip x (g + a_z), the most a point mass on feet with that friction ratio can
    # be pushed sideways, so the commanded push is one the whole-body controller's friction pyramid can realise and
    # the lift-off prediction (hence the fallback timing) uses the push the feet can deliver.
    friction_clip: float = bounded(0.0, 0.0, 2.0)
    # Push crouch (0: off, the paper's single preparation height). > 0: in the last crouch_time seconds of stance the
    # preparation pose sinks to crouch_height above the feet (0.05 .. prep_height), so the push that follows has a
    # longer leg stroke, while the landing that opens the stance is still absorbed at prep_height (a deep pose over
    # the whole stance costs the jump-turns their success: experiments/RESULTS.md, "push stroke").
    crouch_height: float = bounded(0.0, 0.0, 1.0)
    crouch_time: float = bounded(0.3, 0.0, 2.0)
    # m/s; 0: every jump crouches to crouch_height. > 0: the crouch's depth below prep_height scales with the
    # desired planar lift-off speed, the full crouch_height from crouch_speed up, none for in-place jumps and pure
    # turns: a long jump gets the long stroke, a turn keeps its trunk off the floor.
    crouch_speed: float = bounded(0.0, 0.0, 10.0)
    # Vertical acceleration the push is planned and commanded with, m/s^2 (0: max_lin_acc's z alone, the paper).
    # > 0: the lift-off tracking command's vertical part is clipped to push_acc_z (the preparation-pose fallback,
    # which brakes the landing, keeps max_lin_acc), and the lift-off prediction of the feasibility test uses the
    # clipped command. A push planned at an acceleration the legs cannot sustain over the stroke saturates the knee
    # torques in its second half and ends short of both its velocity and its reach; one planned at what they can
    # sustain starts as early and keeps its force to lift-off (experiments/RESULTS.md, "the controller's caps").
    push_acc_z: float = bounded(0.0, 0.0, 200.0)
    # (m/s^2) per (m/s); with push_acc_z > 0 the vertical clip falls linearly with the trunk's upward speed,
    # max(push_acc_z - push_acc_z_slope * max(v_z, 0), 0) (0: a constant clip). The joints' viscous damping (in the
    # model: 2 N m s/rad at the knee) takes a torque that grows with the joint speed, and the knee's speed per unit of
    # trunk speed grows as the leg extends, so the force the legs have left falls along the stroke: a clip that
    # falls with the speed pushes harder early, where torque is left over, and asks less near lift-off, where a
    # constant clip saturates the knees. The lift-off prediction integrates the same law (exponential approach).
    push_acc_z_slope: float = bounded(0.0, 0.0, 100.0)
    # s; like prep_lean, along the heading frame's lateral axis only, on the lateral part of the desired lift-off
    # velocity (0: off; > 0: the crouch sits against a sideways jump, so the feet start on the jump's side of the
    # hips). A sideways push ends with the feet on the far side of the hips, and swinging them under the hips in
    # flight rolls the trunk the other way (the legs' roll inertia about the abduction joints is comparable to the
    # trunk's): a push that starts on the jump's side ends with the feet nearer their landing point, so the flight
    # swing, and the roll it gives, is shorter (experiments/RESULTS.md, "omni-directional jumps").
    prep_lean_lateral: float = bounded(0.0, -0.2, 0.2)
    # With crouch_speed > 0: the share of the desired lift-off velocity's backward part (heading frame) that counts
    # toward the crouch's depth (1: all of it, the planar speed; 0: a backward jump crouches only for its sideways
    # part). The knees point backward, so a low trunk that moves backward over its feet brings the front calves to
    # the floor (a body contact) before the push ends.
    crouch_backward: float = bounded(1.0, 0.0, 1.0)
    # With crouch_speed > 0: the same for the sideways part (1: all of it; 0: a sideways jump crouches only for its
    # forward or backward part). A sideways push leans the legs over toward the push side, and in a deep crouch the
    # calf or thigh of a leg abducted under the trunk reaches the floor before the push ends.
    crouch_lateral: float = bounded(1.0, 0.0, 1.0)
    # rad/s; with crouch_speed > 0, the crouch's depth scales down linearly with the desired lift-off yaw rate, from
    # the full depth at crouch_yaw_from to none at crouch_yaw (0: off, the depth ignores the turn). A long jump that
    # also turns yaws its trunk over the planted feet while it sinks into the deep crouch, and a calf or thigh
    # reaches the floor before the push ends.
    crouch_yaw: float = bounded(0.0, 0.0, 100.0)
    crouch_yaw_from: float = bounded(0.5, 0.0, 100.0)
    # m; the knee joints' least height above the floor the preparation pose and the crouch keep (0: off). > 0: the
    # pose's height is raised, where it must be, to the lowest level trunk height over the current stance feet at
    # which every knee (by the legs' inverse kinematics) is at least this high. The knees point backward, so a
    # stance foot ahead of its hip folds that leg's knee toward the floor as the trunk sinks: after a landing that
    # leaves the front feet ahead of their hips, a deep crouch puts a front calf on the floor (experiments/RESULTS.md,
    # "knee clearance").
    knee_clearance: float = bounded(0.0, 0.0, 0.2)
    # Centroidal angular momentum feedback (1/s; 0: off, the paper, whose stance command regulates the trunk's attitude
    # and rate alone). > 0: in the last angmom_time seconds of the scheduled stance the body command's angular
    # acceleration gets angmom_gain x (target - the whole robot's locked rate about its centre of mass, I_G^-1 L_G;
    # mjx_jump.centroidal) on the world's horizontal axes (roll, pitch), the target 0 (or the lift-off target,
    # angmom_lateral / angmom_forward). The trunk leaves the ground level and nearly still while the legs, swinging about
    # the planted feet, carry angular momentum; in flight the total is conserved and the trunk takes it once the swing
    # stops the legs (experiments/RESULTS.md, "whole-robot angular momentum at lift-off"). The feedback aims the total,
    # not the trunk's rate, at zero by lift-off, so that the flight has less to hand to the trunk; the WBC realises only
    # part of it, at a cost to the push (same section); alone it stays off. The `versatile` preset uses it with the
    # lift-off roll target below (angmom_lateral) and without the pitch part on forward jumps (angmom_pitch_forward).
    angmom_gain: float = bounded(0.0, 0.0, 1e3)
    # 1/s; the same on the vertical axis, the target the stance command's yaw rate (desired_yaw_rate), so a
    # jump-turn keeps the yaw momentum its turn needs (0: off).
    angmom_gain_yaw: float = bounded(0.0, 0.0, 1e3)
    angmom_time: float = bounded(0.2, 0.002, 2.0)  # s before the scheduled lift-off the feedback starts
    # With angmom_gain (or angmom_gain_yaw) > 0, in the same window: False, the WBC's angular damping (kd_base_ang)
    # still acts on the trunk's own rate, and resists the very trunk rotation that cancels the legs' momentum. True:
    # the body command's angular velocity on those axes is the trunk's rate minus the locked rate's error, so the
    # damping (and the stance legs' joint velocity targets) act on the whole robot's locked rate instead.
    angmom_damping: bool = flag(False)
    # Lift-off momentum target toward the jump's side (rad/s of locked rate per m/s of the desired lift-off velocity;
    # 0: off, the target 0 on roll and pitch). Needs angmom_gain > 0. A sideways push with the feet planted tips the
    # whole robot about its feet toward the jump (the top leads, the feet trail), so it leaves the ground rolling the
    # wrong way for a landing: in flight that conserved roll keeps the feet behind their hips, and the swing's sweep
    # moves them in the world by only a fraction of its extent (experiments/roll_inertia.py). A positive
    # angmom_lateral sets the roll target (heading frame) to angmom_lateral x the desired lift-off velocity's leftward
    # part: the whole robot then leaves rolling so that its feet, below the centre of mass, swing toward the jump's
    # side. angmom_forward does the same on pitch for the forward part (positive: nose-up, carrying the feet
    # forward), backward jumps included.
    angmom_lateral: float = bounded(0.0, -5.0, 5.0)
    angmom_forward: float = bounded(0.0, -5.0, 5.0)
    # With a lift-off momentum target: False, the whole target from the window's start; True, the roll/pitch target
    # grows linearly from 0 at angmom_time before the scheduled lift-off to the full target at lift-off, so the
    # moment that builds it is spread over the push instead of asked for at once.
    angmom_ramp: bool = flag(False)
    # With angmom_gain > 0, in the same window: False, the body command keeps its roll and pitch (the stance action's),
    # so the WBC's attitude PD and the stance legs' joint targets (the IK of the commanded pose, tracked by the
    # motors' joint stiffness) pull the trunk back toward them, against the feedback's angular acceleration. True:
    # the command's roll and pitch are the trunk's current ones, so the rotation the feedback asks for is resisted
    # only by the rate damping (angmom_damping: on the locked rate).
    angmom_free_attitude: bool = flag(False)
    # With angmom_gain > 0: False, the roll/pitch feedback acts on both horizontal axes; True, on the heading frame's
    # roll axis alone (the locked pitch rate is left to the push): a forward push builds nose-up momentum that forward
    # jumps land with, and feedback against it costs the push.
    angmom_roll_only: bool = flag(False)
    # With angmom_gain > 0: the share of the pitch feedback a straight forward jump keeps (1: all of it, the feedback
    # as above; 0: none), blended by the forward part's share of the desired lift-off speed, so that sideways and
    # backward jumps keep all of it (centroidal.pitch_forward_share). A forward push's nose-up momentum is what the
    # longest forward jumps push with; the sideways and backward jumps are the ones a nose-up touch-down topples.
    angmom_pitch_forward: float = bounded(1.0, 0.0, 1.0)
    # Anticipatory lean at lift-off (rad per m/s; 0: off, the paper's level stance command). In flight the whole
    # robot's angular momentum is conserved, so the swing that moves the feet sideways from behind the hips to their
    # landing points on the jump's side turns the light trunk the other way, roughly in proportion to that sweep:
    # a sideways jump leaves level and lands rolled toward its side. With lean_roll > 0 the stance command's roll
    # (heading frame) ends the push at lean_roll x the desired lift-off velocity's leftward part (a left jump leaves
    # with its left side up), so the flight's roll carries the trunk through level and lands it with less roll.
    # lean_pitch_backward > 0 does the same on pitch for the backward part (nose down for a backward jump, which
    # otherwise lands nose-up; forward jumps land level and get no lean). The lean grows linearly over the last
    # lean_time seconds of the scheduled stance (the push; not an early touch-down's landing). The roll lean lands
    # the trunk less rolled but leaves the feet where they were in the world, behind the hips, and the sideways jumps
    # still roll over in the next stance; the pitch lean lands the long backward jumps further from their targets.
    # Both stay off in every preset (experiments/RESULTS.md, "the sideways sweep's roll").
    lean_roll: float = bounded(0.0, -1.0, 1.0)
    lean_pitch_backward: float = bounded(0.0, -1.0, 1.0)
    lean_time: float = bounded(0.15, 0.002, 1.0)
    # Horizontal acceleration within what the stance feet support ("off": the paper's clip alone). "fallback": the
    # preparation-pose PD's horizontal part is clipped on each heading-frame axis so that the point mass's
    # zero-moment point stays within the feet's extent (accel.zmp_limited); "all": the lift-off tracking command's
    # too. A landing whose feet are behind the body (its capture point beyond the support) otherwise gets the PD's
    # full brake toward the pose above the feet, which the ground can give only by tipping the trunk over them.
    zmp_limit: str = choice(("off", "fallback", "all"), "off")
    # Feasibility governor for long jump-turns (m/s; 0: off, every jump is planned at the paper's p / t_swing). > 0:
    # the desired lift-off velocity's planar speed above govern_speed is taken away, in the share w of a jump that
    # also turns: w = 0 up to a lift-off yaw rate of govern_yaw_from, 1 from govern_yaw_full, linear between. A long
    # jump that also turns is what the continuous protocol falls on, in its push (the trunk yaws over planted feet in
    # a deep crouch) and in the next stance (it lands fast and sideways in its new heading); planning it shorter
    # trades landing accuracy for both. A jump slower than govern_speed, or turning less than govern_yaw_from x the
    # flight, is planned exactly as before (experiments/RESULTS.md, "hazard map").
    govern_speed: float = bounded(0.0, 0.0, 10.0)
    govern_yaw_from: float = bounded(1.0, 0.0, 100.0)  # rad/s
    govern_yaw_full: float = bounded(2.0, 0.0, 100.0)  # rad/s
    # The stance's yaw spin-up held back to its last yaw_spin_time seconds before lift-off (s; 0: off, the yaw
    # acceleration and, with desired_yaw_rate "liftoff", the commanded yaw rate act over the whole stance). The feet
    # stay planted through the stance, so every radian the trunk turns before lift-off twists the legs about their
    # feet: a jump-turn that spins up from the stance's start enters its push crouch with the trunk yawed far over
    # its feet, the front leg on the turn's side abducted with its foot forward and under the body, and the crouch
    # lays that leg's calf or thigh on the floor (experiments/RESULTS.md, "a held yaw spin-up"). Held, the stance
    # commands no yaw acceleration and a zero yaw rate (the WBC's damping holds the heading) until yaw_spin_time
    # before lift-off, then tracks the lift-off yaw rate as before; the remaining yaw, and so the lift-off yaw rate,
    # is recomputed every step, so the spin-up asks for what the held heading left. Only a jump whose lift-off yaw
    # rate exceeds yaw_spin_from (rad/s) is held: a straight jump's heading correction is left exactly as it was.
    yaw_spin_time: float = bounded(0.0, 0.0, 2.0)
    yaw_spin_from: float = bounded(0.5, 0.0, 100.0)  # rad/s
    # The stance's commanded downward acceleration held to at most descent_max (m/s^2; 0: off, the acceleration
    # controller's command with max_lin_acc's clip alone), where descent_where says: "crouch" = the push crouch's
    # window only (crouch_time before the scheduled lift-off), "stance" = all of the stance, the landing included. A
    # stiff PD toward a pose far below the trunk (the crouch's start; an early touch-down's landing, whose trunk is
    # still high above a pose taken over feet half-way through their swing) asks for more than free fall, which the
    # stance legs can give only by pulling on the ground: the WBC's QP then trades the commanded acceleration
    # against normal forces below f_min and runs out of iterations. A value below g (e.g. g - 1.8) keeps the command
    # one the feet can give by pushing less; only where the command would sink faster is it changed.
    descent_max: float = bounded(0.0, 0.0, 9.81)
    descent_where: str = choice(("crouch", "stance"), "crouch")

    def validate(self) -> "AccelConfig":
        n = type(self).__name__
        super().validate()
        if self.box_z[0] >= self.box_z[1]:
            raise ConfigError(f"{n}.box_z = {self.box_z}: lower bound must be below upper bound")
        _check(n, "prep_height", self.prep_height, self.box_z[0], self.box_z[1])
        if self.crouch_height != 0.0:
            _check(n, "crouch_height", self.crouch_height, 0.05, self.prep_height)
        if self.angmom_damping and self.angmom_gain <= 0.0 and self.angmom_gain_yaw <= 0.0:
            raise ConfigError(f"{n}.angmom_damping = True: needs angmom_gain > 0 or angmom_gain_yaw > 0")
        for field in ("angmom_lateral", "angmom_forward"):
            if getattr(self, field) != 0.0 and self.angmom_gain <= 0.0:
                raise ConfigError(f"{n}.{field} = {getattr(self, field)}: needs angmom_gain > 0 (the roll/pitch "
                                  f"feedback it sets the target of)")
        if self.angmom_roll_only and self.angmom_gain <= 0.0:
            raise ConfigError(f"{n}.angmom_roll_only = True: needs angmom_gain > 0")
        if self.angmom_pitch_forward != 1.0 and self.angmom_gain <= 0.0:
            raise ConfigError(f"{n}.angmom_pitch_forward = {self.angmom_pitch_forward}: needs angmom_gain > 0")
        if self.angmom_free_attitude and self.angmom_gain <= 0.0:
            raise ConfigError(f"{n}.angmom_free_attitude = True: needs angmom_gain > 0")
        if self.angmom_ramp and self.angmom_lateral == 0.0 and self.angmom_forward == 0.0:
            raise ConfigError(f"{n}.angmom_ramp = True: needs angmom_lateral or angmom_forward != 0 (a target to ramp)")
        if self.crouch_yaw > 0.0 and (self.crouch_speed <= 0.0 or self.crouch_height <= 0.0):
            raise ConfigError(f"{n}.crouch_yaw = {self.crouch_yaw}: needs crouch_height > 0 and crouch_speed > 0 (the "
                              f"depth it scales)")
        if self.crouch_yaw > 0.0 and self.crouch_yaw <= self.crouch_yaw_from:
            raise ConfigError(f"{n}.crouch_yaw = {self.crouch_yaw}: must be above crouch_yaw_from = "
                              f"{self.crouch_yaw_from}")
        if self.govern_speed > 0.0 and self.govern_yaw_full <= self.govern_yaw_from:
            raise ConfigError(f"{n}.govern_yaw_full = {self.govern_yaw_full}: must be above govern_yaw_from = "
                              f"{self.govern_yaw_from}")
        if self.descent_max > 0.0 and self.descent_where == "crouch" and self.crouch_height <= 0.0:
            raise ConfigError(f"{n}.descent_max = {self.descent_max} with descent_where = \"crouch\": needs "
                              f"crouch_height > 0 (the crouch it limits)")
        if self.push_acc_z_slope > 0.0 and self.push_acc_z <= 0.0:
            raise ConfigError(f"{n}.push_acc_z_slope = {self.push_acc_z_slope}: needs push_acc_z > 0 (the clip at rest)")
        return self


@dataclasses.dataclass(frozen=True)
class SwingConfig(Checked):
    """Raibert-heuristic foot placement and the swing trajectory (trunk yaw frame)."""

    landing_height: float = bounded(0.30, 0.15, 0.36)  # hip height above the feet planned for touch-down, m
    raibert_time: float = bounded(0.08, 0.0, 1.0)  # s; neutral foot offset v * raibert_time (swing.raibert_landing)
    raibert_gain: float = bounded(0.05, 0.0, 1.0)  # s; foot offset k (v - v_des) on top of the neutral offset
    clearance: float = bounded(0.04, 0.0, 0.15)  # extra retraction of the foot at mid-flight, m
    reach_fraction: float = bounded(0.6, 0.1, 1.0)  # the foot reaches its landing point after this fraction
    # Fraction of the trunk's roll/pitch the swing trajectory compensates (see swing.swing_frame): 1 keeps the
    # swing feet fixed in the yaw frame, 0 (default) moves them rigidly with the trunk, which keeps the light trunk
    # from taking the legs' angular momentum in flight.
    attitude_compensation: float = bounded(0.0, 0.0, 1.0)
    # False: the Raibert offset reads the base velocity in the swing frame, vertical part included, so a trunk that
    # rolls or pitches in flight turns its falling speed into a sideways or fore-aft foot offset; the feet swing
    # toward it, the legs' reaction rolls the trunk further, and the offset grows with the fall. True: it reads the
    # velocity's horizontal part only (heading frame, vertical zeroed, then into the swing frame).
    raibert_horizontal: bool = flag(False)
    # False (the paper's swing): in flight the trunk takes whatever angular momentum the legs' motion relative to it
    # leaves it; the legs are heavier than the trunk about the roll axis, so a swing that moves the feet sideways
    # under the trunk turns the trunk nearly as far the other way. True: while no foot is in contact in the flight,
    # the swing feet's targets are turned about the robot's centre of mass by a counter-rotation chosen each step so
    # that, the whole robot's angular momentum being conserved, the joint rates of the targets leave the trunk
    # turning toward the body command's attitude (level in flight; the landing target's heading on yaw): the legs
    # carry the momentum instead of the trunk (swing.flight_attitude). By the same conservation the feet then cannot
    # make the swing's sideways or fore-aft sweep to their Raibert points, and the landings that follow fail more
    # often, so it stays off in every preset (experiments/RESULTS.md, "flight attitude through the legs").
    flight_attitude: bool = flag(False)
    flight_attitude_kp: float = bounded(10.0, 0.0, 200.0)  # 1/s: the trunk's commanded rate per rad of error
    flight_attitude_max: float = bounded(0.5, 0.01, 1.0)  # rad: the counter-rotation's bound on each axis
    # Per trunk axis (roll, pitch, yaw), the share of the trunk's rotation the legs take: the trunk's rate is
    # commanded to (1 - share) x the rate the swing alone would leave it + share x the attitude feedback; 0: the axis
    # is free (no counter-rotation about it).
    flight_attitude_share: tuple[float, float, float] = bounded((1.0, 1.0, 0.0), 0.0, 1.0, length=3)
    # False: the swing is timed to the scheduled flight (GaitConfig.swing). True: to the flight predicted at lift-off
    # (swing.predicted_flight: the ballistic time for the trunk to come back down to landing_height, clipped to
    # [min_flight, GaitConfig.swing]). Flights shorter than scheduled otherwise touch down with the feet still on
    # their way to the landing points and retracted by the mid-swing clearance.
    flight_timing: bool = flag(False)
    min_flight: float = bounded(0.15, 0.05, 2.0)  # s, the shortest predicted flight (flight_timing)
    # Scale of the Raibert offset's sideways part (swing frame y) in the landing points (1: Raibert's rule). The
    # swing's sideways sweep, from feet trailing the hips at lift-off to their landing points, rolls the trunk the
    # other way in flight (the whole robot's angular momentum is conserved and the legs outweigh the trunk about the
    # roll axis): below 1 the feet land nearer under the hips and the trunk rolls less, but the feet then land
    # further behind the hips in the world, where they cannot brake the sideways landing; above 1 the other way
    # (experiments/RESULTS.md, "the sideways sweep's roll").
    raibert_lateral_scale: float = bounded(1.0, 0.0, 2.0)
    # Capture-point landing, per swing-frame axis (forward, lateral; 0: off, Raibert's offset alone). c > 0 blends
    # the landing offset toward the capture point of the landing velocity, (1 - c) x Raibert's + c x v /
    # sqrt(g / landing_height), clipped to +-capture_max (m) (swing.capture_offset): feet that land short of the
    # capture point leave the stance no brake that does not tip the trunk over them, and a fast sideways landing
    # with Raibert's short offset lands them even behind their hips (the flight's roll).
    capture_gain: tuple[float, float] = bounded((0.0, 0.0), 0.0, 1.0, length=2)
    capture_max: float = bounded(0.15, 0.0, 0.25)
    # m; the farthest a foot's landing point may move past its own hip toward the body's midline (1: off, every foot
    # takes the same sideways offset). A sideways landing's offset carries the far side's feet under the rolled
    # trunk, and their steep legs put a calf on the floor (swing.inward_clip).
    inward_max: float = bounded(1.0, 0.0, 1.0)



@dataclasses.dataclass(frozen=True)
class TaskSpaceConfig(Checked):
    """The space of jump tasks (dx, dy, dyaw) an episode's jumps are drawn from (mjx_jump.tasks.sample).

    Per episode: with probability `fixed_sequence_prob` the env's configured `tasks` (default: the paper's
    sequence), else one independent draw per jump: in place with probability `in_place_fraction`, a pure turn
    (in place, yaw uniform in +-max_yaw) with probability `turn_fraction`, otherwise a jump in a uniformly random
    direction of the heading frame, its distance uniform in the `distance` interval and its yaw uniform in
    +-max_yaw (0 unless `turn_while_moving`). `enabled` False: the env keeps its configured sequence.
    """

    enabled: bool = flag(False)
    distance: tuple[float, float] = interval(0.0, 2.0, (0.0, 1.0))  # m, (shortest, longest) moving jump
    max_yaw: float = bounded(math.pi / 2, 0.0, 3.2)  # rad per jump
    turn_while_moving: bool = flag(True)
    fixed_sequence_prob: float = bounded(0.0, 0.0, 1.0)
    in_place_fraction: float = bounded(0.0, 0.0, 1.0)
    turn_fraction: float = bounded(0.0, 0.0, 1.0)

    def relations(self):
        share = self.in_place_fraction + self.turn_fraction
        return ((self.distance is not None, "distance = None: must be a (shortest, longest) pair in metres"),
                (share <= 1.0, f"in_place_fraction + turn_fraction = {share:g}: must be at most 1"))


@dataclasses.dataclass(frozen=True)
class EnvConfig(Checked):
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
    use_controller: bool = flag(True)  # False: the action is the whole 6-D stance command (policy-only ablation)
    # Stance body command's desired yaw rate (roll/pitch rates stay 0). "zero", the paper's interface: the WBC's
    # task-space PD (kd_base_ang) and the stance legs' joint velocity targets (IK of the body velocity) both damp a
    # commanded turn. "current": the current yaw rate, as the desired linear velocity is the current one (no yaw
    # damping at all). "liftoff": the acceleration controller's lift-off yaw rate (damping toward the turn it
    # asks for; in non-turning jumps that is ~0, as in the paper). Measured in experiments/turn_limit.py.
    desired_yaw_rate: str = choice(("zero", "current", "liftoff"), "zero")
    # False (the paper): the stance command's yaw is the current one, so nothing holds the heading. True: while
    # feet are down before the scheduled stance (an early touch-down, the landing of a flight shorter than the
    # schedule's), the command's yaw is the landing target's and its yaw rate 0, so the WBC's yaw PD
    # (kp_base_ang, kd_base_ang) resists the yaw moment of a landing that is not level (one rear foot first).
    landing_yaw_hold: bool = flag(False)
    # rad; 0: the hold commands the landing target's yaw. > 0 (needs landing_yaw_hold): the current yaw plus the
    # remaining yaw clipped to +-landing_yaw_hold_max, so the WBC's yaw PD turns the trunk on the ground at most
    # at kp_base_ang z * max / kd_base_ang z: a short flight that leaves much of a jump-turn to the ground does
    # not twist the trunk over its planted feet at the PD's full stiffness (controller.held_heading).
    landing_yaw_hold_max: float = bounded(0.0, 0.0, 3.2)
    # False: the hold sets the body command's yaw, so the stance legs' joint targets (IK of the commanded pose, which
    # the motors track with their joint stiffness) are those of a trunk at the held heading, and the motors twist
    # the trunk over its planted feet toward it. True (needs landing_yaw_hold): the command's yaw stays the current
    # one and the heading error enters the WBC's commanded yaw acceleration (kp_base_ang z x error) instead: the
    # same task-space PD, without the joint-space twist (controller.landing_yaw_hold_feedforward).
    landing_yaw_hold_feedforward: bool = flag(False)
    # (rad/s^2) per rad; with landing_yaw_hold_feedforward, the gain on the held heading's error (0: kp_base_ang z,
    # the WBC's own yaw stiffness).
    landing_yaw_hold_kp: float = bounded(0.0, 0.0, 1e4)
    # rad; with landing_yaw_hold_feedforward, heading errors up to this go through the command's yaw (the joint
    # targets, as without the feed-forward), errors beyond twice it through the yaw acceleration alone, blended
    # linearly between (0: the yaw acceleration alone). A small drift is then corrected as by the plain hold, a
    # large unfinished turn without the joint-space twist.
    landing_yaw_hold_pose_below: float = bounded(0.0, 0.0, 1.6)
    # rad; with landing_yaw_hold_feedforward, 0: every jump's hold is the feed-forward one. > 0: only a jump whose
    # commanded yaw (its target's heading minus its start's) is at least this in magnitude holds through the yaw
    # acceleration; the others keep the plain hold, which corrects the heading drift of jumps that ask for no turn
    # through the joint targets, while a large turn's unfinished yaw is left to the task-space PD alone
    # (controller.feedforward_share).
    landing_yaw_hold_feedforward_from: float = bounded(0.0, 0.0, 3.2)
    # False: a step at landing_yaw_hold_feedforward_from. True (needs it > 0): the feed-forward hold's share grows
    # linearly with |commanded yaw| from none at 0 to all at the threshold, the plain hold's shrinking with it.
    landing_yaw_hold_feedforward_ramp: bool = flag(False)
    # "stance": the action drives the stance controller (residual / policy-only). "e2e": end-to-end baseline,
    # the action is 12 joint position targets (stand pose + e2e_scale * action) at e2e_rate_hz through the
    # motors' PD loop (feed-forward torque 0), no acceleration/swing/whole-body controller.
    control: str = choice(("stance", "e2e"), "stance")
    e2e_rate_hz: float = 50.0  # Hz, dividing the control rate
    e2e_scale: float = bounded(0.5, 0.0, 3.0)  # rad
    # Residual/command scale: action in [-1, 1]^6 times this = (ax, ay, az [m/s^2], yaw acc [rad/s^2], roll, pitch [rad])
    action_scale: tuple[float, ...] = bounded((5.0, 5.0, 5.0, 10.0, 0.2, 0.2), 0.0, 100.0, length=6)
    init_height: float = bounded(0.27, 0.18, 0.34)
    init_joint_noise: float = bounded(0.05, 0.0, 0.3)  # rad, uniform per joint at reset
    init_yaw_range: float = bounded(3.14159, 0.0, 3.2)  # rad, uniform initial heading
    # Reward (paper): alive 4, w_p 1, w_o 5, w_c 0.4.
    alive_bonus: float = bounded(4.0, 0.0, 100.0)
    w_position: float = bounded(1.0, 0.0, 100.0)
    w_orientation: float = bounded(5.0, 0.0, 100.0)
    w_contact: float = bounded(0.4, 0.0, 100.0)
    # Ours beyond the paper: a heading term, w_y * -(target yaw - yaw)^2. The paper's reward has none, so a policy
    # trained on jump-turns is scored on where it lands but not on which way it faces; unnormalised, so 0.1 rad of
    # heading costs what 0.1 m costs on a 1 m jump, as in the accuracy definition's tolerances.
    w_yaw: float = bounded(0.0, 0.0, 100.0)
    min_jump_distance: float = bounded(0.2, 0.01, 2.0)  # m; normaliser of the position term for short (in-place) jumps
    # Ours beyond the paper: a landing term, paid once per jump at the step that scores it (the next cycle's start),
    # w_landing * -(landing error^2 / D + yaw error^2), D as in the position term (`env.landing_term`). The position
    # term scores the trunk against the current jump's target, which moves on to the next jump's at that same step,
    # so a jump's landing error enters the paper's return only through the end of its own flight, a small share of
    # a return made mostly of the alive bonus: a residual trained on it lands the long jumps short to fall less, and
    # a larger w_position trades the other way, falling more (experiments/RESULTS.md, "a five-times position
    # weight"). This term scores the landing itself.
    w_landing: float = bounded(0.0, 0.0, 1e5)
    # Early termination (paper).
    min_height: float = bounded(0.08, 0.0, 0.3)
    min_upright: float = bounded(0.6, -1.0, 1.0)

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
        super().validate()
        _check(n, "e2e_rate_hz", self.e2e_rate_hz, 1.0, 1.0 / self.stack.sim.timestep)
        k = 1.0 / (self.e2e_rate_hz * self.stack.sim.timestep)
        if abs(k - round(k)) > 1e-6:
            raise ConfigError(f"{n}.e2e_rate_hz = {self.e2e_rate_hz}: must divide the {1 / self.stack.sim.timestep:g} Hz "
                              f"control rate")
        if self.landing_yaw_hold_max > 0.0 and not self.landing_yaw_hold:
            raise ConfigError(f"{n}.landing_yaw_hold_max = {self.landing_yaw_hold_max}: needs landing_yaw_hold = True")
        if self.landing_yaw_hold_feedforward and not self.landing_yaw_hold:
            raise ConfigError(f"{n}.landing_yaw_hold_feedforward = True: needs landing_yaw_hold = True")
        if self.landing_yaw_hold_pose_below > 0.0 and not self.landing_yaw_hold_feedforward:
            raise ConfigError(f"{n}.landing_yaw_hold_pose_below = {self.landing_yaw_hold_pose_below}: needs "
                              f"landing_yaw_hold_feedforward")
        if self.landing_yaw_hold_kp > 0.0 and not self.landing_yaw_hold_feedforward:
            raise ConfigError(f"{n}.landing_yaw_hold_kp = {self.landing_yaw_hold_kp}: needs landing_yaw_hold_feedforward")
        if self.landing_yaw_hold_feedforward_from > 0.0 and not self.landing_yaw_hold_feedforward:
            raise ConfigError(f"{n}.landing_yaw_hold_feedforward_from = {self.landing_yaw_hold_feedforward_from}: needs "
                              f"landing_yaw_hold_feedforward")
        if self.landing_yaw_hold_feedforward_ramp and self.landing_yaw_hold_feedforward_from <= 0.0:
            raise ConfigError(f"{n}.landing_yaw_hold_feedforward_ramp = True: needs landing_yaw_hold_feedforward_from > 0")
        if self.swing.flight_timing and self.swing.min_flight > self.gait.swing:
            raise ConfigError(f"{n}.swing.min_flight = {self.swing.min_flight}: must be at most gait.swing = "
                              f"{self.gait.swing} (the predicted flight is clipped to [min_flight, gait.swing])")
        if self.gait.touchdown_hold > 0.0 and not self.gait.touchdown_reset:
            raise ConfigError(f"{n}.gait.touchdown_hold = {self.gait.touchdown_hold}: needs gait.touchdown_reset = True")
        if self.gait.touchdown_feet != 1 and not self.gait.touchdown_reset:
            raise ConfigError(f"{n}.gait.touchdown_feet = {self.gait.touchdown_feet}: needs gait.touchdown_reset = True")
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
    # lift-off yaw rate instead of 0, so the trunk keeps turning through the flight (larger turns per jump, same
    # forward jumps: experiments/RESULTS.md, experiments/turn_limit.py).
    "residual_plus": EnvConfig(desired_yaw_rate="liftoff"),
    # Ours beyond the paper, for versatile jumps: residual_plus with the acceleration controller's push over the
    # legs' whole stroke (feasibility "reach" with a little more of the leg's length, per-axis fallback) instead of
    # the end of stance that the paper's box leaves it, a deeper crouch for the push late in stance (a longer
    # stroke; the landing is still absorbed at the paper's height), the WBC's friction pyramid closer to the floor's
    # (experiments/RESULTS.md, "maximum forward distance" and "push stroke"; experiments/push_diagnosis.py), and
    # training on the whole task space (any direction up to
    # 1 m, +-90 deg of yaw per jump; a fifth of the episodes the paper's fixed sequence so Table 1 stays covered,
    # some in-place jumps and pure turns on their own). The task space only changes `reset(rng)` without tasks.
    # The push is planned at a vertical acceleration the legs sustain to lift-off (push_acc_z), the crouch is tracked
    # stiffly enough to reach its depth before the push (prep_kp/kd), and the feet land closer under the hips
    # (raibert_time), so the faster landings do not fold the rear calves onto the floor; the WBC's QP weighs the
    # base's angular acceleration 10x its linear one (w_base_ang), so where the torque limits bind near lift-off it
    # gives up push before attitude ("the controller's caps"). The push crouch goes deeper (more stroke at a bent
    # knee, where the knees' speed still leaves them torque beyond their own damping) in proportion to the planar
    # lift-off speed, so in-place jumps and pure turns keep prep_height and their trunk off the floor
    # (crouch_speed), and an early touch-down holds the landing target's heading (landing_yaw_hold) against the
    # yaw moment of a nose-up landing (experiments/RESULTS.md, "the controller's caps"). A backward jump's own part
    # does not deepen the crouch (crouch_backward 0): the knees point backward, and a low trunk moving backward over
    # its feet brings the front calves to the floor (experiments/RESULTS.md, "omni-directional jumps"). The
    # feed-forward landing hold (landing_yaw_hold_feedforward) lands the largest turns, but on jumps without a turn
    # it costs the medium sideways ones their yaw accuracy (RESULTS, "the two session-12 proposals together"), so
    # it holds only jumps asked to turn by more than 0.8 rad (landing_yaw_hold_feedforward_from; RESULTS, "the
    # feed-forward landing hold for large turns only"): jumps asked to turn less land as before. The reward
    # adds a heading term (w_yaw), since the task space asks for turns the paper's reward does not score. A
    # jump-turn's yaw spin-up waits for the push's last 0.15 s (yaw_spin_time): turning the trunk over four planted
    # feet through the whole stance swings the turn side's front foot forward and under the body, and that leg's
    # calf then touches the floor in the crouch (RESULTS, "why the versatile controller falls while pushing").
    # The push's end steers the whole robot's angular momentum (angmom_gain): level on pitch except for forward jumps
    # (angmom_pitch_forward 0), whose nose-up momentum is part of their push, and on roll toward the jump's side
    # (angmom_lateral), so that the legs, below the centre of mass, leave the ground swinging toward the landing and
    # the flight's sideways sweep no longer rolls the trunk onto its travel side's rear foot; the swing places the
    # feet halfway from Raibert's point to the landing velocity's capture point sideways (capture_gain), so the
    # stance that follows can brake the landing without tipping over its feet (RESULTS, "a lift-off roll target
    # and a capture-point landing"). The crouch stops where a stance knee would come within 2 cm of the floor
    # (knee_clearance): a landing that leaves the front feet ahead of their hips otherwise kneels on a front calf in
    # the deep crouch of the next push (RESULTS, "knee clearance"). A sideways landing's offset stops 2 cm past
    # each foot's own hip toward the midline (inward_max): with the capture offset the far side's feet otherwise
    # sweep across under the body, which rolls the trunk toward the travel in flight, and land last on steep legs
    # that put a calf on the floor as the trunk rolls back over them (RESULTS, "the inward clip on the preset with
    # the knee clearance"). The filter weighs a foot's leg odometry as a 0.5 m/s measurement (foot_velocity_noise,
    # the paper's filter 0.05): a landing foot keeps sliding and rolling well after its touch-down, and
    # a filter that trusts it at 0.05 m/s follows it, so a rolled landing on one foot snaps the velocity estimate
    # toward rest and the stance commands a trunk that is still falling fast down onto a front calf (RESULTS, "the
    # landing's velocity estimate" and "falls against reach").
    "versatile": EnvConfig(desired_yaw_rate="liftoff", landing_yaw_hold=True, landing_yaw_hold_feedforward=True,
                           landing_yaw_hold_feedforward_from=0.8, w_yaw=1.0,
                           accel=AccelConfig(feasibility="reach", per_axis_fallback=True, reach=0.88,
                                             box_z=(0.05, 0.32), crouch_height=0.06, crouch_time=0.3,
                                             crouch_speed=2.0, crouch_backward=0.0, push_acc_z=12.0, prep_kp=200.0,
                                             prep_kd=28.0, yaw_spin_time=0.15, angmom_gain=50.0,
                                             angmom_lateral=3.0, angmom_pitch_forward=0.0, knee_clearance=0.02),
                           swing=SwingConfig(raibert_time=0.05, capture_gain=(0.0, 0.5), inward_max=0.02),
                           stack=StackConfig(wbc=WBCConfig(friction_coef=0.7, w_base_ang=10.0),
                                             estimator=EstimatorConfig(foot_velocity_noise=0.5)),
                           task_space=TaskSpaceConfig(enabled=True, fixed_sequence_prob=0.2, in_place_fraction=0.1,
                                                      turn_fraction=0.2)),
}


# The controller a user gets from the evaluation CLIs when naming no preset: ours beyond the paper. The paper's
# controller, for the reproduction, stays one --preset away.
DEFAULT_CONTROLLER_PRESET, PAPER_CONTROLLER_PRESET = "versatile", "controller_only"


def env_preset(name: str = "residual", **overrides) -> EnvConfig:
    if name not in ENV_PRESETS:
        raise ConfigError(f"env preset {name!r} unknown; allowed: {sorted(ENV_PRESETS)}")
    return replace(ENV_PRESETS[name], **overrides).validate()


# The config round-trip (JSON for run directories, checkpoints and reports; --set overrides for every CLI) is generic
# over declared dataclasses (mjx_jump.fields); from_json binds it to EnvConfig and the stored defaults.

def from_json(data, base=None):
    """The config `to_json` stored (config.json, checkpoints, reports) on `base` (default EnvConfig()): lists ->
    tuples, repo-relative asset paths -> absolute. A field missing from `data` keeps `base`'s value (stored by an
    older version), except the EnvConfig fields in STORED_DEFAULTS, whose default changed since: they get the value
    they had before. Unknown fields raise ConfigError."""
    base = EnvConfig() if base is None else base
    return fields.from_json(data, base, STORED_DEFAULTS if isinstance(base, EnvConfig) else {})
