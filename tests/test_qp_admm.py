"""The ADMM QP (mjx_jump.qp.admm, qp.solve impl='admm'): KKT conditions and agreement with impl='library' on random
convex QPs and on the WBC's own QPs, warm start, non-finite input, infeasibility. Its closed-loop jump, warm-started
from the previous 500 Hz step (the env's default QP), is tests/test_jump.py::test_one_full_jump_has_a_flight_phase.

The tolerances below are the measured worst cases (CPU, float32, `pytest -s` prints them) with ~3-10x margin."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import qp
from mjx_jump.qp import admm as qp_admm

N_RAND, ITERS_RAND = 64, 100


def make_random_qp(rng, n=8, m=14, n_eq=3):
    """A strictly convex feasible QP: rows 0..n_eq-1 equalities, then two-sided, one-sided and one free row.
    The cost's unconstrained minimiser lies outside the bounds, so several rows are active."""
    M = rng.normal(size=(n, n))
    P = M @ M.T / n + 0.1 * np.eye(n)
    A = rng.normal(size=(m, n))
    xf = rng.normal(size=n)
    Ax = A @ xf
    lo, hi = Ax - rng.uniform(0.1, 1.0, m), Ax + rng.uniform(0.1, 1.0, m)
    lo[:n_eq] = hi[:n_eq] = Ax[:n_eq]
    k = n_eq + (m - n_eq) // 2
    lo[k:-1] = -np.inf                                   # one-sided (upper) rows
    lo[-1], hi[-1] = -np.inf, np.inf                     # a free row
    q = -P @ (xf + 3.0 * rng.normal(size=n))             # pulls away from the feasible point
    return P, q, A, lo, hi


def _f32(arrs):
    return [jnp.asarray(a, jnp.float32) for a in arrs]


def _stack(probs):
    return [np.stack(v) for v in zip(*probs)]


@pytest.fixture(scope="module")
def random_family():
    rng = np.random.default_rng(0)
    arrs = _stack([make_random_qp(rng) for _ in range(N_RAND)])
    admm = jax.jit(jax.vmap(functools.partial(qp.solve, iters=ITERS_RAND, impl="admm")))(*_f32(arrs))
    lib = jax.jit(jax.vmap(functools.partial(qp.solve, iters=20, impl="library")))(*_f32(arrs))
    return arrs, jax.tree.map(np.asarray, admm), jax.tree.map(np.asarray, lib)


def test_random_qps_satisfy_kkt_and_match_library(random_family):
    (P, q, A, l, u), sol, lib = random_family
    x, y = sol.x.astype(np.float64), sol.y.astype(np.float64)
    Ax = np.einsum("bij,bj->bi", A, x)
    viol = np.max(np.maximum(np.maximum(Ax - u, l - Ax), 0.0), axis=1)
    stat = np.abs(np.einsum("bij,bj->bi", P, x) + q + np.einsum("bji,bj->bi", A, y)).max(1)
    scale = 1.0 + np.abs(q).max(1) + np.abs(y).max(1)
    # sign convention (OSQP): y > 0 only on a finite upper bound, y < 0 only on a finite lower one
    tiny = 1e-4 * scale[:, None]
    sign_ok = np.all((y <= tiny) | np.isfinite(u)) and np.all((y >= -tiny) | np.isfinite(l))
    # complementarity: y_i (bound_i - A x) ~ 0 for the bound y_i's sign selects
    gap = np.where(y > 0, y * np.where(np.isfinite(u), u - Ax, 0.0), 0.0) \
        + np.where(y < 0, -y * np.where(np.isfinite(l), Ax - l, 0.0), 0.0)
    compl = np.abs(gap).max(1) / scale
    dx = np.abs(x - lib.x).max(1) / (1.0 + np.abs(lib.x).max(1))
    n_act = np.sum(np.abs(lib.y) > 1e-4, axis=1)
    st = stat / scale
    print(f"\n[admm random, {ITERS_RAND} it] status {np.bincount(sol.status, minlength=4)}; active rows "
          f"{n_act.min()}-{n_act.max()}; violation median {np.median(viol):.1e} max {viol.max():.1e}; stationarity "
          f"/ scale median {np.median(st):.1e} max {st.max():.1e}; complementarity median {np.median(compl):.1e} max "
          f"{compl.max():.1e}; |x - x_library| rel median {np.median(dx):.1e} p75 {np.quantile(dx, 0.75):.1e} max "
          f"{dx.max():.1e}")
    assert n_act.min() >= 3                      # the family does exercise active bounds and equalities
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and sign_ok
    assert np.all(sol.iterations == ITERS_RAND)
    # A fixed-count ADMM is approximate: most problems converge, a few slowly (these have 3 equality rows and up
    # to 8 active bounds in 8 unknowns, harder than the WBC's).  Bounds: measured median / worst x ~5.
    assert np.median(viol) <= 1e-2 and np.median(st) <= 1e-2 and np.median(compl) <= 1e-2
    assert np.quantile(dx, 0.75) <= 5e-2 and dx.max() <= 1.0 and viol.max() <= 1.0
    assert np.all(y[:, -1] == 0.0)               # the free row has no multiplier


@pytest.fixture(scope="module")
def wbc_problems(stack):
    """The WBC's QPs (wbc.qp_problem) at perturbed stands, as tests/test_wbc.py builds them, for the contact masks
    all four feet, a diagonal pair, one foot lifted and none (flight)."""
    from mjx_jump.wbc import BodyCommand, qp_problem
    rng = np.random.default_rng(0)
    feet = jnp.tile(jnp.array([0.0, 0.0, -0.25]), (4, 1))
    masks = [np.ones(4), np.array([1.0, 0.0, 0.0, 1.0]), np.array([1.0, 1.0, 1.0, 0.0]), np.zeros(4)]

    @jax.jit
    def build(qpos, qvel, acc, contact):
        _, view = stack.sense(stack.init(qpos, qvel), contact)
        cmd = BodyCommand(pos=jnp.array([0.0, 0.0, 0.28]), rpy=jnp.array([0.0, 0.05, 0.0]), lin_vel=jnp.zeros(3),
                          ang_vel=jnp.zeros(3), lin_acc=acc, ang_acc=jnp.zeros(3))
        return qp_problem(stack.cfg.wbc, view, cmd, feet, jnp.zeros((4, 3)), contact)

    probs = []
    for i in range(8):
        qpos = stack.stand_qpos(0.27)
        qpos[7:] += rng.uniform(-0.05, 0.05, 12)
        acc = jnp.asarray([rng.normal(0, 1.0), rng.normal(0, 1.0), rng.normal(0, 4.0)], jnp.float32)
        probs.append([np.asarray(v) for v in build(qpos, rng.normal(size=18) * 0.1, acc, masks[i % 4])])
    return _stack(probs)


def test_wbc_qps_match_library(wbc_problems):
    args = _f32(wbc_problems)
    lib = jax.jit(jax.vmap(functools.partial(qp.solve, iters=20, impl="library")))(*args)
    admm = jax.jit(jax.vmap(functools.partial(qp.solve, iters=20, impl="admm")))(*args)
    dx = np.abs(np.asarray(admm.x) - np.asarray(lib.x)).max(1)
    print(f"\n[admm WBC, 20 it] |x - x_library| per problem (N): {np.array2string(dx, precision=3)}; status "
          f"{np.asarray(admm.status)}")
    assert np.all(np.asarray(lib.status) == qp.SOLVED)
    assert dx.max() <= 0.5                       # newtons, forces of ~30-80 N per foot
    # flight (all rows free, F_des = 0): exactly zero forces
    np.testing.assert_array_equal(np.asarray(admm.x)[3::4], 0.0)
    # the opt-in active-set polish: solves at least as many to OSQP's tolerance, as close to the library solution
    pol = jax.jit(jax.vmap(functools.partial(qp.solve, iters=20, impl="admm",
                                             options=qp.QPOptions(polish_passes=2))))(*args)
    dp = np.abs(np.asarray(pol.x) - np.asarray(lib.x)).max(1)
    print(f"[admm WBC, 20 it, polish_passes=2] |x - x_library| (N): {np.array2string(dp, precision=3)}; status "
          f"{np.asarray(pol.status)}")
    assert np.all(np.isfinite(np.asarray(pol.x)))
    assert np.sum(np.asarray(pol.status) == qp.SOLVED) >= np.sum(np.asarray(admm.status) == qp.SOLVED)
    assert dp.max() <= 0.5


def test_single_problem_cpu_form_matches_the_unrolled_form(wbc_problems):
    """QPOptions(unroll=False, matmul="dot"), the deploy step's form for one robot (loops and XLA dots: fewer
    XLA:CPU kernels), solves the WBC's QPs as the unrolled, broadcast-multiply form (an accelerator's default)
    does, one problem at a time: the same steps, rounded otherwise. In float64: ADMM's iterations amplify float32
    rounding by how much depends on the CPU (the unrolled form alone differs between its batched and unbatched
    calls by tenths of a newton; BENCHMARKS.md, deploy section)."""
    sols = {}
    with jax.enable_x64(True):  # float64, so that what differs is the steps, not how a CPU's float32 rounds them
        args = [np.asarray(v, np.float64) for v in wbc_problems]
        for name, o in (("default", qp.QPOptions(unroll=True)), ("cpu", qp.QPOptions(unroll=False, matmul="dot"))):
            one = jax.jit(functools.partial(qp.solve, iters=20, impl="admm", options=o))
            sols[name] = [one(*(v[i] for v in args)) for i in range(args[0].shape[0])]
        x = {k: np.stack([np.asarray(s.x) for s in v]) for k, v in sols.items()}
    assert x["cpu"].dtype == np.float64
    dx = np.abs(x["cpu"] - x["default"]).max()
    print(f"\n[admm WBC, 20 it, float64] |x_cpu_form - x_default| = {dx:.2e} N")
    assert dx <= 1e-4  # newtons, forces of ~30-80 N per foot; float32 gives tenths
    assert [int(s.status) for s in sols["cpu"]] == [int(s.status) for s in sols["default"]]


def test_warm_start_beats_cold_start():
    from test_qp import make_wbc_problem
    rng = np.random.default_rng(5)
    probs = [make_wbc_problem(rng, n_swing=0) for _ in range(32)]
    base = _stack(probs)
    # the next control step's problem: the desired wrench (q) and the torque-limit rows moved by ~1 %
    P, q, A, l, u = base
    q2 = q * (1.0 + 0.01 * rng.normal(size=q.shape))
    l2, u2 = l.copy(), u.copy()
    l2[:, 20:] += rng.normal(0, 0.2, l2[:, 20:].shape)
    u2[:, 20:] = l2[:, 20:] + (u[:, 20:] - l[:, 20:])
    lib = functools.partial(qp.solve, iters=20, impl="library")
    prev = jax.jit(jax.vmap(lib))(*_f32(base))
    ref = np.asarray(jax.jit(jax.vmap(lib))(*_f32((P, q2, A, l2, u2))).x)
    k = 10
    new = _f32((P, q2, A, l2, u2))
    cold = jax.jit(jax.vmap(functools.partial(qp.solve, iters=k, impl="admm")))(*new)
    warm = jax.jit(jax.vmap(lambda *a: qp.solve(*a[:5], iters=k, impl="admm", warm_start=a[5])))(*new, prev)
    err = {n: np.abs(np.asarray(s.x) - ref).max(1) for n, s in (("cold", cold), ("warm", warm))}
    res = {n: np.maximum(np.asarray(s.prim_res), np.asarray(s.dual_res)) for n, s in (("cold", cold),
                                                                                       ("warm", warm))}
    print(f"\n[admm warm start, {k} it] |x - x_library| median cold {np.median(err['cold']):.2e} warm "
          f"{np.median(err['warm']):.2e}, max cold {err['cold'].max():.2e} warm {err['warm'].max():.2e}; "
          f"residual median cold {np.median(res['cold']):.2e} warm {np.median(res['warm']):.2e}")
    # measured: error median 15.7 vs 23.5 N, residual median 9.5 vs 16.2 (these problems are hard for ADMM at 10
    # iterations: many active friction and torque rows)
    assert np.median(err["warm"]) < 0.8 * np.median(err["cold"])
    assert np.median(res["warm"]) < 0.8 * np.median(res["cold"])



def test_rho_carried_across_solves_matches_mid_solve_adaptation():
    """A warm start that carries rho (one factorisation per solve, the stack's default) tracks a drifting
    sequence of WBC QPs as accurately as re-estimating rho within each solve (two factorisations); the carried
    rho stays finite and within bounds, and a QP with no constrained rows hands its rho on unchanged."""
    from test_qp import make_wbc_problem
    rng = np.random.default_rng(5)
    P, q, A, l, u = _stack([make_wbc_problem(rng, n_swing=0) for _ in range(32)])
    lib = jax.jit(jax.vmap(functools.partial(qp.solve, iters=20, impl="library")))
    solve = jax.jit(jax.vmap(lambda *a: qp.solve(*a[:5], iters=20, impl="admm", warm_start=a[5])))
    zeros = lambda *s: jnp.zeros((32,) + s)
    adapt = qp.QPSolution(x=zeros(12), y=zeros(32), prim_res=zeros(), dual_res=zeros(),
                          status=zeros().astype(jnp.int32), iterations=zeros().astype(jnp.int32))
    carry = adapt.replace(rho=zeros())  # 0 = unset: the first solve starts from the default rho
    drift = np.random.default_rng(1)
    err = {"adapt": [], "carry": []}
    for _ in range(20):  # each step: the desired wrench and the torque-limit rows move a little
        q = q * (1.0 + 0.01 * drift.normal(size=q.shape))
        d = drift.normal(0, 0.2, l[:, 20:].shape)
        l, u = l.copy(), u.copy()
        l[:, 20:] += d
        u[:, 20:] += d
        prob = _f32((P, q, A, l, u))
        ref = np.asarray(lib(*prob).x)
        adapt, carry = solve(*prob, adapt), solve(*prob, carry)
        assert adapt.rho is not None and carry.rho is not None
        for name, s in (("adapt", adapt), ("carry", carry)):
            err[name].append(np.abs(np.asarray(s.x) - ref).max(1))
    e = {k: np.array(v)[8:] for k, v in err.items()}  # after the warm starts have settled
    print(f"\n[admm rho carry, 20 it] |x - x_library| median adapt {np.median(e['adapt']):.2f} carry "
          f"{np.median(e['carry']):.2f} N, p90 adapt {np.percentile(e['adapt'], 90):.2f} carry "
          f"{np.percentile(e['carry'], 90):.2f} N")
    # measured: median 1.80 vs 1.83 N, p90 7.70 vs 7.73 N (forces of 30-80 N per foot)
    assert np.median(e["carry"]) <= 1.25 * np.median(e["adapt"])
    assert np.percentile(e["carry"], 90) <= 1.25 * np.percentile(e["adapt"], 90)
    rho = np.asarray(carry.rho)
    assert np.all(np.isfinite(rho)) and np.all((rho >= 1e-6) & (rho <= 1e6)) and np.ptp(rho) > 0
    # no constrained rows (a flight phase's QP: every bound infinite): the rule is undefined, rho is kept
    free = qp.solve(P[0], q[0], A[0], np.full(32, -np.inf), np.full(32, np.inf), iters=20, impl="admm",
                    warm_start=jax.tree.map(lambda a: a[0], carry))
    assert float(free.rho) == float(rho[0])

# One compiled solver (cold and warm-started) for every single random QP below: a fresh jax.jit per case would
# recompile the unrolled iterations. The non-finite guards act on the inputs and the warm start, whatever the count.
ITERS_ONE = 30
_SOLVE = jax.jit(functools.partial(qp.solve, iters=ITERS_ONE, impl="admm"))
_SOLVE_WARM = jax.jit(lambda P, q, A, l, u, w: qp.solve(P, q, A, l, u, iters=ITERS_ONE, impl="admm", warm_start=w))


@pytest.mark.parametrize("where", ["q", "P", "A", "l", "inf_in_q", "warm_start"])
def test_nonfinite_input(where):
    rng = np.random.default_rng(1)
    P, q, A, l, u = make_random_qp(rng)
    warm = None
    if where == "q":
        q[3] = np.nan
    elif where == "P":
        P[1, 2] = np.nan
    elif where == "A":
        A[5, 0] = np.nan
    elif where == "l":
        l[4] = np.nan
    elif where == "inf_in_q":
        q[0] = np.inf
    else:  # a non-finite warm start is ignored: the cold-start solution, SOLVED
        warm = qp.QPSolution(x=jnp.full(8, jnp.nan), y=jnp.zeros(14), prim_res=jnp.zeros(()),
                             dual_res=jnp.zeros(()), status=jnp.zeros((), jnp.int32),
                             iterations=jnp.zeros((), jnp.int32))
    f = _SOLVE
    sol = _SOLVE_WARM(*_f32((P, q, A, l, u)), warm) if warm is not None else f(*_f32((P, q, A, l, u)))
    assert np.all(np.isfinite(np.asarray(sol.x))) and np.all(np.isfinite(np.asarray(sol.y)))
    if where == "warm_start":
        cold = f(*_f32((P, q, A, l, u)))
        np.testing.assert_allclose(np.asarray(sol.x), np.asarray(cold.x), rtol=1e-5, atol=1e-5)
        assert int(sol.status) != qp.NONFINITE_INPUT
    else:
        assert int(sol.status) == qp.NONFINITE_INPUT
        assert np.all(np.asarray(sol.x) == 0.0) and np.all(np.asarray(sol.y) == 0.0)


def test_infeasible():
    # x0 >= 1 and x0 <= 0 through two rows
    P, q = np.eye(2), np.array([1.0, -1.0])
    A, l, u = np.array([[1.0, 0.0], [1.0, 0.0]]), np.array([1.0, -np.inf]), np.array([np.inf, 0.0])
    sol = jax.jit(functools.partial(qp.solve, iters=20, impl="admm"))(*_f32((P, q, A, l, u)))
    assert int(sol.status) == qp.PRIMAL_INFEASIBLE
    assert np.all(np.isfinite(np.asarray(sol.x))) and np.all(np.isfinite(np.asarray(sol.y)))
    # friction pyramids with f_z <= -1 on stance feet (as tests/test_qp.py)
    from test_qp import make_wbc_problem
    rng = np.random.default_rng(7)
    probs = []
    for _ in range(32):
        P, q, A, l, u = make_wbc_problem(rng, n_swing=rng.choice([0, 1, 2]))
        stance = np.isfinite(u[16:20])
        l[16:20] = np.where(stance, -np.inf, l[16:20])
        u[16:20] = np.where(stance, -1.0, u[16:20])
        probs.append((P, q, A, l, u))
    sol = jax.jit(jax.vmap(functools.partial(qp.solve, iters=20, impl="admm")))(*_f32(_stack(probs)))
    status = np.asarray(sol.status)
    print(f"\n[admm infeasible pyramids] status counts {np.bincount(status, minlength=4)}")
    # measured: all 32 MAX_ITER at 20 iterations (the last dual step is not yet a certificate): documented, the
    # interior-point impls detect these (tests/test_qp.py)
    assert not np.any(status == qp.SOLVED)
    assert np.all(np.isfinite(np.asarray(sol.x)))
    assert np.all((status == qp.PRIMAL_INFEASIBLE) | (status == qp.MAX_ITER))


def test_impl_is_dispatched_and_configurable():
    from mjx_jump.config import ConfigError, WBCConfig
    assert "admm" in qp.IMPLS
    WBCConfig(qp_impl="admm", qp_warm_start=True).validate()
    with pytest.raises(ConfigError, match="'fused', 'admm'"):
        WBCConfig(qp_impl="osqp").validate()
    with pytest.raises(ConfigError, match="qp_warm_start"):
        WBCConfig(qp_warm_start=1).validate()
    rng = np.random.default_rng(2)
    args = _f32(make_random_qp(rng))
    a = _SOLVE(*args)
    with jax.default_matmul_precision("highest"):  # as qp.solve sets it
        b = jax.jit(functools.partial(qp_admm.solve, iters=ITERS_ONE))(*args)
    np.testing.assert_array_equal(np.asarray(a.x), np.asarray(b.x))
