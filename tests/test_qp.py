"""Tests for mjx_jump.qp against OSQP (float64, eps 1e-9, polished) on WBC-like problems.

Measured worst cases (CPU, float32, iters=ITERS=20, the seeds below; `pytest -s` prints them):
  WBC family (n=12, m=32, 256 problems): all SOLVED; rel. objective error 1.1e-7; violation
    7.2e-6 (exact, of the float32 x; reported prim_res 7.6e-6); dual residual 1.6e-2 x OSQP's
    tolerance; |x - x_osqp| up to 0.66 N, along directions the cost barely sees (curvature
    2 W_f = 2e-4..2e-2, objective error 1e-7: float32 cannot resolve them; OSQP's test
    does not ask to).
  equality family (n=18, m=30, 6 equality rows, 128 problems): all SOLVED; rel. objective
    error 5.7e-7; violation 2.2e-5; dual residual 2.8e-3 x tolerance; |x - x_osqp| 0.11.
  KKT (relative): stationarity 1.6e-6, complementarity 3.3e-8, |y - y_osqp| 2.4e-5.
  infeasible pyramids: 60/64 PRIMAL_INFEASIBLE, 4 MAX_ITER, none SOLVED.
  polish=False: all SOLVED, rel. objective error 9.5e-6 (WBC) / 6.4e-7 (eq), violation 2.5e-5.
  (These are the library-call-free candidate benchmarks/qp_fused.py; mjx_jump.qp itself (dots,
  triangular_solve, eigh polish), same seeds: WBC 9.9e-8 / 7.2e-6 / 4.9e-3 / 1.15 N, eq 2.8e-7 /
  1.5e-5 / 5.3e-3, infeasible 62/64.)
  Larger sweeps during development (3000 problems per family, other seeds, iters 10/12/20):
  all SOLVED, violation <= 6.9e-5, rel. objective error <= 8.7e-5, dual residual <= 0.31 x
  tolerance.  The violation bound 1e-4 is ~5-10 float32 ulps of the largest row values
  (|A x| ~ 80-220 N / Nm); the interior-point iterate alone reached 1.1e-4 on equality
  rows; the active-set polish in qp.solve brings it below 7e-5.
Runtime: ~45-60 s from an empty JAX compilation cache (7 compilations), ~10 s with it.
"""

import contextlib
import functools
import os

import numpy as np

FAST_COMPILE = True  # short runs: compile time dominates (conftest._fast_compile)

G = 9.81


def _skew(r):
    return np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])


def _foot_position(qj, side):
    """Foot position of a Go1-like leg (hip offset 0.08, thigh/calf 0.213 m) in the hip frame."""
    q1, q2, q3 = qj
    x = -0.213 * np.sin(q2) - 0.213 * np.sin(q2 + q3)
    z = -0.213 * np.cos(q2) - 0.213 * np.cos(q2 + q3)
    y = 0.08 * side
    return np.array([x, np.cos(q1) * y - np.sin(q1) * z, np.sin(q1) * y + np.cos(q1) * z])


def _leg_jacobian(rng, side):
    """3x3 foot Jacobian at a random standing pose (central differences)."""
    qj = np.array([rng.uniform(-0.4, 0.4), rng.uniform(0.4, 1.2), rng.uniform(-2.4, -1.0)])
    h = 1e-6
    return np.stack([(_foot_position(qj + h * e, side) - _foot_position(qj - h * e, side)) / (2 * h)
                     for e in np.eye(3)], axis=1)


def make_wbc_problem(rng, n_swing=None):
    """Force-distribution QP of a 12 kg quadruped: x = 4 feet x (fx, fy, fz) in newtons.

    Rows: 16 friction-pyramid rows (one-sided, u = 0), 4 normal-force rows
    f_min <= fz <= f_max (two-sided), 12 joint-torque rows |T f + t0| <= tau_max.
    Swing feet get all their rows unbounded (+-inf) and no wrench contribution.
    A feasible point is constructed explicitly, so every problem is feasible.
    """
    mass = rng.uniform(10.0, 14.0)
    if n_swing is None:
        n_swing = rng.choice([0, 0, 1, 2, 2])
    swing = np.zeros(4, bool)
    swing[rng.choice(4, n_swing, replace=False)] = True
    mu = rng.uniform(0.4, 0.8)
    tau_max = np.tile([23.7, 23.7, 35.55], 4)
    feet = np.array([[0.19, -0.13], [0.19, 0.13], [-0.19, -0.13], [-0.19, 0.13]])
    T = np.zeros((12, 12))
    for i in range(4):
        T[3 * i:3 * i + 3, 3 * i:3 * i + 3] = -_leg_jacobian(rng, 1 if i % 2 else -1).T
    t0 = rng.uniform(-2.0, 2.0, 12)                  # gravity/Coriolis bias torques
    f_min, f_max = rng.uniform(0.0, 8.0, 4), rng.uniform(120.0, 220.0, 4)
    # feasible point: stance feet share the weight inside the friction cone
    while True:
        f = np.zeros(12)
        for i in np.flatnonzero(~swing):
            fz = rng.uniform(max(f_min[i] + 2.0, 15.0), 70.0)
            f[3 * i:3 * i + 3] = [*(rng.uniform(-0.7, 0.7, 2) * mu * fz), fz]
        if np.all(np.abs(T @ f + t0) <= 0.95 * tau_max):
            break
    # desired wrench around m g, often pushing against friction / torque limits
    Bm = np.zeros((6, 12))
    for i in range(4):
        r = np.array([*(feet[i] + rng.normal(0, 0.03, 2)), rng.uniform(-0.34, -0.22)])
        if not swing[i]:
            Bm[:3, 3 * i:3 * i + 3] = np.eye(3)
            Bm[3:, 3 * i:3 * i + 3] = _skew(r)
    Bm += rng.normal(0, 0.01, Bm.shape) * (Bm != 0)
    wrench = np.concatenate([mass * (np.array([0, 0, G]) + rng.normal(0, [3, 3, 6])),
                             rng.normal(0, 4.0, 3)])
    Wb = np.diag(rng.uniform(1.0, 20.0, 6))
    Wf = rng.uniform(1e-4, 1e-2)
    P = 2.0 * (Bm.T @ Wb @ Bm + Wf * np.eye(12))
    q = -2.0 * Bm.T @ Wb @ wrench
    # constraint rows
    A, lo, hi = [], [], []
    for i in range(4):
        ix, iy, iz = 3 * i, 3 * i + 1, 3 * i + 2
        for j, s in ((ix, 1), (ix, -1), (iy, 1), (iy, -1)):
            row = np.zeros(12)
            row[j], row[iz] = s, -mu
            A.append(row), lo.append(-np.inf), hi.append(0.0)
    for i in range(4):
        row = np.zeros(12)
        row[3 * i + 2] = 1.0
        A.append(row), lo.append(f_min[i]), hi.append(f_max[i])
    A = np.vstack([np.array(A), T])
    lo = np.concatenate([lo, -tau_max - t0])
    hi = np.concatenate([hi, tau_max - t0])
    leg_of_row = np.concatenate([np.repeat(np.arange(4), 4), np.arange(4),
                                 np.repeat(np.arange(4), 3)])
    lo[swing[leg_of_row]], hi[swing[leg_of_row]] = -np.inf, np.inf
    assert np.all(A @ f >= lo - 1e-9) and np.all(A @ f <= hi + 1e-9)
    return P, q, A, lo, hi


def make_eq_problem(rng):
    """n = 18 (12 contact forces + 6 base accelerations), m = 30 with 6 equality rows.

    Rows: 6 floating-base dynamics rows M a - B f = h (equalities), 16 friction rows,
    4 normal-force rows, 4 two-sided acceleration bounds.
    """
    Pw, qw, Aw, lw, uw = make_wbc_problem(rng, n_swing=rng.choice([0, 1, 2]))
    mass = rng.uniform(10.0, 14.0)
    I = np.diag([mass, mass, mass, 0.1, 0.25, 0.3])
    R = np.linalg.qr(rng.normal(size=(6, 6)))[0]
    M = I + 0.02 * mass * R @ R.T
    stance = np.isfinite(uw[16:20])
    B = np.zeros((6, 12))
    for i in range(4):
        if stance[i]:
            B[:3, 3 * i:3 * i + 3] = np.eye(3)
            r = [0.19 * (1 - 2 * (i >= 2)), 0.13 * (1 - 2 * (i % 2 == 0)), -0.28]
            B[3:, 3 * i:3 * i + 3] = _skew(r)
    fz = np.zeros(12)
    for i in np.flatnonzero(stance):
        fz[3 * i:3 * i + 3] = [0.0, 0.0, rng.uniform(20.0, 60.0)]
    a_feas = rng.normal(0, 1.0, 6)
    h = M @ a_feas - B @ fz
    a_des = rng.normal(0, 4.0, 6)
    Wa = np.diag(rng.uniform(1.0, 50.0, 6))
    Wf = rng.uniform(1e-4, 1e-2)
    P = np.zeros((18, 18))
    P[:12, :12] = 2.0 * Wf * np.eye(12)
    P[12:, 12:] = 2.0 * Wa
    q = np.concatenate([np.zeros(12), -2.0 * Wa @ a_des])
    A = np.zeros((30, 18))
    A[:6, :12], A[:6, 12:] = -B, M
    A[6:26, :12] = Aw[:20]
    A[26:30, 12:16] = np.eye(4)
    lo = np.concatenate([h, lw[:20], -np.full(4, 6.0)])
    hi = np.concatenate([h, uw[:20], np.full(4, 6.0)])
    # feasible point must respect the acceleration bounds as well
    xf = np.concatenate([fz, a_feas])
    ok = np.all(A @ xf >= lo - 1e-9) and np.all(A @ xf <= hi + 1e-9)
    return (P, q, A, lo, hi) if ok else make_eq_problem(rng)


# ---- tests (everything above only needs numpy: benchmarks exec it on the GPU machine)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402

from mjx_jump import qp  # noqa: E402

ITERS = 20
N_WBC, N_EQ = 256, 128


@contextlib.contextmanager
def _quiet_stdout():
    """OSQP's C code prints 'Polishing not needed ...' on fd 1 even with verbose=False."""
    fd = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


def osqp_reference(P, q, A, l, u):
    """Float64 OSQP at eps 1e-9 with polishing; retried with other settings if it fails
    (adaptive rho oscillated on 1 of 3000 equality problems)."""
    import osqp
    import scipy.sparse as sp

    for extra in ({}, {"adaptive_rho_interval": 25}, {"adaptive_rho": False}):
        solver = osqp.OSQP()
        with _quiet_stdout():
            solver.setup(P=sp.csc_matrix(np.triu(P)), q=q, A=sp.csc_matrix(A), l=l, u=u,
                         eps_abs=1e-9, eps_rel=1e-9, polishing=True, max_iter=200000,
                         verbose=False, **extra)
            res = solver.solve(raise_error=False)
        Ax = A @ res.x
        if res.info.status == "solved" and np.all(Ax <= u + 1e-6) and np.all(Ax >= l - 1e-6):
            return res.x, res.y, res.info.obj_val
    raise AssertionError("OSQP reference failed")


def _f32(arrs):
    return [jnp.asarray(a, jnp.float32) for a in arrs]


def _objective(P, q, x):
    return 0.5 * np.einsum("bi,bij,bj->b", x, P, x) + np.einsum("bi,bi->b", q, x)


@pytest.fixture(scope="module")
def solve_batch():
    return jax.jit(jax.vmap(functools.partial(qp.solve, iters=ITERS)))


def _family(make, n, seed, solve_batch):
    """n seeded problems, their OSQP references and our float32 batch solution (one jit)."""
    rng = np.random.default_rng(seed)
    probs = [make(rng) for _ in range(n)]
    arrs = [np.stack(v) for v in zip(*probs)]
    refs = [np.stack(v) for v in zip(*[osqp_reference(*p) for p in probs])]
    sol = solve_batch(*_f32(arrs))
    return arrs, refs, jax.tree_util.tree_map(np.asarray, sol)


@pytest.fixture(scope="module")
def wbc(solve_batch):
    return _family(make_wbc_problem, N_WBC, 0, solve_batch)


@pytest.fixture(scope="module")
def eqp(solve_batch):
    return _family(make_eq_problem, N_EQ, 1, solve_batch)


def _check_family(name, data):
    (P, q, A, l, u), (x_ref, y_ref, obj_ref), sol = data
    x, y = sol.x.astype(np.float64), sol.y.astype(np.float64)
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(y))
    rel_obj = np.abs(_objective(P, q, x) - obj_ref) / np.maximum(1.0, np.abs(obj_ref))
    Ax = np.einsum("bij,bj->bi", A, x)
    viol64 = np.max(np.maximum(np.maximum(Ax - u, l - Ax), 0.0), axis=1)   # exact, of the f32 x
    Px, Aty = np.einsum("bij,bj->bi", P, x), np.einsum("bji,bj->bi", A, y)
    eps_d = 1e-4 + 1e-4 * np.max(np.maximum(np.maximum(np.abs(Px), np.abs(Aty)), np.abs(q)), axis=1)
    dual_ratio = np.max(np.abs(Px + q + Aty), axis=1) / eps_d
    print(f"\n[{name}] {len(q)} problems: status {np.bincount(sol.status, minlength=4)}; "
          f"worst rel. objective error {rel_obj.max():.2e}; worst violation {viol64.max():.2e} "
          f"(reported prim_res {sol.prim_res.max():.2e}); worst dual residual "
          f"{dual_ratio.max():.2e} x OSQP tolerance; "
          f"worst |x - x_osqp| {np.abs(x - x_ref).max():.2e}")
    assert np.all(sol.status == qp.SOLVED)
    assert np.all(sol.iterations == ITERS)
    assert rel_obj.max() <= 1e-3
    assert viol64.max() <= 1e-4 and sol.prim_res.max() <= 1e-4


def test_wbc_family_matches_osqp(wbc):
    _check_family("WBC n=12 m=32", wbc)


def test_equality_family_matches_osqp(eqp):
    (P, q, A, l, u), _, _ = eqp
    assert np.all(l[:, :6] == u[:, :6])
    _check_family("equality n=18 m=30", eqp)


def test_kkt_and_dual_sign_convention(wbc, eqp):
    worst = {}
    for name, ((P, q, A, l, u), (x_ref, y_ref, _), sol) in (("wbc", wbc), ("eq", eqp)):
        x, y = sol.x.astype(np.float64), sol.y.astype(np.float64)
        Ax = np.einsum("bij,bj->bi", A, x)
        scale = 1.0 + np.abs(y).max(axis=1, keepdims=True)
        # stationarity P x + q + A^T y = 0 (relative to |q|)
        stat = np.abs(np.einsum("bij,bj->bi", P, x) + q + np.einsum("bji,bj->bi", A, y))
        stat = stat.max(axis=1) / (1.0 + np.abs(q).max(axis=1))
        # sign convention: y > 0 only on a finite upper bound, y < 0 only on a finite lower one
        tiny = 1e-5 * scale
        assert np.all((y <= tiny) | np.isfinite(u)) and np.all((y >= -tiny) | np.isfinite(l))
        # complementarity: y_i (A x - bound_i) ~ 0 for the bound that y_i's sign selects
        # (relative to (1 + |y| + |q|)(1 + |A x|): the objective's scale)
        gap_u = np.where(y > 0, y * np.where(np.isfinite(u), u - Ax, 0.0), 0.0)
        gap_l = np.where(y < 0, -y * np.where(np.isfinite(l), Ax - l, 0.0), 0.0)
        compl = np.abs(gap_u + gap_l).max(axis=1) / (
            (scale[:, 0] + np.abs(q).max(axis=1)) * (1.0 + np.abs(Ax).max(axis=1)))
        # same duals as OSQP (same sign convention), relative to 1 + |y| + |q| (a problem
        # with tiny multipliers, |y| ~ 1e-2 |q|, has them only to ~1e-5 |q| in float32)
        dy = np.abs(y - y_ref).max(axis=1) / (scale[:, 0] + np.abs(q).max(axis=1))
        worst[name] = (stat.max(), compl.max(), dy.max())
        assert stat.max() <= 1e-4 and compl.max() <= 1e-4 and dy.max() <= 1e-3
    print("\n[KKT] worst (stationarity, complementarity, |y - y_osqp|, all relative):",
          {k: tuple(f"{v:.1e}" for v in t) for k, t in worst.items()})


def test_infeasible_two_rows():
    # x0 >= 1 and x0 <= 0 through two rows
    P, q = np.eye(2), np.array([1.0, -1.0])
    A, l, u = np.array([[1.0, 0.0], [1.0, 0.0]]), np.array([1.0, -np.inf]), np.array([np.inf, 0.0])
    sol = jax.jit(qp.solve, static_argnames=("iters",))(*_f32((P, q, A, l, u)), iters=ITERS)
    assert int(sol.status) == qp.PRIMAL_INFEASIBLE
    assert np.all(np.isfinite(np.asarray(sol.x))) and np.all(np.isfinite(np.asarray(sol.y)))


def test_infeasible_pyramids(solve_batch):
    # friction pyramid |f_t| <= mu f_z implies f_z >= 0; ask for f_z <= -1 on stance feet
    rng = np.random.default_rng(7)
    probs = []
    for _ in range(64):
        P, q, A, l, u = make_wbc_problem(rng, n_swing=rng.choice([0, 1, 2]))
        stance = np.isfinite(u[16:20])
        l[16:20] = np.where(stance, -np.inf, l[16:20])
        u[16:20] = np.where(stance, -1.0, u[16:20])
        probs.append((P, q, A, l, u))
    sol = solve_batch(*_f32([np.stack(v) for v in zip(*probs)]))
    status = np.asarray(sol.status)
    frac = np.mean(status == qp.PRIMAL_INFEASIBLE)
    print(f"\n[infeasible pyramids] status counts {np.bincount(status, minlength=4)}")
    assert np.all(np.isfinite(np.asarray(sol.x))) and np.all(np.isfinite(np.asarray(sol.y)))
    assert not np.any(status == qp.SOLVED)
    assert status[0] == qp.PRIMAL_INFEASIBLE
    assert frac >= 0.85        # measured 0.94 on 100 such problems (the rest: MAX_ITER)


@pytest.mark.parametrize("where", ["q", "P", "A", "l", "inf_in_q"])
def test_nonfinite_input(wbc, where):
    (P, q, A, l, u), _, _ = wbc
    P, q, A, l, u = (v[0].copy() for v in (P, q, A, l, u))
    if where == "q":
        q[3] = np.nan
    elif where == "P":
        P[1, 2] = np.nan
    elif where == "A":
        A[5, 0] = np.nan
    elif where == "l":
        l[20] = np.nan
    else:
        q[0] = np.inf
    sol = jax.jit(qp.solve, static_argnames=("iters",))(*_f32((P, q, A, l, u)), iters=ITERS)
    assert int(sol.status) == qp.NONFINITE_INPUT
    assert np.all(np.asarray(sol.x) == 0.0) and np.all(np.asarray(sol.y) == 0.0)


def _first(data, k=64):
    return [v[:k] for v in data[0]]


def test_huge_bounds_are_infinite(wbc, solve_batch):
    P, q, A, l, u = _first(wbc)
    ref = solve_batch(*_f32((P, q, A, l, u)))
    l2, u2 = np.where(np.isinf(l), -1e20, l), np.where(np.isinf(u), 3e25, u)
    sol = solve_batch(*_f32((P, q, A, l2, u2)))
    np.testing.assert_array_equal(np.asarray(sol.x), np.asarray(ref.x))
    assert np.all(np.asarray(sol.status) == qp.SOLVED)


def test_warm_start(wbc, solve_batch):
    P, q, A, l, u = _first(wbc)
    obj_ref = wbc[1][2][:64]
    args = _f32((P, q, A, l, u))
    cold = solve_batch(*args)

    def rel_err(sol):
        x = np.asarray(sol.x, np.float64)
        return np.abs(_objective(P, q, x) - obj_ref) / np.maximum(1.0, np.abs(obj_ref))

    rel = {}
    for it in (ITERS, 5):
        warm = jax.jit(jax.vmap(lambda P, q, A, l, u, w, it=it: qp.solve(
            P, q, A, l, u, iters=it, warm_start=w)))(*args, cold)
        assert np.all(np.asarray(warm.status) == qp.SOLVED)
        assert np.all(np.asarray(warm.prim_res) <= 1e-4)
        rel[it] = rel_err(warm)
    print(f"\n[warm start] worst rel. objective error: cold {rel_err(cold).max():.1e}, "
          f"warm {ITERS} it {rel[ITERS].max():.1e}, warm 5 it {rel[5].max():.1e}")
    # at least as accurate (up to float32 noise on an objective of a few dozen terms), and already solved after 5
    # iterations
    assert rel[ITERS].max() <= 2 * rel_err(cold).max() + 1e-5
    assert rel[5].max() <= 1e-3


def test_no_polish(wbc, eqp):
    # polish=False: the interior-point iterate alone, still within OSQP's tolerances at ITERS
    f = jax.jit(jax.vmap(functools.partial(qp.solve, iters=ITERS, polish=False)))
    for name, ((P, q, A, l, u), (_, _, obj_ref), _) in (("wbc", wbc), ("eq", eqp)):
        sol = jax.tree_util.tree_map(np.asarray, f(*_f32((P, q, A, l, u))))
        x = sol.x.astype(np.float64)
        rel_obj = np.abs(_objective(P, q, x) - obj_ref) / np.maximum(1.0, np.abs(obj_ref))
        Ax = np.einsum("bij,bj->bi", A, x)
        viol = np.max(np.maximum(np.maximum(Ax - u, l - Ax), 0.0), axis=1)
        print(f"\n[no polish, {name}] status {np.bincount(sol.status, minlength=4)}; worst rel. "
              f"objective error {rel_obj.max():.1e}; worst violation {viol.max():.1e}")
        assert np.all(sol.status == qp.SOLVED)
        assert rel_obj.max() <= 1e-3 and viol.max() <= 1e-4
