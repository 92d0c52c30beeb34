"""experiments/trajectories.record and a figure script end to end, on a tiny env (one 0.1 s + 0.1 s jump).

The test env is the configuration fig_pitch_backward.py builds for `--jumps 1 --stance 0.1 --swing 0.1` (same
EnvConfig, same batch of one), so the script reuses the recorder compiled by the first test.
"""
import importlib.util
import json
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from experiments import trajectories as T  # noqa: E402
from mjx_jump.env import make_env  # noqa: E402

TINY = {"gait.stance": 0.1, "gait.swing": 0.1}


@pytest.fixture(scope="module")
def tiny_env():
    return make_env("controller_only", tasks=((0.0, 0.0, 0.0),), init_yaw_range=0.0, **TINY)


@pytest.fixture(scope="module")
def traj(tiny_env):
    keys = np.asarray(T.trial_keys(0, 1))
    return T.record(tiny_env, keys=keys, tasks=np.array([[[-0.1, 0.0, 0.0]]], np.float32))


def test_record_shapes_and_flight(tiny_env, traj):
    n = tiny_env.episode_steps
    assert n == 150  # 0.1 s stance + 0.1 s swing + 0.1 s final stance at 500 Hz
    shapes = {"pos": (1, n, 3), "rpy": (1, n, 3), "lin_vel": (1, n, 3), "ang_vel": (1, n, 3),
              "ang_vel_body": (1, n, 3), "yaw_rate": (1, n), "foot_contact": (1, n, 4),
              "desired_contact": (1, n, 4), "stance": (1, n), "cycle": (1, n), "done": (1, n),
              "action": (1, n, 6), "target": (1, n, 3), "jump_start": (1, n, 3), "time": (n,),
              "jump_landing_error": (1, 1), "tasks": (1, 1, 3)}
    for k, s in shapes.items():
        assert traj[k].shape == s, (k, traj[k].shape)
    assert np.allclose(traj["time"][[0, -1]], [0.002, 0.3])
    stance = traj["stance"][0].astype(bool)
    assert stance[:50].all() and not stance[50:100].any() and stance[100:].all()
    assert np.all(traj["desired_contact"][0] == stance[:, None])
    assert np.all(traj["action"] == 0.0)  # no params: the controller alone
    assert traj["done"][0, -1] == 0
    # a real (if short) flight: all four feet off the ground during the scheduled swing
    off = traj["foot_contact"][0].sum(-1) == 0
    assert off[50:100].sum() >= 10 and not off[:40].any()
    assert np.isfinite(traj["pos"]).all() and traj["pos"][0, 50:100, 2].max() > traj["pos"][0, 0, 2]
    # world z angular velocity = the body-frame vector rotated into the world
    assert np.allclose(np.linalg.norm(traj["ang_vel"], axis=-1), np.linalg.norm(traj["ang_vel_body"], axis=-1),
                       atol=1e-5)
    (land,) = T.landings(traj, 0)
    assert land["completed"] and land["desired_distance_m"] == pytest.approx(0.1, abs=1e-5)
    assert land["landing_error_m"] == pytest.approx(float(traj["jump_landing_error"][0, 0]), abs=1e-6)


def test_record_broadcast_and_errors(tiny_env):
    with pytest.raises(ValueError, match="tasks must have shape"):
        T.record(tiny_env, tasks=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="batch sizes"):
        T.record(tiny_env, keys=jax.random.split(jax.random.PRNGKey(0), 2), tasks=np.zeros((3, 1, 3)))


def _load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(REPO, "experiments", f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fig_pitch_backward_end_to_end(tmp_path, traj):
    mod = _load("fig_pitch_backward")
    out = str(tmp_path / "pitch")
    argv = ["--jumps", "1", "--stance", "0.1", "--swing", "0.1", "--distance", "0.1", "--out", out]
    report = mod.main(argv)
    with open(out + ".json") as f:
        saved = json.load(f)
    assert list(saved)[0] == "command" and saved["command"].startswith("python experiments/fig_pitch_backward.py")
    assert saved["label"] == "controller only, CPU" or saved["label"].startswith("controller only")
    r = saved["columns"]["controller only"]
    assert r["jumps_completed"] == 1 and r["stance"]["steps"] + r["swing"]["steps"] == 150
    assert r["overall"]["rms_deg"] >= 0.0
    # same config and initial state as the `traj` fixture: identical pitch statistics
    pitch = traj["rpy"][0, :, 1]
    assert r["overall"]["rms_deg"] == pytest.approx(float(np.degrees(np.sqrt(np.mean(pitch ** 2)))), rel=1e-5)
    assert report["columns"] == saved["columns"]
    if T.pyplot() is not None:
        png = out + ".png"
        assert os.path.getsize(png) > 1000
        from PIL import Image
        assert Image.open(png).text.get("Description") == saved["command"]


@pytest.fixture(scope="module")
def zero_run(tmp_path_factory):
    """A run directory as python -m mjx_jump.train writes it, with a zero output layer (as at init): its actions are
    exactly the controller's."""
    from mjx_jump import ars, checkpoint, policy
    from mjx_jump.config import env_preset
    from mjx_jump.config import to_json as _jsonable

    d = str(tmp_path_factory.mktemp("run"))
    obs, act = 29, 6
    ars_cfg = ars.ARS_PRESETS["cpu"]
    compat = {"preset": "residual", "env": _jsonable(env_preset("residual")), "ars": _jsonable(ars_cfg),
              "obs_size": obs, "act_size": act, "hidden": policy.HIDDEN, "param_count": policy.param_count(obs, act)}
    state = ars.init_state(ars_cfg, policy.init_params(jax.random.PRNGKey(3), obs, act), obs)
    stats = policy.batch_stats(jax.random.normal(jax.random.PRNGKey(4), (50, obs)) * 2.0 + 0.5)
    state = state.replace(normalizer=policy.update(state.normalizer, stats), iteration=state.iteration + 4)
    assert checkpoint.save(checkpoint.make_manager(os.path.join(d, "checkpoints"), every=2, keep=3), state, compat)
    return d


def test_fig_pitch_backward_with_checkpoint(tmp_path, zero_run, traj):
    mod = _load("fig_pitch_backward")
    out = str(tmp_path / "pitch_ck")
    report = mod.main(["--checkpoint", zero_run, "--jumps", "1", "--stance", "0.1", "--swing", "0.1",
                       "--distance", "0.1", "--out", out, "--no-plot"])
    assert report["label"] == "controller + policy, controller only, CPU"
    cols = report["columns"]
    assert list(cols) == ["controller + policy", "controller only"]
    assert cols["controller + policy"] == cols["controller only"]  # zero output layer = the controller alone
    assert report["comparison"]["overall"]["ours_rms_deg"] == report["comparison"]["overall"]["controller_rms_deg"]
    assert not os.path.exists(out + ".png")


def test_learning_curves_and_data_efficiency(tmp_path):
    """Synthetic training logs: the residual reaches E2E's final return after 1/4 of E2E's episodes."""
    import csv as _csv

    from experiments import fig_learning_curves as flc

    def run(name, returns, episodes=100):
        d = tmp_path / name
        d.mkdir()
        with open(d / "progress.csv", "w", newline="") as f:
            w = _csv.DictWriter(f, ["iteration", "episodes", "return_center"])
            w.writeheader()
            for i, r in enumerate(returns, 1):
                w.writerow({"iteration": i, "episodes": episodes, "return_center": r})
        return str(d)

    e2e = [run(f"e{s}", np.linspace(0, 100, 40) + s) for s in range(2)]  # 40 iterations x 100 episodes
    res = [run(f"r{s}", np.minimum(np.linspace(0, 400, 40), 300) - s) for s in range(2)]
    out = flc.main(["--runs", "e2e=" + ",".join(e2e), "residual=" + ",".join(res), "--no-plot",
                    "--out", str(tmp_path / "lc")])
    de = out["data_efficiency"]
    assert de["e2e_final_return"] == pytest.approx(100.5) and de["e2e_episodes"] == 4000
    assert 0.2 < de["ratio"] < 0.3  # residual mean 99.5 + ... crosses 100.5 about a quarter of the way in
    assert out["curves"]["residual"]["seeds"] == 2 and os.path.exists(tmp_path / "lc.json")
    with pytest.raises(SystemExit, match="METHOD=DIR"):
        flc.main(["--runs", "sac=" + e2e[0], "--no-plot", "--out", str(tmp_path / "x")])


def test_capability_reports_achieved_values(tmp_path):
    from experiments import capability

    out = capability.main(["--preset", "controller_only", "--trials", "1", "--jumps-per-trial", "1", "--distances", "0.2",
                           "--turns", "0.25",
                           "--swings", "--out", str(tmp_path / "cap")])
    assert out["forward"][0]["success"] == 1.0 and out["turn"][0]["success"] == 1.0  # the controller's easy jumps
    assert 0.0 < out["max_turn_achieved_rad"] <= 0.3 and out["max_forward_at_commanded_m"] == 0.2
    assert out["height"] == [] and out["max_apex_m"] is None and os.path.exists(tmp_path / "cap.json")
    assert out["forward"][0]["terminations"]["body_contact"] == 0 and out["forward"][0]["term_step"] == [-1]


def test_landscape_roughness_metrics():
    from mjx_jump import landscape

    x = np.linspace(-1, 1, 9)
    smooth = landscape.roughness_1d(-(x ** 2), x)
    assert smooth["local_maxima"] == 1 and smooth["tv_over_range"] == pytest.approx(2.0)
    assert smooth["lipschitz"] == pytest.approx(1.75)  # steepest secant: (1 - 0.5625) / 0.25
    xf = np.linspace(-1, 1, 81)
    rough = landscape.roughness_1d(np.cos(20 * xf), xf)
    assert rough["local_maxima"] >= 2 and rough["tv_over_range"] > 2.0
    g = np.linspace(-1, 1, 5)
    bowl = -(g[:, None] ** 2 + g[None, :] ** 2)
    r2 = landscape.roughness_2d(bowl, g, g)
    assert r2["local_maxima"] == 1 and r2["lipschitz"] == pytest.approx(1.5)
    d = np.asarray(landscape.random_directions(jax.random.PRNGKey(0), 50, 3))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-5)


def test_landscape_survey_equals_line_and_plane(monkeypatch):
    """survey() evaluates every line and the plane in one batched call and returns exactly what line() and plane()
    give slice by slice (toy returns, no env: the layout of rows and seeds is what is tested)."""
    from mjx_jump import landscape
    w = jnp.linspace(-1.0, 2.0, 7)
    calls = []

    def fake_returns_fn(env, hidden):
        def evaluate(flat, norm, keys):
            calls.append(flat.shape[0])
            noise = jax.vmap(lambda k: jax.random.uniform(k))(keys)
            return jnp.sin(flat @ w) + 0.01 * noise, None
        return evaluate

    monkeypatch.setattr(landscape, "_returns_fn", fake_returns_fn)
    theta0 = jnp.linspace(0.0, 0.3, 7)
    dirs = landscape.random_directions(jax.random.PRNGKey(3), 7, 4)
    alphas, betas = np.linspace(-1, 1, 5), np.linspace(-0.5, 0.5, 3)
    lines, grid = landscape.survey(None, theta0, None, dirs[:2], alphas, dirs[2], dirs[3], betas, episodes=2)
    assert calls == [2 * (2 * 5 + 3 * 3)]
    for i in range(2):
        np.testing.assert_allclose(lines[i], landscape.line(None, theta0, None, dirs[i], alphas, 2), rtol=1e-6)
    np.testing.assert_allclose(grid, landscape.plane(None, theta0, None, dirs[2], dirs[3], betas, betas, 2),
                               rtol=1e-6)


def test_landscape_study_saves_and_loads(monkeypatch, tmp_path):
    """study() runs the notebook's sizes through survey(); save_study/load_study round-trip its arrays and metadata
    and recompute the same roughness (toy returns, no compile)."""
    from mjx_jump import landscape

    def fake_returns_fn(env, hidden):
        def evaluate(flat, norm, keys):
            return jnp.sin(jnp.sum(flat, axis=1) * 3.0) + 0.1 * jnp.cos(flat[:, 0] * 50.0), None
        return evaluate

    monkeypatch.setattr(landscape, "_returns_fn", fake_returns_fn)
    with pytest.raises(ValueError, match="allowed"):
        landscape.study(["residual"], "huge")
    res = landscape.study(["residual", "e2e"], "tiny")
    s = landscape.SIZES["tiny"]
    assert res["residual"]["lines"].shape == (s["lines"], s["alphas"][2])
    assert res["e2e"]["plane"].shape == (s["plane"], s["plane"])
    assert res["residual"]["n_params"] != res["e2e"]["n_params"]  # e2e acts on 12 joints, residual on 6
    path = str(tmp_path / "study.npz")
    landscape.save_study(path, res, {"size": "tiny", "device": "toy"})
    back, meta = landscape.load_study(path)
    assert meta == {"size": "tiny", "device": "toy", "presets": ["residual", "e2e"]}
    for p in res:
        for k in ("alphas", "lines", "plane_axis", "plane"):
            np.testing.assert_array_equal(back[p][k], np.asarray(res[p][k]))
        assert back[p]["rough_1d"] == res[p]["rough_1d"] and back[p]["rough_2d"] == res[p]["rough_2d"]


def test_landscape_survey_merge(tmp_path):
    """landscape_survey.py --merge joins per-preset outputs (the GPU runs one process per preset) into one study
    whose arrays are the parts' own, and refuses a preset given twice."""
    from experiments import landscape_survey
    from mjx_jump import landscape
    a = np.linspace(-1.0, 1.0, 5)
    paths = []
    for i, p in enumerate(("residual", "e2e")):
        res = {p: {"alphas": a, "lines": np.stack([np.cos(a) * (i + 1)]), "plane_axis": a[::2],
                   "plane": np.arange(9.0).reshape(3, 3) + i}}
        paths.append(str(tmp_path / f"{p}.npz"))
        landscape.save_study(paths[-1], res, {"size": "tiny", "device": "toy", "command": f"cmd {p}", "date": "d",
                                              "git_revision": "r", "wall_s_including_compile": 10.0 + i,
                                              "settings": {"lines": 1}})
    out = str(tmp_path / "merged.npz")
    summary = landscape_survey.main(["--merge", *paths, "--out", out])
    back, meta = landscape.load_study(out)
    assert meta["presets"] == ["residual", "e2e"] and meta["wall_s_including_compile"] == 21.0
    assert [p["command"] for p in meta["parts"]] == ["cmd residual", "cmd e2e"]
    np.testing.assert_array_equal(back["e2e"]["plane"], np.arange(9.0).reshape(3, 3) + 1)
    assert set(summary["roughness"]) == {"residual", "e2e"} and os.path.exists(str(tmp_path / "merged.json"))
    with pytest.raises(SystemExit, match="twice"):
        landscape_survey.main(["--merge", paths[0], paths[0], "--out", out])


def test_flight_yaw_rate_follows_the_turn(tiny_env, traj):
    """experiments/versatility.py's flight-mean yaw rate of a jump-turn (fig_jump_turn's definition), on the tiny
    env and batch of one (it reuses the recorder compiled for `traj`): it turns the way it is asked."""
    from experiments import versatility as v
    from mjx_jump import policy

    col = v.Column("c", tiny_env.cfg, None, None, policy.HIDDEN)
    (r,) = v.flight_yaw_rates(tiny_env, col, {"t": (0.0, 0.0, 0.5)}, np.asarray(T.trial_keys(0, 1))).values()
    assert r["rate_trials"] == 1 and r["flight_yaw_rate_rad_s"]["mean"] > 0.3
    assert r["abs_flight_yaw_rate_vs_paper"] == pytest.approx(r["flight_yaw_rate_rad_s"]["mean"] / 3.5)


def test_figure_scripts_run_the_named_controller():
    """Without --checkpoint the figure scripts run the paper's controller unless --preset names another; --preset
    with --checkpoint, or a preset without the controller, is refused."""
    from experiments import fig_omni
    from mjx_jump.config import ENV_PRESETS, ConfigError

    parse = fig_omni.build_parser().parse_args
    (paper,) = T.standard_columns(parse([]), 1)
    (ours,) = T.standard_columns(parse(["--preset", "versatile"]), 1)
    assert paper.env.cfg.accel == ENV_PRESETS["controller_only"].accel
    assert ours.env.cfg.accel == ENV_PRESETS["versatile"].accel and ours.env.cfg.landing_yaw_hold
    with pytest.raises(ConfigError, match="--preset 'e2e'"):
        T.standard_columns(parse(["--preset", "e2e"]), 1)
    with pytest.raises(ConfigError, match="with --checkpoint"):
        T.standard_columns(parse(["--preset", "versatile"]), 1, run=object())


def test_roll_inertia_turns_the_trunk_against_the_sweep():
    """experiments/roll_inertia.py: under zero angular momentum the legs' sideways sweep turns the trunk the other
    way, by less than the sweep (the legs turn in the world too), and by less with the legs folded (their inertia
    about the abduction axes falls)."""
    import mujoco
    from mjx_jump.config import ASSET_DIR
    mod = _load("roll_inertia")
    model = mujoco.MjModel.from_xml_path(os.path.join(ASSET_DIR, "go1.xml"))
    data = mujoco.MjData(model)
    straight, stand, folded = (mod.roll_per_abduction(model, data, h, k) for h, k in ((0.9, -0.9), (0.9, -1.8),
                                                                                       (1.4, -2.8)))
    assert -1.0 < straight[2] < stand[2] < folded[2] < 0.0
    assert straight[0] > stand[0] > folded[0] > 0.0  # the locked roll inertia falls as the legs fold


def test_continuous_falls_landing_and_fall_on_a_hand_built_trajectory():
    """experiments/continuous_falls.py: a touch-down at 1.2 m/s to the left with the feet under the hips' line has its
    support edge 0.13 m ahead, the capture point |v| / sqrt(g / h) beyond it (a negative margin); a fall in the next
    stance names the landed and the prepared jumps, the body, and the commanded brake along the landing velocity."""
    mod = _load("continuous_falls")
    n_stance, n_cycle, steps = 5, 10, 30
    hips = np.array([[0.19, -0.13], [0.19, 0.13], [-0.19, -0.13], [-0.19, 0.13]])
    pos = np.zeros((1, steps, 3))
    pos[..., 2] = 0.28
    vel = np.zeros((1, steps, 3))
    vel[0, :, 1] = 1.2
    feet = np.zeros((1, steps, 4, 3))
    feet[..., 0:2] = hips
    contact = np.ones((1, steps, 4))
    contact[0, 6:12] = 0.0  # the flight of jump 0, touch-down at step 12
    a_cmd = np.zeros((1, steps, 3))
    a_cmd[0, :, 1] = -15.0
    done = np.zeros((1, steps))
    done[0, 25:] = 1.0
    tr = {"pos": pos, "vel": vel, "rpy": np.zeros((1, steps, 3)), "feet": feet, "contact": contact, "a_cmd": a_cmd,
          "done": done, "term_step": np.array([25]), "term_reason": np.array([3]), "lowest_geom": np.zeros((1, steps), int),
          "jump_completed": np.array([[1.0, 1.0, 0.0]])}
    tasks = np.array([[[0.0, 0.9, 0.5], [0.3, 0.0, 0.0], [0.0, -0.5, 0.0]]])
    lands = mod.landings(tr, 0, n_stance, n_cycle, 3)
    assert [d["step"] for d in lands] == [12]
    d = lands[0]
    capture = 1.2 / np.sqrt(9.81 / 0.28)
    assert d["v_heading"] == [0.0, 1.2] and d["edge_along_v"] == pytest.approx(0.13, abs=1e-3)
    assert d["capture"] == pytest.approx(capture, abs=1e-3) and d["margin"] == pytest.approx(0.13 - capture, abs=2e-3)
    f = mod.fall(tr, 0, tasks, lands, n_stance, n_cycle, 0.002, ["RL_thigh"])
    assert f["reason"] == "body_contact" and f["lowest_body"] == "RL_thigh" and f["scheduled_phase"] == "flight"
    assert f["jump_landed"]["index"] == 2 and f["jump_prepared"] is None  # it fell in jump 2's flight window
    assert f["since_touchdown_s"] == pytest.approx(13 * 0.002) and f["a_cmd_along_v_mean"] == pytest.approx(-15.0)
    assert mod.task_label(tasks[0, 0]) == {"direction_deg": 90.0, "distance_m": 0.9, "yaw_deg": 28.6}
    assert "est_vel_error_max_since_touchdown" not in f and "trace" not in f  # no filter record, no trace asked
    # the filter's estimate: right in flight, snapped to rest at the touch-down (step 12), off upward at step 20
    est = vel.copy()
    est[0, 12:] = 0.0
    est[0, 20, 2] = 0.7
    lowest = np.zeros((1, steps))
    lowest[0, 25] = -0.001
    f = mod.fall({**tr, "est_vel": est, "lowest_clearance": lowest}, 0, tasks, lands, n_stance, n_cycle, 0.002,
                 ["RL_thigh"], trace_every=4)
    assert f["est_vel_error_max_since_touchdown"] == [0.0, 1.2, 0.7]
    rows = f["trace"]
    assert [r["step"] for r in rows] == [2, 6, 10, 14, 18, 22, 25]  # from 10 steps before the touch-down to the fall
    assert rows[0]["t_s"] == pytest.approx(-0.02) and rows[-1]["lowest_clearance"] == -0.001
    assert rows[1]["feet_down"] == "0000" and rows[3]["feet_down"] == "1111" and rows[3]["est_vel"] == [0.0, 0.0, 0.0]


def test_continuous_falls_reads_the_gait_clock():
    """experiments/continuous_falls.py under gait.touchdown_reset: the windows and the fall's phase follow the
    recorded gait clock, which jumps to the next cycle at the touch-down, not the step count."""
    mod = _load("continuous_falls")
    n_stance, n_cycle, steps = 5, 10, 30
    contact = np.ones((1, steps, 4))
    contact[0, 6:8] = 0.0  # the flight of jump 0, touch-down at step 8 (late in its scheduled flight)
    clock = np.concatenate([np.arange(8), np.arange(10, 10 + steps - 8)])[None]  # the next cycle from step 8
    z = lambda *s: np.zeros((1, steps) + s)
    pos = z(3)
    pos[..., 2] = 0.28
    done = z()
    done[0, 20:] = 1.0
    tr = {"pos": pos, "vel": z(3), "rpy": z(3), "feet": z(4, 3), "contact": contact, "a_cmd": z(3), "done": done,
          "clock": clock, "term_step": np.array([20]), "term_reason": np.array([3]),
          "lowest_geom": np.zeros((1, steps), int), "jump_completed": np.array([[1.0, 0.0, 0.0]])}
    tasks = np.array([[[0.3, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, -0.5, 0.0]]])
    lands = mod.landings(tr, 0, n_stance, n_cycle, 3)
    assert [(d["step"], d["scheduled_touchdown_step"]) for d in lands] == [(8, 8)]
    f = mod.fall(tr, 0, tasks, lands, n_stance, n_cycle, 0.002, ["RL_thigh"])
    # step 20 runs on clock 22: the stance of cycle 2, two steps in (by the step count it would be cycle 2's start)
    assert f["cycle"] == 2 and f["scheduled_phase"] == "stance" and f["step_in_phase"] == 2


def test_trajectory_landings_read_the_gait_clock():
    """trajectories.landings scores a jump at the step before the gait clock's next cycle start (its env's landing
    instant): the scheduled one on the step count's clock, the touch-down's under gait.touchdown_reset."""
    n_cycle, steps = 10, 25
    pos = np.zeros((1, steps, 3))
    pos[0, :, 0] = np.arange(steps) * 0.01  # x = 0.01 m per step: the landing's step can be read off
    traj = {"tasks": np.array([[[0.3, 0.0, 0.0], [0.0, 0.0, 0.0]]]), "n_cycle": n_cycle, "pos": pos,
            "jump_start": np.zeros((1, steps, 3)), "target": np.tile([0.3, 0.0, 0.0], (1, steps, 1)),
            "jump_completed": np.ones((1, 2)), "done": np.zeros((1, steps)), "jump_apex": np.zeros((1, 2)),
            "jump_flight_time": np.zeros((1, 2)), "jump_yaw_change": np.zeros((1, 2))}
    plain = dict(traj, clock=np.arange(steps)[None])
    assert [d["landing_xy"][0] for d in T.landings(plain, 0)] == pytest.approx([0.09, 0.19])
    reset = dict(traj, clock=np.concatenate([np.arange(8), np.arange(10, 10 + steps - 8)])[None])  # next cycle at 8
    assert [d["landing_xy"][0] for d in T.landings(reset, 0)] == pytest.approx([0.07, 0.17])


def test_turn_phases_refuses_the_event_clock(capsys):
    from experiments import turn_phases

    with pytest.raises(SystemExit):
        turn_phases.main(["--set", "gait.touchdown_reset=True"])
    assert "touchdown_reset" in capsys.readouterr().err


def test_hazard_map_rows_windows_and_blame(tmp_path):
    """experiments/hazard_map.py: a trial that falls in the stance of its third jump, still moving after the second
    jump's touch-down, has three attempted jumps, the fall in the third's window, blamed on the second (the one that
    landed); a fall at rest late in the stance is a push fall blamed on the jump itself; a trial without a fall has
    all its jumps attempted; bins and tables count them."""
    mod = _load("hazard_map")
    tasks = [{"direction_deg": 90.0, "distance_m": 0.9, "yaw_deg": -70.0},
             {"direction_deg": 180.0, "distance_m": 0.8, "yaw_deg": 45.0},
             {"direction_deg": 10.0, "distance_m": 0.2, "yaw_deg": 5.0}]
    land = lambda j, speed: {"jump": j, "speed": speed, "v_heading": [0.0, speed], "margin": -0.1, "roll": 0.5}
    landing_fall = {"cycle": 2, "scheduled_phase": "stance", "step_in_phase": 60, "feet_down": 2,
                    "v_along_at_fall": 1.1}
    push_fall = {"cycle": 1, "scheduled_phase": "stance", "step_in_phase": 150, "feet_down": 4,
                 "v_along_at_fall": 0.02}
    report = {"trials": [{"trial": 0, "tasks": tasks, "landings": [land(0, 1.2), land(1, 1.1)], "fall": landing_fall},
                         {"trial": 1, "tasks": tasks, "landings": [land(0, 1.2)], "fall": push_fall},
                         {"trial": 2, "tasks": tasks, "landings": [land(0, 1.2), land(1, 1.1)], "fall": None}]}
    rows = mod.jump_rows(report, 0)
    by = {(r["trial"], r["jump"]): r for r in rows}
    assert len(rows) == 3 + 2 + 3
    assert [by[0, j]["fell"] for j in range(3)] == [False, False, True]
    assert [by[0, j]["caused"] for j in range(3)] == [False, True, False]
    assert by[0, 2]["fall_kind"] == "landing" and by[1, 1]["fall_kind"] == "push"
    assert by[1, 1]["caused"] and by[1, 1]["fell"] and not by[1, 0]["caused"]
    assert not any(r["fell"] or r["caused"] for r in rows if r["trial"] == 2)
    assert by[0, 2]["prev_speed"] == 1.1 and by[0, 0]["prev_speed"] is None
    assert (by[0, 0]["dist_bin"], by[0, 0]["dir_bin"], by[0, 0]["yaw_bin"]) == ("0.66-1", "sideways", ">60")
    assert (by[0, 1]["dir_bin"], by[0, 1]["yaw_bin"]) == ("back", "30-60")
    assert (by[0, 2]["dist_bin"], by[0, 2]["dir_bin"], by[0, 2]["yaw_bin"]) == ("0-0.33", "forward", "<30")
    tb = {r["bin"]: r for r in mod.table(rows, ("dist_bin",), (mod.DIST_NAMES,), "caused")}
    assert tb[("0.66-1",)]["jumps"] == 6 and tb[("0.66-1",)]["falls"] == 2 and tb[("0-0.33",)]["falls"] == 0
    assert tb[("0.66-1",)]["share_of_falls"] == 1.0
    assert mod.auc(np.array([0.9, 0.1, 0.5]), np.array([True, False, False])) == 1.0


def test_push_falls_detail_on_a_hand_built_stance():
    """experiments/push_falls.py: over a hand-built stance of 150 steps whose crouch starts at step 100 (the highest
    point after step 80), the fall's geoms by clearance, a knee at its torque limit on half the crouch's steps, a
    planned pull (negative normal force), a commanded drop beyond -g on 5 steps, the QP's MAX_ITER steps, and the
    feet's offsets from the hips at the stand pose."""
    mod = _load("push_falls")
    from mjx_jump import kinematics
    from mjx_jump.robot import STAND_JOINTS, TORQUE_LIMIT
    T, lo = 150, 0
    z = np.concatenate([np.linspace(0.20, 0.21, 100), np.linspace(0.21, 0.15, 50)])
    pos = np.zeros((1, T, 3))
    pos[0, :, 2] = z
    q = np.tile(STAND_JOINTS, (1, T, 1))
    tau = np.zeros((1, T, 12))
    tau[0, 125:, 2] = TORQUE_LIMIT[2]  # FR knee at its limit for the crouch's second half
    forces = np.zeros((1, T, 4, 3))
    forces[..., 2] = 30.0
    forces[0, 110, 0, 2] = -12.0
    a_cmd = np.zeros((1, T, 3))
    a_cmd[0, 100:105, 2] = -15.0
    status = np.zeros((1, T), int)
    status[0, 100:110] = 1
    clearance = np.full((1, T, 3), 0.05)
    clearance[0, -1] = [0.01, -0.0005, 0.002]
    feet = np.zeros((1, T, 4, 3))
    tr = {"q": q, "tau": tau, "tau_ff_raw": tau, "pos": pos, "vel": np.zeros((1, T, 3)), "rpy": np.zeros((1, T, 3)),
          "forces": forces, "contact": np.ones((1, T, 4)), "feet": feet, "qp_status": status, "qp_prim": np.zeros((1, T)),
          "clearance": clearance, "a_cmd": a_cmd, "a_plan": a_cmd, "a_real": a_cmd}
    d = mod.push_detail(tr, 0, lo, T - 1, 0.002, 0.7, ["FR_calf", "FL_calf", "FR_thigh"])
    assert [g for g, _ in d["lowest_geoms"]] == ["FL_calf", "FR_thigh", "FR_calf"]
    assert d["crouch_start_step_in_stance"] == 99 and d["height_at_fall"] == pytest.approx(0.15)
    assert d["knee_saturated_share_crouch"] == pytest.approx(25 / 51 / 4, abs=0.01)  # one knee of four, 25 of 51 steps
    assert d["any_joint_saturated_share_crouch"] == pytest.approx(25 / 51, abs=0.01)
    assert d["a_cmd_z_below_minus_g_steps"] == 5 and d["a_cmd_z_min_crouch"] == -15.0
    assert d["qp_status_counts_stance"] == {"0": 140, "1": 10}
    assert d["normal_sum_over_mg_min_crouch"] < d["normal_sum_over_mg_at_fall"]
    rel = np.asarray(kinematics.foot_positions(jnp.asarray(STAND_JOINTS))) - np.asarray(kinematics.hip_points())
    np.testing.assert_allclose(d["feet_from_hips_trunk"]["FR"], rel[0], atol=1e-3)
    assert d["joints_near_limit"] == []


def test_push_falls_mechanism_and_summary_on_hand_built_rows():
    """experiments/push_falls.py's grouping of landing and flight falls: a touch-down rolled toward its travel on one
    rear foot is "rolled touch-down" (rolled away from the travel, or on two feet, it is not); a flight fall that
    left the ground rolled is an unrecovered landing; the summary counts the last touch-down before such a fall as
    fatal, in its roll and margin bins."""
    mod = _load("push_falls")

    def td(roll, v_dir, order):
        return {"roll": roll, "v_dir_vs_heading_deg": v_dir, "touch_order": order}

    rolled = {"kind": "landing", "detail": {"touchdown": td(-0.5, 90.0, [["RL", 0], ["FL", 20]])}}
    away = {"kind": "landing", "detail": {"touchdown": td(0.5, 90.0, [["RL", 0]])}}
    two = {"kind": "landing", "detail": {"touchdown": td(-0.5, 90.0, [["RL", 0], ["FL", 3]])}}
    rough = {"kind": "flight", "detail": {"liftoff": {"roll": 0.35, "vz": -0.4}, "touchdown": None}}
    clean = {"kind": "flight", "detail": {"liftoff": {"roll": 0.0, "vz": 1.3},
                                          "touchdown": td(0.6, -80.0, [["RR", 0], ["FR", 14]])}}
    assert mod.mechanism(rolled) == "landing: rolled touch-down"
    assert mod.mechanism(away) == mod.mechanism(two) == "landing: other"
    assert mod.mechanism(rough) == "flight: unrecovered landing"
    assert mod.mechanism(clean) == "flight: clean lift-off, rolled touch-down"
    assert mod.mechanism({"kind": None}) is None and mod.mechanism({"kind": "push"}) == "push"
    lands = [{"roll": 0.1, "margin": 0.05, "step": 100}, {"roll": -0.55, "margin": -0.12, "step": 600}]
    rows = [dict(rolled, fall={"step": 700}, landings=lands), {"kind": None, "fall": None, "landings": lands[:1]}]
    s = mod.summarize([{"trials": rows}])
    assert s["falls"] == 1 and s["mechanisms"] == {"landing: rolled touch-down": 1} and s["landings"] == 3
    by_roll = {tuple(b["bin"]): (b["landings"], b["fatal"]) for b in s["by_touchdown_roll"]}
    assert by_roll[(0.0, 0.2)] == (2, 0) and by_roll[(0.5, 0.6)] == (1, 1)
    by_m = {tuple(b["bin"]): (b["landings"], b["fatal"]) for b in s["by_capture_margin"]}
    assert by_m[(-0.15, -0.1)] == (1, 1) and by_m[(0.0, 9.0)] == (2, 0)
