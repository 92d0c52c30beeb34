"""The WBC's QP options (config.WBCConfig.qp_polish -> wbc.QP_POLISH) on hard in-loop QPs: tests/data/qp_inloop_hard.npz
holds 66 QPs the WBC met in the loop (benchmarks/qp_inloop.py record --size tiny: every lift-off, touch-down and
partial-contact QP, the stance QPs ADMM did worst on, two flight QPs), the warm start the loop gave each (x, y,
rho) and the float64 OSQP solution (eps 1e-9)."""
import dataclasses
import functools
import os

import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import qp, wbc
from mjx_jump.config import QP_POLISH, ConfigError, WBCConfig, stack_preset

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "qp_inloop_hard.npz")
TOUCHDOWN_PARTIAL = 4  # benchmarks/qp_inloop.PHASES index
PYRAMID = np.array([5 * k + i for k in range(4) for i in range(4)])


@pytest.fixture(scope="module")
def hard():
    return dict(np.load(DATA))


def _solve(solve_recorded, rec, name):
    """Each recorded QP solved as the WBC solves it in the loop (its impl, iterations and options), from the
    recorded warm start: (x float64, status, worst bound violation per QP (float64), pyramid violation)."""
    cfg = WBCConfig(qp_polish=name)
    sol = solve_recorded(rec, wbc.QP_POLISH[cfg.qp_polish], cfg.qp_impl, cfg.qp_iterations)
    x = np.asarray(sol.x, np.float64)
    Ax = np.einsum("bij,bj->bi", rec["A"].astype(np.float64), x)
    with np.errstate(invalid="ignore"):
        viol = np.nan_to_num(np.maximum(np.maximum(Ax - rec["u"], rec["l"] - Ax), 0.0))
    return x, np.asarray(sol.status), viol.max(1), viol[:, PYRAMID].max(1)


@pytest.mark.parametrize("name", ["active_set", "active_set_fast", "dual"])
def test_active_set_polish_meets_the_in_loop_bar(hard, name, solve_recorded):
    """The WBC's ADMM with qp_polish="active_set" (or its rank-one-update form "active_set_fast", or the dual
    active-set finish "dual"): worst force
    error <= 1 N against float64 OSQP, worst bound violation <= 0.01 N (Nm), nothing non-finite, and OSQP's
    termination test met on every QP."""
    assert WBCConfig().qp_impl == "admm"
    x, status, viol, _ = _solve(solve_recorded, hard, name)
    err = np.abs(x - hard["x_ref"]).max(1)
    print(f"\n[{name} polish] {len(err)} hard in-loop QPs: worst |x - x_osqp| {err.max():.3g} N, worst "
          f"violation {viol.max():.2g}, status {np.bincount(status, minlength=4)}")
    assert np.all(np.isfinite(x))
    assert err.max() <= 1.0
    assert viol.max() <= 0.01
    assert np.all(status == qp.SOLVED)


def test_plain_admm_misses_the_bar_on_these_qps(hard, solve_recorded):
    """The same QPs without the polish (what the polish repairs): touch-down with some feet down breaks the
    friction pyramid by more than 1 N and misses the solution by more than 5 N."""
    x, status, viol, pyr = _solve(solve_recorded, hard, "none")
    sel = hard["phase"] == TOUCHDOWN_PARTIAL
    err = np.abs(x - hard["x_ref"]).max(1)
    assert err[sel].max() > 5.0 and pyr[sel].max() > 1.0
    assert np.mean(status[sel] == qp.MAX_ITER) > 0.5


@pytest.mark.parametrize("update", ["refactor", "rank1"])
def test_swaps_repair_a_wrong_working_set(update):
    """Single-change active-set iterations alone (no pass, cold ADMM of 2 iterations: a poor guess) reach the
    solution of a small QP whose solution has 3 active rows: min |x - t|^2 s.t. x_i <= 0 (i < 3), x_3 >= 5;
    each change a new factorisation or a rank-one update of the inverse."""
    n = 6
    t = np.array([1.0, 2.0, 3.0, 4.0, -1.0, 0.5])
    A = np.eye(n)[:4]
    l = np.array([-np.inf, -np.inf, -np.inf, 5.0])
    u = np.array([0.0, 0.0, 0.0, np.inf])
    args = [jnp.asarray(v, jnp.float32) for v in (2.0 * np.eye(n), -2.0 * t, A, l, u)]
    want = np.array([0.0, 0.0, 0.0, 5.0, -1.0, 0.5])
    solve = functools.partial(qp.solve, iters=2, impl="admm")
    plain = solve(*args)
    fixed = solve(*args, options=qp.QPOptions(polish_swaps=5, polish_rho=1e4, polish_steps=4, polish_update=update))
    assert np.abs(np.asarray(plain.x) - want).max() > 0.1
    np.testing.assert_allclose(np.asarray(fixed.x), want, atol=1e-4)
    assert int(fixed.status) == qp.SOLVED


def test_rank1_swaps_drop_wrong_rows():
    """The rank-one downdate: a warm start that claims every row active (positive multipliers, x on the bounds)
    on min |x - t|^2 s.t. x <= 0 with t = (1, -2, 3, -4): only rows 0 and 2 are active at the solution
    (0, -2, 0, -4). Passes off, ADMM of one iteration, so the single changes must drop the two wrong rows;
    the result matches the analytic solution as the refactoring form does, all SOLVED."""
    n = 4
    t = np.array([1.0, -2.0, 3.0, -4.0])
    args = [jnp.asarray(v, jnp.float32) for v in (2.0 * np.eye(n), -2.0 * t, np.eye(n), np.full(n, -np.inf),
                                                   np.zeros(n))]
    z = jnp.zeros((), jnp.float32)
    warm = qp.QPSolution(x=jnp.zeros(n), y=jnp.full(n, 3.0), prim_res=z, dual_res=z,
                         status=jnp.zeros((), jnp.int32), iterations=jnp.zeros((), jnp.int32), rho=None)
    want = np.array([0.0, -2.0, 0.0, -4.0])
    for update in ("refactor", "rank1"):
        o = qp.QPOptions(polish_swaps=4, polish_rho=1e4, polish_steps=4, polish_update=update, warm_pick=False)
        plain = qp.solve(*args, iters=1, impl="admm", warm_start=warm,
                         options=dataclasses.replace(o, polish_swaps=0))
        sol = qp.solve(*args, iters=1, impl="admm", warm_start=warm, options=o)
        assert np.abs(np.asarray(plain.x) - want).max() > 0.1
        np.testing.assert_allclose(np.asarray(sol.x), want, atol=1e-4)
        assert int(sol.status) == qp.SOLVED


def test_qp_polish_is_validated():
    assert set(wbc.QP_POLISH) == set(QP_POLISH)
    with pytest.raises(ConfigError, match="qp_polish"):
        WBCConfig(qp_polish="fancy").validate()
    assert WBCConfig().qp_polish == "none"   # the default until the polish's GPU cost is measured
    assert stack_preset("admm_active_set").wbc.qp_polish == "active_set"
    for name, v in (("polish_swaps", -1), ("polish_rho", 0.0), ("polish_update", "rank2")):
        with pytest.raises(ValueError, match=name):
            qp.QPOptions(**{name: v})
