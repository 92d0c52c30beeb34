"""Evaluation: batched episode rollouts of a JumpEnv with per-jump statistics and success rates."""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjx_jump.env import TERM_REASONS, JumpEnv, State


def make_episode_fn(env: JumpEnv, action_fn: Callable[[State], jax.Array] | None = None):
    """Jitted `run(keys) -> summary` over a batch of seeds: one full episode per key, under one jit.

    action_fn(state) gives the action (default: zeros, the controller alone). The summary holds per-env,
    per-jump arrays (apex, flight_time, landing_error, yaw_change, jump_completed), the return, and the
    termination reason/step; no per-step trajectories are kept (cheap at thousands of envs).
    """
    action_fn = action_fn or (lambda s: jnp.zeros(env.action_size))

    def one(key):
        s0 = env.reset(key)

        def body(s, _):
            s = env.step(s, action_fn(s))
            return s, s.reward

        s, rewards = jax.lax.scan(body, s0, None, length=env.episode_steps)
        keys = ("apex", "flight_time", "landing_error", "yaw_change", "jump_completed", "used_prep",
                "term_reason", "term_step", "tasks")
        out = {k: s.info[k] for k in keys}
        out["return"] = jnp.sum(rewards)
        out["done"] = s.done
        return out

    return jax.jit(jax.vmap(one))


def summarize(env: JumpEnv, out: dict) -> dict:
    """Success rates and per-jump statistics (mean/std over envs) as plain Python for JSON."""
    out = jax.tree.map(np.asarray, out)
    n = out["return"].shape[0]
    completed = out["jump_completed"] > 0.5  # (N, J): the jump finished without termination
    jumps = []
    for j in range(env.n_jumps):
        ok = completed[:, j]
        stat = lambda x: {"mean": float(np.nanmean(x[ok, j])) if ok.any() else None,
                          "std": float(np.nanstd(x[ok, j])) if ok.any() else None}
        jumps.append({
            "task": [float(v) for v in out["tasks"][0, j]],
            "success_rate": float(ok.mean()),
            "flight_time_s": stat(out["flight_time"]), "apex_height_m": stat(out["apex"]),
            "landing_error_m": stat(out["landing_error"]), "yaw_change_rad": stat(out["yaw_change"]),
            "real_flight_rate": float(np.mean(out["flight_time"][ok, j] >= 0.3)) if ok.any() else 0.0,
        })
    reasons = {r: int(np.sum(out["term_reason"] == i)) for i, r in enumerate(TERM_REASONS) if i > 0}
    return {
        "episodes": n,
        "episode_success_rate": float(np.mean(out["done"] == 0)),
        "return_mean": float(out["return"].mean()), "return_std": float(out["return"].std()),
        "terminations": reasons,
        "jumps": jumps,
    }
