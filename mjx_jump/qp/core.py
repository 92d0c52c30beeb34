"""What every QP method here shares: the solution type, status codes, options, input check, scaling, termination."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

SOLVED, MAX_ITER, PRIMAL_INFEASIBLE, NONFINITE_INPUT = 0, 1, 2, 3

BIG = 1e20  # |bound| >= BIG counts as infinite (OSQP convention)


@struct.dataclass
class QPSolution:
    x: jax.Array           # (n,) primal solution
    y: jax.Array           # (m,) dual, OSQP convention: y > 0 upper bound active, y < 0 lower
    prim_res: jax.Array    # () inf-norm of the bound violation of A x
    dual_res: jax.Array    # () inf-norm of P x + q + A^T y
    status: jax.Array      # () int32: SOLVED / MAX_ITER / PRIMAL_INFEASIBLE / NONFINITE_INPUT
    iterations: jax.Array  # () int32: iterations run (always the fixed count)
    rho: jax.Array | None = None  # () ADMM only: the penalty the next, warm-started solve should start from


MATVECS = ("reduce", "unroll")
MATMULS = ("reduce", "dot")
LINSOLVES = ("cinv", "chol", "inv")
POLISH_UPDATES = ("refactor", "rank1")


@dataclasses.dataclass(frozen=True)
class QPOptions:
    """The methods' tuning knobs (static: read at trace time; hashable, so it can be a jit static argument).

    Interior point, impl="fused" only (impl="library" uses XLA's dots and triangular solves):
      matvec: "reduce" (broadcast-multiply + jnp.sum) or "unroll" (sums of column terms, purely elementwise);
      linsolve: "cinv" (Cholesky, its triangular inverse, two matvecs per solve), "chol" (Cholesky + unrolled
        substitutions per solve) or "inv" (sweep-operator inverse of the Newton matrix: half the sequential steps,
        but its float32 error grows with cond(H) instead of sqrt(cond(H)); it fails some OSQP test problems).
    ADMM (impl="admm"):
      rho: penalty of inequality rows (scaled, preconditioned problem: cost curvature ~1); equality rows get
        rho_eq_factor * rho; adapt_rho: re-estimate rho once after iters // 2 iterations (unless a warm start
        carries rho); rho_carry_band: a rho carried in by a warm start, and the one handed on, clipped to
        [rho / band, rho * band] (0: no band, only ADMM's bounds; across solves OSQP's rule follows residuals near
        rounding level where no constrained row is active, and would hand a contact change a vanishing penalty);
        sigma: proximal weight on x; alpha: over-relaxation; precondition: solve in w = L^T x with
        P + delta I = L L^T (P becomes ~I); cost_scale: with precondition, keep OSQP's cost scaling (off: c = 1);
        warm_pick: use a warm start only when its residual beats the cold start's; unroll: iterations, and the
        set-up's factorisations (the preconditioner's Cholesky, the iteration matrix's inverse), unrolled in Python
        (True) or each a lax.fori_loop (False: the same steps; XLA:CPU builds the loops faster, and runs them faster
        for the few problems at a time of a robot or a test; at a few dozen envs per CPU the unrolled form runs
        faster); None: unrolled where the default backend is an accelerator (fused kernels, no launch per
        iteration), loops on a CPU; matmul: the
        set-up's and the polish's matrix products as broadcast-multiply + sum ("reduce": fuses with the code
        around it on GPUs) or XLA dots ("dot": several times cheaper on a CPU for one problem; other rounding);
        ruiz_iters: Ruiz passes when not preconditioned; polish_passes: after the
        iterations, this many primal-dual active-set passes (each guesses the active rows from x and y, solves
        the equality QP on them in polish_steps refinement steps of one factorisation; the result is kept where
        it is closer to OSQP's termination test than ADMM's iterate); 0: none; polish_swaps: then this many
        single-change active-set iterations from the passes' working set (each adds the most violated inactive
        row, or when none is violated drops the active row whose multiplier has the most wrong sign, and solves
        the equality QP again; kept under the same test): they repair a few wrong rows of the guess, which a
        whole-set pass can flip back and forth; polish_rho: the penalty of the polish's method of multipliers
        (each refinement step shrinks the multiplier error by ~ 1 / (1 + polish_rho s^2), s a singular value of
        the working rows in the preconditioned, row-scaled problem: small where P's curvature is weak);
        polish_update: "refactor" (each solve forms and factors its equality-QP matrix) or "rank1" (the matrix is
        inverted by sweeps once per pass, and each single change updates the inverse by Sherman-Morrison; each
        refinement step is three matvecs on the equality QP's residuals; candidates are compared by a scaled merit and only
        the best is unscaled and tested against ADMM's iterate; linsolve is not used); dual_iters: after ADMM
        (and any polish above), this many iterations of a dual active-set method (mjx_jump.qp.dual, Goldfarb and
        Idnani) from the cost's minimiser, each adding or dropping one row (P must be positive definite); its
        result replaces ADMM's where it converged, else where it is closer to OSQP's termination test; it
        also certifies infeasibility (status PRIMAL_INFEASIBLE); 0: off.
    ADMM as one Pallas kernel (impl="admm_kernel", mjx_jump.qp.kernel; the options above, as far as it supports
      them): kernel_block: problems per kernel program (a power of two; 1: the smallest register footprint, and the
      only block that runs matmul="dot", as 2-D Triton dots); kernel_warps: warps per program (Triton's num_warps).
    """
    matvec: str = "reduce"
    linsolve: str = "cinv"
    rho: float = 1.0
    adapt_rho: bool = True
    sigma: float = 1e-6
    alpha: float = 1.6
    rho_eq_factor: float = 1e3
    precondition: bool = True
    cost_scale: bool = False
    warm_pick: bool = True
    unroll: bool | None = None
    matmul: str = "reduce"
    ruiz_iters: int = 10
    polish_passes: int = 0
    polish_steps: int = 3
    polish_swaps: int = 0
    polish_rho: float = 1e2
    polish_update: str = "refactor"
    rho_carry_band: float = 0.0
    dual_iters: int = 0
    kernel_block: int = 1
    kernel_warps: int = 4

    def __post_init__(self):
        for name, allowed in (("matvec", MATVECS), ("matmul", MATMULS), ("linsolve", LINSOLVES),
                              ("polish_update", POLISH_UPDATES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"QPOptions.{name} = {getattr(self, name)!r}: allowed values are {allowed}")
        for name in ("rho", "sigma", "rho_eq_factor", "polish_rho"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 < v < float("inf")):
                raise ValueError(f"QPOptions.{name} = {v!r}: must be a positive finite number")
        b = self.rho_carry_band
        if not (isinstance(b, (int, float)) and not isinstance(b, bool) and (b == 0.0 or 1.0 <= b < float("inf"))):
            raise ValueError(f"QPOptions.rho_carry_band = {b!r}: must be 0 (no band) or a finite factor >= 1")
        if not (isinstance(self.alpha, (int, float)) and 0.0 < self.alpha < 2.0):
            raise ValueError(f"QPOptions.alpha = {self.alpha!r}: must lie in (0, 2) (ADMM over-relaxation)")
        for name in ("adapt_rho", "precondition", "cost_scale", "warm_pick", "unroll"):
            v = getattr(self, name)
            if not (isinstance(v, bool) or (name == "unroll" and v is None)):
                raise ValueError(f"QPOptions.{name} = {v!r}: must be a bool" + (" or None" * (name == "unroll")))
        for name in ("kernel_block", "kernel_warps"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 256 and v & (v - 1) == 0):
                raise ValueError(f"QPOptions.{name} = {v!r}: must be a power of two in [1, 256]")
        for name in ("ruiz_iters", "polish_passes", "polish_steps", "polish_swaps", "dual_iters"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise ValueError(f"QPOptions.{name} = {v!r}: must be an int >= 0")


def resolve_unroll(options: QPOptions) -> QPOptions:
    """options with unroll=None replaced by the default backend's form (read at trace time)."""
    if options.unroll is not None:
        return options
    return dataclasses.replace(options, unroll=jax.default_backend() != "cpu")


def standardize(P, q, A, l, u, all_=jnp.all, any_=jnp.any):
    """The input check and row classes every solver here starts with (OSQP conventions): float32 or wider, P
    symmetrised, |bound| >= 1e20 -> inf; NaN anywhere or inf outside l/u -> bad (then P = I, q = A = 0, bounds
    free: a problem with the safe zero solution). all_ / any_: the boolean reductions (a Pallas kernel's own forms).
    Returns (P, q, A, l, u, bad, finite l, finite u, equality rows)."""
    n = q.shape[0]
    dt = jnp.result_type(P, q, A, l, u, jnp.float32)
    P, q, A, l, u = (jnp.asarray(v, dt) for v in (P, q, A, l, u))
    # ---- input check: NaN anywhere, or inf outside l/u -> NONFINITE_INPUT, safe zeros.
    bad = ~(all_(jnp.isfinite(P)) & all_(jnp.isfinite(q)) & all_(jnp.isfinite(A))
            & ~any_(jnp.isnan(l)) & ~any_(jnp.isnan(u)))
    P = jnp.where(bad, jnp.eye(n, dtype=dt), 0.5 * (P + P.T))
    q, A = jnp.where(bad, 0.0, q), jnp.where(bad, 0.0, A)
    l = jnp.where(bad | (l <= -BIG), -jnp.inf, l)
    u = jnp.where(bad | (u >= BIG), jnp.inf, u)
    fl, fu = jnp.isfinite(l), jnp.isfinite(u)
    eq = fl & fu & (u - l <= 1e-7 * (1.0 + jnp.abs(l) + jnp.abs(u)))
    return P, q, A, l, u, bad, fl, fu, eq


def ruiz(P, A, iters: int = 10, unroll: bool = False):
    """Ruiz equilibration of the KKT matrix [[P, A^T], [A, 0]] -> diagonal scalings (D, E), as a lax.fori_loop or
    unrolled in Python."""
    fix = lambda v: jnp.where(v < 1e-4, 1.0, jnp.minimum(v, 1e4))

    def body(_, de):
        D, E = de
        Ps, As = D[:, None] * P * D[None, :], E[:, None] * A * D[None, :]
        cn = jnp.maximum(jnp.max(jnp.abs(Ps), 0), jnp.max(jnp.abs(As), 0))
        return D / jnp.sqrt(fix(cn)), E / jnp.sqrt(fix(jnp.max(jnp.abs(As), 1)))
    de = (jnp.ones((P.shape[0],), P.dtype), jnp.ones((A.shape[0],), P.dtype))
    if not unroll:
        return jax.lax.fori_loop(0, iters, body, de)
    for i in range(iters):
        de = body(i, de)
    return de


def cost_scale(Ps, D, q):
    """OSQP's cost scaling c of the (Ruiz-scaled) cost: 1 / max(mean column inf-norm of P, |D q|_inf), clipped."""
    return 1.0 / jnp.clip(jnp.maximum(jnp.mean(jnp.max(jnp.abs(Ps), 0)), jnp.max(jnp.abs(D * q))), 1e-4, 1e4)


def inf_norm(v):
    return jnp.max(jnp.abs(v), initial=0.0)


def osqp_residuals(P, q, A, l, u, x, y, mv, tmv, eps_abs, eps_rel):
    """OSQP's primal / dual residuals of (x, y) in the original units and its tolerances for them:
    (prim_res, dual_res, eps_prim, eps_dual).  mv(M, v) = M v, tmv(M, v) = M^T v."""
    Ax, Px, Aty = mv(A, x), mv(P, x), tmv(A, y)
    pr = jnp.max(jnp.maximum(jnp.maximum(Ax - u, l - Ax), 0.0), initial=0.0)
    dr = jnp.max(jnp.abs(Px + q + Aty))
    eps_p = eps_abs + eps_rel * jnp.maximum(inf_norm(Ax), inf_norm(jnp.clip(Ax, l, u)))
    eps_d = eps_abs + eps_rel * jnp.maximum(jnp.maximum(inf_norm(Px), inf_norm(Aty)), inf_norm(q))
    return pr, dr, eps_p, eps_d


def infeasibility_certificate(dy, As, ls, us, tmv, eps_pinf):
    """Whether the dual direction dy (scaled problem) certifies primal infeasibility (Farkas, OSQP's test):
    A^T dy ~ 0 and u^T max(dy, 0) + l^T min(dy, 0) < 0.  ls / us: the scaled bounds with their infinite entries
    zeroed (dy must not point at an infinite bound)."""
    dn = dy / jnp.maximum(inf_norm(dy), 1e-30)
    supp = jnp.sum(jnp.where(dn > 0, us * dn, 0.0) + jnp.where(dn < 0, ls * dn, 0.0))
    return (inf_norm(dy) > 0) & (inf_norm(tmv(As, dn)) <= eps_pinf) & (supp < -eps_pinf)


def active_set_qp(ops, Ps, qs, As, x, fa, bnd, reg, piv_tol, y=None, rho: float = 1e2, steps: int = 3):
    """min 1/2 x^T P x + q^T x s.t. A_a x = bnd_a on the rows fa = 1 (a polish step's equality QP; scaled units),
    from x (and multipliers y, default 0), without eigh (a cuSolver call): the regularised KKT system
    [[P, A_a^T], [A_a, -I/rho]] is reduced to the n x n matrix P + rho A_a^T A_a + reg I, factored once, and used
    to refine the exact residuals of the equality QP (method of multipliers, so the multipliers converge to the
    least-squares ones).  A moderate rho keeps P visible next to rho A_a^T A_a in float32; each step shrinks the
    multiplier error by ~ p / (p + rho s^2) (p: curvature, s: row singular value).  Returns (x, y)."""
    n, m, dt = x.shape[0], As.shape[0], x.dtype
    Lp = ops.factor(Ps + rho * ops.gram(As, fa) + reg * jnp.eye(n, dtype=dt), piv_tol)
    xp, yp = x, (jnp.zeros((m,), dt) if y is None else fa * y)
    for _ in range(steps):
        ry = fa * (ops.mv(As, xp) - bnd)
        dx = ops.fsolve(Lp, -(ops.mv(Ps, xp) + qs + ops.tmv(As, yp + rho * ry)))
        xp, yp = xp + dx, yp + rho * fa * (ops.mv(As, dx) + ry)
    return xp, yp


def status_code(bad, solved, primal_infeasible):
    return jnp.where(bad, NONFINITE_INPUT, jnp.where(
        solved, SOLVED, jnp.where(primal_infeasible, PRIMAL_INFEASIBLE, MAX_ITER))).astype(jnp.int32)


def solution(x, y, prim_res, dual_res, status, bad, iters, rho=None):
    """The QPSolution, residuals inf for non-finite input."""
    inf = jnp.asarray(jnp.inf, x.dtype)
    return QPSolution(x=x, y=y, prim_res=jnp.where(bad, inf, prim_res), dual_res=jnp.where(bad, inf, dual_res),
                      status=status, iterations=jnp.asarray(iters, jnp.int32), rho=rho)
