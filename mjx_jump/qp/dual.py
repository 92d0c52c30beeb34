"""Dual active-set finish (Goldfarb and Idnani, "A numerically stable dual method for solving strictly convex
quadratic programs", 1983) for a strictly convex QP, fixed-shape: QPOptions.dual_iters of admm.solve.

Why a dual method: a primal active-set change adds the most violated row whatever its rank, so on QPs with many
active rows its working set can exceed the number of unknowns, become inconsistent and cycle. The dual method
keeps x the minimiser of the cost on its working set and the multipliers of the right sign at every step; it adds
a violated row with a step that stops early where an active multiplier reaches zero (that row is dropped and
the same row's addition goes on), and a row linearly dependent on the working set is never added (only the
multipliers move, until a row drops). The working set so stays linearly independent (at most n rows) and the
cost rises strictly with every full step, so no set repeats.

Form: with P = S^-1 L L^T S^-1 (S = diag(P)^-1/2, L L^T the Cholesky factor of the scaled S P S),
w = L^T S^-1 x makes the cost 1/2 |w - w0|^2 + const; the rows become A_w = E A S L^-T with unit row norms (E).
The working set is kept as Goldfarb and Idnani keep it, in orthogonal form: J (n x n, orthogonal) whose first k
columns span the k working rows, with A_W^T = J_1 R (R upper triangular, k x k, in an n x n array) and a one-hot
map from R's columns to the rows. For a row p, d = J^T a_p gives the primal step J_2 d_2 (null space) and the
multipliers' rate R^-1 d_1; an add is one Householder reflection of J's last n - k columns, a drop removes a
column of R and restores it to triangular form by Givens rotations of adjacent rows (fixed count, masked). R^-1
is kept beside R (a bordered inverse on an add, the same rotations on a drop), so the rate and the final
solves are matvecs instead of chains of n substitution steps. The
Schur complement A_W A_W^T would square the working rows' condition number, which the WBC's weakly weighted
force directions make too large for float32; the orthogonal form does not. No gathers of traced indices (one-hot
masks and sums; static rows, columns and entries through the caller's row / col / at, slices in XLA and iota
masks in the one-kernel form), no control flow on values: an iteration after convergence or a certificate of infeasibility
changes nothing. Violations are measured on x in the original variables, and the final point and multipliers are
recomputed from the factorisation and refined there.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_jump.qp.ops import mv as _mv, tmv as _tmv

# Thresholds (scaled problem: unit-norm rows in w, where the cost has unit curvature).
_VIOL_TOL = 1e-6     # a row counts as violated beyond this (relative to 1 + |its scaled bound|)
_DEP_TOL = 1e-10    # |d2|^2 of an added row below this: linearly dependent on the working set (no primal step)


def finish(P, q, A, l, u, eq, fl, fu, *, iters: int, unroll: bool, mm, chol_inv, diag=jnp.diagonal,
           row=lambda M, i: M[i], col=lambda M, i: M[:, i], at=lambda v, i: v[i], refine: int = 2):
    """Solve min 1/2 x^T P x + q^T x s.t. l <= A x <= u (P symmetric positive definite; rows with no finite
    bound have A = 0 there, as admm.solve leaves them) by at most ``iters`` (static) dual active-set iterations
    from the cost's unconstrained minimiser; each iteration adds or drops one row. unroll: the Cholesky's form.

    Returns (x, y, converged, infeasible, used): y in OSQP's convention (y > 0 on an active upper bound);
    converged: no row violated beyond the tolerance at the end; infeasible: a violated row that the working set
    spans and no active multiplier can give way to (the dual is unbounded: the QP has no feasible point).
    There (and where the iterations run out) x is the cost's minimiser on the final working set, whose rows are
    linearly independent: finite and bounded by the data; the admm caller keeps it only where it beats ADMM's
    iterate by OSQP's termination test. used: the iterations that changed the working set.
    mm / chol_inv / diag / row / col / at: the caller's matrix product, (K, unroll) -> (L, L^-1), diagonal and
    static-index row, column and entry (admm.Prims: slices in XLA, iota masks in the one-kernel form)."""
    n, m, dt = q.shape[0], l.shape[0], q.dtype
    rows = jnp.arange(m)
    # ---- transform: x = S Li^T w (S = diag(d), P = S^-1 L L^T S^-1), cost 1/2 |w - w0|^2, rows Aw = E A S Li^T.
    dP = diag(P)
    d = jnp.where(dP > 0, 1.0 / jnp.sqrt(jnp.where(dP > 0, dP, 1.0)), 1.0)
    Pd = d[:, None] * P * d[None, :]
    _, Li = chol_inv(Pd + jnp.finfo(dt).eps * jnp.eye(n, dtype=dt), unroll)
    to_x = lambda w: d * _tmv(Li, w)                  # x = S Li^T w
    Aw = mm(A * d[None, :], Li.T)
    rn = jnp.sqrt(jnp.sum(Aw * Aw, 1))
    E = jnp.where(rn > 1e-12, 1.0 / jnp.where(rn > 1e-12, rn, 1.0), 0.0)   # zero rows (free): excluded
    Aw = E[:, None] * Aw
    w0 = -_mv(Li, d * q)
    lz, uz = jnp.where(fl, l, 0.0), jnp.where(fu, u, 0.0)
    has = (fl | fu) & (E > 0)
    upper_ok, lower_ok = fu & has, fl & has
    cols = jnp.arange(n)
    eye = (cols[:, None] == cols[None, :]).astype(dt)

    def violations(w):
        """Scaled violations of the upper and lower bounds, measured on x (the original variables)."""
        Ax = _mv(A, to_x(w))
        vu = jnp.where(upper_ok, E * (Ax - uz) - _VIOL_TOL * (1.0 + E * jnp.abs(uz)), -jnp.inf)
        vl = jnp.where(lower_ok, E * (lz - Ax) - _VIOL_TOL * (1.0 + E * jnp.abs(lz)), -jnp.inf)
        return vu, vl

    def step(_, s):
        w, y, act, side, J, R, Ri, S, nk, p, pd, done, infeas, used = s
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
        on_p = rows == p
        ep = on_p.astype(dt)
        # The step direction from the factorisation: d = J^T a_p splits into the working rows' span (first nk
        # entries: r = R^-1 d1, the working multipliers' rate) and the null space (z = J2 d2, the primal step).
        ap = _tmv(Aw, ep)
        dv = _tmv(J, ap)
        in1 = cols < nk
        d1, d2 = jnp.where(in1, dv, 0.0), jnp.where(in1, 0.0, dv)
        z = _mv(J, d2)
        kappa = jnp.sum(d2 * d2)
        u1 = _mv(Ri, d1)                             # R^-1 d1: R^-1 is kept with R (no substitution)
        r = _tmv(S, u1)                              # per row (zero off the working set)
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
        # Add p at column nk: a Householder reflection of J's columns nk.. maps d2 onto e_nk.
        at_k = cols == nk
        dk = jnp.sum(jnp.where(at_k, dv, 0.0))
        sgn = jnp.where(dk >= 0, 1.0, -1.0)
        delta = jnp.sqrt(kappa)
        hv = d2 + jnp.where(at_k, sgn * delta, 0.0)
        hh = jnp.sum(hv * hv)
        J_add = J - (2.0 / jnp.where(hh > 0, hh, 1.0)) * jnp.outer(_mv(J, hv), hv)
        R_add = jnp.where(at_k[None, :], (d1 - jnp.where(at_k, sgn * delta, 0.0))[:, None], R)
        S_add = jnp.where(at_k[:, None], ep[None, :], S)
        # R^-1 of the bordered R: column nk = [-R^-1 d1; 1] / R[nk, nk].
        rkk = -sgn * delta
        rkk = jnp.where(rkk != 0, rkk, 1.0)
        Ri_add = jnp.where(at_k[None, :], (jnp.where(at_k, 1.0, -u1) / rkk)[:, None], Ri)
        # Drop row k: remove its column from R (and its row of S, and the row of R^-1), shifting the later ones
        # left; R is then upper Hessenberg from that column on, and Givens rotations of adjacent rows (applied to
        # J's columns, and to R^-1's, whose leading block then inverts the new R) make it triangular again.
        jpos = jnp.argmax(_mv(S, (rows == k).astype(dt)))
        shift = jnp.where(cols[None, :] < jpos, eye, (cols[:, None] == cols[None, :] + 1).astype(dt))
        R_d, J_d, RiG = _givens(mm(R, shift), J, Ri, jpos, nk, row, col, at)
        keep = cols < nk - 1
        Ri_d = _triu(jnp.where(keep[:, None] & keep[None, :], mm(shift.T, RiG), 0.0))
        S_d = mm(shift.T, S)
        J = jnp.where(full, J_add, jnp.where(drop, J_d, J))
        R = jnp.where(full, R_add, jnp.where(drop, R_d, R))
        Ri = jnp.where(full, Ri_add, jnp.where(drop, Ri_d, Ri))
        S = jnp.where(full, S_add, jnp.where(drop, S_d, S))
        nk = nk + full.astype(jnp.int32) - drop.astype(jnp.int32)
        act = jnp.where(full & on_p, True, jnp.where(drop & (rows == k), False, act))
        side = jnp.where(full & on_p, pd, side)
        y = jnp.where(drop & (rows == k), 0.0, y)
        p = jnp.where(full, -1, p).astype(jnp.int32)
        infeas = infeas | (go & unbounded)
        done = done | stop | (go & unbounded)
        used = used + go_step.astype(jnp.int32)
        return w, y, act, side, J, R, Ri, S, nk, p, pd, done, infeas, used

    s = (w0, jnp.zeros((m,), dt), jnp.zeros((m,), bool), jnp.zeros((m,), dt), eye, jnp.zeros((n, n), dt),
         jnp.zeros((n, n), dt), jnp.zeros((n, m), dt), jnp.zeros((), jnp.int32), jnp.asarray(-1, jnp.int32), jnp.ones((), dt),
         jnp.zeros((), bool), jnp.zeros((), bool), jnp.zeros((), jnp.int32))
    # Always a loop, whatever `unroll` says (it applies to the Cholesky): the body is a few hundred ops, and tens of
    # unrolled copies of it take XLA minutes to compile.
    s = jax.lax.fori_loop(0, iters, step, s)
    w, y, act, side, J, R, Ri, S, nk, p, pd, done, infeas, used = s
    # ---- the solution of the final working set from the factorisation (no drift of the incremental steps),
    # then refined on the residuals in the original variables: each step moves w in the working rows' span only,
    # dw = J1 (-R^-T e) (e: the working rows' residual), and fits the multipliers to the stationarity residual g
    # (in w) by -R^-1 (J1^T g - R^-T e). The first step from the cost's minimiser gives the equality QP's
    # solution; the later ones remove what the transformed data's round-off left in the original units. The
    # null-space part of g is left alone: in float32 it lies in the cost's weak directions, and moving x
    # along it would push rows outside the working set over their bounds.
    in1 = cols < nk
    bnd = _mv(S, E * jnp.where(side > 0, uz, lz))     # per column of R
    w, yc = w0, jnp.zeros((n,), dt)
    for _ in range(1 + refine):
        x = to_x(w)
        yx = E * _tmv(S, yc)
        g = _mv(Li, d * (_mv(P, x) + q + _tmv(A, yx)))
        e = jnp.where(in1, _mv(S, E * _mv(A, x)) - bnd, 0.0)
        sv = jnp.where(in1, _tmv(J, g), 0.0) - _tmv(Ri, e)
        w, yc = w + _mv(J, sv - jnp.where(in1, _tmv(J, g), 0.0)), yc - _mv(Ri, sv)
    y = _tmv(S, yc)
    fa = act.astype(dt)
    vu, vl = violations(w)
    converged = jnp.max(jnp.maximum(jnp.where(act, -jnp.inf, jnp.maximum(vu, vl)), -1.0)) <= 0.0
    x = to_x(w)
    y = jnp.where(eq, y, jnp.where(side > 0, jnp.maximum(y, 0.0), jnp.minimum(y, 0.0))) * fa * E
    return x, y, converged & ~infeas, infeas, used


def _givens(H, J, Ri, jpos, nk, row, col, at):
    """Givens rotations of adjacent rows c, c + 1 (jpos <= c < nk - 1) that make the upper Hessenberg H triangular,
    applied to J's and Ri's columns too: a chain of n - 1 steps (a closed form of the rotations' product from a
    row of R^-1 needs no chain, but in float32 it loses the small components that the WBC's weakly weighted
    directions leave there, and broke bounds), each a few fused elementwise updates."""
    n = H.shape[0]
    idx = jnp.arange(n)
    for c in range(n - 1):
        s0, s1 = idx == c, idx == c + 1
        r0, r1 = row(H, c), row(H, c + 1)
        a, b = at(r0, c), at(r1, c)
        hyp = jnp.sqrt(a * a + b * b)
        rot = (c >= jpos) & (c < nk - 1) & (hyp > 0)
        cs = jnp.where(rot, a / jnp.where(hyp > 0, hyp, 1.0), 1.0)
        sn = jnp.where(rot, b / jnp.where(hyp > 0, hyp, 1.0), 0.0)
        # (masked whole-array updates rather than .at[].set: elementwise, so XLA fuses them)
        H = jnp.where(s0[:, None], (cs * r0 + sn * r1)[None, :], jnp.where(s1[:, None], (cs * r1 - sn * r0)[None, :], H))
        out = []
        for M in (J, Ri):
            j0, j1 = col(M, c), col(M, c + 1)
            out.append(jnp.where(s0[None, :], (cs * j0 + sn * j1)[:, None],
                                 jnp.where(s1[None, :], (cs * j1 - sn * j0)[:, None], M)))
        J, Ri = out
    return _triu(H), J, Ri


def _triu(M):
    i = jnp.arange(M.shape[0])
    return jnp.where(i[:, None] <= i[None, :], M, 0.0)
