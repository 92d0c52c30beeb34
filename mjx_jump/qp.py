"""Batched, fixed-iteration convex QP solver in pure JAX (OSQP standard form)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

SOLVED, MAX_ITER, PRIMAL_INFEASIBLE, NONFINITE_INPUT = 0, 1, 2, 3

_BIG = 1e20        # |bound| >= _BIG counts as infinite (OSQP convention)
_TAU = 0.99        # fraction-to-the-boundary factor of the step length
_RHO_EQ = 10.0     # weight of equality rows in the Newton matrix (proximal multipliers)
_N_FINAL = 2       # last iterations aim at mu = 0 (no floor), see the mu floor below
_ACT_RATIO = 1e-3  # polish: a bound is taken as active when z > _ACT_RATIO * s
_EPS_PINF = 1e-4   # Farkas-certificate threshold (scaled problem)
_WARM_PUSH = 1e-2  # warm start: slacks and duals pushed to at least this (scaled units)


@struct.dataclass
class QPSolution:
    x: jax.Array           # (n,) primal solution
    y: jax.Array           # (m,) dual, OSQP convention: y > 0 upper bound active, y < 0 lower
    prim_res: jax.Array    # () inf-norm of the bound violation of A x
    dual_res: jax.Array    # () inf-norm of P x + q + A^T y
    status: jax.Array      # () int32: SOLVED / MAX_ITER / PRIMAL_INFEASIBLE / NONFINITE_INPUT
    iterations: jax.Array  # () int32: iterations run (always the fixed count)
    rho: jax.Array | None = None  # () ADMM only: the penalty the next, warm-started solve should start from


def _ruiz(P, A, iters=10):
    """Ruiz equilibration of the KKT matrix [[P, A^T], [A, 0]] -> diagonal scalings (D, E)."""
    def body(_, de):
        D, E = de
        Ps, As = D[:, None] * P * D[None, :], E[:, None] * A * D[None, :]
        cn = jnp.maximum(jnp.max(jnp.abs(Ps), 0), jnp.max(jnp.abs(As), 0))
        fix = lambda v: jnp.where(v < 1e-4, 1.0, jnp.minimum(v, 1e4))
        return D / jnp.sqrt(fix(cn)), E / jnp.sqrt(fix(jnp.max(jnp.abs(As), 1)))
    ones = lambda k: jnp.ones((k,), P.dtype)
    return jax.lax.fori_loop(0, iters, body, (ones(P.shape[0]), ones(A.shape[0])))


def _chol(H, tol):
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


def _chol_solve(L, b):
    z = jax.scipy.linalg.solve_triangular(L, b, lower=True)
    return jax.scipy.linalg.solve_triangular(L, z, lower=True, trans="T")


def _max_step(v, dv, mask):
    """Largest a in (0, 1] with v + a dv >= 0 on the masked entries."""
    neg = mask & (dv < 0)
    return jnp.minimum(1.0, jnp.min(jnp.where(neg, -v / jnp.where(neg, dv, -1.0), 1.0)))


def standardize(P, q, A, l, u):
    """The input check and row classes every solver here starts with (OSQP conventions): float32 or wider, P
    symmetrised, |bound| >= 1e20 -> inf; NaN anywhere or inf outside l/u -> bad (then P = I, q = A = 0, bounds
    free: a problem with the safe zero solution). Returns (P, q, A, l, u, bad, finite l, finite u, equality rows)."""
    n = q.shape[0]
    dt = jnp.result_type(P, q, A, l, u, jnp.float32)
    P, q, A, l, u = (jnp.asarray(v, dt) for v in (P, q, A, l, u))
    # ---- input check: NaN anywhere, or inf outside l/u -> NONFINITE_INPUT, safe zeros.
    bad = ~(jnp.all(jnp.isfinite(P)) & jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(A))
            & ~jnp.any(jnp.isnan(l)) & ~jnp.any(jnp.isnan(u)))
    P = jnp.where(bad, jnp.eye(n, dtype=dt), 0.5 * (P + P.T))
    q, A = jnp.where(bad, 0.0, q), jnp.where(bad, 0.0, A)
    l = jnp.where(bad | (l <= -_BIG), -jnp.inf, l)
    u = jnp.where(bad | (u >= _BIG), jnp.inf, u)
    fl, fu = jnp.isfinite(l), jnp.isfinite(u)
    eq = fl & fu & (u - l <= 1e-7 * (1.0 + jnp.abs(l) + jnp.abs(u)))
    return P, q, A, l, u, bad, fl, fu, eq


IMPLS = ("auto", "library", "fused", "admm")


def solve(P, q, A, l, u, *, iters: int = 20, warm_start: QPSolution | None = None,
          eps_abs: float = 1e-4, eps_rel: float = 1e-4, polish: bool = True, impl: str = "auto") -> QPSolution:
    """min 1/2 x^T P x + q^T x  s.t.  l <= A x <= u, for ONE problem (batch with jax.vmap).

    Mehrotra predictor-corrector interior-point method with a fixed number ``iters``
    (static) of iterations, followed by an active-set polish.  Rows with l == u are
    equalities; +-inf (or |bound| >= 1e20) bounds are absent.  NaN input gives status
    NONFINITE_INPUT and x = y = 0.  ``warm_start`` (optional) seeds x and the duals, pushed
    back into the interior; interior-point methods gain little from it.  ``polish=False``
    skips the active-set polish (the interior-point iterate alone).

    ``impl``: "library" is the solver below (XLA dots, triangular_solve, eigh in the polish);
    "fused" is mjx_jump.qp_fused, the same method written without library calls (matvecs as
    multiply+sum, Cholesky + unrolled triangular inverse, eigh-free polish), which XLA fuses
    better on GPUs; "admm" is mjx_jump.qp_admm, OSQP's ADMM with one factorisation and ``iters`` cheap
    iterations (no polish: an approximation whose accuracy depends on iters; benefits from ``warm_start``;
    ``polish`` is ignored); "auto" (default) picks "library" on CPU and "fused" elsewhere, at lowering
    time (jax.lax.platform_dependent).  Measured (benchmarks/qp_bench.py, WBC QPs, 20
    iterations): one H100 at 4096, library 5.56 ms vs fused 3.33 ms; 2-core CPU at 256,
    library 44.6 ms vs fused 96.5 ms.  Both are tested against float64 OSQP.

    Iterations: on the WBC-like test problems (n=12, m=32 and n=18, m=30 with 6 equality
    rows, float32) every one of 6000 is SOLVED with violation <= 7e-5 from iters=10 on;
    iters=8 still solves all but violates equality rows by up to 6e-3.  Use iters >= 12.
    """
    if impl not in IMPLS:
        raise ValueError(f"qp.solve impl = {impl!r}: allowed values are {IMPLS}")

    def library(P, q, A, l, u):
        with jax.default_matmul_precision("highest"):
            return _solve(P, q, A, l, u, iters, warm_start, eps_abs, eps_rel, polish)

    def fused(P, q, A, l, u):
        from mjx_jump import qp_fused
        s = qp_fused.solve(P, q, A, l, u, iters=iters, warm_start=warm_start, eps_abs=eps_abs,
                           eps_rel=eps_rel, polish=polish)
        return QPSolution(x=s.x, y=s.y, prim_res=s.prim_res, dual_res=s.dual_res, status=s.status,
                          iterations=s.iterations)

    if impl == "admm":
        from mjx_jump import qp_admm
        return qp_admm.solve(P, q, A, l, u, iters=iters, warm_start=warm_start, eps_abs=eps_abs, eps_rel=eps_rel)
    if impl == "library":
        return library(P, q, A, l, u)
    if impl == "fused":
        return fused(P, q, A, l, u)
    return jax.lax.platform_dependent(P, q, A, l, u, cpu=library, default=fused)


def _solve(P, q, A, l, u, iters, warm_start, eps_abs, eps_rel, polish):
    n, m = q.shape[0], l.shape[0]
    P, q, A, l, u, bad, fl, fu, eq = standardize(P, q, A, l, u)
    dt = P.dtype
    eps = jnp.finfo(dt).eps
    # ---- row classes as masks (fixed shapes): lower / upper bound, equality, free.
    ml, mu, free = fl & ~eq, fu & ~eq, ~(fl | fu)
    fml, fmu, feq = (v.astype(dt) for v in (ml, mu, eq))

    # ---- scaling: Ruiz on the KKT matrix, then OSQP's cost scaling c.  Solve for
    # x_s = x / D with rows E A D, bounds E l, E u, cost c (P, q); y = E y_s / c.
    D, E = _ruiz(P, jnp.where(free[:, None], 0.0, A))
    Ps, As = D[:, None] * P * D[None, :], jnp.where(free[:, None], 0.0, E[:, None] * A * D)
    c = 1.0 / jnp.clip(jnp.maximum(jnp.mean(jnp.max(jnp.abs(Ps), 0)), jnp.max(jnp.abs(D * q))),
                       1e-4, 1e4)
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
        return _chol(Ps + (As.T * w) @ As + reg * jnp.eye(n, dtype=dt), piv_tol)

    # ---- starting point: x minimises the cost plus a unit penalty pulling A x to the
    # bounds (equality: onto them); slacks and duals pushed into the interior (>= 1).
    # A warm start keeps x and the duals, pushed to >= _WARM_PUSH (measured: from the exact
    # solution 5 iterations then suffice; from a perturbed problem it is about as good as
    # a cold start, the usual interior-point experience).
    if warm_start is None:
        w0 = jnp.where(free, 0.0, 1.0)
        tgt = jnp.where(ml & mu, b, jnp.where(ml, ls, us))
        x = _chol_solve(newton_factor(w0), -qs + As.T @ (w0 * tgt))
        zl, zu, ye = fml, fmu, jnp.zeros((m,), dt)
    else:
        x = jnp.where(bad, 0.0, warm_start.x / D)
        y0 = jnp.where(bad, 0.0, warm_start.y * c / E)
        zl, zu, ye = jnp.maximum(-y0, 0.0), jnp.maximum(y0, 0.0), feq * y0
    Ax = As @ x
    th = 1.0 if warm_start is None else _WARM_PUSH
    sl = jnp.where(ml, jnp.maximum(Ax - ls, th), 1.0)
    su = jnp.where(mu, jnp.maximum(us - Ax, th), 1.0)
    zl, zu = fml * jnp.maximum(zl, th), fmu * jnp.maximum(zu, th)
    q_o = jnp.max(jnp.abs(q))

    def residuals(st):
        x, sl, zl, su, zu, ye = st
        Ax, Px = As @ x, Ps @ x
        rd = Px + qs + As.T @ (zu - zl + ye)                 # stationarity
        rl, ru, re = fml * (Ax - sl - ls), fmu * (Ax + su - us), feq * (Ax - b)
        gap = jnp.sum(sl * zl) + jnp.sum(su * zu)            # complementarity
        # merit = distance to OSQP's SOLVED test in original units (+ relative gap);
        # the best iterate is kept, since f32 round-off makes late iterates noisy.
        icd = 1.0 / (c * D)
        tol_p = eps_abs + eps_rel * jnp.max(jnp.abs(Ax) / E)
        tol_d = eps_abs + eps_rel * jnp.maximum(jnp.max(jnp.abs(Px) * icd), q_o)
        obj = jnp.abs(0.5 * x @ Px + qs @ x) / c
        merit = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(rl + ru + re) / E) / tol_p,
                                        jnp.max(jnp.abs(rd) * icd) / tol_d),
                            gap / c / (eps_abs + eps_rel * obj))
        return rd, rl, ru, re, gap, merit

    def iteration(it, carry):
        st, best, best_merit = carry
        x, sl, zl, su, zu, ye = st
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
                Adx = As @ dx
                dsl, dsu = fml * (Adx + rl), fmu * (-ru - Adx)
                dzl, dzu = -fml * (cl + zl * dsl) / sl, -fmu * (cu + zu * dsu) / su
                return dx, dsl, dzl, dsu, dzu, feq * _RHO_EQ * (Adx + re)
            g = fml * (cl + zl * rl) / sl - fmu * (cu - zu * ru) / su + feq * _RHO_EQ * re
            dx = _chol_solve(L, -rd - As.T @ g)
            d = back(dx)                                     # one step of iterative
            r_lin = Ps @ dx + As.T @ (d[4] - d[2] + d[5]) + rd   # refinement on the
            return back(dx - _chol_solve(L, r_lin))          # unreduced stationarity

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
    inf_n = lambda v: jnp.max(jnp.abs(v), initial=0.0)

    def criteria(xs, ys):
        """Unscale; OSQP's residuals and their ratio to OSQP's tolerances (SOLVED: <= 1)."""
        x, y = jnp.where(bad, 0.0, D * xs), jnp.where(bad, 0.0, E * ys / c)
        Ax, Px, Aty = A @ x, P @ x, A.T @ y
        pr = jnp.max(jnp.maximum(jnp.maximum(Ax - u, l - Ax), 0.0), initial=0.0)
        dr = jnp.max(jnp.abs(Px + q + Aty))
        eps_p = eps_abs + eps_rel * jnp.maximum(inf_n(Ax), inf_n(jnp.clip(Ax, l, u)))
        eps_d = eps_abs + eps_rel * jnp.maximum(jnp.maximum(inf_n(Px), inf_n(Aty)), inf_n(q))
        return x, y, pr, dr, jnp.maximum(pr / eps_p, dr / eps_d)

    sol = criteria(x, zu - zl + ye)
    if polish:
        # ---- polish: solve the equality QP on the active set guessed from the IPM, in
        # a null-space basis of the active rows (eigh of A_a^T A_a), so P is never added
        # to huge weights.  A second pass adds the bounds the first one violates (weakly
        # active, degenerate rows the IPM had not settled).  A pass is kept if closer to
        # SOLVED than the incumbent, or more feasible and well within the tolerances.
        def polish_pass(act_l, act_u, sol):
            act = act_l | act_u | eq
            Aa = jnp.where(act[:, None], As, 0.0)
            bnd = jnp.where(act_u, us, jnp.where(act_l, ls, b)) * act
            lam, V = jnp.linalg.eigh(Aa.T @ Aa)
            rk = lam > 1e-6 * jnp.maximum(jnp.max(lam), 1e-30)     # range of A_a^T
            Gp = (V * jnp.where(rk, 1.0 / jnp.where(rk, lam, 1.0), 0.0)) @ V.T  # (A_a^T A_a)^+
            xp = x + Gp @ (Aa.T @ (bnd - Aa @ x))                # onto the active bounds
            nm = (~rk).astype(dt)                                # null-space coordinates
            K = nm[:, None] * (V.T @ Ps @ V) * nm[None, :] + jnp.diag(1.0 - nm) + reg * jnp.eye(n)
            xp = xp + V @ _chol_solve(_chol(K, piv_tol), -nm * (V.T @ (Ps @ xp + qs)))
            yp = -(Aa @ (Gp @ (Ps @ xp + qs)))                   # least-squares multipliers,
            yp = jnp.where(act_u & ~act_l, jnp.maximum(yp, 0.0),  # sign-projected: a wrong
                           jnp.where(act_l & ~act_u, jnp.minimum(yp, 0.0), yp))  # guess
            pol = criteria(xp, yp)                               # shows in the dual residual
            take = (((pol[-1] < sol[-1]) | ((pol[2] <= sol[2]) & (pol[-1] < 0.1)))
                    & jnp.all(jnp.isfinite(pol[0])))
            return tuple(jnp.where(take, p, s) for p, s in zip(pol, sol)), As @ xp

        act_l, act_u = ml & (zl > _ACT_RATIO * sl), mu & (zu > _ACT_RATIO * su)
        sol, Axp = polish_pass(act_l, act_u, sol)
        tol = 1e-6 * (1.0 + jnp.abs(Axp))
        sol, _ = polish_pass(act_l | (ml & (Axp < ls - tol)), act_u | (mu & (Axp > us + tol)), sol)
    x, y, prim_res, dual_res, crit = sol

    # ---- status.  Farkas certificate from the last iterate's (diverging) duals.
    ys = last[4] - last[2] + last[5]
    dn = ys / jnp.maximum(inf_n(ys), 1e-30)
    supp = jnp.sum(jnp.where(dn > 0, us * dn, 0.0) + jnp.where(dn < 0, ls * dn, 0.0))
    pinf = (inf_n(As.T @ dn) <= _EPS_PINF) & (supp < -_EPS_PINF)
    status = jnp.where(bad, NONFINITE_INPUT, jnp.where(
        crit <= 1.0, SOLVED, jnp.where(pinf, PRIMAL_INFEASIBLE, MAX_ITER))).astype(jnp.int32)
    inf = jnp.asarray(jnp.inf, dt)
    return QPSolution(x=x, y=y, prim_res=jnp.where(bad, inf, prim_res),
                      dual_res=jnp.where(bad, inf, dual_res), status=status,
                      iterations=jnp.asarray(iters, jnp.int32))
