"""The paper's jumping task: jump bookkeeping, observation, reward and termination around controller and stack."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_jump import gait, kinematics
from mjx_jump.config import EnvConfig, env_preset
from mjx_jump.controller import Controller, ControllerState
from mjx_jump.robot import LEGS, quat_to_rot, rot_to_rpy, rot_z, wrap_angle
from mjx_jump.stack import Actuation, Stack, StackState, full_precision
from mjx_jump.tasks import sample as sample_tasks

TERM_REASONS = ("none", "height", "upright", "body_contact", "nonfinite")
METRICS = ("contact_mismatch", "flight", "height", "landing_error", "yaw_change", "r_position", "r_orientation",
           "r_contact", "r_landing", "nonfinite")


def obs_layout() -> tuple[tuple[str, tuple[str, ...]], ...]:
    """The observation's parts in order, each (part, its component names): what `JumpEnv` concatenates and what
    an exported policy's header lists. Frames: the heading (yaw) frame; positions from the estimator."""
    return (("rel_xy", ("rel_x", "rel_y")),  # base position from the jump's start
            ("height", ("height",)),
            ("rpy", ("roll", "pitch", "yaw")),
            ("vel", ("vel_x", "vel_y", "vel_z")),
            ("gyro", ("gyro_x", "gyro_y", "gyro_z")),  # trunk frame
            ("feet", tuple(f"foot_{leg}_{c}" for leg in LEGS for c in "xyz")),  # trunk frame, leg kinematics
            ("to_target", ("to_target_x", "to_target_y")),
            ("yaw_to_target", ("yaw_to_target",)),
            ("cycle_time_left", ("cycle_time_left",)),
            ("stance", ("stance",)))


OBS_SIZE = sum(len(names) for _, names in obs_layout())


@struct.dataclass
class JumpInfo:
    """The task's bookkeeping: the jump sequence, the current jump's target, per-jump results, why it ended."""

    step: jax.Array  # () int32 control steps taken
    clock: jax.Array  # () int32 gait clock the schedule reads (gait.touchdown_clock; = step unless gait.touchdown_reset)
    tasks: jax.Array  # (J, 3) (dx, dy, dyaw) per jump, in the heading frame at the jump's start
    # The current jump's landing target and start pose, (x, y, yaw): true, and in the estimator's frame.
    target: jax.Array
    target_est: jax.Array
    jump_start: jax.Array
    jump_start_est: jax.Array
    apex: jax.Array  # (J,) highest base height, m
    flight_time: jax.Array  # (J,) s with every foot off the ground
    landing_error: jax.Array  # (J,) m from the target at the next cycle's start (NaN until then)
    yaw_change: jax.Array  # (J,) rad turned by then (NaN until then)
    jump_completed: jax.Array  # (J,) 1.0: the jump landed before any termination
    used_prep: jax.Array  # (J,) 1.0: the acceleration controller fell back to the preparation pose
    term_reason: jax.Array  # () int32 TERM_REASONS index (0 = not terminated)
    term_step: jax.Array  # () int32 control step of the termination (-1 = none)
    nonfinite_resets: jax.Array  # () int32 steps whose state turned non-finite and was reset
    nan_actions: jax.Array  # () int32 steps whose action had NaN entries (read as 0)


@struct.dataclass
class State:
    """Brax/Playground-style env state, one struct per layer: stack (physics + estimator), controller, task."""

    stack: StackState
    controller: ControllerState
    info: JumpInfo
    obs: jax.Array
    reward: jax.Array
    done: jax.Array  # 1.0 once terminated (latched)
    metrics: dict  # METRICS, scalars of the last step


@struct.dataclass
class Pending:
    """A step between control and physics: the env state as `control` left it, and the torques to apply."""

    state: State
    act: Actuation

    @property
    def tau(self) -> jax.Array:
        """(12,) motor torques to apply for this step."""
        return self.act.tau


def jump_target(pos, yaw, task):
    """(jump start, landing target) as (x, y, yaw) for a task (dx, dy, dyaw) given in the heading frame."""
    start = jnp.concatenate([pos[:2], yaw[None]])
    return start, jnp.concatenate([pos[:2] + rot_z(yaw)[:2, :2] @ task[:2], (yaw + task[2])[None]])


class JumpEnv:
    """Pronking Go1 jumping through a task sequence (default: in place, 1 m forward, 0.5 m back, 0.2 m left,
    0.2 m right). One step = one 500 Hz control step: env -> controller -> stack -> physics -> env.
    The action is the controller's (mjx_jump.controller.Controller): zero = the controller alone."""

    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg.validate()
        self.stack = Stack(cfg.stack)
        self.dt = self.stack.dt
        self.n_jumps = len(cfg.tasks)
        self.episode_steps = cfg.episode_steps
        self.tasks = np.asarray(cfg.tasks, np.float32)
        self.controller = Controller(cfg, self.dt, self.stack.stand_qpos(cfg.init_height)[7:])
        self._reset_qpos = jnp.asarray(self.stack.stand_qpos(cfg.init_height), jnp.float32)  # NaN containment

    @property
    def action_size(self) -> int:
        return self.controller.action_size

    @property
    def observation_size(self) -> int:
        return OBS_SIZE

    @full_precision
    def reset(self, rng, tasks=None) -> State:
        """New episode. `tasks` (n_jumps, 3) of (dx, dy, dyaw) overrides the configured sequence, which is drawn
        from `rng` when cfg.task_space is enabled (mjx_jump.tasks.sample)."""
        cfg, nj = self.cfg, self.n_jumps
        if tasks is None and cfg.task_space.enabled:
            tasks = self.draw_tasks(rng)
        tasks = jnp.asarray(self.tasks if tasks is None else tasks, jnp.float32)
        if tasks.shape != (nj, 3):
            raise ValueError(f"tasks must have shape ({nj}, 3) = (n_jumps, [dx, dy, dyaw]), got {tasks.shape}")
        k_q, k_yaw, rng = jax.random.split(rng, 3)
        qpos = jnp.asarray(self.stack.stand_qpos(cfg.init_height))
        dq = jax.random.uniform(k_q, (12,), minval=-1.0, maxval=1.0) * cfg.init_joint_noise
        yaw = jax.random.uniform(k_yaw, (), minval=-1.0, maxval=1.0) * cfg.init_yaw_range
        quat = jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)])
        qpos = qpos.at[3:7].set(quat).at[7:].add(dq)
        st = self.stack.init(qpos, key=jax.random.fold_in(rng, 7))  # (its own stream: nominal draws unchanged)
        start, target = jump_target(qpos[0:3], yaw, tasks[0])
        start_est, target_est = jump_target(st.est.position, yaw, tasks[0])
        i32 = lambda v: jnp.full((), v, jnp.int32)
        info = JumpInfo(step=i32(0), clock=i32(0), tasks=tasks, target=target, target_est=target_est, jump_start=start,
                        jump_start_est=start_est, apex=jnp.zeros(nj), flight_time=jnp.zeros(nj),
                        landing_error=jnp.full(nj, jnp.nan), yaw_change=jnp.full(nj, jnp.nan),
                        jump_completed=jnp.zeros(nj), used_prep=jnp.zeros(nj), term_reason=i32(0),
                        term_step=i32(-1), nonfinite_resets=i32(0), nan_actions=i32(0))
        obs = self.observe(st.est.position, st.est.velocity, quat, st.data.qvel[3:6], st.data.qpos[7:],
                            start_est, target_est, gait.phase(0, self.dt, cfg.gait))
        return State(stack=st, controller=self.controller.init(), info=info, obs=obs, reward=jnp.zeros(()),
                     done=jnp.zeros(()), metrics={k: jnp.zeros((), jnp.float32) for k in METRICS})

    def draw_tasks(self, rng) -> jax.Array:
        """(n_jumps, 3): the tasks `reset(rng)` draws from cfg.task_space (mjx_jump.tasks.sample), from a stream of
        their own so that reset's other draws stay those of `rng`. Passed to reset explicitly they give the same
        episode, so a caller can draw them outside the compiled episode and share one program across task sets."""
        return sample_tasks(jax.random.fold_in(rng, 11), self.cfg.task_space, self.n_jumps, self.tasks)

    @full_precision
    def step(self, state: State, action) -> State:
        """One 500 Hz step on MJX physics: `finish(p, advance(p))` with `p = control(state, action)`."""
        pending = self.control(state, action)
        return self.finish(pending, self.advance(pending))

    @full_precision
    def control(self, state: State, action, sensordata=None) -> Pending:
        """The step up to the torques, no physics: gait schedule, sensing and filter, the jump's bookkeeping, the
        controller, WBC and motors. sensordata: the plant's sensors in place of MJX's (sim2sim; Stack.sense)."""
        action = self._check_action(action)
        info = state.info
        touching = self.stack.foot_contact(state.stack)
        info = info.replace(clock=gait.touchdown_clock(info.clock, touching, self.dt, self.cfg.gait))
        ph = gait.phase(info.clock, self.dt, self.cfg.gait)
        contact = self.controller.contact(ph, touching)
        stack, view = self.stack.sense(state.stack, contact * touching, sensordata)  # filter: stance legs touching
        info = self._new_cycle(info, ph, stack.data.qpos, view.base_pos, view.base_quat, state.done)
        ctrl, inp, use_prep = self.controller.step(state.controller, view, ph, contact, info.target_est, action,
                                                   info.jump_start_est)
        info = info.replace(used_prep=info.used_prep.at[self._jump(ph)].max(use_prep.astype(jnp.float32)),
                            nan_actions=info.nan_actions + jnp.any(jnp.isnan(action)).astype(jnp.int32))
        stack, act = self.stack.control(stack, view, inp)
        return Pending(state=state.replace(stack=stack, controller=ctrl, info=info), act=act)

    @full_precision
    def advance(self, pending: Pending):
        """MJX physics of a pending step: the mjx.Data after applying `pending.tau` for one timestep."""
        return self.stack.advance(pending.state.stack, pending.act)

    @full_precision
    def finish(self, pending: Pending, next_data) -> State:
        """The next State (reward, termination, bookkeeping, observation) from the physics state after the step:
        `advance(pending)` on MJX, or another engine's qpos/qvel in `pending.state.stack.data` (Stack.finish)."""
        cfg, s = self.cfg, pending.state
        info, done_before = s.info, s.done
        ph = gait.phase(info.clock, self.dt, cfg.gait)
        stack, si = self.stack.finish(s.stack, pending.act, next_data)
        r = reward_terms(cfg, si.true_pos[:2], info.target, self._task(info, ph)[:2], si.true_rpy,
                         si.foot_contact, ph.contact)
        has_prev, prev = self._scored(ph)
        r_landing = jnp.zeros(())
        if cfg.w_landing > 0.0:  # static config (off: the paper's reward)
            scored = landing_term(cfg, info.landing_error[prev], info.yaw_change[prev], info.tasks[prev])
            r_landing = jnp.where(has_prev, scored, 0.0)
            r = {**r, "reward": r["reward"] + cfg.w_landing * r_landing}
        z, upright = si.true_pos[2], quat_to_rot(stack.data.qpos[3:7])[2, 2]
        fell = terminated(cfg, z, upright, si.body_clearance)
        est_finite = jnp.all(jnp.isfinite(stack.est.x)) & jnp.all(jnp.isfinite(stack.est.P))
        nonfinite = ~si.finite | ~est_finite | ~jnp.isfinite(r["reward"])
        stack = self.stack.reset_where(nonfinite, stack, self._reset_qpos)
        done = jnp.maximum(done_before, (fell | nonfinite).astype(jnp.float32))
        reward = jnp.where(nonfinite | (done_before > 0), 0.0, r["reward"])
        reason = jnp.select([nonfinite, z < cfg.min_height, upright < cfg.min_upright, si.body_clearance < 0.0],
                            [4, 1, 2, 3], 0)
        first = (done_before == 0) & (done > 0)
        flight = jnp.all(~si.foot_contact)
        live = (done_before == 0) & (ph.cycle < self.n_jumps)
        jump = self._jump(ph)
        info = info.replace(
            nonfinite_resets=info.nonfinite_resets + nonfinite.astype(jnp.int32),
            term_reason=jnp.where(first, reason, info.term_reason), term_step=jnp.where(first, info.step, info.term_step),
            apex=jnp.where(live, info.apex.at[jump].max(z), info.apex),
            flight_time=jnp.where(live & flight, info.flight_time.at[jump].add(self.dt), info.flight_time),
            step=info.step + 1, clock=info.clock + 1)
        metrics = {"contact_mismatch": -r["r_contact"], "flight": flight,
                   "height": z, "landing_error": jnp.where(has_prev, info.landing_error[prev], jnp.nan),
                   "yaw_change": jnp.where(has_prev, info.yaw_change[prev], jnp.nan),
                   "r_position": r["r_position"], "r_orientation": r["r_orientation"],
                   "r_contact": r["r_contact"], "r_landing": r_landing, "nonfinite": nonfinite}
        # one fixed type per metric, reset's included: a state whose leaf types change after the first step makes
        # every jitted function of it (a Python loop over jit(step), a control/physics split) compile twice
        metrics = {k: jnp.asarray(v, jnp.float32) for k, v in metrics.items()}
        stack, quat, gyro, q = self.stack.proprioception(stack)  # the policy sees the noisy IMU and encoders
        obs = self.observe(stack.est.position, stack.est.velocity, quat, gyro, q, info.jump_start_est,
                            info.target_est, gait.phase(info.clock, self.dt, cfg.gait))
        obs = jnp.where(jnp.isfinite(obs), obs, 0.0)
        return State(stack=stack, controller=s.controller, info=info, obs=obs, reward=reward, done=done,
                     metrics=metrics)

    # ------------------------------------------------------------------------------------- task bookkeeping
    def _check_action(self, action):
        action = jnp.asarray(action)
        if action.shape != (self.action_size,):
            raise ValueError(f"action must have shape ({self.action_size},) per env ({self.cfg.control} control), "
                             f"got shape {action.shape}")
        return action

    def _jump(self, ph: gait.GaitPhase):
        """Index of the current jump (the last one after the sequence)."""
        return jnp.minimum(ph.cycle, self.n_jumps - 1)

    def _task(self, info: JumpInfo, ph: gait.GaitPhase):
        """The current jump's (dx, dy, dyaw); after the last jump: stand in place."""
        return jnp.where(ph.cycle < self.n_jumps, info.tasks[self._jump(ph)], 0.0)

    def _scored(self, ph: gait.GaitPhase):
        """(this step starts the cycle after a jump, that jump's index): the step that scores it."""
        prev = ph.cycle - 1
        return ph.cycle_start & (prev >= 0) & (prev < self.n_jumps), jnp.clip(prev, 0, self.n_jumps - 1)

    def _new_cycle(self, info: JumpInfo, ph: gait.GaitPhase, qpos, pos_est, quat_est, done) -> JumpInfo:
        """At a cycle's start: score the jump that just landed, then record the next target from the current pose
        (true, and as the estimator sees it)."""
        true_pos, true_yaw = qpos[0:3], rot_to_rpy(quat_to_rot(qpos[3:7]))[2]
        has_prev, prev = self._scored(ph)
        scored = lambda x, v: jnp.where(has_prev, x.at[prev].set(v), x)
        task = self._task(info, ph)
        start, target = jump_target(true_pos, true_yaw, task)
        start_est, target_est = jump_target(pos_est, rot_to_rpy(quat_to_rot(quat_est))[2], task)
        new = lambda v, old: jnp.where(ph.cycle_start, v, old)
        return info.replace(
            landing_error=scored(info.landing_error, jnp.linalg.norm(true_pos[:2] - info.target[:2])),
            yaw_change=scored(info.yaw_change, wrap_angle(true_yaw - info.jump_start[2])),
            jump_completed=scored(info.jump_completed, 1.0 - done),
            target=new(target, info.target), target_est=new(target_est, info.target_est),
            jump_start=new(start, info.jump_start), jump_start_est=new(start_est, info.jump_start_est))

    def observe(self, pos, vel, quat, gyro, q, jump_start_est, target_est, ph):
        """The policy's observation (obs_layout), from the estimator's position and velocity and the IMU/encoders."""
        rpy = rot_to_rpy(quat_to_rot(quat))
        Rz = rot_z(rpy[2])
        rel = Rz.T @ (pos - jump_start_est.at[2].set(0.0))
        to_target = Rz.T @ jnp.concatenate([target_est[:2] - pos[:2], jnp.zeros(1)])
        parts = {"rel_xy": rel[0:2], "height": pos[2:3], "rpy": rpy, "vel": Rz.T @ vel, "gyro": gyro,
                 "feet": kinematics.foot_positions(q).reshape(12), "to_target": to_target[0:2],
                 "yaw_to_target": wrap_angle(target_est[2] - rpy[2])[None],
                 "cycle_time_left": ph.cycle_time_left[None], "stance": ph.stance.astype(jnp.float32)[None]}
        for name, names in obs_layout():
            assert parts[name].shape == (len(names),), (name, parts[name].shape)
        return jnp.concatenate([parts[name] for name, _ in obs_layout()])


def jump_normaliser(cfg: EnvConfig, jump_xy):
    """D of the position and landing terms: the jump's desired distance, at least `min_jump_distance` (so the
    in-place jump has a finite normaliser)."""
    return jnp.maximum(jnp.linalg.norm(jump_xy), cfg.min_jump_distance)


def reward_terms(cfg: EnvConfig, pos_xy, target, jump_xy, rpy, foot_contact, desired_contact) -> dict:
    """The paper's reward: r = r_alive + w_p r_position + w_o r_orientation + w_c r_contact (+ w_y r_yaw, ours).

    `target` = the landing target (x, y, yaw). r_position = -|p_xy - target_xy|^2 / D, D = the jump's desired
    distance (at least `min_jump_distance`, so the in-place jump has a finite normaliser); r_orientation =
    -(roll^2 + pitch^2); r_contact = -sum_i 1(c_i != c_hat_i) over the four feet (actual vs scheduled contact);
    r_yaw = -wrap(target_yaw - yaw)^2 (weight `w_yaw`, 0 in the paper's reward).
    """
    r_pos = -jnp.sum((pos_xy - target[:2]) ** 2) / jump_normaliser(cfg, jump_xy)
    r_ori = -(rpy[0] ** 2 + rpy[1] ** 2)
    r_contact = -jnp.sum(jnp.asarray(foot_contact, jnp.float32) != jnp.asarray(desired_contact, jnp.float32))
    r_yaw = -wrap_angle(target[2] - rpy[2]) ** 2
    reward = cfg.alive_bonus + cfg.w_position * r_pos + cfg.w_orientation * r_ori + cfg.w_contact * r_contact
    reward = reward + cfg.w_yaw * r_yaw
    return {"reward": reward, "r_position": r_pos, "r_orientation": r_ori, "r_contact": r_contact, "r_yaw": r_yaw}


def landing_term(cfg: EnvConfig, landing_error, yaw_change, task):
    """r_landing = -(landing_error^2 / D + wrap(yaw_change - task yaw)^2) for a scored jump of `task` (dx, dy, dyaw),
    D = max(|(dx, dy)|, min_jump_distance) as in the position term (weight `w_landing`, 0 in the paper's reward)."""
    return -(landing_error**2 / jump_normaliser(cfg, task[:2]) + wrap_angle(yaw_change - task[2]) ** 2)


def terminated(cfg: EnvConfig, height, upright_cos, body_clearance):
    """Early termination (paper): base below `min_height`, the trunk's up axis more than acos(min_upright) from
    vertical, or any non-foot body touching the ground (geometric clearance < 0)."""
    return (height < cfg.min_height) | (upright_cos < cfg.min_upright) | (body_clearance < 0.0)


def make_env(preset: str = "residual", **overrides) -> JumpEnv:
    """A JumpEnv from a named preset (`controller_only`, `residual`, `policy_only`, `e2e`, `residual_plus`) and
    field overrides, e.g. make_env("residual", **{"stack.wbc.qp_iterations": 15, "tasks": ((0.3, 0.0, 0.0),)})."""
    return JumpEnv(env_preset(preset, **overrides))
