"""impl="admm_kernel" (mjx_jump.qp.kernel): the ADMM QP and its active-set polish as one Pallas kernel, run here in
Pallas's interpreter (CPU), against the XLA solver (impl="admm") on the 66 hard in-loop WBC QPs of
tests/data/qp_inloop_hard.npz (warm starts as the loop gave them), and lowered for CUDA (Triton) without a GPU."""
import dataclasses
import inspect
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import qp, wbc
from mjx_jump.config import ConfigError, stack_preset
from mjx_jump.qp import kernel

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "qp_inloop_hard.npz")
KEYS = ("P", "q", "A", "l", "u", "warm_x", "warm_y", "warm_rho")


@pytest.fixture(scope="module")
def hard():
    return dict(np.load(DATA))


def _warm(wx, wy, wr, warm):
    if warm == "cold":
        return None
    z = jnp.zeros((), wx.dtype)
    return qp.QPSolution(x=wx, y=wy, prim_res=z, dual_res=z, status=jnp.zeros((), jnp.int32),
                         iterations=jnp.zeros((), jnp.int32), rho=wr if warm == "rho" else None)


def _solve_all(rec, impl, polish, warm, iters=20):
    o = wbc.QP_POLISH[polish]

    def one(P, q, A, l, u, wx, wy, wr):
        return qp.solve(P, q, A, l, u, iters=iters, impl=impl, warm_start=_warm(wx, wy, wr, warm), options=o)
    return jax.jit(jax.vmap(one))(*(jnp.asarray(rec[k]) for k in KEYS))


@pytest.mark.parametrize("polish,warm", [("none", "cold"), ("none", "rho"), ("active_set", "rho")])
def test_kernel_equals_xla_admm_on_hard_in_loop_qps(hard, polish, warm):
    """The same solver, the kernel's forms: the same status on every QP; x to float32 round-off, which these QPs
    (touch-down and lift-off, chosen for being ADMM's hardest) amplify through the iterations and the polish's
    working-set choices: 9 in 10 within 1e-3 relative, all within 1e-2; the carried rho agrees; with the polish the
    kernel meets the in-loop bar (tests/test_qp_polish.py) against float64 OSQP."""
    a, b = _solve_all(hard, "admm", polish, warm), _solve_all(hard, "admm_kernel", polish, warm)
    xa, xb = np.asarray(a.x, np.float64), np.asarray(b.x, np.float64)
    rel = np.abs(xa - xb).max(1) / (1.0 + np.abs(xa).max(1))
    rrho = np.abs(np.asarray(a.rho) - np.asarray(b.rho)) / np.asarray(a.rho)
    print(f"\n[admm_kernel {polish} {warm}] |x_kernel - x_xla| / (1 + |x|): median {np.median(rel):.2g}, "
          f"p90 {np.quantile(rel, 0.9):.2g}, max {rel.max():.2g}; rho rel max {rrho.max():.2g}; status "
          f"{np.bincount(np.asarray(b.status), minlength=4)}")
    np.testing.assert_array_equal(np.asarray(b.status), np.asarray(a.status))
    assert np.all(np.isfinite(xb)) and b.x.shape == a.x.shape and b.y.shape == a.y.shape
    assert np.quantile(rel, 0.9) <= 1e-3 and rel.max() <= 1e-2
    assert np.median(rrho) <= 1e-3
    if polish == "active_set":
        err = np.abs(xb - hard["x_ref"]).max(1)
        assert err.max() <= 1.0 and np.all(np.asarray(b.status) == qp.SOLVED)


@pytest.fixture(scope="module")
def small(hard):
    """8 of the hard QPs (touch-down and lift-off among them) and their warm starts, float32."""
    sel = np.linspace(0, len(hard["q"]) - 1, 8).astype(int)
    return [jnp.asarray(hard[k][sel]) for k in KEYS]


def test_one_launch_per_vmapped_batch_nested_vmap_and_scan(small):
    """A vmapped solve is one pallas_call over the batch (custom_vmap), also under a nested vmap and inside a
    scan that carries the warm start (x, y, rho) from solve to solve; one problem without vmap is a batch of one.
    Each gives what the XLA solver gives, to round-off."""
    o = wbc.QP_POLISH["none"]
    solve = lambda impl: lambda P, q, A, l, u, w: qp.solve(P, q, A, l, u, iters=20, impl=impl, warm_start=w,
                                                           options=o)
    P, q, A, l, u, wx, wy, wr = small
    z = jnp.zeros(len(wr))
    w = qp.QPSolution(x=wx, y=wy, prim_res=z, dual_res=z, status=z.astype(jnp.int32), iterations=z.astype(jnp.int32),
                      rho=wr)
    jaxpr = str(jax.make_jaxpr(jax.vmap(solve("admm_kernel")))(P, q, A, l, u, w))
    assert jaxpr.count("pallas_call") == 1
    ref = jax.jit(jax.vmap(solve("admm")))(P, q, A, l, u, w)
    nested = jax.jit(jax.vmap(jax.vmap(solve("admm_kernel"))))(
        *jax.tree.map(lambda a: a.reshape((2, 4) + a.shape[1:]), (P, q, A, l, u, w)))
    np.testing.assert_allclose(np.asarray(nested.x).reshape(8, 12), np.asarray(ref.x), rtol=0, atol=0.05)
    one = jax.jit(solve("admm_kernel"))(*jax.tree.map(lambda a: a[3], (P, q, A, l, u, w)))
    np.testing.assert_allclose(np.asarray(one.x), np.asarray(ref.x[3]), rtol=0, atol=0.05)
    assert int(one.status) == int(ref.status[3])

    def run(impl):
        def steps(P, q, A, l, u, w):
            def body(w, s):  # the same QP twice, its bounds shifted: the second solve warm from the first
                sol = solve(impl)(P, q, A, l + s, u + s, w)
                return sol.replace(prim_res=w.prim_res, dual_res=w.dual_res, iterations=w.iterations), sol.x
            return jax.lax.scan(body, w, jnp.array([0.0, 0.5]))[1]
        return jax.jit(jax.vmap(steps))(P, q, A, l, u, w)
    np.testing.assert_allclose(np.asarray(run("admm_kernel")), np.asarray(run("admm")), rtol=0, atol=0.05)


def test_nonfinite_input_and_padding(small):
    """A NaN problem in the batch gives NONFINITE_INPUT and x = y = 0 (the others unaffected); a batch that is not a
    multiple of the block gives the same solutions; so does one problem per program with XLA dots."""
    P, q, A, l, u = (np.array(v) for v in small[:5])
    q[2, 0] = np.nan
    o = wbc.QP_POLISH["none"]
    f = lambda o: jax.jit(jax.vmap(lambda *a: qp.solve(*a, iters=20, impl="admm_kernel", options=o)))
    o = dataclasses.replace(o, kernel_block=4)
    s = f(o)(P[:7], q[:7], A[:7], l[:7], u[:7])              # 7 problems, blocks of 4
    assert int(s.status[2]) == qp.NONFINITE_INPUT
    assert np.all(np.asarray(s.x[2]) == 0) and np.all(np.asarray(s.y[2]) == 0)
    r = jax.jit(jax.vmap(lambda *a: qp.solve(*a, iters=20, impl="admm", options=o)))(P[:7], q[:7], A[:7], l[:7],
                                                                                      u[:7])
    np.testing.assert_array_equal(np.asarray(s.status), np.asarray(r.status))
    np.testing.assert_allclose(np.asarray(s.x), np.asarray(r.x), rtol=0, atol=0.05)
    # With XLA dots a block of one solves each problem without a batch axis, as the XLA solver does one problem
    # at a time. On these QPs float32 round-off grows through the iterations: the XLA solver itself, vmapped
    # and one problem at a time, differs by about as much as this tolerance (experiments/RESULTS.md).
    o1 = dataclasses.replace(o, kernel_block=1, matmul="dot")
    s1 = f(o1)(P[:7], q[:7], A[:7], l[:7], u[:7])
    one = jax.jit(lambda *a: qp.solve(*a, iters=20, impl="admm", options=o1))
    r1 = np.stack([np.asarray(one(P[i], q[i], A[i], l[i], u[i]).x) for i in range(7)])
    np.testing.assert_allclose(np.asarray(s1.x), r1, rtol=0, atol=0.5)


def test_options_and_config():
    """The impl is selectable in the WBC's config; the options the kernel cannot run are refused, as is a block
    size that is not a power of two."""
    assert stack_preset("default", **{"wbc.qp_impl": "admm_kernel"}).wbc.qp_impl == "admm_kernel"
    with pytest.raises(ConfigError, match="qp_impl"):
        stack_preset("default", **{"wbc.qp_impl": "kernel"})
    for bad in (dict(kernel_block=6), dict(kernel_warps=3), dict(kernel_block=0)):
        with pytest.raises(ValueError, match="power of two"):
            qp.QPOptions(**bad)
    P, q, A, l, u = np.eye(2), np.ones(2), np.eye(2), -np.ones(2), np.ones(2)
    for bad in (wbc.QP_POLISH["active_set_fast"], qp.QPOptions(matmul="dot", kernel_block=2), qp.QPOptions(matvec="unroll")):
        with pytest.raises(ValueError):
            qp.solve(P, q, A, l, u, impl="admm_kernel", options=bad)


@pytest.mark.parametrize("polish,block,matmul", [("none", 4, "reduce"), ("active_set", 4, "reduce"),
                                                ("active_set", 1, "dot")])
def test_kernel_lowers_for_cuda_triton(polish, block, matmul):
    """The kernel (not the interpreter) lowers for CUDA on this CPU: every operation passes the Pallas Triton
    lowering (Triton IR; compiling it to PTX and running it need a GPU), and the solve is one Triton custom call;
    with one problem per program also with XLA dots (2-D Triton dots, no broadcast products)."""
    try:
        from jax.experimental.pallas import triton  # noqa: F401
    except ImportError as e:
        pytest.skip(f"no Pallas Triton backend: {e}")
    N, n, m = 16, 12, 32
    o = dataclasses.replace(wbc.QP_POLISH[polish], unroll=True, kernel_block=block, matmul=matmul)
    args = (jnp.ones((N, n, n)), jnp.ones((N, n)), jnp.ones((N, m, n)), jnp.ones((N, m)), jnp.ones((N, m)),
            jnp.ones((N, n)), jnp.ones((N, m)), jnp.ones((N,)))
    f = jax.jit(lambda *a: kernel.solve_batch(*a, iters=20, options=o, interpret=False)[0])
    traced = f.trace(*args)
    # the API check alone: an error raised while lowering the kernel must fail the test, not skip it
    if "lowering_platforms" not in inspect.signature(traced.lower).parameters:
        pytest.skip("this JAX's Traced.lower takes no lowering_platforms (cross-platform lowering)")
    lowered = traced.lower(lowering_platforms=("cuda",))
    txt = lowered.as_text()
    assert txt.count("__gpu$xla.gpu.triton") == 1
