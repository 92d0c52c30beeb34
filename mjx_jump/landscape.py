"""Reward landscape: episode returns along lines and planes of random directions in policy-parameter space."""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from mjx_jump import policy
from mjx_jump.env import JumpEnv


def random_directions(key, n_params: int, k: int) -> jax.Array:
    """k Gaussian directions in parameter space, each scaled to unit Euclidean norm, (k, n_params)."""
    d = jax.random.normal(key, (k, n_params), jnp.float32)
    return d / jnp.linalg.norm(d, axis=1, keepdims=True)


@functools.lru_cache(maxsize=16)
def _returns_fn(env: JumpEnv, hidden: int):
    from mjx_jump.train import make_evaluate
    return jax.jit(make_evaluate(env, hidden))


def returns(env: JumpEnv, params, normalizer, episodes: int, seed: int = 0, hidden: int = policy.HIDDEN) -> np.ndarray:
    """Mean return over `episodes` episodes for each row of params (M, P), in ONE batched call; every row uses the
    same episode seeds (common random numbers), so differences between rows come from the parameters alone."""
    params = jnp.asarray(params, jnp.float32)
    m = params.shape[0]
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    flat = jnp.repeat(params, episodes, axis=0)
    ks = jnp.tile(keys, (m, 1))
    r, _ = _returns_fn(env, hidden)(flat, normalizer, ks)
    return np.asarray(r, np.float64).reshape(m, episodes).mean(1)


def line(env, theta0, normalizer, direction, alphas, episodes: int = 4, seed: int = 0, hidden: int = policy.HIDDEN):
    """Returns at theta0 + alpha * direction for each alpha, (A,)."""
    a = jnp.asarray(alphas, jnp.float32)
    return returns(env, theta0[None, :] + a[:, None] * direction[None, :], normalizer, episodes, seed, hidden)


def plane(env, theta0, normalizer, d1, d2, alphas, betas, episodes: int = 4, seed: int = 0,
          hidden: int = policy.HIDDEN):
    """Returns at theta0 + alpha d1 + beta d2 on the grid (A, B)."""
    a, b = jnp.asarray(alphas, jnp.float32), jnp.asarray(betas, jnp.float32)
    grid = theta0[None, None, :] + a[:, None, None] * d1 + b[None, :, None] * d2
    r = returns(env, grid.reshape(-1, grid.shape[-1]), normalizer, episodes, seed, hidden)
    return r.reshape(len(a), len(b))


def survey(env, theta0, normalizer, line_dirs, alphas, d1, d2, betas, episodes: int = 4, seed: int = 0,
           hidden: int = policy.HIDDEN):
    """Every line (theta0 + alpha * line_dirs[i]) and the plane (theta0 + a d1 + b d2, a and b over `betas`) in ONE
    batched call (one compile per env, the largest batch for the GPU). Returns (lines (L, A), plane (B, B)), the
    same values as `line` and `plane` give one by one (every row uses the same episode seeds)."""
    a, b = jnp.asarray(alphas, jnp.float32), jnp.asarray(betas, jnp.float32)
    dirs = jnp.asarray(line_dirs, jnp.float32).reshape(-1, theta0.shape[0])
    lines = theta0[None, None, :] + a[None, :, None] * dirs[:, None, :]
    grid = theta0[None, None, :] + b[:, None, None] * d1 + b[None, :, None] * d2
    rows = jnp.concatenate([lines.reshape(-1, theta0.shape[0]), grid.reshape(-1, theta0.shape[0])])
    r = returns(env, rows, normalizer, episodes, seed, hidden)
    n = dirs.shape[0] * a.shape[0]
    return r[:n].reshape(dirs.shape[0], a.shape[0]), r[n:].reshape(b.shape[0], b.shape[0])


def roughness_1d(values, alphas) -> dict:
    """Total variation sum |r_{i+1} - r_i|, normalised TV (by the range of r), number of strict interior local
    maxima, and the finite-difference Lipschitz estimate max |dr / dalpha|."""
    r, x = np.asarray(values, float), np.asarray(alphas, float)
    dr = np.diff(r)
    tv = float(np.abs(dr).sum())
    span = float(r.max() - r.min())
    maxima = int(np.sum((r[1:-1] > r[:-2]) & (r[1:-1] > r[2:]))) if r.size >= 3 else 0
    return {"total_variation": tv, "tv_over_range": tv / span if span > 0 else 1.0, "local_maxima": maxima,
            "lipschitz": float(np.max(np.abs(dr / np.diff(x)))) if r.size >= 2 else 0.0}


def roughness_2d(values, alphas, betas) -> dict:
    """2-D analogues: total variation over both grid axes, strict local maxima (8-neighbourhood, interior), and
    the largest finite-difference slope along either axis."""
    r = np.asarray(values, float)
    da, db = np.diff(np.asarray(alphas, float)), np.diff(np.asarray(betas, float))
    ga, gb = np.diff(r, axis=0), np.diff(r, axis=1)
    tv = float(np.abs(ga).sum() + np.abs(gb).sum())
    maxima = 0
    for i in range(1, r.shape[0] - 1):
        for j in range(1, r.shape[1] - 1):
            nb = np.delete(r[i - 1:i + 2, j - 1:j + 2].ravel(), 4)
            maxima += int(np.all(r[i, j] > nb))
    lip = max(float(np.max(np.abs(ga / da[:, None]))) if ga.size else 0.0,
              float(np.max(np.abs(gb / db[None, :]))) if gb.size else 0.0)
    return {"total_variation": tv, "local_maxima": maxima, "lipschitz": lip}


# The notebook's settings by size: env overrides, line points (alphas), lines, episodes per point, plane points per
# axis. tiny: the test suite (one short in-place jump); cpu: 2 cores, ~10 min; gpu: the paper's 5-jump episode.
SIZES = {
    "tiny": {"env": {"tasks": ((0.0, 0.0, 0.0),), "gait.stance": 0.1, "gait.swing": 0.1},
             "alphas": (-1.0, 1.0, 5), "lines": 1, "episodes": 1, "plane": 3},
    "cpu": {"env": {}, "alphas": (-2.0, 2.0, 21), "lines": 2, "episodes": 1, "plane": 9},
    "gpu": {"env": {}, "alphas": (-2.0, 2.0, 41), "lines": 4, "episodes": 4, "plane": 21},
}


def study(presets, size: str, init_seed: int = 1, direction_seed: int = 7, seed: int = 0,
          env_overrides: dict | None = None) -> dict:
    """The notebook's survey: for each preset, the initial policy (init_params(PRNGKey(init_seed))), `lines` random
    unit directions and a plane of two more (PRNGKey(direction_seed)), all in one batched call per preset, and
    their roughness. env_overrides (dotted EnvConfig fields) go on top of the size's. Returns {preset: {alphas, lines, plane_axis, plane, rough_1d, rough_2d, n_params}}."""
    from mjx_jump.env import make_env

    if size not in SIZES:
        raise ValueError(f"size = {size!r}: allowed {sorted(SIZES)}")
    s = SIZES[size]
    alphas = np.linspace(*s["alphas"])
    b = np.linspace(alphas[0], alphas[-1], s["plane"])
    out = {}
    for preset in presets:
        env = make_env(preset, **{**s["env"], **(env_overrides or {})})
        n_params = policy.param_count(env.observation_size, env.action_size)
        theta0 = policy.init_params(jax.random.PRNGKey(init_seed), env.observation_size, env.action_size)
        norm = policy.init_normalizer(env.observation_size)
        dirs = random_directions(jax.random.PRNGKey(direction_seed), n_params, s["lines"] + 2)
        lines, grid = survey(env, theta0, norm, dirs[:s["lines"]], alphas, dirs[-2], dirs[-1], b, s["episodes"], seed)
        out[preset] = {"alphas": alphas, "lines": lines, "plane_axis": b, "plane": grid, "n_params": n_params,
                       "rough_1d": [roughness_1d(line_, alphas) for line_ in lines],
                       "rough_2d": roughness_2d(grid, b, b)}
    return out


def save_study(path: str, results: dict, meta: dict) -> None:
    """Write `study`'s arrays to path (.npz) with `meta` (size, device, command, revision...) as JSON inside."""
    import json
    arrays = {f"{p}/{k}": np.asarray(r[k]) for p, r in results.items() for k in ("alphas", "lines", "plane_axis",
                                                                                  "plane")}
    arrays["meta"] = np.asarray(json.dumps({**meta, "presets": list(results)}))
    np.savez_compressed(path, **arrays)


def load_study(path: str) -> tuple[dict, dict]:
    """(results, meta) as `study` returned and `save_study` wrote them; the roughness is recomputed from the arrays."""
    import json
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        results = {}
        for p in meta["presets"]:
            r = {k: z[f"{p}/{k}"] for k in ("alphas", "lines", "plane_axis", "plane")}
            r["rough_1d"] = [roughness_1d(line_, r["alphas"]) for line_ in r["lines"]]
            r["rough_2d"] = roughness_2d(r["plane"], r["plane_axis"], r["plane_axis"])
            results[p] = r
    return results, meta
