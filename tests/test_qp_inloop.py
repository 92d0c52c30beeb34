"""The in-loop QP benchmark's phase tags, float64 reference and scorer (benchmarks/qp_inloop.py) on a tiny set of
hand-made QPs in the WBC's row layout (no recording, no JAX solve)."""
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
import qp_inloop  # noqa: E402

from mjx_jump import qp  # noqa: E402

MU, F_MIN, F_MAX = 0.5, 1.0, 100.0


def wbc_layout_qp(stance, target, tau_lim=30.0):
    """min |x - target|^2 over 4 feet' forces, rows as wbc.qp_problem lays them out: per foot 4 pyramid faces and
    the normal force (finite only for stance feet), then 12 torque rows |x| <= tau_lim."""
    A_foot = np.array([[1, 0, -MU], [-1, 0, -MU], [0, 1, -MU], [0, -1, -MU], [0, 0, 1.0]])
    A = np.concatenate([np.kron(np.eye(4), A_foot), np.eye(12)])
    lo_f = np.where(np.repeat(stance, 5), np.tile([-np.inf] * 4 + [F_MIN], 4), -np.inf)
    up_f = np.where(np.repeat(stance, 5), np.tile([0.0] * 4 + [F_MAX], 4), np.inf)
    l = np.concatenate([lo_f, np.full(12, -tau_lim)])
    u = np.concatenate([up_f, np.full(12, tau_lim)])
    return 2.0 * np.eye(12), -2.0 * np.asarray(target, float), A, l, u


@pytest.fixture(scope="module")
def tiny_set():
    masks = [np.ones(4, bool)] * 3 + [np.zeros(4, bool)] * 2 + [np.array([1, 0, 0, 1], bool), np.ones(4, bool),
                                                                 np.ones(4, bool)]
    inside = np.tile([1.0, -2.0, 20.0], 4)       # inside every bound: the solution is the target
    outside = np.tile([0.0, 0.0, 150.0], 4)      # normal force above F_MAX on stance feet: clipped to F_MAX
    probs = [wbc_layout_qp(m, inside if i % 2 else outside) for i, m in enumerate(masks)]
    rec = {k: np.stack([p[j] for p in probs]) for j, k in enumerate(("P", "q", "A", "l", "u"))}
    rec["env"] = np.zeros(len(masks), int)
    rec["phase"] = qp_inloop.phases(rec["u"], rec["env"], window=1)
    rec["x_ref"], rec["ref_solver"] = qp_inloop.reference(rec["P"], rec["q"], rec["A"], rec["l"], rec["u"])
    return rec, masks


def test_phases_from_contact_sequence(tiny_set):
    rec, _ = tiny_set
    names = [qp_inloop.PHASES[i] for i in rec["phase"]]
    assert names == ["stance", "stance", "liftoff", "flight", "flight", "touchdown_partial", "stance", "stance"]


def test_reference_solves_the_known_solutions(tiny_set):
    rec, masks = tiny_set
    for i, m in enumerate(masks):
        target = np.tile([1.0, -2.0, 20.0], 4) if i % 2 else np.tile([0.0, 0.0, 150.0], 4)
        np.testing.assert_allclose(rec["x_ref"][i], _clip(target.reshape(4, 3), m), atol=1e-6)
    assert rec["ref_solver"].sum() == 0           # OSQP solved every one


def _clip(want, stance):
    """The solution of min |x - want|^2 under these box-like rows: fz clipped to [F_MIN, F_MAX] on stance feet
    (the pyramid is inactive for these targets), every component to the torque box [-30, 30]."""
    w = want.copy()
    w[stance, 2] = np.clip(w[stance, 2], F_MIN, F_MAX)
    return np.clip(w.reshape(12), -30.0, 30.0)


def test_score_reports_errors_violations_and_status(tiny_set):
    rec, _ = tiny_set
    exact = qp_inloop.score(rec, rec["x_ref"], np.full(len(rec["q"]), qp.SOLVED))
    assert exact["all"]["n"] == len(rec["q"]) and exact["stance"]["n"] == 4
    for k in ("force_err_max", "viol_pyramid", "viol_normal", "viol_torque"):
        assert exact["all"][k] <= 1e-6, k
    assert exact["all"]["max_iter_frac"] == 0.0 and exact["all"]["nonfinite"] == 0
    x = rec["x_ref"].copy()
    x[0, 2] = 35.0                 # stance QP 0: foot 0's fz 30 -> 35: torque row 2 broken by 5, error 5
    x[1, 0] = 1.0 + 12.0           # stance QP 1: fx 13 > mu fz = 10: pyramid face broken by 3, error 12
    x[6, 0] = np.nan               # a non-finite solution
    status = np.full(len(x), qp.SOLVED)
    status[[2, 3]] = qp.MAX_ITER
    s = qp_inloop.score(rec, x, status)
    assert s["stance"]["force_err_max"] == pytest.approx(12.0, abs=1e-6)
    assert s["stance"]["viol_torque"] == pytest.approx(5.0, abs=1e-6)
    assert s["stance"]["viol_pyramid"] == pytest.approx(3.0, abs=1e-6)
    assert s["stance"]["nonfinite"] == 1 and s["all"]["nonfinite"] == 1
    assert s["liftoff"]["max_iter_frac"] == 1.0 and s["flight"]["max_iter_frac"] == 0.5
    assert s["all"]["max_iter_frac"] == pytest.approx(2 / len(x))
    assert set(qp_inloop.table({"x": s}).splitlines()[1].split()[:2]) == {"x", "all"}


def test_record_refuses_a_bad_override_before_running(tmp_path, capsys):
    """record --set names an unknown field (or a bad preset) at once, before any episode is compiled."""
    with pytest.raises(SystemExit):
        qp_inloop.main(["record", "--out", str(tmp_path / "r.npz"), "--preset", "versatile",
                        "--set", "env.stack.wbc.qp_rho_bandx=10"])
    assert "qp_rho_bandx" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        qp_inloop.main(["record", "--out", str(tmp_path / "r.npz"), "--set", "env.stack.wbc.qp_rho_band=0.5"])
    assert "qp_rho_band" in capsys.readouterr().err
