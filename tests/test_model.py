"""The MJCF matches go1_facts.md; physics split equals mjx.step; motor model; geometric ground checks."""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_jump import physics, robot
from mjx_jump.config import MotorConfig, SimConfig

FAST_COMPILE = True  # short runs: compile time dominates (conftest._fast_compile)


@pytest.fixture(scope="module")
def models():
    return robot.load_models()


def test_model_facts(models):
    m, _ = models
    assert (m.nq, m.nv, m.nu) == (19, 18, 12)
    assert m.opt.timestep == pytest.approx(0.002)
    np.testing.assert_allclose(m.body_subtreemass[1], robot.TOTAL_MASS, rtol=1e-6)
    np.testing.assert_allclose(m.body_subtreemass[1], 12.74, atol=0.01)
    # joint ranges, damping, armature, friction loss
    np.testing.assert_allclose(m.jnt_range[1:, 0], robot.JOINT_LOWER)
    np.testing.assert_allclose(m.jnt_range[1:, 1], robot.JOINT_UPPER)
    np.testing.assert_allclose(m.dof_damping[6:], np.tile([1.0, 2.0, 2.0], 4))
    np.testing.assert_allclose(m.dof_armature[6:], 0.01)
    np.testing.assert_allclose(m.dof_frictionloss[6:], 0.2)
    # only foot-floor pairs collide
    assert m.npair == 4 and np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    pairs = {frozenset(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in p)
             for p in zip(m.pair_geom1, m.pair_geom2)}
    assert pairs == {frozenset((f"{leg}_foot", "floor")) for leg in robot.LEGS}
    for s in ("gyro", "accelerometer", "orientation"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, s) >= 0
    # leg geometry constants agree with the bodies
    hips = [m.body(f"{leg}_hip").pos for leg in robot.LEGS]
    np.testing.assert_allclose(hips, robot.HIP_OFFSETS)
    np.testing.assert_allclose([m.body(f"{leg}_thigh").pos[1] for leg in robot.LEGS], robot.THIGH_OFFSET_Y)


def test_sim_config_applies_and_validates():
    m = robot.load_mj_model(SimConfig(solver_iterations=4, ls_iterations=8, cone="elliptic", floor_friction=0.5))
    assert (m.opt.iterations, m.opt.ls_iterations, m.opt.cone) == (4, 8, mujoco.mjtCone.mjCONE_ELLIPTIC)
    np.testing.assert_allclose(m.pair_friction[:, :2], 0.5)


def test_sense_advance_equals_mjx_step(models):
    m, mx = models
    d = mjx.make_data(m)
    rng = np.random.default_rng(0)
    d = d.replace(qpos=jnp.asarray(robot.stand_qpos(0.28)), qvel=jnp.asarray(rng.normal(size=18) * 0.3, jnp.float32))
    ctrl = jnp.asarray(rng.uniform(-5, 5, size=12), jnp.float32)
    a = jax.jit(mjx.step)(mx, d.replace(ctrl=ctrl))
    b = jax.jit(physics.step)(mx, d, ctrl)
    for field in ("qpos", "qvel", "qacc", "sensordata"):
        np.testing.assert_array_equal(np.asarray(getattr(a, field)), np.asarray(getattr(b, field)))


def test_motor_impedance_law_and_limits():
    cfg = MotorConfig(kp=(10.0, 20.0, 30.0), kd=(1.0, 2.0, 3.0))
    q = jnp.zeros(12)
    qd = jnp.zeros(12)
    tau = robot.motor_torque(cfg, q, qd, jnp.full(12, 0.1), jnp.full(12, 0.5), jnp.full(12, 0.2))
    expect = np.tile([10 * 0.1 + 1 * 0.5, 20 * 0.1 + 2 * 0.5, 30 * 0.1 + 3 * 0.5], 4) + 0.2
    np.testing.assert_allclose(tau, expect, rtol=1e-6)
    # torque limits
    big = robot.motor_torque(cfg, q, qd, q, qd, jnp.full(12, 1e3))
    np.testing.assert_allclose(big, robot.TORQUE_LIMIT, rtol=1e-6)
    # speed limits: no torque pushing further at the limit, braking torque still there, full torque slow
    vmax = jnp.asarray(robot.SPEED_LIMIT)
    at_limit = robot.motor_torque(cfg, q, vmax, q, vmax, jnp.full(12, 5.0))
    np.testing.assert_allclose(at_limit, 0.0, atol=1e-6)
    braking = robot.motor_torque(cfg, q, vmax, q, vmax, jnp.full(12, -5.0))
    np.testing.assert_allclose(braking, -5.0, rtol=1e-6)
    slow = robot.motor_torque(cfg, q, 0.5 * vmax, q, 0.5 * vmax, jnp.full(12, 5.0))
    np.testing.assert_allclose(slow, 5.0, rtol=1e-6)
    # non-finite command: limp joint, no NaN
    nan = robot.motor_torque(cfg, q, qd, jnp.full(12, jnp.nan), qd, jnp.zeros(12))
    np.testing.assert_array_equal(nan, 0.0)


def test_ground_check_detects_body_on_floor(models):
    m, _ = models
    gc = robot.GroundCheck.from_model(m)
    assert len(gc.geom_ids) == 13  # trunk + 4 x (hip, thigh, calf)
    d = mujoco.MjData(m)
    d.qpos[:] = robot.stand_qpos(0.32)
    mujoco.mj_kinematics(m, d)
    standing = np.asarray(gc.clearance(jnp.asarray(d.geom_xpos), jnp.asarray(d.geom_xmat)))
    assert standing.min() > 0.01
    # trunk lying on the floor, rolled 90 degrees: the box's lowest corner is below z = 0
    d.qpos[:3] = [0.0, 0.0, 0.03]
    d.qpos[3:7] = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]
    mujoco.mj_kinematics(m, d)
    lying = np.asarray(gc.clearance(jnp.asarray(d.geom_xpos), jnp.asarray(d.geom_xmat)))
    trunk = list(gc.geom_ids).index(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "trunk"))
    np.testing.assert_allclose(lying[trunk], 0.03 - 0.04, atol=1e-5)  # rolled 90 deg: the box's y half-size
