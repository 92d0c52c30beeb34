"""The paper's continuous-jumping environment: `reset(rng) -> State`, `step(state, action) -> State` at 500 Hz."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_jump import accel, estimator, gait, kinematics, randomize, swing
from mjx_jump.config import EnvConfig, env_preset
from mjx_jump.robot import FOOT_RADIUS, quat_to_rot, rot_to_rpy
from mjx_jump.stack import Pending as StackPending
from mjx_jump.stack import Stack, StackState, full_precision
from mjx_jump.tasks import sample as sample_tasks
from mjx_jump.wbc import BodyCommand

OBS_SIZE = 29
TERM_REASONS = ("none", "height", "upright", "body_contact", "nonfinite")


@struct.dataclass
class State:
    """Brax/Playground-style env state; `stack` is the pipeline state (physics + estimator)."""

    stack: StackState
    obs: jax.Array
    reward: jax.Array
    done: jax.Array  # 1.0 once terminated (latched)
    metrics: dict
    info: dict


def _rz(yaw):
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap(a):
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def _yaw_of(quat):
    return rot_to_rpy(quat_to_rot(quat))[2]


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


def _jump_target(pos, yaw, task):
    """(jump start, landing target) as (x, y, yaw) for a task (dx, dy, dyaw) given in the heading frame."""
    start = jnp.concatenate([pos[:2], yaw[None]])
    return start, jnp.concatenate([pos[:2] + _rz(yaw)[:2, :2] @ task[:2], (yaw + task[2])[None]])


class JumpEnv:
    """Pronking Go1 jumping through a task sequence (default: in place, 1 m forward, 0.5 m back, 0.2 m left,
    0.2 m right). One step = one 500 Hz control step of the whole stack.

    Action (6,), in [-1, 1] (clipped) times `action_scale`: with the acceleration controller (presets
    `controller_only`, `residual`) a residual added to its [ax, ay, az, yaw_acc, roll, pitch]; without it
    (`policy_only`) the stance command itself. Zero action = the controller alone. Preset `e2e`: action (12,)
    = joint position offsets from the stand pose (times `e2e_scale`), held for 1/`e2e_rate_hz` s.
    """

    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg.validate()
        self.stack = Stack(cfg.stack)
        self.dt = self.stack.dt
        self.n_jumps = len(cfg.tasks)
        self.episode_steps = cfg.episode_steps
        self.tasks = np.asarray(cfg.tasks, np.float32)
        self._stand_q = jnp.asarray(self.stack.stand_qpos(cfg.init_height)[7:])
        self._reset_qpos = jnp.asarray(self.stack.stand_qpos(cfg.init_height), jnp.float32)  # NaN containment
        self._e2e_hold = int(round(1.0 / (cfg.e2e_rate_hz * self.dt)))

    @property
    def action_size(self) -> int:
        return 12 if self.cfg.control == "e2e" else accel.ACTION_SIZE

    @property
    def observation_size(self) -> int:
        return OBS_SIZE

    # ----------------------------------------------------------------------------------------------- reset
    @full_precision
    def reset(self, rng, tasks=None) -> State:
        """New episode. `tasks` (n_jumps, 3) of (dx, dy, dyaw) overrides the configured sequence, which is drawn
        from `rng` when cfg.task_space is enabled (mjx_jump.tasks.sample)."""
        cfg = self.cfg
        if tasks is None and cfg.task_space.enabled:  # its own stream: the other draws stay those of `rng`
            tasks = sample_tasks(jax.random.fold_in(rng, 11), cfg.task_space, self.n_jumps, self.tasks)
        tasks = jnp.asarray(self.tasks if tasks is None else tasks, jnp.float32)
        if tasks.shape != (self.n_jumps, 3):
            raise ValueError(f"tasks must have shape ({self.n_jumps}, 3) = (n_jumps, [dx, dy, dyaw]), got {tasks.shape}")
        k_q, k_yaw, rng = jax.random.split(rng, 3)
        qpos = jnp.asarray(self.stack.stand_qpos(cfg.init_height))
        dq = jax.random.uniform(k_q, (12,), minval=-1.0, maxval=1.0) * cfg.init_joint_noise
        yaw = jax.random.uniform(k_yaw, (), minval=-1.0, maxval=1.0) * cfg.init_yaw_range
        quat = jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)])
        qpos = qpos.at[3:7].set(quat).at[7:].add(dq)
        st = self.stack.init(qpos, key=jax.random.fold_in(rng, 7))  # (its own stream: nominal draws unchanged)
        nj = self.n_jumps
        start, target = _jump_target(qpos[0:3], yaw, tasks[0])
        start_est, target_est = _jump_target(st.est.position, yaw, tasks[0])
        info = {
            "step": jnp.zeros((), jnp.int32),
            "tasks": tasks,
            # landing target of the current jump: (x, y, yaw), in the true and in the estimator's frame
            "target": target, "target_est": target_est, "jump_start": start, "jump_start_est": start_est,
            "liftoff_feet": jnp.zeros((4, 3)),
            "apex": jnp.zeros(nj), "flight_time": jnp.zeros(nj), "landing_error": jnp.full(nj, jnp.nan),
            "yaw_change": jnp.full(nj, jnp.nan), "jump_completed": jnp.zeros(nj),
            "used_prep": jnp.zeros(nj),
            # why and when the episode terminated: TERM_REASONS index (0 = not terminated), control step
            "term_reason": jnp.zeros((), jnp.int32), "term_step": jnp.full((), -1, jnp.int32),
            "nonfinite_resets": jnp.zeros((), jnp.int32),  # steps whose state turned non-finite and was reset
        }
        if cfg.control == "e2e":
            info["joint_target"] = self._stand_q
        metrics = {k: jnp.zeros(()) for k in ("contact_mismatch", "flight", "height", "landing_error",
                                                "yaw_change", "r_position", "r_orientation", "r_contact",
                                                "nonfinite")}
        state = State(stack=st, obs=jnp.zeros(OBS_SIZE), reward=jnp.zeros(()), done=jnp.zeros(()),
                      metrics=metrics, info=info)
        obs = self._observe(st.est.position, st.est.velocity, quat, st.data.qvel[3:6], st.data.qpos[7:],
                            start_est, target_est, gait.phase(0, self.dt, cfg.gait))
        return state.replace(obs=obs)

    def _foot_touching(self, st: StackState):
        """Foot contact sensor: foot sphere within 2 mm of the floor (poses of the last sensed step)."""
        return st.data.geom_xpos[self.stack.foot_geoms, 2] < FOOT_RADIUS + 2e-3

    def _observe(self, pos, vel, quat, gyro, q, jump_start_est, target_est, ph):
        R = quat_to_rot(quat)
        rpy = rot_to_rpy(R)
        Rz = _rz(rpy[2])
        rel = Rz.T @ (pos - jump_start_est.at[2].set(0.0))
        to_target = Rz.T @ jnp.concatenate([target_est[:2] - pos[:2], jnp.zeros(1)])
        return jnp.concatenate([
            rel[0:2], pos[2:3], rpy, Rz.T @ vel, gyro, kinematics.foot_positions(q).reshape(12),
            to_target[0:2], _wrap(target_est[2] - rpy[2])[None], ph.cycle_time_left[None],
            ph.stance.astype(jnp.float32)[None]])

    # ----------------------------------------------------------------------------------------------- step
    @full_precision
    def step(self, state: State, action) -> State:
        """One 500 Hz step on MJX physics: `finish(p, advance(p))` with `p = control(state, action)`."""
        p = self.control(state, action)
        return self.finish(p, self.advance(p))

    def advance(self, pending: "StepPending"):
        """MJX physics of a pending step: the mjx.Data after applying `pending.tau` for one timestep."""
        return self.stack.advance(pending.stack)

    @full_precision
    def control(self, state: State, action, sensordata=None) -> "StepPending":
        """Everything of a step before physics: sensing, estimator, controllers, the policy's action, motors (delay
        line and motor model). The torques to apply are `.tau`. sensordata: the plant's sensor readings in place
        of MJX's (sim2sim: the C engine's; Stack.sense)."""
        cfg = self.cfg
        info = dict(state.info)
        k = info["step"]
        ph = gait.phase(k, self.dt, cfg.gait)
        jump = jnp.minimum(ph.cycle, self.n_jumps - 1)
        in_episode_jump = ph.cycle < self.n_jumps

        # Early touch-down: a foot that touches the ground in the second half of the flight is treated as in
        # stance (by the WBC, and by the acceleration controller, which then plans for the next lift-off)
        # rather than held stiffly as a swing leg. The filter trusts only legs that are in stance and touching.
        touching = self._foot_touching(state.stack)
        late_swing = (~ph.stance) & (ph.phase_time >= 0.5 * cfg.gait.swing)
        contact = jnp.maximum(ph.contact, (touching & late_swing).astype(jnp.float32))
        sensed = self.stack.sense(state.stack, contact * touching, sensordata)
        v = sensed.view
        d = sensed.data
        R = quat_to_rot(v.base_quat)
        rpy = rot_to_rpy(R)
        true_pos = d.qpos[0:3]
        true_yaw = _yaw_of(d.qpos[3:7])

        # New cycle: score the jump that just landed, then record the next target from the current pose.
        prev = ph.cycle - 1
        has_prev = ph.cycle_start & (prev >= 0) & (prev < self.n_jumps)
        prev_i = jnp.clip(prev, 0, self.n_jumps - 1)
        err = jnp.linalg.norm(true_pos[:2] - info["target"][:2])
        info["landing_error"] = jnp.where(has_prev, info["landing_error"].at[prev_i].set(err), info["landing_error"])
        yaw_chg = _wrap(true_yaw - info["jump_start"][2])
        info["yaw_change"] = jnp.where(has_prev, info["yaw_change"].at[prev_i].set(yaw_chg), info["yaw_change"])
        alive = 1.0 - state.done
        info["jump_completed"] = jnp.where(has_prev, info["jump_completed"].at[prev_i].set(alive),
                                           info["jump_completed"])
        task = jnp.where(in_episode_jump, info["tasks"][jump], 0.0)  # after the last jump: stand in place
        start, target = _jump_target(true_pos, true_yaw, task)
        start_est, target_est = _jump_target(v.base_pos, rpy[2], task)
        for key, val in (("target", target), ("target_est", target_est), ("jump_start", start),
                         ("jump_start_est", start_est)):
            info[key] = jnp.where(ph.cycle_start, val, info[key])

        if cfg.control == "e2e":
            # End-to-end baseline: joint position targets at e2e_rate_hz (zero-order hold) through the PD loop.
            a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
            a = jnp.where(jnp.isfinite(a), a, 0.0)
            new_target = self._stand_q + cfg.e2e_scale * a
            info["joint_target"] = jnp.where(k % self._e2e_hold == 0, new_target, info["joint_target"])
            sp = self.stack.control_joint_targets(sensed, info["joint_target"])
        else:
            # Stance: acceleration controller (+ residual). Displacement left to the target, world frame.
            r_feet = kinematics.foot_positions(v.q)
            feet_center = v.base_pos + R @ jnp.mean(r_feet, axis=0)
            disp = jnp.concatenate([info["target_est"][:2] - v.base_pos[:2], _wrap(info["target_est"][2] - rpy[2])[None]])
            yaw_rate = (R @ v.gyro)[2]
            early = jnp.any(contact > 0.5) & ~ph.stance
            t_left = jnp.where(early, ph.time_left + cfg.gait.stance, ph.time_left)  # to the next scheduled lift-off
            feet_world = v.base_pos + r_feet @ R.T  # (for accel.feasibility = "reach")
            ctrl = accel.accel_controller(cfg.accel, v.base_pos, v.base_vel, yaw_rate, feet_center, disp,
                                          t_left, cfg.gait.swing, ph.stance | early, feet=feet_world, yaw=rpy[2])
            a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0) * jnp.asarray(cfg.action_scale)
            a = jnp.where(jnp.isfinite(a), a, 0.0)
            act6 = ctrl.action + a if cfg.use_controller else a
            info["used_prep"] = info["used_prep"].at[jump].max(ctrl.use_prep.astype(jnp.float32))

            cmd = stance_command(cfg.desired_yaw_rate, v.base_pos, v.base_vel, rpy, act6, yaw_rate,
                                 ctrl.v_liftoff[3], ph.stance | early)

            # Swing: Raibert landing points, min-jerk flight trajectory (swing frame -> trunk frame; the swing frame
            # is the yaw frame unless attitude_compensation < 1, see swing.swing_frame).
            Rz = _rz(rpy[2])
            R_s = swing.swing_frame(cfg.swing, rpy[0], rpy[1])  # swing frame relative to the yaw frame
            R_rp = R_s.T @ Rz.T @ R  # trunk orientation relative to the swing frame
            feet_yaw = r_feet @ R_rp.T
            liftoff = ph.phase_time < 0.5 * self.dt
            info["liftoff_feet"] = jnp.where((~ph.stance) & liftoff, feet_yaw, info["liftoff_feet"])
            vel_yaw = R_s.T @ Rz.T @ v.base_vel
            v_des_yaw = R_s.T @ Rz.T @ jnp.concatenate([ctrl.v_liftoff[0:2], jnp.zeros(1)])
            landing = swing.raibert_landing(cfg.swing, vel_yaw, v_des_yaw, R_rp)
            sw_pos, sw_vel = swing.swing_trajectory(cfg.swing, info["liftoff_feet"], landing, ph.phase_time,
                                                    cfg.gait.swing)
            foot_pos_des = sw_pos @ R_rp  # R_rp^T p per row
            foot_vel_des = sw_vel @ R_rp

            sp = self.stack.control(sensed, cmd, foot_pos_des, foot_vel_des, contact)
        return StepPending(stack=sp, done=state.done, info=info, k=k, task=task, jump=jump,
                           in_episode_jump=in_episode_jump, has_prev=has_prev, err=err, yaw_chg=yaw_chg,
                           ph_contact=ph.contact)

    @full_precision
    def _contain(self, st: StackState, bad) -> StackState:
        """NaN containment: a stack state that turned non-finite is reset to the standing pose at the origin (the
        fields the next step reads: qpos, qvel, solver warm start, sensors, controls; the filter; the command delay
        line; the QP warm start), so the rest of the episode (already done, reward 0) integrates finite numbers. Counted in
        info['nonfinite_resets']."""
        d = st.data
        q0 = self._reset_qpos
        zero = lambda a: jnp.where(bad, jnp.zeros_like(a), a)
        d = d.replace(qpos=jnp.where(bad, q0, d.qpos), qvel=zero(d.qvel), qacc=zero(d.qacc),
                      qacc_warmstart=zero(d.qacc_warmstart), sensordata=zero(d.sensordata), ctrl=zero(d.ctrl))
        est0 = estimator.init(q0[0:3], q0[3:7], q0[7:], self.cfg.stack.estimator)
        est = jax.tree.map(lambda a, b: jnp.where(bad, a, b), est0, st.est)
        delay = st.cmd_delay
        if delay is not None:
            hold = jnp.concatenate([q0[7:], jnp.zeros(24, q0.dtype)])
            delay = jnp.where(bad, jnp.broadcast_to(hold, delay.shape), delay)
        if st.qp_x is not None:  # QP warm start back to a cold start
            st = st.replace(qp_x=zero(st.qp_x), qp_y=zero(st.qp_y))
        if st.qp_rho is not None:
            st = st.replace(qp_rho=zero(st.qp_rho))
        return st.replace(data=d, est=est, cmd_delay=delay)

    def finish(self, pending: "StepPending", next_data) -> State:
        """The next State (rewards, termination, metrics, observation) from the physics state after the step:
        `advance(pending)` on MJX, or another engine's qpos/qvel in `pending.stack.sensed.data` (Stack.finish)."""
        cfg = self.cfg
        info = dict(pending.info)
        k, task, jump, in_episode_jump = pending.k, pending.task, pending.jump, pending.in_episode_jump
        has_prev, err, yaw_chg, done_before = pending.has_prev, pending.err, pending.yaw_chg, pending.done
        st, sinfo = self.stack.finish(pending.stack, next_data)
        new_R = quat_to_rot(st.data.qpos[3:7])
        r = reward_terms(cfg, sinfo.true_pos[:2], info["target"][:2], task[:2], sinfo.true_rpy,
                         sinfo.foot_contact, pending.ph_contact)
        z = sinfo.true_pos[2]
        fell = terminated(cfg, z, new_R[2, 2], sinfo.body_clearance)
        est_finite = jnp.all(jnp.isfinite(st.est.x)) & jnp.all(jnp.isfinite(st.est.P))
        nonfinite = ~sinfo.finite | ~est_finite | ~jnp.isfinite(r["reward"])
        st = self._contain(st, nonfinite)
        info["nonfinite_resets"] = info["nonfinite_resets"] + nonfinite.astype(jnp.int32)
        done = jnp.maximum(done_before, (fell | nonfinite).astype(jnp.float32))
        reason = jnp.select([nonfinite, z < cfg.min_height, new_R[2, 2] < cfg.min_upright,
                             sinfo.body_clearance < 0.0], [4, 1, 2, 3], 0)
        first = (done_before == 0) & (done > 0)
        info["term_reason"] = jnp.where(first, reason, info["term_reason"])
        info["term_step"] = jnp.where(first, k, info["term_step"])
        reward = jnp.where(nonfinite | (done_before > 0), 0.0, r["reward"])
        mismatch, r_pos, r_ori, r_contact = -r["r_contact"], r["r_position"], r["r_orientation"], r["r_contact"]

        flight = jnp.all(~sinfo.foot_contact)
        live = (done_before == 0) & in_episode_jump
        info["apex"] = jnp.where(live, info["apex"].at[jump].max(z), info["apex"])
        info["flight_time"] = jnp.where(live & flight, info["flight_time"].at[jump].add(self.dt), info["flight_time"])
        info["step"] = k + 1
        metrics = {"contact_mismatch": mismatch.astype(jnp.float32), "flight": flight.astype(jnp.float32),
                   "height": z, "landing_error": jnp.where(has_prev, err, jnp.nan),
                   "yaw_change": jnp.where(has_prev, yaw_chg, jnp.nan), "r_position": r_pos,
                   "r_orientation": r_ori, "r_contact": r_contact.astype(jnp.float32),
                   "nonfinite": nonfinite.astype(jnp.float32)}
        ph_next = gait.phase(k + 1, self.dt, cfg.gait)
        quat, gyro, q = st.data.qpos[3:7], st.data.qvel[3:6], st.data.qpos[7:]
        rcfg = cfg.stack.randomization
        if st.dr is not None and rcfg.sensors:  # the policy sees the same kind of noisy IMU and encoders
            dr, (kn,) = randomize.next_keys(st.dr, 1)
            st = st.replace(dr=dr)
            quat, gyro, _, q, _ = randomize.sensor_noise(rcfg, kn, quat, gyro, jnp.zeros(3), q, jnp.zeros(12))
        obs = self._observe(st.est.position, st.est.velocity, quat, gyro, q, info["jump_start_est"],
                            info["target_est"], ph_next)
        obs = jnp.where(jnp.isfinite(obs), obs, 0.0)
        return State(stack=st, obs=obs, reward=reward, done=done, metrics=metrics, info=info)


@struct.dataclass
class StepPending:
    """A step after `JumpEnv.control`, before physics: the stack's pending motor torques and what `finish` needs."""

    stack: StackPending
    done: jax.Array  # the state's `done` before this step
    info: dict  # episode info updated by the sensing half of the step
    k: jax.Array  # control step index
    task: jax.Array  # (3,) this cycle's task
    jump: jax.Array  # index of the current jump
    in_episode_jump: jax.Array
    has_prev: jax.Array  # this step starts a cycle after a jump: err / yaw_chg score that jump
    err: jax.Array
    yaw_chg: jax.Array
    ph_contact: jax.Array  # (4,) scheduled contact

    @property
    def tau(self) -> jax.Array:
        """(12,) motor torques to apply for this step."""
        return self.stack.tau


def reward_terms(cfg: EnvConfig, pos_xy, target_xy, jump_xy, rpy, foot_contact, desired_contact) -> dict:
    """The paper's reward: r = r_alive + w_p r_position + w_o r_orientation + w_c r_contact.

    r_position = -|p_xy - target_xy|^2 / D, D = the jump's desired distance (at least `min_jump_distance`,
    so the in-place jump has a finite normaliser); r_orientation = -(roll^2 + pitch^2);
    r_contact = -sum_i 1(c_i != c_hat_i) over the four feet (actual vs scheduled contact).
    """
    dist = jnp.maximum(jnp.linalg.norm(jump_xy), cfg.min_jump_distance)
    r_pos = -jnp.sum((pos_xy - target_xy) ** 2) / dist
    r_ori = -(rpy[0] ** 2 + rpy[1] ** 2)
    r_contact = -jnp.sum(jnp.asarray(foot_contact, jnp.float32) != jnp.asarray(desired_contact, jnp.float32))
    reward = cfg.alive_bonus + cfg.w_position * r_pos + cfg.w_orientation * r_ori + cfg.w_contact * r_contact
    return {"reward": reward, "r_position": r_pos, "r_orientation": r_ori, "r_contact": r_contact}


def terminated(cfg: EnvConfig, height, upright_cos, body_clearance):
    """Early termination (paper): base below `min_height`, the trunk's up axis more than acos(min_upright) from
    vertical, or any non-foot body touching the ground (geometric clearance < 0)."""
    return (height < cfg.min_height) | (upright_cos < cfg.min_upright) | (body_clearance < 0.0)


def make_env(preset: str = "residual", **overrides) -> JumpEnv:
    """A JumpEnv from a named preset (`controller_only`, `residual`, `policy_only`) and field overrides,
    e.g. make_env("residual", **{"stack.wbc.qp_iterations": 15, "tasks": ((0.3, 0.0, 0.0),)})."""
    return JumpEnv(env_preset(preset, **overrides))
