"""random_qps.py N: qp.solve(impl="admm", 20 iterations, cold) with the WBC's "dual" options and without, on N random
feasible QPs of each family of tests/test_qp*.py (make_random_qp: n 8, m 14, 3 equalities; make_wbc_problem:
the 12-force WBC QP; make_eq_problem: n 18, m 30, 6 equalities) against float64 OSQP (eps 1e-10): worst
violation, worst |x - x_ref|, worst relative objective gap, status counts."""
import sys, functools, numpy as np, jax, jax.numpy as jnp, osqp, scipy.sparse as sp
sys.path[:0] = ['tests', 'benchmarks']
from qp_bench import _quiet_fd1
from test_qp_admm import make_random_qp
from test_qp import make_wbc_problem, make_eq_problem
from mjx_jump import qp, wbc


def ref(P, q, A, l, u):
    s = osqp.OSQP()
    s.setup(P=sp.csc_matrix(np.triu(P)), q=q, A=sp.csc_matrix(A), l=l, u=u, eps_abs=1e-10, eps_rel=1e-10,
            polishing=True, max_iter=400000, verbose=False)
    with _quiet_fd1():
        return s.solve(raise_error=False).x


N = int(sys.argv[1])
for name, mk in (("make_random_qp", make_random_qp), ("make_wbc_problem", make_wbc_problem), ("make_eq_problem", make_eq_problem)):
    rng = np.random.default_rng(1)
    probs = [mk(rng) for _ in range(N)]
    P, q, A, l, u = (np.stack(v) for v in zip(*probs))
    xr = np.stack([ref(*p) for p in probs])
    obj = lambda x: 0.5 * np.einsum('bi,bij,bj->b', x, P, x) + np.einsum('bi,bi->b', q, x)
    for pol in ("none", "dual"):
        sol = jax.jit(jax.vmap(functools.partial(qp.solve, iters=20, impl="admm", options=wbc.QP_POLISH[pol])))(
            *(jnp.asarray(a, jnp.float32) for a in (P, q, A, l, u)))
        x = np.asarray(sol.x, np.float64)
        Ax = np.einsum('bij,bj->bi', A, x)
        v = np.maximum(np.maximum(Ax - u, l - Ax), 0).max(1)
        gap = np.abs(obj(x) - obj(xr)) / (1 + np.abs(obj(xr)))
        print(f"{name:>18} {pol:>5}: viol max {v.max():.2g}, |x - x_ref| max {np.abs(x - xr).max():.3g}, gap max "
              f"{gap.max():.2g}, status {np.bincount(np.asarray(sol.status), minlength=4).tolist()}, finite {np.isfinite(x).all()}")
