"""Batched, fixed-iteration convex QP solvers in pure JAX (OSQP standard form) and the `solve` entry point."""

from __future__ import annotations

import jax

from mjx_jump.qp import admm, interior, kernel, ops
from mjx_jump.qp.core import (MAX_ITER, NONFINITE_INPUT, PRIMAL_INFEASIBLE, SOLVED, QPOptions, QPSolution,
                              standardize)

__all__ = ["solve", "IMPLS", "QPOptions", "QPSolution", "standardize", "SOLVED", "MAX_ITER", "PRIMAL_INFEASIBLE",
           "NONFINITE_INPUT"]

IMPLS = ("auto", "library", "fused", "admm", "admm_kernel")


def solve(P, q, A, l, u, *, iters: int = 20, warm_start: QPSolution | None = None, eps_abs: float = 1e-4,
          eps_rel: float = 1e-4, polish: bool = True, impl: str = "auto",
          options: QPOptions | None = None) -> QPSolution:
    """min 1/2 x^T P x + q^T x  s.t.  l <= A x <= u, for ONE problem (batch with jax.vmap).

    Rows with l == u are equalities; +-inf (or |bound| >= 1e20) bounds are absent.  NaN input gives status
    NONFINITE_INPUT and x = y = 0.  ``iters`` (static) is the fixed iteration count.  ``options`` (QPOptions,
    static) holds the methods' tuning knobs; None: the defaults.

    ``impl``:
    - "library": Mehrotra predictor-corrector interior point (mjx_jump.qp.interior) on XLA's dots,
      triangular_solve and eigh (in the polish), followed by an active-set polish (``polish=False`` skips it:
      the interior-point iterate alone).  ``warm_start`` seeds x and the duals, pushed back into the interior;
      interior-point methods gain little from it.
    - "fused": the same method on library-call-free ops (matvecs as multiply+sum, Cholesky + unrolled triangular
      inverse, eigh-free polish; mjx_jump.qp.ops), which XLA fuses better on GPUs.
    - "admm": OSQP's ADMM (mjx_jump.qp.admm) with one factorisation and ``iters`` cheap iterations: no polish (an
      approximation whose accuracy depends on iters; benefits from ``warm_start``; ``polish`` is ignored).
    - "admm_kernel": the same ADMM (and its polish) as ONE Pallas (Triton) kernel per vmapped batch
      (mjx_jump.qp.kernel), for GPUs, where the XLA solver's many small kernels are launch-bound; on a CPU it runs
      in Pallas's interpreter (correct, slow). Equal to "admm" to float32 round-off; options.kernel_block and
      options.kernel_warps tile it; a few options are not supported (ValueError, see the module).
    - "auto" (default): "library" on CPU and "fused" elsewhere, at lowering time (jax.lax.platform_dependent).

    Both interior-point impls are tested against float64 OSQP; on the WBC-like test problems every one is SOLVED
    with a small violation from iters=10 on, and fewer iterations violate equality rows: use iters >= 12.
    Matmuls run at "highest" precision (set here, for every impl).
    """
    if impl not in IMPLS:
        raise ValueError(f"qp.solve impl = {impl!r}: allowed values are {IMPLS}")
    if options is None:
        options = QPOptions()
    elif not isinstance(options, QPOptions):
        raise ValueError(f"qp.solve options = {options!r}: must be a QPOptions")

    def ipm(o):
        return lambda P, q, A, l, u: interior.solve(P, q, A, l, u, iters, warm_start, eps_abs, eps_rel, polish, o)

    library, fused = ipm(ops.LIBRARY), ipm(ops.fused(options.matvec, options.linsolve))
    with jax.default_matmul_precision("highest"):
        if impl == "admm":
            return admm.solve(P, q, A, l, u, iters=iters, warm_start=warm_start, eps_abs=eps_abs, eps_rel=eps_rel,
                              options=options)
        if impl == "admm_kernel":
            return kernel.solve(P, q, A, l, u, iters=iters, warm_start=warm_start, eps_abs=eps_abs, eps_rel=eps_rel,
                                options=options)
        if impl == "library":
            return library(P, q, A, l, u)
        if impl == "fused":
            return fused(P, q, A, l, u)
        return jax.lax.platform_dependent(P, q, A, l, u, cpu=library, default=fused)
