"""Kalman filter: converges on leg odometry in stance, integrates the IMU in flight, survives bad input."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import estimator, kinematics
from mjx_jump.config import EstimatorConfig
from mjx_jump.robot import STAND_JOINTS

FAST_COMPILE = True  # short runs: compile time dominates (conftest._fast_compile)

CFG = EstimatorConfig()
DT = 0.002
QUAT = jnp.array([1.0, 0.0, 0.0, 0.0])
G = jnp.array([0.0, 0.0, 9.81])


def _run(state, n, accel, q, qd, contact):
    upd = jax.jit(lambda s: estimator.update(s, CFG, DT, QUAT, jnp.zeros(3), accel, q, qd, contact))
    for _ in range(n):
        state = upd(state)
    return state


def test_stance_corrects_a_wrong_velocity():
    q = jnp.asarray(STAND_JOINTS, jnp.float32)
    s = estimator.init(jnp.array([0.0, 0.0, 0.27]), QUAT, q, CFG)
    s = s.replace(x=s.x.at[3:6].set(jnp.array([0.5, -0.3, 0.2])))  # wrong initial velocity guess
    s = _run(s, 100, G, q, jnp.zeros(12), jnp.ones(4))  # standing still, accelerometer reads +g
    assert np.linalg.norm(np.asarray(s.velocity)) < 0.02
    assert np.all(np.isfinite(np.asarray(s.P))) and np.all(np.linalg.eigvalsh(np.asarray(s.P)) > 0)


def test_leg_odometry_measures_body_velocity():
    # joints moving so that the feet (in stance) push the body forward at 0.3 m/s
    q = jnp.asarray(STAND_JOINTS, jnp.float32)
    J = kinematics.leg_jacobians(q)
    foot_vel = jnp.tile(jnp.array([-0.3, 0.0, 0.0]), (4, 1))  # feet move backwards relative to the body
    qd = kinematics.solve_legs(J, foot_vel, 0.0).reshape(12)
    s = estimator.init(jnp.array([0.0, 0.0, 0.27]), QUAT, q, CFG)
    s = _run(s, 200, G, q, qd, jnp.ones(4))
    np.testing.assert_allclose(np.asarray(s.velocity), [0.3, 0.0, 0.0], atol=0.02)


def test_flight_integrates_accelerometer():
    q = jnp.asarray(STAND_JOINTS, jnp.float32)
    s = estimator.init(jnp.array([0.0, 0.0, 0.4]), QUAT, q, CFG)
    s = s.replace(x=s.x.at[3:6].set(jnp.array([1.0, 0.0, 2.0])))
    s = _run(s, 100, jnp.zeros(3), q, jnp.zeros(12), jnp.zeros(4))  # free fall: accelerometer reads 0
    t = 100 * DT
    np.testing.assert_allclose(np.asarray(s.velocity), [1.0, 0.0, 2.0 - 9.81 * t], atol=0.02)
    np.testing.assert_allclose(np.asarray(s.position), [t, 0.0, 0.4 + 2.0 * t - 0.5 * 9.81 * t * t], atol=0.02)


def test_touchdown_velocity_delay_waits_for_the_landing_foot_to_settle():
    """A foot's odometry row says the body moves as the leg does relative to a still foot. At touch-down the foot
    is still moving, so the row is wrong there: from a flight falling at 1.3 m/s, feet touching with joints at rest
    (odometry: body still) snap the estimate to rest at once without the delay; with it, the first
    touchdown_velocity_delay seconds integrate the accelerometer instead, and then the row corrects as before."""
    q = jnp.asarray(STAND_JOINTS, jnp.float32)
    v0 = jnp.array([0.6, -0.4, -1.3])
    out = {}
    for delay in (0.0, 0.02):
        cfg = EstimatorConfig(touchdown_velocity_delay=delay)
        s = estimator.init(jnp.array([0.0, 0.0, 0.3]), QUAT, q, cfg)
        s = s.replace(x=s.x.at[3:6].set(v0))
        upd = jax.jit(lambda s, c, cfg=cfg: estimator.update(s, cfg, DT, QUAT, jnp.zeros(3), jnp.zeros(3), q,
                                                             jnp.zeros(12), c))
        for _ in range(20):  # the flight: no foot trusted, the accelerometer reads 0 (free fall)
            s = upd(s, jnp.zeros(4))
        v_flight = np.asarray(s.velocity)
        traj = []
        for _ in range(30):  # touch-down on all feet
            s = upd(s, jnp.ones(4))
            traj.append(np.asarray(s.velocity))
        out[delay] = (v_flight, np.asarray(traj))
    v_flight, plain = out[0.0]
    np.testing.assert_allclose(v_flight, np.asarray(v0) + [0.0, 0.0, -9.81 * 20 * DT], atol=1e-3)
    assert np.linalg.norm(plain[0]) < 0.3 * np.linalg.norm(v_flight)  # snapped toward the odometry at once
    _, gated = out[0.02]
    # the first 10 steps (0.02 s) of contact: no odometry row; the estimate moves only as the legs' position rows (the
    # body not moving over its feet, joints at rest) pull it through the covariance; the 11th step's row snaps it
    speed = np.linalg.norm(gated, axis=1) / np.linalg.norm(v_flight)
    assert np.all(speed[:3] > 0.8) and speed[9] > 0.4 and speed[10] < 0.1, speed[:12]
    assert np.linalg.norm(gated[-1]) < 0.05
    assert EstimatorConfig().touchdown_velocity_delay == 0.0  # off by default: the paper's filter


def test_odometry_gate_leaves_out_a_sliding_foot():
    """A standing robot with one stance foot sliding backward at 2 m/s relative to the body (its odometry row: the
    body moves forward at 2 m/s; the other three: at rest). The plain filter averages the four rows and drifts
    forward; with odometry_gate = 0.5 m/s the sliding foot's row is left out and the estimate stays at rest."""
    q = jnp.asarray(STAND_JOINTS, jnp.float32)
    J = kinematics.leg_jacobians(q)
    qd = kinematics.solve_legs(J, jnp.zeros((4, 3)).at[0, 0].set(-2.0), 0.0).reshape(12)
    v = {}
    for gate in (0.0, 0.5):
        cfg = EstimatorConfig(odometry_gate=gate)
        upd = jax.jit(lambda s, cfg=cfg: estimator.update(s, cfg, DT, QUAT, jnp.zeros(3), G, q, qd, jnp.ones(4)))
        s = estimator.init(jnp.array([0.0, 0.0, 0.27]), QUAT, q, cfg)
        for _ in range(50):
            s = upd(s)
        v[gate] = np.asarray(s.velocity)
    assert v[0.0][0] > 0.3  # a quarter of the sliding foot's 2 m/s, and more
    assert np.linalg.norm(v[0.5]) < 0.02


def test_nonfinite_sensor_keeps_previous_estimate():
    q = jnp.asarray(STAND_JOINTS, jnp.float32)
    s = estimator.init(jnp.array([0.0, 0.0, 0.27]), QUAT, q, CFG)
    bad = estimator.update(s, CFG, DT, QUAT, jnp.zeros(3), jnp.array([jnp.nan, 0.0, 9.81]), q, jnp.zeros(12),
                           jnp.ones(4))
    np.testing.assert_array_equal(np.asarray(bad.x), np.asarray(s.x))


@pytest.mark.parametrize("delay, gate", [(0.0, 0.0), (0.005, 2.0)])
def test_per_axis_filter_equals_the_joint_18_state_filter(delay, gate):
    """`update` (three 6-state filters) and `update_joint` (one 18-state, 28-row filter) give the same estimate
    over a sequence of random tilted poses, joint motions and partial / fractional contacts (with a touch-down
    delay and an innovation gate of the odometry rows: the same feet are left out in both)."""
    rng = np.random.default_rng(0)
    q0 = np.asarray(STAND_JOINTS, np.float32)
    cfg = EstimatorConfig(accel_noise=0.4, position_process_noise=0.007, foot_process_noise=0.003,
                          swing_foot_process_noise=0.8, foot_position_noise=0.006, foot_velocity_noise=0.04,
                          foot_height_noise=0.009, swing_measurement_scale=300.0,  # all distinct
                          touchdown_velocity_delay=delay, odometry_gate=gate)
    s_axes = s_joint = estimator.init(jnp.array([0.1, -0.2, 0.3]), QUAT, jnp.asarray(q0), cfg)
    f_axes = jax.jit(lambda s, *a: estimator.update(s, cfg, DT, *a))
    f_joint = jax.jit(lambda s, *a: estimator.update_joint(s, cfg, DT, *a))
    for k in range(60):
        quat = rng.normal(size=4) * np.array([1.0, 0.1, 0.1, 0.3]) + np.array([3.0, 0, 0, 0])
        quat = jnp.asarray(quat / np.linalg.norm(quat), jnp.float32)
        args = (quat, jnp.asarray(rng.normal(size=3), jnp.float32),
                jnp.asarray(G + rng.normal(size=3), jnp.float32),
                jnp.asarray(q0 + 0.1 * rng.normal(size=12), jnp.float32),
                jnp.asarray(rng.normal(size=12), jnp.float32),
                jnp.asarray(rng.choice([0.0, 0.3, 0.7, 1.0], size=4, p=[0.2, 0.1, 0.2, 0.5]), jnp.float32))
        s_axes, s_joint = f_axes(s_axes, *args), f_joint(s_joint, *args)
        np.testing.assert_allclose(np.asarray(s_axes.x), np.asarray(s_joint.x), rtol=1e-4, atol=1e-5,
                                   err_msg=f"step {k}")
        np.testing.assert_allclose(np.asarray(s_axes.P), np.asarray(s_joint.P), rtol=1e-3, atol=1e-8,
                                   err_msg=f"step {k}")
    full = estimator.full_covariance(s_axes.P)
    np.testing.assert_array_equal(np.asarray(estimator.axis_covariance(full)), np.asarray(s_axes.P))
    assert np.all(np.linalg.eigvalsh(np.asarray(full)) > 0)


def test_update_in_float64_after_float32_in_one_process():
    """The filter's index constants are made under the caller's x64 setting: a float32 update, then a float64 one
    (as the deploy equivalence tests run after float32 envs in one test process), both trace and keep their dtype."""
    cfg = EstimatorConfig()

    def run(st):
        return estimator.update(st, cfg, 0.002, jnp.array([1.0, 0, 0, 0]), jnp.zeros(3), jnp.array([0, 0, 9.81]),
                                jnp.asarray(STAND_JOINTS), jnp.zeros(12), jnp.ones(4))

    st = estimator.init(jnp.zeros(3), jnp.array([1.0, 0, 0, 0]), jnp.asarray(STAND_JOINTS), cfg)
    assert jax.jit(run)(st).x.dtype == jnp.float32
    with jax.enable_x64(True):
        st64 = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), st)
        assert jax.jit(run)(st64).x.dtype == jnp.float64
