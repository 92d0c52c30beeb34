"""The hand-designed controller (mjx_jump.controller) on hand-made robot views: no physics, no compile of the stack."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import accel, gait, kinematics, swing
from mjx_jump.config import AccelConfig, ConfigError, env_preset, replace
from mjx_jump.controller import Controller
from mjx_jump.robot import STAND_JOINTS, quat_to_rot, rot_to_rpy, rot_z
from mjx_jump.wbc import RobotView

DT = 0.002
N_STANCE = 250  # default gait: 0.5 s stance, 0.5 s swing


def _view(seed=0):
    """A tilted, moving, slightly crouched robot (yaw 0.4 rad, roll/pitch ~0.1 rad)."""
    r = np.random.default_rng(seed)
    rpy = np.array([0.1, -0.08, 0.4])
    cr, cp, cy = np.cos(rpy / 2)
    sr, sp, sy = np.sin(rpy / 2)
    quat = np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy])
    return RobotView(base_pos=jnp.array([0.3, -0.1, 0.26]), base_vel=jnp.array([0.4, 0.1, 0.6]),
                     base_quat=jnp.asarray(quat, jnp.float32), gyro=jnp.array([0.2, -0.3, 0.5]),
                     q=jnp.asarray(STAND_JOINTS + r.uniform(-0.1, 0.1, 12), jnp.float32),
                     qd=jnp.asarray(r.normal(size=12), jnp.float32), mass_matrix=jnp.eye(18), bias=jnp.zeros(18))


def _reference(cfg, view, ph, contact, target):
    """The controller composed by hand from its parts: acceleration controller (zero residual), the paper's stance
    interface, and the swing trajectory in the swing frame (lift-off feet = the current ones)."""
    R = quat_to_rot(view.base_quat)
    yaw = rot_to_rpy(R)[2]
    r_feet = kinematics.foot_positions(view.q)
    early = bool(np.any(contact > 0.5)) and not bool(ph.stance)
    disp = jnp.array([target[0] - view.base_pos[0], target[1] - view.base_pos[1], target[2] - yaw])
    ctrl = accel.accel_controller(cfg.accel, view.base_pos, view.base_vel, (R @ view.gyro)[2],
                                  view.base_pos + R @ r_feet.mean(0), disp,
                                  ph.time_left + (cfg.gait.stance if early else 0.0), cfg.gait.swing,
                                  bool(ph.stance) or early)
    roll, pitch, _ = rot_to_rpy(R)
    frame = rot_z(yaw) @ swing.swing_frame(cfg.swing, roll, pitch)  # swing frame in the world
    R_rp = frame.T @ R
    v_des = jnp.concatenate([ctrl.v_liftoff[:2], jnp.zeros(1)])
    landing = swing.raibert_landing(cfg.swing, frame.T @ view.base_vel, frame.T @ v_des, R_rp)
    pos, vel = swing.swing_trajectory(cfg.swing, r_feet @ R_rp.T, landing, ph.phase_time, cfg.gait.swing)
    return ctrl, R_rp.T @ pos.T, R_rp.T @ vel.T


@pytest.mark.parametrize("k", [10, 200, N_STANCE, N_STANCE + 1])  # stance, late stance, lift-off step, flight
def test_zero_residual_is_the_composed_controller(k):
    cfg = env_preset("residual")
    c = Controller(cfg, DT, STAND_JOINTS)
    view, target = _view(), jnp.array([0.8, 0.2, 0.9])
    ph = gait.phase(k, DT, cfg.gait)
    contact = c.contact(ph, jnp.zeros(4, bool))
    state = c.init()
    if k > N_STANCE:  # in flight: lift-off feet recorded at the lift-off step, from this same view
        state, _, _ = c.step(state, view, gait.phase(N_STANCE, DT, cfg.gait), contact, target, jnp.zeros(6))
    state, inp, prep = c.step(state, view, ph, contact, target, jnp.zeros(6))
    ctrl, foot_pos, foot_vel = _reference(cfg, view, ph, contact, target)
    yaw = rot_to_rpy(quat_to_rot(view.base_quat))[2]
    cmd = inp.command
    np.testing.assert_allclose(cmd.lin_acc, ctrl.action[:3], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(cmd.ang_acc, [0.0, 0.0, ctrl.action[3]], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(cmd.rpy, [ctrl.action[4], ctrl.action[5], yaw], atol=1e-6)
    np.testing.assert_allclose(cmd.pos, view.base_pos)
    np.testing.assert_allclose(cmd.lin_vel, view.base_vel)
    np.testing.assert_allclose(cmd.ang_vel, 0.0)  # the paper's interface (desired_yaw_rate "zero")
    assert bool(prep) == bool(ctrl.use_prep)
    np.testing.assert_array_equal(inp.contact, contact)
    assert inp.joint_target is None
    if k >= N_STANCE:  # flight: the swing legs follow the trajectory; stance legs' targets are unused by the WBC
        np.testing.assert_allclose(inp.foot_pos, foot_pos.T, atol=2e-6)
        np.testing.assert_allclose(inp.foot_vel, foot_vel.T, atol=2e-5)
    if k == N_STANCE:
        assert np.abs(np.asarray(state.liftoff_feet)).max() > 0.05  # recorded
    if k < N_STANCE:
        np.testing.assert_array_equal(state.liftoff_feet, 0.0)  # stance: nothing recorded


def test_residual_adds_the_scaled_clipped_action():
    cfg = env_preset("residual")
    c = Controller(cfg, DT, STAND_JOINTS)
    view, target, ph = _view(1), jnp.array([0.5, 0.0, 0.0]), gait.phase(100, DT, cfg.gait)
    contact = c.contact(ph, jnp.ones(4, bool))
    _, base, _ = c.step(c.init(), view, ph, contact, target, jnp.zeros(6))
    a = jnp.array([0.5, -2.0, 0.1, jnp.nan, 0.3, -0.4])  # -2 clips to -1; NaN reads as 0
    _, res, _ = c.step(c.init(), view, ph, contact, target, a)
    d = np.array([0.5, -1.0, 0.1, 0.0, 0.3, -0.4]) * np.asarray(cfg.action_scale)
    np.testing.assert_allclose(res.command.lin_acc - base.command.lin_acc, d[:3], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(res.command.ang_acc - base.command.ang_acc, [0.0, 0.0, d[3]], atol=1e-5)
    np.testing.assert_allclose(res.command.rpy[:2] - base.command.rpy[:2], d[4:], rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(res.foot_pos, base.foot_pos)  # the residual acts in stance only
    # without the acceleration controller the action is the stance command itself
    po = Controller(env_preset("policy_only"), DT, STAND_JOINTS)
    _, own, _ = po.step(po.init(), view, ph, contact, target, a)
    np.testing.assert_allclose(own.command.lin_acc, d[:3], rtol=1e-6)
    np.testing.assert_allclose(own.command.rpy[:2], d[4:], rtol=1e-6)


def test_early_touchdown_contact():
    c = Controller(env_preset("residual"), DT, STAND_JOINTS)
    touching = jnp.array([True, False, True, False])
    cfg = c.cfg
    np.testing.assert_array_equal(c.contact(gait.phase(10, DT, cfg.gait), touching), 1.0)  # stance: scheduled
    early_flight = gait.phase(N_STANCE + 50, DT, cfg.gait)  # first half of the flight: the schedule's swing
    np.testing.assert_array_equal(c.contact(early_flight, touching), 0.0)
    late_flight = gait.phase(N_STANCE + 200, DT, cfg.gait)  # second half: a touching foot is in stance
    np.testing.assert_array_equal(c.contact(late_flight, touching), [1.0, 0.0, 1.0, 0.0])


def test_early_touchdown_from_moves_the_threshold():
    """gait.early_touchdown_from sets where in the flight a touching foot starts to count as stance."""
    touching = jnp.array([True, False, True, False])
    base = Controller(env_preset("residual"), DT, STAND_JOINTS)
    env = base.cfg
    sooner = Controller(replace(env, gait=replace(env.gait, early_touchdown_from=0.2)), DT, STAND_JOINTS)
    n_flight = int(round(env.gait.swing / DT))
    for frac, default, lowered in ((0.1, 0.0, 0.0), (0.3, 0.0, 1.0), (0.6, 1.0, 1.0)):
        ph = gait.phase(N_STANCE + int(frac * n_flight), DT, env.gait)
        np.testing.assert_array_equal(base.contact(ph, touching), np.array([1, 0, 1, 0]) * default, err_msg=frac)
        np.testing.assert_array_equal(sooner.contact(ph, touching), np.array([1, 0, 1, 0]) * lowered, err_msg=frac)
    # 0 counts a touch from the first step of the flight; the schedule's stance is untouched by the field
    first = Controller(replace(env, gait=replace(env.gait, early_touchdown_from=0.0)), DT, STAND_JOINTS)
    np.testing.assert_array_equal(first.contact(gait.phase(N_STANCE, DT, env.gait), touching), [1, 0, 1, 0])
    np.testing.assert_array_equal(first.contact(gait.phase(10, DT, env.gait), jnp.zeros(4, bool)), 1.0)


def test_landing_yaw_hold_feedforward_from_follows_the_jumps_commanded_yaw():
    """env.landing_yaw_hold_feedforward_from in the controller: in an early touch-down, a jump whose commanded yaw
    (target's minus jump start's) reaches the threshold gets the feed-forward hold's command, one below it (no turn)
    the plain hold's, each bit for bit; 0 (the default) is the feed-forward hold for every jump, as before. The
    jump start is required with the option."""
    base = replace(env_preset("versatile"), landing_yaw_hold_feedforward=False, landing_yaw_hold_feedforward_from=0.0)
    ff_cfg = replace(base, landing_yaw_hold_feedforward=True)
    split = replace(ff_cfg, landing_yaw_hold_feedforward_from=0.8)
    plain, ff, c = (Controller(cfg, DT, STAND_JOINTS) for cfg in (base, ff_cfg, split))
    view = _view(2)
    ph = gait.phase(N_STANCE + 200, DT, base.gait)  # late flight
    contact = c.contact(ph, jnp.array([True, False, True, False]))  # an early touch-down
    start = jnp.array([0.3, -0.1, 0.35])

    def cmd(ctrl, dyaw, **kw):
        target = jnp.array([0.6, 0.1, 0.35 + dyaw])
        return ctrl.step(ctrl.init(), view, ph, contact, target, jnp.zeros(6), **kw)[1].command.to_vector()

    for dyaw, want in ((1.571, ff), (-0.9, ff), (0.0, plain), (0.5, plain)):
        np.testing.assert_array_equal(cmd(c, dyaw, jump_start=start), cmd(want, dyaw), err_msg=str(dyaw))
    assert np.abs(cmd(ff, 0.5) - cmd(plain, 0.5)).max() > 0.1  # the two holds differ where it matters
    np.testing.assert_array_equal(cmd(ff, 0.5, jump_start=start), cmd(ff, 0.5))  # default: jump_start unused
    with pytest.raises(ValueError, match="jump_start"):
        cmd(c, 0.5)


@pytest.mark.parametrize("bad", [-0.1, 1.5])
def test_early_touchdown_from_validated(bad):
    env = env_preset("residual")
    with pytest.raises(ConfigError, match=r"GaitConfig\.early_touchdown_from"):
        replace(env, gait=replace(env.gait, early_touchdown_from=bad)).validate()


def test_e2e_holds_joint_targets_through_the_motors():
    cfg = env_preset("e2e")
    stand = STAND_JOINTS
    c = Controller(cfg, DT, stand)
    assert c.action_size == 12 and c.e2e_hold == 10
    view = _view()
    state = c.init()
    np.testing.assert_allclose(state.joint_target, stand, rtol=1e-6)
    acts = jax.random.uniform(jax.random.PRNGKey(0), (25, 12), minval=-1.5, maxval=1.5).at[20, 3].set(jnp.nan)
    targets = []
    for k in range(25):
        ph = gait.phase(k, DT, cfg.gait)
        state, inp, prep = c.step(state, view, ph, c.contact(ph, jnp.ones(4, bool)), jnp.zeros(3), acts[k])
        assert inp.command is None and inp.contact is None and not bool(prep)
        np.testing.assert_array_equal(inp.joint_target, state.joint_target)
        targets.append(np.asarray(inp.joint_target))
    for k in range(25):
        a = np.nan_to_num(np.clip(np.asarray(acts[k - k % 10]), -1.0, 1.0), nan=0.0)  # held from the last 50 Hz tick
        np.testing.assert_allclose(targets[k], stand + cfg.e2e_scale * a, rtol=1e-6, atol=1e-6)


def test_predicted_flight_on_handmade_liftoffs():
    cfg = env_preset("versatile").swing  # landing_height 0.30, min_flight 0.15
    g = 9.81
    # at the touch-down height: the symmetric ballistic flight 2 vz / g
    np.testing.assert_allclose(swing.predicted_flight(cfg, 0.30, 1.2, 0.5), 2 * 1.2 / g, rtol=1e-6)
    # 5 cm above it: the extra fall after the apex
    np.testing.assert_allclose(swing.predicted_flight(cfg, 0.35, 1.0, 0.5), (1.0 + np.sqrt(1.0 + 2 * g * 0.05)) / g,
                               rtol=1e-6)
    assert float(swing.predicted_flight(cfg, 0.30, 4.0, 0.5)) == pytest.approx(0.5)  # clipped to the schedule
    assert float(swing.predicted_flight(cfg, 0.25, -0.5, 0.5)) == pytest.approx(0.15)  # below and falling: min


def test_swing_reaches_landing_points_at_the_predicted_touchdown():
    cfg = env_preset("versatile").swing
    r = np.random.default_rng(3)
    lift, land = jnp.asarray(r.normal(0, 0.1, (4, 3))), jnp.asarray(r.normal(0, 0.1, (4, 3)))
    t_pred = swing.predicted_flight(cfg, 0.31, 1.1, 0.5)
    pos, vel = swing.swing_trajectory(cfg, lift, land, t_pred, t_pred)
    np.testing.assert_allclose(pos, land, atol=1e-6)  # at the landing points, clearance retraction gone
    np.testing.assert_allclose(vel[:, 0:2], 0.0, atol=1e-6)
    # timed to the schedule, the same instant is mid-swing: the feet are still retracted and on their way
    pos_s, _ = swing.swing_trajectory(cfg, lift, land, t_pred, 0.5)
    assert np.abs(np.asarray(pos_s - land)).max() > 0.02


def test_flight_timing_in_the_controller():
    base = env_preset("versatile")
    timed = replace(base, **{"swing.flight_timing": True}).validate()
    assert Controller(base, DT, STAND_JOINTS).init().flight_time is None  # off: the state carries nothing new
    c = Controller(timed, DT, STAND_JOINTS)
    view, target = _view(2), jnp.array([0.0, 1.0, 0.0])
    view = view.replace(base_pos=view.base_pos.at[2].set(0.32), base_vel=view.base_vel.at[2].set(1.0))
    ph0 = gait.phase(N_STANCE, DT, base.gait)  # the lift-off step
    contact = c.contact(ph0, jnp.zeros(4, bool))
    state, _, _ = c.step(c.init(), view, ph0, contact, target, jnp.zeros(6), jnp.zeros(3))
    expected = swing.predicted_flight(timed.swing, 0.32, 1.0, base.gait.swing)
    np.testing.assert_allclose(state.flight_time, expected, rtol=1e-6)
    assert 0.15 < float(expected) < 0.3
    # later in flight the prediction is held (a different view does not change it) and times the swing: at the
    # predicted touch-down the feet command is the held landing point with zero velocity
    k = N_STANCE + int(np.ceil(float(expected) / DT))
    state2, inp, _ = c.step(state, _view(2), gait.phase(k, DT, base.gait), contact, target, jnp.zeros(6), jnp.zeros(3))
    np.testing.assert_array_equal(state2.flight_time, state.flight_time)
    np.testing.assert_allclose(inp.foot_vel, 0.0, atol=1e-5)
    # a lift-off whose predicted flight is the schedule commands the same feet as the scheduled timing
    fast = view.replace(base_vel=view.base_vel.at[2].set(4.0))
    d = Controller(base, DT, STAND_JOINTS)
    s_t, s_d = c.init(), d.init()
    for kk in (N_STANCE, N_STANCE + 60):
        s_t, i_t, _ = c.step(s_t, fast, gait.phase(kk, DT, base.gait), contact, target, jnp.zeros(6), jnp.zeros(3))
        s_d, i_d, _ = d.step(s_d, fast, gait.phase(kk, DT, base.gait), contact, target, jnp.zeros(6), jnp.zeros(3))
        np.testing.assert_allclose(i_t.foot_pos, i_d.foot_pos, atol=1e-6)
        np.testing.assert_allclose(i_t.foot_vel, i_d.foot_vel, atol=1e-5)


def test_flight_timing_validation():
    with pytest.raises(ConfigError, match="swing.min_flight = 0.6: must be at most gait.swing"):
        env_preset("versatile", **{"swing.flight_timing": True, "swing.min_flight": 0.6})
    with pytest.raises(ConfigError, match="SwingConfig.min_flight = 0.01"):
        env_preset("versatile", **{"swing.min_flight": 0.01})
    with pytest.raises(ConfigError, match="SwingConfig.flight_timing"):
        env_preset("versatile", **{"swing.flight_timing": 1.0})


def test_yaw_spin_time_holds_a_turns_stance_heading_until_the_push_end():
    """accel.yaw_spin_time in the controller: in the scheduled stance of a jump-turn, more than yaw_spin_time before
    lift-off, the body command asks for no yaw acceleration and a zero yaw rate (the versatile preset commands the
    lift-off yaw rate, which spins the trunk over its planted feet from the stance's start); within yaw_spin_time
    of lift-off, and for a jump turning less than yaw_spin_from x the flight at any time, the command is the
    option-off one bit for bit; on in the versatile preset only."""
    held = env_preset("versatile")
    base = replace(held, accel=replace(held.accel, yaw_spin_time=0.0))
    c0, c1 = Controller(base, DT, STAND_JOINTS), Controller(held, DT, STAND_JOINTS)
    view = _view(3)
    yaw = float(rot_to_rpy(quat_to_rot(view.base_quat))[2])

    def cmd(ctrl, k, dyaw):
        ph = gait.phase(k, DT, base.gait)
        target = jnp.array([0.9, 0.3, yaw + dyaw])
        start = jnp.array([0.3, -0.1, yaw])
        return ctrl.step(ctrl.init(), view, ph, ctrl.contact(ph, jnp.ones(4, bool)), target, jnp.zeros(6),
                         jump_start=start)[1].command

    turn = 1.2  # rad: 2.4 rad/s at lift-off, beyond yaw_spin_from
    for k in (20, 150, N_STANCE - 76):  # 0.46, 0.2 and 0.152 s to lift-off: held
        a, b = cmd(c1, k, turn), cmd(c0, k, turn)
        assert float(a.ang_vel[2]) == 0.0 and float(a.ang_acc[2]) == 0.0, k
        assert abs(float(b.ang_vel[2])) > 1.0, k  # off: the lift-off yaw rate from the stance's start
        np.testing.assert_array_equal(np.asarray(a.lin_acc), np.asarray(b.lin_acc))  # the push itself untouched
    # the acceleration controller's own yaw acceleration, where its planar push is feasible (per-axis fallback)
    on_cfg = AccelConfig(per_axis_fallback=True, yaw_spin_time=0.15)
    off_cfg = replace(on_cfg, yaw_spin_time=0.0)

    def acc(cfg, t_left, dyaw):
        return accel.accel_controller(cfg, jnp.array([0.0, 0.0, 0.27]), jnp.zeros(3), 0.0, jnp.array([0.0, 0.0, 0.023]),
                                      jnp.array([0.02, 0.0, dyaw]), t_left, 0.5, jnp.asarray(True))

    for t_left, dyaw, held_now in ((0.3, turn, True), (0.2, turn, True), (0.1, turn, False), (0.3, 0.2, False)):
        a, b = acc(on_cfg, t_left, dyaw), acc(off_cfg, t_left, dyaw)
        assert bool(a.yaw_held) == held_now and b.yaw_held is None
        assert abs(float(b.action[3])) > 1.0
        if held_now:
            assert float(a.action[3]) == 0.0
            np.testing.assert_array_equal(np.asarray(a.action[0:3]), np.asarray(b.action[0:3]))
        else:
            np.testing.assert_array_equal(np.asarray(a.action), np.asarray(b.action))
    for k, dyaw in ((N_STANCE - 75, turn), (N_STANCE - 10, turn), (20, 0.2), (150, -0.2)):  # the window; small turns
        np.testing.assert_array_equal(cmd(c1, k, dyaw).to_vector(), cmd(c0, k, dyaw).to_vector(), err_msg=str(k))
    with pytest.raises(ConfigError, match="yaw_spin_time"):
        replace(base.accel, yaw_spin_time=-0.1).validate()
    from mjx_jump.config import ENV_PRESETS
    for name, env_cfg in ENV_PRESETS.items():  # the paper's presets keep the spin-up over the whole stance
        assert env_cfg.accel.yaw_spin_time == (0.15 if name == "versatile" else 0.0), name


def test_descent_max_keeps_the_stance_command_above_free_fall():
    """accel.descent_max: in the push crouch's window ("crouch") or anywhere in the stance ("stance", the landing
    included) a trunk high above its preparation pose is commanded no faster a descent than descent_max (the
    versatile preset's stiff pose PD asks for more than g, which only pulling feet can give); elsewhere, and where
    the command sinks slower, bit for bit the preset's; off in every preset."""
    from mjx_jump.config import ENV_PRESETS
    base = env_preset("versatile").accel
    crouch = replace(base, descent_max=8.0)
    stance = replace(crouch, descent_where="stance")

    def acc(cfg, t_left, z, vz=0.0):
        feet = jnp.array([[0.19, -0.05, 0.02], [0.19, 0.05, 0.02], [-0.19, -0.05, 0.02], [-0.19, 0.05, 0.02]])
        return accel.accel_controller(cfg, jnp.array([0.0, 0.0, z]), jnp.array([0.0, 0.0, vz]), 0.0,
                                      jnp.array([0.0, 0.0, 0.02]), jnp.array([0.9, 0.0, 0.0]), t_left, 0.5,
                                      jnp.asarray(True), feet=feet, yaw=0.0).action

    a_off, a_on = acc(base, 0.29, 0.21), acc(crouch, 0.29, 0.21)
    assert float(a_off[2]) < -9.81  # the preset: beyond free fall at the crouch's start
    assert float(a_on[2]) == pytest.approx(-8.0)
    np.testing.assert_array_equal(np.delete(np.asarray(a_on), 2), np.delete(np.asarray(a_off), 2))
    np.testing.assert_array_equal(np.asarray(acc(stance, 0.29, 0.21)), np.asarray(a_on))
    # a landing: the trunk high above the pose, 0.6 s before lift-off
    l_off, l_crouch, l_stance = acc(base, 0.6, 0.36), acc(crouch, 0.6, 0.36), acc(stance, 0.6, 0.36)
    assert float(l_off[2]) < -9.81
    np.testing.assert_array_equal(np.asarray(l_crouch), np.asarray(l_off))  # "crouch" leaves the landing alone
    assert float(l_stance[2]) == pytest.approx(-8.0)
    np.testing.assert_array_equal(np.delete(np.asarray(l_stance), 2), np.delete(np.asarray(l_off), 2))
    for cfg in (crouch, stance):
        for t_left, z, vz in ((0.29, 0.09, -0.3), (0.1, 0.08, 0.5), (0.6, 0.2, -1.0)):  # sinking slower
            np.testing.assert_array_equal(np.asarray(acc(cfg, t_left, z, vz)), np.asarray(acc(base, t_left, z, vz)))
    with pytest.raises(ConfigError, match="descent_max"):
        replace(base, descent_max=10.0).validate()
    with pytest.raises(ConfigError, match="descent_max"):
        AccelConfig(descent_max=8.0).validate()
    AccelConfig(descent_max=8.0, descent_where="stance").validate()
    with pytest.raises(ConfigError, match="descent_where"):
        replace(base, descent_where="flight").validate()
    for name, env_cfg in ENV_PRESETS.items():
        assert env_cfg.accel.descent_max == 0.0, name
