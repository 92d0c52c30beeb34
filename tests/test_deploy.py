"""Deploy: the single-robot step against the batched env, the bundle, the safe fallbacks, the CLI."""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import export, policy, robot
from mjx_jump.checkpoint import load_checkpoint
from mjx_jump.config import from_json
from mjx_jump.deploy import DeployController, JumpQueue, Sensors, compile_counter, safe_command
from mjx_jump.deploy.__main__ import main as deploy_main
from mjx_jump.deploy.step import nominal
from mjx_jump.env import JumpEnv
from mjx_jump.export import BundleError

RUN = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments", "results",
                   "residual_plus")
STEPS = 300  # the first jump's stance (250 steps) and lift-off into the flight


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    return export.export_bundle_from_checkpoint(RUN, str(tmp_path_factory.mktemp("deploy") / "B"))


@pytest.fixture(scope="module")
def ckpt():
    return load_checkpoint(RUN)


@pytest.fixture(scope="module")
def ctrl(bundle):
    return DeployController(bundle)


def _env_trace(ckpt, batched=False):
    """The env's control path (JumpEnv.control) on MJX with the committed policy, STEPS steps from PRNGKey(3): per
    step what it read (IMU, encoders, foot contact) and the motor command it produced. batched: through jax.vmap
    over one env, as the batched env runs it."""
    env = JumpEnv(nominal(from_json(ckpt.config["env"])))
    params, norm, hidden = ckpt.params, ckpt.normalizer, ckpt.config["hidden"]
    st = env.stack

    def control(s):
        touching = st.foot_contact(s.stack)
        p = env.control(s, policy.apply(params, norm, s.obs, hidden))
        d = p.state.stack.data
        w = p.act.wbc
        return p, (d.sensordata, d.qpos, d.qvel, touching, w.q_des, w.qd_des, w.tau_ff, p.act.tau)

    # Control and physics jitted apart, as a robot loop runs them (one jit of both rounds differently: XLA fuses
    # across the boundary).
    if batched:
        vcontrol = jax.jit(jax.vmap(control))
        control = lambda s: jax.tree.map(lambda x: x[0], vcontrol(jax.tree.map(lambda x: x[None], s)))
    else:
        control = jax.jit(control)
    physics = jax.jit(lambda p: env.finish(p, env.advance(p)))
    s = jax.jit(env.reset)(jax.random.PRNGKey(3))
    qpos0 = np.asarray(s.stack.data.qpos)
    recs = []
    for _ in range(STEPS):
        p, rec = control(s)
        s = physics(p)
        recs.append([np.asarray(x) for x in rec])
    cols = [np.stack(c) for c in zip(*recs)]
    return env, qpos0, dict(zip(("sd", "qpos", "qvel", "touching", "q_des", "qd_des", "tau_ff", "tau"), cols))


@pytest.fixture(scope="module")
def trace(ckpt):
    """The batched env's control path (jax.vmap over one env) in float64: the reference both the float64 step and
    the deployed float32 step are compared with (one recording, one set of compiles)."""
    with jax.enable_x64(True):
        return _env_trace(ckpt, batched=True)


def _sensors(env, tr, k, base=True):
    st = env.stack
    sd = tr["sd"][k]
    b = np.concatenate([tr["qpos"][k, 0:3], tr["qvel"][k, 0:3]]) if base else None
    return Sensors(quat=sd[st.s_quat], gyro=sd[st.s_gyro], accel=sd[st.s_acc], q=tr["qpos"][k, 7:],
                   qd=tr["qvel"][k, 6:], foot_contact=tr["touching"][k], t=k * env.dt, base_state=b)


def _good(ctrl):
    q = robot.STAND_JOINTS.astype(np.float32)
    return Sensors(quat=np.array([1.0, 0, 0, 0], np.float32), gyro=np.zeros(3, np.float32),
                   accel=np.array([0, 0, 9.81], np.float32), q=q, qd=np.zeros(12, np.float32),
                   foot_contact=np.ones(4, bool), t=0.0)


def _replay(ctrl, env, qpos0, tr, base):
    ctrl.commands = JumpQueue(env.cfg.tasks)
    ctrl.reset(_sensors(env, tr, 0, base), base_pos=qpos0[0:3])
    counter = compile_counter()
    counter.count, counter.active = 0, True
    try:
        cmds = [ctrl.step(_sensors(env, tr, k, base)) for k in range(STEPS)]
    finally:
        counter.active = False
    assert counter.count == 0 and ctrl.fault is None
    return {k: np.stack([getattr(c, k) for c in cmds]) for k in ("q_des", "qd_des", "tau_ff", "kp")}


def test_step_equals_batched_env(ctrl, trace):
    """On the env's recorded sensor trace (stance, lift-off, flight), the deployed float32 step's motor commands
    are the env's control outputs (its QP's set-up products as XLA dots, the env's as multiply-sums); no tick
    compiles.

    The reference is the float64 env (the `trace` fixture). With the simulator's base state for the internal model
    (Sensors.base_state) the joint targets agree to 1e-5; the feed-forward torques differ by the QP's amplification
    of float32 rounding (a fixed number of ADMM iterations), hence the looser bound on tau_ff, on the scale at which
    the float32 env disagrees with itself between vmap and the unbatched call (BENCHMARKS.md, deploy). The 1e-5 bar
    on every command holds in float64: test_step_equals_batched_env_float64. With the filter's base state, as on a
    robot, the commands stay as close."""
    env, qpos0, tr = trace
    assert not np.all(tr["touching"][-1]), "the trace should reach the flight phase"
    got = _replay(ctrl, env, qpos0, tr, base=True)
    assert got["tau_ff"].dtype == np.float32
    for name in ("q_des", "qd_des"):
        np.testing.assert_allclose(got[name], tr[name], atol=1e-5, rtol=0, err_msg=name)
    np.testing.assert_allclose(got["tau_ff"], tr["tau_ff"], atol=0.25, rtol=0)
    # Through the motor model on the same encoders: the env's applied torques.
    tau = np.stack([np.asarray(robot.motor_torque(env.cfg.stack.motor, tr["qpos"][k, 7:], tr["qvel"][k, 6:],
                                                  got["q_des"][k], got["qd_des"][k], got["tau_ff"][k]))
                    for k in range(STEPS)])
    np.testing.assert_allclose(tau, tr["tau"], atol=0.25, rtol=0)
    np.testing.assert_array_equal(got["kp"][0], np.tile(env.cfg.stack.motor.kp, 4))
    robot_side = _replay(ctrl, env, qpos0, tr, base=False)
    diffs = {k: float(np.abs(v - tr[k]).max()) for k, v in robot_side.items() if k != "kp"}
    print("max |deploy - env|: simulator's base state", {k: float(np.abs(got[k] - tr[k]).max()) for k in diffs},
          "filter's", diffs)
    assert diffs["q_des"] < 1e-3 and diffs["qd_des"] < 1e-2 and diffs["tau_ff"] < 0.5, diffs


def test_step_equals_batched_env_float64(bundle, trace):
    """The issue's bar, 1e-5 on every motor command, where it holds: with JAX in float64 (jax_enable_x64), the
    single-robot step's commands on the batched env's recorded sensor trace (jax.vmap over one env) equal that
    env's control outputs to 1e-5, with the simulator's base state for the internal model and with the filter's.
    That is the proof that the step is the env's control code: in float32 the two programs (fused by XLA each in
    its own way) round differently, and the WBC's ADMM QP (a fixed number of iterations) amplifies round-off in
    its inputs into feed-forward torques far above 1e-5 (the float32 bounds are test_step_equals_batched_env's).
    In float64 the same amplification leaves the round-off far below the bar."""
    env, qpos0, tr = trace
    with jax.enable_x64(True):
        assert tr["tau_ff"].dtype == np.float64 and not np.all(tr["touching"][-1])
        ctrl64 = DeployController(bundle)
        assert ctrl64.fn.dtype == np.float64
        for base in (True, False):
            got = _replay(ctrl64, env, qpos0, tr, base)
            for name in ("q_des", "qd_des", "tau_ff"):
                np.testing.assert_allclose(got[name], tr[name], atol=1e-5, rtol=0, err_msg=f"{name}, base {base}")


NATIVE_TICKS = 100  # stance from the first tick: the feet settle, and some lose contact, within the first 15 ticks


def test_native_loop_is_sim2sims_native_rollout(bundle):
    """`deploy run`'s loop on the native plant is sim2sim's native rollout of the same trial: in float64 (where
    the two programs' rounding is far below what the WBC's QP amplifies into the trajectory) the plant's states
    agree tick by tick. The plant's foot contact is the env's sensor (the feet of the state the last command was
    computed on); one tick fresher, the first foot that loses contact does so a tick earlier for the deployed
    controller and the states part at once."""
    from mjx_jump.deploy.plant import NativeRobot
    from mjx_jump.rollout import trial_keys
    from mjx_jump.sim2sim import native_model, native_rollout

    with jax.enable_x64(True):
        cfg, params, norm, hidden, _ = export.load_bundle(bundle)
        env = JumpEnv(nominal(cfg))
        key = trial_keys(0, 1)[0]
        tasks = np.asarray(cfg.tasks, np.float32)
        s0 = jax.jit(env.reset)(key, jnp.asarray(tasks))
        qpos0, qvel0 = np.asarray(s0.stack.data.qpos, np.float64), np.asarray(s0.stack.data.qvel, np.float64)
        m = native_model(cfg)
        plant = NativeRobot(m, cfg, qpos0, qvel0)
        ctrl = DeployController(bundle, model_sha=plant.model_sha256, commands=JumpQueue(cfg.tasks))
        ctrl.reset(plant.read(), qpos0[0:3])
        # the filter starts where it is told, in the controller's dtype (not rounded to float32 on the way)
        np.testing.assert_array_equal(np.asarray(ctrl.state.est.position), qpos0[0:3])
        got = []
        for _ in range(NATIVE_TICKS):
            plant.write(ctrl.step(plant.read()))
            got.append(plant.d.qpos.copy())
        assert ctrl.fault is None
        _, _, (ref, _) = native_rollout(env, m, np.asarray(key)[None], tasks[None], params, norm, hidden,
                                        steps=NATIVE_TICKS, trace=True)
    err = np.abs(np.stack(got) - ref[:, 0]).max(axis=1)
    assert err.max() < 1e-5, f"deploy's native loop leaves sim2sim's at tick {int(np.argmax(err > 1e-5))}"


def test_bundle_round_trip(bundle, ckpt):
    cfg, params, norm, hidden, h = export.load_bundle(bundle)
    assert cfg == from_json(ckpt.config["env"]) and hidden == ckpt.config["hidden"]
    np.testing.assert_array_equal(np.asarray(params), np.asarray(ckpt.params))
    for k in ("count", "mean", "m2"):
        np.testing.assert_array_equal(np.asarray(getattr(norm, k)), np.asarray(getattr(ckpt.normalizer, k)))
    pol = export.load_policy(os.path.join(bundle, "policy.npz"))  # the NumPy-only file beside it
    assert (pol.obs_size, pol.act_size) == (h["policy"]["obs_size"], h["policy"]["act_size"])
    assert h["model"]["sha256"] == export.model_sha256(robot.load_mj_model(cfg.stack.sim))


def _copy(bundle, tmp_path, edit=None):
    import shutil
    out = tmp_path / "B2"
    shutil.copytree(bundle, out)
    if edit is not None:
        h = json.loads((out / "bundle.json").read_text())
        edit(h)
        (out / "bundle.json").write_text(json.dumps(h))
    return str(out)


def test_bundle_refuses_mismatches(bundle, tmp_path):
    """Another model (the bundle's record, or the robot's), an edited config, a changed policy file: one line."""
    def other_model(h):
        h["model"]["sha256"] = "0" * 64
    with pytest.raises(BundleError, match="made for model 000000000000, but .* is model") as e:
        export.load_bundle(_copy(bundle, tmp_path / "a", other_model))
    assert "\n" not in str(e.value)
    m = robot.load_mj_model()
    m.body_mass[1] *= 1.1  # a robot whose trunk is heavier than the bundle's model
    with pytest.raises(BundleError, match="the robot reports model"):
        DeployController(bundle, model_sha=export.model_sha256(m))

    def other_config(h):
        h["env_config"]["gait"]["stance"] = 0.4
    with pytest.raises(BundleError, match="config_sha256"):
        export.load_bundle(_copy(bundle, tmp_path / "b", other_config))
    b = _copy(bundle, tmp_path / "c")
    with open(os.path.join(b, "policy_state.npz"), "ab") as f:
        f.write(b"x")
    with pytest.raises(BundleError, match="do not match the bundle's sha256"):
        export.load_bundle(b)
    with pytest.raises(BundleError, match="not a deployment bundle"):
        export.load_bundle(str(tmp_path))


@pytest.mark.parametrize("bad, why", [
    (lambda s: setattr(s, "gyro", np.array([0.0, np.nan, 0.0])), "sensor gyro is not finite"),
    (lambda s: setattr(s, "q", None), "sensor q missing"),
    (lambda s: setattr(s, "qd", np.zeros(11)), "sensor qd has shape"),
    (lambda s: setattr(s, "quat", np.array([0.9, 0.0, 0.0, 0.0])), "quaternion has norm 0.9000"),
    (lambda s: setattr(s, "t", 0.008), "stale tick: 6.00 ms"),
    (lambda s: setattr(s, "qd", np.full(12, 3e38, np.float32)), "turned non-finite"),
])
def test_bad_input_gets_the_safe_command(ctrl, bad, why):
    """Each bad input: a fault naming it and the damped stand, latched until reset; never a non-finite number."""
    ctrl.commands = JumpQueue()
    s = _good(ctrl)
    ctrl.reset(s)
    ok = ctrl.step(Sensors(**{**s.__dict__, "t": 0.002}))
    assert ctrl.fault is None and ok.finite()
    s = Sensors(**{**s.__dict__, "t": 0.004})
    bad(s)
    cmd = ctrl.step(s)
    assert why in ctrl.fault
    safe = safe_command(ctrl.cfg.stack.motor)
    for k in ("q_des", "qd_des", "tau_ff", "kp", "kd"):
        np.testing.assert_array_equal(getattr(cmd, k), getattr(safe, k))
    assert cmd.finite() and np.all(cmd.kd > 0)
    again = ctrl.step(Sensors(**{**_good(ctrl).__dict__, "t": 0.006}))  # latched: good sensors do not resume
    assert ctrl.fault is not None and np.array_equal(again.q_des, safe.q_des)
    ctrl.reset(_good(ctrl))
    assert ctrl.fault is None


def test_cli_bundle_bench_and_errors(bundle, tmp_path, capsys):
    out = tmp_path / "ctrl_bundle"
    h = deploy_main(["bundle", "--preset", "controller_only", "--out", str(out)])
    assert h["policy"] is None and (out / "bundle.json").exists()
    with pytest.raises(SystemExit):
        deploy_main(["bench", "--bundle", bundle, "--ticks", "0"])
    assert "--ticks 0: must be >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        deploy_main(["bench", "--bundle", bundle, "--json", str(tmp_path / "r.txt")])
    assert "unsupported extension" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="no such directory"):
        deploy_main(["bench", "--bundle", str(tmp_path / "nope")])
    js = tmp_path / "bench.json"
    r = deploy_main(["bench", "--bundle", bundle, "--ticks", "60", "--json", str(js), "--quiet"])
    saved = json.loads(js.read_text())
    for k in ("p50_ms", "p99_ms", "max_ms", "ticks", "compiles_during_ticks"):
        assert k in saved
    assert saved["ticks"] == 60 and r["compiles_during_ticks"] == 0 and r["fault"] is None


def test_cli_run_reports(bundle, tmp_path):
    js = tmp_path / "run.json"
    r = deploy_main(["run", "--bundle", bundle, "--seconds", "0.2", "--json", str(js), "--quiet"])
    saved = json.loads(js.read_text())
    for k in ("ticks", "deadline_misses", "falls", "landing_error_m", "p99_ms", "compiles_during_ticks"):
        assert k in saved
    assert r["ticks"] == 100 and r["falls"] == 0 and r["compiles_during_ticks"] == 0 and r["fault"] is None
    assert saved["jax_enable_x64"] is False  # the precision a run's numbers were made in is on record


def test_run_interrupted_leaves_the_robot_on_the_safe_command(bundle, monkeypatch):
    """Ctrl-C (or any error) in the real-time loop: the last command the robot gets is the damped stand."""
    from mjx_jump.deploy.plant import NativeRobot

    reads, written = [0], []
    real_read, real_write = NativeRobot.read, NativeRobot.write

    def read(self):
        reads[0] += 1
        if reads[0] == 30:
            raise KeyboardInterrupt
        return real_read(self)

    def write(self, cmd):
        written.append(cmd)
        return real_write(self, cmd)

    monkeypatch.setattr(NativeRobot, "read", read)
    monkeypatch.setattr(NativeRobot, "write", write)
    with pytest.raises(KeyboardInterrupt):
        deploy_main(["run", "--bundle", bundle, "--seconds", "0.2", "--quiet"])
    assert len(written) > 10
    last, safe = written[-1], safe_command()
    for f in ("q_des", "qd_des", "tau_ff", "kp", "kd"):
        np.testing.assert_array_equal(np.asarray(getattr(last, f)), np.asarray(getattr(safe, f)))
    assert not np.array_equal(np.asarray(written[-2].tau_ff), np.asarray(safe.tau_ff))  # it was jumping before


def test_jump_queue():
    q = JumpQueue([(1.0, 0.0, 0.0)], callback=lambda step: (0.0, 0.2, 0.0) if step == 500 else None)
    np.testing.assert_array_equal(q.next(0), [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(q.next(250), [0.0, 0.0, 0.0])  # empty: jump in place
    np.testing.assert_allclose(q.next(500), [0.0, 0.2, 0.0])
    with pytest.raises(ValueError, match="three finite numbers"):
        q.push((1.0, np.nan, 0.0))
    assert jnp.all(jnp.isfinite(jnp.asarray(safe_command().q_des)))


def test_no_gc_pauses_restores_the_collector():
    """The real-time loops' garbage-collector guard: off and the heap frozen inside, as it was after."""
    import gc

    from mjx_jump.deploy.step import no_gc_pauses

    was = gc.isenabled()
    with no_gc_pauses():
        assert not gc.isenabled() and gc.get_freeze_count() > 0
    assert gc.isenabled() == was and gc.get_freeze_count() == 0
    with pytest.raises(KeyboardInterrupt), no_gc_pauses():
        raise KeyboardInterrupt
    assert gc.isenabled() == was and gc.get_freeze_count() == 0
