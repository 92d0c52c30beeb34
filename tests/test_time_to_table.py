"""benchmarks/time_to_table.py on a tiny training job (test_train_cli's TINY settings, a stand-in for the Table-1
evaluation): the criteria, the learning curve kept in the run directory across --resume, and
experiments/fig_accuracy_curves.py on the curve it writes."""
import csv
import json
import os
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
from benchmarks import time_to_table as ttt  # noqa: E402
from experiments import fig_accuracy_curves as fac  # noqa: E402

# test_train_cli.TINY's job (same compiled ARS step): 2 directions, one in-place jump of a 0.1 s / 0.1 s gait.
TINY = ["--size", "cpu", "--set", "ars.num_directions=2", "ars.top_directions=1", "env.gait.stance=0.1",
        "env.gait.swing=0.1"]


def common(trials="3", extra_task="0,0,1.571"):
    return TINY + ["--eval-every", "1", "--trials", trials, "--criterion", "accuracy", "--extra-tasks", extra_task,
                   "--max-minutes", "30"]


COMMON = common()
TASKS = list(ttt.PAPER_TABLE)
# the stand-in's per-jump accurate rate at its n-th policy evaluation (all tasks but jump_turn / jump_turn)
ACC = [(0.5, 0.4), (0.95, 0.85), (0.95, 0.9), (1.0, 1.0)]


def _row(success, acc_jump, acc_trial, ret, trials=3):
    return {"trials": trials, "trial_success_rate": success, "accurate_jump_rate": acc_jump,
            "accurate_trial_rate": acc_trial, "return": {"mean": ret, "std": 0.0}}


class FakeTable:
    """Stands in for evaluate.success_table: the controller alone (params None) is never accurate; the policy's
    accuracy follows ACC, one entry per call, so the curve's values are known."""

    def __init__(self):
        self.calls = []

    def __call__(self, env, params, normalizer, tasks, trials, seed, *args, **kw):
        assert env.n_jumps == 5 and trials == 3 and list(tasks) == TASKS + ["0,0,1.571"]
        self.calls.append(params is None)
        if params is None:
            return {t: _row(1.0, 0.0, 0.0, 100.0) for t in tasks}
        n = sum(not c for c in self.calls) - 1
        a, turn = ACC[n]
        return {t: _row(1.0, turn if t == "jump_turn" else a, a / 2, 101.0 + n) for t in tasks}


@pytest.fixture(scope="module")
def run(tmp_path_factory, shared_train_iteration):
    d = str(tmp_path_factory.mktemp("ttt") / "run")
    fake = FakeTable()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ttt.evaluate, "success_table", fake)
        first = ttt.main(COMMON + ["--run-dir", d, "--max-iterations", "2", "--keep-training"])
        curve_after_first = open(os.path.join(d, ttt.CURVE_FILE)).read()
        second = ttt.main(COMMON + ["--run-dir", d, "--max-iterations", "4", "--keep-training", "--resume",
                                    "--out", os.path.join(d, "..", "report.json")])
    return {"dir": d, "fake": fake, "first": first, "second": second, "curve_after_first": curve_after_first}


def test_criteria():
    tasks = TASKS
    ok = {"success": dict.fromkeys(tasks, 0.99), "accurate_jump": dict.fromkeys(tasks, 0.9), "pooled_return": 10.0}
    assert ttt.meets("accuracy", ok, tasks)
    for key, bad in (("success", 0.98), ("accurate_jump", 0.89)):
        ev = {**ok, key: {**ok[key], "jump_turn": bad}}
        assert not ttt.meets("accuracy", ev, tasks)
        assert ttt.meets("accuracy", ev, [t for t in tasks if t != "jump_turn"])  # only the tasks asked
    # paper: the paper's success rates (backward 80 %) and a pooled return above the controller alone's
    paper = {"success": {**dict.fromkeys(tasks, 1.0), "backward": 0.8}, "accurate_jump": dict.fromkeys(tasks, 0.0),
             "pooled_return": 10.0}
    assert ttt.meets("paper", paper, tasks, 9.0) and not ttt.meets("accuracy", paper, tasks)
    assert not ttt.meets("paper", paper, tasks, 10.0)
    assert not ttt.meets("paper", {**paper, "success": {**paper["success"], "backward": 0.79}}, tasks, 9.0)
    with pytest.raises(ValueError):
        ttt.meets("nope", ok, tasks)


def test_curve_continues_across_resume(run):
    d, fake = run["dir"], run["fake"]
    assert fake.calls == [True, False, False, False, False]  # the controller alone once, in the first call
    evs = ttt.read_jsonl(os.path.join(d, ttt.CURVE_FILE))
    assert open(os.path.join(d, ttt.CURVE_FILE)).read().startswith(run["curve_after_first"])  # appended
    assert [e["iteration"] for e in evs] == [1, 2, 3, 4] and [e["call"] for e in evs] == [0, 0, 1, 1]
    assert [e["iteration"] for e in run["first"]["evaluations"]] == [1, 2]
    assert run["second"]["evaluations"] == evs
    # episodes and env-steps from progress.csv (5 rollouts of 150 steps per iteration), cumulative across calls
    assert [e["episodes"] for e in evs] == [5.0, 10.0, 15.0, 20.0]
    assert [e["env_steps"] for e in evs] == [750.0 * i for i in (1, 2, 3, 4)]
    rows = list(csv.DictReader(open(os.path.join(d, "progress.csv"))))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
    assert evs[-1]["train_s"] == pytest.approx(sum(float(r["wall_s"]) for r in rows))
    # the clock: elapsed time goes on from the first call's value at the restored checkpoint (iteration 2)
    meta = json.load(open(os.path.join(d, ttt.META_FILE)))
    clock = ttt.read_jsonl(os.path.join(d, ttt.CLOCK_FILE))
    assert [c["iteration"] for c in clock] == [1, 2, 3, 4]
    assert [c["start_iteration"] for c in meta["calls"]] == [0, 2]
    assert [c["clock_source"] for c in meta["calls"]] == ["none", "clock"]
    assert meta["calls"][1]["offset_s"] == clock[1]["elapsed_s"] >= evs[1]["elapsed_s"]
    t = [e["elapsed_s"] for e in evs]
    assert all(x < y for x, y in zip(t, t[1:]))
    assert evs[2]["elapsed_s"] - meta["calls"][1]["offset_s"] == pytest.approx(evs[2]["call_elapsed_s"])
    assert run["second"]["elapsed_offset_s"] == meta["calls"][1]["offset_s"]
    # rates as logged, the extra task beside the criterion's, and both criteria at every evaluation
    assert evs[1]["accurate_jump"] == {**dict.fromkeys(TASKS, 0.95), "jump_turn": 0.85, "0,0,1.571": 0.95}
    assert evs[1]["accurate_trial"]["forward"] == 0.475 and evs[1]["min_accurate_jump"] == 0.85
    assert evs[0]["pooled_return"] == 101.0 and evs[0]["controller_return"] == 100.0
    assert [e["meets"]["accuracy"] for e in evs] == [False, False, True, True]
    assert all(e["meets"]["paper"] for e in evs)
    assert meta["baseline"]["accurate_jump"]["forward"] == 0.0 and meta["criterion_tasks"] == TASKS
    # time to the criterion: the first evaluation meeting it, counted from the run's start
    assert run["first"]["time_to_table_s"] is None
    assert run["second"]["time_to_table_s"] == evs[2]["elapsed_s"] and run["second"]["episodes_to_table"] == 15.0
    assert run["second"]["iterations"] == 4 and run["second"]["resumed_from"] == 2
    assert json.load(open(os.path.join(d, "..", "report.json")))["time_to_table_s"] == evs[2]["elapsed_s"]


def test_met_before_stops_without_training(run, monkeypatch, capsys):
    """--resume without --keep-training of a run that already met its criterion: nothing trained or evaluated."""
    def no_training(*a, **kw):
        raise AssertionError("trained")

    monkeypatch.setattr(ttt.train, "main", no_training)
    monkeypatch.setattr(ttt.evaluate, "success_table", no_training)
    before = open(os.path.join(run["dir"], ttt.CURVE_FILE)).read()
    out = ttt.main(COMMON + ["--run-dir", run["dir"], "--max-iterations", "6", "--resume"])
    assert "met the accuracy criterion at iteration 3" in capsys.readouterr().out
    assert out["time_to_table_s"] == run["second"]["time_to_table_s"] and out["iterations"] == 4
    assert open(os.path.join(run["dir"], ttt.CURVE_FILE)).read() == before


def test_refusals_before_compiling(run, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(ttt.evaluate, "success_table", lambda *a, **k: pytest.fail("evaluated"))
    at = ["--run-dir", run["dir"]]
    for args, msg in ((common() + at + ["--max-iterations", "6"], "pass --resume"),  # a run's directory
                      (common(trials="4") + at + ["--resume"], "trials was 3, now 4"),
                      (common(extra_task="0.6,0,0") + at + ["--resume"], "extra_tasks was")):
        with pytest.raises(SystemExit) as e:
            ttt.main(args)
        assert e.value.code == 2 and msg in capsys.readouterr().err
    for extra, msg in ((["--extra-tasks", "sideways"], "--extra-tasks 'sideways': unknown task"),
                       (["--extra-tasks", "forward"], "already in --tasks"), (["--criterion", "x"], "invalid choice")):
        with pytest.raises(SystemExit) as e:
            ttt.main(TINY + ["--run-dir", str(tmp_path / "x")] + extra)
        assert e.value.code == 2 and msg in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_help():
    text = ttt.build_parser().format_help()
    for opt in ("--criterion", "--extra-tasks", "--resume", "--keep-training", "--eval-every", "--run-dir"):
        assert opt in text
    assert "accurate_jump_rate >= 0.9" in text and "backward 80 %" in text


def _write_lines(path, records, torn=False):
    with open(path, "w") as f:
        for r in records:
            f.write(json.dumps(r) + "\n")
        if torn:
            f.write('{"iteration": 9, "elaps')


def test_resume_curve_drops_what_the_checkpoint_lost(tmp_path):
    """A call killed after iteration 5 whose latest checkpoint is 3: evaluations and clock rows past 3 go (as train
    drops their progress.csv rows), the clock restarts at its value at 3, or, where the clock lacks rows, adds the
    ARS time of those iterations from progress.csv."""
    d = str(tmp_path)
    with open(os.path.join(d, "progress.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, ["iteration", "wall_s", "episodes", "env_steps"])
        w.writeheader()
        w.writerows([{"iteration": i, "wall_s": 2.0, "episodes": 5, "env_steps": 750} for i in range(1, 6)])
    curve = os.path.join(d, ttt.CURVE_FILE)
    clock = os.path.join(d, ttt.CLOCK_FILE)
    _write_lines(curve, [{"iteration": 2, "elapsed_s": 21.0}, {"iteration": 4, "elapsed_s": 41.0}], torn=True)
    _write_lines(clock, [{"iteration": i, "elapsed_s": 10.0 * i} for i in range(1, 6)], torn=True)
    got = ttt.resume_curve(d, 3)
    assert [e["iteration"] for e in got["evaluations"]] == [2]
    assert got["offset_s"] == 30.0 and got["clock_source"] == "clock"
    assert (got["episodes"], got["env_steps"], got["train_s"]) == (15.0, 2250.0, 6.0)
    assert [r["iteration"] for r in ttt.read_jsonl(curve)] == [2]  # rewritten without the lost ones
    assert [r["iteration"] for r in ttt.read_jsonl(clock)] == [1, 2, 3]
    _write_lines(clock, [{"iteration": 1, "elapsed_s": 10.0}, {"iteration": 2, "elapsed_s": 20.0}])
    got = ttt.resume_curve(d, 3)  # killed between the checkpoint of 3 and its clock row
    assert got["offset_s"] == 22.0 and got["clock_source"] == "clock+progress.csv"
    os.remove(clock)
    got = ttt.resume_curve(d, 3)  # a run trained by mjx_jump.train alone
    assert got["offset_s"] == 6.0 and got["clock_source"].startswith("progress.csv")
    assert ttt.resume_curve(d, 0)["offset_s"] == 0.0


def test_accuracy_figure(run, tmp_path):
    """The figure script on the curve written above and on a synthetic run that never gets accurate; and on the
    older time_to_table.json report of experiments/results/residual_plus (per-trial rates, episodes from
    progress.csv)."""
    never = tmp_path / "never"
    never.mkdir()
    meta = json.load(open(os.path.join(run["dir"], ttt.META_FILE)))
    (never / ttt.META_FILE).write_text(json.dumps(meta))
    evs = ttt.read_jsonl(os.path.join(run["dir"], ttt.CURVE_FILE))
    _write_lines(str(never / ttt.CURVE_FILE),
                 [{**e, "accurate_jump": {**e["accurate_jump"], "left": 0.5}} for e in evs])
    stem = str(tmp_path / "fig")
    legacy = os.path.join(REPO, "experiments", "results", "residual_plus")
    out = fac.main(["--runs", f"ours={run['dir']}", f"never={never}", f"paper_interface={legacy}", "--out", stem,
                    "--label", "test"])
    saved = json.load(open(stem + ".json"))
    assert saved["command"].startswith("python experiments/fig_accuracy_curves.py --runs ours=")
    ours = saved["runs"]["ours"]
    assert ours["time_to_accurate_s"] == evs[2]["elapsed_s"] == out["runs"]["ours"]["time_to_accurate_s"]
    assert ours["iteration_to_accurate"] == 3 and ours["episodes_to_accurate"] == 15.0
    assert ours["curve"]["min_accurate"] == [0.4, 0.85, 0.9, 1.0] and ours["accurate_rate"] == "accurate_jump_rate"
    assert list(ours["curve"]["accurate"]) == TASKS + ["0,0,1.571"]  # the extra task is plotted, not in the min
    assert saved["runs"]["never"]["time_to_accurate_s"] is None
    assert saved["runs"]["never"]["curve"]["min_accurate"] == [0.4, 0.5, 0.5, 0.5]
    old = saved["runs"]["paper_interface"]
    assert old["accurate_rate"] == "accurate_trial_rate" and old["time_to_accurate_s"] is None
    assert old["curve"]["iteration"] == [5, 10, 15, 20, 25] and old["curve"]["episodes"][0] == 5 * 1025
    if fac.pyplot() is not None:
        from PIL import Image
        png = Image.open(stem + ".png")
        assert png.size == (1100, 750) and "fig_accuracy_curves.py" in png.info.get("Description", "")
    with pytest.raises(SystemExit, match="neither"):
        fac.main(["--runs", f"x={tmp_path}", "--out", stem, "--no-plot"])
