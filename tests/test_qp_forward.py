"""The forward-jump QP diagnostic's per-jump analysis (benchmarks/qp_forward.py) on one hand-made episode (no
rollout, no JAX): lift-off, distance split, push start, crouch unloading and the planned-force violations."""
import os
import sys
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
import qp_forward  # noqa: E402

DT, NS, NC = 0.002, 250, 500


def fake_env():
    wbc = SimpleNamespace(friction_coef=0.5, f_min=1.0, f_max=200.0)
    cfg = SimpleNamespace(gait=SimpleNamespace(stance=NS * DT, swing=(NC - NS) * DT), stack=SimpleNamespace(wbc=wbc))
    return SimpleNamespace(dt=DT, n_jumps=1, cfg=cfg)


def fake_record():
    """One jump along +y (the direction is read from start/target): feet on the floor for the stance, unloaded for
    20 steps of the crouch, in the air from step 260 to 399, the push from step 140, a pyramid break of 3 N on one
    foot at step 100 and a planned normal force 4 N under f_min at step 101."""
    T = NC + 10
    t = np.arange(T)
    pos = np.zeros((1, T, 3))
    pos[0, :, 1] = 0.001 * t  # 0.5 m/s along +y
    pos[0, :, 2] = 0.2
    F_real = np.zeros((1, T, 4, 3))
    F_real[0, :, :, 2] = 30.0
    F_real[0, 100:120, :, 2] = 0.0
    F_real[0, 260:400] = 0.0
    F_plan = np.zeros((1, T, 4, 3))
    F_plan[0, :, :, 2] = 30.0
    F_plan[0, :, :, 1] = 5.0  # planned forward force, within the pyramid
    F_plan[0, 100, 0, 1] = 0.5 * 30.0 + 3.0
    F_plan[0, 101, 2, 2] = 1.0 - 4.0
    F_plan[0, 101, 2, 1] = 0.0  # (a negative normal force breaks the pyramid too: 0.5 x 3 N here, under the 3 N)
    mask = np.ones((1, T, 4), bool)
    mask[0, NS:NC] = False
    a_cmd = np.zeros((1, T, 3))
    a_cmd[0, 140:NS, 1] = 9.0
    return {"pos": pos, "vel": np.zeros((1, T, 3)), "com": pos.copy(), "F_plan": F_plan, "F_real": F_real,
            "mask": mask, "a_cmd": a_cmd, "a_plan": a_cmd.copy(), "tau_over": np.zeros((1, T), int),
            "start": np.zeros((1, T, 3)), "target": np.tile([0.0, 1.0, 0.0], (1, T, 1)),
            "landing_error": np.array([[0.5]]), "flight_time": np.array([[0.28]]), "apex": np.array([[0.4]])}


def test_per_jump_on_a_hand_made_episode():
    pj = qp_forward.per_jump(fake_record(), fake_env(), bin_steps=50)
    one = {k: float(v[0, 0]) for k, v in pj.items() if v.ndim == 2}
    assert one["lo_step"] == 259  # last step with a foot on the floor before the flight
    assert abs(one["lo_vx"] - 0.5) < 1e-9 and abs(one["lo_vz"]) < 1e-9
    assert abs(one["shortfall"] - (1.0 - 0.001 * (NC - 1))) < 1e-9
    assert abs(one["distance"] - (one["dist_stance"] + one["dist_flight"] + one["dist_after"])) < 1e-12
    assert abs(one["dist_flight"] - 0.001 * (400 - 259)) < 1e-9
    assert abs(one["push_start_s"] - 140 * DT) < 1e-12
    assert abs(one["crouch_unloaded_s"] - 20 * DT) < 1e-12
    assert abs(one["push1_viol_max"] - 3.0) < 1e-9  # steps 50..149 hold the break
    assert abs(one["push1_nviol_max"] - 4.0) < 1e-9
    assert one["push2_viol_max"] == 0.0 and one["push2_nviol_max"] == 0.0
    # planned forward impulse of the second half (steps 150..249): 4 feet x 5 N x 100 steps x dt
    assert abs(one["push2_imp_plan"] - 4 * 5.0 * 100 * DT) < 1e-9
    assert pj["prof_fx_plan"].shape == (1, 1, NC // 50)


def test_summarize_pairs_trials_and_parse_config_splits_outside_parentheses():
    s = qp_forward.summarize({"x": np.array([[1.0, 3.0], [5.0, np.nan]])})["x"]
    assert s["n"] == 2 and abs(s["mean"] - 3.5) < 1e-12 and abs(s["se"] - 1.5) < 1e-12
    name, sets = qp_forward.parse_config("az:env.accel.max_lin_acc=(15.0,15.0,9.5),env.stack.wbc.f_min=0.0")
    assert name == "az" and sets == ["env.accel.max_lin_acc=(15.0,15.0,9.5)", "env.stack.wbc.f_min=0.0"]
    assert qp_forward.parse_config("base:") == ("base", [])
