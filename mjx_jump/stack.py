"""The 500 Hz control stack on one simulated Go1 (physics, IMU, Kalman filter, whole-body controller, motors), as
`sense` / `control` / `advance` / `finish` on one StackState."""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx
from mujoco.mjx._src import support as _support

from mjx_jump import estimator, kinematics, physics, randomize, robot
from mjx_jump.config import StackConfig
from mjx_jump.qp import QPSolution
from mjx_jump.wbc import N_ROWS, BodyCommand, RobotView, WBCOutput, wbc


def full_precision(fn):
    """Trace `fn` with true float32 matmuls. JAX's default on recent GPUs is TF32 (10-bit mantissa), which
    measurably degrades the estimator, the WBC and MJX's own dynamics (the controller alone lands far fewer jumps);
    CPU results are unchanged. Set once at the public entry points (the Stack's and JumpEnv's methods, rollout):
    everything they trace inherits it."""
    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with jax.default_matmul_precision("highest"):
            return fn(*args, **kwargs)
    return wrapped


@struct.dataclass
class StackState:
    data: mjx.Data  # physics state (after the last advance)
    est: estimator.EstimatorState
    step: jax.Array  # () int32 control steps taken
    dr: randomize.DomainSample | None = None  # this episode's randomisation (None unless configured)
    # (L + 1, 36) recent motor commands (q_des, qd_des, tau_ff), newest first; (L + 1, 60) with the per-joint gain
    # factors (kp, kd) after them where wbc.stance_gains (a robot's motor command carries its gains, delayed with it).
    cmd_delay: jax.Array | None = None
    # The previous control step's QP solution, the next QP's warm start (None unless wbc.qp_warm_start; zeros at
    # reset, which the ADMM solver treats as a cold start).
    qp_x: jax.Array | None = None  # (12,) foot forces
    qp_y: jax.Array | None = None  # (wbc.N_ROWS,) duals
    qp_rho: jax.Array | None = None  # () ADMM penalty for the next QP (None unless wbc.qp_rho_carry; 0 = unset)


@struct.dataclass
class StackInput:
    """What the stack takes from a controller each step: the WBC's inputs (body command, swing-foot targets and
    contact mask), or joint position targets for the motors' PD loop alone (no WBC: the end-to-end baseline)."""

    command: BodyCommand | None = None
    foot_pos: jax.Array | None = None  # (4, 3) swing-foot targets, trunk frame
    foot_vel: jax.Array | None = None  # (4, 3)
    contact: jax.Array | None = None  # (4,) 1 = stance
    joint_target: jax.Array | None = None  # (12,)


@struct.dataclass
class Actuation:
    """A control step's output before physics: the motor torques to apply and the WBC plan behind them."""

    tau: jax.Array  # (12,)
    wbc: WBCOutput | None  # None for joint targets (no WBC)


@struct.dataclass
class StepInfo:
    """Per-step quantities for metrics, rewards and tests (ground truth alongside what the controller saw)."""

    wbc: WBCOutput | None  # None for the end-to-end baseline (no whole-body controller)
    tau: jax.Array  # (12,) applied motor torques
    true_pos: jax.Array  # (3,)
    true_vel: jax.Array  # (3,) world
    true_rpy: jax.Array  # (3,)
    true_ang_vel: jax.Array  # (3,) trunk frame
    est_pos: jax.Array  # (3,)
    est_vel: jax.Array  # (3,)
    foot_contact: jax.Array  # (4,) bool, foot sphere touching the floor
    body_clearance: jax.Array  # () lowest non-foot primitive above the floor, m (< 0: touching)
    finite: jax.Array  # () bool: the physics state stayed finite


def _sensor_slice(m: mujoco.MjModel, name: str) -> slice:
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
    if i < 0:
        raise ValueError(f"sensor {name!r} missing from the model")
    return slice(int(m.sensor_adr[i]), int(m.sensor_adr[i] + m.sensor_dim[i]))


class Stack:
    """Static description of the stack (models, config); its methods are pure functions of StackState."""

    def __init__(self, cfg: StackConfig = StackConfig(), qp_unroll: bool | None = None, qp_matmul: str | None = None):
        self.cfg = cfg.validate()
        self.qp_unroll = qp_unroll  # the WBC QP's loop form (wbc.wbc); None: as configured
        self.qp_matmul = qp_matmul  # the WBC QP's matrix products (wbc.wbc); None: as configured
        self.mj_model, self.mjx_model = robot.load_models(cfg.sim)
        m = self.mj_model
        self.dt = float(m.opt.timestep)
        self.s_gyro = _sensor_slice(m, "gyro")
        self.s_acc = _sensor_slice(m, "accelerometer")
        self.s_quat = _sensor_slice(m, "orientation")
        self.ground = robot.GroundCheck.from_model(m)
        self.foot_geoms = robot.foot_geom_ids(m)
        self.delay_steps = cfg.randomization.latency_steps(self.dt)

    def model(self, dr) -> mjx.Model:
        """The MJX model of an episode: the nominal one, or with this episode's randomised physics."""
        if dr is None or not self.cfg.randomization.physics:
            return self.mjx_model
        return randomize.apply_model(self.cfg.randomization, self.mjx_model, dr)

    def sample_domain(self, key) -> randomize.DomainSample:
        """One episode's randomisation draw (nominal values for the factors that are off)."""
        return randomize.sample(self.cfg.randomization, key, self.mj_model.nbody, self.cfg.sim.floor_friction,
                                self.dt)

    # ------------------------------------------------------------------ reset
    def stand_qpos(self, height: float = robot.STAND_HEIGHT) -> np.ndarray:
        """qpos standing level at `height` with the feet under the hips, just touching the floor."""
        with jax.ensure_compile_time_eval():
            q = np.asarray(kinematics.inverse_kinematics(kinematics.feet_under_hips(height)))
        return robot.stand_qpos(height, q)

    @full_precision
    def init(self, qpos, qvel=None, key=None) -> StackState:
        """State at a given configuration: the estimator starts at the true base position and zero velocity, and the
        accelerometer reads what it reads on a trunk that is not accelerating (gravity's reaction).

        With randomisation configured, `key` draws the episode's DomainSample (default key: PRNGKey(0))."""
        rcfg = self.cfg.randomization
        dr = None
        if rcfg.enabled:
            dr = self.sample_domain(jax.random.PRNGKey(0) if key is None else key)
        m = self.model(dr)
        d = mjx.make_data(m)
        qpos = jnp.asarray(qpos, d.qpos.dtype)
        qvel = jnp.zeros_like(d.qvel) if qvel is None else jnp.asarray(qvel, d.qvel.dtype)
        d = d.replace(qpos=qpos, qvel=qvel)
        # Kinematics only (the first step's contact check reads the feet's poses) and the accelerometer at rest: the
        # first step's `sense` recomputes every other sensor, and only its filter update reads the accelerometer of a
        # previous step. A full forward pass here would be a second copy of the physics in every compiled reset.
        d = mjx.kinematics(m, d)
        d = d.replace(sensordata=self._sensors_at_rest(qpos, d.sensordata))
        est = estimator.init(qpos[0:3], qpos[3:7], qpos[7:], self.cfg.estimator)
        delay = None
        if self.delay_steps > 0:  # the delay line starts full of 'hold this pose' commands
            delay = jnp.tile(self._hold_command(qpos)[None, :], (self.delay_steps + 1, 1))
        qp_x = qp_y = qp_rho = None
        if self.cfg.wbc.qp_warm_start:
            qp_x, qp_y = jnp.zeros(12, qpos.dtype), jnp.zeros(N_ROWS, qpos.dtype)
            if self.cfg.wbc.qp_rho_carry:
                qp_rho = jnp.zeros((), qpos.dtype)
        return StackState(data=d, est=est, step=jnp.zeros((), jnp.int32), dr=dr, cmd_delay=delay, qp_x=qp_x,
                          qp_y=qp_y, qp_rho=qp_rho)

    def _hold_command(self, qpos):
        """The delay line's 'hold this pose' command: the joints of `qpos`, no velocity or torque, full gains."""
        hold = [qpos[7:], jnp.zeros(24, qpos.dtype)]
        if self.cfg.wbc.stance_gains:
            hold.append(jnp.ones(24, qpos.dtype))
        return jnp.concatenate(hold)

    @full_precision
    def _sensors_at_rest(self, qpos, sensordata):
        """sensordata with the accelerometer's reading on a trunk at pose qpos that is not accelerating (gravity's
        reaction, trunk frame): what the next filter update reads of the step before it."""
        g = jnp.asarray(-np.asarray(self.mj_model.opt.gravity), sensordata.dtype)
        return sensordata.at[self.s_acc].set(robot.quat_to_rot(qpos[3:7]).T @ g)

    def reset_where(self, mask, state: StackState, qpos=None) -> StackState:
        """Where `mask` (() bool), `state` back to standing still at `qpos` (default: the stand pose): the fields the
        next step reads (qpos, qvel, the solver's warm start, sensors with the accelerometer at rest as in `init`,
        controls; the filter; the command delay line; the QP warm start). The episode's randomisation draw and the step count are kept. NaN containment: a state
        that turned non-finite goes on integrating finite numbers."""
        q0 = jnp.asarray(self.stand_qpos() if qpos is None else qpos, state.data.qpos.dtype)
        d = state.data
        zero = lambda a: jnp.where(mask, jnp.zeros_like(a), a)
        sensors = jnp.where(mask, self._sensors_at_rest(q0, jnp.zeros_like(d.sensordata)), d.sensordata)
        d = d.replace(qpos=jnp.where(mask, q0, d.qpos), qvel=zero(d.qvel), qacc=zero(d.qacc),
                      qacc_warmstart=zero(d.qacc_warmstart), sensordata=sensors, ctrl=zero(d.ctrl))
        est0 = estimator.init(q0[0:3], q0[3:7], q0[7:], self.cfg.estimator)
        est = jax.tree.map(lambda a, b: jnp.where(mask, a, b), est0, state.est)
        delay = state.cmd_delay
        if delay is not None:
            delay = jnp.where(mask, jnp.broadcast_to(self._hold_command(q0), delay.shape), delay)
        if state.qp_x is not None:  # QP warm start back to a cold start
            state = state.replace(qp_x=zero(state.qp_x), qp_y=zero(state.qp_y))
        if state.qp_rho is not None:
            state = state.replace(qp_rho=zero(state.qp_rho))
        return state.replace(data=d, est=est, cmd_delay=delay)

    # ------------------------------------------------------------------ step: sense, control, advance, finish
    def foot_contact(self, state: StackState):
        """(4,) bool foot contact sensor, from the feet's poses of the last sensed step."""
        return robot.foot_touching(state.data.geom_xpos[self.foot_geoms, 2])

    @full_precision
    def sense(self, state: StackState, contact, sensordata=None) -> tuple[StackState, RobotView]:
        """Sense the current state (one forward pass) and update the Kalman filter. contact: (4,) trusted legs.
        Returns the sensed state and what the controller sees of it.

        sensordata: the plant's sensor readings, used instead of the MJX forward pass's own (sim2sim: the C
        engine's, mjx_jump.sim2sim); the forward pass still gives the controller's dynamics and kinematics."""
        cfg = self.cfg
        dr = state.dr
        m = self.model(dr)
        with jax.named_scope("physics_sense"):  # stage names for benchmarks/kernel_count.py (metadata only)
            d = physics.sense(m, state.data)
        if sensordata is not None:
            d = d.replace(sensordata=jnp.asarray(sensordata, d.sensordata.dtype))
        sd = d.sensordata
        quat, gyro = sd[self.s_quat], sd[self.s_gyro]
        accel = sd[self.s_acc]  # from the previous advance (sensor_acc is not recomputed by sense)
        q, qd = d.qpos[7:], d.qvel[6:]
        if dr is not None and cfg.randomization.sensors:
            dr, (k,) = randomize.next_keys(dr, 1)
            quat, gyro, accel, q, qd = randomize.sensor_noise(cfg.randomization, k, quat, gyro, accel, q, qd)
        contact = jnp.asarray(contact, q.dtype)
        with jax.named_scope("kalman_filter"):
            est = estimator.update(state.est, cfg.estimator, self.dt, quat, gyro, accel, q, qd, contact)
        if cfg.estimator.use_ground_truth:
            base_pos, base_vel = d.qpos[0:3], d.qvel[0:3]
        else:
            base_pos, base_vel = est.position, est.velocity
        with jax.named_scope("physics_sense"):
            mass_matrix, bias = _support.full_m(m, d), d.qfrc_bias - d.qfrc_passive
        view = RobotView(base_pos=base_pos, base_vel=base_vel, base_quat=quat, gyro=gyro, q=q, qd=qd,
                         mass_matrix=mass_matrix, bias=bias)
        return state.replace(data=d, est=est, dr=dr), view

    @full_precision
    def control(self, state: StackState, view: RobotView, inp: StackInput) -> tuple[StackState, Actuation]:
        """Whole-body control (or joint targets alone) and motors for a sensed state: the torques to apply, no
        physics. The returned state has the delay line advanced and this QP's solution as the next warm start."""
        if inp.joint_target is not None:
            z = jnp.zeros(12, view.q.dtype)
            return self._motors(state, jnp.asarray(inp.joint_target, z.dtype), z, z, None, z + 1.0, z + 1.0)
        contact = jnp.asarray(inp.contact, view.q.dtype)
        warm = None
        if state.qp_x is not None:
            z = jnp.zeros((), state.qp_x.dtype)
            warm = QPSolution(x=state.qp_x, y=state.qp_y, prim_res=z, dual_res=z,
                              status=jnp.zeros((), jnp.int32), iterations=jnp.zeros((), jnp.int32),
                              rho=state.qp_rho)
        out = wbc(self.cfg.wbc, view, inp.command, inp.foot_pos, inp.foot_vel, contact, warm_start=warm,
                  qp_unroll=self.qp_unroll, qp_matmul=self.qp_matmul)
        if warm is not None:
            state = state.replace(qp_x=out.qp.x, qp_y=out.qp.y)
            if state.qp_rho is not None and out.qp.rho is not None:  # (the interior-point QPs have none)
                state = state.replace(qp_rho=jnp.asarray(out.qp.rho, state.qp_rho.dtype))
        return self._motors(state, out.q_des, out.qd_des, out.tau_ff, out, out.kp_scale, out.kd_scale)

    def _motors(self, state: StackState, q_des, qd_des, tau_ff, out, kp_scale=None, kd_scale=None
                ) -> tuple[StackState, Actuation]:
        """Motor impedance loop (on the motors' own, noise-free encoders), through the command delay line and the
        episode's motor strength and gains when randomised. kp_scale / kd_scale: the command's per-joint gain
        factors (12,), read only where wbc.stance_gains (they then travel through the delay line with the
        command, and the episode's randomised factors multiply them)."""
        with jax.named_scope("motors"):  # stage name for benchmarks/kernel_count.py (metadata only)
            d, dr = state.data, state.dr
            per_joint = self.cfg.wbc.stance_gains
            delay = state.cmd_delay
            if delay is not None:
                row = [q_des, qd_des, tau_ff] + ([kp_scale, kd_scale] if per_joint else [])
                delay = jnp.concatenate([jnp.concatenate(row)[None, :], delay[:-1]], axis=0)
                c = delay[jnp.clip(dr.latency_steps, 0, self.delay_steps)]
                q_des, qd_des, tau_ff = c[0:12], c[12:24], c[24:36]
                if per_joint:
                    kp_scale, kd_scale = c[36:48], c[48:60]
            gains = {} if dr is None else {"strength": dr.strength, "kp_scale": dr.kp_scale,
                                           "kd_scale": dr.kd_scale}
            if per_joint:
                gains["kp_scale"] = gains.get("kp_scale", 1.0) * kp_scale
                gains["kd_scale"] = gains.get("kd_scale", 1.0) * kd_scale
            tau = robot.motor_torque(self.cfg.motor, d.qpos[7:], d.qvel[6:], q_des, qd_des, tau_ff, **gains)
            return state.replace(cmd_delay=delay), Actuation(tau=tau, wbc=out)

    @full_precision
    def advance(self, state: StackState, act: Actuation) -> mjx.Data:
        """MJX physics: apply the torques to the sensed state and integrate one timestep."""
        with jax.named_scope("physics_advance"):
            return physics.advance(self.model(state.dr), state.data, act.tau)

    @full_precision
    def finish(self, state: StackState, act: Actuation, next_data: mjx.Data) -> tuple[StackState, StepInfo]:
        """The next StackState and the StepInfo from the physics state after the step (`advance(state, act)` for
        MJX; for another engine, `state.data` with that engine's qpos/qvel, see mjx_jump.sim2sim). Only qpos and
        qvel of `next_data` are read here; the next `sense` recomputes the rest from them."""
        d, dr = next_data, state.dr
        if dr is not None and self.cfg.randomization.push_velocity > 0.0:
            dr, (k,) = randomize.next_keys(dr, 1)
            d = d.replace(qvel=randomize.push(self.cfg.randomization, k, d.qvel, state.step, self.dt))

        finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
        R = robot.quat_to_rot(d.qpos[3:7])
        sensed = state.data  # poses of this step's sense (before integration): contact and ground checks
        info = StepInfo(
            wbc=act.wbc, tau=act.tau, true_pos=d.qpos[0:3], true_vel=d.qvel[0:3], true_rpy=robot.rot_to_rpy(R),
            true_ang_vel=d.qvel[3:6], est_pos=state.est.position, est_vel=state.est.velocity,
            foot_contact=robot.foot_touching(sensed.geom_xpos[self.foot_geoms, 2]),
            body_clearance=jnp.min(self.ground.clearance(sensed.geom_xpos, sensed.geom_xmat)), finite=finite)
        return state.replace(data=d, step=state.step + 1, dr=dr), info

    def proprioception(self, state: StackState):
        """(state, base quaternion, gyro, joint positions) of the physics state as the IMU and encoders give them:
        with the noise of the episode's randomisation when configured (its key stream advanced in `state`)."""
        quat, gyro, q = state.data.qpos[3:7], state.data.qvel[3:6], state.data.qpos[7:]
        rcfg = self.cfg.randomization
        if state.dr is not None and rcfg.sensors:
            dr, (k,) = randomize.next_keys(state.dr, 1)
            state = state.replace(dr=dr)
            quat, gyro, _, q, _ = randomize.sensor_noise(rcfg, k, quat, gyro, jnp.zeros(3), q, jnp.zeros(12))
        return state, quat, gyro, q

    @full_precision
    def step(self, state: StackState, cmd: BodyCommand, foot_pos_des, foot_vel_des, contact):
        """One 500 Hz step: sense, estimate, whole-body control, motors, physics. Returns (state, StepInfo)."""
        state, view = self.sense(state, contact)
        state, act = self.control(state, view, StackInput(cmd, foot_pos_des, foot_vel_des, contact))
        return self.finish(state, act, self.advance(state, act))

    def with_config(self, **overrides) -> "Stack":
        from mjx_jump.config import replace
        return Stack(replace(self.cfg, **overrides), self.qp_unroll, self.qp_matmul)


__all__ = ["Stack", "StackState", "StackInput", "Actuation", "StepInfo", "BodyCommand", "RobotView"]
