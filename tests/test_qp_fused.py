"""The library-call-free interior point (impl='fused', the GPU default: mjx_jump.qp.interior on mjx_jump.qp.ops'
fused ops): its helpers against NumPy, its solutions against impl='library' on the WBC family, qp.solve's impl
dispatch and QPOptions (the OSQP-referenced tests in test_qp.py run on CPU, where impl='auto' is the library
solver)."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump.qp.core import resolve_unroll
from mjx_jump import linalg, qp
from mjx_jump.qp import interior, ops

FAST_COMPILE = True  # short runs: compile time dominates (conftest._fast_compile)


def test_fused_matches_default_on_wbc_problems():
    from test_qp import _f32, make_wbc_problem
    rng = np.random.default_rng(11)
    probs = [make_wbc_problem(rng) for _ in range(32)]
    P, q, A, l, u = _f32(tuple(np.stack([p[k] for p in probs]) for k in range(5)))
    # the fused interior point called directly (its own precision context) and through the dispatcher
    with jax.default_matmul_precision("highest"):
        a = jax.jit(jax.vmap(lambda *p: interior.solve(*p, 20, None, 1e-4, 1e-4, True, ops.fused())))(P, q, A, l, u)
    b = jax.jit(jax.vmap(functools.partial(qp.solve, iters=20, impl="library")))(P, q, A, l, u)
    c = jax.jit(jax.vmap(functools.partial(qp.solve, iters=20, impl="fused")))(P, q, A, l, u)
    d = jax.jit(jax.vmap(functools.partial(qp.solve, iters=20)))(P, q, A, l, u)  # auto: CPU -> library
    np.testing.assert_array_equal(np.asarray(c.x), np.asarray(a.x))
    np.testing.assert_array_equal(np.asarray(d.x), np.asarray(b.x))
    with pytest.raises(ValueError, match="impl"):
        qp.solve(P[0], q[0], A[0], l[0], u[0], impl="cuda")
    with pytest.raises(ValueError, match="options"):
        qp.solve(P[0], q[0], A[0], l[0], u[0], options={"matvec": "reduce"})
    assert np.all(np.asarray(a.status) == qp.SOLVED) and np.all(np.asarray(b.status) == qp.SOLVED)
    obj = lambda x: np.einsum("bi,bij,bj->b", x, np.asarray(P), x) / 2 + np.einsum("bi,bi->b", np.asarray(q), x)
    xa, xb = np.asarray(a.x, np.float64), np.asarray(b.x, np.float64)
    assert np.max(np.abs(obj(xa) - obj(xb)) / np.maximum(1.0, np.abs(obj(xb)))) < 1e-5


@pytest.mark.parametrize("singular", [False, True])
def test_linear_algebra_helpers(singular):
    # the library-call-free helpers against NumPy: sweep inverse, Cholesky + substitutions,
    # matvecs; a dependent row/column is frozen (zero row/column in the inverse) by both
    rng = np.random.default_rng(3)
    M = rng.normal(size=(12, 12))
    H = M @ M.T + 0.1 * np.eye(12)
    if singular:
        H[4], H[:, 4] = H[3], H[3]
        H[4, 4] = H[3, 3]
    b = H @ rng.normal(size=12)                         # consistent right-hand side
    Hj, bj = jnp.asarray(H, jnp.float32), jnp.asarray(b, jnp.float32)
    tol = 1e-10
    Hi = np.asarray(jax.jit(ops.sweep_inverse, static_argnums=1)(Hj, tol), np.float64)
    L = jax.jit(linalg.cholesky, static_argnums=1)(Hj, tol)
    x_chol = np.asarray(jax.jit(ops.substitution_solve)(L, bj), np.float64)
    if singular:
        assert np.all(np.abs(Hi[4]) < 1e-12) and np.all(np.abs(Hi[:, 4]) < 1e-12)
        assert abs(x_chol[4]) < 1e-6
        ref = np.zeros(12)
        keep = np.arange(12) != 4
        ref[keep] = np.linalg.solve(H[np.ix_(keep, keep)], b[keep])
    else:
        ref = np.linalg.solve(H, b)
        np.testing.assert_allclose(Hi, np.linalg.inv(H), atol=1e-4 * np.abs(np.linalg.inv(H)).max())
    for x in (Hi @ b, x_chol):
        assert np.abs(x - ref).max() <= 1e-4 * (1 + np.abs(ref).max())
    A, y = rng.normal(size=(32, 12)), rng.normal(size=32)
    for o in (ops.fused("reduce"), ops.fused("unroll"), ops.LIBRARY):
        np.testing.assert_allclose(np.asarray(o.mv(jnp.asarray(A), jnp.asarray(H[0]))), A @ H[0], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(np.asarray(o.tmv(jnp.asarray(A), jnp.asarray(y))), A.T @ y, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(np.asarray(o.gram(jnp.asarray(A), jnp.asarray(y))), A.T @ (y[:, None] * A),
                                   rtol=1e-4, atol=1e-3)
    B = rng.normal(size=(12, 5))
    np.testing.assert_allclose(np.asarray(ops.mm(jnp.asarray(A), jnp.asarray(B))), A @ B, rtol=1e-4, atol=1e-4)
    for linsolve in ("cinv", "chol", "inv") if not singular else ():  # every factor / solve pair the fused ops
        o = ops.fused(linsolve=linsolve)                                 # offer
        x = np.asarray(o.fsolve(o.factor(Hj, tol), bj), np.float64)
        assert np.abs(x - ref).max() <= 1e-3 * (1 + np.abs(ref).max()), linsolve


def test_options_are_validated_and_reach_the_solver():
    from test_qp import _f32, make_wbc_problem
    for bad in ({"matvec": "dot"}, {"matmul": "gemm"}, {"linsolve": "lu"}, {"rho": 0.0}, {"alpha": 2.0}, {"sigma": float("nan")},
                {"unroll": 1}, {"ruiz_iters": -1}):
        with pytest.raises(ValueError, match=f"QPOptions.{next(iter(bad))}"):
            qp.QPOptions(**bad)
    hash(qp.QPOptions())  # static: usable as a jit static argument
    # unroll=None: unrolled on an accelerator, loops on a CPU; an explicit choice is kept
    assert resolve_unroll(qp.QPOptions()).unroll is (jax.default_backend() != "cpu")
    assert resolve_unroll(qp.QPOptions(unroll=True)).unroll is True
    rng = np.random.default_rng(12)
    args = _f32(make_wbc_problem(rng))
    solve = jax.jit(qp.solve, static_argnames=("iters", "impl", "options"))
    a = solve(*args, iters=20, impl="admm")
    b = solve(*args, iters=20, impl="admm", options=qp.QPOptions(rho=0.05, adapt_rho=False))
    assert not np.array_equal(np.asarray(a.x), np.asarray(b.x))  # the ADMM knobs are read
