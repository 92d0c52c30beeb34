"""Library-call-free variant of the QP solver in mjx_jump.qp (no dots, triangular solves or eigh): GPU default."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from mjx_jump.linalg import cholesky as _chol, pairwise_sum as _sum, tri_inv as _tri_inv
from mjx_jump.qp import standardize

SOLVED, MAX_ITER, PRIMAL_INFEASIBLE, NONFINITE_INPUT = 0, 1, 2, 3

_TAU = 0.99        # fraction-to-the-boundary factor of the step length
_RHO_EQ = 10.0     # weight of equality rows in the Newton matrix (proximal multipliers)
_N_FINAL = 2       # last iterations aim at mu = 0 (no floor), see the mu floor below
_ACT_RATIO = 1e-3  # polish: a bound is taken as active when z > _ACT_RATIO * s
_EPS_PINF = 1e-4   # Farkas-certificate threshold (scaled problem)
_POLISH_RHO = 1e2  # polish: penalty weight of the active rows (scaled units)
_POLISH_STEPS = 3  # polish: refinement steps per pass
_WARM_PUSH = 1e-2  # warm start: slacks and duals pushed to at least this (scaled units)


@struct.dataclass
class QPSolution:
    x: jax.Array           # (n,) primal solution
    y: jax.Array           # (m,) dual, OSQP convention: y > 0 upper bound active, y < 0 lower
    prim_res: jax.Array    # () inf-norm of the bound violation of A x
    dual_res: jax.Array    # () inf-norm of P x + q + A^T y
    status: jax.Array      # () int32: SOLVED / MAX_ITER / PRIMAL_INFEASIBLE / NONFINITE_INPUT
    iterations: jax.Array  # () int32: iterations run (always the fixed count)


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


# ---- small dense linear algebra without library calls.  Under vmap every dot_general,
# triangular_solve and eigh is a separate cuBLAS / cuSolver call per use (~100 per
# iteration): the batched solve was launch-latency bound on GPU (5.2 of the 7 ms stack
# step, H100, batch 4096).  Here matvecs are broadcast-multiply + jnp.sum over the static
# small sizes (n ~ 12-18, m ~ 30), which XLA fuses with the elementwise code around them;
# the Newton matrix is Cholesky-factored (_chol) and its factor inverted (_tri_inv), n
# fused steps each, so each of the four solves per iteration is two matvecs instead of two
# chains of n sequential substitution kernels.  Results differ from the dot/trsm/eigh
# version by float32 round-off only.  Private switches, read at trace time, keep the
# alternatives for benchmarks/qp_bench.py: _MATVEC = "unroll" (sums of column terms,
# purely elementwise); _LINSOLVE = "chol" (unrolled substitutions per solve) or "inv"
# (sweep-operator inverse of H: half the sequential steps, but its float32 error grows
# with cond(H) instead of sqrt(cond(H)): 4 of 384 OSQP test problems not SOLVED).
_MATVEC = "reduce"


def _mv(A, x):
    """A @ x."""
    if _MATVEC == "reduce":
        return jnp.sum(A * x[None, :], 1)
    return _sum([A[:, k] * x[k] for k in range(A.shape[1])])


def _tmv(A, y):
    """A.T @ y."""
    if _MATVEC == "reduce":
        return jnp.sum(A * y[:, None], 0)
    return _sum([A[i] * y[i] for i in range(A.shape[0])])


def _gram(A, w):
    """A.T @ diag(w) @ A."""
    Aw = A * w[:, None]
    if _MATVEC == "reduce":
        return jnp.sum(Aw[:, :, None] * A[:, None, :], 0)
    return _sum([Aw[i][:, None] * A[i][None, :] for i in range(A.shape[0])])


def _dot(a, b):
    return jnp.sum(a * b)


def _chol_solve(L, b):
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


def _spd_inv(H, tol):
    """H^-1 by the sweep operator (symmetric Gauss-Jordan, no pivoting): n steps, each one
    elementwise update of the whole matrix (one fused kernel), after which every solve is a
    matvec.  In-order sweeps meet the same pivots as _chol; a tiny or negative one gets the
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


_LINSOLVE = "cinv"


def _factor(H, tol):
    if _LINSOLVE == "inv":
        return _spd_inv(H, tol)
    L = _chol(H, tol)
    return _tri_inv(L) if _LINSOLVE == "cinv" else L


def _fsolve(F, b):
    if _LINSOLVE == "inv":
        return _mv(F, b)
    return _tmv(F, _mv(F, b)) if _LINSOLVE == "cinv" else _chol_solve(F, b)


def _max_step(v, dv, mask):
    """Largest a in (0, 1] with v + a dv >= 0 on the masked entries."""
    neg = mask & (dv < 0)
    return jnp.minimum(1.0, jnp.min(jnp.where(neg, -v / jnp.where(neg, dv, -1.0), 1.0)))


def solve(P, q, A, l, u, *, iters: int = 20, warm_start: QPSolution | None = None,
          eps_abs: float = 1e-4, eps_rel: float = 1e-4, polish: bool = True) -> QPSolution:
    """min 1/2 x^T P x + q^T x  s.t.  l <= A x <= u, for ONE problem (batch with jax.vmap).

    Mehrotra predictor-corrector interior-point method with a fixed number ``iters``
    (static) of iterations, followed by an active-set polish (``polish=False`` skips it:
    cheaper, still SOLVED on the test problems, dual residuals ~10x larger).  Rows with l == u are
    equalities; +-inf (or |bound| >= 1e20) bounds are absent.  NaN input gives status
    NONFINITE_INPUT and x = y = 0.  ``warm_start`` (optional) seeds x and the duals, pushed
    back into the interior; interior-point methods gain little from it.

    Iterations: on the WBC-like test problems (n=12, m=32 and n=18, m=30 with 6 equality
    rows, float32) every one of 6000 is SOLVED with violation <= 7e-5 from iters=10 on;
    iters=8 still solves all but violates equality rows by up to 6e-3.  Use iters >= 12.
    """
    with jax.default_matmul_precision("highest"):
        return _solve(P, q, A, l, u, iters, warm_start, eps_abs, eps_rel, polish)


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
        return _factor(Ps + _gram(As, w) + reg * jnp.eye(n, dtype=dt), piv_tol)

    # ---- starting point: x minimises the cost plus a unit penalty pulling A x to the
    # bounds (equality: onto them); slacks and duals pushed into the interior (>= 1).
    # A warm start keeps x and the duals, pushed to >= _WARM_PUSH (measured: from the exact
    # solution 5 iterations then suffice; from a perturbed problem it is about as good as
    # a cold start, the usual interior-point experience).
    if warm_start is None:
        w0 = jnp.where(free, 0.0, 1.0)
        tgt = jnp.where(ml & mu, b, jnp.where(ml, ls, us))
        x = _fsolve(newton_factor(w0), -qs + _tmv(As, w0 * tgt))
        zl, zu, ye = fml, fmu, jnp.zeros((m,), dt)
    else:
        x = jnp.where(bad, 0.0, warm_start.x / D)
        y0 = jnp.where(bad, 0.0, warm_start.y * c / E)
        zl, zu, ye = jnp.maximum(-y0, 0.0), jnp.maximum(y0, 0.0), feq * y0
    Ax = _mv(As, x)
    th = 1.0 if warm_start is None else _WARM_PUSH
    sl = jnp.where(ml, jnp.maximum(Ax - ls, th), 1.0)
    su = jnp.where(mu, jnp.maximum(us - Ax, th), 1.0)
    zl, zu = fml * jnp.maximum(zl, th), fmu * jnp.maximum(zu, th)
    q_o = jnp.max(jnp.abs(q))

    def residuals(st):
        x, sl, zl, su, zu, ye = st
        Ax, Px = _mv(As, x), _mv(Ps, x)
        rd = Px + qs + _tmv(As, zu - zl + ye)                 # stationarity
        rl, ru, re = fml * (Ax - sl - ls), fmu * (Ax + su - us), feq * (Ax - b)
        gap = jnp.sum(sl * zl) + jnp.sum(su * zu)            # complementarity
        # merit = distance to OSQP's SOLVED test in original units (+ relative gap);
        # the best iterate is kept, since f32 round-off makes late iterates noisy.
        icd = 1.0 / (c * D)
        tol_p = eps_abs + eps_rel * jnp.max(jnp.abs(Ax) / E)
        tol_d = eps_abs + eps_rel * jnp.maximum(jnp.max(jnp.abs(Px) * icd), q_o)
        obj = jnp.abs(_dot(0.5 * Px + qs, x)) / c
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
                Adx = _mv(As, dx)
                dsl, dsu = fml * (Adx + rl), fmu * (-ru - Adx)
                dzl, dzu = -fml * (cl + zl * dsl) / sl, -fmu * (cu + zu * dsu) / su
                return dx, dsl, dzl, dsu, dzu, feq * _RHO_EQ * (Adx + re)
            g = fml * (cl + zl * rl) / sl - fmu * (cu - zu * ru) / su + feq * _RHO_EQ * re
            dx = _fsolve(L, -rd - _tmv(As, g))
            d = back(dx)                                     # one step of iterative
            r_lin = _mv(Ps, dx) + _tmv(As, d[4] - d[2] + d[5]) + rd   # refinement on the
            return back(dx - _fsolve(L, r_lin))          # unreduced stationarity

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
        Ax, Px, Aty = _mv(A, x), _mv(P, x), _tmv(A, y)
        pr = jnp.max(jnp.maximum(jnp.maximum(Ax - u, l - Ax), 0.0), initial=0.0)
        dr = jnp.max(jnp.abs(Px + q + Aty))
        eps_p = eps_abs + eps_rel * jnp.maximum(inf_n(Ax), inf_n(jnp.clip(Ax, l, u)))
        eps_d = eps_abs + eps_rel * jnp.maximum(jnp.maximum(inf_n(Px), inf_n(Aty)), inf_n(q))
        return x, y, pr, dr, jnp.maximum(pr / eps_p, dr / eps_d)

    sol = criteria(x, zu - zl + ye)
    if polish:
        # ---- polish: solve the equality QP on the active set guessed from the IPM.  No
        # eigh (a cuSolver call): the regularised KKT system [[P, A_a^T], [A_a, -I/rho]] is
        # reduced to the n x n matrix P + rho A_a^T A_a + reg I, factored once, and used to
        # refine the exact residuals of the equality QP (method of multipliers, from the
        # IPM's x and zero multipliers, so they converge to the least-squares ones).  A
        # moderate rho keeps P visible next to rho A_a^T A_a in float32; each step shrinks
        # the multiplier error by ~ p / (p + rho s^2) (p: curvature, s: row singular value).
        # A second pass adds the bounds the first one violates (weakly active, degenerate
        # rows the IPM had not settled).  A pass is kept if closer to SOLVED than the
        # incumbent, or more feasible and well within the tolerances.
        def polish_pass(act_l, act_u, sol):
            fa = (act_l | act_u | eq).astype(dt)
            bnd = jnp.where(act_u, us, jnp.where(act_l, ls, b)) * fa
            Lp = _factor(Ps + _POLISH_RHO * _gram(As, fa) + reg * jnp.eye(n, dtype=dt), piv_tol)
            xp, yp = x, jnp.zeros((m,), dt)
            for _ in range(_POLISH_STEPS):
                ry = fa * (_mv(As, xp) - bnd)
                dx = _fsolve(Lp, -(_mv(Ps, xp) + qs + _tmv(As, yp + _POLISH_RHO * ry)))
                xp, yp = xp + dx, yp + _POLISH_RHO * fa * (_mv(As, dx) + ry)
            yp = jnp.where(act_u & ~act_l, jnp.maximum(yp, 0.0),    # sign-projected: a wrong
                           jnp.where(act_l & ~act_u, jnp.minimum(yp, 0.0), yp))  # guess
            pol = criteria(xp, yp)                               # shows in the dual residual
            take = (((pol[-1] < sol[-1]) | ((pol[2] <= sol[2]) & (pol[-1] < 0.1)))
                    & jnp.all(jnp.isfinite(pol[0])))
            return tuple(jnp.where(take, p, s) for p, s in zip(pol, sol)), _mv(As, xp)

        act_l, act_u = ml & (zl > _ACT_RATIO * sl), mu & (zu > _ACT_RATIO * su)
        sol, Axp = polish_pass(act_l, act_u, sol)
        tol = 1e-6 * (1.0 + jnp.abs(Axp))
        sol, _ = polish_pass(act_l | (ml & (Axp < ls - tol)), act_u | (mu & (Axp > us + tol)), sol)
    x, y, prim_res, dual_res, crit = sol

    # ---- status.  Farkas certificate from the last iterate's (diverging) duals.
    ys = last[4] - last[2] + last[5]
    dn = ys / jnp.maximum(inf_n(ys), 1e-30)
    supp = jnp.sum(jnp.where(dn > 0, us * dn, 0.0) + jnp.where(dn < 0, ls * dn, 0.0))
    pinf = (inf_n(_tmv(As, dn)) <= _EPS_PINF) & (supp < -_EPS_PINF)
    status = jnp.where(bad, NONFINITE_INPUT, jnp.where(
        crit <= 1.0, SOLVED, jnp.where(pinf, PRIMAL_INFEASIBLE, MAX_ITER))).astype(jnp.int32)
    inf = jnp.asarray(jnp.inf, dt)
    return QPSolution(x=x, y=y, prim_res=jnp.where(bad, inf, prim_res),
                      dual_res=jnp.where(bad, inf, dual_res), status=status,
                      iterations=jnp.asarray(iters, jnp.int32))
