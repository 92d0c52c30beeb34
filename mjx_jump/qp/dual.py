"""Dual active-set finish (Goldfarb and Idnani, "A numerically stable dual method for solving strictly convex
quadratic programs", 1983) for a strictly convex QP, fixed-shape: QPOptions.dual_iters of admm.solve.

Why a dual method: a primal active-set change adds the most violated row whatever its rank, so on QPs with many
active rows its working set can exceed the number of unknowns, become inconsistent and cycle. The dual method
keeps x the minimiser of the cost on its working set and the multipliers of the right sign at every step; it adds
a violated row with a step that stops early where an active multiplier reaches zero (that row is dropped and
the same row's addition goes on), and a row linearly dependent on the working set is never added (only the
multipliers move, until a row drops). The working set so stays linearly independent (at most n rows) and the
cost rises strictly with every full step, so no set repeats.

Form: with P = D L L^T D (D the Jacobi scaling), w = L^T D^-1 x makes the cost 1/2 |w|^2 + c^T w; the rows
become A_w = E A D L^-T with unit row norms (E). G = A_w A_w^T is formed once; the working set W is a mask with
the inverse T = (G_WW)^-1 kept as an m x m matrix that is zero outside W, updated by one rank-one term per added
or dropped row (bordering, and the inverse of a principal submatrix). Each iteration is then a few matvecs and
one elementwise m x m update, with no gather (one-hot masks and sums) and no control flow on values: an
iteration after convergence or a certificate of infeasibility changes nothing. Violations are measured on x in
the original variables, and the final multipliers are recomputed from W and refined there, so the working rows'
residuals do not carry the round-off of the transformed rows.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_jump.qp.ops import mv as _mv, tmv as _tmv

# Thresholds (scaled problem: unit-norm rows in w, where the cost has unit curvature).
_VIOL_TOL = 1e-6     # a row counts as violated beyond this (relative to 1 + |its scaled bound|)
_DEP_TOL = 1e-5      # |z|^2 of an added row below this: linearly dependent on the working set (no primal step)


def finish(P, q, A, l, u, eq, fl, fu, *, iters: int, unroll: bool, mm, chol_inv, diag=jnp.diagonal,
           refine: int = 2):
    """Solve min 1/2 x^T P x + q^T x s.t. l <= A x <= u (P symmetric positive definite; rows with no finite
    bound have A = 0 there, as admm.solve leaves them) by at most ``iters`` (static) dual active-set iterations
    from the cost's unconstrained minimiser; each iteration adds or drops one row.

    Returns (x, y, converged, infeasible, used): y in OSQP's convention (y > 0 on an active upper bound);
    converged: no row violated beyond the tolerance at the end; infeasible: a violated row that the working set
    spans and no active multiplier can give way to (the dual is unbounded: the QP has no feasible point).
    There (and where the iterations run out) x is the cost's minimiser on the final working set, whose rows are
    linearly independent: finite and bounded by the data; the admm caller keeps it only where it beats ADMM's
    iterate by OSQP's termination test. used: the iterations that changed the working set.
    mm / chol_inv / diag: the caller's matrix product, (K, unroll) -> (L, L^-1) and diagonal (admm.Prims)."""
    n, m, dt = q.shape[0], l.shape[0], q.dtype
    rows = jnp.arange(m)
    # ---- transform: x = D Li^T w (P = D L L^T D), cost 1/2 |w|^2 + c^T w, rows Aw = E A D Li^T.
    dP = diag(P)
    d = jnp.where(dP > 0, 1.0 / jnp.sqrt(jnp.where(dP > 0, dP, 1.0)), 1.0)
    Pd = d[:, None] * P * d[None, :]
    _, Li = chol_inv(Pd + jnp.finfo(dt).eps * jnp.eye(n, dtype=dt), unroll)
    to_x = lambda w: d * _tmv(Li, w)                  # x = D Li^T w
    Aw = mm(A * d[None, :], Li.T)
    rn = jnp.sqrt(jnp.sum(Aw * Aw, 1))
    E = jnp.where(rn > 1e-12, 1.0 / jnp.where(rn > 1e-12, rn, 1.0), 0.0)   # zero rows (free): excluded
    Aw = E[:, None] * Aw
    G = mm(Aw, Aw.T)
    w0 = -_mv(Li, d * q)
    lz, uz = jnp.where(fl, l, 0.0), jnp.where(fu, u, 0.0)
    has = (fl | fu) & (E > 0)
    upper_ok, lower_ok = fu & has, fl & has

    def violations(w):
        """Scaled violations of the upper and lower bounds, measured on x (the original variables)."""
        Ax = _mv(A, to_x(w))
        vu = jnp.where(upper_ok, E * (Ax - uz) - _VIOL_TOL * (1.0 + E * jnp.abs(uz)), -jnp.inf)
        vl = jnp.where(lower_ok, E * (lz - Ax) - _VIOL_TOL * (1.0 + E * jnp.abs(lz)), -jnp.inf)
        return vu, vl

    def step(_, s):
        w, y, act, side, T, p, pd, done, infeas, used = s
        vu, vl = violations(w)
        # A new row only when none is being added: the most violated inactive one, either side.
        vu_i, vl_i = jnp.where(act, -jnp.inf, vu), jnp.where(act, -jnp.inf, vl)
        v = jnp.maximum(vu_i, vl_i)
        new = p < 0
        cand = jnp.argmax(v)
        on_c = rows == cand
        cand_up = jnp.sum(jnp.where(on_c, (vu_i >= vl_i).astype(dt), 0.0)) > 0
        stop = new & (jnp.max(v) <= 0.0)
        go = ~done & ~stop
        p = jnp.where(new, cand, p).astype(jnp.int32)
        pd = jnp.where(new, jnp.where(cand_up, 1.0, -1.0), pd).astype(dt)
        ep = (rows == p).astype(dt)
        # The step direction: z moves x in the null space of W, r is the working multipliers' rate.
        fa = act.astype(dt)
        g = _mv(G, ep)
        r = _mv(T, g)
        r = r + _mv(T, fa * (g - _mv(G, r)))          # one refinement step: T carries round-off
        ap = _tmv(Aw, ep)
        z = ap - _tmv(Aw, r)
        kappa = jnp.sum(z * z)                        # = ap . z exactly; never negative in round-off
        on_p = rows == p
        vp = jnp.maximum(jnp.sum(jnp.where(on_p, jnp.where(pd > 0, vu, vl), 0.0)), 0.0) + _VIOL_TOL * (
            1.0 + jnp.abs(jnp.sum(ep * E * jnp.where(pd > 0, uz, lz))))
        dep = kappa <= _DEP_TOL
        t_full = jnp.where(dep, jnp.inf, vp / jnp.where(dep, 1.0, kappa))
        # Partial step: the largest t at which every active inequality multiplier keeps its sign.
        rate = side * pd * r
        blocks = act & ~eq & (rate > 0)
        tj = jnp.where(blocks, jnp.maximum(side * y, 0.0) / jnp.where(blocks, rate, 1.0), jnp.inf)
        t_part = jnp.min(tj)
        k = jnp.argmin(tj)
        t = jnp.minimum(t_full, t_part)
        unbounded = ~jnp.isfinite(t)
        go_step = go & ~unbounded
        ts = jnp.where(go_step, t, 0.0) * pd
        w = w - ts * z
        y = y - ts * r + ts * ep
        full = go_step & (t_full <= t_part)
        drop = go_step & ~full
        # T = (G_WW)^-1: bordering by row p (c = r - e_p), or removing row k.
        c = r - ep
        T_add = T + (c[:, None] * c[None, :]) / jnp.where(full, kappa, 1.0)
        ek = (rows == k).astype(dt)
        tk = _mv(T, ek)
        tkk = jnp.sum(tk * ek)
        keep = 1.0 - ek
        T_drop = (T - tk[:, None] * tk[None, :] / jnp.where(drop & (tkk > 0), tkk, 1.0)) * keep[:, None] * keep[None, :]
        T = jnp.where(full, T_add, jnp.where(drop, T_drop, T))
        act = jnp.where(full & (rows == p), True, jnp.where(drop & (rows == k), False, act))
        # One Newton-Schulz step T <- 2 T - T G_WW T: removes the drift of the rank-one updates quadratically.
        fa = act.astype(dt)
        T = 2.0 * T - mm(mm(T, fa[:, None] * G * fa[None, :]), T)
        side = jnp.where(full & (rows == p), pd, side)
        y = jnp.where(drop & (rows == k), 0.0, y)
        p = jnp.where(full, -1, p).astype(jnp.int32)
        infeas = infeas | (go & unbounded)
        done = done | stop | (go & unbounded)
        used = used + go_step.astype(jnp.int32)
        return w, y, act, side, T, p, pd, done, infeas, used

    s = (w0, jnp.zeros((m,), dt), jnp.zeros((m,), bool), jnp.zeros((m,), dt), jnp.zeros((m, m), dt),
         jnp.asarray(-1, jnp.int32), jnp.ones((), dt), jnp.zeros((), bool), jnp.zeros((), bool),
         jnp.zeros((), jnp.int32))
    if unroll:
        for i in range(iters):
            s = step(i, s)
    else:
        s = jax.lax.fori_loop(0, iters, step, s)
    w, y, act, side, T, p, pd, done, infeas, used = s
    # ---- the solution of the final working set, from scratch (no drift of the incremental updates), then
    # refined on the working rows' residuals in the original variables.
    fa = act.astype(dt)
    bnd = E * jnp.where(side > 0, uz, lz) * fa
    y = fa * _mv(T, fa * (_mv(Aw, w0) - bnd))
    w = w0 - _tmv(Aw, y)
    for _ in range(refine):
        res = fa * (E * _mv(A, to_x(w)) - bnd)
        dy = fa * _mv(T, res)
        y, w = y + dy, w - _tmv(Aw, dy)
    vu, vl = violations(w)
    converged = jnp.max(jnp.maximum(jnp.where(act, -jnp.inf, jnp.maximum(vu, vl)), -1.0)) <= 0.0
    x = to_x(w)
    y = jnp.where(eq, y, jnp.where(side > 0, jnp.maximum(y, 0.0), jnp.minimum(y, 0.0))) * fa * E
    return x, y, converged & ~infeas, infeas, used
