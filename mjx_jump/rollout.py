"""Jitted rollout API: N environments for T steps under one `jit`, returning per-step metrics."""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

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


__all__ = ["rollout", "make_rollout", "SineCommand", "step_metrics"]


def main(argv=None):
    """CLI: track a stand / sine command with N envs and print tracking, estimator and QP statistics."""
    import argparse
    import time

    import numpy as np

    p = argparse.ArgumentParser(prog="python -m mjx_jump.rollout", description=main.__doc__)
    p.add_argument("--envs", type=int, default=4, help="parallel Go1s (default 4: CPU-sized)")
    p.add_argument("--steps", type=int, default=1000, help="500 Hz steps (default 1000 = 2 s)")
    p.add_argument("--height", type=float, default=0.27, help="commanded base height, m")
    p.add_argument("--z-amp", type=float, default=0.03, help="vertical sine amplitude, m")
    p.add_argument("--pitch-amp", type=float, default=0.1, help="pitch sine amplitude, rad")
    p.add_argument("--freq", type=float, default=1.0, help="sine frequency, Hz")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    if not (0.18 <= a.height <= 0.34):
        p.error(f"--height {a.height}: allowed range is [0.18, 0.34] m")
    stack = Stack()
    cmd = SineCommand.stand(a.height, amp_pos=(0.0, 0.0, a.z_amp), amp_rpy=(0.0, a.pitch_amp, 0.0), freq_hz=a.freq)
    t0 = time.perf_counter()
    _, m = rollout(stack, cmd, a.envs, a.steps, jax.random.PRNGKey(a.seed), init_noise=0.03)
    m = jax.tree.map(np.asarray, jax.block_until_ready(m))
    wall = time.perf_counter() - t0
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))
    print(f"{a.envs} envs x {a.steps} steps in {wall:.1f} s (compile included) on {jax.devices()[0].device_kind}")
    print(f"height RMS error   {rms(m['pos'][50:, :, 2] - m['pos_cmd'][50:, :, 2]) * 1e3:8.2f} mm")
    print(f"pitch RMS error    {rms(m['rpy'][50:, :, 1] - m['rpy_cmd'][50:, :, 1]) * 1e3:8.2f} mrad")
    print(f"estimator vel RMS  {rms(m['est_vel_err']):8.3f} m/s")
    print(f"QP solved          {np.mean(m['qp_status'] == 0) * 100:8.1f} % of steps")
    print(f"max |tau|/limit    {m['tau_ratio'].max():8.3f}")


if __name__ == "__main__":
    main()
