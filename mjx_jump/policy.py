"""Residual policy: MLP (1 hidden layer of 256, tanh) with a running observation normaliser."""
from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct
from jax.flatten_util import ravel_pytree

HIDDEN = 256  # paper: 1 hidden layer of 256 units, tanh
STD_MIN = 1e-2  # floor of the normaliser's standard deviation (constant observations stay finite)
CLIP = 5.0  # normalised observations are clipped to +-CLIP (as in ARS)


class MLP(nn.Module):
    """obs -> tanh(W1 obs + b1) -> W2 h + b2. The output layer is zero-initialised (kernel and bias), so a fresh
    policy outputs exactly 0: the residual starts at the controller alone."""

    act_size: int
    hidden: int = HIDDEN

    @nn.compact
    def __call__(self, x):
        x = nn.tanh(nn.Dense(self.hidden)(x))
        return nn.Dense(self.act_size, kernel_init=nn.initializers.zeros, bias_init=nn.initializers.zeros)(x)


# ------------------------------------------------------------------------------------------------ normaliser
@struct.dataclass
class Normalizer:
    """Running observation statistics, float32: sample count, mean and M2 = sum of squared deviations from the
    mean (Welford). A leading batch axis on all three fields holds several independent statistics."""

    count: jax.Array  # () float32
    mean: jax.Array  # (D,)
    m2: jax.Array  # (D,)

    @property
    def var(self):
        return self.m2 / jnp.maximum(self.count, 1.0)[..., None]

    @property
    def std(self):
        return jnp.sqrt(jnp.maximum(self.var, 0.0))


def init_normalizer(obs_size: int) -> Normalizer:
    """Empty statistics: `normalize` is the identity until the first `update`."""
    return Normalizer(count=jnp.zeros((), jnp.float32), mean=jnp.zeros(obs_size, jnp.float32),
                      m2=jnp.zeros(obs_size, jnp.float32))


def batch_stats(obs, mask=None) -> Normalizer:
    """Statistics of a batch of observations (..., D), optionally masked by `mask` (...) in {0, 1} (two-pass)."""
    obs = jnp.asarray(obs, jnp.float32)
    d = obs.shape[-1]
    obs = obs.reshape(-1, d)
    w = jnp.ones(obs.shape[0], jnp.float32) if mask is None else jnp.asarray(mask, jnp.float32).reshape(-1)
    n = jnp.sum(w)
    mean = jnp.sum(w[:, None] * obs, 0) / jnp.maximum(n, 1.0)
    m2 = jnp.sum(w[:, None] * (obs - mean) ** 2, 0)
    return Normalizer(count=n, mean=mean, m2=m2)


def add_sample(norm: Normalizer, obs, live=True) -> Normalizer:
    """Welford update with one observation (D,); skipped where `live` is False (used inside rollout scans)."""
    live = jnp.asarray(live)
    n = norm.count + 1.0
    delta = obs - norm.mean
    mean = norm.mean + delta / n
    m2 = norm.m2 + delta * (obs - mean)
    return jax.tree.map(lambda new, old: jnp.where(live, new, old), Normalizer(n, mean, m2), norm)


def update(norm: Normalizer, batch: Normalizer) -> Normalizer:
    """Chan et al. parallel merge of `norm` with `batch`. `batch` may carry a leading axis of K independent
    statistics (e.g. one per rollout); they are all merged exactly. Parts with non-finite statistics or a zero
    count are ignored."""
    if batch.mean.ndim == 1:
        batch = jax.tree.map(lambda x: x[None], batch)
    ok = jnp.isfinite(batch.count) & jnp.all(jnp.isfinite(batch.mean), -1) & jnp.all(jnp.isfinite(batch.m2), -1)
    ok = ok & (batch.count > 0)
    nb = jnp.where(ok, batch.count, 0.0)
    mb = jnp.where(ok[:, None], batch.mean, 0.0)
    m2b = jnp.where(ok[:, None], batch.m2, 0.0)
    # merge the K parts: total count, weighted mean, M2 = sum M2_k + sum n_k (mean_k - mean)^2
    n_b = jnp.sum(nb)
    mean_b = jnp.sum(nb[:, None] * mb, 0) / jnp.maximum(n_b, 1.0)
    m2_b = jnp.sum(m2b, 0) + jnp.sum(nb[:, None] * (mb - mean_b) ** 2, 0)
    # merge with the running statistics
    n = norm.count + n_b
    delta = mean_b - norm.mean
    frac = n_b / jnp.maximum(n, 1.0)
    mean = norm.mean + delta * frac
    m2 = norm.m2 + m2_b + delta ** 2 * norm.count * frac
    return Normalizer(count=n, mean=mean, m2=m2)


def normalize(norm: Normalizer, obs, std_min: float = STD_MIN, clip: float = CLIP):
    """(obs - mean) / max(std, std_min), clipped to +-clip; the identity while the count is 0."""
    z = jnp.clip((obs - norm.mean) / jnp.maximum(norm.std, std_min), -clip, clip)
    return jnp.where(norm.count > 0, z, obs)


# ------------------------------------------------------------------------------------------------ parameters
def init_params(key, obs_size: int, act_size: int, hidden: int = HIDDEN) -> jax.Array:
    """Initial parameters as one flat float32 vector (hidden layer: LeCun normal; output layer: zeros)."""
    tree = MLP(act_size, hidden).init(key, jnp.zeros((obs_size,), jnp.float32))
    return ravel_pytree(tree)[0].astype(jnp.float32)


def param_count(obs_size: int, act_size: int, hidden: int = HIDDEN) -> int:
    return (obs_size + 1) * hidden + (hidden + 1) * act_size


@functools.lru_cache(maxsize=None)
def _unravel(obs_size: int, act_size: int, hidden: int):
    shapes = jax.eval_shape(lambda: MLP(act_size, hidden).init(jax.random.PRNGKey(0), jnp.zeros((obs_size,))))
    return ravel_pytree(jax.tree.map(lambda s: jnp.zeros(s.shape, jnp.float32), shapes))[1]


def unflatten(flat, obs_size: int, act_size: int, hidden: int = HIDDEN):
    """Flat vector -> flax parameter tree (the inverse of `init_params`' ravel)."""
    if flat.shape[-1] != param_count(obs_size, act_size, hidden):
        raise ValueError(f"flat params have {flat.shape[-1]} entries; an MLP {obs_size}-{hidden}-{act_size} has "
                         f"{param_count(obs_size, act_size, hidden)}")
    return _unravel(obs_size, act_size, hidden)(flat)


def act_size_of(n_params: int, obs_size: int, hidden: int = HIDDEN) -> int:
    rest = n_params - (obs_size + 1) * hidden
    if rest <= 0 or rest % (hidden + 1):
        raise ValueError(f"{n_params} parameters do not form an MLP {obs_size}-{hidden}-A")
    return rest // (hidden + 1)


def apply(flat_params, norm: Normalizer, obs, hidden: int = HIDDEN):
    """Action (..., A) for observations (..., D); unclipped (the env clips to [-1, 1])."""
    d = obs.shape[-1]
    a = act_size_of(flat_params.shape[-1], d, hidden)
    tree = unflatten(flat_params, d, a, hidden)
    return MLP(a, hidden).apply(tree, normalize(norm, obs))
