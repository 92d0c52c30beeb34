"""OSQP-style ADMM QP (impl="admm" of mjx_jump.qp.solve): one factorisation, fixed iterations, warm start."""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from mjx_jump.linalg import cholesky_and_inverse as _chol_inv, spd_inverse as _spd_inverse
from mjx_jump.qp import dual
from mjx_jump.qp.core import (QPOptions, QPSolution, active_set_qp, resolve_unroll, cost_scale, infeasibility_certificate, osqp_residuals, ruiz,
                              solution, standardize, status_code)
from mjx_jump.qp.ops import LIBRARY, fused as ops_fused, mm as _mm_reduce, mv as _mv, sweep_inverse, tmv as _tmv

_RHO_MIN, _RHO_MAX = 1e-6, 1e6
_EPS_PINF = 1e-4     # primal-infeasibility certificate threshold (scaled problem, OSQP default)


@dataclasses.dataclass(frozen=True)
class Prims:
    """The few operations `solve` runs whose fast XLA form is not expressible in a Pallas Triton kernel (which
    allows only power-of-two arrays, no slicing, gathers or boolean reductions of values): XLA, the default,
    slices, gathers and stacks x and z into one iteration vector; mjx_jump.qp.kernel supplies index-free forms
    (iota masks and sums, the iteration matrix kept as blocks), so that both paths run this one solver."""
    diag: Callable          # M -> its diagonal
    all: Callable           # boolean array -> () all true
    any: Callable           # boolean array -> () any true
    chol_inv: Callable      # (K, unroll) -> (L, L^-1), K = L L^T (linalg.cholesky_and_inverse)
    spd_inverse: Callable   # (K, unroll) -> K^-1 (linalg.spd_inverse)
    iteration: Callable     # (Kinv, As, qs, sigma, mm) -> (W, w0): the iteration's matrix and offset, any form
    apply: Callable         # (W, w0, x, v) -> (x~, z~) = W [x; v] + w0, split
    res_mv: Callable        # the matvecs of the residuals in the original units: M v
    res_tmv: Callable       # M^T v
    polish_ops: Callable    # (matvec, linsolve) -> ops.Ops of the polish's equality-QP solves
    row: Callable = lambda M, i: M[i]          # (M, static i) -> M[i] (the dual finish's sequential sweeps)
    col: Callable = lambda M, i: M[:, i]       # (M, static i) -> M[:, i]
    at: Callable = lambda v, i: v[i]           # (v, static i) -> v[i]


def _iteration_stacked(Kinv, As, qs, sigma, mm):
    Mx = jnp.concatenate([sigma * Kinv, mm(Kinv, As.T)], 1)        # (n, n + m)
    x0 = -_mv(Kinv, qs)
    W = jnp.concatenate([Mx, mm(As, Mx)], 0)                       # (n + m, n + m)
    return W, jnp.concatenate([x0, _mv(As, x0)])


def _apply_stacked(W, w0, x, v):
    n = x.shape[0]
    t = _mv(W, jnp.concatenate([x, v])) + w0
    return t[:n], t[n:]


XLA = Prims(diag=jnp.diagonal, all=jnp.all, any=jnp.any,
            chol_inv=lambda K, unroll: _chol_inv(K, unroll=unroll),
            spd_inverse=lambda K, unroll: _spd_inverse(K, unroll=unroll),
            iteration=_iteration_stacked, apply=_apply_stacked, res_mv=LIBRARY.mv, res_tmv=LIBRARY.tmv,
            polish_ops=ops_fused)


def solve(P, q, A, l, u, *, iters: int = 20, warm_start: QPSolution | None = None, eps_abs: float = 1e-4,
          eps_rel: float = 1e-4, options: QPOptions = QPOptions(), prims: Prims = XLA) -> QPSolution:
    """min 1/2 x^T P x + q^T x  s.t.  l <= A x <= u, for ONE problem (batch with jax.vmap), by OSQP's ADMM
    (Stellato et al., "OSQP: an operator splitting solver for quadratic programs", 2020) with a fixed number
    ``iters`` (static) of iterations.  Call it through mjx_jump.qp.solve(impl="admm"), which sets the matmul
    precision.

    Per solve: preconditioning (``options.precondition``: P + delta I = L L^T, solved in w = L^T x) or Ruiz, cost
    scaling, one inverse of the n x n matrix K = P + sigma I + A^T diag(rho) A (per-row rho: rho_eq_factor * rho on
    equality rows l == u), folded into one (n+m) x (n+m) iteration matrix, so that each iteration is one matvec, a
    clip and elementwise updates (over-relaxation ``options.alpha``).  ``options.adapt_rho`` re-estimates rho once,
    after iters // 2 iterations, from the ratio of the residuals (OSQP's rule) and refactors (a second inverse).
    Rows with both bounds infinite (|b| >= 1e20) are dropped (y = 0 there).  NaN input (or inf outside l, u) gives
    status NONFINITE_INPUT and x = y = 0.  ``prims``: the form of the operations that differ between XLA and a
    Pallas kernel (Prims; XLA's by default).

    ``warm_start``: x and y of a previous solution (OSQP sign convention: y > 0 on an active upper bound);
    z starts at A x clipped to the bounds.  A non-finite warm start is ignored (cold start).  Cold start:
    the cost's minimiser (preconditioned; else x = 0), z = A x clipped, y = 0.  A warm start that carries ``rho``
    (the returned ``QPSolution.rho`` of the previous solve; <= 0 or non-finite: ``options.rho`` is used) starts
    from that penalty and does not re-estimate it mid-solve: one factorisation per solve instead of two.  Like
    OSQP between solves of an updated problem, the penalty then adapts across solves: every solve returns in
    ``rho`` OSQP's rule applied to its final residuals (the current penalty where the rule is undefined, e.g. no
    constrained rows).  Without a finish (options.polish_*, options.dual_iters), unlike the interior point: after
    a fixed count the iterate is an approximation whose accuracy depends on iters (and, warm, on how close the
    start was); options.dual_iters > 0 runs the dual active-set method of mjx_jump.qp.dual after it;
    status is SOLVED when OSQP's termination test (eps_abs, eps_rel) holds at the end, PRIMAL_INFEASIBLE
    when the last dual step is OSQP's infeasibility certificate (or the dual finish's test finds the QP
    infeasible), else MAX_ITER (measured: a two-row
    contradiction is certified at 20 iterations, infeasible friction pyramids are not: MAX_ITER).
    """
    o = resolve_unroll(options)
    _mm = _matmul(o)
    n, m = q.shape[0], l.shape[0]
    P, q, A, l, u, bad, fl, fu, eq = standardize(P, q, A, l, u, all_=prims.all, any_=prims.any)
    dt = P.dtype
    free = ~(fl | fu)
    A = jnp.where(free[:, None], 0.0, A)
    P0, q0, A0 = P, q, A
    if o.precondition:
        # Change of variables x = L^-T w with P + delta I = L L^T: the cost becomes ~1/2 |w|^2, so ADMM's rate no
        # longer depends on the spread of P's eigenvalues (WBC QPs: 2e-4 .. 40, mostly inactive bounds, where
        # the plain iteration converges at ~1 - lambda_min(P) / rho per step).  Dual y unchanged (same rows).
        Lp, Li = prims.chol_inv(P + 1e-6 * jnp.max(jnp.abs(prims.diag(P))) * jnp.eye(n, dtype=dt), o.unroll)
        P, q, A = _mm(_mm(Li, P), Li.T), _mv(Li, q), _mm(A, Li.T)
        P = 0.5 * (P + P.T)

    # ---- scaling: x_s = x / D, rows E A D, bounds E l, E u, cost c (P, q); y = E y_s / c.
    if o.precondition:
        # P ~ I already; column scaling would undo that, so only the rows are equilibrated (inf-norm 1).
        D = jnp.ones((n,), dt)
        rn = jnp.max(jnp.abs(A), 1)
        E = jnp.where(rn > 1e-8, 1.0 / jnp.where(rn > 1e-8, rn, 1.0), 1.0)
    else:
        D, E = ruiz(P, A, o.ruiz_iters, unroll=True)
    Ps, As = D[:, None] * P * D[None, :], E[:, None] * A * D[None, :]
    c = cost_scale(Ps, D, q)
    if o.precondition and not o.cost_scale:
        c = jnp.ones((), dt)                          # keep P ~ I: rho is then relative to unit curvature
    Ps, qs = c * Ps, c * D * q
    ls, us = E * l, E * u                              # +-inf stay +-inf (E > 0)
    eye = jnp.eye(n, dtype=dt)

    def iteration_matrix(rho):
        """[x~; z~] = W [x; rho z - y] + w0 (the reduced KKT solve of one ADMM step, with z~ = A x~)."""
        rho_v = jnp.where(eq, o.rho_eq_factor * rho, rho)
        Kinv = prims.spd_inverse(Ps + o.sigma * eye + _mm(As.T * rho_v[None, :], As), o.unroll)
        W, w0 = prims.iteration(Kinv, As, qs, o.sigma, _mm)
        return W, w0, rho_v

    # ---- start.  Cold: the minimiser of the cost alone (exact for P ~ I when preconditioned; without the
    # preconditioner x = 0), z = A x clipped, y = 0.  Warm: x, y of the previous solution (scaled), z = A x
    # clipped; a non-finite or all-zero warm start (a reset, a flight phase's QP) gives the cold start.
    x = -qs / jnp.where(prims.diag(Ps) > 0, prims.diag(Ps), 1.0) if o.precondition else jnp.zeros((n,), dt)
    y = jnp.zeros((m,), dt)
    if warm_start is not None:
        wx, wy = jnp.asarray(warm_start.x, dt), jnp.asarray(warm_start.y, dt)
        use = (~bad & prims.all(jnp.isfinite(wx)) & prims.all(jnp.isfinite(wy))
               & (prims.any(wx != 0) | prims.any(wy != 0)))
        wx, wy = jnp.where(use, wx, 0.0), jnp.where(use, wy, 0.0)
        if o.precondition:
            wx = _tmv(Lp, wx)                             # w = L^T x
        xw, yw = wx / D, jnp.where(~free, wy * c / E, 0.0)
        if o.warm_pick:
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
        xt, zt = prims.apply(W, w0, x, rho_v * z - y)
        x = o.alpha * xt + (1.0 - o.alpha) * x
        zr = o.alpha * zt + (1.0 - o.alpha) * z
        z_new = jnp.clip(zr + y * (1.0 / rho_v), ls, us)  # the same 1 / rho_v every iteration: XLA computes it once
        y_new = y + rho_v * (zr - z_new)
        return x, z_new, y_new, y

    def run(k, W, w0, rho_v, x, z, y, y_prev):
        if o.unroll:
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
        new = jnp.clip(rho * jnp.sqrt(rp / (rd + 1e-30)), *(carry_bounds if across_solves else (_RHO_MIN, _RHO_MAX)))
        keep = ~jnp.isfinite(new)
        if across_solves:
            keep = keep | (rp <= 0) | (rd <= 0)
        return jnp.where(keep, rho, new)

    rho = jnp.asarray(o.rho, dt)
    # The range of a carried rho: ADMM's bounds, or the band around options.rho (a static float clip).
    band = o.rho_carry_band
    carry_bounds = ((max(_RHO_MIN, o.rho / band), min(_RHO_MAX, o.rho * band)) if band else (_RHO_MIN, _RHO_MAX))
    carry = warm_start is not None and warm_start.rho is not None
    if carry:  # the previous solve's penalty (unset or invalid: options.rho); no mid-solve refactorisation
        wr = jnp.asarray(warm_start.rho, dt)
        rho = jnp.where(jnp.isfinite(wr) & (wr > 0) & ~bad, jnp.clip(wr, *carry_bounds), rho)
    W, w0, rho_v = iteration_matrix(rho)
    n1 = iters // 2 if o.adapt_rho and not carry else iters
    x, z, y, y_prev = run(n1, W, w0, rho_v, x, z, y, y)
    if iters - n1 > 0:
        rho = next_rho(rho, x, z, y)
        W, w0, rho_v = iteration_matrix(rho)
        x, z, y, y_prev = run(iters - n1, W, w0, rho_v, x, z, y, y_prev)
    rho_out = next_rho(rho, x, z, y, across_solves=True) if carry else rho

    # ---- unscale; OSQP's residuals and termination test, in the original units.
    def unscale(x, y):
        xo, yo = D * x, jnp.where(bad | free, 0.0, E * y / c)
        if o.precondition:
            xo = _tmv(Li, xo)                             # x = L^-T w
        xo = jnp.where(bad, 0.0, xo)
        return (xo, yo, *osqp_residuals(P0, q0, A0, l, u, xo, yo, prims.res_mv, prims.res_tmv, eps_abs, eps_rel))

    xo, yo, prim_res, dual_res, eps_p, eps_d = unscale(x, y)
    if o.polish_passes or o.polish_swaps:
        polish = _polish if o.polish_update == "refactor" else _polish_rank1
        xo, yo, prim_res, dual_res, eps_p, eps_d = polish(o, Ps, qs, As, ls, us, eq, fl, fu, x, y, unscale,
                                                          (xo, yo, prim_res, dual_res, eps_p, eps_d), prims)
    dual_infeasible = jnp.zeros((), bool)
    if o.dual_iters:
        # The dual active-set finish from the cost's minimiser (ADMM's iterate is not a dual-feasible start); kept
        # where it converged, else where it beats the incumbent by OSQP's termination test.
        xd, yd, conv, dual_infeasible, _ = dual.finish(P0, q0, A0, l, u, eq, fl, fu, iters=o.dual_iters,
                                                       unroll=o.unroll, mm=_mm, chol_inv=prims.chol_inv,
                                                       diag=prims.diag, row=prims.row, col=prims.col, at=prims.at)
        new = (xd, yd, *osqp_residuals(P0, q0, A0, l, u, xd, yd, prims.res_mv, prims.res_tmv, eps_abs, eps_rel))
        ratio = lambda s: jnp.maximum(s[2] / s[4], s[3] / s[5])
        take = (conv | (ratio(new) < ratio((xo, yo, prim_res, dual_res, eps_p, eps_d)))) & prims.all(jnp.isfinite(xd))
        xo, yo, prim_res, dual_res, eps_p, eps_d = (jnp.where(take, a, b) for a, b in zip(
            new, (xo, yo, prim_res, dual_res, eps_p, eps_d)))
        dual_infeasible = dual_infeasible & ~bad
    solved = (prim_res <= eps_p) & (dual_res <= eps_d)
    # ---- primal infeasibility: the last dual step dy (projected onto the sign its bounds allow) is OSQP's
    # certificate.
    dy = jnp.where(fu, y - y_prev, jnp.minimum(y - y_prev, 0.0))
    dy = jnp.where(fl, dy, jnp.maximum(dy, 0.0))
    pinf = infeasibility_certificate(dy, As, jnp.where(fl, ls, 0.0), jnp.where(fu, us, 0.0), _tmv, _EPS_PINF)
    pinf = pinf | dual_infeasible
    return solution(xo, yo, prim_res, dual_res, status_code(bad, solved, pinf), bad, iters,
                    rho=jnp.where(bad, jnp.asarray(o.rho, dt), rho_out))


def _matmul(o):
    """The matrix product of options.matmul: broadcast-multiply + sum, or an XLA dot."""
    return _mm_reduce if o.matmul == "reduce" else (lambda A, B: A @ B)


def _polish(o, Ps, qs, As, ls, us, eq, fl, fu, x, y, unscale, sol, prims=XLA):
    """Primal-dual active-set passes from ADMM's (x, y) (scaled problem): a row is taken as active at its upper
    bound where y + (A x - u) > 0, at its lower bound where y + (A x - l) < 0 (Hintermueller, Ito and Kunisch,
    "The primal-dual active set strategy as a semismooth Newton method", 2002), equality rows always; the
    equality QP on those rows gives the next (x, y).  Each pass's unscaled result replaces the incumbent `sol`
    (x, y, prim_res, dual_res, eps_p, eps_d) where it is closer to OSQP's termination test."""
    dt = x.dtype
    fops = prims.polish_ops(o.matvec, o.linsolve)  # the equality-QP solves factor with options.linsolve
    reg = 1e-7 * (1.0 + jnp.max(jnp.abs(prims.diag(Ps))))
    piv_tol = jnp.finfo(dt).eps ** 2
    lz, uz = jnp.where(fl, ls, 0.0), jnp.where(fu, us, 0.0)
    ratio = lambda s: jnp.maximum(s[2] / s[4], s[3] / s[5])
    tol = 1e-6

    def solve_on(act_u, act_l, x, y, sol):
        """The equality QP on the working set (act_u at u, act_l at l, equality rows), its multipliers' signs
        projected, and the incumbent replaced where the result is closer to OSQP's termination test."""
        fa = (act_u | act_l | eq).astype(dt)
        bnd = jnp.where(act_u | eq, uz, jnp.where(act_l, lz, 0.0)) * fa
        x, y = active_set_qp(fops, Ps, qs, As, x, fa, bnd, reg, piv_tol, y=y, rho=o.polish_rho, steps=o.polish_steps)
        yp = jnp.where(act_u, jnp.maximum(y, 0.0), jnp.where(act_l, jnp.minimum(y, 0.0), y))
        new = unscale(x, yp)
        take = (ratio(new) < ratio(sol)) & prims.all(jnp.isfinite(new[0]))
        return x, y, tuple(jnp.where(take, a, b) for a, b in zip(new, sol))
    act_u = fu & ~eq & (y > 0)
    act_l = fl & ~eq & (y < 0)
    for _ in range(o.polish_passes):
        Ax = _mv(As, x)
        act_u = fu & ~eq & (y + (Ax - uz) > 0)
        act_l = fl & ~eq & ~act_u & (y + (Ax - lz) < 0)
        x, y, sol = solve_on(act_u, act_l, x, y, sol)
        y = jnp.where(act_u, jnp.maximum(y, 0.0), jnp.where(act_l, jnp.minimum(y, 0.0), y))
    for _ in range(o.polish_swaps):
        act_u, act_l, _, _, _ = _one_change(act_u, act_l, _mv(As, x), y, fu, fl, eq, lz, uz, tol)
        y = jnp.where(act_u | act_l | eq, y, 0.0)
        x, y, sol = solve_on(act_u, act_l, x, y, sol)
    return sol


def _one_change(act_u, act_l, Ax, y, fu, fl, eq, lz, uz, tol):
    """One change of the working set: add the most violated inactive row (feasibility first), else drop the active
    row whose multiplier has the most wrong sign; no change once both are within tolerance. Returns the new
    (act_u, act_l), whether a row was added and whether one was dropped, and that row."""
    free_u, free_l = fu & ~eq & ~act_u & ~act_l, fl & ~eq & ~act_u & ~act_l
    vu = jnp.where(free_u, Ax - uz, -jnp.inf)
    vl = jnp.where(free_l, lz - Ax, -jnp.inf)
    v = jnp.maximum(vu, vl)
    iv = jnp.argmax(v)
    wrong = jnp.where(act_u, -y, jnp.where(act_l, y, -jnp.inf))
    iw = jnp.argmax(wrong)
    add = jnp.max(v) > tol              # v[iv], without a gather (which a Pallas Triton kernel has not)
    drop = ~add & (jnp.max(wrong) > tol)
    rows = jnp.arange(Ax.shape[0])
    act_u = jnp.where(add & (rows == iv) & (vu >= vl), True, act_u)
    act_l = jnp.where(add & (rows == iv) & (vl > vu), True, act_l)
    act_u = jnp.where(drop & (rows == iw), False, act_u)
    act_l = jnp.where(drop & (rows == iw), False, act_l)
    return act_u, act_l, add, drop, jnp.where(add, iv, iw)


def _polish_rank1(o, Ps, qs, As, ls, us, eq, fl, fu, x, y, unscale, sol, prims=XLA):
    """The same finish as _polish (primal-dual active-set passes, then single-change iterations), cheaper per
    solve: the equality-QP matrix H = P + rho A_W^T A_W + reg I is inverted (sweeps) once per pass and updated by
    Sherman-Morrison for each single change of the working set (a rank-one change of H) instead of refactored;
    each method-of-multipliers step is three matvecs (A^T y, H^-1 g, then P dx and A dx stacked) on residuals
    of the equality QP itself (P x and A x carried), so the round-off of the updated inverse only slows the
    refinement; candidates are compared by a scaled merit
    (max of bound violation and stationarity residual of the preconditioned, row-scaled problem) and only the
    best is unscaled, then kept where it beats ADMM's iterate `sol` by OSQP's termination test."""
    n, m, dt = x.shape[0], As.shape[0], x.dtype
    _mm = _matmul(o)
    rho = o.polish_rho
    reg = 1e-7 * (1.0 + jnp.max(jnp.abs(jnp.diag(Ps))))
    piv_tol = jnp.finfo(dt).eps ** 2
    lz, uz = jnp.where(fl, ls, 0.0), jnp.where(fu, us, 0.0)
    Ms = jnp.concatenate([Ps, As], 0)                 # one matvec gives P x and A x
    eye = jnp.eye(n, dtype=dt)
    rows = jnp.arange(m)

    def refine(Hinv, x, y, fa, bnd):
        """Method-of-multipliers steps on the equality QP of the rows fa (at bnd), from (x, fa y), as in
        core.active_set_qp: the multiplier update uses the step's own residual and A dx, so that stationarity
        holds for the computed quantities. P x and A x are carried (updated by P dx and A dx, one stacked
        matvec). Returns (x, y, P x, A x)."""
        y = fa * y
        t = _mv(Ms, x)
        Px, Ax = t[:n], t[n:]
        for _ in range(o.polish_steps):
            ry = fa * (Ax - bnd)
            dx = -_mv(Hinv, Px + qs + _tmv(As, y + rho * ry))
            t = _mv(Ms, dx)
            x, Px, Ax = x + dx, Px + t[:n], Ax + t[n:]
            y = y + rho * fa * (t[n:] + ry)
        return x, y, Px, Ax

    def candidate(act_u, act_l, x, y, Px, Ax, best):
        """Multiplier signs projected onto the working set's; (x, y) replaces the best so far where its scaled
        merit is lower (and x finite)."""
        yp = jnp.where(act_u, jnp.maximum(y, 0.0), jnp.where(act_l, jnp.minimum(y, 0.0), y))
        merit = jnp.maximum(jnp.max(jnp.abs(Ax - jnp.clip(Ax, ls, us))),
                            jnp.max(jnp.abs(Px + qs + _tmv(As, yp))))
        take = (merit < best[2]) & jnp.all(jnp.isfinite(x))
        return tuple(jnp.where(take, a, b) for a, b in zip((x, yp, merit), best))

    def working(act_u, act_l):
        fa = (act_u | act_l | eq).astype(dt)
        return fa, jnp.where(act_u | eq, uz, jnp.where(act_l, lz, 0.0)) * fa

    best = (x, y, jnp.asarray(jnp.inf, dt))
    act_u = fu & ~eq & (y > 0)
    act_l = fl & ~eq & (y < 0)
    Hinv = None
    Ax = _mv(As, x)
    for _ in range(o.polish_passes):
        act_u = fu & ~eq & (y + (Ax - uz) > 0)
        act_l = fl & ~eq & ~act_u & (y + (Ax - lz) < 0)
        fa, bnd = working(act_u, act_l)
        Hinv = sweep_inverse(Ps + rho * _mm(As.T * fa[None, :], As) + reg * eye, piv_tol)
        x, y, Px, Ax = refine(Hinv, x, y, fa, bnd)
        best = candidate(act_u, act_l, x, y, Px, Ax, best)
        y = jnp.where(act_u, jnp.maximum(y, 0.0), jnp.where(act_l, jnp.minimum(y, 0.0), y))
    if Hinv is None:
        fa, _ = working(act_u, act_l)
        Hinv = sweep_inverse(Ps + rho * _mm(As.T * fa[None, :], As) + reg * eye, piv_tol)
    tol = 1e-6
    for _ in range(o.polish_swaps):
        # One change of the working set, as in _polish; H^-1 follows by Sherman-Morrison. (Ax: of the current x,
        # from the last refinement.)
        act_u, act_l, add, drop, i = _one_change(act_u, act_l, Ax, y, fu, fl, eq, lz, uz, tol)
        a = _tmv(As, (rows == i).astype(dt))
        h = _mv(Hinv, a)
        sgn = jnp.where(add, 1.0, jnp.where(drop, -1.0, 0.0)).astype(dt)
        # (H + s rho a a^T)^-1 = H^-1 - s rho h h^T / (1 + s rho a^T h); a drop's denominator is positive in exact
        # arithmetic (H without the row is SPD), kept so against round-off.
        den = jnp.maximum(1.0 + sgn * rho * jnp.sum(a * h), 1e-6)
        Hinv = Hinv - (sgn * rho / den) * h[:, None] * h[None, :]
        fa, bnd = working(act_u, act_l)
        x, y, Px, Ax = refine(Hinv, x, y, fa, bnd)
        best = candidate(act_u, act_l, x, y, Px, Ax, best)
    if o.polish_swaps:
        # A drop's update subtracts rho h h^T from an inverse that holds it, which cancels in float32 when rho is
        # large; one refactorisation on the final working set bounds what the chain of updates can lose.
        fa, bnd = working(act_u, act_l)
        Hinv = sweep_inverse(Ps + rho * _mm(As.T * fa[None, :], As) + reg * eye, piv_tol)
        x, y, Px, Ax = refine(Hinv, x, y, fa, bnd)
        best = candidate(act_u, act_l, x, y, Px, Ax, best)
    new = unscale(best[0], best[1])
    ratio = lambda s: jnp.maximum(s[2] / s[4], s[3] / s[5])
    take = (ratio(new) < ratio(sol)) & jnp.all(jnp.isfinite(new[0]))
    return tuple(jnp.where(take, a, b) for a, b in zip(new, sol))
