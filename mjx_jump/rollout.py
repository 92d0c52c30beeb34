"""Rollouts: the stack under body commands (`make_rollout`, `rollout`), and the one episode loop of the jumping env
(`episode`) with the chunked (task, trial) runs of the evaluations (`trial_keys`, `chunked_trials`)."""
from __future__ import annotations

import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_jump import policy
from mjx_jump.robot import TORQUE_LIMIT
from mjx_jump.stack import Stack, StackState, StepInfo, full_precision
from mjx_jump.wbc import BodyCommand


@struct.dataclass
class SineCommand:
    """Body command = centre pose + sinusoids on base position and roll/pitch/yaw (pose, velocity, acceleration
    are the analytic derivatives). All four feet in stance; swing targets unused."""

    center_pos: jax.Array  # (3,)
    center_rpy: jax.Array  # (3,)
    amp_pos: jax.Array  # (3,)
    amp_rpy: jax.Array  # (3,)
    freq_hz: jax.Array  # ()

    @staticmethod
    def stand(height: float = 0.27, amp_pos=(0.0, 0.0, 0.0), amp_rpy=(0.0, 0.0, 0.0),
              freq_hz: float = 1.0) -> "SineCommand":
        """Level stance at `height` plus optional sinusoids (amplitudes in m and rad)."""
        f32 = lambda x: jnp.asarray(x, jnp.float32)
        cmd = SineCommand(center_pos=f32([0.0, 0.0, height]), center_rpy=f32([0.0, 0.0, 0.0]),
                          amp_pos=f32(amp_pos), amp_rpy=f32(amp_rpy), freq_hz=f32(freq_hz))
        for name in ("amp_pos", "amp_rpy"):
            if getattr(cmd, name).shape != (3,):
                raise ValueError(f"SineCommand.{name} must have 3 entries, got {getattr(cmd, name).shape}")
        return cmd

    @staticmethod
    def batch(commands: "list[SineCommand]") -> "SineCommand":
        """Stack commands along a new leading (env) axis."""
        return jax.tree.map(lambda *xs: jnp.stack(xs), *commands)

    def __call__(self, t) -> BodyCommand:
        w = 2.0 * jnp.pi * self.freq_hz
        s, c = jnp.sin(w * t), jnp.cos(w * t)
        # Angular velocity/acceleration of a small-angle rpy sinusoid: rpy rates (exact for one axis at a time).
        return BodyCommand(pos=self.center_pos + self.amp_pos * s, rpy=self.center_rpy + self.amp_rpy * s,
                           lin_vel=self.amp_pos * w * c, ang_vel=self.amp_rpy * w * c,
                           lin_acc=-self.amp_pos * w * w * s, ang_acc=-self.amp_rpy * w * w * s)


def step_metrics(info: StepInfo, cmd: BodyCommand, friction_coef: float) -> dict:
    """Scalars per env and step: tracking errors, estimator errors, QP health and limit checks."""
    f = info.wbc.forces
    fz = f[:, 2]
    cone = jnp.max(jnp.maximum(jnp.abs(f[:, 0]), jnp.abs(f[:, 1])) - friction_coef * fz)
    return {
        "pos": info.true_pos, "rpy": info.true_rpy, "vel": info.true_vel,
        "pos_cmd": cmd.pos, "rpy_cmd": cmd.rpy,
        "est_vel_err": jnp.linalg.norm(info.est_vel - info.true_vel),
        "est_pos_err": jnp.linalg.norm(info.est_pos - info.true_pos),
        "qp_status": info.wbc.qp.status, "qp_prim_res": info.wbc.qp.prim_res,
        "cone_violation": cone,  # max over feet of |f_t|_inf - mu f_z (<= 0 inside the pyramid)
        "min_fz": jnp.min(fz),
        "tau_ff_ratio": jnp.max(jnp.abs(info.wbc.tau_ff_raw) / jnp.asarray(TORQUE_LIMIT)),
        "tau_ratio": jnp.max(jnp.abs(info.tau) / jnp.asarray(TORQUE_LIMIT)),
        "foot_contact": info.foot_contact, "body_clearance": info.body_clearance, "finite": info.finite,
        "command_ok": info.wbc.command_ok,
    }


def make_rollout(stack: Stack, n_steps: int, *, init_height: float = 0.27,
                 metrics_fn: Callable | None = None) -> Callable:
    """Jitted `run(commands, keys, init_noise) -> (final states, metrics)` for `n_steps` 500 Hz steps.

    `commands` is a pytree of per-env commands with a leading batch axis (e.g. a batched SineCommand), called as
    `command(t) -> BodyCommand`; `keys` (N, 2) seed the per-env initial joint perturbation, uniform in
    +-`init_noise` rad. Metrics come back as (T, N, ...) arrays. Compile once, call with any commands/keys of
    the same shapes. `metrics_fn(info, cmd)` overrides `step_metrics`; return {} to keep only final states.
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    metrics_fn = metrics_fn or (lambda info, cmd: step_metrics(info, cmd, stack.cfg.wbc.friction_coef))
    qpos0 = jnp.asarray(stack.stand_qpos(init_height))
    contact = jnp.ones(4)
    zeros43 = jnp.zeros((4, 3))

    def one_env(command, k, init_noise):
        dq = jax.random.uniform(k, (12,), minval=-1.0, maxval=1.0) * init_noise
        state = stack.init(qpos0.at[7:].add(dq))

        def body(s: StackState, _):
            cmd = command(s.step * stack.dt)
            s, info = stack.step(s, cmd, zeros43, zeros43, contact)
            return s, metrics_fn(info, cmd)

        return jax.lax.scan(body, state, None, length=n_steps)

    @jax.jit
    @full_precision
    def run(commands, keys, init_noise=0.0):
        final, metrics = jax.vmap(one_env, in_axes=(0, 0, None))(commands, keys, init_noise)
        return final, jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), metrics)

    return run


def rollout(stack: Stack, command, n_envs: int, n_steps: int, key: jax.Array, *, init_noise: float = 0.0,
            **kwargs):
    """Run `n_envs` Go1s for `n_steps` steps under one jit with the same `command` (unbatched); see make_rollout."""
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    commands = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n_envs,) + jnp.shape(x)), command)
    return make_rollout(stack, n_steps, **kwargs)(commands, jax.random.split(key, n_envs), init_noise)


SETTLE_STEPS = 50  # the CLI's statistics leave out the first 0.1 s, where the stack settles from its initial state
# ---------------------------------------------------------------------------------------------------------------
# The jumping env's episode loop (as Brax keeps one `acting` module for training and evaluation).

@struct.dataclass
class Transition:
    """One env step as the episode loop took it: the state before, the action, the pending step (after
    `env.control`, before physics: WBC output, torques) and the state after."""

    state: Any
    action: jax.Array
    pending: Any
    next: Any


@full_precision
def _env_step(env, state, action):
    """`env.step`, keeping the pending step for `collect` / `fold`."""
    p = env.control(state, action)
    return p, env.finish(p, env.advance(p))


def episode(env, act_fn: Callable, key, tasks=None, *, collect: Callable | None = None, fold=None,
            length: int | None = None):
    """One episode of `env` (unbatched; vmap and jit it at the call site): `env.reset(key, tasks)`, then a
    fixed-length `lax.scan` of `length` (default `env.episode_steps`) steps `env.step(state, act_fn(state))`. A
    terminated env keeps stepping (reward 0, its jump statistics latched), so every episode has the same length.

    act_fn(state) -> action, traced outside the step's full-precision scope (as a policy is, see `policy_actor`).
    collect(Transition) -> pytree, stacked over the steps into (T, ...) arrays; fold = (init, fn(acc, Transition)
    -> acc), carried through the episode (returns, observation statistics). Returns (final state, the folded
    accumulator or None, the collected arrays or None)."""
    s0 = env.reset(key) if tasks is None else env.reset(key, tasks)
    init, fn = (None, None) if fold is None else fold

    def body(carry, _):
        s, acc = carry
        a = act_fn(s)
        p, s2 = _env_step(env, s, a)
        t = Transition(s, a, p, s2)
        return (s2, acc if fn is None else fn(acc, t)), (None if collect is None else collect(t))

    (s, acc), ys = jax.lax.scan(body, (s0, init), None, length=env.episode_steps if length is None else length)
    return s, acc, ys


def policy_actor(flat, norm, hidden: int = policy.HIDDEN) -> Callable:
    """act_fn of a flat MLP policy and its observation normaliser (policy.apply on state.obs)."""
    return lambda s: policy.apply(flat, norm, s.obs, hidden)


def zero_actor(env) -> Callable:
    """act_fn of the zero action: the controller alone in the residual / controller_only presets."""
    return lambda s: jnp.zeros(env.action_size)


def episode_return(t: Transition):
    """collect function of the per-step rewards (their sum over the steps is the episode's return)."""
    return t.next.reward


def trial_keys(seed: int, trials: int) -> jax.Array:
    """Key of trial i = fold_in(PRNGKey(seed), i): independent of the batch size and of the task (common random
    numbers: trial i of every task and column starts from the same state)."""
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(trials, dtype=jnp.uint32))


def chunked_trials(run_chunk: Callable, tasks, n_jumps: int, trials: int, seed: int = 0, batch: int = 1024,
                   log: Callable[[str], None] | None = None) -> dict[str, np.ndarray]:
    """`trials` episodes per task, in chunks of W = min(batch, T * trials) episodes: arrays with leading axes
    (T tasks, trials[, ...]).

    tasks (T, 3): each repeated for the `n_jumps` jumps of a trial. Rows are task-major (row = task * trials +
    trial) with the key trial_keys(seed)[trial]; the last chunk is padded with copies of its last row, so every
    call has width W. run_chunk(keys (W, 2), tasks (W, n_jumps, 3)) -> {name: (W, ...) array}, NumPy in and out.
    A trial's result depends on its key, task and W only, not on where it falls among the chunks."""
    tasks = np.asarray(tasks, np.float32).reshape(-1, 3)
    n_tasks = tasks.shape[0]
    keys = np.asarray(trial_keys(seed, trials))
    rows_keys = np.tile(keys, (n_tasks, 1))
    rows_tasks = np.repeat(np.repeat(tasks[:, None, :], n_jumps, axis=1), trials, axis=0)
    out = chunked(run_chunk, (rows_keys, rows_tasks), batch, log)
    return {k: v.reshape((n_tasks, trials) + v.shape[1:]) for k, v in out.items()}


def chunked(run_chunk: Callable, rows: tuple, batch: int, log: Callable[[str], None] | None = None) -> dict:
    """run_chunk(*rows[idx]) over the N rows of the arrays in `rows` in chunks of W = min(batch, N) rows, the last
    padded with copies of its last row so every call has width W (one compile); {name: (N, ...) array}."""
    n = rows[0].shape[0]
    chunk = min(batch, n)
    parts = []
    for start in range(0, n, chunk):
        idx = np.minimum(np.arange(start, start + chunk), n - 1)
        t0 = time.perf_counter()
        out = run_chunk(*(r[idx] for r in rows))
        parts.append({k: np.asarray(v)[: min(chunk, n - start)] for k, v in out.items()})
        if log:
            log(f"  episodes {start + min(chunk, n - start)}/{n} ({time.perf_counter() - t0:.1f} s)")
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


__all__ = ["rollout", "make_rollout", "SineCommand", "step_metrics", "episode", "Transition", "policy_actor",
           "zero_actor", "episode_return", "trial_keys", "chunked_trials", "chunked"]


def main(argv=None):
    """CLI: track a stand / sine command with N envs and print tracking, estimator and QP statistics."""
    import argparse
    import time

    import numpy as np

    from mjx_jump import cli

    p = argparse.ArgumentParser(prog="python -m mjx_jump.rollout", description=main.__doc__)
    p.add_argument("--envs", type=int, default=4, help="parallel Go1s (default 4: CPU-sized)")
    p.add_argument("--steps", type=int, default=1000, help="500 Hz steps (default 1000 = 2 s)")
    p.add_argument("--height", type=cli.finite_float, default=0.27, help="commanded base height, m")
    p.add_argument("--z-amp", type=cli.finite_float, default=0.03, help="vertical sine amplitude, m")
    p.add_argument("--pitch-amp", type=cli.finite_float, default=0.1, help="pitch sine amplitude, rad")
    p.add_argument("--freq", type=cli.finite_float, default=1.0, help="sine frequency, Hz")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    if not (0.18 <= a.height <= 0.34):
        p.error(f"--height {a.height}: allowed range is [0.18, 0.34] m")
    if a.envs < 1:
        p.error(f"--envs {a.envs}: must be >= 1")
    if a.steps <= SETTLE_STEPS:
        p.error(f"--steps {a.steps}: must be > {SETTLE_STEPS} (the first {SETTLE_STEPS} steps settle and are "
                "left out of the statistics)")
    stack = Stack()
    cmd = SineCommand.stand(a.height, amp_pos=(0.0, 0.0, a.z_amp), amp_rpy=(0.0, a.pitch_amp, 0.0), freq_hz=a.freq)
    t0 = time.perf_counter()
    _, m = rollout(stack, cmd, a.envs, a.steps, jax.random.PRNGKey(a.seed), init_noise=0.03)
    m = jax.tree.map(np.asarray, jax.block_until_ready(m))
    wall = time.perf_counter() - t0
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))
    print(f"{a.envs} envs x {a.steps} steps in {wall:.1f} s (compile included) on {jax.devices()[0].device_kind}")
    print(f"height RMS error   {rms(m['pos'][SETTLE_STEPS:, :, 2] - m['pos_cmd'][SETTLE_STEPS:, :, 2]) * 1e3:8.2f} mm")
    print(f"pitch RMS error    {rms(m['rpy'][SETTLE_STEPS:, :, 1] - m['rpy_cmd'][SETTLE_STEPS:, :, 1]) * 1e3:8.2f} mrad")
    print(f"estimator vel RMS  {rms(m['est_vel_err']):8.3f} m/s")
    print(f"QP solved          {np.mean(m['qp_status'] == 0) * 100:8.1f} % of steps")
    print(f"max |tau|/limit    {m['tau_ratio'].max():8.3f}")


if __name__ == "__main__":
    from mjx_jump import cli
    cli.run_main("rollout", main)
