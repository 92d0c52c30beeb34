"""The single-robot 500 Hz controller step: sensors in, motor impedance command out, compiled ahead of time."""
from __future__ import annotations

import collections
import contextlib
import copy
import dataclasses
import gc
import math
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from mjx_jump import estimator, gait, kinematics, policy, robot
from mjx_jump.config import ConfigError, EnvConfig, MotorConfig, RandomizationConfig
from mjx_jump.controller import ControllerState
from mjx_jump.env import JumpEnv, jump_target
from mjx_jump.export import load_bundle
from mjx_jump.robot import quat_to_rot, rot_to_rpy
from mjx_jump.stack import Stack, StackState, full_precision

# The step is the batched env's control path (JumpEnv.control + the observation of JumpEnv.finish) on one robot:
# the same Controller.contact / Controller.step, Stack.sense / Stack.control, env observation and policy, with
# the robot's sensors where the env reads its simulated state. What differs is only where the numbers come from:
#   - the controller's internal model (mass matrix, bias forces, kinematics) is an MJX forward pass of the sensed
#     state: base position and velocity from the filter, orientation and angular velocity from the IMU, joints
#     from the encoders. The env's pass sees the true base position and velocity instead; the mass matrix does
#     not depend on the base position and the bias forces not on the base's linear velocity, so the two agree;
#   - the foot contact sensor is the robot's when it has one, else the internal model's feet (the env's sensor
#     reads the true feet): both of the previous sensed step, as in the env;
#   - jump targets come from a command queue (or callback) at each cycle's start instead of the env's task list.

QUAT_TOL = 1e-2  # | |q| - 1 | above this: not an orientation (an IMU reports unit quaternions to ~1e-6)


@dataclasses.dataclass
class Sensors:
    """One tick's readings, as a Go1 gives them (SI units; trunk frame for the IMU)."""

    quat: np.ndarray  # (4,) IMU orientation (w, x, y, z), trunk to world
    gyro: np.ndarray  # (3,) rad/s, trunk frame
    accel: np.ndarray  # (3,) m/s^2 specific force, trunk frame
    q: np.ndarray  # (12,) joint positions (FR, FL, RR, RL x hip, thigh, calf)
    qd: np.ndarray  # (12,) joint velocities
    foot_contact: np.ndarray | None = None  # (4,) bool; None: the controller's own kinematic estimate
    t: float | None = None  # s, when they were sampled (robot clock); None: time.monotonic() at the step
    # (6,) base position and linear velocity (world) from outside the robot (a simulator, motion capture), for the
    # controller's internal model only; None: the filter's. The dynamics it reads do not depend on them, but
    # their rounding does, and the WBC's QP amplifies rounding: a simulator passes its own to reproduce the env.
    base_state: np.ndarray | None = None


@dataclasses.dataclass
class MotorCommand:
    """Per-joint impedance command: tau = kp (q_des - q) + kd (qd_des - qd) + tau_ff (robot.motor_torque)."""

    q_des: np.ndarray
    qd_des: np.ndarray
    tau_ff: np.ndarray
    kp: np.ndarray
    kd: np.ndarray

    def finite(self) -> bool:
        return all(bool(np.all(np.isfinite(getattr(self, f)))) for f in ("q_des", "qd_des", "tau_ff", "kp", "kd"))


def safe_command(motor: MotorConfig = MotorConfig()) -> MotorCommand:
    """The fallback command: a damped stand. The motors hold the stand pose with their own gains and no feed-forward
    torque; it reads no sensor, so it is finite whatever the input (the motors' PD on their encoders does the rest)."""
    z = np.zeros(robot.N_JOINTS, np.float32)
    return MotorCommand(q_des=robot.STAND_JOINTS.astype(np.float32), qd_des=z, tau_ff=z.copy(),
                        kp=np.tile(np.asarray(motor.kp, np.float32), robot.N_LEGS),
                        kd=np.tile(np.asarray(motor.kd, np.float32), robot.N_LEGS))


@struct.dataclass
class DeployState:
    """What the controller carries between ticks (small on purpose: it crosses the call boundary each tick, as
    StepFn.state_codec flattens it)."""

    est: estimator.EstimatorState  # the Kalman filter
    controller: ControllerState
    step: jax.Array  # () int32 ticks since reset (the gait phase)
    foot_z: jax.Array  # (4,) foot heights of the internal model at the last tick (contact fallback)
    jump_start: jax.Array  # (3,) current jump's start (x, y, yaw), estimator's frame
    target: jax.Array  # (3,) current jump's landing target
    qp_x: jax.Array | None = None  # the QP warm start (Stack's)
    qp_y: jax.Array | None = None
    qp_rho: jax.Array | None = None


# One tick's input and output each cross the call boundary as ONE float vector (fewer transfers per tick): float32,
# or float64 where JAX runs with jax_enable_x64 (the env's own dtype then, as the equivalence test uses).
IN_LAYOUT = (("quat", 4), ("gyro", 3), ("accel", 3), ("q", 12), ("qd", 12), ("foot_contact", 4),
             ("contact_valid", 1), ("task", 3), ("base_state", 6), ("base_state_valid", 1))
# kp_scale / kd_scale: factors on the motor config's gains per joint (WBCConfig.stance_kp_scale's; else 1).
OUT_LAYOUT = (("q_des", 12), ("qd_des", 12), ("tau_ff", 12), ("ok", 1), ("use_prep", 1), ("kp_scale", 12),
              ("kd_scale", 12))
IN_SIZE, OUT_SIZE = sum(n for _, n in IN_LAYOUT), sum(n for _, n in OUT_LAYOUT)


def _slices(layout) -> dict[str, slice]:
    out, i = {}, 0
    for name, n in layout:
        out[name] = slice(i, i + n)
        i += n
    return out


IN, OUT = _slices(IN_LAYOUT), _slices(OUT_LAYOUT)


def nominal(cfg: EnvConfig) -> EnvConfig:
    """The controller's config on a robot: without training-time randomisation (sensor noise, delays, gains are
    the simulator's model of a robot; the robot brings its own). Refuses ground-truth estimation
    and the event-based gait clock (gait.touchdown_reset)."""
    if cfg.stack.estimator.use_ground_truth:
        raise ConfigError("estimator.use_ground_truth: a robot has no ground truth; deploy needs the filter")
    if cfg.gait.touchdown_reset:
        raise ConfigError("gait.touchdown_reset: the deployed controller and its jump queue run on the step count's "
                          "schedule; deploy needs touchdown_reset = False")
    return dataclasses.replace(cfg, stack=dataclasses.replace(cfg.stack, randomization=RandomizationConfig())
                               ).validate()


class StepFn:
    """The pure single-robot step of an EnvConfig: `init` and `tick` (pure functions of DeployState), and their
    ahead-of-time compiled forms. The QP's single-problem CPU form by default: `qp_unroll=False` runs its fixed ADMM
    iterations and its set-up's factorisations as loops (the same steps as the batched env's unrolled ones), and
    `qp_matmul="dot"` its set-up's matrix products as XLA dots (the same products, rounded otherwise); None: as
    the bundle's config has them (the env's form)."""

    def __init__(self, cfg: EnvConfig, hidden: int = policy.HIDDEN, qp_unroll: bool | None = False,
                 qp_matmul: str | None = "dot"):
        cfg = nominal(cfg)
        self.cfg, self.hidden = cfg, hidden
        self.env = JumpEnv(cfg)  # its controller and observation
        self.stack = Stack(cfg.stack, qp_unroll=qp_unroll, qp_matmul=qp_matmul)
        # The internal model is read for kinematics, the mass matrix and bias forces only (Stack.sense): without
        # collision detection and constraint rows, which it never uses, the same numbers cost less.
        m = copy.copy(self.stack.mj_model)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        self.stack.mjx_model = mjx.put_model(m)
        self.controller = self.env.controller
        self.dt = self.env.dt
        self.n_cycle = int(round(cfg.gait.stance / self.dt)) + int(round(cfg.gait.swing / self.dt))
        self._data0 = mjx.make_data(self.stack.mjx_model)
        self._nsd = int(self.stack.mj_model.nsensordata)
        self.motor_kp = np.tile(np.asarray(cfg.stack.motor.kp, np.float32), robot.N_LEGS)
        self.motor_kd = np.tile(np.asarray(cfg.stack.motor.kd, np.float32), robot.N_LEGS)
        self.dtype = np.dtype(jnp.result_type(float))  # JAX's default float: float32 unless jax_enable_x64

    # ------------------------------------------------------------------------------------------ pure functions
    @full_precision
    def init(self, quat, q, task, base_pos) -> DeployState:
        """Standing still at reset: the filter at `base_pos` (3,) (NaN entries: x = y = 0 and the height at which
        the feet of the joint angles `q` touch the floor), the first jump `task` (dx, dy, dyaw) from there."""
        quat, q = jnp.asarray(quat, self.dtype), jnp.asarray(q, self.dtype)
        R = quat_to_rot(quat)
        feet_z = (kinematics.foot_positions(q) @ R.T)[:, 2]
        default = jnp.array([0.0, 0.0, robot.FOOT_RADIUS - jnp.mean(feet_z)])
        base_pos = jnp.asarray(base_pos, self.dtype)
        base_pos = jnp.where(jnp.all(jnp.isfinite(base_pos)), base_pos, default)
        est = estimator.init(base_pos, quat, q, self.cfg.stack.estimator)
        start, target = jump_target(est.position, rot_to_rpy(R)[2], jnp.asarray(task, self.dtype))
        feet = est.x[6:18].reshape(4, 3)
        z = jnp.zeros((), self.dtype)
        wc = self.cfg.stack.wbc
        qp = dict(qp_x=jnp.zeros(12), qp_y=jnp.zeros(32)) if wc.qp_warm_start else {}
        if wc.qp_warm_start and wc.qp_rho_carry:
            qp["qp_rho"] = z
        return DeployState(est=est, controller=self.controller.init(), step=jnp.zeros((), jnp.int32),
                           foot_z=feet[:, 2], jump_start=start, target=target, **qp)

    @full_precision
    def tick(self, state: DeployState, x, params, norm):
        """One control step: (next DeployState, (OUT_SIZE,) output). x (IN_SIZE,): the sensors, `task` the jump
        starting at this tick if it starts a cycle (ignored otherwise), foot_contact read where contact_valid > 0.5,
        else the internal model's."""
        quat, gyro, accel, q, qd = (x[IN[k]] for k in ("quat", "gyro", "accel", "q", "qd"))
        contact, contact_valid, task = x[IN["foot_contact"]], x[IN["contact_valid"]][0] > 0.5, x[IN["task"]]
        env, stack, ctrl = self.env, self.stack, self.controller
        ph = gait.phase(state.step, self.dt, self.cfg.gait)
        # The policy's observation: JumpEnv.finish's (the filter before this tick's update, the current IMU and
        # encoders, the jump as it stood), then the action.
        obs = env.observe(state.est.position, state.est.velocity, quat, gyro, q, state.jump_start, state.target, ph)
        obs = jnp.where(jnp.isfinite(obs), obs, 0.0)
        action = policy.apply(params, norm, obs, self.hidden)
        # JumpEnv.control: contact, sensing + filter, the jump's targets at a cycle start, controller, WBC, motors.
        touching = jnp.where(contact_valid, contact > 0.5, robot.foot_touching(state.foot_z))
        c = ctrl.contact(ph, touching)
        base = jnp.where(x[IN["base_state_valid"]][0] > 0.5, x[IN["base_state"]],
                         jnp.concatenate([state.est.position, state.est.velocity]))
        data = self._data0.replace(qpos=jnp.concatenate([base[0:3], quat, q]),
                                   qvel=jnp.concatenate([base[3:6], gyro, qd]))
        sd = jnp.zeros(self._nsd, self.dtype).at[stack.s_quat].set(quat).at[stack.s_gyro].set(gyro)
        sd = sd.at[stack.s_acc].set(accel)
        ss = StackState(data=data, est=state.est, step=state.step, qp_x=state.qp_x, qp_y=state.qp_y,
                        qp_rho=state.qp_rho)
        ss, view = stack.sense(ss, c * touching, sd)
        start, target = jump_target(view.base_pos, rot_to_rpy(quat_to_rot(view.base_quat))[2], task)
        start = jnp.where(ph.cycle_start, start, state.jump_start)
        target = jnp.where(ph.cycle_start, target, state.target)
        cstate, inp, use_prep = ctrl.step(state.controller, view, ph, c, target, action, start)
        ss, act = stack.control(ss, view, inp)
        one = jnp.ones(12, self.dtype)
        kp_scale = kd_scale = one
        if act.wbc is None:  # joint targets through the motors' PD alone (end-to-end baseline)
            z = jnp.zeros(12, self.dtype)
            q_des, qd_des, tau_ff = inp.joint_target, z, z
        else:
            q_des, qd_des, tau_ff = act.wbc.q_des, act.wbc.qd_des, act.wbc.tau_ff
            if act.wbc.kp_scale is not None:  # the stance legs' gain factors (WBCConfig.stance_gains)
                kp_scale, kd_scale = act.wbc.kp_scale.astype(self.dtype), act.wbc.kd_scale.astype(self.dtype)
        ok = (jnp.all(jnp.isfinite(q_des)) & jnp.all(jnp.isfinite(qd_des)) & jnp.all(jnp.isfinite(tau_ff))
              & jnp.all(jnp.isfinite(kp_scale)) & jnp.all(jnp.isfinite(kd_scale))
              & jnp.all(jnp.isfinite(ss.est.x)) & jnp.all(jnp.isfinite(ss.est.P)))
        new = DeployState(est=ss.est, controller=cstate, step=state.step + 1,
                          foot_z=ss.data.geom_xpos[stack.foot_geoms, 2], jump_start=start, target=target,
                          qp_x=ss.qp_x, qp_y=ss.qp_y, qp_rho=ss.qp_rho)
        out = jnp.concatenate([q_des, qd_des, tau_ff, ok.astype(self.dtype)[None],
                               jnp.asarray(use_prep, self.dtype)[None], kp_scale, kd_scale])
        return new, out

    # ------------------------------------------------------------------------------------------ compiled
    def state_codec(self):
        """(flatten, unflatten) between a DeployState and what crosses the compiled call boundary: its float leaves
        in one vector of self.dtype and the int32 tick count (every array passed in and out of a compiled call
        costs a buffer of its own on each tick)."""
        f = lambda *s: jax.ShapeDtypeStruct(s, self.dtype)
        leaves, treedef = jax.tree.flatten(jax.eval_shape(self.init, f(4), f(12), f(3), f(3)))
        is_int = [jnp.issubdtype(a.dtype, jnp.integer) for a in leaves]
        if sum(is_int) != 1:
            raise AssertionError("DeployState carries one integer leaf, the tick count")
        shapes = [a.shape for a in leaves]
        sizes = [math.prod(sh) for sh in shapes]

        def flatten(state: DeployState):
            ls = jax.tree.leaves(state)
            vec = jnp.concatenate([jnp.ravel(a).astype(self.dtype) for a, i in zip(ls, is_int) if not i])
            return vec, next(a for a, i in zip(ls, is_int) if i)

        def unflatten(vec, step) -> DeployState:
            out, k = [], 0
            for sh, n, i in zip(shapes, sizes, is_int):
                if i:
                    out.append(step)
                else:
                    out.append(vec[k:k + n].reshape(sh))
                    k += n
            return jax.tree.unflatten(treedef, out)
        return flatten, unflatten

    def compile(self, params, norm):
        """(init, tick) compiled ahead of time, the policy's arrays folded in as constants: `init(quat, q, task,
        base_pos) -> (vec, step)`, `tick(vec, step, x) -> (vec, step, out)` (x: (IN_SIZE,) of self.dtype; the state
        as `state_codec` flattens it) never compiles."""
        f32 = lambda *s: jax.ShapeDtypeStruct(s, self.dtype)
        flatten, unflatten = self.state_codec()
        init = jax.jit(lambda *a: flatten(self.init(*a)))
        vec, step = jax.eval_shape(init, f32(4), f32(12), f32(3), f32(3))
        init = init.lower(f32(4), f32(12), f32(3), f32(3)).compile()

        def tick(vec, step, x):
            state, out = self.tick(unflatten(vec, step), x, params, norm)
            return (*flatten(state), out)
        return init, jax.jit(tick).lower(vec, step, f32(IN_SIZE)).compile()

    def pack(self, s: "Sensors", task, out: np.ndarray | None = None) -> np.ndarray:
        """The tick's input vector of (checked) sensors and the current jump (written into `out` when given)."""
        x = np.empty(IN_SIZE, self.dtype) if out is None else out
        for k in ("quat", "gyro", "accel", "q", "qd"):
            x[IN[k]] = getattr(s, k)
        has_c = s.foot_contact is not None
        x[IN["foot_contact"]] = s.foot_contact if has_c else 0.0
        x[IN["contact_valid"]] = float(has_c)
        x[IN["task"]] = task
        has_b = s.base_state is not None
        x[IN["base_state"]] = s.base_state if has_b else 0.0
        x[IN["base_state_valid"]] = float(has_b)
        return x


class CompileCounter:
    """Counts XLA compilations (jax.monitoring's backend-compile events) while `active`."""

    EVENT = "/jax/core/compile/backend_compile_duration"

    def __init__(self):
        self.count = 0
        self.active = False
        jax.monitoring.register_event_duration_secs_listener(self._on_event)

    def _on_event(self, event: str, duration: float, **kw) -> None:
        if self.active and event == self.EVENT:
            self.count += 1


_COUNTER: CompileCounter | None = None


def compile_counter() -> CompileCounter:
    """The process's one counter (jax.monitoring listeners cannot be removed, so they are not made per call)."""
    global _COUNTER
    if _COUNTER is None:
        _COUNTER = CompileCounter()
    return _COUNTER


class JumpQueue:
    """Jump commands (dx, dy, dyaw), each in the heading frame at its jump's start, taken one per gait cycle.
    Empty: jump in place (0, 0, 0), as the env does after its task list. `callback(step) -> (dx, dy, dyaw) or
    None` (joystick-like), when given, is asked first at each cycle start."""

    def __init__(self, jumps=(), callback: Callable[[int], object] | None = None):
        self._q = collections.deque()
        self.callback = callback
        for j in jumps:
            self.push(j)

    def push(self, jump) -> None:
        j = np.asarray(jump, np.float32).reshape(-1)
        if j.shape != (3,) or not np.all(np.isfinite(j)):
            raise ValueError(f"a jump is (dx, dy, dyaw), three finite numbers; got {jump!r}")
        self._q.append(j)

    def __len__(self) -> int:
        return len(self._q)

    def next(self, step: int) -> np.ndarray:
        if self.callback is not None:
            j = self.callback(step)
            if j is not None:
                self.push(j)
        return self._q.popleft() if self._q else np.zeros(3, np.float32)


class Fault(RuntimeError):
    """Why the controller went to its safe command (a latched state: cleared only by `reset`)."""


class DeployController:
    """Load a bundle, `reset(sensors)` while standing, then `step(sensors) -> MotorCommand` once per 500 Hz tick.

    Safe fallbacks (each latches the controller into the damped stand, `safe_command`, until the next `reset`;
    `fault` then says why, and `step` never returns a non-finite number):
      - NaN / inf, missing or mis-shaped sensor values;
      - a quaternion that is not unit length (| |q| - 1 | > QUAT_TOL);
      - a stale tick: sensors sampled more than two periods after the previous tick's (the loop was late by more
        than one period: the filter's and the gait's clocks no longer hold);
      - a non-finite command or filter state out of the controller itself.
    A bundle made for another model (or a robot that reports another model) is refused at load (BundleError);
    `safe_command()` needs no bundle and is what a robot loop sends then.
    """

    def __init__(self, bundle: str, model_sha: str | None = None, commands: JumpQueue | None = None,
                 qp_unroll: bool | None = False, qp_matmul: str | None = "dot"):
        cfg, params, norm, hidden, header = load_bundle(bundle, model_sha)
        self.header = header
        self.fn = StepFn(cfg, hidden, qp_unroll, qp_matmul)
        if params is None:  # the controller alone: a zero policy outputs exactly 0 (protocol.policy_or_zero)
            params = jnp.zeros(policy.param_count(self.fn.env.observation_size, self.fn.env.action_size, hidden))
            norm = policy.init_normalizer(self.fn.env.observation_size)
        self.params, self.norm = params, norm
        self.dt = self.fn.dt
        self.commands = JumpQueue() if commands is None else commands
        self.counter = compile_counter()
        self._init, self._tick = self.fn.compile(params, norm)
        self._unflatten = self.fn.state_codec()[1]
        self._safe = safe_command(cfg.stack.motor)
        self._x = np.empty(IN_SIZE, self.fn.dtype)  # the tick's input vector, filled in place each tick
        self._state: tuple | None = None  # the DeployState as it crosses the compiled call (StepFn.state_codec)
        self.fault: str | None = "not reset"
        self.task = np.zeros(3, np.float32)
        self.steps = 0
        self._t_last: float | None = None
        self.used_prep = False

    @property
    def cfg(self) -> EnvConfig:
        return self.fn.cfg

    @property
    def state(self) -> DeployState | None:
        """The controller's state (for inspection; not on the tick's path)."""
        return None if self._state is None else self._unflatten(*self._state)

    # --------------------------------------------------------------------------------------------- checks
    @staticmethod
    def check(s: Sensors) -> str | None:
        """Why `s` cannot be used (None: it can)."""
        for name, n in (("quat", 4), ("gyro", 3), ("accel", 3), ("q", 12), ("qd", 12)):
            v = getattr(s, name, None)
            if v is None:
                return f"sensor {name} missing"
            v = np.asarray(v)
            if v.shape != (n,):
                return f"sensor {name} has shape {v.shape}, expected ({n},)"
            if not np.all(np.isfinite(v)):
                return f"sensor {name} is not finite: {np.array2string(v, precision=3)}"
        n = float(np.linalg.norm(np.asarray(s.quat, np.float64)))
        if abs(n - 1.0) > QUAT_TOL:
            return f"IMU quaternion has norm {n:.4f}, not 1 (tolerance {QUAT_TOL})"
        for name, n in (("foot_contact", 4), ("base_state", 6)):
            v = getattr(s, name, None)
            if v is not None and np.asarray(v).shape != (n,):
                return f"sensor {name} has shape {np.asarray(v).shape}, expected ({n},)"
            if v is not None and not np.all(np.isfinite(np.asarray(v, np.float64))):
                return f"sensor {name} is not finite"
        return None

    # --------------------------------------------------------------------------------------------- use
    def reset(self, s: Sensors, base_pos=None) -> None:
        """Start (again) from standing still with these sensors; the first queued jump starts now."""
        why = self.check(s)
        if why is not None:
            raise Fault(f"reset: {why}")
        self.task = self.commands.next(0)
        dt = self.fn.dtype  # (the given position in the controller's dtype: a float64 run starts where it is told)
        pos = np.full(3, np.nan, dt) if base_pos is None else np.asarray(base_pos, dt)
        self._state = self._init(np.asarray(s.quat, dt), np.asarray(s.q, dt), np.asarray(self.task, dt),
                                np.asarray(pos, dt))
        self.fault, self.steps, self.used_prep = None, 0, False
        self._t_last = s.t

    def step(self, s: Sensors) -> MotorCommand:
        """One tick: the motor command for these sensors (the safe command once faulted)."""
        if self.fault is not None:
            return self._safe
        t = time.monotonic() if s.t is None else float(s.t)
        why = self.check(s)
        if why is None and self._t_last is not None and t - self._t_last > 2.0 * self.dt + 1e-9:
            why = f"stale tick: {1e3 * (t - self._t_last):.2f} ms since the last one (period {1e3 * self.dt:g} ms)"
        if why is not None:
            self.fault = why
            return self._safe
        self._t_last = t
        if self.steps > 0 and self.steps % self.fn.n_cycle == 0:
            self.task = self.commands.next(self.steps)
        vec, step, out = self._tick(*self._state, self.fn.pack(s, self.task, self._x))
        out = np.asarray(out)
        if not out[OUT["ok"]][0] > 0.5:
            self.fault = "the controller's command or filter turned non-finite"
            return self._safe
        self._state, self.steps = (vec, step), self.steps + 1
        self.used_prep = self.used_prep or bool(out[OUT["use_prep"]][0] > 0.5)
        return MotorCommand(q_des=out[OUT["q_des"]], qd_des=out[OUT["qd_des"]], tau_ff=out[OUT["tau_ff"]],
                            kp=self.fn.motor_kp * out[OUT["kp_scale"]], kd=self.fn.motor_kd * out[OUT["kd_scale"]])


@contextlib.contextmanager
def no_gc_pauses():
    """For a real-time loop: the objects alive at its start frozen out of the garbage collector (gc.freeze) and
    automatic collection off inside it, so that no tick pays for a collection of the whole heap (JAX's, MuJoCo's).
    Objects freed by reference counting go at once as usual; cyclic garbage the loop makes waits for the
    collection on exit, where the collector is restored."""
    was = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was:
            gc.enable()
        gc.collect()


def percentiles_ms(seconds) -> dict:
    """p50 / p99 / max of durations in seconds, in ms."""
    x = np.asarray(seconds, np.float64) * 1e3
    if x.size == 0:
        return {"p50_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan}
    return {"p50_ms": float(np.percentile(x, 50)), "p99_ms": float(np.percentile(x, 99)), "max_ms": float(x.max())}
