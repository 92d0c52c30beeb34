"""Sim2sim: the control/finish split of the env step, native MuJoCo (C engine) as the plant, the CLI."""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import evaluate, sim2sim
from mjx_jump.rollout import episode, zero_actor
from mjx_jump.env import make_env

FAST_COMPILE = True  # short runs: compile time dominates (conftest._fast_compile)

SHORT = {"gait.stance": 0.1, "gait.swing": 0.1, "tasks": ((0.0, 0.0, 0.0),)}  # 150 steps, one in-place jump
N, STEPS = 2, 50


@pytest.fixture(scope="module")
def short_env():
    return make_env("controller_only", **SHORT)


@pytest.fixture(scope="module")
def starts(short_env):
    keys = np.asarray(evaluate.trial_keys(0, N))
    tasks = np.zeros((N, 1, 3), np.float32)
    return keys, tasks, jax.jit(jax.vmap(short_env.reset))(jnp.asarray(keys), jnp.asarray(tasks))


@pytest.fixture(scope="module")
def mjx_trace(short_env, starts):
    """The first STEPS steps of rollout.episode on MJX from the `starts` keys, zero actions (one jit of the scan):
    the final state, the folded return and, per step, the step counter and qpos before and after, the action and
    the reward (arrays (N, STEPS, ...))."""
    keys, tasks, _ = starts

    def one(key, task):
        fold = (jnp.zeros(()), lambda ret, t: ret + t.next.reward)
        return episode(short_env, zero_actor(short_env), key, task, length=STEPS, fold=fold,
                       collect=lambda t: (t.state.stack.step, t.next.stack.step, t.state.stack.data.qpos,
                                          t.next.stack.data.qpos, t.action, t.next.reward))

    s, ret, ys = jax.jit(jax.vmap(one))(jnp.asarray(keys), jnp.asarray(tasks))
    return s, np.asarray(ret), tuple(np.asarray(y) for y in ys)


def test_native_tracks_mjx(short_env, starts, mjx_trace):
    """The C engine with the scene's solver follows the MJX rollout closely over the first 50 steps (0.1 s).

    (env.step is `finish(control(s, a), advance(...))`. Jitted separately the pieces agree with env.step only to
    about one ulp: XLA fuses across jit boundaries differently.)

    They differ at all because the plants differ in detail: float64 C against float32 MJX, and one Newton iteration
    with a few line-search steps is not converged, so the two implementations' iterates (C's exact line search and
    its choice between the warm start and the unconstrained acceleration, MJX's fixed-count search) differ in the
    joint velocities from the first contact step on; the closed loop then keeps them close (BENCHMARKS.md, "MJX
    against the C engine on one rollout", has the measured gaps)."""
    keys, tasks, _ = starts
    m = sim2sim.native_model(short_env.cfg, "native")
    s, ret, (qn, vn) = sim2sim.native_rollout(short_env, m, keys, tasks, steps=STEPS, trace=True)
    qm = np.swapaxes(mjx_trace[2][3], 0, 1)  # the episode's qpos after each step, (STEPS, N, 19)
    assert qn.shape == qm.shape == (STEPS, N, 19)
    assert np.abs(qn[:, :, 0:3] - qm[:, :, 0:3]).max() < 2e-3  # base position, m
    assert np.abs(qn[:, :, 7:] - qm[:, :, 7:]).max() < 2e-2  # joint angles, rad
    assert np.abs(qn[:, :, 3:7] - qm[:, :, 3:7]).max() < 5e-3  # base quaternion
    assert np.all(np.asarray(s.done) == 0)
    # The env's own state after the native rollout is the plant's (cast to float32).
    np.testing.assert_array_equal(np.asarray(s.stack.data.qpos), qn[-1].astype(np.float32))


def test_episode_loop_is_env_step(short_env, starts, mjx_trace):
    """rollout.episode: `collect` sees the state before and after each env.step and the action, `fold` carries the
    return, the states chain step by step from env.reset. That the trajectory is env.step's physics is checked by
    test_native_tracks_mjx (the same controller on the C engine follows it closely)."""
    _, _, s0 = starts
    s, ret, (k_before, k_after, before, after, act, rew) = mjx_trace
    np.testing.assert_array_equal(k_before, np.broadcast_to(np.arange(STEPS), (N, STEPS)))
    np.testing.assert_array_equal(k_after, k_before + 1)
    np.testing.assert_allclose(before[:, 0], np.asarray(s0.stack.data.qpos), atol=1e-6)
    np.testing.assert_array_equal(before[:, 1:], after[:, :-1])
    np.testing.assert_array_equal(np.asarray(s.stack.data.qpos), after[:, -1])
    assert np.abs(after[:, -1] - before[:, 0]).max() > 1e-3  # the states move
    assert act.shape == (N, STEPS, short_env.action_size) and not act.any()
    assert rew.shape == (N, STEPS) and np.all(np.isfinite(rew)) and np.abs(rew).sum() > 0
    np.testing.assert_allclose(ret, rew.sum(axis=1), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(s.reward), rew[:, -1])


def test_native_model_solver_override(short_env):
    import mujoco
    m = sim2sim.native_model(short_env.cfg, "native_accurate")
    assert (m.opt.iterations, m.opt.ls_iterations, m.opt.cone) == (100, 50, mujoco.mjtCone.mjCONE_ELLIPTIC)
    m0 = sim2sim.native_model(short_env.cfg, "native")
    assert (m0.opt.iterations, m0.opt.ls_iterations, m0.opt.cone) == (1, 5, mujoco.mjtCone.mjCONE_PYRAMIDAL)
    env_acc = sim2sim.physics_env(short_env, "mjx_accurate")
    assert env_acc.cfg.stack.sim.cone == "elliptic" and env_acc.cfg.stack.sim.solver_iterations == 4
    with pytest.raises(evaluate.ConfigError):
        sim2sim.native_model(make_env("controller_only", **SHORT, **{"stack.randomization.push_velocity": 0.5}).cfg)


def test_cli_native_end_to_end(tmp_path, short_env):
    out = tmp_path / "s2s"
    report = sim2sim.main(["--preset", "controller_only", "--tasks", "in_place", "--trials", "2", "--jumps-per-trial",
                           "1", "--physics", "native", "--set", "env.gait.stance=0.1", "env.gait.swing=0.1", "--out", str(out), "--quiet"])
    r = report["results"]["native"]["controller_only"]["in_place"]
    assert r["trials"] == 2 and 0.0 <= r["trial_success_rate"] <= 1.0
    saved = json.loads((out / "sim2sim.json").read_text())
    assert saved["physics"] == ["native"] and saved["timing"]["native"]["env_steps_per_s"] > 0
    md = (out / "sim2sim.md").read_text()
    assert "MuJoCo C (scene solver)" in md and "| in_place |" in md


def _split(report, physics):
    r = {**report, "physics": list(physics), "timing": {k: report["timing"][k] for k in physics},
         "results": {k: report["results"][k] for k in physics},
         "physics_descriptions": {k: report["physics_descriptions"][k] for k in physics}}
    return r


def test_merge_joins_columns_of_the_same_evaluation(tmp_path, capsys):
    """--merge: MJX columns from one machine and native ones from another in one table; refuses reports of
    different evaluations or with a physics setting twice, naming the field."""
    src = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments", "results",
                       "sim2sim_cpu_20", "sim2sim.json")
    full = json.load(open(src))
    a, b = _split(full, ["mjx", "mjx_accurate"]), _split(full, ["native", "native_accurate"])
    b = {**b, "device": "another machine", "command": "python -m mjx_jump.sim2sim --physics native ..."}
    for name, r in (("a", a), ("b", b)):
        (tmp_path / f"{name}.json").write_text(json.dumps(r))
    out = tmp_path / "merged"
    merged = sim2sim.main(["--merge", str(tmp_path / "a.json"), str(tmp_path / "b.json"), "--out", str(out),
                           "--quiet"])
    assert merged["physics"] == ["mjx", "mjx_accurate", "native", "native_accurate"]
    assert merged["results"] == full["results"] and merged["timing"] == full["timing"]
    assert merged["device"] == f"{full['device']}, another machine" and len(merged["merged_from"]) == 2
    md = (out / "sim2sim.md").read_text()
    for title in ("MJX (scene solver)", "MJX accurate solver", "MuJoCo C (scene solver)", "MuJoCo C accurate solver"):
        assert title in md
    (tmp_path / "c.json").write_text(json.dumps({**b, "trials": b["trials"] + 1}))
    with pytest.raises(SystemExit):
        sim2sim.main(["--merge", str(tmp_path / "a.json"), str(tmp_path / "c.json"), "--out", str(out), "--quiet"])
    assert "differs from report 0 in 'trials'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sim2sim.main(["--merge", str(tmp_path / "a.json"), str(tmp_path / "a.json"), "--out", str(out), "--quiet"])
    assert "appear in more than one report" in capsys.readouterr().err


def test_merge_takes_an_evaluate_table_as_the_mjx_column(tmp_path, capsys):
    """A plain `python -m mjx_jump.evaluate` table (the committed GPU Table 1 of the residual) is the `mjx` column
    beside native columns of the same evaluation (the committed CPU run); a robustness report is refused."""
    res = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments", "results")
    ev = os.path.join(res, "residual", "success.json")
    merged = sim2sim.main(["--merge", ev, os.path.join(res, "sim2sim_native_100", "sim2sim.json"),
                           "--out", str(tmp_path / "m"), "--quiet"])
    assert merged["physics"] == ["mjx", "native", "native_accurate"]
    assert merged["results"]["mjx"] == json.load(open(ev))["results"]
    assert merged["timing"]["mjx"]["env_steps_per_s"] > 0 and "H100" in merged["timing"]["mjx"]["device"]
    with pytest.raises(SystemExit):
        sim2sim.main(["--merge", ev, os.path.join(res, "robustness.json"), "--out", str(tmp_path / "r"), "--quiet"])
    assert "robustness reports" in capsys.readouterr().err
