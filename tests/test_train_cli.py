"""Training CLI end to end on a tiny job (N=2, 150-step episodes): logs, config, checkpoints, exact resume."""
import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mjx_jump import checkpoint, train

# Tiny: 2 directions (5 rollouts with the centre), one in-place jump with a 0.1 s / 0.1 s gait = 150 steps.
TINY = ["--size", "cpu", "--no-progress", "--checkpoint-every", "1", "--keep", "2", "--set",
        "ars.num_directions=2", "ars.top_directions=1", "env.gait.stance=0.1", "env.gait.swing=0.1"]


def _np(state):
    import jax
    return [np.asarray(x) for x in jax.tree.leaves(state)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory, shared_train_iteration):
    d = tmp_path_factory.mktemp("train")
    a, b = str(d / "a"), str(d / "b")
    first = train.main(TINY + ["--out", a, "--iterations", "2"])
    resumed = train.main(TINY + ["--out", a, "--iterations", "3", "--resume"])
    straight = train.main(TINY + ["--out", b, "--iterations", "3", "--time-limit", "600"])
    # a deadline already past once compiled: stops before the first iteration, checkpoint at 0, resumable
    stopped = train.main(TINY + ["--out", str(d / "c"), "--iterations", "3", "--time-limit", "1e-6"])
    # the caller's hook (benchmarks/time_to_table.py) sees every iteration and stops the run after the second
    seen = []
    hooked = train.main(TINY + ["--out", str(d / "h"), "--iterations", "3"],
                        on_iteration=lambda st, row: seen.append((int(st.iteration), row)) or len(seen) == 2)
    return {"a": a, "b": b, "c": str(d / "c"), "h": str(d / "h"), "first": first, "resumed": resumed,
            "straight": straight, "stopped": stopped, "hooked": hooked, "seen": seen}


def test_on_iteration_hook_sees_rows_and_can_stop(runs):
    assert [it for it, _ in runs["seen"]] == [1, 2] and int(runs["hooked"].iteration) == 2
    for it, row in runs["seen"]:
        assert int(row["iteration"]) == it and row["compile_s"] > 0 and row["elapsed_s"] > row["compile_s"]
        assert float(row["env_steps"]) == 5 * 150
    m = checkpoint.make_manager(os.path.join(runs["h"], "checkpoints"), every=1, keep=2)
    assert m.all_steps() == [1, 2]
    # the hooked run's first two iterations are the straight run's (the hook changes nothing it does not stop)
    rows = list(csv.DictReader(open(os.path.join(runs["b"], "progress.csv"))))[:2]
    assert [float(r["return_mean"]) for r in rows] == [float(row["return_mean"]) for _, row in runs["seen"]]


def test_time_limit_stops_cleanly(runs):
    assert int(runs["stopped"].iteration) == 0
    m = checkpoint.make_manager(os.path.join(runs["c"], "checkpoints"), every=1, keep=2)
    assert m.all_steps() == [0]


def test_writes_logs_config_checkpoints(runs):
    a = runs["a"]
    assert int(runs["first"].iteration) == 2
    cfg = json.load(open(os.path.join(a, "config.json")))
    assert cfg["preset"] == "residual" and cfg["ars"]["num_directions"] == 2 and cfg["episode_steps"] == 150
    assert cfg["env"]["tasks"] == [[0.0, 0.0, 0.0]] and cfg["param_count"] == 9222 and cfg["resumed_from"] == 2
    assert cfg["env"]["stack"]["sim"]["scene"] == "assets/go1/scene.xml"
    rows = list(csv.DictReader(open(os.path.join(a, "progress.csv"))))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    for r in rows:
        assert np.isfinite(float(r["return_mean"])) and float(r["episodes"]) == 5
        assert float(r["env_steps"]) == 5 * 150 and float(r["env_steps_per_s"]) > 0
    assert any(f.startswith("events.out.tfevents") for f in os.listdir(os.path.join(a, "tb")))
    m = checkpoint.make_manager(os.path.join(a, "checkpoints"), every=1, keep=2)
    assert m.all_steps() == [2, 3]


def test_resume_continues_exactly(runs):
    assert int(runs["resumed"].iteration) == int(runs["straight"].iteration) == 3
    for x, y in zip(_np(runs["resumed"]), _np(runs["straight"])):
        np.testing.assert_array_equal(x, y)
    ra = list(csv.DictReader(open(os.path.join(runs["a"], "progress.csv"))))
    rb = list(csv.DictReader(open(os.path.join(runs["b"], "progress.csv"))))
    assert [r["return_mean"] for r in ra] == [r["return_mean"] for r in rb]


def test_resume_with_other_config_is_refused(runs, capsys):
    a = runs["a"]
    ck = os.path.join(a, "checkpoints")
    before = sorted(os.listdir(ck))
    bad = [x if x != "ars.num_directions=2" else "ars.num_directions=3" for x in TINY]
    with pytest.raises(SystemExit, match="ars.num_directions"):
        train.main(bad + ["--out", a, "--iterations", "4", "--resume"])
    with pytest.raises(SystemExit) as e:  # existing checkpoints without --resume
        train.main(TINY + ["--out", a, "--iterations", "4"])
    assert e.value.code == 2 and "--resume" in capsys.readouterr().err
    assert sorted(os.listdir(ck)) == before


def test_resume_of_a_finished_run_says_so_before_compiling(runs, capsys, monkeypatch):
    """--resume of a run already at (or past) --iterations: one line, the restored state, nothing compiled or
    written."""
    a = runs["a"]
    before = {f: open(os.path.join(a, f), "rb").read() for f in ("config.json", "progress.csv")}

    def no_compile(*args, **kw):
        raise AssertionError("compiled an iteration")

    monkeypatch.setattr(train.ars, "make_iteration", no_compile)
    capsys.readouterr()
    for iterations in ("3", "2"):
        state = train.main(TINY + ["--out", a, "--iterations", iterations, "--resume"])
        assert int(state.iteration) == 3
        out = capsys.readouterr().out
        assert f"is already at iteration 3 (--iterations {iterations}): nothing to train" in out, out
    for x, y in zip(_np(state), _np(runs["resumed"])):
        np.testing.assert_array_equal(x, y)
    assert {f: open(os.path.join(a, f), "rb").read() for f in before} == before


@pytest.mark.parametrize("item, field", [("ars.num_dirs=3", "num_dirs"), ("env.nope=1", "nope"),
                                         ("env.stack.wbc.qp_iters=3", "qp_iters"),
                                         ("ars.top_directions=9", "top_directions"),
                                         ("env.init_height=5", "init_height"), ("tasks=1", "env.FIELD")])
def test_bad_set_names_the_field(tmp_path, capsys, item, field):
    with pytest.raises(SystemExit) as e:
        train.main(["--out", str(tmp_path / "x"), "--set", item])
    assert e.value.code == 2 and field in capsys.readouterr().err


def test_bad_time_limit(tmp_path, capsys):
    with pytest.raises(SystemExit):
        train.main(["--out", str(tmp_path / "x"), "--time-limit", "0"])
    assert "--time-limit = 0.0: must be > 0" in capsys.readouterr().err


def test_controller_only_refused(tmp_path, capsys):
    with pytest.raises(SystemExit):
        train.main(["--out", str(tmp_path / "x"), "--preset", "controller_only"])
    assert "evaluation only" in capsys.readouterr().err


def test_help():
    r = subprocess.run([sys.executable, "-m", "mjx_jump.train", "--help"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0
    for opt in ("--preset", "--seed", "--out", "--iterations", "--resume", "--size", "--set", "--checkpoint-every"):
        assert opt in r.stdout


def _restore(run_dir, step):
    import jax.numpy as jnp
    from mjx_jump import ars, policy
    m = checkpoint.make_manager(os.path.join(run_dir, "checkpoints"), every=1, keep=2)
    cfg = checkpoint.saved_config(m, step)
    like = ars.ARSState(params=jnp.zeros(cfg["param_count"]), normalizer=policy.init_normalizer(cfg["obs_size"]),
                        key=jnp.zeros(2, jnp.uint32), iteration=jnp.zeros((), jnp.int32))
    return checkpoint.restore(m, like, cfg, step), cfg


def _quadratic_evaluate(env, hidden=None):
    """train.make_evaluate's signature and shapes on a noisy quadratic objective instead of the env's episodes: the
    --seeds tests are about the CLI's batching of runs (one vmapped ARS iteration, one directory per seed), which
    test_ars checks on toy objectives too; a batched program of the physics episode would be the suite's largest
    compile for nothing the single-seed runs do not already cover."""
    import jax
    import jax.numpy as jnp
    from mjx_jump import policy
    d = env.observation_size

    def evaluate(pb, norm, keys):
        z = jax.vmap(lambda k: jax.random.normal(k, (4, d)))(keys)
        obs = pb[:, :4 * d].reshape(-1, 4, d) + z
        return -jnp.sum((pb - 0.01) ** 2, -1) + z[:, 0, 0], jax.vmap(policy.batch_stats)(obs)
    return evaluate


@pytest.fixture(scope="module")
def multi(tmp_path_factory):
    """--seeds 0 1 and the --seed 0 run it must equal, both on the quadratic objective."""
    d = tmp_path_factory.mktemp("train_seeds")
    out, ref = str(d / "multi"), str(d / "ref")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(train, "make_evaluate", _quadratic_evaluate)
        both = train.main(TINY + ["--out", out, "--iterations", "2", "--seeds", "0", "1"])
        train.main(TINY + ["--out", ref, "--iterations", "2"])
    return out, both, ref


def test_seeds_batched_equal_separate_runs(multi):
    """--seeds 0 1: one batched program, two complete run directories; s0 is the run --seed 0 makes up to float
    round-off of the batched program."""
    out, both, ref_dir = multi
    assert both.params.shape == (2, 9222) and [int(i) for i in both.iteration] == [2, 2]
    for seed in (0, 1):
        d = os.path.join(out, f"s{seed}")
        cfg = json.load(open(os.path.join(d, "config.json")))
        assert cfg["seed"] == seed and cfg["ars"]["seed"] == seed and cfg["batched_seeds"] == [0, 1]
        assert any(f.startswith("events.out.tfevents") for f in os.listdir(os.path.join(d, "tb")))
        assert [int(r["iteration"]) for r in csv.DictReader(open(os.path.join(d, "progress.csv")))] == [1, 2]
        assert checkpoint.make_manager(os.path.join(d, "checkpoints"), every=1, keep=2).all_steps() == [1, 2]
    got, got_cfg = _restore(os.path.join(out, "s0"), 2)
    ref, ref_cfg = _restore(ref_dir, 2)
    assert got_cfg["ars"] == ref_cfg["ars"] and got_cfg["env"] == ref_cfg["env"]  # --seed 0 --resume accepts it
    np.testing.assert_array_equal(np.asarray(got.key), np.asarray(ref.key))
    np.testing.assert_allclose(np.asarray(got.params), np.asarray(ref.params), rtol=1e-4, atol=1e-5)
    rows = [float(r["return_mean"]) for r in csv.DictReader(open(os.path.join(out, "s0", "progress.csv")))]
    ref_rows = [float(r["return_mean"]) for r in csv.DictReader(open(os.path.join(ref_dir, "progress.csv")))]
    np.testing.assert_allclose(rows[0], ref_rows[0], rtol=1e-5)
    np.testing.assert_allclose(rows[1], ref_rows[1], rtol=2e-3)
    # the two seeds are different runs
    assert not np.allclose(np.asarray(both.params[0]), np.asarray(both.params[1]), atol=1e-3)


def test_seeds_resume_checks_every_seed(runs, multi, tmp_path, capsys):
    """--seeds --resume restores every seed's directory; it refuses seeds stopped at different iterations and a
    directory of another seed, before compiling anything and overwriting nothing."""
    import shutil
    src = multi[0]
    out = tmp_path / "mixed"
    shutil.copytree(os.path.join(src, "s0"), out / "s0")  # iteration 2
    shutil.copytree(os.path.join(src, "s1"), out / "s1")
    shutil.rmtree(out / "s1" / "checkpoints" / "2")  # s1 now at iteration 1
    with pytest.raises(SystemExit, match="different iterations"):
        train.main(TINY + ["--out", str(out), "--iterations", "4", "--seeds", "0", "1", "--resume"])
    with pytest.raises(SystemExit) as e:  # existing checkpoints without --resume
        train.main(TINY + ["--out", str(out), "--iterations", "4", "--seeds", "0", "1"])
    assert e.value.code == 2 and "--resume" in capsys.readouterr().err
    shutil.rmtree(out / "s1")
    shutil.copytree(runs["c"], out / "s1")  # a seed-0 run where seed 1's should be
    with pytest.raises(SystemExit, match="config.ars.seed: checkpoint has 0, now 1"):
        train.main(TINY + ["--out", str(out), "--iterations", "4", "--seeds", "0", "1", "--resume"])
    assert checkpoint.make_manager(str(out / "s0" / "checkpoints"), every=1, keep=2).all_steps() == [1, 2]


def test_seeds_bad_usage(tmp_path, capsys):
    for extra, msg in ((["--seeds", "1", "1"], "each seed at most once"),
                       (["--seed", "0", "--seeds", "1", "2"], "give one of them"),
                       (["--seeds", "1", "--set", "ars.seed=3"], "ars.seed with --seeds")):
        with pytest.raises(SystemExit) as e:
            train.main(["--out", str(tmp_path / "x")] + extra)
        assert e.value.code == 2 and msg in capsys.readouterr().err
    with pytest.raises(ValueError, match="single-seed"):
        train.main(TINY + ["--out", str(tmp_path / "y"), "--seeds", "0", "1"], on_iteration=lambda s, r: False)


def test_hidden_sets_the_mlp_and_a_resume_must_match(tmp_path, capsys):
    """--hidden H: the run's MLP has H hidden units (parameter count, config, checkpoint), the policy it saves
    loads with that size, and a resume with another size is refused before training."""
    from mjx_jump import policy
    out = str(tmp_path / "h8")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(train, "make_evaluate", _quadratic_evaluate)
        state = train.main(TINY + ["--out", out, "--iterations", "1", "--hidden", "8"])
        cfg = json.load(open(os.path.join(out, "config.json")))
        n = policy.param_count(cfg["obs_size"], cfg["act_size"], 8)
        assert cfg["hidden"] == 8 and cfg["param_count"] == n == state.params.shape[-1] < 9222
        ck = checkpoint.load_checkpoint(out)
        assert ck.config["hidden"] == 8 and ck.params.shape == (n,)
        assert policy.apply(ck.params, ck.normalizer, np.zeros(cfg["obs_size"], np.float32), 8).shape == \
            (cfg["act_size"],)
        with pytest.raises(SystemExit, match="hidden"):
            train.main(TINY + ["--out", out, "--iterations", "2", "--resume"])
    with pytest.raises(SystemExit) as e:
        train.main(TINY + ["--out", str(tmp_path / "h0"), "--hidden", "0"])
    assert e.value.code == 2 and "--hidden = 0" in capsys.readouterr().err
