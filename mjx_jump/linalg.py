"""Small dense symmetric-positive-definite factorisations, unrolled over their static size or as a fixed loop."""
# XLA lowers jnp.linalg.solve / cholesky to pivot loops: one while-loop trip per column, and on the GPU every trip
# copies its predicate to the host before the next one. The controller's matrices are tiny (3x3 leg Jacobian
# normal matrices, the 6x6 base mass block, the filter's 12x12 innovation covariances, the QPs' 12x12 KKT
# blocks), so these column-by-column forms are a handful of fused elementwise kernels instead.
# On the CPU the unrolled forms are the slow ones for a single problem: XLA:CPU runs each step as its own small
# kernel (dozens per factorisation), so `spd_inverse` and `cholesky_and_inverse` also take unroll=False: the same
# steps, in the same order, as a lax.fori_loop over the pivot index (one loop body of a few kernels).
from __future__ import annotations

import jax
import jax.numpy as jnp


def pairwise_sum(terms):
    """Sum of a list of same-shape arrays, pairwise (elementwise adds, depth log2(len), less round-off)."""
    while len(terms) > 1:
        terms = [terms[i] + terms[i + 1] if i + 1 < len(terms) else terms[i] for i in range(0, len(terms), 2)]
    return terms[0]


def _pivot(d, kjj, tol):
    """A Schur-complement pivot d of K, or a huge one where round-off made it tiny or negative (below
    tol * |K_jj|): that direction is then frozen instead of giving NaN."""
    return jnp.where(d > tol * jnp.abs(kjj), d, 1e30)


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
        ljj = jnp.sqrt(_pivot(v[j], K[j, j], tol))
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


def _symmetric_from_lower(K):
    return jnp.tril(K) + jnp.swapaxes(jnp.tril(K, -1), -1, -2)


def spd_inverse(K, tol: float = 1e-12, unroll: bool = True):
    """K^-1 of a symmetric positive definite K (one matrix; batch with vmap), reading its lower half.

    Gauss-Jordan sweeps without pivoting (Goodnight, "A tutorial on the SWEEP operator", 1979): n elementwise
    rank-1 steps over the whole matrix, half the sequential depth of a Cholesky factor plus its triangular
    inverse. The pivots are the same Schur complements a Cholesky meets (positive for SPD K), and a tiny or
    negative one is replaced by a huge one, which freezes that direction, as in `cholesky`. unroll=False: the
    same sweeps as a lax.fori_loop (the pivot index traced)."""
    A = _symmetric_from_lower(K)
    n = A.shape[0]
    idx = jnp.arange(n)
    kdiag = jnp.diagonal(K)

    def sweep(k, A):
        d = _pivot(A[k, k], kdiag[k], tol)
        c = A[:, k] / d
        on_row, on_col = (idx == k)[:, None], (idx == k)[None, :]
        # SWEEP(k): a_ij - a_ik a_kj / d off row and column k, a_ik / d on them, -1 / d at the pivot
        return jnp.where(on_row | on_col, jnp.where(on_row & on_col, -1.0 / d, A / d), A - c[:, None] * A[k][None, :])
    if unroll:
        for k in range(n):
            A = sweep(k, A)
    else:
        A = jax.lax.fori_loop(0, n, sweep, A)
    return -A  # sweeping every pivot gives -K^-1


def cholesky_and_inverse(K, tol: float = 1e-12, unroll: bool = True):
    """(L, L^-1) with K = L L^T for a symmetric positive definite K, reading its lower half: Gaussian
    elimination without pivoting on [K | I], n elementwise steps (against 2n for `cholesky` then `tri_inv`).
    After it the left block is D L_1^T and the right one L_1^-1 (L_1 unit lower triangular, D the pivots), so
    L = L_1 D^1/2 and L^-1 = D^-1/2 L_1^-1. Pivots as in `cholesky` (a tiny or negative one frozen).
    unroll=False: the same elimination as a lax.fori_loop (the pivot index traced)."""
    A = _symmetric_from_lower(K)
    n = A.shape[0]
    idx = jnp.arange(n)
    eye = jnp.eye(n, dtype=A.dtype)
    kdiag = jnp.diagonal(K)

    def eliminate(k, M):
        d = _pivot(M[k, k], kdiag[k], tol)
        f = jnp.where(idx > k, M[:, k] / d, 0.0)  # eliminate column k below the pivot
        return M - f[:, None] * M[k][None, :], d
    M = jnp.concatenate([A, eye], 1)  # (n, 2n)
    if unroll:
        piv = []
        for k in range(n):
            M, d = eliminate(k, M)
            piv.append(d)
        piv = jnp.stack(piv)
    else:
        def body(k, carry):
            M, piv = carry
            M, d = eliminate(k, M)
            return M, piv.at[k].set(d)
        M, piv = jax.lax.fori_loop(0, n, body, (M, jnp.zeros(n, A.dtype)))
    s = 1.0 / jnp.sqrt(piv)  # D^-1/2
    # strict upper part of U = D L_1^T scaled by D^-1/2, and sqrt(D) on the diagonal (a frozen pivot: 1e15)
    L = jnp.swapaxes(jnp.triu(M[:, :n], 1) * s[:, None], 0, 1) + eye * jnp.sqrt(piv)[None, :]
    return L, jnp.tril(M[:, n:]) * s[:, None]


def sym3_inverse(K):
    """Inverse of a symmetric positive definite 3x3 K (one matrix; batch with vmap) in closed form, adjugate over
    determinant: one fused elementwise step (the legs' damped normal matrices J^T J + damping I). Reads the lower
    half. The determinant is kept above 1e-30 * trace^3, so a singular K gives large but finite entries."""
    a, b, c = K[0, 0], K[1, 1], K[2, 2]
    d, e, f = K[1, 0], K[2, 0], K[2, 1]  # (1,0), (2,0), (2,1)
    c00, c11, c22 = b * c - f * f, a * c - e * e, a * b - d * d
    c01, c02, c12 = e * f - d * c, d * f - b * e, d * e - a * f
    det = a * c00 + d * c01 + e * c02
    tr = a + b + c
    det = jnp.maximum(det, 1e-30 * tr * tr * tr + 1e-37)
    adj = jnp.stack([jnp.stack([c00, c01, c02]), jnp.stack([c01, c11, c12]), jnp.stack([c02, c12, c22])])
    return adj / det


def spd_solve(K, b, tol: float = 1e-12):
    """K^-1 b for a symmetric positive definite K, b (n,) or (n, k)."""
    Kinv = spd_inverse(K, tol)
    return jnp.einsum("ij,j...->i...", Kinv, b)
