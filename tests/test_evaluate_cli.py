"""Success-rate evaluation (python -m mjx_jump.evaluate): validation, a tiny real run, chunking invariance, and a
checkpoint whose policy outputs exactly 0 (zero-initialised output layer) reproducing the controller alone.

One compiled episode function (one in-place jump, 750 steps, batch 2) is shared by the CLI runs and the versatility
script; the randomised run adds a second. (That a trial's result depends on the batch width only to float rounding,
run_trials' docstring, is not tested here: a second width is a second compile of the whole episode.)"""
import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from mjx_jump import ars, checkpoint, evaluate, policy
from mjx_jump.config import ConfigError, EnvConfig, env_preset
from mjx_jump.config import to_json as _jsonable

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)  # experiments/ scripts import as modules

# 3 trials in chunks of 2: the second chunk is padded.
TINY = ["--tasks", "in_place", "--trials", "3", "--jumps-per-trial", "1", "--batch", "2", "--quiet"]
# The paper's controller alone: the run_dir policy's env (residual) with a zero action.
PAPER = ["--preset", "controller_only"]


@pytest.fixture(scope="module")
def ctrl(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("eval") / "ctrl")
    return out, evaluate.main(TINY + PAPER + ["--out", out])


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A run directory as python -m mjx_jump.train writes it: checkpoints/<iteration> with the run's config. The
    policy's hidden layer is random and the normaliser has statistics, but the output layer is zero (as at init),
    so its actions are exactly those of the controller alone."""
    d = str(tmp_path_factory.mktemp("run"))
    env_cfg = env_preset("residual", tasks=((0.0, 0.0, 0.0),))
    ars_cfg = ars.ARS_PRESETS["cpu"]
    obs, act = 29, 6
    compat = {"preset": "residual", "env": _jsonable(env_cfg), "ars": _jsonable(ars_cfg), "obs_size": obs,
              "act_size": act, "hidden": policy.HIDDEN, "param_count": policy.param_count(obs, act)}
    params = policy.init_params(jax.random.PRNGKey(3), obs, act)
    state = ars.init_state(ars_cfg, params, obs)
    stats = policy.batch_stats(jax.random.normal(jax.random.PRNGKey(4), (50, obs)) * 2.0 + 0.5)
    state = state.replace(normalizer=policy.update(state.normalizer, stats), iteration=state.iteration + 4)
    mngr = checkpoint.make_manager(os.path.join(d, "checkpoints"), every=2, keep=3)
    assert checkpoint.save(mngr, state, compat)
    return d


def _read(*parts):
    with open(os.path.join(*parts)) as f:
        return f.read()


def _err(capsys, argv):
    with pytest.raises(SystemExit) as e:
        evaluate.main(argv)
    assert e.value.code == 2
    return capsys.readouterr().err


def test_help():
    r = subprocess.run([sys.executable, "-m", "mjx_jump.evaluate", "--help"], capture_output=True, text=True,
                       timeout=120, check=False)
    assert r.returncode == 0
    for s in ("--checkpoint", "--step", "--tasks", "--trials", "--jumps-per-trial", "--seed", "--batch", "--out",
              "--set", "--controller-only", "--compare-controller", "jump_turn", "early termination", "--randomize",
              "paper", "sweep"):
        assert s in r.stdout


@pytest.mark.parametrize("argv, needles", [
    (["--tasks", "sideways"], ["--tasks", "'sideways'", "forward", "jump_turn", "dx,dy,dyaw"]),
    (["--tasks", "1,2"], ["--tasks", "'1,2'", "dx,dy,dyaw"]),
    (["--tasks", "forward", "a,b,c"], ["'a,b,c'"]),
    (["--tasks", "5,0,0"], ["'5,0,0'", "[-2, 2]"]),
    (["--trials", "0"], ["--trials 0", ">= 1"]),
    (["--jumps-per-trial", "0"], ["--jumps-per-trial 0", "[1, 50]"]),
    (["--batch", "0"], ["--batch 0"]),
    (["--checkpoint", "/nonexistent/run"], ["--checkpoint", "/nonexistent/run", "no such directory"]),
    (["--step", "3"], ["--step needs --checkpoint"]),
    (["--preset", "bogus"], ["--preset 'bogus'", "controller_only"]),
    (["--preset", "policy_only"], ["'policy_only'", "without --checkpoint"]),
    (["--set", "env.nope=1"], ["nope", "fields are"]),
    (["--set", "env.init_height=5"], ["init_height", "allowed range"]),
    (["--set", "env.tasks=((0,0,0),)"], ["--tasks", "--jumps-per-trial"]),
    (["--set", "ars.seed=1"], ["env.FIELD=VALUE"]),
    (["--randomize", "frction=0.4:1"], ["--randomize", "'frction'", "friction", "latency", "paper"]),
    (["--randomize", "friction=0.4:x"], ["--randomize", "'friction=0.4:x'", "malformed number"]),
    (["--randomize", "friction"], ["'friction'", "FACTOR=VALUE"]),
    (["--randomize", "friction=0.01:1"], ["--randomize", "friction = (0.01, 1.0)", "[0.05, 2.0]"]),
    (["--randomize", "paper", "latency=0:0.05"], ["'latency=0:0.05'", "latency = (0.0, 0.05)", "[0.0, 0.02]"]),
    (["--randomize", "friction=1:0.4"], ["friction = (1.0, 0.4)", "low must not exceed high"]),
    (["--randomize", "gyro_noise=0:0.1"], ["gyro_noise", "one number"]),
    (["--randomize", "push_velocity=-1"], ["push_velocity = -1.0", "[0.0, 2.0]"]),
    (["--randomize", "mass_scale=1,mass_scale=0.9"], ["'mass_scale' given twice"]),
])
def test_validation_names_flag_and_allowed(capsys, tmp_path, argv, needles):
    err = _err(capsys, argv + ["--out", str(tmp_path / "x")])
    for s in needles:
        assert s in err, (s, err)
    assert not os.path.exists(tmp_path / "x")


def test_task_parsing():
    assert evaluate.parse_task("forward") == ("forward", (1.0, 0.0, 0.0))
    assert evaluate.parse_task("(-0.3, 0, 0.5)")[1] == (-0.3, 0.0, 0.5)
    assert evaluate.resolve_tasks({"turn": (0, 0, 1)}) == {"turn": (0.0, 0.0, 1.0)}
    assert list(evaluate.resolve_tasks(evaluate.DEFAULT_TASKS)) == ["forward", "backward", "left", "right",
                                                                     "jump_turn"]
    with pytest.raises(ConfigError, match="allowed"):
        evaluate.parse_task("nan,0,0")


def test_env_config_round_trips_through_json():
    cfg = env_preset("policy_only", **{"gait.swing": 0.4, "tasks": ((0.3, 0.0, 0.1),), "stack.wbc.qp_iterations": 7})
    back = evaluate.env_config_from_json(json.loads(json.dumps(_jsonable(cfg))))
    assert back == cfg
    with pytest.raises(ConfigError, match="unknown fields"):
        evaluate.env_config_from_json({"gait": {"stance": 0.5, "bogus": 1}})


def test_stored_configs_without_a_field_get_its_old_default():
    # the QP default became ADMM + warm start; configs stored before the fields existed ran the interior point
    assert EnvConfig().stack.wbc.qp_impl == "admm" and EnvConfig().stack.wbc.qp_warm_start is True
    old = evaluate.env_config_from_json({"stack": {"wbc": {"qp_iterations": 20}}})
    assert (old.stack.wbc.qp_impl, old.stack.wbc.qp_warm_start) == ("auto", False)
    with open(os.path.join(ROOT, "experiments", "results", "residual", "config.json")) as f:
        committed = evaluate.env_config_from_json(json.load(f)["env"])  # trained before qp_warm_start existed
    assert (committed.stack.wbc.qp_impl, committed.stack.wbc.qp_warm_start) == ("auto", False)
    # a stored value always wins, and a config stored now round-trips with the new default
    new = evaluate.env_config_from_json(json.loads(json.dumps(_jsonable(EnvConfig()))))
    assert (new.stack.wbc.qp_impl, new.stack.wbc.qp_warm_start) == ("admm", True)


def test_task_stats_definitions():
    # 3 trials of 2 jumps: all fine; falls during jump 1 (before its touch-down); falls in the final stance.
    raw = {"done": np.array([0.0, 1.0, 1.0]), "jump_completed": np.array([[1.0, 1.0], [1.0, 0.0], [1.0, 1.0]]),
           "landing_error": np.array([[0.1, 0.2], [0.3, np.nan], [0.5, 0.6]]), "apex": np.full((3, 2), 0.5),
           "flight_time": np.full((3, 2), 0.35), "yaw_change": np.zeros((3, 2)), "return": np.ones(3),
           "term_reason": np.array([0, 2, 3]), "term_step": np.array([-1, 900, 1400])}
    s = evaluate.task_stats(raw, (0.0, 0.0, 0.0))
    assert s["trial_success_rate"] == pytest.approx(1 / 3)
    assert (s["jumps_attempted"], s["jumps_succeeded"]) == (6, 4) and s["jump_success_rate"] == pytest.approx(4 / 6)
    assert s["landing_error_m"]["mean"] == pytest.approx((0.1 + 0.2 + 0.3 + 0.5) / 4)
    assert s["terminations"] == {"height": 0, "upright": 1, "body_contact": 1, "nonfinite": 0}
    assert s["per_trial"]["jumps_succeeded"] == [2, 1, 1] and s["per_trial"]["success"] == [True, False, False]
    # accurate (in place: within 0.10 m and 0.10 rad): only trial 0's first jump; no trial has all jumps accurate
    assert s["accurate_jump_rate"] == pytest.approx(1 / 6) and s["accurate_trial_rate"] == 0.0
    # a 1 m forward jump-turn of 0.5 rad: position within 0.35 m, yaw within 0.225 rad of the command
    raw2 = {**raw, "done": np.zeros(3), "jump_completed": np.ones((3, 2)),
            "landing_error": np.array([[0.3, 0.34], [0.36, 0.1], [0.1, 0.1]]),
            "yaw_change": np.array([[0.5, 0.3], [0.5, 0.5], [0.2, 0.5]])}
    s2 = evaluate.task_stats(raw2, (1.0, 0.0, 0.5))
    assert s2["trial_success_rate"] == 1.0 and s2["accurate_jump_rate"] == pytest.approx(4 / 6)
    assert s2["accurate_trial_rate"] == pytest.approx(1 / 3)  # trial 1 misses in position, trial 2 in yaw
    assert s2["accurate_position_jump_rate"] == pytest.approx(5 / 6)
    assert s2["accurate_yaw_jump_rate"] == pytest.approx(5 / 6)
    assert s2["yaw_error_rad"]["mean"] == pytest.approx((0 + 0.2 + 0 + 0 + 0.3 + 0) / 6)


def test_controller_only_run_writes_tables(ctrl):
    out, rep = ctrl
    saved = json.loads(_read(out, "success.json"))
    assert saved == json.loads(json.dumps(rep))
    for k in ("command", "date", "device", "checkpoint", "trials", "jumps_per_trial", "seed", "tasks", "columns",
              "results", "success_definition", "env"):
        assert k in saved
    assert saved["columns"] == ["controller_only"] and saved["checkpoint"] is None
    assert saved["tasks"] == {"in_place": [0.0, 0.0, 0.0]} and saved["env"]["tasks"] == [[0.0, 0.0, 0.0]]
    r = saved["results"]["controller_only"]["in_place"]
    assert r["trials"] == 3 and r["jumps_per_trial"] == 1
    assert r["trial_success_rate"] == 1.0 and r["jump_success_rate"] == 1.0  # the controller's in-place jump
    assert 0.25 < r["flight_time_s"]["mean"] < 0.5 and r["apex_height_m"]["mean"] > 0.35
    assert r["landing_error_m"]["mean"] < 0.15
    md = _read(out, "success.md")
    assert "python -m mjx_jump.evaluate --tasks in_place" in md and "| Controller Only |" in md
    assert "| in_place | 0, 0, 0 | 100% (100.0%) |" in md


def test_results_do_not_depend_on_chunking(ctrl, tmp_path):
    """At one chunk width (2), a trial's result does not depend on its chunk or position: two copies of the task
    over 3 trials put trial 0 of the copy in the second chunk's second slot, and everything matches the 1-task run."""
    _, rep = ctrl
    two = evaluate.main(TINY[:2] + ["0,0,0"] + TINY[2:] + PAPER + ["--out", str(tmp_path / "two")])["results"]
    ref = rep["results"]["controller_only"]["in_place"]
    assert two["controller_only"]["in_place"] == ref
    assert {**two["controller_only"]["0,0,0"], "task": None} == {**ref, "task": None}


def test_zero_output_checkpoint_equals_controller(ctrl, run_dir):
    _, rep = ctrl
    ck = evaluate.main(TINY + ["--checkpoint", run_dir])  # default --out: <run>/eval/step_<K>
    assert ck["columns"] == ["controller+policy", "controller_only"]
    assert ck["checkpoint"]["step"] == 4 and ck["checkpoint"]["preset"] == "residual"
    assert os.path.isfile(os.path.join(run_dir, "eval", "step_4", "success.json"))
    assert "| Controller + Policy | Controller Only |" in _read(run_dir, "eval", "step_4", "success.md")
    for col in ck["columns"]:
        assert ck["results"][col] == rep["results"]["controller_only"]
    only = evaluate.main(TINY + ["--checkpoint", os.path.join(run_dir, "checkpoints"), "--step", "4",
                                 "--no-compare-controller", "--out", os.path.join(run_dir, "e2")])
    assert only["columns"] == ["controller+policy"]


def test_checkpoint_validation(capsys, run_dir, tmp_path):
    err = _err(capsys, TINY + ["--checkpoint", run_dir, "--preset", "e2e"])
    assert "--checkpoint" in err and "6 actions" in err and "--preset 'e2e'" in err and "12" in err
    err = _err(capsys, TINY + ["--checkpoint", run_dir, "--step", "7"])
    assert "--step 7" in err and "[4]" in err
    os.makedirs(tmp_path / "empty" / "checkpoints")
    err = _err(capsys, TINY + ["--checkpoint", str(tmp_path / "empty")])
    assert "no checkpoints" in err


def test_randomize_spec_parsing():
    R = evaluate.RandomizationConfig
    assert evaluate.parse_condition("friction=0.4:1.0") == R(friction=(0.4, 1.0))
    assert evaluate.parse_condition(" latency=0:0.01 , mass_scale=0.9 ,gyro_noise=0.05") == R(
        latency=(0.0, 0.01), mass_scale=(0.9, 0.9), gyro_noise=0.05)  # one number on a range factor: fixed
    assert evaluate.parse_condition("nominal") == R()
    conds = evaluate.expand_conditions(["paper", "friction=0.4:1.0", "kp_scale=0.8:1.2"])
    assert list(conds) == ["nominal", "friction=0.4:1", "mass_scale=0.9:1.1", "motor_strength=0.9:1.1",
                           "latency=0:0.01", "friction=0.4:1,mass_scale=0.9:1.1,motor_strength=0.9:1.1,latency=0:0.01",
                           "kp_scale=0.8:1.2"]  # nominal first, duplicates dropped, canonical labels
    assert conds["latency=0:0.01"] == R(latency=(0.0, 0.01))
    sweep = evaluate.expand_conditions("sweep")
    assert "latency=0.02" in sweep and "push_velocity=1" in sweep and "mass_scale=0.8" in sweep
    for label, rc in sweep.items():  # labels round-trip; every preset condition is valid
        assert evaluate.parse_condition(label) == rc.validate()
        assert sum(v != getattr(R(), k) for k, v in vars(rc).items()) <= 1  # each factor alone


def test_acceptance_verdict():
    def cond(rate, worst):
        return {"overall": {"c": {"trial_success_rate": rate, "worst_task_success_rate": worst, "worst_task": "left"}}}
    need = [evaluate.condition_label(rc) for rc in evaluate.RANDOMIZE_PRESETS["paper"]()]
    conds = {c: cond(0.95, 0.92) for c in need}
    a = evaluate.acceptance(conds, ["c"])
    assert not a["missing"] and a["columns"]["c"]["pooled_ok"] and a["columns"]["c"]["every_task_ok"]
    conds[need[3]] = cond(0.9, 0.5)
    a = evaluate.acceptance(conds, ["c"])["columns"]["c"]
    assert a["pooled_ok"] and not a["every_task_ok"] and a["worst_task_condition"] == need[3]
    conds[need[-1]] = cond(0.6, 0.5)
    a = evaluate.acceptance(conds, ["c"])["columns"]["c"]
    assert not a["pooled_ok"] and a["worst_condition"] == need[-1] and a["worst_condition_success_rate"] == 0.6
    assert evaluate.acceptance({need[0]: cond(1, 1)}, ["c"])["missing"] == need[1:]


def test_randomize_run_writes_robustness_table(ctrl, run_dir, tmp_path):
    """Policy (zero output) and controller columns under one randomised condition (friction fixed at 0.6): one extra
    compiled function serves both columns; the nominal row is the plain success table."""
    _, rep = ctrl
    out = str(tmp_path / "rob")
    r = evaluate.main(TINY + ["--checkpoint", run_dir, "--randomize", "friction=0.6", "--out", out])
    saved = json.loads(_read(out, "robustness.json"))
    assert saved == json.loads(json.dumps(r))
    assert saved["condition_order"] == ["nominal", "friction=0.6"] and list(saved["conditions"]) == ["nominal", "friction=0.6"]
    assert saved["columns"] == ["controller+policy", "controller_only"]
    assert saved["conditions"]["friction=0.6"]["randomization"]["friction"] == [0.6, 0.6]
    assert saved["conditions"]["nominal"]["randomization"]["friction"] is None
    for label, c in saved["conditions"].items():
        assert c["results"]["controller+policy"] == c["results"]["controller_only"]  # the policy outputs exactly 0
        o = c["overall"]["controller_only"]
        assert o["trials"] == 3 and o["worst_task"] == "in_place" and o["trial_success_rate"] == 1.0
    assert saved["conditions"]["nominal"]["results"]["controller_only"] == rep["results"]["controller_only"]
    assert saved["acceptance"]["missing"] and not saved["acceptance"]["columns"]
    assert saved["caveats"] and not os.path.exists(os.path.join(out, "success.json"))
    md = _read(out, "robustness.md")
    assert "--randomize friction=0.6" in md and "Interim result" in md and "Not evaluated" in md
    assert "| Condition | Controller + Policy | Controller Only |" in md
    assert "| nominal | 100.0% (100.0%) | 100.0% (100.0%) |" in md and "| friction=0.6 | 100.0% (100.0%) |" in md
    assert "| Condition | in_place | overall | jump success | landing error (m) | terminations |" in md


def test_revision_of_an_exported_snapshot(monkeypatch):
    """Reports name the code that ran: $MJX_JUMP_REVISION wins (snapshot runs), else git HEAD (+dirty)."""
    from mjx_jump import evaluate
    monkeypatch.setenv("MJX_JUMP_REVISION", "abc1234")
    assert evaluate._git_revision() == "abc1234"
    monkeypatch.delenv("MJX_JUMP_REVISION")
    rev = evaluate._git_revision()
    assert rev is None or (rev != "abc1234" and len(rev.split("+")[0]) >= 7)


def test_versatility_script_tiny(tmp_path):
    """experiments/versatility.py end to end at 1 trial and one jump per trial. Its omni, continuous (one jump, its
    task drawn outside the episode) and turn episodes are the configuration and width (2) of the `ctrl` run, so they
    reuse that compiled runner."""
    from experiments import versatility as v
    from mjx_jump import protocol
    out = tmp_path / "v"
    runners = len(protocol._RUNNERS)
    rep = v.main(["--trials", "1", "--directions", "2", "--distances", "0.3", "--jumps-per-trial", "1",
                  "--batch", "2", "--continuous-jumps", "1", "--turn-yaws-deg", "30", "-30", "--rate-trials", "0",
                  "--out", str(out)] + PAPER)
    assert len(protocol._RUNNERS) - runners <= 1  # the three protocols share one compiled runner
    saved = json.loads((out / "versatility.json").read_text())
    assert saved["command"].startswith("python experiments/versatility.py") and saved["trials"] == 1
    (col,) = saved["columns"]
    assert col["name"] == "controller_only (controller_only)"
    assert set(col["omni"]["cells"]) == {"dir000.0_0.3m", "dir180.0_0.3m"}
    for cell in col["omni"]["cells"].values():
        assert cell["trials"] == 1 and 0.0 <= cell["accurate_jump_rate"] <= cell["jump_success_rate"] <= 1.0
    assert col["omni"]["cells"]["dir180.0_0.3m"]["task"] == [-0.3, 0.0, 0.0]
    c = col["continuous"]
    assert c["trials"] == 1 and c["jumps_per_trial"] == 1 and 0.0 <= c["accurate_jump_rate"] <= 1.0
    assert 0.0 <= c["task_distance_m"]["mean"] <= 1.0
    assert set(col["turn"]["tasks"]) == {"turn+30deg", "turn-30deg"}
    md = (out / "versatility.md").read_text()
    assert "Omni-directional" in md and "Continuous" in md and "| +30 deg |" in md
    assert rep["columns"][0]["omni"]["min_accurate_jump_rate"] == col["omni"]["min_accurate_jump_rate"]
