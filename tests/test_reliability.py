"""Crash-safe training (kill -9 and resume, corrupt checkpoints), NaN containment (ARS and env), policy export."""
import contextlib
import csv
import io
import json
import os
import shutil
import signal
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import ars, checkpoint, export, policy
from mjx_jump.config import env_preset

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(__file__))
from test_train_cli import TINY  # noqa: E402

TINY_ENV = {"tasks": ((0.0, 0.0, 0.0),), "gait.stance": 0.1, "gait.swing": 0.1}


def _np_leaves(state):
    return [np.asarray(x) for x in jax.tree.leaves(state)]


def _restore_run(run_dir, step=None):
    m = checkpoint.make_manager(os.path.join(run_dir, "checkpoints"), every=1, keep=2)
    cfg = checkpoint.saved_config(m, step)
    like = ars.ARSState(params=jnp.zeros(cfg["param_count"]), normalizer=policy.init_normalizer(cfg["obs_size"]),
                        key=jnp.zeros(2, jnp.uint32), iteration=jnp.zeros((), jnp.int32))
    return checkpoint.restore(m, like, cfg, step), cfg


def _csv(run_dir):
    with open(os.path.join(run_dir, "progress.csv"), newline="") as f:
        return list(csv.DictReader(f))


def _tree(d):
    return sorted((os.path.relpath(os.path.join(r, f), d), os.path.getsize(os.path.join(r, f)),
                   os.path.getmtime(os.path.join(r, f))) for r, _, fs in os.walk(d) for f in fs)


# The chain's process that dies by SIGKILL mid-save: orbax's atomic commit (the rename of
# <step>.orbax-checkpoint-tmp to <step>) is replaced by a SIGKILL of the process itself when step KILL_STEP is
# committed.
_CHILD = """
import os, signal, sys
from orbax.checkpoint._src.path import atomicity
orig = atomicity.AtomicRenameTemporaryPath.finalize
async def finalize(self):
    if self._final_path.name == os.environ["KILL_STEP"]:
        os.kill(os.getpid(), signal.SIGKILL)
    return await orig(self)
atomicity.AtomicRenameTemporaryPath.finalize = finalize
from mjx_jump import train
train.main(sys.argv[1:])
"""
ITERATIONS = 6  # room for the chain's three interruptions (each lands after 1 or 2 iterations) and a final resume


def _signal_at_first_iteration(argv, sig):
    """train.main(argv) in this process, sending it `sig` as its first iteration is logged (from the iteration
    hook, in the main thread where Python takes signals, as a terminal or a scheduler would deliver it). Returns
    (exit code, that iteration, stderr)."""
    from mjx_jump import train
    logged = []

    def hook(state, row):
        if not logged:
            logged.append(int(state.iteration))
            os.kill(os.getpid(), sig)
        return False

    err = io.StringIO()
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal, not an ignored job's
    try:
        with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as e:
            train.main(argv, on_iteration=hook)
    finally:
        signal.signal(signal.SIGINT, old_int)
    return e.value.code, logged[0], err.getvalue()


# ------------------------------------------------------------------------------------------- kill -9, signals, resume
@pytest.fixture(scope="module")
def killed(tmp_path_factory, shared_train_iteration):
    """Tiny training (TINY, checkpoint every iteration) to ITERATIONS: straight, and as one chain of runs on one run
    directory: a process killed with SIGKILL mid-save of checkpoint 2; resumed and stopped by SIGTERM as an
    iteration is logged; resumed and stopped by SIGINT (Ctrl-C) likewise; resumed to the end. The runs that must
    survive their signal run in this process (sharing one traced ARS iteration); the killed one is a process of
    its own, sharing the compilation through the persistent cache of conftest."""
    from mjx_jump import train
    d = tmp_path_factory.mktemp("kill")
    env = {**os.environ, "PYTHONPATH": ROOT, "JAX_PLATFORMS": "cpu",
           "JAX_COMPILATION_CACHE_DIR": jax.config.jax_compilation_cache_dir,
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "1"}
    straight, run = str(d / "straight"), str(d / "killed")
    train_args = TINY + ["--iterations", str(ITERATIONS)]
    kw = dict(cwd=ROOT, env=env, timeout=600, capture_output=True, text=True)
    child = [sys.executable, "-c", _CHILD] + train_args + ["--out", run]

    train.main(train_args + ["--out", straight])
    r1 = subprocess.run(child, **{**kw, "env": {**env, "KILL_STEP": "2"}})
    after_mid_save = {"rc": r1.returncode, "dirs": sorted(os.listdir(os.path.join(run, "checkpoints"))),
                      "csv": [int(x["iteration"]) for x in _csv(run)]}
    stops = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        rc, logged, err = _signal_at_first_iteration(train_args + ["--out", run, "--resume"], sig)
        stops.append({"signal": sig, "rc": rc, "logged": logged, "stderr": err,
                      "steps": checkpoint.make_manager(os.path.join(run, "checkpoints"), every=1,
                                                       keep=2).all_steps()})
    log_end = io.StringIO()
    with contextlib.redirect_stdout(log_end):
        train.main(train_args + ["--out", run, "--resume"])
    return {"straight": straight, "run": run, "after_mid_save": after_mid_save, "stops": stops,
            "log_end": log_end.getvalue()}


def test_sigterm_and_sigint_save_exit_nonzero_with_one_line(killed):
    for s in killed["stops"]:
        assert s["rc"] == 128 + s["signal"], s
        assert "Traceback" not in s["stderr"], s["stderr"][-3000:]
        last = s["stderr"].strip().splitlines()[-1]
        it = s["steps"][-1]
        assert last.startswith(f"[train] stopped by {s['signal'].name} after iteration {it}; checkpoint saved"), last
        assert "--resume continues" in last
        assert it in (s["logged"], s["logged"] + 1), s  # the iteration in hand was finished or not begun


def test_kill_mid_save_leaves_previous_checkpoint(killed):
    a = killed["after_mid_save"]
    assert a["rc"] == -signal.SIGKILL
    # the half-written checkpoint 2 is only orbax's temporary directory; 1 is the latest: one iteration lost
    assert a["dirs"] == ["1", "2.orbax-checkpoint-tmp"], a["dirs"]
    assert a["csv"] == [1, 2]
    # resumed from 1: the first iteration logged after the resume is 2
    assert killed["stops"][0]["logged"] == 2
    # each resume continues from the checkpoint the stop before it saved
    assert killed["stops"][1]["logged"] == killed["stops"][0]["steps"][-1] + 1
    k = killed["stops"][1]["steps"][-1]  # the last resume continues from the SIGINT stop's checkpoint
    assert f"iterations {k} -> {ITERATIONS}" in killed["log_end"], killed["log_end"]


def test_kill_signals_and_resume_are_bit_identical(killed):
    got, cfg_got = _restore_run(killed["run"])
    want, cfg_want = _restore_run(killed["straight"])
    assert cfg_got == cfg_want and int(got.iteration) == int(want.iteration) == ITERATIONS
    for x, y in zip(_np_leaves(got), _np_leaves(want)):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)
    ck = os.listdir(os.path.join(killed["run"], "checkpoints"))
    assert sorted(ck) == [str(ITERATIONS - 1), str(ITERATIONS)], ck  # no temporary directory left behind
    rows, ref = _csv(killed["run"]), _csv(killed["straight"])
    # no duplicate or missing iteration
    assert [int(r["iteration"]) for r in rows] == list(range(1, ITERATIONS + 1))
    for k in ("return_mean", "return_max", "return_min", "return_center", "sigma_r", "update_norm", "param_norm"):
        assert [r[k] for r in rows] == [r[k] for r in ref], k
    assert not os.path.exists(os.path.join(killed["run"], "progress.csv.tmp"))


def test_export_trained_run_matches_policy_apply(killed, tmp_path):
    out = str(tmp_path / "policy.npz")
    export.main(["--checkpoint", killed["run"], "--out", out])
    state, cfg = _restore_run(killed["run"])
    pol = export.load_policy(out)
    assert pol.header["training"]["iteration"] == ITERATIONS and pol.header["training"]["preset"] == "residual"
    assert pol.env_config == cfg["env"] and pol.header["normalizer"]["count"] > 0
    obs = np.asarray(jax.random.normal(jax.random.PRNGKey(3), (64, 29))) * 2.0 + np.asarray(state.normalizer.mean)
    want = np.asarray(policy.apply(state.params, state.normalizer, jnp.asarray(obs)))
    assert np.max(np.abs(pol(obs) - want)) <= 1e-6
    old = str(tmp_path / "policy2.npz")
    prev = ITERATIONS - 1
    export.main(["--checkpoint", os.path.join(killed["run"], "checkpoints"), "--out", old, "--step", str(prev)])
    assert export.load_policy(old).header["training"]["iteration"] == prev


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # orbax's loop, after the error
def test_train_refuses_corrupt_checkpoint_and_overwrites_nothing(killed, tmp_path, capsys):
    run = str(tmp_path / "run")
    shutil.copytree(killed["run"], run)
    ck = os.path.join(run, "checkpoints")
    last, prev = str(ITERATIONS), str(ITERATIONS - 1)
    for r, _, fs in os.walk(os.path.join(ck, last, "state", "d")):
        for f in fs:  # truncate the newest checkpoint's array data
            p = os.path.join(r, f)
            os.truncate(p, os.path.getsize(p) // 2)
    before = _tree(run)
    with pytest.raises(SystemExit) as e:
        from mjx_jump import train
        train.main(TINY + ["--out", run, "--iterations", str(ITERATIONS + 1), "--resume"])
    msg = str(e.value.code)
    assert (f"checkpoint {ck}/{last} is corrupt" in msg and f"mv {ck}/{last} {ck}/{last}.corrupt" in msg
            and f"[{prev}]" in msg)
    assert _tree(run) == before
    # as the message says: moved aside, the previous checkpoint is the latest and restores
    os.rename(os.path.join(ck, last), os.path.join(ck, last + ".corrupt"))
    assert int(_restore_run(run)[0].iteration) == ITERATIONS - 1


# ------------------------------------------------------------------------------------------- NaN containment
D, P = 3, 16


def _stats(pb):
    return jax.vmap(policy.batch_stats)(pb[:, None, :D])


def test_nonfinite_returns_and_stats_never_reach_the_update():
    """NaN, +inf and -inf returns (on + and - sides) are replaced by the iteration's worst finite return,
    counted, and the update is finite; non-finite per-rollout statistics are dropped from the normaliser."""
    cfg = ars.ARSConfig(num_directions=6, top_directions=3, step_size=0.05, noise_std=0.1, seed=2)
    bad_vals = jnp.array([jnp.nan, jnp.inf, -jnp.inf, jnp.nan])
    bad_rows = jnp.array([0, 3, 7, 10])  # + side of dirs 0, 3; - side of dirs 1, 4

    def evaluate(pb, norm, keys):
        r = -jnp.sum((pb - 1.0) ** 2, -1)
        r = r.at[bad_rows].set(bad_vals)
        st = _stats(pb)
        st = st.replace(mean=st.mean.at[2, 0].set(jnp.nan), m2=st.m2.at[5, 1].set(jnp.inf),
                        count=st.count.at[8].set(jnp.nan))
        return r, st

    s = ars.init_state(cfg, jnp.zeros(P), D)
    s1, m = ars.make_iteration(cfg, evaluate)(s)
    assert int(m["nonfinite_returns"]) == 4 and int(m["update_skipped"]) == 0
    assert np.all(np.isfinite(np.asarray(s1.params))) and float(m["update_norm"]) > 0
    for k in ("return_mean", "return_max", "return_min", "sigma_r", "param_norm"):
        assert np.isfinite(float(m[k])), k
    # reference: the same update with the bad returns replaced by the minimum finite return
    pert = cfg.noise_std * ars.directions(cfg, s)
    r = np.array(-jnp.sum((jnp.concatenate([s.params + pert, s.params - pert]) - 1.0) ** 2, -1))
    r[np.asarray(bad_rows)] = np.nan
    r = np.where(np.isnan(r), np.nanmin(r), r).astype(np.float32)
    want, _ = ars.v2t_update(cfg, s.params, ars.directions(cfg, s), jnp.asarray(r[:6]), jnp.asarray(r[6:]))
    np.testing.assert_allclose(np.asarray(s1.params), np.asarray(want), rtol=1e-5, atol=1e-6)
    # 12 perturbed rollouts with one observation each, 3 with non-finite statistics: 9 merged
    assert float(s1.normalizer.count) == 9
    assert np.all(np.isfinite(np.asarray(s1.normalizer.mean))) and np.all(np.isfinite(np.asarray(s1.normalizer.m2)))


def test_overflowing_update_is_skipped():
    """Finite but huge returns whose differences overflow float32: the update is non-finite, theta is kept."""
    cfg = ars.ARSConfig(num_directions=2, top_directions=2, seed=0, eval_center=False)

    def evaluate(pb, norm, keys):
        return jnp.array([3e38, -3e38, -3e38, 3e38], jnp.float32), _stats(pb)

    s = ars.init_state(cfg, jnp.ones(P), D)
    s1, m = ars.make_iteration(cfg, evaluate)(s)
    np.testing.assert_array_equal(np.asarray(s1.params), np.ones(P, np.float32))
    assert int(m["update_skipped"]) == 1 and float(m["update_norm"]) == 0.0


def test_nan_observation_in_rollout_drops_its_statistics():
    """A rollout whose (unsanitised) observations contain NaN gets non-finite Welford statistics
    (policy.add_sample); the merge ignores that rollout only."""
    cfg = ars.ARSConfig(num_directions=2, top_directions=1, seed=0, eval_center=False)

    def evaluate(pb, norm, keys):
        def one(p):
            obs = jnp.stack([p[:D], p[:D] + 1.0, jnp.where(p[0] > 1e9, 0.0, jnp.nan) * p[:D]])  # NaN: row 3
            st = jax.lax.fori_loop(0, 3, lambda i, st: policy.add_sample(st, obs[i]), policy.init_normalizer(D))
            return st
        st = jax.vmap(one)(pb)
        clean = jax.vmap(lambda p: policy.batch_stats(jnp.stack([p[:D], p[:D] + 1.0])))(pb)
        st = jax.tree.map(lambda a, b: a.at[1:].set(b[1:]), st, clean)  # only rollout 0 saw the NaN
        return -jnp.sum(pb ** 2, -1), st

    s = ars.init_state(cfg, jnp.zeros(P), D)
    s1, _ = ars.make_iteration(cfg, evaluate)(s)
    assert float(s1.normalizer.count) == 3 * 2 and np.all(np.isfinite(np.asarray(s1.normalizer.mean)))


@pytest.fixture(scope="module")
def env_steps():
    """Two env steps per case (vmapped, one compile): clean / NaN qvel state, zero / NaN / inf / ones action."""
    from mjx_jump.env import TERM_REASONS, make_env
    env = make_env("residual", **TINY_ENV)
    s0 = jax.jit(env.reset)(jax.random.PRNGKey(0))
    bad = s0.replace(stack=s0.stack.replace(data=s0.stack.data.replace(qvel=s0.stack.data.qvel.at[2].set(jnp.nan))))
    nan, inf = jnp.full(6, jnp.nan), jnp.full(6, jnp.inf)
    cases = {"zero": (s0, jnp.zeros(6)), "nan_action": (s0, nan), "inf_action": (s0, inf),
             "ones": (s0, jnp.ones(6)), "nan_state": (bad, jnp.zeros(6)), "nan_state_inf_action": (bad, -inf)}
    states = jax.tree.map(lambda *x: jnp.stack(x), *[c[0] for c in cases.values()])
    actions = jnp.stack([c[1] for c in cases.values()])

    def two(s, a):  # one traced step (scan), for a short compile
        def body(t, _):
            t = env.step(t, a)
            return t, {"done": t.done, "reward": t.reward, "obs": t.obs, "reason": t.info.term_reason,
                       "nonfinite": t.metrics["nonfinite"], "term_step": t.info.term_step,
                       "resets": t.info.nonfinite_resets, "nan_actions": t.info.nan_actions,
                       "state_finite": jnp.all(jnp.isfinite(t.stack.data.qpos)) & jnp.all(jnp.isfinite(t.stack.data.qvel))
                       & jnp.all(jnp.isfinite(t.stack.est.x))}
        return jax.lax.scan(body, s, None, length=2)[1]

    out = jax.tree.map(np.asarray, jax.jit(jax.vmap(two))(states, actions))  # leaves (case, step, ...)
    return {name: tuple(jax.tree.map(lambda x: x[i, t], out) for t in (0, 1))
            for i, name in enumerate(cases)}, TERM_REASONS


def test_env_nonfinite_state_terminates_with_zero_reward(env_steps):
    res, reasons = env_steps
    for name in ("nan_state", "nan_state_inf_action"):
        s1, s2 = res[name]
        assert s1["done"] == 1 and reasons[int(s1["reason"])] == "nonfinite" and s1["term_step"] == 0, name
        assert s1["reward"] == 0 and s2["reward"] == 0 and s2["done"] == 1 and s1["nonfinite"] == 1, name
        assert reasons[int(s2["reason"])] == "nonfinite" and s2["term_step"] == 0  # latched
        assert np.all(np.isfinite(s1["obs"])) and np.all(np.isfinite(s2["obs"])), name
        # contained: the state is reset to a finite standing pose at once, and stays finite (one reset counted)
        assert s1["state_finite"] and s2["state_finite"] and s1["resets"] == 1 and s2["resets"] == 1, name
    s1, s2 = res["zero"]
    assert s1["resets"] == 0 and s2["resets"] == 0 and s1["state_finite"]
    assert s1["done"] == 0 and s2["done"] == 0 and s1["reward"] != 0 and s1["nonfinite"] == 0


def test_env_nonfinite_actions_are_sanitised(env_steps):
    """NaN action entries act as 0, +-inf as +-1 (clipped first): the step equals the finite one exactly."""
    res, _ = env_steps
    for bad, ref in (("nan_action", "zero"), ("inf_action", "ones")):
        for t in (0, 1):
            for k, v in res[bad][t].items():
                if k != "nan_actions":
                    np.testing.assert_array_equal(v, res[ref][t][k], err_msg=f"{bad} step {t}: {k}")
        assert res[bad][0]["done"] == 0 and np.all(np.isfinite(res[bad][1]["obs"]))


def test_env_counts_nan_actions(env_steps):
    """Sanitised (NaN) actions are counted per step in info.nan_actions; +-inf is clipped, not sanitised."""
    res, _ = env_steps
    assert [int(res["nan_action"][t]["nan_actions"]) for t in (0, 1)] == [1, 2]
    for name in ("zero", "inf_action", "ones", "nan_state"):
        assert [int(res[name][t]["nan_actions"]) for t in (0, 1)] == [0, 0], name


@pytest.mark.parametrize("preset,size", [("residual", 6), ("e2e", 12)])
def test_env_step_checks_the_action_shape(preset, size):
    """A wrong action shape is refused when the step is traced, naming `action` and the expected shape (a () or
    (1,) action used to be broadcast to every component)."""
    from mjx_jump.env import make_env
    env = make_env(preset, **TINY_ENV)
    s = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    for shape in ((), (1,), (size + 1,), (2, size)):
        with pytest.raises(ValueError, match=rf"action must have shape \({size},\)") as e:
            jax.eval_shape(env.step, s, jnp.zeros(shape))
        assert f"got shape {shape}" in str(e.value)


# ------------------------------------------------------------------------------------------- policy export
def _random_policy(key=0, count=True, hidden=policy.HIDDEN):
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(key), 3)
    flat = policy.init_params(k1, 29, 6, hidden)
    n_out = 7 * 6
    flat = flat.at[-n_out:].set(0.05 * jax.random.normal(k2, (n_out,)))  # non-zero output layer
    norm = policy.init_normalizer(29)
    if count:
        obs = jax.random.normal(k3, (500, 29)) * jnp.linspace(0.001, 3.0, 29) + jnp.linspace(-2.0, 2.0, 29)
        norm = policy.update(norm, policy.batch_stats(obs))
    env_cfg = json.loads(json.dumps(__import__("mjx_jump.config", fromlist=["to_json"]).to_json(
        env_preset("residual", **TINY_ENV))))
    return flat, norm, env_cfg


@pytest.mark.parametrize("count,hidden", [(True, policy.HIDDEN), (False, policy.HIDDEN), (True, 8)])
def test_export_load_identical_actions(tmp_path, count, hidden):
    """The exported file acts as policy.apply, for the paper's width and a small one (train --hidden)."""
    flat, norm, env_cfg = _random_policy(count=count, hidden=hidden)
    path = export.export_policy(str(tmp_path / "p.npz"), flat, norm, env_cfg, {"preset": "residual", "seed": 0},
                                hidden)
    assert sorted(os.listdir(tmp_path)) == ["p.npz"]
    pol = export.load_policy(path)
    obs = np.asarray(jax.random.normal(jax.random.PRNGKey(5), (256, 29))) * 4.0
    want = np.asarray(policy.apply(flat, norm, jnp.asarray(obs), hidden))
    got = pol(obs)
    assert got.shape == (256, 6) and got.dtype == np.float32 and np.max(np.abs(got - want)) <= 1e-6
    assert np.max(np.abs(pol(obs[0]) - want[0])) <= 1e-6  # unbatched
    h = pol.header
    assert h["format"] == export.FORMAT and h["version"] == export.VERSION and h["hidden"] == hidden
    assert h["obs_names"][:3] == ["rel_x", "rel_y", "height"] and len(h["obs_names"]) == 29
    assert h["action_names"] == ["acc_x", "acc_y", "acc_z", "yaw_acc", "roll", "pitch"]
    assert h["action"]["scale"] == list(env_cfg["action_scale"]) and pol.env_config == env_cfg
    np.testing.assert_allclose(pol.residual(obs), np.clip(want, -1, 1) * np.asarray(env_cfg["action_scale"]),
                               atol=1e-5)
    with pytest.raises(ValueError, match=r"\(\.\.\., 29\)"):
        pol(obs[:, :28])


def test_loader_needs_only_numpy_and_export_py(tmp_path):
    """A copy of export.py alone, in a process where importing jax, flax or mjx_jump fails."""
    flat, norm, env_cfg = _random_policy(key=1)
    path = export.export_policy(str(tmp_path / "p.npz"), flat, norm, env_cfg, {})
    obs = np.asarray(jax.random.normal(jax.random.PRNGKey(6), (32, 29)))
    np.save(tmp_path / "obs.npy", obs)
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(os.path.join(ROOT, "mjx_jump", "export.py"), lone / "export.py")
    code = ("import sys, importlib.abc\n"
            "class Block(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] in ('jax', 'jaxlib', 'flax', 'mjx_jump', 'orbax'):\n"
            "            raise ImportError('blocked: ' + name)\n"
            "sys.meta_path.insert(0, Block())\n"
            f"sys.path[:] = [{str(lone)!r}] + [p for p in sys.path if 'site-packages' in p or 'lib/python' in p]\n"
            "import numpy as np, export\n"
            "assert export.__file__.startswith(sys.path[0]), export.__file__\n"
            "pol = export.load_policy(sys.argv[1])\n"
            "np.save(sys.argv[3], pol(np.load(sys.argv[2])))\n"
            "assert not any(m.split('.')[0] in ('jax', 'flax', 'mjx_jump') for m in sys.modules)\n")
    out = tmp_path / "act.npy"
    r = subprocess.run([sys.executable, "-I", "-c", code, path, str(tmp_path / "obs.npy"), str(out)],
                       cwd=str(lone), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    want = np.asarray(policy.apply(flat, norm, jnp.asarray(obs)))
    assert np.max(np.abs(np.load(out) - want)) <= 1e-6


def _rewrite(src, dst, header=None, drop=(), raw_header=None, **arrays):
    with np.load(src) as z:
        files = {k: z[k] for k in z.files}
    if raw_header is not None:
        files["header"] = np.frombuffer(raw_header, np.uint8)
    if header is not None:
        h = json.loads(files["header"].tobytes())
        header(h)
        files["header"] = np.frombuffer(json.dumps(h).encode(), np.uint8)
    for k in drop:
        files.pop(k)
    files.update(arrays)
    np.savez(dst, **files)
    return dst


@pytest.mark.parametrize("edit, match", [
    (dict(header=lambda h: h.update(format="other.policy")), "format 'other.policy' is not 'mjx_jump.policy'"),
    (dict(header=lambda h: h.update(version=export.VERSION + 1)), "newer exporter"),
    (dict(header=lambda h: h.update(version=0)), "version 0 does not exist"),
    (dict(header=lambda h: h.update(version="1")), "not an integer"),
    (dict(header=lambda h: h.pop("env_config")), "lacks 'env_config'"),
    (dict(header=lambda h: h.update(activation="relu")), "only 'tanh'"),
    (dict(drop=("header",)), "no 'header' entry"),
    (dict(drop=("w2",)), r"missing arrays \['w2'\]"),
    (dict(w1=np.zeros((28, 256), np.float32)), r"'w1' is float32\[28, 256\]"),
    (dict(b2=np.zeros(6, np.float64)), "'b2' is float64"),
    (dict(obs_mean=np.full(29, np.nan, np.float32)), "'obs_mean' has non-finite"),
    (dict(header=lambda h: h["action"].update(scale=[1.0])), "action.scale"),
    (dict(raw_header=b"\xff{"), "not valid UTF-8 JSON"),
])
def test_loader_rejects_bad_files(tmp_path, edit, match):
    flat, norm, env_cfg = _random_policy(key=2)
    src = export.export_policy(str(tmp_path / "p.npz"), flat, norm, env_cfg, {})
    dst = _rewrite(src, str(tmp_path / "bad.npz"), **edit)
    with pytest.raises(export.PolicyFormatError, match=match):
        export.load_policy(dst)


def test_loader_rejects_non_npz_and_cli_errors(tmp_path, capsys):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(export.PolicyFormatError, match="not a readable .npz"):
        export.load_policy(str(junk))
    with pytest.raises(SystemExit, match="no such run directory"):
        export.main(["--checkpoint", str(tmp_path / "nope"), "--out", str(tmp_path / "p.npz")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="no checkpoint"):
        export.main(["--checkpoint", str(tmp_path / "empty"), "--out", str(tmp_path / "p.npz")])
    assert not os.path.exists(tmp_path / "p.npz")


def test_committed_residual_checkpoint_restores_and_matches_its_export(tmp_path):
    """The trained residual run under experiments/results/residual (issue 4) restores, is the run its evaluation
    table describes, and its committed policy.npz gives the checkpoint's actions."""
    src = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments", "results",
                       "residual")
    run = str(tmp_path / "residual")
    shutil.copytree(src, run)  # restore from a copy: nothing may touch the committed files
    state, cfg = _restore_run(run)
    with open(os.path.join(src, "success.json")) as f:
        table = json.load(f)
    assert int(state.iteration) == table["checkpoint"]["step"] == 17
    assert cfg["preset"] == "residual" and table["preset"] == "residual"
    with open(os.path.join(src, "config.json")) as f:
        assert json.load(f)["env"] == cfg["env"]
    pol = export.load_policy(os.path.join(src, "policy.npz"))
    assert pol.header["training"]["iteration"] == 17 and pol.env_config == cfg["env"]
    assert np.linalg.norm(pol.w2) > 0.0  # trained: the zero-initialised output layer moved
    obs = np.asarray(jax.random.normal(jax.random.PRNGKey(5), (64, 29))) * 2.0 + np.asarray(state.normalizer.mean)
    want = np.asarray(policy.apply(state.params, state.normalizer, jnp.asarray(obs)))
    assert np.max(np.abs(pol(obs) - want)) <= 1e-6
    for column in ("controller+policy", "controller_only"):
        assert all(r["trial_success_rate"] == 1.0 and r["trials"] >= 100 for r in table["results"][column].values())
