"""The hand-designed jumping controller: gait contact, acceleration controller + residual, stance command, swing."""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from mjx_jump import accel, centroidal, gait, kinematics, swing
from mjx_jump.config import AccelConfig, EnvConfig
from mjx_jump.robot import quat_to_rot, rot_to_rpy, rot_z, wrap_angle
from mjx_jump.stack import StackInput
from mjx_jump.wbc import BodyCommand, RobotView

# Pure functions of (ControllerState, RobotView, GaitPhase, target, action): the env calls them at 500 Hz inside
# its jitted step, and a single-robot real-time loop can call the same ones on its own sensed view.


@struct.dataclass
class ControllerState:
    """What the controller carries from one step to the next."""

    liftoff_feet: jax.Array | None = None  # (4, 3) feet at the last lift-off, swing frame (stance control)
    # (3,) the swing legs' counter-rotation of this flight (swing.flight_attitude; None unless swing.flight_attitude)
    flight_rotation: jax.Array | None = None
    flight_time: jax.Array | None = None  # () the flight predicted at the last lift-off (SwingConfig.flight_timing)
    joint_target: jax.Array | None = None  # (12,) the held joint target (end-to-end baseline)


def stance_command(desired_yaw_rate: str, base_pos, base_vel, rpy, act6, yaw_rate, liftoff_yaw_rate,
                   in_stance) -> BodyCommand:
    """The WBC's body command from the 6-D stance action [ax, ay, az, yaw_acc, roll, pitch] (paper, Interface
    with Stance Controller): 4 accelerations and roll/pitch from the action; pose and linear velocity = current;
    roll/pitch accelerations 0; angular velocity 0 (the paper), except the yaw rate with desired_yaw_rate
    "current" (the current yaw rate) or "liftoff" (the acceleration controller's lift-off yaw rate) in stance."""
    w_z = {"zero": 0.0, "current": yaw_rate, "liftoff": liftoff_yaw_rate}[desired_yaw_rate]
    w_des = jnp.zeros(3).at[2].set(jnp.where(in_stance, w_z, 0.0))
    return BodyCommand(pos=base_pos, rpy=jnp.array([act6[4], act6[5], rpy[2]]), lin_vel=base_vel, ang_vel=w_des,
                       lin_acc=act6[0:3], ang_acc=jnp.array([0.0, 0.0, act6[3]]))


def held_heading(target_yaw, yaw, max_error: float = 0.0):
    """The heading the landing hold commands: the landing target's, or with max_error > 0 (static;
    EnvConfig.landing_yaw_hold_max) the current heading plus the remaining yaw clipped to +-max_error. The WBC's
    yaw PD then turns the trunk at most kp * max_error / kd on the ground: a landing that leaves much of a turn to
    do finishes it at that rate instead of twisting the trunk over the planted feet at the PD's full stiffness."""
    if max_error <= 0.0:
        return target_yaw
    return yaw + jnp.clip(wrap_angle(target_yaw - yaw), -max_error, max_error)


def landing_yaw_hold(cmd: BodyCommand, target_yaw, early, max_error: float = 0.0) -> BodyCommand:
    """The body command with, where `early` (feet down before the scheduled stance), the held heading
    (`held_heading`: the landing target's yaw, or with max_error > 0 the current one plus at most max_error toward
    it) and zero yaw rate (EnvConfig.landing_yaw_hold); unchanged elsewhere."""
    rpy = cmd.rpy.at[2].set(jnp.where(early, held_heading(target_yaw, cmd.rpy[2], max_error), cmd.rpy[2]))
    ang_vel = cmd.ang_vel.at[2].set(jnp.where(early, 0.0, cmd.ang_vel[2]))
    return cmd.replace(rpy=rpy, ang_vel=ang_vel)


def landing_yaw_hold_feedforward(cmd: BodyCommand, target_yaw, early, kp: float, max_error: float = 0.0,
                                 pose_below: float = 0.0) -> BodyCommand:
    """`landing_yaw_hold` through the WBC's task space alone (EnvConfig.landing_yaw_hold_feedforward): where
    `early`, zero yaw rate and kp x (held heading - current heading) added to the commanded yaw acceleration, with
    the command's yaw left at the current heading. The WBC's yaw PD then acts as in `landing_yaw_hold`, but the
    stance legs' joint targets (the IK of the commanded pose, tracked by the motors' joint stiffness) stay those of
    the current heading: the motors do not twist the trunk over its planted feet toward the held heading.

    pose_below > 0 (static; EnvConfig.landing_yaw_hold_pose_below): errors up to pose_below go through the
    command's yaw as in `landing_yaw_hold` (the joint targets then correct a small drift), errors beyond
    2 x pose_below through the yaw acceleration alone, with a linear blend between (no jump in the joint targets)."""
    err = wrap_angle(held_heading(target_yaw, cmd.rpy[2], max_error) - cmd.rpy[2])
    w = 0.0
    if pose_below > 0.0:
        w = jnp.clip(2.0 - jnp.abs(err) / pose_below, 0.0, 1.0)
    rpy = cmd.rpy.at[2].add(jnp.where(early, w * err, 0.0))
    ang_acc = cmd.ang_acc.at[2].add(jnp.where(early, (1.0 - w) * kp * err, 0.0))
    ang_vel = cmd.ang_vel.at[2].set(jnp.where(early, 0.0, cmd.ang_vel[2]))
    return cmd.replace(rpy=rpy, ang_acc=ang_acc, ang_vel=ang_vel)


def feedforward_share(commanded_yaw, threshold: float, ramp: bool = False):
    """The feed-forward landing hold's share (0..1) for a jump commanding `commanded_yaw` (rad; traced), with
    threshold > 0 (static; EnvConfig.landing_yaw_hold_feedforward_from): 1 where |commanded_yaw| >= threshold, else 0;
    with `ramp` (static; EnvConfig.landing_yaw_hold_feedforward_ramp) |commanded_yaw| / threshold clipped to 1, so the
    hold changes continuously with the jump's turn."""
    mag = jnp.abs(wrap_angle(commanded_yaw))
    if ramp:
        return jnp.clip(mag / threshold, 0.0, 1.0)
    return (mag >= threshold).astype(jnp.result_type(float))


def blend_landing_holds(plain: BodyCommand, feedforward: BodyCommand, share) -> BodyCommand:
    """The plain hold's command (`landing_yaw_hold`) where share <= 0, the feed-forward one's
    (`landing_yaw_hold_feedforward`) where share >= 1, each exactly; in between, both holds' heading corrections
    scaled by their shares: the command's yaw moved (1 - share) of the way from the feed-forward's (current) yaw to
    the plain's held heading (on the short way round), the yaw acceleration share x the feed-forward's. The two
    commands must come from the same unheld command (their yaw rates agree)."""
    yaw = feedforward.rpy[2] + (1.0 - share) * wrap_angle(plain.rpy[2] - feedforward.rpy[2])
    mixed = feedforward.replace(rpy=feedforward.rpy.at[2].set(yaw),
                                ang_acc=plain.ang_acc + share * (feedforward.ang_acc - plain.ang_acc))
    pick = lambda p, f, m: jnp.where(share <= 0.0, p, jnp.where(share >= 1.0, f, m))
    return jax.tree.map(pick, plain, feedforward, mixed)


def momentum_command(cfg: AccelConfig, cmd: BodyCommand, view: RobotView, active, v_xy=None, ramp=1.0) -> BodyCommand:
    """The body command with, where `active`, the centroidal angular momentum feedback added to its angular
    acceleration (AccelConfig.angmom_gain, angmom_gain_yaw): gain x (target - the whole robot's locked rate,
    centroidal.locked_rate), the target on yaw the command's own yaw rate, on roll and pitch 0 or, with
    cfg.angmom_lateral / angmom_forward, `centroidal.liftoff_target` of the desired lift-off velocity v_xy (world,
    (2,)) times `ramp` (the window's ramp, cfg.angmom_ramp). With cfg.angmom_pitch_forward < 1 the pitch part of
    the horizontal feedback is scaled down on forward jumps (centroidal.pitch_forward_share); with
    cfg.angmom_roll_only it is kept on the heading's roll axis alone; with cfg.angmom_damping, on the axes with a
    gain, the command's angular velocity is the trunk's rate minus the locked rate's error (the WBC's rate damping
    then acts on the locked rate); with cfg.angmom_free_attitude the command's roll and pitch are the trunk's current
    ones. The locked rate is computed from the controller's view alone: the WBC's mass matrix and the estimated base and joint velocity."""
    qvel = jnp.concatenate([view.base_vel, view.gyro, view.qd])
    rate = centroidal.locked_rate(view.mass_matrix, view.base_quat, qvel)
    gain = jnp.array([cfg.angmom_gain, cfg.angmom_gain, cfg.angmom_gain_yaw])
    target = jnp.zeros(3).at[2].set(cmd.ang_vel[2])
    R = quat_to_rot(view.base_quat)
    heading = jnp.arctan2(R[1, 0], R[0, 0])
    if cfg.angmom_lateral != 0.0 or cfg.angmom_forward != 0.0:  # static config
        if v_xy is None:
            raise ValueError("AccelConfig.angmom_lateral / angmom_forward need the desired lift-off velocity (v_xy)")
        target = target.at[0:2].set(ramp * centroidal.liftoff_target(cfg.angmom_lateral, cfg.angmom_forward,
                                                                       v_xy, heading))
    acc = centroidal.momentum_feedback(gain, rate, target)
    if cfg.angmom_pitch_forward != 1.0:  # static config: a forward jump keeps that share of the pitch feedback
        if v_xy is None:
            raise ValueError("AccelConfig.angmom_pitch_forward needs the desired lift-off velocity (v_xy)")
        acc = acc.at[0:2].set(centroidal.pitch_forward_share(cfg.angmom_pitch_forward, acc[0:2], v_xy, heading))
    if cfg.angmom_roll_only:  # static config: the horizontal part projected on the heading's forward (roll) axis
        fwd = jnp.stack([jnp.cos(heading), jnp.sin(heading)])
        acc = acc.at[0:2].set(fwd * jnp.dot(fwd, acc[0:2]))
    cmd = cmd.replace(ang_acc=cmd.ang_acc + jnp.where(active, acc, 0.0))
    if cfg.angmom_free_attitude:  # static config
        cmd = cmd.replace(rpy=jnp.where(active, cmd.rpy.at[0:2].set(rot_to_rpy(R)[0:2]), cmd.rpy))
    if cfg.angmom_damping:  # static config
        trunk_rate = R @ view.gyro
        ang_vel = jnp.where(active & (gain > 0.0), trunk_rate - (rate - target), cmd.ang_vel)
        cmd = cmd.replace(ang_vel=ang_vel)
    return cmd


class Controller:
    """Static description (the env's config, timestep, stand pose); its methods are pure functions.

    Stance control (presets `controller_only`, `residual`, `policy_only`): the action (6,) in [-1, 1] (clipped,
    NaN entries read as 0) times `action_scale` is the residual added to the acceleration controller's
    [ax, ay, az, yaw_acc, roll, pitch] (without the controller, `use_controller=False`, the stance action itself).
    End-to-end (`e2e`): the action (12,) gives joint position offsets from the stand pose (times `e2e_scale`),
    held for 1/`e2e_rate_hz` s, through the motors' PD loop alone.
    """

    def __init__(self, cfg: EnvConfig, dt: float, stand_q):
        self.cfg = cfg
        self.dt = dt
        self.stand_q = jnp.asarray(stand_q)
        self.e2e_hold = int(round(1.0 / (cfg.e2e_rate_hz * dt)))

    @property
    def action_size(self) -> int:
        return 12 if self.cfg.control == "e2e" else accel.ACTION_SIZE

    def init(self) -> ControllerState:
        if self.cfg.control == "e2e":
            return ControllerState(joint_target=self.stand_q)
        rotation = jnp.zeros(3) if self.cfg.swing.flight_attitude else None
        flight = jnp.asarray(self.cfg.gait.swing) if self.cfg.swing.flight_timing else None
        return ControllerState(liftoff_feet=jnp.zeros((4, 3)), flight_rotation=rotation, flight_time=flight)

    def contact(self, ph: gait.GaitPhase, touching):
        """(4,) stance mask: the schedule's, plus early touch-down. A foot that touches the ground (`touching`, the
        contact sensor) once `gait.early_touchdown_from` of the flight has passed is treated as in stance (by the WBC,
        and by the acceleration controller, which then plans for the next lift-off) rather than held stiffly as a
        swing leg."""
        return jnp.maximum(ph.contact, (touching & gait.late_swing(ph, self.cfg.gait)).astype(jnp.float32))

    def step(self, state: ControllerState, view: RobotView, ph: gait.GaitPhase, contact, target, action,
             jump_start=None):
        """One control step: (next ControllerState, the stack's StackInput, () bool preparation-pose fallback).

        contact: `contact(ph, touching)`; target: the landing target (x, y, yaw) in the estimator's frame;
        jump_start: the current jump's start pose (x, y, yaw), same frame (needed only by
        EnvConfig.landing_yaw_hold_feedforward_from, whose jump's commanded yaw is target's minus jump_start's)."""
        if self.cfg.control == "e2e":
            return self._joint_targets(state, ph, action)
        cfg = self.cfg
        R = quat_to_rot(view.base_quat)
        rpy = rot_to_rpy(R)

        # Acceleration controller: the lift-off velocity that reaches the target, then the stance action for it.
        r_feet = kinematics.foot_positions(view.q)
        feet_center = view.base_pos + R @ jnp.mean(r_feet, axis=0)
        disp = jnp.concatenate([target[:2] - view.base_pos[:2], wrap_angle(target[2] - rpy[2])[None]])
        yaw_rate = (R @ view.gyro)[2]
        early = jnp.any(contact > 0.5) & ~ph.stance
        t_left = jnp.where(early, ph.time_left + cfg.gait.stance, ph.time_left)  # to the next scheduled lift-off
        feet_world = view.base_pos + r_feet @ R.T  # (for accel.feasibility = "reach")
        ctrl = accel.accel_controller(cfg.accel, view.base_pos, view.base_vel, yaw_rate, feet_center, disp,
                                      t_left, cfg.gait.swing, ph.stance | early, feet=feet_world, yaw=rpy[2])

        # Residual: the policy's action added to the controller's.
        a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0) * jnp.asarray(cfg.action_scale)
        a = jnp.where(jnp.isfinite(a), a, 0.0)
        act6 = ctrl.action + a if cfg.use_controller else a
        w_liftoff = ctrl.v_liftoff[3]
        if ctrl.yaw_held is not None:  # static config (accel.yaw_spin_time): hold the heading until the spin-up
            w_liftoff = jnp.where(ctrl.yaw_held, 0.0, w_liftoff)
        cmd = stance_command(cfg.desired_yaw_rate, view.base_pos, view.base_vel, rpy, act6, yaw_rate,
                             w_liftoff, ph.stance | early)
        if cfg.landing_yaw_hold and cfg.landing_yaw_hold_feedforward:  # static config
            kp = cfg.landing_yaw_hold_kp or cfg.stack.wbc.kp_base_ang[2]
            ff = landing_yaw_hold_feedforward(cmd, target[2], early, kp, cfg.landing_yaw_hold_max,
                                              cfg.landing_yaw_hold_pose_below)
            if cfg.landing_yaw_hold_feedforward_from > 0.0:  # static config: the feed-forward hold for large turns
                if jump_start is None:
                    raise ValueError("EnvConfig.landing_yaw_hold_feedforward_from needs the jump's start (jump_start)")
                share = feedforward_share(target[2] - jump_start[2], cfg.landing_yaw_hold_feedforward_from,
                                          cfg.landing_yaw_hold_feedforward_ramp)
                ff = blend_landing_holds(landing_yaw_hold(cmd, target[2], early, cfg.landing_yaw_hold_max), ff, share)
            cmd = ff
        elif cfg.landing_yaw_hold:  # static config: hold the landing target's heading through an early touch-down
            cmd = landing_yaw_hold(cmd, target[2], early, cfg.landing_yaw_hold_max)
        if cfg.accel.angmom_gain > 0.0 or cfg.accel.angmom_gain_yaw > 0.0:  # static config
            # the push's end: the scheduled stance's last angmom_time seconds (not an early touch-down's landing)
            push_end = ph.stance & (ph.time_left <= cfg.accel.angmom_time)
            ramp = 1.0
            if cfg.accel.angmom_ramp:  # static config: the lift-off target grows over the window
                ramp = jnp.clip(1.0 - ph.time_left / cfg.accel.angmom_time, 0.0, 1.0)
            cmd = momentum_command(cfg.accel, cmd, view, push_end, ctrl.v_liftoff[0:2], ramp)

        # Swing: Raibert landing points, min-jerk flight trajectory (swing frame -> trunk frame; the swing frame
        # is the yaw frame unless attitude_compensation < 1, see swing.swing_frame).
        Rz = rot_z(rpy[2])
        R_s = swing.swing_frame(cfg.swing, rpy[0], rpy[1])  # swing frame relative to the yaw frame
        R_rp = R_s.T @ Rz.T @ R  # trunk orientation relative to the swing frame
        feet_yaw = r_feet @ R_rp.T
        liftoff = (~ph.stance) & (ph.phase_time < 0.5 * self.dt)
        liftoff_feet = jnp.where(liftoff, feet_yaw, state.liftoff_feet)
        vel_yaw = swing.raibert_velocity(cfg.swing, view.base_vel, Rz, R_s)
        v_des_yaw = R_s.T @ Rz.T @ jnp.concatenate([ctrl.v_liftoff[0:2], jnp.zeros(1)])
        landing = swing.raibert_landing(cfg.swing, vel_yaw, v_des_yaw, R_rp)
        t_flight, flight_time = cfg.gait.swing, None
        if cfg.swing.flight_timing:  # static config: the swing timed to the flight predicted at lift-off
            predicted = swing.predicted_flight(cfg.swing, view.base_pos[2], view.base_vel[2], cfg.gait.swing)
            t_flight = flight_time = jnp.where(liftoff, predicted, state.flight_time)
        sw_pos, sw_vel = swing.swing_trajectory(cfg.swing, liftoff_feet, landing, ph.phase_time, t_flight)
        foot_pos, foot_vel = sw_pos @ R_rp, sw_vel @ R_rp  # R_rp^T p: trunk frame
        state = state.replace(liftoff_feet=liftoff_feet, flight_time=flight_time)
        if cfg.swing.flight_attitude:  # static config
            # each flight's counter-rotation starts at lift-off; it acts only while no foot is in contact (the
            # momentum it balances is then the whole robot's, conserved) and is held through an early touch-down
            rotation = jnp.where(ph.stance | liftoff, 0.0, state.flight_rotation)
            flying = (~ph.stance) & jnp.all(contact < 0.5)
            rpy_des = cmd.rpy.at[2].set(target[2])  # level, toward the landing target's heading
            fa = swing.flight_attitude(cfg.swing, view.mass_matrix, view.base_quat, view.gyro, view.q, view.qd,
                                       rpy_des, foot_pos, foot_vel, rotation, self.dt, flying, cfg.stack.wbc.damping)
            foot_pos, foot_vel = fa.foot_pos, fa.foot_vel
            state = state.replace(flight_rotation=fa.rotation)
        inp = StackInput(command=cmd, foot_pos=foot_pos, foot_vel=foot_vel, contact=contact)
        return state, inp, ctrl.use_prep

    def _joint_targets(self, state: ControllerState, ph: gait.GaitPhase, action):
        """End-to-end baseline: joint position targets at e2e_rate_hz (zero-order hold) through the PD loop."""
        a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
        a = jnp.where(jnp.isfinite(a), a, 0.0)
        new_target = self.stand_q + self.cfg.e2e_scale * a
        joint_target = jnp.where(ph.step % self.e2e_hold == 0, new_target, state.joint_target)
        return state.replace(joint_target=joint_target), StackInput(joint_target=joint_target), jnp.array(False)
