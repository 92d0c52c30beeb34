"""Augmented Random Search (Mania et al. 2018, V2-t) in pure JAX, directions sharded over all devices."""
from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from mjx_jump import policy
from mjx_jump.fields import Checked, _check, bounded, flag

# evaluate(params_batch (M, P), normalizer, keys (M, 2)) -> (returns (M,), obs_stats: policy.Normalizer with a
# leading (M,) axis: the statistics of the observations each rollout saw while not terminated)
Evaluate = Callable[[jax.Array, policy.Normalizer, jax.Array], tuple[jax.Array, policy.Normalizer]]


@dataclasses.dataclass(frozen=True)
class ARSConfig(Checked):
    """ARS V2-t hyperparameters. Defaults: the GPU / paper-scale run (see `ARS_PRESETS`)."""

    num_directions: int = bounded(256, 1, 1 << 20, integer=True)  # N: random directions per iteration
    top_directions: int = bounded(128, 1, 1 << 20, integer=True)  # b <= N: directions in the update (by max(r+, r-))
    step_size: float = bounded(0.02, 1e-8, 10.0)  # alpha
    noise_std: float = bounded(0.02, 1e-8, 10.0)  # nu: exploration noise on the parameters
    # E: episodes per perturbed policy (mean return); +/- share env seeds
    episodes_per_direction: int = bounded(1, 1, 1 << 16, integer=True)
    normalize_observations: bool = flag(True)  # V2: running state normaliser (frozen within an iteration)
    eval_center: bool = flag(True)  # also run E episodes of the unperturbed policy (logged, not used in the update)
    # Common random numbers across directions: every direction (and the centre) plays the same E episode seeds, so
    # with sampled tasks the ranking by max(r+, r-) compares directions on the same tasks instead of partly ranking
    # task difficulty; this lets a small N (a CPU-sized run) train on the whole task space.
    common_tasks: bool = flag(False)
    seed: int = bounded(0, 0, 2 ** 31 - 1, integer=True)

    def validate(self) -> "ARSConfig":
        super().validate()
        _check(type(self).__name__, "top_directions", self.top_directions, 1, self.num_directions, integer=True)
        return self


ARS_PRESETS: dict[str, ARSConfig] = {
    # ~9.2k parameters, like ARS's Humanoid (6.4k, N=230): N=256 / b=128; 2N+1 = 513 rollouts per iteration
    # cost about as much GPU wall time as 121: the stack is latency-bound below ~1k envs (BENCHMARKS.md).
    "gpu": ARSConfig(),
    # The task space (preset versatile): 2N+1 = 4097 rollouts fill one GPU, where 513 leave it latency-bound. A
    # direction's +-pair shares its episode key and so its sampled tasks (r+ - r- compares like with like), but
    # different directions see different tasks, so ranking by max(r+, r-) partly ranks task difficulty: keep half.
    "gpu_versatile": ARSConfig(num_directions=2048, top_directions=1024),
    # Two CPU cores: a smoke-sized job (smaller step: with b = 2 the normalised step is ~alpha sqrt(P / b)).
    "cpu": ARSConfig(num_directions=4, top_directions=2, step_size=0.01),
    # Two CPU cores, the whole task space: few directions, so they all play the same sampled tasks (common_tasks)
    # and each plays two of them, which keeps the ranking about the directions rather than the tasks. Too few
    # directions for the MLP's parameter count to learn (experiments/RESULTS.md): a check of the path.
    "cpu_versatile": ARSConfig(num_directions=16, top_directions=8, step_size=0.01, episodes_per_direction=2,
                               common_tasks=True),
}


@struct.dataclass
class ARSState:
    params: jax.Array  # (P,) float32, the current (centre) policy
    normalizer: policy.Normalizer
    key: jax.Array  # (2,) uint32 raw PRNG key
    iteration: jax.Array  # () int32, completed iterations


def init_state(cfg: ARSConfig, params, obs_size: int) -> ARSState:
    return ARSState(params=jnp.asarray(params, jnp.float32), normalizer=policy.init_normalizer(obs_size),
                    key=jax.random.PRNGKey(cfg.seed), iteration=jnp.zeros((), jnp.int32))


def make_mesh(devices=None) -> Mesh:
    """1-D mesh, axis 'd', over `devices` (default: all)."""
    return Mesh(np.asarray(jax.devices() if devices is None else devices), ("d",))


def _keys(key):
    """Per-iteration keys: (next state key, directions, env seeds)."""
    k_next, k_dir, k_env = jax.random.split(key, 3)
    return k_next, k_dir, k_env


def directions(cfg: ARSConfig, state: ARSState) -> jax.Array:
    """The iteration's directions delta (N, P) ~ N(0, I), exactly as `make_iteration` samples them."""
    return jax.random.normal(_keys(state.key)[1], (cfg.num_directions, state.params.shape[0]), jnp.float32)


def v2t_update(cfg: ARSConfig, params, deltas, r_plus, r_minus):
    """theta + alpha / (b sigma_R) sum_{top b} (r+ - r-) delta; top b by max(r+, r-) (ties: lower index first),
    sigma_R = std of the 2b returns used. sigma_R = 0 (all used returns equal) gives no update."""
    b = cfg.top_directions
    _, idx = jax.lax.top_k(jnp.maximum(r_plus, r_minus), b)
    rp, rm, d = r_plus[idx], r_minus[idx], deltas[idx]
    sigma = jnp.std(jnp.concatenate([rp, rm]))
    step = cfg.step_size / (b * jnp.where(sigma > 0, sigma, 1.0)) * ((rp - rm) @ d)
    step = jnp.where(sigma > 0, step, 0.0)
    return params + step, {"sigma_r": sigma, "update_norm": jnp.linalg.norm(step)}


def sanitize_returns(returns):
    """Non-finite returns -> the minimum finite return of the iteration (the worst observed outcome, so a
    diverged rollout is never rewarded, and the +/- pair stays comparable). Returns (returns, n_nonfinite,
    any_finite); with no finite return at all the values are 0 and the caller must skip the update."""
    finite = jnp.isfinite(returns)
    worst = jnp.min(jnp.where(finite, returns, jnp.inf))
    any_finite = jnp.any(finite)
    fill = jnp.where(any_finite, worst, 0.0)
    return jnp.where(finite, returns, fill), jnp.sum(~finite).astype(jnp.int32), any_finite


def make_iteration(cfg: ARSConfig, evaluate: Evaluate, mesh: Mesh | None = None, batched: bool = False):
    """One jitted ARS V2-t iteration `state -> (state, metrics)`.

    `batched=True`: independent runs (seeds) in one program: `state` is a stack of ARSStates (leading axis S, e.g.
    `stack_states`) and every metric gets the leading axis S; each run's iteration is exactly the unbatched one
    (jax.vmap), so S seeds cost one compile and share the GPU's batch (the stack is latency-bound).

    Rollouts: [theta + nu delta_i]_{i,e}, [theta - nu delta_i]_{i,e} (and E centre rollouts if `eval_center`),
    M = 2 N E (+E) in ONE call of `evaluate`, its leading axis sharded over the mesh axis 'd' (shard_map: every
    device runs its slice locally). M is padded up to a multiple of the device count with copies of theta;
    padded results are discarded. Episode e of direction i uses the same env seed for +delta and -delta (with
    `common_tasks`, also the same seed for every direction i and for the centre).
    The normaliser is frozen during the iteration and then merged with the statistics of the perturbed
    rollouts (if `normalize_observations`; non-finite statistics are dropped).
    Non-finite returns: replaced by the iteration's minimum finite return before the per-direction means
    (`sanitize_returns`), counted in metrics['nonfinite_returns']; if none is finite, or the update itself is
    non-finite, theta is kept (metrics['update_skipped'] = 1).
    """
    cfg = cfg.validate()
    mesh = make_mesh() if mesh is None else mesh
    n_dev = mesh.devices.size
    N, E = cfg.num_directions, cfg.episodes_per_direction
    n_center = E if cfg.eval_center else 0
    M = 2 * N * E + n_center
    Mp = -(-M // n_dev) * n_dev
    batch = NamedSharding(mesh, P("d"))
    repl = NamedSharding(mesh, P())
    sharded_eval = jax.shard_map(evaluate, mesh=mesh, in_specs=(P("d"), P(), P("d")), out_specs=(P("d"), P("d")),
                                 check_vma=False)

    def iteration(state: ARSState):
        theta = state.params
        k_next, _, k_env = _keys(state.key)
        deltas = directions(cfg, state)  # (N, P)
        pert = cfg.noise_std * deltas
        pm = jnp.stack([theta + pert, theta - pert])  # (2, N, P)
        pm = jnp.broadcast_to(pm[:, :, None], (2, N, E, theta.shape[0])).reshape(2 * N * E, -1)
        if cfg.common_tasks:
            shared = jax.random.split(k_env, E)
            env_keys = jnp.concatenate([jnp.tile(shared, (N, 1)), shared[:n_center]])
        else:
            env_keys = jax.random.split(k_env, N * E + n_center)
        keys = jnp.concatenate([env_keys[:N * E], env_keys[:N * E], env_keys[N * E:]])
        params_b = jnp.concatenate([pm, jnp.broadcast_to(theta, (Mp - 2 * N * E, theta.shape[0]))])
        keys = jnp.concatenate([keys, jnp.broadcast_to(keys[:1], (Mp - M, 2))])
        params_b = jax.lax.with_sharding_constraint(params_b, batch)
        keys = jax.lax.with_sharding_constraint(keys, batch)

        returns, stats = sharded_eval(params_b, state.normalizer, keys)
        returns = jax.lax.with_sharding_constraint(returns.astype(jnp.float32), repl)
        stats = jax.lax.with_sharding_constraint(stats, repl)

        raw = returns[:2 * N * E]
        clean, n_bad, any_finite = sanitize_returns(raw)
        r = clean.reshape(2, N, E).mean(-1)
        new_params, info = v2t_update(cfg, theta, deltas, r[0], r[1])
        ok = any_finite & jnp.all(jnp.isfinite(new_params))
        new_params = jnp.where(ok, new_params, theta)
        used = jax.tree.map(lambda x: x[:2 * N * E], stats)
        norm = policy.update(state.normalizer, used) if cfg.normalize_observations else state.normalizer

        finite = jnp.isfinite(raw)
        metrics = {
            "return_mean": jnp.sum(jnp.where(finite, raw, 0.0)) / jnp.maximum(jnp.sum(finite), 1),
            "return_max": jnp.max(jnp.where(finite, raw, -jnp.inf)),
            "return_min": jnp.min(jnp.where(finite, raw, jnp.inf)),
            "nonfinite_returns": n_bad, "update_skipped": (~ok).astype(jnp.int32),
            "sigma_r": info["sigma_r"], "update_norm": jnp.where(ok, info["update_norm"], 0.0),
            "param_norm": jnp.linalg.norm(new_params),
            "episodes": jnp.asarray(M, jnp.int32),
            "live_steps": jnp.sum(stats.count[:M]),
        }
        if n_center:
            metrics["return_center"] = jnp.mean(returns[2 * N * E:M])
        new = ARSState(params=new_params, normalizer=norm, key=k_next, iteration=state.iteration + 1)
        return new, metrics

    return jax.jit(jax.vmap(iteration) if batched else iteration, in_shardings=repl, out_shardings=repl)


def stack_states(states: list[ARSState]) -> ARSState:
    """[ARSState] -> one ARSState with a leading run axis (for `make_iteration(..., batched=True)`)."""
    return jax.tree.map(lambda *x: jnp.stack(x), *states)


def unstack_state(state: ARSState, i: int) -> ARSState:
    """Run `i` of a stacked ARSState."""
    return jax.tree.map(lambda x: x[i], state)
