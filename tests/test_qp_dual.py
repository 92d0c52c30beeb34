"""The dual active-set finish (mjx_jump.qp.dual, QPOptions.dual_iters; the WBC's qp_polish="dual"): KKT conditions
against float64 OSQP on random strictly convex QPs, degenerate working sets (more active rows than unknowns, and
duplicated rows), infeasible QPs, the option's validation, and recorded versatile in-loop QPs where the primal
finish (qp_polish="active_set") breaks a bound. tests/data/qp_dual_hard.npz holds those QPs
(benchmarks/qp_inloop.py record --preset versatile --set env.stack.wbc.qp_polish=active_set): the WBC's warm
start for each, the float64 OSQP solution (eps 1e-9), the float32 data floor of each (float64 OSQP on one-ulp
perturbations of the data: how far float32 rounding of P, q, A, l, u alone moves the solution), and two QPs that
OSQP certifies infeasible (a push's end, torque rows against the friction pyramid)."""
import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import qp, wbc
from mjx_jump.config import WBCConfig
from mjx_jump.qp import kernel

from test_qp_admm import make_random_qp

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "qp_dual_hard.npz")
DUAL = qp.QPOptions(dual_iters=48)


def _f32(arrs):
    return [jnp.asarray(a, jnp.float32) for a in arrs]


def _osqp(P, q, A, l, u):
    import osqp
    import scipy.sparse as sp
    s = osqp.OSQP()
    s.setup(P=sp.csc_matrix(np.triu(P)), q=q, A=sp.csc_matrix(A), l=l, u=u, eps_abs=1e-10, eps_rel=1e-10,
            polishing=True, max_iter=400000, verbose=False)
    return s.solve().x


def _viol(A, l, u, x):
    Ax = np.einsum("...ij,...j->...i", A, x)
    with np.errstate(invalid="ignore"):
        return np.nan_to_num(np.maximum(np.maximum(Ax - u, l - Ax), 0.0)).max(-1)


def test_random_qps_meet_kkt_against_osqp():
    """48 random strictly convex QPs (equality, two-sided, one-sided and free rows; several rows active): the
    finish alone (ADMM of 1 iteration before it, a poor iterate) gives OSQP's float64 solution, feasibility,
    stationarity and OSQP's multiplier signs, with complementarity, all SOLVED."""
    rng = np.random.default_rng(3)
    probs = [make_random_qp(rng) for _ in range(48)]
    P, q, A, l, u = (np.stack(v) for v in zip(*probs))
    sol = jax.jit(jax.vmap(functools.partial(qp.solve, iters=1, impl="admm", options=DUAL)))(*_f32((P, q, A, l, u)))
    x, y = np.asarray(sol.x, np.float64), np.asarray(sol.y, np.float64)
    ref = np.stack([_osqp(*p) for p in probs])
    Ax = np.einsum("bij,bj->bi", A, x)
    stat = np.abs(np.einsum("bij,bj->bi", P, x) + q + np.einsum("bji,bj->bi", A, y)).max(1)
    print(f"\n[dual] random: worst |x - x_osqp| {np.abs(x - ref).max():.2g}, viol {_viol(A, l, u, x).max():.2g}, "
          f"stationarity {stat.max():.2g}")
    np.testing.assert_allclose(x, ref, atol=1e-3)
    assert _viol(A, l, u, x).max() <= 1e-4
    assert stat.max() <= 1e-3 * (1.0 + np.abs(q).max())
    with np.errstate(invalid="ignore"):
        assert np.all((y <= 1e-6) | (np.isfinite(u) & (np.abs(Ax - u) <= 1e-3)))   # y > 0 only on an active u
        assert np.all((y >= -1e-6) | (np.isfinite(l) & (np.abs(Ax - l) <= 1e-3)))
    assert np.all(np.asarray(sol.status) == qp.SOLVED)


def test_degenerate_vertex_with_more_active_rows_than_unknowns():
    """min |x - t|^2 over x in R^2 with six rows through the optimal vertex (0, 0): x1 <= 0, x2 <= 0, x1 + x2 <= 0,
    the first row twice, 2 x1 + x2 <= 0 and x1 - x2 <= 0 are all active there, so any working set of all of
    them is rank-deficient; the finish must add only independent ones and stop at (0, 0) with a finite answer."""
    t = np.array([1.0, 2.0])
    A = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [2.0, 1.0], [1.0, -1.0]])
    m = A.shape[0]
    args = _f32((2.0 * np.eye(2), -2.0 * t, A, np.full(m, -np.inf), np.zeros(m)))
    sol = qp.solve(*args, iters=1, impl="admm", options=qp.QPOptions(dual_iters=12))
    np.testing.assert_allclose(np.asarray(sol.x), [0.0, 0.0], atol=1e-5)
    y = np.asarray(sol.y)
    assert np.all(np.isfinite(y)) and np.all(y >= -1e-6)
    np.testing.assert_allclose(2.0 * (np.asarray(sol.x) - t) + A.T @ y, 0.0, atol=1e-4)
    assert int(sol.status) == qp.SOLVED


def test_infeasible_qp_is_finite_and_certified():
    """v1 >= 1, 0.3 v1 + 0.7 v2 <= 0.1 and v2 >= 0 for v = Q x (x in R^3, Q a rotation): no feasible point. The
    finish adds two rows, then finds the third spanned by them (up to float32 round-off: the rotated rows are
    inexact, and a third direction is free) with no multiplier left to give way, and says PRIMAL_INFEASIBLE with
    a finite x of the data's size (taking the round-off remainder for an independent row would step by about
    violation / remainder^2)."""
    Q = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    A = np.array([[1.0, 0.0, 0.0], [0.3, 0.7, 0.0], [0.0, 1.0, 0.0]]) @ Q
    l = np.array([1.0, -np.inf, 0.0])
    u = np.array([np.inf, 0.1, np.inf])
    sol = qp.solve(*_f32((np.eye(3), np.zeros(3), A, l, u)), iters=1, impl="admm", options=qp.QPOptions(dual_iters=8))
    assert np.all(np.isfinite(np.asarray(sol.x))) and np.all(np.isfinite(np.asarray(sol.y)))
    assert np.abs(np.asarray(sol.x)).max() < 10.0
    assert int(sol.status) == qp.PRIMAL_INFEASIBLE
    bad = qp.solve(*_f32((np.eye(3), np.full(3, np.nan), A, l, u)), iters=1, impl="admm",
                   options=qp.QPOptions(dual_iters=8))
    assert int(bad.status) == qp.NONFINITE_INPUT and np.all(np.asarray(bad.x) == 0.0)


def test_dual_iters_is_validated():
    for v in (-1, 1.5, True):
        with pytest.raises(ValueError, match="dual_iters"):
            qp.QPOptions(dual_iters=v)
    kernel.check_options(DUAL)      # the one-kernel form runs it too
    assert WBCConfig(qp_polish="dual").validate().qp_polish == "dual"
    assert wbc.QP_POLISH["dual"].dual_iters == wbc.DUAL_ITERS > 0
    assert WBCConfig().qp_polish == "none"


@pytest.fixture(scope="module")
def hard():
    return dict(np.load(DATA))


def test_recorded_qps_where_the_primal_finish_breaks_a_bound(hard, solve_recorded):
    """Versatile in-loop QPs (stance, lift-off, touch-down) on which qp_polish="active_set" violates a bound by
    more than 0.01: the WBC's "dual" finish, from the loop's warm start as the WBC runs it, violates none by more
    than 0.01 N (Nm), stays within max(1 N, 3 x the float32 data floor) of float64 OSQP, all SOLVED; on the
    infeasible ones it is finite and certifies infeasibility."""
    cfg = WBCConfig(qp_polish="dual")
    sol = solve_recorded(hard, wbc.QP_POLISH[cfg.qp_polish], cfg.qp_impl, cfg.qp_iterations)
    x, st = np.asarray(sol.x, np.float64), np.asarray(sol.status)
    feas = hard["feasible"]
    v = _viol(hard["A"].astype(np.float64), hard["l"], hard["u"], x)
    err = np.abs(x - hard["x_ref"]).max(1)
    print(f"\n[dual] {feas.sum()} recorded QPs where active_set broke a bound by up to "
          f"{hard['viol_active_set'][feas].max():.3g}: worst viol {v[feas].max():.2g}, worst err "
          f"{err[feas].max():.3g} N (floor {hard['floor'][feas].max():.3g}); infeasible: status {st[~feas]}, "
          f"max |x| {np.abs(x[~feas]).max():.3g}")
    assert np.all(np.isfinite(x))
    assert v[feas].max() <= 0.01
    assert np.all(err[feas] <= np.maximum(1.0, 3.0 * hard["floor"][feas]))
    assert np.all(st[feas] == qp.SOLVED)
    assert np.all(st[~feas] == qp.PRIMAL_INFEASIBLE)


def test_dual_finish_in_the_one_kernel_form(hard, solve_recorded):
    """impl="admm_kernel" with the dual finish runs the same dual.finish inside the kernel (here Pallas's
    interpreter) and matches the XLA solver to float32 round-off on a few recorded QPs (one infeasible), same
    status; and it lowers for CUDA to exactly one Triton kernel."""
    import dataclasses
    import inspect
    sel = np.concatenate([np.flatnonzero(hard["feasible"])[:2], np.flatnonzero(~hard["feasible"])[:1]])
    o = wbc.QP_POLISH["dual"]

    def run(impl):
        return solve_recorded(hard, o, impl, WBCConfig().qp_iterations, sel)
    a, b = run("admm"), run("admm_kernel")
    xa, xb = np.asarray(a.x, np.float64), np.asarray(b.x, np.float64)
    rel = np.abs(xa - xb).max(1) / (1.0 + np.abs(xa).max(1))
    print(f"\n[dual kernel] |x_kernel - x_xla| / (1 + |x|): {rel}; status {np.asarray(b.status)}")
    np.testing.assert_array_equal(np.asarray(b.status), np.asarray(a.status))
    assert np.all(np.isfinite(xb)) and rel.max() <= 1e-4
    try:
        from jax.experimental.pallas import triton  # noqa: F401
    except ImportError as e:
        pytest.skip(f"no Pallas Triton backend: {e}")
    N, n, m = 8, 12, 32
    ok = dataclasses.replace(o, unroll=True, kernel_block=4)
    ones = (jnp.ones((N, n, n)), jnp.ones((N, n)), jnp.ones((N, m, n)), jnp.ones((N, m)), jnp.ones((N, m)),
            jnp.ones((N, n)), jnp.ones((N, m)), jnp.ones((N,)))
    traced = jax.jit(lambda *z: kernel.solve_batch(*z, iters=20, options=ok, interpret=False)[0]).trace(*ones)
    if "lowering_platforms" not in inspect.signature(traced.lower).parameters:
        pytest.skip("this JAX's Traced.lower takes no lowering_platforms (cross-platform lowering)")
    assert traced.lower(lowering_platforms=("cuda",)).as_text().count("__gpu$xla.gpu.triton") == 1
