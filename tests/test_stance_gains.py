"""The stance legs' motor gains (WBCConfig.stance_kp_scale / stance_kd_scale): validation, the WBC's per-joint
factors, the stack's motors (with randomised gains on top, through the command delay line) and the deployed motor
command and plant."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import robot
from mjx_jump.config import (ENV_PRESETS, STACK_PRESETS, ConfigError, MotorConfig, RandomizationConfig, StackConfig,
                             WBCConfig, env_preset)
from mjx_jump.stack import Stack, StackInput
from mjx_jump.wbc import BodyCommand, stance_gain_scales

FAST_COMPILE = True  # short runs: compile time dominates (conftest._fast_compile)

CONTACT = jnp.array([1.0, 0.0, 0.0, 1.0])  # FR and RL in stance
STANCE_JOINTS = np.repeat(np.asarray(CONTACT) > 0.5, 3)


def test_validated_and_off_in_every_preset():
    for field in ("stance_kp_scale", "stance_kd_scale"):
        for v in (-0.1, 1.5):
            with pytest.raises(ConfigError, match=field):
                WBCConfig(**{field: v}).validate()
    assert not WBCConfig().stance_gains
    assert WBCConfig(stance_kp_scale=0.5).validate().stance_gains
    assert WBCConfig(stance_kd_scale=0.0).validate().stance_gains
    for cfg in [c.stack for c in ENV_PRESETS.values()] + list(STACK_PRESETS.values()):
        assert (cfg.wbc.stance_kp_scale, cfg.wbc.stance_kd_scale) == (1.0, 1.0)


def test_factors_on_the_stance_legs_joints_only():
    kp, kd = stance_gain_scales(WBCConfig(stance_kp_scale=0.25, stance_kd_scale=0.5), CONTACT)
    np.testing.assert_array_equal(kp, np.where(STANCE_JOINTS, 0.25, 1.0))
    np.testing.assert_array_equal(kd, np.where(STANCE_JOINTS, 0.5, 1.0))


def test_motor_torque_per_joint_factors_and_gains():
    cfg = MotorConfig()
    q = jnp.linspace(-0.5, 0.5, 12)
    qd = jnp.linspace(-1.0, 1.0, 12)
    q_des, qd_des, tau_ff = q + 0.02, qd - 0.5, jnp.full(12, 0.3)
    s = jnp.where(STANCE_JOINTS, 0.25, 1.0)
    got = robot.motor_torque(cfg, q, qd, q_des, qd_des, tau_ff, kp_scale=s, kd_scale=1.0)
    want = 100.0 * np.asarray(s) * 0.02 + 2.0 * (-0.5) + 0.3
    np.testing.assert_allclose(got, want, rtol=1e-5)
    own = robot.motor_torque(cfg, q, qd, q_des, qd_des, tau_ff, kp=100.0 * s, kd=jnp.full(12, 2.0))
    np.testing.assert_allclose(own, got, rtol=1e-6)


def _state():
    rng = np.random.default_rng(0)
    st = Stack()
    qpos = st.stand_qpos(0.27)
    qpos[7:] += rng.uniform(-0.03, 0.03, 12)
    return qpos, rng.normal(size=18) * 0.1


RAND = RandomizationConfig(kp_scale=(2.0, 2.0), kd_scale=(1.5, 1.5))  # fixed factors, to check they multiply


@pytest.fixture(scope="module")
def one_control_step():
    """One control step (sense, WBC, motors) at a perturbed stand with two legs in contact, for the preset's gains
    and for stance factors 0.25 (kp) / 0.5 (kd), both with randomised gain factors kp 2, kd 1.5."""
    qpos, qvel = _state()
    cmd = BodyCommand(pos=jnp.array([0.0, 0.0, 0.28]), rpy=jnp.array([0.05, 0.0, 0.0]), lin_vel=jnp.zeros(3),
                      ang_vel=jnp.zeros(3), lin_acc=jnp.zeros(3), ang_acc=jnp.array([20.0, 0.0, 0.0]))
    feet = jnp.tile(jnp.array([0.0, 0.0, -0.25]), (4, 1))
    out = {}
    for name, wbc in (("full", WBCConfig()), ("scaled", WBCConfig(stance_kp_scale=0.25, stance_kd_scale=0.5))):
        st = Stack(StackConfig(wbc=wbc, randomization=RAND))

        @jax.jit
        def go(key):
            s, view = st.sense(st.init(qpos, qvel, key=key), CONTACT)
            s, act = st.control(s, view, StackInput(cmd, feet, jnp.zeros((4, 3)), CONTACT))
            return act, s.data.qpos[7:], s.data.qvel[6:]
        out[name] = (st, jax.tree.map(np.asarray, go(jax.random.PRNGKey(0))))
    return out


def test_stance_legs_get_the_scaled_gains_times_the_randomised_ones(one_control_step):
    st, (act, q, qd) = one_control_step["scaled"]
    _, (full, _, _) = one_control_step["full"]
    w = act.wbc
    assert full.wbc.kp_scale is None and full.wbc.kd_scale is None
    np.testing.assert_array_equal(w.kp_scale, np.where(STANCE_JOINTS, 0.25, 1.0))
    np.testing.assert_array_equal(w.kd_scale, np.where(STANCE_JOINTS, 0.5, 1.0))
    kp = np.tile(st.cfg.motor.kp, 4) * 2.0 * w.kp_scale
    kd = np.tile(st.cfg.motor.kd, 4) * 1.5 * w.kd_scale
    want = robot.motor_torque(MotorConfig(kp=(1.0,) * 3, kd=(1.0,) * 3), q, qd, w.q_des, w.qd_des, w.tau_ff,
                              kp_scale=kp, kd_scale=kd)
    np.testing.assert_allclose(act.tau, want, rtol=1e-5, atol=1e-5)
    # The plan itself does not depend on the gains: swing legs' torques are the full-gain stack's, stance legs' not.
    np.testing.assert_allclose(w.tau_ff, full.wbc.tau_ff, atol=1e-3)
    np.testing.assert_allclose(act.tau[~STANCE_JOINTS], full.tau[~STANCE_JOINTS], atol=1e-3)
    assert np.abs(act.tau[STANCE_JOINTS] - full.tau[STANCE_JOINTS]).max() > 0.1


def test_delay_line_carries_the_gain_factors_with_the_command():
    """With a command delay the factors travel with their command: the first control steps apply the delay line's
    'hold' commands at full gains, the step `latency` later the delayed command's factors."""
    qpos, qvel = _state()
    cfg = StackConfig(wbc=WBCConfig(stance_kp_scale=0.25), randomization=RandomizationConfig(latency=(0.004, 0.004)))
    st = Stack(cfg)
    assert st.delay_steps == 2
    s0 = st.init(qpos, qvel, key=jax.random.PRNGKey(0))
    assert s0.cmd_delay.shape == (3, 60)
    np.testing.assert_array_equal(s0.cmd_delay[:, 36:], 1.0)
    assert Stack(dataclasses.replace(cfg, wbc=WBCConfig())).init(qpos, key=jax.random.PRNGKey(0)).cmd_delay.shape \
        == (3, 36)
    q = jnp.asarray(qpos[7:], jnp.float32)
    z = jnp.zeros(12)
    factors = jnp.where(STANCE_JOINTS, 0.25, 1.0)
    motors = jax.jit(lambda s, q_des: st._motors(s, q_des, z, z, None, factors, jnp.ones(12)))
    s, taus = s0, []
    for _ in range(3):  # the same command, 0.1 rad above the joints, three times
        s, act = motors(s, q + 0.1)
        taus.append(np.asarray(act.tau))
    np.testing.assert_array_equal(np.asarray(s.cmd_delay[0, 36:48]), factors)
    err = 0.1 + q - s.data.qpos[7:]
    kd_part = -2.0 * np.asarray(s.data.qvel[6:])
    full = 100.0 * np.asarray(q - s.data.qpos[7:]) + kd_part  # the hold command (the joints at init), full gains
    np.testing.assert_allclose(taus[0], full, atol=1e-4)
    np.testing.assert_allclose(taus[1], full, atol=1e-4)
    np.testing.assert_allclose(taus[2], 100.0 * np.asarray(factors * err) + kd_part, atol=1e-4)


def test_plant_applies_the_commands_own_gains():
    """The deploy plant's motor model reads the MotorCommand's kp/kd (a robot's motors do), not the config's."""
    from mjx_jump.deploy.plant import NativeRobot
    from mjx_jump.deploy.step import MotorCommand

    cfg = env_preset("versatile")
    st = Stack(cfg.stack)
    qpos = st.stand_qpos()
    plant = NativeRobot(st.mj_model, cfg, qpos)
    q = np.asarray(qpos[7:], np.float32)
    z = np.zeros(12, np.float32)
    kp = np.where(STANCE_JOINTS, 25.0, 100.0).astype(np.float32)
    plant.write(MotorCommand(q_des=q + 0.05, qd_des=z, tau_ff=z, kp=kp, kd=z))
    np.testing.assert_allclose(plant.d.ctrl, kp * 0.05, rtol=1e-5)


def test_rot_exp_inverts_rot_log():
    for phi in ([0.0, 0.0, 0.0], [1e-5, -2e-5, 0.0], [0.3, -0.2, 0.1], [0.0, 1.2, 0.0]):
        R = robot.rot_exp(jnp.asarray(phi))
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
        np.testing.assert_allclose(robot.rot_log(R), phi, atol=1e-5)
    np.testing.assert_allclose(robot.rot_exp(jnp.array([0.0, 0.0, 0.4])), robot.rot_z(0.4), atol=1e-6)


def _view_rolled(gyro):
    """A stand rolled 0.1 rad, rolling at `gyro` (trunk frame); dynamics placeholders (only the joint targets are
    read)."""
    from mjx_jump.wbc import RobotView
    q = jnp.asarray(robot.STAND_JOINTS, jnp.float32)
    c, s = np.cos(0.05), np.sin(0.05)
    return RobotView(base_pos=jnp.array([0.0, 0.0, 0.27]), base_vel=jnp.zeros(3), base_quat=jnp.array([c, s, 0.0, 0.0]),
                     gyro=jnp.asarray(gyro, jnp.float32), q=q, qd=jnp.zeros(12), mass_matrix=jnp.eye(18),
                     bias=jnp.zeros(18))


def test_planned_attitude_stance_targets_follow_the_trunk():
    """"planned": with no lead (horizon 0) the stance joints' targets are where they are (the commanded level
    attitude no longer pulls); with a lead h and a rate w (no acceleration commanded) the targets are the joints
    after rotating by w h, to first order q + qd_des h; "command" pulls the joints toward the level pose."""
    from mjx_jump.wbc import _plan
    cmd = BodyCommand(pos=jnp.array([0.0, 0.0, 0.27]), rpy=jnp.zeros(3), lin_vel=jnp.zeros(3), ang_vel=jnp.zeros(3),
                      lin_acc=jnp.zeros(3), ang_acc=jnp.zeros(3))
    feet, vel = jnp.tile(jnp.array([0.0, 0.0, -0.25]), (4, 1)), jnp.zeros((4, 3))
    no_pd = dict(kp_base_ang=(0.0,) * 3, kd_base_ang=(0.0,) * 3)
    plan = jax.jit(lambda cfg, gyro: _plan(cfg, _view_rolled(gyro), cmd, feet, vel, CONTACT), static_argnums=0)
    q = np.asarray(robot.STAND_JOINTS)
    at_rest = plan(WBCConfig(stance_attitude="planned", stance_attitude_horizon=0.0, **no_pd), jnp.zeros(3))
    np.testing.assert_allclose(at_rest["q_des"][STANCE_JOINTS], q[STANCE_JOINTS], atol=1e-4)
    command = plan(WBCConfig(**no_pd), jnp.zeros(3))
    assert np.abs(command["q_des"][STANCE_JOINTS] - q[STANCE_JOINTS]).max() > 0.02
    h, w = 0.02, jnp.array([2.0, -1.0, 0.5])
    lead = plan(WBCConfig(stance_attitude="planned", stance_attitude_horizon=h, **no_pd), w)
    qd = np.asarray(lead["qd_des"])[STANCE_JOINTS]
    assert np.abs(qd).max() > 0.1
    np.testing.assert_allclose(lead["q_des"][STANCE_JOINTS], q[STANCE_JOINTS] + h * qd, atol=2e-3)
    with pytest.raises(ConfigError, match="stance_attitude"):
        WBCConfig(stance_attitude="current").validate()
    for cfg in [c.stack for c in ENV_PRESETS.values()] + list(STACK_PRESETS.values()):
        assert cfg.wbc.stance_attitude == "command"


def test_deployed_command_carries_the_stance_gains(tmp_path):
    """A controller-alone bundle with stance factors: standing (every foot in contact), the deployed MotorCommand's
    gains are the motor config's times the factors, and the plant applies them."""
    from mjx_jump.deploy.plant import NativeRobot
    from mjx_jump.deploy.step import DeployController
    from mjx_jump.export import export_bundle

    base = env_preset("versatile")
    cfg = dataclasses.replace(base, stack=dataclasses.replace(
        base.stack, wbc=dataclasses.replace(base.stack.wbc, stance_kp_scale=0.25, stance_kd_scale=0.5)))
    ctrl = DeployController(export_bundle(str(tmp_path / "B"), cfg))
    st = Stack(cfg.stack)
    plant = NativeRobot(st.mj_model, cfg, st.stand_qpos())
    ctrl.reset(plant.read())
    for _ in range(3):
        cmd = ctrl.step(plant.read())
        plant.write(cmd)
    assert ctrl.fault is None
    np.testing.assert_allclose(cmd.kp, np.tile(cfg.stack.motor.kp, 4) * 0.25, rtol=1e-6)
    np.testing.assert_allclose(cmd.kd, np.tile(cfg.stack.motor.kd, 4) * 0.5, rtol=1e-6)
