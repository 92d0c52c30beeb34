"""Analytic leg kinematics against MuJoCo's own kinematics on random configurations."""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_jump import kinematics, robot


@pytest.fixture(scope="module")
def model():
    return robot.load_mj_model()


def _random_q(rng, n):
    lo = robot.JOINT_LOWER
    hi = np.minimum(robot.JOINT_UPPER, np.tile([0.863, 2.5, -0.888], 4))  # hips beyond 2.5 rad fold the leg up
    return rng.uniform(lo, hi, size=(n, 12))


def test_fk_and_jacobian_match_mujoco(model):
    m = model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    fk = jax.jit(kinematics.foot_positions)
    jac = jax.jit(kinematics.leg_jacobians)
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{leg}_foot") for leg in robot.LEGS]
    for q in _random_q(rng, 50):
        d.qpos[:] = robot.stand_qpos(0.5, q)  # identity orientation, trunk at (0, 0, 0.5)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        ref = np.array([d.site_xpos[s] for s in sites]) - d.qpos[:3]
        np.testing.assert_allclose(fk(jnp.asarray(q)), ref, atol=2e-6)
        J = np.asarray(jac(jnp.asarray(q)))
        for leg, s in enumerate(sites):
            jp = np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jp, None, s)
            np.testing.assert_allclose(J[leg], jp[:, 6 + 3 * leg:9 + 3 * leg], atol=2e-6)


def test_ik_round_trip_and_unreachable_targets():
    rng = np.random.default_rng(1)
    qs = _random_q(rng, 2000)
    # the working branch: foot below the hip in the leg's plane (else abduction has a mirrored solution)
    q1, q2 = qs[:, 1::3], qs[:, 2::3]
    below = np.all(-np.cos(q1) - np.cos(q1 + q2) < -0.2, axis=1)
    qs = qs[below][:200]
    assert len(qs) == 200
    fk = jax.jit(jax.vmap(kinematics.foot_positions))
    ik = jax.jit(jax.vmap(lambda p: kinematics.inverse_kinematics(p, clip_to_limits=False)))
    p = fk(jnp.asarray(qs))
    q2 = ik(p)
    np.testing.assert_allclose(fk(q2), p, atol=2e-5)  # same foot positions (unique on the knee-back branch)
    np.testing.assert_allclose(q2, qs, atol=2e-3)
    # far out of reach: finite, and the foot ends as close as the leg allows
    far = jnp.asarray(robot.HIP_OFFSETS + np.array([0.0, 0.0, -2.0]))
    qf = kinematics.inverse_kinematics(far)
    assert np.all(np.isfinite(np.asarray(qf)))
    assert np.all(np.asarray(qf) >= robot.JOINT_LOWER - 1e-6) and np.all(np.asarray(qf) <= robot.JOINT_UPPER + 1e-6)
    foot = np.asarray(kinematics.foot_positions(qf)) - robot.HIP_OFFSETS
    dmax = kinematics._reach(robot.JOINT_UPPER[2])  # knee at its most extended limit
    np.testing.assert_allclose(np.linalg.norm(foot, axis=1), np.hypot(dmax, 0.08), atol=1e-4)
    assert np.all(foot[:, 2] < -0.38) and np.all(np.abs(foot[:, 0]) < 1e-3)


def test_foot_bias_acceleration_matches_finite_difference():
    rng = np.random.default_rng(2)
    q = jnp.asarray(_random_q(rng, 1)[0])
    qd = jnp.asarray(rng.normal(size=12))
    h = 1e-3
    v = lambda qq: kinematics.foot_velocities(qq, qd)
    fd = (v(q + h * qd) - v(q - h * qd)) / (2 * h)
    np.testing.assert_allclose(kinematics.foot_bias_accelerations(q, qd), fd, atol=2e-3)
