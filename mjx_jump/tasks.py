"""The task space of versatile jumping: sampling an episode's jump tasks, and the versatility protocols' task sets.

A task is (dx, dy, dyaw) per jump in the heading frame at the start of the jump (dx forward, dy left, in metres;
dyaw in radians, counter-clockwise), the env's convention (`env.jump_target`). `sample` draws an episode's tasks
from a `TaskSpaceConfig` (it lives in config.py with the other typed configs; `env.reset(rng)` calls `sample` when
`EnvConfig.task_space.enabled`). The protocol generators below give the task sets of experiments/versatility.py:

  * omni-directional: `omni_tasks`, 12 directions x 3 distances, each a trial of identical jumps;
  * continuous: `continuous_config`, consecutive jumps to targets drawn afresh from the task space per jump;
  * jump-turn: `turn_tasks`, in-place turns up to 90 degrees per jump.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp

from mjx_jump.config import ConfigError, EnvConfig, TaskSpaceConfig

__all__ = ["TaskSpaceConfig", "PAPER_SEQUENCE", "sample", "sample_batch", "omni_tasks", "continuous_space",
           "continuous_config", "turn_tasks"]

# The paper's training episode (in place, 1 m forward, 0.5 m back, 0.2 m left, 0.2 m right): EnvConfig's default.
PAPER_SEQUENCE: tuple[tuple[float, float, float], ...] = EnvConfig().tasks


def _tile(seq, n_jumps: int) -> jax.Array:
    seq = jnp.asarray(seq, jnp.float32).reshape(-1, 3)
    return jnp.tile(seq, (-(-n_jumps // seq.shape[0]), 1))[:n_jumps]


def sample(key, space: TaskSpaceConfig, n_jumps: int, fixed=None) -> jax.Array:
    """(n_jumps, 3) float32 tasks (dx, dy, dyaw) of one episode drawn from `space` (see TaskSpaceConfig) with `key`.

    fixed: the sequence used with probability `space.fixed_sequence_prob` (default the paper's, repeated to
    n_jumps); (n_jumps, 3), or shorter and repeated. Pure: the same key gives the same tasks, so antithetic ARS
    rollouts that share an episode key share its tasks.
    """
    if isinstance(n_jumps, bool) or not isinstance(n_jumps, int) or n_jumps < 1:
        raise ConfigError(f"n_jumps = {n_jumps!r}: must be a positive integer")
    fixed = _tile(PAPER_SEQUENCE if fixed is None else fixed, n_jumps)
    k_fixed, k_kind, k_dir, k_dist, k_yaw = jax.random.split(key, 5)
    u = jax.random.uniform(k_kind, (n_jumps,))
    in_place = u < space.in_place_fraction
    turn = ~in_place & (u < space.in_place_fraction + space.turn_fraction)
    moving = ~(in_place | turn)
    theta = jax.random.uniform(k_dir, (n_jumps,), minval=-math.pi, maxval=math.pi)
    dist = jax.random.uniform(k_dist, (n_jumps,), minval=space.distance[0], maxval=space.distance[1])
    yaw = jax.random.uniform(k_yaw, (n_jumps,), minval=-space.max_yaw, maxval=space.max_yaw)
    dist = jnp.where(moving, dist, 0.0)
    yaw = jnp.where(turn | (moving & space.turn_while_moving), yaw, 0.0)
    drawn = jnp.stack([dist * jnp.cos(theta), dist * jnp.sin(theta), yaw], axis=-1)
    use_fixed = jax.random.uniform(k_fixed) < space.fixed_sequence_prob
    return jnp.where(use_fixed, fixed, drawn).astype(jnp.float32)


def sample_batch(keys, space: TaskSpaceConfig, n_jumps: int, fixed=None) -> jax.Array:
    """(B, n_jumps, 3): `sample` for each of the (B, 2) keys."""
    return jax.vmap(lambda k: sample(k, space, n_jumps, fixed))(jnp.asarray(keys))


# =============================================================================================================
# Protocols (experiments/versatility.py).

OMNI_DIRECTIONS = 12
OMNI_DISTANCES = (0.3, 0.6, 1.0)  # m
CONTINUOUS_JUMPS = 20
TURN_YAWS_DEG = (-90.0, -60.0, -45.0, -30.0, 30.0, 45.0, 60.0, 90.0)
PAPER_TURN_RATE = 3.5  # rad/s, the paper's simulated jump-turn's mean turning rate in the air (Fig. 4, right)


def omni_tasks(directions: int = OMNI_DIRECTIONS, distances: Sequence[float] = OMNI_DISTANCES
               ) -> dict[str, tuple[float, float, float]]:
    """{name: (dx, dy, 0)} for `directions` headings evenly spaced from straight ahead (0 deg) counter-clockwise
    (90 deg = left) times `distances`; names 'dir{deg:03d}_{dist}m', direction-major."""
    if isinstance(directions, bool) or not isinstance(directions, int) or not 1 <= directions <= 360:
        raise ConfigError(f"--directions {directions!r}: allowed range is [1, 360]")
    dists = [float(d) for d in distances]
    if not dists or not all(0.0 < d <= 2.0 for d in dists):
        raise ConfigError(f"--distances {list(distances)}: need at least one, each in (0, 2] m")
    out = {}
    for i in range(directions):
        deg = 360.0 * i / directions
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        for d in dists:
            out[f"dir{deg:05.1f}_{d:g}m"] = (round(d * c, 6) + 0.0, round(d * s, 6) + 0.0, 0.0)
    return out


def continuous_space(max_distance: float = 1.0, max_yaw: float = math.pi / 2) -> TaskSpaceConfig:
    """The continuous protocol's task space: every jump drawn afresh (any direction, distance uniform in
    [0, max_distance], yaw uniform in +-max_yaw), never the fixed sequence, no separate in-place/turn share."""
    return TaskSpaceConfig(enabled=True, distance=(0.0, float(max_distance)), max_yaw=float(max_yaw)).validate()


def continuous_config(cfg: EnvConfig, space: TaskSpaceConfig, n_jumps: int = CONTINUOUS_JUMPS) -> EnvConfig:
    """`cfg` for the continuous protocol: n_jumps consecutive jumps per episode, each drawn from `space` by
    `env.reset(key)` (the episode's tasks are in its info.tasks)."""
    if isinstance(n_jumps, bool) or not isinstance(n_jumps, int) or not 1 <= n_jumps <= 50:
        raise ConfigError(f"--continuous-jumps {n_jumps!r}: allowed range is [1, 50]")
    if not space.enabled:
        raise ConfigError("continuous_config: the task space must be enabled (TaskSpaceConfig.enabled)")
    return dataclasses.replace(cfg, tasks=((0.0, 0.0, 0.0),) * n_jumps, task_space=space).validate()


def turn_tasks(yaws_deg: Sequence[float] = TURN_YAWS_DEG) -> dict[str, tuple[float, float, float]]:
    """{name: (0, 0, dyaw)} for in-place jump-turns of `yaws_deg` degrees per jump; names 'turn{deg:+g}deg'."""
    yaws = [float(y) for y in yaws_deg]
    if not yaws or not all(abs(y) <= 180.0 for y in yaws):
        raise ConfigError(f"--turn-yaws-deg {list(yaws_deg)}: need at least one, each in [-180, 180]")
    return {f"turn{y:+g}deg": (0.0, 0.0, math.radians(y)) for y in yaws}

