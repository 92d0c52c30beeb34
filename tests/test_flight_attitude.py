"""The flight attitude task through the legs (swing.flight_attitude): its momentum balance against MuJoCo's, a flight
in MuJoCo with and without it, the controller's option (off by default, stance untouched) and its config."""
import dataclasses
import os
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mjx_jump import centroidal, gait, kinematics, swing
from mjx_jump.config import ENV_PRESETS, ConfigError, SwingConfig, env_preset
from mjx_jump.controller import Controller
from mjx_jump.robot import STAND_JOINTS, TORQUE_LIMIT, rot_to_rpy, stand_qpos
from mjx_jump.wbc import RobotView

sys.path.insert(0, os.path.dirname(__file__))
from test_centroidal import DT, mujoco_data  # noqa: E402
ON = SwingConfig(flight_attitude=True, flight_attitude_kp=10.0, flight_attitude_max=0.6).validate()


def _tilted_state(m, seed):
    """A tilted, moving robot with bent legs and moving joints, in the air."""
    r = np.random.default_rng(seed)
    qpos = stand_qpos()
    qpos[2] = 1.0
    qpos[3:7] = Rotation.from_euler("xyz", [0.25, -0.15, 0.7]).as_quat(scalar_first=True)
    qpos[7:] += r.uniform(-0.3, 0.3, 12)
    qvel = np.concatenate([[0.2, 1.4, 1.5], r.normal(size=3), r.normal(size=12) * 4.0])
    return mujoco_data(m, qpos, qvel)


def _f32(*a):
    return [jnp.asarray(np.asarray(x), jnp.float32) for x in a]


def test_momentum_matrix_is_mujocos_subtree_angmom(mj_model):
    d, M = _tilted_state(mj_model, 0)
    Mj, quat, qvel = _f32(M, d.qpos[3:7], d.qvel)
    C = centroidal.momentum_matrix(Mj, quat)
    np.testing.assert_allclose(C @ qvel, d.subtree_angmom[1], rtol=2e-3, atol=2e-4)
    np.testing.assert_allclose(C[:, 0:3], 0.0, atol=2e-5)  # translation carries no momentum about the CoM
    np.testing.assert_allclose(C @ qvel, centroidal.angular_momentum(Mj, quat, qvel), rtol=1e-5, atol=1e-6)


def _angmom(m, d, w, qd):
    """MuJoCo's angular momentum of the whole robot about its centre of mass at d's pose, trunk rate w, joint rates qd."""
    d2, _ = mujoco_data(m, d.qpos, np.concatenate([d.qvel[0:3], w, qd]))
    return d2.subtree_angmom[1].copy()


@pytest.mark.parametrize("seed, share", [(1, (1.0, 1.0, 0.0)), (2, (1.0, 0.0, 0.0)), (4, (1.0, 1.0, 1.0)),
                                         (5, (0.5, 0.5, 0.0))])
def test_targets_carry_the_whole_robots_momentum(mj_model, seed, share):
    """The joint rates of the task's foot velocities, with the trunk at the rate it plans (on a commanded axis
    (1 - share) x the rate the swing alone leaves it + share x kp x the attitude error; free axes: whatever the
    momentum leaves), give the robot the angular momentum MuJoCo gives its current state; the targets are the
    nominal ones turned rigidly about the centre of mass by the counter-rotation, on the commanded axes only."""
    cfg = dataclasses.replace(ON, flight_attitude_share=share).validate()
    d, M = _tilted_state(mj_model, seed)
    r = np.random.default_rng(seed + 10)
    q = d.qpos[7:]
    nominal = np.asarray(kinematics.foot_positions(jnp.asarray(q, jnp.float32))) + r.normal(size=(4, 3)) * 0.02
    nominal_vel = r.normal(size=(4, 3)) * 0.5
    rotation = np.array([0.1, -0.05, 0.03]) * (np.array(share) > 0)
    Mj, quat, gyro, qj, qd, pos, vel, rot = _f32(M, d.qpos[3:7], d.qvel[3:6], q, d.qvel[6:], nominal, nominal_vel,
                                                 rotation)
    R = d.xmat[1].reshape(3, 3)
    heading = float(rot_to_rpy(jnp.asarray(R))[2]) + 0.2
    rpy_des = jnp.array([0.0, 0.0, heading])
    fa = swing.flight_attitude(cfg, Mj, quat, gyro, qj, qd, rpy_des, pos, vel, rot, DT, jnp.array(True))

    J = np.asarray(kinematics.leg_jacobians(qj))
    joint_rates = lambda v: np.concatenate([np.linalg.solve(J[i], np.asarray(v[i])) for i in range(4)])
    Rc = Rotation.from_rotvec(rotation).as_matrix()
    qd0 = joint_rates(nominal_vel @ Rc.T)  # the turned nominal targets' rates, without a new counter-rotation
    L0 = _angmom(mj_model, d, np.zeros(3), qd0)
    C_w = np.stack([_angmom(mj_model, d, e, qd0) - L0 for e in np.eye(3)], axis=1)
    w_free = np.linalg.solve(C_w, d.subtree_angmom[1] - L0)  # the trunk's rate if the legs did only that
    R_des = Rotation.from_euler("z", heading).as_matrix()  # level, turned 0.2 rad
    w_fb = cfg.flight_attitude_kp * R.T @ Rotation.from_matrix(R_des @ R.T).as_rotvec()
    held = np.array(share) > 0
    want = (1 - np.array(share)) * w_free + np.array(share) * w_fb
    np.testing.assert_allclose(fa.trunk_rate[held], want[held], rtol=2e-3, atol=2e-3)
    np.testing.assert_allclose(_angmom(mj_model, d, np.asarray(fa.trunk_rate), joint_rates(fa.foot_vel)),
                               d.subtree_angmom[1], rtol=3e-3, atol=5e-4)

    # the targets: the nominal ones turned about the centre of mass (trunk frame), moving with the counter-rotation
    c = R.T @ (d.subtree_com[1] - d.xpos[1])
    np.testing.assert_allclose(fa.foot_pos, c + (nominal - c) @ Rc.T, atol=2e-4)
    rate = (np.asarray(fa.rotation) - rotation) / DT
    np.testing.assert_array_equal(rate[~held], 0.0)
    assert np.abs(rate[held]).min() > 0.05
    np.testing.assert_allclose(fa.foot_vel, nominal_vel @ Rc.T + np.cross(rate, np.asarray(fa.foot_pos) - c),
                               rtol=1e-3, atol=2e-3)
    # inactive: the counter-rotation held, the feet turned by it but not moved by it
    off = swing.flight_attitude(cfg, Mj, quat, gyro, qj, qd, rpy_des, pos, vel, rot, DT, jnp.array(False))
    np.testing.assert_array_equal(off.rotation, rot)
    np.testing.assert_allclose(off.foot_vel, nominal_vel @ Rc.T, atol=1e-6)


def _flight(m, on: bool, steps: int = 120):
    """A flight in MuJoCo (high above the floor): lift-off feet on the right of the hips (the end of a leftward
    push), swung under the hips and to their left, as swing.swing_trajectory does; the motors' impedance law alone
    (robot.motor_torque's default gains, no feed-forward) tracks the IK of the targets."""
    lo = np.asarray(kinematics.feet_under_hips(0.30)) + np.array([0.0, -0.06, 0.0])
    land = np.asarray(kinematics.feet_under_hips(0.28)) + np.array([0.0, 0.05, 0.0])
    cfg = ON if on else SwingConfig()
    lo, land = _f32(lo, land)

    @jax.jit
    def targets(M, quat, gyro, q, qd, t, rotation):
        pos, vel = swing.swing_trajectory(cfg, lo, land, t, 0.24)
        if on:
            fa = swing.flight_attitude(cfg, M, quat, gyro, q, qd, jnp.zeros(3), pos, vel, rotation, DT,
                                       jnp.array(True))
            pos, vel, rotation = fa.foot_pos, fa.foot_vel, fa.rotation
        J = kinematics.leg_jacobians(q)
        return kinematics.inverse_kinematics(pos), kinematics.solve_legs(J, vel).reshape(12), rotation

    qpos = stand_qpos()
    qpos[2] = 1.0
    qpos[7:] = np.asarray(kinematics.inverse_kinematics(lo))
    d, M = mujoco_data(m, qpos, np.concatenate([[0.0, 1.4, 1.5], np.zeros(15)]))
    L0 = d.subtree_angmom[1].copy()
    rotation, rpy = jnp.zeros(3), []
    for k in range(steps):
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        q_des, qd_des, rotation = targets(*_f32(M, d.qpos[3:7], d.qvel[3:6], d.qpos[7:], d.qvel[6:]),
                                          jnp.float32(k * DT), rotation)
        tau = 100.0 * (np.asarray(q_des) - d.qpos[7:]) + 2.0 * (np.asarray(qd_des) - d.qvel[6:])
        d.ctrl[:] = np.clip(tau, -TORQUE_LIMIT, TORQUE_LIMIT)
        mujoco.mj_step(m, d)
        rpy.append(np.asarray(rot_to_rpy(jnp.asarray(d.xmat[1].reshape(3, 3)))))
    mujoco.mj_subtreeVel(m, d)
    return np.array(rpy), d, L0, np.asarray(rotation)


def test_a_flight_in_mujoco_keeps_the_trunk_level_with_the_task(mj_model):
    rpy_off, d_off, L0, _ = _flight(mj_model, on=False)
    rpy_on, d_on, L0_on, rotation = _flight(mj_model, on=True)
    np.testing.assert_allclose(L0_on, L0)
    for d in (d_off, d_on):  # no contact: the angular momentum about the centre of mass is conserved
        assert d.ncon == 0
        np.testing.assert_allclose(d.subtree_angmom[1], L0, atol=5e-3)
    roll_off, roll_on = np.abs(rpy_off[:, 0]).max(), np.abs(rpy_on[:, 0]).max()
    assert roll_off > 0.1  # the swing alone rolls the trunk (the legs' reaction)
    assert roll_on < 0.15 * roll_off and roll_on < 0.03
    assert np.abs(rpy_on[:, 1]).max() < 0.03
    assert -ON.flight_attitude_max < rotation[0] < -0.05  # the legs took the roll instead (feet swung back)


def _view(m):
    d, M = _tilted_state(m, 3)
    return RobotView(*_f32(d.qpos[0:3], d.qvel[0:3], d.qpos[3:7], d.qvel[3:6], d.qpos[7:], d.qvel[6:], M),
                     bias=jnp.zeros(18))


def test_the_controller_option_acts_in_flight_only(mj_model):
    base = env_preset("versatile")
    cfg = dataclasses.replace(base, swing=dataclasses.replace(base.swing, flight_attitude=True)).validate()
    off, on = Controller(base, DT, STAND_JOINTS), Controller(cfg, DT, STAND_JOINTS)
    assert off.init().flight_rotation is None
    view, target = _view(mj_model), jnp.array([0.1, 0.9, 0.0])
    s_off, s_on = off.init(), on.init()
    for k in (100, 249, 250, 251, 252, 253):  # stance, last stance step, lift-off, flight
        ph = gait.phase(k, DT, cfg.gait)
        contact = off.contact(ph, jnp.zeros(4, bool))
        s_off, a, _ = off.step(s_off, view, ph, contact, target, jnp.zeros(6), jnp.zeros(3))
        s_on, b, _ = on.step(s_on, view, ph, contact, target, jnp.zeros(6), jnp.zeros(3))
        jax.tree.map(np.testing.assert_array_equal, b.command, a.command)
        np.testing.assert_array_equal(b.contact, a.contact)
        np.testing.assert_array_equal(s_on.liftoff_feet, s_off.liftoff_feet)
        if k < 250:  # stance: the stack's input bit-identical, no counter-rotation
            np.testing.assert_array_equal(b.foot_pos, a.foot_pos)
            np.testing.assert_array_equal(b.foot_vel, a.foot_vel)
            np.testing.assert_array_equal(s_on.flight_rotation, 0.0)
        else:
            assert np.abs(np.asarray(b.foot_vel - a.foot_vel)).max() > 1e-3
    assert 0.0 < np.abs(np.asarray(s_on.flight_rotation)).max() <= cfg.swing.flight_attitude_max
    # an early touch-down holds the counter-rotation; the next stance clears it
    ph = gait.phase(400, DT, cfg.gait)
    held, _, _ = on.step(s_on, view, ph, on.contact(ph, jnp.ones(4, bool)), target, jnp.zeros(6), jnp.zeros(3))
    np.testing.assert_array_equal(held.flight_rotation, s_on.flight_rotation)
    cleared, _, _ = on.step(s_on, view, gait.phase(500, DT, cfg.gait), jnp.ones(4), target, jnp.zeros(6), jnp.zeros(3))
    np.testing.assert_array_equal(cleared.flight_rotation, 0.0)


def test_flight_attitude_is_off_by_default_and_validated():
    assert SwingConfig().flight_attitude is False
    assert not any(p.swing.flight_attitude for p in ENV_PRESETS.values())
    for field, value in (("flight_attitude", 1), ("flight_attitude_kp", -1.0), ("flight_attitude_max", 0.0),
                         ("flight_attitude_max", 2.0), ("flight_attitude_share", (1.0, 1.2, 0.0)),
                         ("flight_attitude_share", (1.0, 1.0))):
        with pytest.raises(ConfigError, match=field):
            SwingConfig(**{field: value}).validate()
