"""OSQP-style ADMM QP solver (impl="admm" of mjx_jump.qp.solve): one factorisation, fixed iterations, warm start."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_jump.qp import MAX_ITER, NONFINITE_INPUT, PRIMAL_INFEASIBLE, SOLVED, QPSolution, standardize
from mjx_jump.linalg import cholesky_and_inverse as _chol_inv, spd_inverse as _spd_inverse

_SIGMA = 1e-6        # proximal weight on x (OSQP default)
_ALPHA = 1.6         # over-relaxation (OSQP default)
_RHO = 1.0           # ADMM penalty of inequality rows (scaled, preconditioned problem: cost curvature ~1)
_RHO_EQ = 1e3        # equality rows get _RHO_EQ * rho (OSQP)
_RHO_MIN, _RHO_MAX = 1e-6, 1e6
_RUIZ_ITERS = 10     # Ruiz equilibration passes (unrolled)
_EPS_PINF = 1e-4     # primal-infeasibility certificate threshold (scaled problem, OSQP default)
_PRECOND = True      # solve in w = L^T x, P + delta I = L L^T (P becomes ~I), read at trace time
_COST_SCALE = False  # with _PRECOND: OSQP's cost scaling c (off: c = 1)
_WARM_PICK = True    # warm start used only when its residual beats the cold start's, read at trace time
_UNROLL = True       # iterations unrolled in Python (else a lax.fori_loop), read at trace time


def _mv(M, v):
    """M @ v as multiply + sum (fuses with the elementwise code around it; no library call under vmap)."""
    return jnp.sum(M * v[None, :], 1)


def _tmv(M, v):
    """M.T @ v."""
    return jnp.sum(M * v[:, None], 0)


def _mm(A, B):
    """A @ B as broadcast multiply + sum (small static sizes)."""
    return jnp.sum(A[:, :, None] * B[None, :, :], 1)


def _ruiz(P, A, iters):
    """Ruiz equilibration of the KKT matrix [[P, A^T], [A, 0]] -> diagonal scalings (D, E), unrolled."""
    D, E = jnp.ones((P.shape[0],), P.dtype), jnp.ones((A.shape[0],), P.dtype)
    fix = lambda v: jnp.where(v < 1e-4, 1.0, jnp.minimum(v, 1e4))
    for _ in range(iters):
        Ps, As = D[:, None] * P * D[None, :], E[:, None] * A * D[None, :]
        cn = jnp.maximum(jnp.max(jnp.abs(Ps), 0), jnp.max(jnp.abs(As), 0))
        D, E = D / jnp.sqrt(fix(cn)), E / jnp.sqrt(fix(jnp.max(jnp.abs(As), 1)))
    return D, E


def solve(P, q, A, l, u, *, iters: int = 20, warm_start: QPSolution | None = None, eps_abs: float = 1e-4,
          eps_rel: float = 1e-4, rho: float = _RHO, adapt_rho: bool = True) -> QPSolution:
    """min 1/2 x^T P x + q^T x  s.t.  l <= A x <= u, for ONE problem (batch with jax.vmap), by OSQP's ADMM
    (Stellato et al., "OSQP: an operator splitting solver for quadratic programs", 2020) with a fixed number
    ``iters`` (static) of iterations.

    Per solve: Ruiz + cost scaling (as mjx_jump.qp), one inverse of the n x n matrix
    K = P + sigma I + A^T diag(rho) A (per-row rho: 1e3 rho on equality rows l == u), folded into one
    (n+m) x (n+m) iteration matrix, so that each iteration is one matvec, a clip and elementwise updates
    (over-relaxation alpha = 1.6).  ``adapt_rho`` re-estimates rho once, after iters // 2 iterations, from the
    ratio of the residuals (OSQP's rule) and refactors (a second inverse).  Rows with both bounds infinite
    (|b| >= 1e20) are dropped (y = 0 there).  NaN input (or inf outside l, u) gives status NONFINITE_INPUT
    and x = y = 0.

    ``warm_start``: x and y of a previous solution (OSQP sign convention: y > 0 on an active upper bound);
    z starts at A x clipped to the bounds.  A non-finite warm start is ignored (cold start).  Cold start:
    x = z = y = 0.  A warm start that carries ``rho`` (the returned ``QPSolution.rho`` of the previous solve;
    <= 0 or non-finite: ``rho`` is used) starts from that penalty and does not re-estimate it mid-solve: one
    factorisation per solve instead of two.  Like OSQP between solves of an updated problem, the penalty then
    adapts across solves: every solve returns in ``rho`` OSQP's rule applied to its final residuals (the
    current penalty where the rule is undefined, e.g. no constrained rows).  Unlike the interior-point impls
    this one has no polish: after a fixed count the iterate is an approximation whose accuracy depends on
    iters (and, warm, on how close the start was);
    status is SOLVED when OSQP's termination test (eps_abs, eps_rel) holds at the end, PRIMAL_INFEASIBLE
    when the last dual step is OSQP's infeasibility certificate, else MAX_ITER (measured: a two-row
    contradiction is certified at 20 iterations, infeasible friction pyramids are not: MAX_ITER).
    """
    with jax.default_matmul_precision("highest"):
        return _solve(P, q, A, l, u, iters, warm_start, eps_abs, eps_rel, rho, adapt_rho)


def _solve(P, q, A, l, u, iters, warm_start, eps_abs, eps_rel, rho0, adapt_rho):
    n, m = q.shape[0], l.shape[0]
    P, q, A, l, u, bad, fl, fu, eq = standardize(P, q, A, l, u)
    dt = P.dtype
    free = ~(fl | fu)
    A = jnp.where(free[:, None], 0.0, A)
    P0, q0, A0 = P, q, A
    if _PRECOND:
        # Change of variables x = L^-T w with P + delta I = L L^T: the cost becomes ~1/2 |w|^2, so ADMM's rate no
        # longer depends on the spread of P's eigenvalues (WBC QPs: 2e-4 .. 40, mostly inactive bounds, where
        # the plain iteration converges at ~1 - lambda_min(P) / rho per step).  Dual y unchanged (same rows).
        Lp, Li = _chol_inv(P + 1e-6 * jnp.max(jnp.abs(jnp.diagonal(P))) * jnp.eye(n, dtype=dt))
        P, q, A = _mm(_mm(Li, P), Li.T), _mv(Li, q), _mm(A, Li.T)
        P = 0.5 * (P + P.T)

    # ---- scaling (as mjx_jump.qp): x_s = x / D, rows E A D, bounds E l, E u, cost c (P, q); y = E y_s / c.
    if _PRECOND:
        # P ~ I already; column scaling would undo that, so only the rows are equilibrated (inf-norm 1).
        D = jnp.ones((n,), dt)
        rn = jnp.max(jnp.abs(A), 1)
        E = jnp.where(rn > 1e-8, 1.0 / jnp.where(rn > 1e-8, rn, 1.0), 1.0)
    else:
        D, E = _ruiz(P, A, _RUIZ_ITERS)
    Ps, As = D[:, None] * P * D[None, :], E[:, None] * A * D[None, :]
    c = 1.0 / jnp.clip(jnp.maximum(jnp.mean(jnp.max(jnp.abs(Ps), 0)), jnp.max(jnp.abs(D * q))), 1e-4, 1e4)
    if _PRECOND and not _COST_SCALE:
        c = jnp.ones((), dt)                          # keep P ~ I: rho is then relative to unit curvature
    Ps, qs = c * Ps, c * D * q
    ls, us = E * l, E * u                              # +-inf stay +-inf (E > 0)
    eye = jnp.eye(n, dtype=dt)

    def iteration_matrix(rho):
        """[x~; z~] = W [x; rho z - y] + w0 (the reduced KKT solve of one ADMM step, with z~ = A x~)."""
        rho_v = jnp.where(eq, _RHO_EQ * rho, rho)
        Kinv = _spd_inverse(Ps + _SIGMA * eye + _mm(As.T * rho_v[None, :], As))
        Mx = jnp.concatenate([_SIGMA * Kinv, _mm(Kinv, As.T)], 1)        # (n, n + m)
        x0 = -_mv(Kinv, qs)
        W = jnp.concatenate([Mx, _mm(As, Mx)], 0)                       # (n + m, n + m)
        return W, jnp.concatenate([x0, _mv(As, x0)]), rho_v

    # ---- start.  Cold: the minimiser of the cost alone (exact for P ~ I when preconditioned; without the
    # preconditioner x = 0), z = A x clipped, y = 0.  Warm: x, y of the previous solution (scaled), z = A x
    # clipped; a non-finite or all-zero warm start (a reset, a flight phase's QP) gives the cold start.
    x = -qs / jnp.where(jnp.diagonal(Ps) > 0, jnp.diagonal(Ps), 1.0) if _PRECOND else jnp.zeros((n,), dt)
    y = jnp.zeros((m,), dt)
    if warm_start is not None:
        wx, wy = jnp.asarray(warm_start.x, dt), jnp.asarray(warm_start.y, dt)
        use = (~bad & jnp.all(jnp.isfinite(wx)) & jnp.all(jnp.isfinite(wy))
               & (jnp.any(wx != 0) | jnp.any(wy != 0)))
        wx, wy = jnp.where(use, wx, 0.0), jnp.where(use, wy, 0.0)
        if _PRECOND:
            wx = _tmv(Lp, wx)                             # w = L^T x
        xw, yw = wx / D, jnp.where(~free, wy * c / E, 0.0)
        if _WARM_PICK:
            # Keep the warm start only if it is closer to optimal than the cold one in the new problem
            # (max of bound violation and stationarity residual, scaled): after an impact the previous
            # step's solution can be far worse than the cost's minimiser (measured on WBC QPs).
            def merit(x, y):
                Ax = _mv(As, x)
                return jnp.maximum(jnp.max(jnp.abs(Ax - jnp.clip(Ax, ls, us))),
                                   jnp.max(jnp.abs(_mv(Ps, x) + qs + _tmv(As, y))))
            use = use & (merit(xw, yw) < merit(x, y))
        x, y = jnp.where(use, xw, x), jnp.where(use, yw, y)
    z = jnp.clip(_mv(As, x), ls, us)

    def step(W, w0, rho_v, x, z, y):
        t = _mv(W, jnp.concatenate([x, rho_v * z - y])) + w0
        xt, zt = t[:n], t[n:]
        x = _ALPHA * xt + (1.0 - _ALPHA) * x
        zr = _ALPHA * zt + (1.0 - _ALPHA) * z
        z_new = jnp.clip(zr + y * (1.0 / rho_v), ls, us)  # the same 1 / rho_v every iteration: XLA computes it once
        y_new = y + rho_v * (zr - z_new)
        return x, z_new, y_new, y

    def run(k, W, w0, rho_v, x, z, y, y_prev):
        if _UNROLL:
            for _ in range(k):
                x, z, y, y_prev = step(W, w0, rho_v, x, z, y)
            return x, z, y, y_prev
        return jax.lax.fori_loop(0, k, lambda _, s: step(W, w0, rho_v, *s[:3]), (x, z, y, y_prev))

    def next_rho(rho, x, z, y, across_solves=False):
        # OSQP's rule: rho *= sqrt((|r_prim| / max(|Ax|, |z|)) / (|r_dual| / max(|Px|, |A^T y|, |q|))), kept where
        # not finite. Across solves it is also kept where a residual is exactly zero (no constrained rows, e.g. a
        # flight phase's QP), so that such a solve does not hand the next one the bound _RHO_MIN.
        Ax, Px, Aty = _mv(As, x), _mv(Ps, x), _tmv(As, y)
        nrm = lambda v: jnp.max(jnp.abs(v))
        rp = nrm(Ax - z) / (jnp.maximum(nrm(Ax), nrm(z)) + 1e-30)
        rd = nrm(Px + qs + Aty) / (jnp.maximum(jnp.maximum(nrm(Px), nrm(Aty)), nrm(qs)) + 1e-30)
        new = jnp.clip(rho * jnp.sqrt(rp / (rd + 1e-30)), _RHO_MIN, _RHO_MAX)
        keep = ~jnp.isfinite(new)
        if across_solves:
            keep = keep | (rp <= 0) | (rd <= 0)
        return jnp.where(keep, rho, new)

    rho = jnp.asarray(rho0, dt)
    carry = warm_start is not None and warm_start.rho is not None
    if carry:  # the previous solve's penalty (unset or invalid: rho0); no mid-solve refactorisation
        wr = jnp.asarray(warm_start.rho, dt)
        rho = jnp.where(jnp.isfinite(wr) & (wr > 0) & ~bad, jnp.clip(wr, _RHO_MIN, _RHO_MAX), rho)
    W, w0, rho_v = iteration_matrix(rho)
    n1 = iters // 2 if adapt_rho and not carry else iters
    x, z, y, y_prev = run(n1, W, w0, rho_v, x, z, y, y)
    if iters - n1 > 0:
        rho = next_rho(rho, x, z, y)
        W, w0, rho_v = iteration_matrix(rho)
        x, z, y, y_prev = run(iters - n1, W, w0, rho_v, x, z, y, y_prev)
    rho_out = next_rho(rho, x, z, y, across_solves=True) if carry else rho

    # ---- unscale; OSQP's residuals and termination test, in the original units.
    inf_n = lambda v: jnp.max(jnp.abs(v), initial=0.0)
    xo, yo = D * x, jnp.where(bad | free, 0.0, E * y / c)
    if _PRECOND:
        xo, P, q, A = _tmv(Li, xo), P0, q0, A0           # x = L^-T w; residuals in the original problem
    xo = jnp.where(bad, 0.0, xo)
    Axo, Pxo, Atyo = A @ xo, P @ xo, A.T @ yo
    prim_res = jnp.max(jnp.maximum(jnp.maximum(Axo - u, l - Axo), 0.0), initial=0.0)
    dual_res = jnp.max(jnp.abs(Pxo + q + Atyo))
    eps_p = eps_abs + eps_rel * jnp.maximum(inf_n(Axo), inf_n(jnp.clip(Axo, l, u)))
    eps_d = eps_abs + eps_rel * jnp.maximum(jnp.maximum(inf_n(Pxo), inf_n(Atyo)), inf_n(q))
    solved = (prim_res <= eps_p) & (dual_res <= eps_d)
    # ---- primal infeasibility: the last dual step dy (projected onto the sign its bounds allow) with
    # A^T dy ~ 0 and u^T max(dy, 0) + l^T min(dy, 0) < 0 (OSQP's certificate, scaled problem).
    dy = jnp.where(fu, y - y_prev, jnp.minimum(y - y_prev, 0.0))
    dy = jnp.where(fl, dy, jnp.maximum(dy, 0.0))
    dn = dy / jnp.maximum(inf_n(dy), 1e-30)
    supp = jnp.sum(jnp.where(dn > 0, jnp.where(fu, us, 0.0) * dn, 0.0)
                   + jnp.where(dn < 0, jnp.where(fl, ls, 0.0) * dn, 0.0))
    pinf = (inf_n(dy) > 0) & (inf_n(_tmv(As, dn)) <= _EPS_PINF) & (supp < -_EPS_PINF)
    status = jnp.where(bad, NONFINITE_INPUT, jnp.where(
        solved, SOLVED, jnp.where(pinf, PRIMAL_INFEASIBLE, MAX_ITER))).astype(jnp.int32)
    inf = jnp.asarray(jnp.inf, dt)
    return QPSolution(x=xo, y=yo, prim_res=jnp.where(bad, inf, prim_res), dual_res=jnp.where(bad, inf, dual_res),
                      status=status, iterations=jnp.asarray(iters, jnp.int32),
                      rho=jnp.where(bad, jnp.asarray(rho0, dt), rho_out))
