"""The small dense linear algebra the interior point runs on, two ways: XLA library calls, or fused elementwise code."""
# Under vmap every dot_general, triangular_solve and eigh is a separate cuBLAS / cuSolver call per use (~100 per
# interior-point iteration), so the batched solve is launch-latency bound on a GPU. The fused ops write matvecs as
# broadcast-multiply + jnp.sum over the static small sizes (n ~ 12-18, m ~ 30), which XLA fuses with the elementwise
# code around them; the Newton matrix is Cholesky-factored and its factor inverted, n fused steps each, so each
# solve is two matvecs instead of two chains of n sequential substitution kernels. Results differ from the library
# ops by float32 round-off only.
from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from mjx_jump.linalg import cholesky as _fused_chol, pairwise_sum, tri_inv


@dataclasses.dataclass(frozen=True)
class Ops:
    mv: Callable      # (M, v) -> M @ v
    tmv: Callable     # (M, v) -> M.T @ v
    gram: Callable    # (A, w) -> A.T @ diag(w) @ A
    quad: Callable    # (x, Px, q) -> 1/2 x^T P x + q^T x
    factor: Callable  # (H, pivot tol) -> F, a factorisation of the SPD H
    fsolve: Callable  # (F, b) -> H^-1 b
    polish: str       # the interior point's active-set polish: "eigh" (null-space basis) or "multipliers"


# ---- library ops: XLA dots, triangular_solve, eigh in the polish.

def chol(H, tol):
    """Cholesky H = L L^T, unrolled over the static size (n ~ 10-20: fuses into few kernels).

    A pivot that cancellation made tiny or negative is replaced by a huge value, which
    freezes that direction of the step (S. Wright, "Modified Cholesky factorizations in
    interior-point algorithms", 1999).  Never NaN for finite H.
    """
    n = H.shape[0]
    L = jnp.zeros_like(H)
    for j in range(n):
        d = H[j, j] - jnp.sum(L[j, :j] ** 2)
        ljj = jnp.sqrt(jnp.where(d > tol * jnp.abs(H[j, j]), d, 1e30))
        L = L.at[j, j].set(ljj)
        if j + 1 < n:
            L = L.at[j + 1:, j].set((H[j + 1:, j] - L[j + 1:, :j] @ L[j, :j]) / ljj)
    return L


def chol_solve(L, b):
    z = jax.scipy.linalg.solve_triangular(L, b, lower=True)
    return jax.scipy.linalg.solve_triangular(L, z, lower=True, trans="T")


LIBRARY = Ops(mv=lambda M, v: M @ v, tmv=lambda M, v: M.T @ v, gram=lambda A, w: (A.T * w) @ A,
              quad=lambda x, Px, q: 0.5 * x @ Px + q @ x, factor=chol, fsolve=chol_solve, polish="eigh")


# ---- fused ops: no library calls.

def mv(M, v):
    """M @ v as multiply + sum."""
    return jnp.sum(M * v[None, :], 1)


def tmv(M, v):
    """M.T @ v as multiply + sum."""
    return jnp.sum(M * v[:, None], 0)


def mm(A, B):
    """A @ B as broadcast multiply + sum (small static sizes)."""
    return jnp.sum(A[:, :, None] * B[None, :, :], 1)


def gram(A, w):
    """A.T @ diag(w) @ A as multiply + sum."""
    Aw = A * w[:, None]
    return jnp.sum(Aw[:, :, None] * A[:, None, :], 0)


def mv_unrolled(M, v):
    return pairwise_sum([M[:, k] * v[k] for k in range(M.shape[1])])


def tmv_unrolled(M, v):
    return pairwise_sum([M[i] * v[i] for i in range(M.shape[0])])


def gram_unrolled(A, w):
    Aw = A * w[:, None]
    return pairwise_sum([Aw[i][:, None] * A[i][None, :] for i in range(A.shape[0])])


def substitution_solve(L, b):
    """(L L^T)^-1 b: forward then back substitution, unrolled (column-oriented, elementwise)."""
    n = b.shape[0]
    inv = 1.0 / jnp.diagonal(L)
    r, z = b, []
    for i in range(n):                       # L z = b
        z.append(r[i] * inv[i])
        r = r - L[:, i] * z[i]               # L[:, i] is zero above row i
    r, x = jnp.stack(z), [None] * n
    for i in reversed(range(n)):             # L^T x = z
        x[i] = r[i] * inv[i]
        r = r - L[i] * x[i]                  # L[i] is zero right of column i
    return jnp.stack(x)


def sweep_inverse(H, tol):
    """H^-1 by the sweep operator (symmetric Gauss-Jordan, no pivoting): n steps, each one
    elementwise update of the whole matrix (one fused kernel), after which every solve is a
    matvec.  In-order sweeps meet the same pivots as a Cholesky; a tiny or negative one gets the
    same treatment (1 / pivot -> 0: that direction frozen)."""
    n = H.shape[0]
    k_ = jnp.arange(n)
    # symmetric Jacobi scaling first: the IPM weights scale rows by up to ~1e5, and the
    # accuracy of Gauss-Jordan (unlike Cholesky's) depends on it (measured on WBC QPs).
    h = jnp.diagonal(H)
    sc = jnp.where(h > 0, 1.0 / jnp.sqrt(jnp.where(h > 0, h, 1.0)), 1.0)
    S = sc[:, None] * H * sc[None, :]
    for k in range(n):
        d = S[k, k]
        dinv = jnp.where(d > tol * jnp.abs(h[k] * sc[k] ** 2), 1.0 / jnp.where(d > 0, d, 1.0), 0.0)
        c = jnp.where(k_ == k, -1.0, S[:, k])
        S = jnp.where((k_[:, None] == k) | (k_[None, :] == k), 0.0, S) - (c[:, None] * c[None, :]) * dinv
    return -(sc[:, None] * S * sc[None, :])  # sweeping every index gives -H^-1


def fused(matvec: str = "reduce", linsolve: str = "cinv") -> Ops:
    """The library-call-free ops (QPOptions.matvec, QPOptions.linsolve)."""
    mv_, tmv_, gram_ = (mv, tmv, gram) if matvec == "reduce" else (mv_unrolled, tmv_unrolled, gram_unrolled)
    if linsolve == "inv":
        factor, fsolve = sweep_inverse, mv_
    elif linsolve == "cinv":
        factor, fsolve = (lambda H, tol: tri_inv(_fused_chol(H, tol))), (lambda F, b: tmv_(F, mv_(F, b)))
    else:
        factor, fsolve = _fused_chol, substitution_solve
    return Ops(mv=mv_, tmv=tmv_, gram=gram_, quad=lambda x, Px, q: jnp.sum((0.5 * Px + q) * x), factor=factor,
               fsolve=fsolve, polish="multipliers")
