"""The whole robot's centroidal angular momentum (mjx_jump.centroidal) against MuJoCo, and its stance-command option."""
import dataclasses

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_jump import centroidal, gait
from mjx_jump.config import ConfigError, env_preset
from mjx_jump.controller import Controller
from mjx_jump.robot import STAND_JOINTS, quat_to_rot, rot_to_rpy, stand_qpos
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
    base = _accel(env_preset("versatile"))  # its centroidal options off
    cfg = dataclasses.replace(base, accel=dataclasses.replace(base.accel, angmom_gain=20.0, angmom_gain_yaw=5.0,
                                                              angmom_time=0.1)).validate()
    off, on = Controller(base, DT, STAND_JOINTS), Controller(cfg, DT, STAND_JOINTS)
    view, target = _view(mj_model), jnp.array([0.8, 0.2, 0.5])
    qvel = jnp.concatenate([view.base_vel, view.gyro, view.qd])
    rate = np.asarray(centroidal.locked_rate(view.mass_matrix, view.base_quat, qvel))
    for k, active in ((100, False), (200, True), (249, True), (260, False)):  # stance early / late, flight
        ph = gait.phase(k, DT, cfg.gait)
        contact = off.contact(ph, jnp.zeros(4, bool))
        _, a, _ = off.step(off.init(), view, ph, contact, target, jnp.zeros(6), jnp.zeros(3))
        _, b, _ = on.step(on.init(), view, ph, contact, target, jnp.zeros(6), jnp.zeros(3))
        d = np.asarray(b.command.ang_acc - a.command.ang_acc)
        if active:
            want = np.array([20.0, 20.0, 5.0]) * (np.array([0.0, 0.0, a.command.ang_vel[2]]) - rate)
            np.testing.assert_allclose(d, want, rtol=1e-4, atol=1e-4)
            assert np.abs(d).max() > 1.0
        else:
            np.testing.assert_array_equal(d, 0.0)
        np.testing.assert_array_equal(b.command.lin_acc, a.command.lin_acc)


def test_angmom_damping_moves_the_rate_reference_to_the_locked_rate(mj_model):
    base = _accel(env_preset("versatile"))  # its centroidal options off
    cfg = dataclasses.replace(base, accel=dataclasses.replace(base.accel, angmom_gain=20.0,
                                                              angmom_damping=True)).validate()
    off, on = Controller(base, DT, STAND_JOINTS), Controller(cfg, DT, STAND_JOINTS)
    view, target = _view(mj_model), jnp.array([0.8, 0.2, 0.5])
    qvel = jnp.concatenate([view.base_vel, view.gyro, view.qd])
    rate = np.asarray(centroidal.locked_rate(view.mass_matrix, view.base_quat, qvel))
    trunk_rate = np.asarray(quat_to_rot(view.base_quat) @ view.gyro)
    ph = gait.phase(230, DT, cfg.gait)
    contact = off.contact(ph, jnp.zeros(4, bool))
    _, a, _ = off.step(off.init(), view, ph, contact, target, jnp.zeros(6), jnp.zeros(3))
    _, b, _ = on.step(on.init(), view, ph, contact, target, jnp.zeros(6), jnp.zeros(3))
    np.testing.assert_allclose(b.command.ang_vel[:2], trunk_rate[:2] - rate[:2], rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(b.command.ang_vel[2], a.command.ang_vel[2])  # no yaw gain: yaw untouched
    with pytest.raises(ConfigError, match="angmom_damping"):
        dataclasses.replace(base.accel, angmom_damping=True).validate()


def test_angmom_config_is_validated():
    base = _accel(env_preset("versatile"))  # its centroidal options off
    for field, value in (("angmom_gain", -1.0), ("angmom_gain_yaw", -0.5), ("angmom_time", 0.0)):
        with pytest.raises(ConfigError, match=field):
            dataclasses.replace(base.accel, **{field: value}).validate()


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_liftoff_target_swings_the_feet_along_the_velocity(yaw):
    """Heading frame: a left velocity gives a positive roll target (left side up), a forward one a nose-up pitch
    target (negative), each in proportion to its gain; with equal gains the target w, in the world, carries a point
    below the centre of mass (w x (0, 0, -1)) along the velocity."""
    c, s = np.cos(yaw), np.sin(yaw)
    fwd_axis, left_axis = np.array([c, s]), np.array([-s, c])
    w = np.asarray(centroidal.liftoff_target(0.5, 0.0, jnp.asarray(2.0 * left_axis), yaw))
    np.testing.assert_allclose(w, 1.0 * fwd_axis, atol=1e-6)  # roll about the heading's forward axis, +1 rad/s
    w = np.asarray(centroidal.liftoff_target(0.0, 0.25, jnp.asarray(2.0 * fwd_axis), yaw))
    np.testing.assert_allclose(w, -0.5 * left_axis, atol=1e-6)  # nose-up: about the heading's left axis, negative
    np.testing.assert_allclose(np.asarray(centroidal.liftoff_target(0.5, 0.0, jnp.asarray(fwd_axis), yaw)), 0.0, atol=1e-6)
    v = np.array([0.8, -1.3])
    w = np.asarray(centroidal.liftoff_target(0.6, 0.6, jnp.asarray(v), yaw))
    feet_vel = np.cross(np.append(w, 0.0), [0.0, 0.0, -1.0])
    np.testing.assert_allclose(feet_vel, 0.6 * np.append(v, 0.0), atol=1e-6)


# the centroidal options the `versatile` preset sets, at their defaults: each test names the ones it turns on
_ANGMOM_OFF = {"angmom_gain": 0.0, "angmom_lateral": 0.0, "angmom_pitch_forward": 1.0}


def _accel(base, **kw):
    return dataclasses.replace(base, accel=dataclasses.replace(base.accel, **{**_ANGMOM_OFF, **kw})).validate()


def test_angmom_lateral_sets_the_roll_target_toward_the_jumps_side(mj_model):
    """A target to the trunk's left: the roll/pitch feedback's target is angmom_lateral x the desired lift-off
    velocity's leftward part about the heading's forward axis (positive: left side up); ramped, a fraction of it;
    outside the window nothing changes."""
    base = _accel(env_preset("versatile"))  # its centroidal options off
    gain_only = _accel(base, angmom_gain=20.0, angmom_time=0.2)
    lateral = _accel(base, angmom_gain=20.0, angmom_time=0.2, angmom_lateral=0.5)
    ramped = _accel(base, angmom_gain=20.0, angmom_time=0.2, angmom_lateral=0.5, angmom_ramp=True)
    ctrls = [Controller(c, DT, STAND_JOINTS) for c in (gain_only, lateral, ramped)]
    view = _view(mj_model)
    R = np.asarray(quat_to_rot(view.base_quat))
    heading = np.arctan2(R[1, 0], R[0, 0])
    fwd_axis, left_axis = np.array([np.cos(heading), np.sin(heading)]), np.array([-np.sin(heading), np.cos(heading)])
    target = jnp.asarray(np.append(np.asarray(view.base_pos[:2]) + 0.6 * left_axis, heading))
    v_left = 0.6 / base.gait.swing  # the desired lift-off velocity's leftward part (accel.liftoff_velocity)
    for k in (100, 200, 249, 260):  # stance before the window, inside it (twice), flight
        ph = gait.phase(k, DT, base.gait)
        contact = ctrls[0].contact(ph, jnp.zeros(4, bool))
        a, b, r = (c.step(c.init(), view, ph, contact, target, jnp.zeros(6), jnp.zeros(3))[1].command for c in ctrls)
        d, d_ramp = np.asarray(b.ang_acc - a.ang_acc), np.asarray(r.ang_acc - a.ang_acc)
        if 100 < k < 250:
            want = 20.0 * np.append(0.5 * v_left * fwd_axis, 0.0)  # gain x the target (the locked rate cancels)
            assert want @ np.append(fwd_axis, 0.0) > 1.0  # positive roll about the heading's forward axis
            np.testing.assert_allclose(d, want, rtol=1e-4, atol=1e-4)
            np.testing.assert_allclose(d_ramp, (1.0 - float(ph.time_left) / 0.2) * want, rtol=1e-4, atol=1e-4)
        else:
            np.testing.assert_array_equal(d, 0.0)
            np.testing.assert_array_equal(d_ramp, 0.0)
        for x, y in ((a, b), (a, r)):
            np.testing.assert_array_equal(x.lin_acc, y.lin_acc)
            np.testing.assert_array_equal(x.rpy, y.rpy)


def test_angmom_free_attitude_takes_the_trunks_roll_and_pitch_in_the_window(mj_model):
    base = _accel(env_preset("versatile"))  # its centroidal options off
    off, on = (Controller(_accel(base, angmom_gain=20.0, angmom_free_attitude=f), DT, STAND_JOINTS)
               for f in (False, True))
    view, target = _view(mj_model), jnp.array([0.8, 0.2, 0.5])
    rpy = np.asarray(rot_to_rpy(quat_to_rot(view.base_quat)))
    for k, active in ((100, False), (230, True)):
        ph = gait.phase(k, DT, base.gait)
        contact = off.contact(ph, jnp.zeros(4, bool))
        a, b = (c.step(c.init(), view, ph, contact, target, jnp.zeros(6), jnp.zeros(3))[1].command for c in (off, on))
        np.testing.assert_array_equal(b.ang_acc, a.ang_acc)
        np.testing.assert_array_equal(b.rpy[2], a.rpy[2])
        if active:
            np.testing.assert_allclose(b.rpy[:2], rpy[:2], atol=1e-6)
            assert np.abs(np.asarray(a.rpy[:2]) - rpy[:2]).max() > 0.1  # the random state is far from level
        else:
            np.testing.assert_array_equal(b.rpy, a.rpy)


def test_angmom_roll_only_keeps_the_feedback_on_the_headings_roll_axis(mj_model):
    base = _accel(env_preset("versatile"))  # its centroidal options off
    ctrls = [Controller(c, DT, STAND_JOINTS) for c in
             (base, _accel(base, angmom_gain=20.0), _accel(base, angmom_gain=20.0, angmom_roll_only=True),
              _accel(base, angmom_gain=20.0, angmom_pitch_forward=0.0))]
    view = _view(mj_model)
    R = np.asarray(quat_to_rot(view.base_quat))
    fwd = np.array([R[0, 0], R[1, 0]]) / np.hypot(R[0, 0], R[1, 0])
    left = np.array([-fwd[1], fwd[0]])
    # a jump ahead and to the left of the heading: its forward share of the planar speed is 0.8^2 / (0.8^2 + 0.6^2)
    target = jnp.asarray(np.append(np.asarray(view.base_pos[:2]) + 0.8 * fwd + 0.6 * left, 0.5))
    ph = gait.phase(230, DT, base.gait)
    contact = ctrls[0].contact(ph, jnp.zeros(4, bool))
    o, a, r, p = (np.asarray(c.step(c.init(), view, ph, contact, target, jnp.zeros(6), jnp.zeros(3))[1].command.ang_acc)
                  for c in ctrls)
    full, roll, pitch_cut = a - o, r - o, p - o
    assert np.abs(full[:2] - fwd * (fwd @ full[:2])).max() > 1.0  # the full feedback has a pitch part here
    np.testing.assert_allclose(roll[:2], fwd * (fwd @ full[:2]), rtol=1e-4, atol=1e-4)
    np.testing.assert_array_equal(roll[2], 0.0)
    # angmom_pitch_forward = 0: the pitch part (about the heading's left axis) scaled by 1 - 0.64, the roll part kept
    np.testing.assert_allclose(pitch_cut[:2], fwd * (fwd @ full[:2]) + 0.36 * left * (left @ full[:2]), rtol=1e-4,
                               atol=1e-4)
    np.testing.assert_array_equal(pitch_cut[2], full[2])


def test_liftoff_momentum_options_are_validated_and_set_only_in_the_versatile_preset():
    from mjx_jump.config import ENV_PRESETS

    base = dataclasses.replace(env_preset("versatile").accel, **_ANGMOM_OFF)
    for kw, field in (({"angmom_lateral": 0.5}, "angmom_lateral"), ({"angmom_forward": 0.5}, "angmom_forward"),
                      ({"angmom_gain": 10.0, "angmom_ramp": True}, "angmom_ramp"),
                      ({"angmom_free_attitude": True}, "angmom_free_attitude"),
                      ({"angmom_roll_only": True}, "angmom_roll_only"),
                      ({"angmom_gain": 10.0, "angmom_lateral": 9.0}, "angmom_lateral"),
                      ({"angmom_gain": 10.0, "angmom_forward": -9.0}, "angmom_forward")):
        with pytest.raises(ConfigError, match=field):
            dataclasses.replace(base, **kw).validate()
    dataclasses.replace(base, angmom_gain=10.0, angmom_lateral=-0.5, angmom_forward=0.3, angmom_ramp=True,
                        angmom_free_attitude=True, angmom_roll_only=True).validate()
    for name, cfg in ENV_PRESETS.items():
        a = cfg.accel
        assert (a.angmom_forward, a.angmom_ramp, a.angmom_free_attitude, a.angmom_roll_only) == \
            (0.0, False, False, False), name
        on = name == "versatile"  # the lift-off roll target toward the jump's side, no pitch part on forward jumps
        assert (a.angmom_gain > 0.0, a.angmom_lateral > 0.0, a.angmom_pitch_forward == 0.0) == (on, on, on), name
        assert a.angmom_gain_yaw == 0.0, name


def test_angmom_pitch_forward_scales_the_pitch_feedback_of_forward_jumps_only():
    """centroidal.pitch_forward_share: the heading frame's pitch part of the horizontal feedback is scaled by
    1 - (1 - share) fwd^2 / |v|^2 (fwd > 0), the roll part never; sideways, backward and in-place jumps keep all of
    it. accel.angmom_pitch_forward needs angmom_gain > 0 and lies in [0, 1]."""
    acc = jnp.array([0.3, 0.7])
    share = lambda s, v, yaw: np.asarray(centroidal.pitch_forward_share(s, acc, jnp.asarray(v), yaw))
    np.testing.assert_allclose(share(0.0, [1.0, 0.0], 0.0), [0.3, 0.0], atol=1e-7)  # forward: roll kept, no pitch
    np.testing.assert_allclose(share(0.25, [2.0, 0.0], 0.0), [0.3, 0.175], atol=1e-7)
    for v in ([0.0, 1.0], [-1.0, 0.0], [0.0, 0.0], [-0.5, -0.5]):  # sideways, backward, in place, back-diagonal
        np.testing.assert_allclose(share(0.0, v, 0.0), acc, atol=1e-7)
    np.testing.assert_allclose(share(0.0, [1.0, 1.0], 0.0), [0.3, 0.35], atol=1e-7)  # diagonal: half of the cut
    # heading pi/2: world +y is forward, the heading's pitch axis is world -x
    np.testing.assert_allclose(share(0.0, [0.0, 1.0], np.pi / 2), [0.0, 0.7], atol=1e-6)
    np.testing.assert_allclose(share(1.0, [0.0, 1.0], np.pi / 2), acc, atol=1e-6)
    base = env_preset("versatile").accel
    with pytest.raises(ConfigError, match="angmom_pitch_forward"):
        dataclasses.replace(base, angmom_gain=0.0, angmom_lateral=0.0, angmom_pitch_forward=0.5).validate()
    with pytest.raises(ConfigError, match="angmom_pitch_forward"):
        dataclasses.replace(base, angmom_gain=10.0, angmom_pitch_forward=1.5).validate()
