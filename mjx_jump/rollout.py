"""Jitted rollout API: N environments for T steps under one `jit`, returning per-step metrics."""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_jump.robot import TORQUE_LIMIT
from mjx_jump.stack import Stack, StackState, StepInfo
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
    def stand(height: float = 0.27, **amps) -> "SineCommand":
        z = np.zeros(3)
        return SineCommand(center_pos=jnp.array([0.0, 0.0, height]), center_rpy=jnp.zeros(3),
                           amp_pos=jnp.asarray(amps.get("amp_pos", z), jnp.float32),
                           amp_rpy=jnp.asarray(amps.get("amp_rpy", z), jnp.float32),
                           freq_hz=jnp.asarray(amps.get("freq_hz", 1.0), jnp.float32))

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


def rollout(stack: Stack, command: Callable[[jax.Array], BodyCommand] | SineCommand, n_envs: int, n_steps: int,
            key: jax.Array, *, init_height: float = 0.27, init_noise: float = 0.0,
            metrics_fn: Callable | None = None, jit: bool = True):
    """Run `n_envs` Go1s for `n_steps` 500 Hz steps under one jit; returns (final states, metrics (T, N, ...)).

    `command(t)` gives the body command at time t (a pytree such as SineCommand, or a closure); all feet stance.
    `init_noise` perturbs the initial joint angles (rad, uniform) per env. `metrics_fn(info, cmd)` overrides the
    default `step_metrics`; return {} to keep only the final states (benchmarks).
    """
    if n_envs < 1 or n_steps < 1:
        raise ValueError(f"n_envs and n_steps must be >= 1, got {n_envs}, {n_steps}")
    metrics_fn = metrics_fn or (lambda info, cmd: step_metrics(info, cmd, stack.cfg.wbc.friction_coef))
    qpos0 = jnp.asarray(stack.stand_qpos(init_height))
    contact = jnp.ones(4)
    zeros43 = jnp.zeros((4, 3))

    def one_env(k):
        dq = jax.random.uniform(k, (12,), minval=-init_noise, maxval=init_noise)
        state = stack.init(qpos0.at[7:].add(dq))

        def body(s: StackState, _):
            t = s.step * stack.dt
            cmd = command(t)
            s, info = stack.step(s, cmd, zeros43, zeros43, contact)
            return s, metrics_fn(info, cmd)

        return jax.lax.scan(body, state, None, length=n_steps)

    def run(keys):
        final, metrics = jax.vmap(one_env)(keys)
        return final, jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), metrics)

    keys = jax.random.split(key, n_envs)
    return (jax.jit(run) if jit else run)(keys)


__all__ = ["rollout", "SineCommand", "step_metrics"]
