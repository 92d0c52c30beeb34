"""The whole robot's centroidal angular momentum (mjx_jump.centroidal) against MuJoCo, and its stance-command option."""
import dataclasses

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_jump import centroidal, gait
from mjx_jump.config import ConfigError, env_preset
from mjx_jump.controller import Controller
from mjx_jump.robot import STAND_JOINTS, quat_to_rot, stand_qpos
from mjx_jump.wbc import RobotView

FAST_COMPILE = True  # short runs: compile time dominates (conftest._fast_compile)

DT = 0.002


def _random_state(m, seed):
    """A random orientation, crouched-ish joint angles and random velocities; MuJoCo's data after the forward pass."""
    r = np.random.default_rng(seed)
    qpos = stand_qpos()
    quat = r.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    qpos[0:3] += r.uniform(-0.5, 0.5, 3)
    qpos[7:] += r.uniform(-0.4, 0.4, 12)
    qvel = r.normal(size=m.nv) * np.concatenate([np.full(6, 1.5), np.full(12, 6.0)])
    return mujoco_data(m, qpos, qvel)


def mujoco_data(m, qpos, qvel):
    """MuJoCo's data at (qpos, qvel) after the forward pass and subtree velocities, and the full mass matrix."""
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(m, d)
    mujoco.mj_subtreeVel(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return d, M


@pytest.mark.parametrize("seed", [0, 1])
def test_angular_momentum_is_mujocos_subtree_angmom(mj_model, seed):
    d, M = _random_state(mj_model, seed)
    quat = jnp.asarray(d.qpos[3:7], jnp.float32)
    Mj, qvel = jnp.asarray(M, jnp.float32), jnp.asarray(d.qvel, jnp.float32)
    L = centroidal.angular_momentum(Mj, quat, qvel)
    np.testing.assert_allclose(L, d.subtree_angmom[1], rtol=2e-3, atol=2e-4)
    c = centroidal.com_offset(Mj, np.asarray(d.xmat[1]).reshape(3, 3))
    np.testing.assert_allclose(c, d.subtree_com[1] - d.xpos[1], atol=1e-5)
    # composite inertia about the centre of mass: the bodies' inertias moved there (parallel axis)
    I = np.zeros((3, 3))
    for b in range(1, mj_model.nbody):
        Rb = d.ximat[b].reshape(3, 3)
        r = d.xipos[b] - d.subtree_com[1]
        I += Rb @ np.diag(mj_model.body_inertia[b]) @ Rb.T + mj_model.body_mass[b] * (r @ r * np.eye(3) - np.outer(r, r))
    np.testing.assert_allclose(centroidal.composite_inertia(Mj, quat), I, rtol=1e-3, atol=1e-5)
    np.testing.assert_allclose(centroidal.locked_rate(Mj, quat, qvel), np.linalg.solve(I, d.subtree_angmom[1]),
                               rtol=5e-3, atol=1e-3)


def test_a_rigid_rotation_has_the_locked_rate(mj_model):
    """Joints still, trunk rotating: the whole robot turns rigidly at the trunk's rate (world frame)."""
    d, M = _random_state(mj_model, 2)
    w_b = np.array([0.7, -1.2, 0.4])
    qvel = np.concatenate([[0.3, -0.2, 0.5], w_b, np.zeros(12)])
    rate = centroidal.locked_rate(jnp.asarray(M, jnp.float32), jnp.asarray(d.qpos[3:7], jnp.float32),
                                  jnp.asarray(qvel, jnp.float32))
    np.testing.assert_allclose(rate, d.xmat[1].reshape(3, 3) @ w_b, rtol=1e-3, atol=1e-4)


def _view(mj_model):
    d, M = _random_state(mj_model, 3)
    return RobotView(base_pos=jnp.asarray(d.qpos[0:3], jnp.float32), base_vel=jnp.asarray(d.qvel[0:3], jnp.float32),
                     base_quat=jnp.asarray(d.qpos[3:7], jnp.float32), gyro=jnp.asarray(d.qvel[3:6], jnp.float32),
                     q=jnp.asarray(d.qpos[7:], jnp.float32), qd=jnp.asarray(d.qvel[6:], jnp.float32),
                     mass_matrix=jnp.asarray(M, jnp.float32), bias=jnp.zeros(18))


def test_angmom_gain_changes_the_stance_command_at_the_push_end(mj_model):
    base = env_preset("versatile")
    cfg = dataclasses.replace(base, accel=dataclasses.replace(base.accel, angmom_gain=20.0, angmom_gain_yaw=5.0,
                                                              angmom_time=0.1)).validate()
    off, on = Controller(base, DT, STAND_JOINTS), Controller(cfg, DT, STAND_JOINTS)
    view, target = _view(mj_model), jnp.array([0.8, 0.2, 0.5])
    qvel = jnp.concatenate([view.base_vel, view.gyro, view.qd])
    rate = np.asarray(centroidal.locked_rate(view.mass_matrix, view.base_quat, qvel))
    for k, active in ((100, False), (200, True), (249, True), (260, False)):  # stance early / late, flight
        ph = gait.phase(k, DT, cfg.gait)
        contact = off.contact(ph, jnp.zeros(4, bool))
        _, a, _ = off.step(off.init(), view, ph, contact, target, jnp.zeros(6))
        _, b, _ = on.step(on.init(), view, ph, contact, target, jnp.zeros(6))
        d = np.asarray(b.command.ang_acc - a.command.ang_acc)
        if active:
            want = np.array([20.0, 20.0, 5.0]) * (np.array([0.0, 0.0, a.command.ang_vel[2]]) - rate)
            np.testing.assert_allclose(d, want, rtol=1e-4, atol=1e-4)
            assert np.abs(d).max() > 1.0
        else:
            np.testing.assert_array_equal(d, 0.0)
        np.testing.assert_array_equal(b.command.lin_acc, a.command.lin_acc)


def test_angmom_damping_moves_the_rate_reference_to_the_locked_rate(mj_model):
    base = env_preset("versatile")
    cfg = dataclasses.replace(base, accel=dataclasses.replace(base.accel, angmom_gain=20.0,
                                                              angmom_damping=True)).validate()
    off, on = Controller(base, DT, STAND_JOINTS), Controller(cfg, DT, STAND_JOINTS)
    view, target = _view(mj_model), jnp.array([0.8, 0.2, 0.5])
    qvel = jnp.concatenate([view.base_vel, view.gyro, view.qd])
    rate = np.asarray(centroidal.locked_rate(view.mass_matrix, view.base_quat, qvel))
    trunk_rate = np.asarray(quat_to_rot(view.base_quat) @ view.gyro)
    ph = gait.phase(230, DT, cfg.gait)
    contact = off.contact(ph, jnp.zeros(4, bool))
    _, a, _ = off.step(off.init(), view, ph, contact, target, jnp.zeros(6))
    _, b, _ = on.step(on.init(), view, ph, contact, target, jnp.zeros(6))
    np.testing.assert_allclose(b.command.ang_vel[:2], trunk_rate[:2] - rate[:2], rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(b.command.ang_vel[2], a.command.ang_vel[2])  # no yaw gain: yaw untouched
    with pytest.raises(ConfigError, match="angmom_damping"):
        dataclasses.replace(base.accel, angmom_damping=True).validate()


def test_angmom_config_is_validated():
    base = env_preset("versatile")
    for field, value in (("angmom_gain", -1.0), ("angmom_gain_yaw", -0.5), ("angmom_time", 0.0)):
        with pytest.raises(ConfigError, match=field):
            dataclasses.replace(base.accel, **{field: value}).validate()
