"""Small dense symmetric-positive-definite factorisations unrolled over their static size (no while loops)."""
# XLA lowers jnp.linalg.solve / cholesky to pivot loops: one while-loop trip per column, and on the GPU every trip
# copies its predicate to the host before the next one. The controller's matrices are tiny (3x3 leg Jacobian
# normal matrices, the 6x6 base mass block, the filter's 12x12 innovation covariances, the QPs' 12x12 KKT
# blocks), so these column-by-column forms are a handful of fused elementwise kernels instead.
from __future__ import annotations

import jax.numpy as jnp


def pairwise_sum(terms):
    """Sum of a list of same-shape arrays, pairwise (elementwise adds, depth log2(len), less round-off)."""
    while len(terms) > 1:
        terms = [terms[i] + terms[i + 1] if i + 1 < len(terms) else terms[i] for i in range(0, len(terms), 2)]
    return terms[0]


def cholesky(K, tol: float = 1e-12):
    """Lower Cholesky factor L (K = L L^T) of a symmetric positive definite K, column by column (elementwise
    steps, no library calls). A pivot that round-off made tiny or negative (below tol * |K_jj|) is replaced by a
    huge one, which freezes that direction, instead of giving NaN (S. Wright, "Modified Cholesky factorizations
    in interior-point algorithms", 1999)."""
    n = K.shape[0]
    row = jnp.arange(n)
    cols = []
    for j in range(n):
        v = pairwise_sum([K[:, j]] + [-cols[k] * cols[k][j] for k in range(j)])
        ljj = jnp.sqrt(jnp.where(v[j] > tol * jnp.abs(K[j, j]), v[j], 1e30))
        cols.append(jnp.where(row > j, v / ljj, jnp.where(row == j, ljj, 0.0)))
    return jnp.stack(cols, 1)


def tri_inv(L):
    """L^-1 of a lower-triangular L by forward substitution on the identity: n fused steps."""
    n = L.shape[0]
    inv = 1.0 / jnp.diagonal(L)
    R, X = jnp.eye(n, dtype=L.dtype), []
    for i in range(n):
        X.append(R[i] * inv[i])
        R = R - L[:, i][:, None] * X[i][None, :]
    return jnp.stack(X)


def spd_inverse(K, tol: float = 1e-12):
    """K^-1 = L^-T L^-1 of a symmetric positive definite K (one matrix; batch with vmap)."""
    Li = tri_inv(cholesky(K, tol))
    return jnp.sum(Li[:, :, None] * Li[:, None, :], 0)  # Li^T Li, elementwise (no dot kernel)


def spd_solve(K, b, tol: float = 1e-12):
    """K^-1 b for a symmetric positive definite K, b (n,) or (n, k)."""
    Kinv = spd_inverse(K, tol)
    return jnp.einsum("ij,j...->i...", Kinv, b)
