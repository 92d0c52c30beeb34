"""Mehrotra predictor-corrector interior-point QP with a fixed iteration count and an active-set polish."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_jump.qp.core import (QPSolution, active_set_qp, cost_scale, infeasibility_certificate, osqp_residuals,
                              ruiz, solution, standardize, status_code)
from mjx_jump.qp.ops import Ops

_TAU = 0.99        # fraction-to-the-boundary factor of the step length
_RHO_EQ = 10.0     # weight of equality rows in the Newton matrix (proximal multipliers)
_N_FINAL = 2       # last iterations aim at mu = 0 (no floor), see the mu floor below
_ACT_RATIO = 1e-3  # polish: a bound is taken as active when z > _ACT_RATIO * s
_EPS_PINF = 1e-4   # Farkas-certificate threshold (scaled problem)
_WARM_PUSH = 1e-2  # warm start: slacks and duals pushed to at least this (scaled units)


def _max_step(v, dv, mask):
    """Largest a in (0, 1] with v + a dv >= 0 on the masked entries."""
    neg = mask & (dv < 0)
    return jnp.minimum(1.0, jnp.min(jnp.where(neg, -v / jnp.where(neg, dv, -1.0), 1.0)))


def _active_eigh(ops, Ps, qs, As, x, fa, bnd, reg, piv_tol):
    """The equality QP on the active rows (fa = 1) in a null-space basis of the active rows (eigh of A_a^T A_a),
    so P is never added to huge weights; least-squares multipliers."""
    n, dt = x.shape[0], x.dtype
    Aa = jnp.where(fa[:, None] > 0, As, 0.0)
    lam, V = jnp.linalg.eigh(Aa.T @ Aa)
    rk = lam > 1e-6 * jnp.maximum(jnp.max(lam), 1e-30)     # range of A_a^T
    Gp = (V * jnp.where(rk, 1.0 / jnp.where(rk, lam, 1.0), 0.0)) @ V.T  # (A_a^T A_a)^+
    xp = x + Gp @ (Aa.T @ (bnd - Aa @ x))                # onto the active bounds
    nm = (~rk).astype(dt)                                # null-space coordinates
    K = nm[:, None] * (V.T @ Ps @ V) * nm[None, :] + jnp.diag(1.0 - nm) + reg * jnp.eye(n)
    xp = xp + V @ ops.fsolve(ops.factor(K, piv_tol), -nm * (V.T @ (Ps @ xp + qs)))
    return xp, -(Aa @ (Gp @ (Ps @ xp + qs)))


def solve(P, q, A, l, u, iters: int, warm_start: QPSolution | None, eps_abs: float, eps_rel: float, polish: bool,
          ops: Ops) -> QPSolution:
    """min 1/2 x^T P x + q^T x  s.t.  l <= A x <= u for one problem, ``iters`` (static) Mehrotra iterations on the
    ops given (mjx_jump.qp.ops.LIBRARY or ops.fused(...)), then (``polish``) an active-set polish; see
    mjx_jump.qp.solve."""
    n, m = q.shape[0], l.shape[0]
    P, q, A, l, u, bad, fl, fu, eq = standardize(P, q, A, l, u)
    dt = P.dtype
    eps = jnp.finfo(dt).eps
    mv, tmv = ops.mv, ops.tmv
    # ---- row classes as masks (fixed shapes): lower / upper bound, equality, free.
    ml, mu, free = fl & ~eq, fu & ~eq, ~(fl | fu)
    fml, fmu, feq = (v.astype(dt) for v in (ml, mu, eq))

    # ---- scaling: Ruiz on the KKT matrix, then OSQP's cost scaling c.  Solve for
    # x_s = x / D with rows E A D, bounds E l, E u, cost c (P, q); y = E y_s / c.
    D, E = ruiz(P, jnp.where(free[:, None], 0.0, A))
    Ps, As = D[:, None] * P * D[None, :], jnp.where(free[:, None], 0.0, E[:, None] * A * D)
    c = cost_scale(Ps, D, q)
    Ps, qs = c * Ps, c * D * q
    ls, us = jnp.where(fl, E * l, 0.0), jnp.where(fu, E * u, 0.0)
    b = 0.5 * (ls + us)                                      # equality right-hand side
    nb = jnp.maximum(jnp.sum(fml) + jnp.sum(fmu), 1.0)       # number of bound slots
    reg = 1e-7 * (1.0 + jnp.max(jnp.abs(jnp.diag(Ps))))      # proximal term, P only PSD
    piv_tol = eps ** 2
    # mu floor: in float32 the weights z/s of active bounds must stay <~ 1e5, or forming
    # P + A^T W A rounds P away (P's entries here are ~1e-6..1e-2 of A^T W A's) and the
    # iterates become noise (measured: without a floor they diverge once mu < ~1e-7).
    # Its O(nb * floor) bias is removed by the _N_FINAL last steps and by the polish.
    mu_floor = 1e-4 * jnp.sqrt(eps / jnp.finfo(jnp.float32).eps)

    def newton_factor(w):
        return ops.factor(Ps + ops.gram(As, w) + reg * jnp.eye(n, dtype=dt), piv_tol)

    # ---- starting point: x minimises the cost plus a unit penalty pulling A x to the
    # bounds (equality: onto them); slacks and duals pushed into the interior (>= 1).
    # A warm start keeps x and the duals, pushed to >= _WARM_PUSH (measured: from the exact
    # solution 5 iterations then suffice; from a perturbed problem it is about as good as
    # a cold start, the usual interior-point experience).
    if warm_start is None:
        w0 = jnp.where(free, 0.0, 1.0)
        tgt = jnp.where(ml & mu, b, jnp.where(ml, ls, us))
        x = ops.fsolve(newton_factor(w0), -qs + tmv(As, w0 * tgt))
        zl, zu, ye = fml, fmu, jnp.zeros((m,), dt)
    else:
        x = jnp.where(bad, 0.0, warm_start.x / D)
        y0 = jnp.where(bad, 0.0, warm_start.y * c / E)
        zl, zu, ye = jnp.maximum(-y0, 0.0), jnp.maximum(y0, 0.0), feq * y0
    Ax = mv(As, x)
    th = 1.0 if warm_start is None else _WARM_PUSH
    sl = jnp.where(ml, jnp.maximum(Ax - ls, th), 1.0)
    su = jnp.where(mu, jnp.maximum(us - Ax, th), 1.0)
    zl, zu = fml * jnp.maximum(zl, th), fmu * jnp.maximum(zu, th)
    q_o = jnp.max(jnp.abs(q))

    def residuals(st):
        x, sl, zl, su, zu, ye = st
        Ax, Px = mv(As, x), mv(Ps, x)
        rd = Px + qs + tmv(As, zu - zl + ye)                 # stationarity
        rl, ru, re = fml * (Ax - sl - ls), fmu * (Ax + su - us), feq * (Ax - b)
        gap = jnp.sum(sl * zl) + jnp.sum(su * zu)            # complementarity
        # merit = distance to OSQP's SOLVED test in original units (+ relative gap);
        # the best iterate is kept, since f32 round-off makes late iterates noisy.
        icd = 1.0 / (c * D)
        tol_p = eps_abs + eps_rel * jnp.max(jnp.abs(Ax) / E)
        tol_d = eps_abs + eps_rel * jnp.maximum(jnp.max(jnp.abs(Px) * icd), q_o)
        obj = jnp.abs(ops.quad(x, Px, qs)) / c
        merit = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(rl + ru + re) / E) / tol_p,
                                        jnp.max(jnp.abs(rd) * icd) / tol_d),
                            gap / c / (eps_abs + eps_rel * obj))
        return rd, rl, ru, re, gap, merit

    def iteration(it, carry):
        st, best, best_merit = carry
        _, sl, zl, su, zu, _ = st
        rd, rl, ru, re, gap, merit = residuals(st)
        better = merit < best_merit
        best = jax.tree_util.tree_map(lambda v, o: jnp.where(better, v, o), st, best)
        best_merit = jnp.minimum(merit, best_merit)
        mu_c = gap / nb
        # Slacks and duals eliminated -> normal equations (P + A^T W A) dx = rhs, n x n.
        # Equality rows get the fixed weight _RHO_EQ (A_e dx - dy_e / rho = -r_e): a huge
        # weight would drown P in float32; the multiplier update makes r_e -> 0 anyway.
        w = zl / sl + zu / su + feq * _RHO_EQ
        L = newton_factor(w)

        def direction(cl, cu):                               # cl, cu: s*z residuals
            def back(dx):                                    # dx -> (dx, ds, dz, dy_e)
                Adx = mv(As, dx)
                dsl, dsu = fml * (Adx + rl), fmu * (-ru - Adx)
                dzl, dzu = -fml * (cl + zl * dsl) / sl, -fmu * (cu + zu * dsu) / su
                return dx, dsl, dzl, dsu, dzu, feq * _RHO_EQ * (Adx + re)
            g = fml * (cl + zl * rl) / sl - fmu * (cu - zu * ru) / su + feq * _RHO_EQ * re
            dx = ops.fsolve(L, -rd - tmv(As, g))
            d = back(dx)                                     # one step of iterative
            r_lin = mv(Ps, dx) + tmv(As, d[4] - d[2] + d[5]) + rd   # refinement on the
            return back(dx - ops.fsolve(L, r_lin))           # unreduced stationarity

        def step_len(d):
            return jnp.minimum(jnp.minimum(_max_step(sl, d[1], ml), _max_step(zl, d[2], ml)),
                               jnp.minimum(_max_step(su, d[3], mu), _max_step(zu, d[4], mu)))

        # Mehrotra predictor (affine scaling direction) ...
        aff = direction(sl * zl, su * zu)
        a = step_len(aff)
        mu_aff = (jnp.sum((sl + a * aff[1]) * (zl + a * aff[2]))
                  + jnp.sum((su + a * aff[3]) * (zu + a * aff[4]))) / nb
        sigma = jnp.clip((mu_aff / jnp.maximum(mu_c, 1e-30)) ** 3, 0.0, 1.0)
        # ... and corrector (second-order term, centring towards max(sigma mu, floor)).
        tgt = jnp.where(it >= iters - _N_FINAL, 0.0, jnp.maximum(sigma * mu_c, mu_floor))
        d = direction(sl * zl + aff[1] * aff[2] - tgt * fml, su * zu + aff[3] * aff[4] - tgt * fmu)
        a = _TAU * step_len(d)
        new = tuple(v + a * dv for v, dv in zip(st, d))
        ok = jnp.all(jnp.array([jnp.all(jnp.isfinite(v)) for v in new]))
        return tuple(jnp.where(ok, v, o) for v, o in zip(new, st)), best, best_merit

    st0 = (x, sl, zl, su, zu, ye)
    init = (st0, st0, jnp.asarray(jnp.inf, dt))
    last, best, best_merit = jax.lax.fori_loop(0, iters, iteration, init)
    take_last = residuals(last)[-1] < best_merit
    x, sl, zl, su, zu, ye = (jnp.where(take_last, v, o) for v, o in zip(last, best))

    def criteria(xs, ys):
        """Unscale; OSQP's residuals and their ratio to OSQP's tolerances (SOLVED: <= 1)."""
        x, y = jnp.where(bad, 0.0, D * xs), jnp.where(bad, 0.0, E * ys / c)
        pr, dr, eps_p, eps_d = osqp_residuals(P, q, A, l, u, x, y, mv, tmv, eps_abs, eps_rel)
        return x, y, pr, dr, jnp.maximum(pr / eps_p, dr / eps_d)

    sol = criteria(x, zu - zl + ye)
    if polish:
        # ---- polish: solve the equality QP on the active set guessed from the IPM.  A second pass adds the
        # bounds the first one violates (weakly active, degenerate rows the IPM had not settled).  A pass is kept
        # if closer to SOLVED than the incumbent, or more feasible and well within the tolerances.
        active_qp = _active_eigh if ops.polish == "eigh" else active_set_qp

        def polish_pass(act_l, act_u, sol):
            fa = (act_l | act_u | eq).astype(dt)
            bnd = jnp.where(act_u, us, jnp.where(act_l, ls, b)) * fa
            xp, yp = active_qp(ops, Ps, qs, As, x, fa, bnd, reg, piv_tol)
            yp = jnp.where(act_u & ~act_l, jnp.maximum(yp, 0.0),    # sign-projected: a wrong
                           jnp.where(act_l & ~act_u, jnp.minimum(yp, 0.0), yp))  # guess
            pol = criteria(xp, yp)                               # shows in the dual residual
            take = (((pol[-1] < sol[-1]) | ((pol[2] <= sol[2]) & (pol[-1] < 0.1)))
                    & jnp.all(jnp.isfinite(pol[0])))
            return tuple(jnp.where(take, p, s) for p, s in zip(pol, sol)), mv(As, xp)

        act_l, act_u = ml & (zl > _ACT_RATIO * sl), mu & (zu > _ACT_RATIO * su)
        sol, Axp = polish_pass(act_l, act_u, sol)
        tol = 1e-6 * (1.0 + jnp.abs(Axp))
        sol, _ = polish_pass(act_l | (ml & (Axp < ls - tol)), act_u | (mu & (Axp > us + tol)), sol)
    x, y, prim_res, dual_res, crit = sol

    # ---- status.  Farkas certificate from the last iterate's (diverging) duals.
    pinf = infeasibility_certificate(last[4] - last[2] + last[5], As, ls, us, tmv, _EPS_PINF)
    return solution(x, y, prim_res, dual_res, status_code(bad, crit <= 1.0, pinf), bad, iters)
