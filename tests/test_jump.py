"""Pronking pieces: schedule, acceleration controller, swing trajectory, reward, termination, one real jump."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import accel, gait, kinematics, swing
from mjx_jump.config import AccelConfig, ConfigError, EstimatorConfig, GaitConfig, SwingConfig, env_preset
from mjx_jump.env import make_env, reward_terms, terminated

DT = 0.002


def test_schedule_timing():
    cfg = GaitConfig()
    p = lambda k: jax.tree.map(np.asarray, gait.phase(k, DT, cfg))
    a = p(0)
    assert a.stance and a.cycle_start and a.cycle == 0 and np.all(a.contact == 1)
    assert np.isclose(a.time_left, 0.5) and np.isclose(a.cycle_time_left, 1.0)
    b = p(249)
    assert b.stance and np.isclose(b.time_left, 0.002) and np.isclose(b.phase_time, 0.498)
    c = p(250)
    assert not c.stance and np.all(c.contact == 0) and np.isclose(c.phase_time, 0.0) and np.isclose(c.time_left, 0.5)
    d = p(499)
    assert not d.stance and np.isclose(d.cycle_time_left, 0.002)
    e = p(500 * 7 + 3)
    assert e.cycle == 7 and e.stance and not e.cycle_start and np.isclose(e.phase_time, 0.006)
    f = gait.phase(0, DT, GaitConfig(stance=0.3, swing=0.4))
    assert np.isclose(float(f.time_left), 0.3) and np.isclose(float(f.cycle_time_left), 0.7)


def test_touchdown_clock_moves_to_the_next_cycle_at_a_late_touch_down():
    """gait.touchdown_clock on hand-made clocks: off it never moves; on, a touch-down in the late flight (from
    early_touchdown_from of it) moves the clock to the next cycle's first step, one in the early flight or in the
    stance does not, and fewer than touchdown_feet feet do not count."""
    n_stance, n_cycle = 250, 500
    on = GaitConfig(touchdown_reset=True)
    clk = lambda k, feet, cfg=on: int(gait.touchdown_clock(k, jnp.arange(4) < feet, DT, cfg))
    for k in (10, n_stance + 50, n_stance + 200, 3 * n_cycle + n_stance + 249):
        assert clk(k, 4, GaitConfig()) == k  # off: the step count's schedule
    assert clk(n_stance + 124, 4) == n_stance + 124  # first half of the flight: the schedule's swing
    assert clk(n_stance + 125, 1) == n_cycle  # from early_touchdown_from = 0.5 of it: the next cycle starts
    assert clk(3 * n_cycle + n_stance + 249, 2) == 4 * n_cycle  # also at the flight's last step
    assert clk(n_stance + 200, 0) == n_stance + 200  # no foot down: the flight goes on
    for k in (0, 10, n_stance - 1, n_cycle + 3):  # in the stance a touching foot is the schedule's
        assert clk(k, 4) == k
    assert bool(gait.phase(clk(n_stance + 200, 4), DT, on).cycle_start)
    two = GaitConfig(touchdown_reset=True, touchdown_feet=2)
    assert clk(n_stance + 200, 1, two) == n_stance + 200 and clk(n_stance + 200, 2, two) == n_cycle
    late = GaitConfig(touchdown_reset=True, early_touchdown_from=0.8)
    assert clk(n_stance + 150, 4, late) == n_stance + 150 and clk(n_stance + 200, 4, late) == n_cycle
    hold = GaitConfig(touchdown_reset=True, touchdown_hold=0.1)  # 50 steps of landing before the next stance
    assert clk(n_stance + 125, 4, hold) == n_cycle - 50 and clk(n_cycle - 50, 4, hold) == n_cycle - 50
    assert clk(n_cycle - 20, 4, hold) == n_cycle - 20  # already later than the hold: the clock runs on
    # the same late-flight rule as Controller.contact's early touch-down
    assert not bool(gait.late_swing(gait.phase(n_stance + 124, DT, on), on))
    assert bool(gait.late_swing(gait.phase(n_stance + 125, DT, on), on))


def test_touchdown_reset_validated_and_off_in_every_preset():
    from mjx_jump.config import ENV_PRESETS
    assert not any(c.gait.touchdown_reset for c in ENV_PRESETS.values())
    with pytest.raises(ConfigError, match=r"GaitConfig\.touchdown_feet"):
        env_preset("versatile", **{"gait.touchdown_reset": True, "gait.touchdown_feet": 5})
    with pytest.raises(ConfigError, match=r"gait\.touchdown_feet = 2: needs gait\.touchdown_reset"):
        env_preset("versatile", **{"gait.touchdown_feet": 2})
    with pytest.raises(ConfigError, match=r"gait\.touchdown_hold = 0.1: needs gait\.touchdown_reset"):
        env_preset("versatile", **{"gait.touchdown_hold": 0.1})
    with pytest.raises(ConfigError, match=r"GaitConfig\.touchdown_reset"):
        env_preset("versatile", **{"gait.touchdown_reset": 1.0})


def test_deploy_refuses_the_touchdown_clock(tmp_path):
    """The deployed controller runs on the step count's schedule: the bundle export and the step function's config
    refuse gait.touchdown_reset, naming it, before writing anything."""
    from mjx_jump.deploy.step import nominal
    from mjx_jump.export import export_bundle
    cfg = env_preset("versatile", **{"gait.touchdown_reset": True})
    with pytest.raises(ConfigError, match=r"gait\.touchdown_reset"):
        nominal(cfg)
    with pytest.raises(ConfigError, match=r"gait\.touchdown_reset"):
        export_bundle(str(tmp_path / "b"), cfg)
    assert list(tmp_path.iterdir()) == []


def test_liftoff_velocity_formulas():
    v = np.asarray(accel.liftoff_velocity(jnp.array([1.0, -0.2, 0.5]), 0.5))
    np.testing.assert_allclose(v, [2.0, -0.4, 0.5 * 9.81 * 0.5, 1.0], rtol=1e-6)
    # ballistic check: v_z gives a flight of exactly t_swing back to the lift-off height
    assert np.isclose(2 * v[2] / 9.81, 0.5)


def _ctrl(cfg, pos, vel, disp, t_left, stance=True):
    return accel.accel_controller(cfg, jnp.asarray(pos), jnp.asarray(vel), 0.0, jnp.array([0.0, 0.0, 0.023]),
                                  jnp.asarray(disp), t_left, 0.5, jnp.asarray(stance))


def test_acceleration_tracks_liftoff_velocity_inside_box():
    cfg = AccelConfig()
    # late in stance, already moving up fast: the prediction stays in the box, a_des = (v_lo - v) / t
    out = _ctrl(cfg, [0.0, 0.0, 0.30], [0.2, 0.0, 2.0], [0.4, 0.0, 0.2], 0.02)
    assert not bool(out.use_prep)
    t = 0.05  # min_time_left
    np.testing.assert_allclose(out.action[:3], np.clip((np.array([0.8, 0.0, 2.4525]) - [0.2, 0.0, 2.0]) / t,
                                                       -np.array(cfg.max_lin_acc), cfg.max_lin_acc), rtol=1e-5)
    np.testing.assert_allclose(out.action[3], (0.4 - 0.0) / t, rtol=1e-5)
    np.testing.assert_allclose(out.action[4:], 0.0)
    np.testing.assert_allclose(out.liftoff_pos, accel.predict_liftoff(jnp.array([0.0, 0.0, 0.30]),
                                                                      jnp.array([0.2, 0.0, 2.0]),
                                                                      out.action[:3], 0.02), rtol=1e-6)


def test_preparation_pose_fallback_when_liftoff_leaves_box():
    cfg = AccelConfig()
    # start of stance, at rest: reaching 2.45 m/s at constant acceleration over 0.5 s would end 0.6 m higher
    out = _ctrl(cfg, [0.0, 0.0, 0.27], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.5)
    assert bool(out.use_prep)
    assert float(out.liftoff_pos[2]) - 0.023 > cfg.box_z[1]
    prep_z = 0.023 + cfg.prep_height
    np.testing.assert_allclose(out.action[2], cfg.prep_kp * (prep_z - 0.27), rtol=1e-5)  # down toward the crouch
    assert float(out.action[2]) < 0
    # horizontally: a target 1 m ahead with 0.5 s left would also leave the box in x
    out = _ctrl(cfg, [0.0, 0.0, 0.24], [0.0, 0.0, 2.0], [1.0, 0.0, 0.0], 0.3)
    assert bool(out.use_prep)
    # in flight the controller outputs nothing
    out = _ctrl(cfg, [0.0, 0.0, 0.4], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 0.3, stance=False)
    np.testing.assert_allclose(out.action, 0.0)


def test_per_axis_fallback_keeps_the_horizontal_push():
    """accel.per_axis_fallback: with the vertical prediction above the box but the horizontal one inside it, x/y
    (and yaw) track the lift-off velocity while z goes to the preparation pose; the paper's rule sends all to prep."""
    import dataclasses
    base = AccelConfig()
    split = dataclasses.replace(base, per_axis_fallback=True).validate()
    pos, vel, disp, t = [0.0, 0.0, 0.27], [0.0, 0.0, 0.0], [0.1, 0.0, 0.2], 0.4  # 0.1 m ahead: x stays in the box
    paper, ours = _ctrl(base, pos, vel, disp, t), _ctrl(split, pos, vel, disp, t)
    assert bool(paper.use_prep) and bool(ours.use_prep)
    prep_z = base.prep_kp * (0.023 + base.prep_height - 0.27)
    np.testing.assert_allclose([paper.action[2], ours.action[2]], [prep_z, prep_z], rtol=1e-5)  # z: prep in both
    np.testing.assert_allclose(paper.action[0], 0.0, atol=1e-6)  # paper: x held above the feet
    np.testing.assert_allclose(ours.action[0], (0.1 / 0.5 - 0.0) / t, rtol=1e-5)  # ours: x pushes toward v_lo
    np.testing.assert_allclose([paper.action[3], ours.action[3]], [0.0, (0.2 / 0.5) / t], rtol=1e-5, atol=1e-6)
    with pytest.raises(ConfigError, match="per_axis_fallback"):
        dataclasses.replace(base, per_axis_fallback=1).validate()


# Hand-built stance states for the acceleration controller: the four feet under the hips on the floor.
FEET = np.asarray(kinematics.hip_points()).copy()
FEET[:, 2] = 0.023
FEET_CENTER = jnp.array([0.0, 0.0, 0.023])


def _push(cfg, pos, vel, t_left, disp=(0.0, 0.0, 0.0)):
    """accel.accel_controller in stance (0.5 s stance, contact, yaw 0) from the trunk's position and velocity."""
    return accel.accel_controller(cfg, jnp.asarray(pos), jnp.asarray(vel), 0.0, FEET_CENTER, jnp.asarray(disp),
                                  t_left, 0.5, jnp.asarray(True), feet=jnp.asarray(FEET), yaw=0.0)


def test_reach_test_on_hand_built_states():
    """accel.reachable: feet under the hips are reachable from a trunk 0.30 m above them, not from one at the knee
    limit's full extension (0.385 m) nor from one 0.3 m ahead; the heading rotates the hips with the trunk."""
    feet = FEET
    ok = lambda z, x=0.0, yaw=0.0, f=feet: bool(accel.reachable(0.85, jnp.array([x, 0.0, z]), yaw, jnp.asarray(f)))
    assert ok(0.30) and ok(0.023 + 0.85 * 0.426 - 1e-3)
    assert not ok(0.023 + 0.385) and not ok(0.30, x=0.3)
    assert not ok(0.30, yaw=np.pi / 2)  # hips turned 90 degrees away from their feet
    c, s = 0.0, 1.0  # the same feet turned with the trunk
    turned = feet @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    turned[:, 2] = 0.023
    assert ok(0.30, yaw=np.pi / 2, f=turned)


def test_reach_feasibility_falls_back_only_when_unreachable():
    """accel.feasibility = "reach": a push whose predicted lift-off point is above the paper's box top (0.32 m) but
    within the legs' reach is not sent to the preparation pose; one that ends beyond reach, or below the crouch
    (box_z[0]), is. The paper's box falls back in the first case too."""
    import dataclasses
    box = AccelConfig()
    reach = dataclasses.replace(box, feasibility="reach").validate()
    ctrl = lambda cfg, pos, vel, disp, t_left: _push(cfg, pos, vel, t_left, disp)

    # crouched at 0.20 m, at rest, 0.2 s left: a constant push to 2.45 m/s ends 0.245 m higher, 0.42 m above the
    # feet: beyond reach (0.36 m) for both rules
    args = ([0.0, 0.0, 0.20], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.2)
    assert bool(ctrl(box, *args).use_prep) and bool(ctrl(reach, *args).use_prep)
    # 0.13 s left: it ends ~0.16 m higher, 0.336 m above the feet: above the box, within reach
    args = ([0.0, 0.0, 0.20], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.13)
    b, r = ctrl(box, *args), ctrl(reach, *args)
    assert float(r.liftoff_pos[2]) - 0.023 > box.box_z[1]
    assert bool(b.use_prep) and not bool(r.use_prep)
    np.testing.assert_allclose(r.action[2], (0.5 * 9.81 * 0.5) / 0.13, rtol=1e-5)
    # landing, still falling fast: the predicted point lies below the crouch, so both hold the preparation pose
    args = ([0.0, 0.0, 0.16], [0.0, 0.0, -2.5], [0.0, 0.0, 0.0], 0.45)
    assert bool(ctrl(box, *args).use_prep) and bool(ctrl(reach, *args).use_prep)
    with pytest.raises(ValueError, match="feet"):
        accel.accel_controller(reach, *(jnp.asarray(x) for x in args[:2]), 0.0, FEET_CENTER, jnp.asarray(args[2]),
                               args[3], 0.5, jnp.asarray(True))
    with pytest.raises(ConfigError, match="feasibility"):
        dataclasses.replace(box, feasibility="ball").validate()
    with pytest.raises(ConfigError, match="reach"):
        dataclasses.replace(box, reach=0.95).validate()


def test_push_acc_z_plans_the_push_at_a_sustainable_acceleration():
    """accel.push_acc_z: the lift-off tracking command's vertical part is clipped to push_acc_z (and the lift-off
    prediction uses it, so a push that is beyond reach at the paper's clip can be within reach at the lower one),
    while the preparation-pose fallback that brakes a landing keeps max_lin_acc; 0 is the paper's clip alone."""
    import dataclasses
    base = dataclasses.replace(AccelConfig(), feasibility="reach").validate()
    capped = dataclasses.replace(base, push_acc_z=12.0).validate()
    ctrl = _push

    # crouched at 0.20 m, at rest, 0.16 s left: the paper's clip plans 2.45 / 0.16 = 15.3 m/s^2 and ends 0.196 m
    # higher, 0.373 m above the feet (beyond reach, 0.362 m); at 12 m/s^2 it ends 0.154 m higher, within reach
    a, b = ctrl(base, [0.0, 0.0, 0.20], [0.0, 0.0, 0.0], 0.16), ctrl(capped, [0.0, 0.0, 0.20], [0.0, 0.0, 0.0], 0.16)
    assert bool(a.use_prep) and not bool(b.use_prep)
    np.testing.assert_allclose(b.action[2], 12.0, rtol=1e-6)
    np.testing.assert_allclose(b.liftoff_pos[2], 0.20 + 0.5 * 12.0 * 0.16**2, rtol=1e-5)
    # within reach under both, already rising: the capped push's vertical command is at most 12, the paper's is not
    a, b = ctrl(base, [0.0, 0.0, 0.25], [0.0, 0.0, 1.5], 0.04), ctrl(capped, [0.0, 0.0, 0.25], [0.0, 0.0, 1.5], 0.04)
    assert not bool(a.use_prep) and not bool(b.use_prep)
    assert float(a.action[2]) > 12.0
    np.testing.assert_allclose(b.action[2], 12.0, rtol=1e-6)
    # landing, falling fast: both brake with the preparation pose, clipped by max_lin_acc (25), not push_acc_z
    a, b = ctrl(base, [0.0, 0.0, 0.16], [0.0, 0.0, -2.5], 0.45), ctrl(capped, [0.0, 0.0, 0.16], [0.0, 0.0, -2.5], 0.45)
    assert bool(a.use_prep) and bool(b.use_prep)
    np.testing.assert_allclose(b.action, a.action, rtol=1e-6)
    assert float(b.action[2]) > 12.0
    with pytest.raises(ConfigError, match="push_acc_z"):
        dataclasses.replace(base, push_acc_z=-1.0).validate()


def test_prep_lean_moves_the_crouch_against_the_jump():
    """accel.prep_lean: in the fallback the preparation pose sits prep_lean x v_liftoff behind the feet's centre
    (horizontally; ahead of it when negative); 0 keeps the paper's pose above the centre."""
    import dataclasses
    base = AccelConfig()
    lean = dataclasses.replace(base, prep_lean=0.05).validate()
    pos, vel, disp, t = [0.0, 0.0, 0.25], [0.1, 0.0, 0.0], [1.0, -0.5, 0.0], 0.45
    a, b = _ctrl(base, pos, vel, disp, t), _ctrl(lean, pos, vel, disp, t)
    assert bool(a.use_prep) and bool(b.use_prep)
    v_lo = np.array([2.0, -1.0])
    np.testing.assert_allclose(a.action[0:2], base.prep_kp * (0.0 - np.array([0.0, 0.0])) - base.prep_kd * np.array(
        [0.1, 0.0]), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(b.action[0:2], np.clip(base.prep_kp * (-0.05 * v_lo) - base.prep_kd * np.array(
        [0.1, 0.0]), -15.0, 15.0), rtol=1e-5)
    np.testing.assert_allclose(a.action[2], b.action[2], rtol=1e-6)
    # a negative lean puts the pose ahead of the centre, into the jump
    into = _ctrl(dataclasses.replace(base, prep_lean=-0.05).validate(), pos, vel, disp, t)
    np.testing.assert_allclose(into.action[0:2], np.clip(base.prep_kp * (0.05 * v_lo) - base.prep_kd * np.array(
        [0.1, 0.0]), -15.0, 15.0), rtol=1e-5)
    with pytest.raises(ConfigError, match="prep_lean"):
        dataclasses.replace(base, prep_lean=-0.3).validate()


def test_friction_clip_limits_the_planar_push():
    """accel.friction_clip: the planar push is scaled (direction kept) to at most mu (g + a_z), the vertical one
    untouched; 0 leaves the paper's per-axis clip alone; a push within the cone is unchanged."""
    import dataclasses
    from mjx_jump.robot import GRAVITY
    base = AccelConfig()
    fc = dataclasses.replace(base, friction_clip=0.5).validate()
    # inside the box, moving fast: a_des = (v_lo - v) / t_min is clipped to (15, -15, ...) per axis
    pos, vel, disp, t = [0.0, 0.0, 0.30], [-0.5, 0.5, 2.0], [0.4, -0.2, 0.0], 0.02
    a, b = _ctrl(base, pos, vel, disp, t), _ctrl(fc, pos, vel, disp, t)
    assert not bool(a.use_prep) and not bool(b.use_prep)
    np.testing.assert_allclose(a.action[0:2], [15.0, -15.0], rtol=1e-6)
    np.testing.assert_allclose(b.action[2], a.action[2], rtol=1e-6)
    cap = 0.5 * (GRAVITY + float(a.action[2]))
    np.testing.assert_allclose(np.linalg.norm(b.action[0:2]), cap, rtol=1e-5)
    np.testing.assert_allclose(b.action[0:2] / cap, np.array([1.0, -1.0]) / np.sqrt(2.0), rtol=1e-5)
    np.testing.assert_allclose(accel.friction_limited(jnp.array([1.0, 2.0, 0.0]), 0.5), [1.0, 2.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(accel.friction_limited(jnp.array([1.0, 2.0, -12.0]), 0.5), [0.0, 0.0, -12.0],
                               atol=1e-6)
    with pytest.raises(ConfigError, match="friction_clip"):
        dataclasses.replace(base, friction_clip=-0.1).validate()


def test_crouch_height_lowers_the_late_preparation_pose():
    """accel.crouch_height: in the fallback the preparation pose is crouch_height above the feet once t_left <=
    crouch_time, prep_height before (the landing); 0 keeps prep_height throughout; it must lie below prep_height."""
    import dataclasses
    base = AccelConfig()
    cr = dataclasses.replace(base, crouch_height=0.10, crouch_time=0.3).validate()
    pos, vel, disp = [0.0, 0.0, 0.25], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]
    feet_z = 0.023
    for t_left, h in ((0.45, base.prep_height), (0.25, 0.10)):
        a, b = _ctrl(base, pos, vel, disp, t_left), _ctrl(cr, pos, vel, disp, t_left)
        assert bool(a.use_prep) and bool(b.use_prep)
        np.testing.assert_allclose(a.action[2], base.prep_kp * (feet_z + base.prep_height - 0.25), rtol=1e-5)
        np.testing.assert_allclose(b.action[2], np.clip(base.prep_kp * (feet_z + h - 0.25), -25.0, 25.0), rtol=1e-5)
        np.testing.assert_allclose(b.action[0:2], a.action[0:2], rtol=1e-6)
    with pytest.raises(ConfigError, match="crouch_height"):
        dataclasses.replace(base, crouch_height=0.2).validate()


def test_push_acc_z_slope_tapers_the_push_with_the_upward_speed():
    """accel.push_acc_z_slope: the vertical clip is push_acc_z - slope x v_z (at least 0), and where it binds the
    lift-off prediction integrates dv/dt = push_acc_z - slope v instead of holding the current acceleration; 0 keeps
    the constant clip; a slope needs push_acc_z > 0."""
    import dataclasses
    flat = dataclasses.replace(AccelConfig(), feasibility="reach", push_acc_z=18.0).validate()
    taper = dataclasses.replace(flat, push_acc_z_slope=4.0).validate()
    ctrl = _push

    # rising at 1.5 m/s, 0.05 s left: the paper's command (2.45 - 1.5) / 0.05 = 19 m/s^2 is clipped to 18 by the
    # constant clip and to 18 - 4 x 1.5 = 12 by the taper; the prediction follows the exponential law
    pos, vel, t = [0.0, 0.0, 0.22], [0.0, 0.0, 1.5], 0.05
    a, b = ctrl(flat, pos, vel, t), ctrl(taper, pos, vel, t)
    assert not bool(a.use_prep) and not bool(b.use_prep)
    np.testing.assert_allclose(a.action[2], 18.0, rtol=1e-6)
    np.testing.assert_allclose(b.action[2], 12.0, rtol=1e-6)
    v_inf, k = 18.0 / 4.0, 4.0
    z = 0.22 + v_inf * t + (1.5 - v_inf) * (1.0 - np.exp(-k * t)) / k
    np.testing.assert_allclose(b.liftoff_pos[2], z, rtol=1e-6)
    # the clip keeps falling as the trunk speeds up: lower than a constant push at the current clip (12)
    assert float(b.liftoff_pos[2]) < 0.22 + 1.5 * t + 0.5 * 12.0 * t**2 < float(a.liftoff_pos[2])
    # at rest the taper's clip is push_acc_z's
    a, b = ctrl(flat, [0.0, 0.0, 0.20], [0.0, 0.0, 0.0], 0.1), ctrl(taper, [0.0, 0.0, 0.20], [0.0, 0.0, 0.0], 0.1)
    np.testing.assert_allclose(b.action[2], a.action[2], rtol=1e-6)
    # faster than push_acc_z / slope (18 / 10 m/s): the clip is 0, not negative
    steep = dataclasses.replace(flat, push_acc_z_slope=10.0).validate()
    out = ctrl(steep, [0.0, 0.0, 0.28], [0.0, 0.0, 2.0], 0.02)
    assert not bool(out.use_prep)
    np.testing.assert_allclose(out.action[2], 0.0, atol=1e-6)
    with pytest.raises(ConfigError, match="push_acc_z_slope"):
        dataclasses.replace(AccelConfig(), push_acc_z_slope=4.0).validate()


def test_crouch_speed_scales_the_crouch_with_the_planar_speed():
    """accel.crouch_speed: the late crouch reaches crouch_height for jumps whose planar lift-off speed is at least
    crouch_speed, proportionally less for slower ones and none for in-place jumps and pure turns; 0 crouches fully
    in every jump."""
    import dataclasses
    full = dataclasses.replace(AccelConfig(), crouch_height=0.10, crouch_time=0.3).validate()
    scaled = dataclasses.replace(full, crouch_speed=2.0).validate()
    pos, vel, feet_z, kp = [0.0, 0.0, 0.25], [0.0, 0.0, 0.0], 0.023, full.prep_kp
    # in the crouch window (t_left 0.25): 1 m forward asks 2 m/s (full crouch), 0.5 m 1 m/s (half), a pure turn 0
    for disp, h_full, h_scaled in (([1.0, 0.0, 0.0], 0.10, 0.10), ([0.0, -0.5, 0.0], 0.10, 0.135),
                                   ([0.0, 0.0, 0.8], 0.10, full.prep_height)):
        a, b = _ctrl(full, pos, vel, disp, 0.25), _ctrl(scaled, pos, vel, disp, 0.25)
        assert bool(a.use_prep) and bool(b.use_prep)
        np.testing.assert_allclose(a.action[2], np.clip(kp * (feet_z + h_full - 0.25), -25.0, 25.0), rtol=1e-5)
        np.testing.assert_allclose(b.action[2], np.clip(kp * (feet_z + h_scaled - 0.25), -25.0, 25.0), rtol=1e-5)
    # before the crouch window both hold prep_height
    np.testing.assert_allclose(_ctrl(scaled, pos, vel, [1.0, 0.0, 0.0], 0.45).action[2],
                               kp * (feet_z + full.prep_height - 0.25), rtol=1e-5)
    with pytest.raises(ConfigError, match="crouch_speed"):
        dataclasses.replace(full, crouch_speed=-1.0).validate()


def _ctrl_yaw(cfg, pos, vel, disp, t_left, yaw):
    """accel.accel_controller in stance, feet centre at the origin, trunk heading `yaw` (box feasibility)."""
    return accel.accel_controller(cfg, jnp.asarray(pos), jnp.asarray(vel), 0.0, jnp.array([0.0, 0.0, 0.023]),
                                  jnp.asarray(disp), t_left, 0.5, jnp.asarray(True), yaw=jnp.asarray(yaw))


def test_prep_lean_lateral_moves_the_crouch_against_the_sideways_part():
    """accel.prep_lean_lateral: in the fallback the preparation pose moves by -lean x the lateral part (heading
    frame) of the lift-off velocity, along the heading's left axis; the forward part and the height are left
    alone; 0 keeps the pose; the heading is needed."""
    import dataclasses
    base = AccelConfig()
    lean = dataclasses.replace(base, prep_lean_lateral=0.05).validate()
    pos, vel, t, kp = [0.0, 0.0, 0.25], [0.0, 0.0, 0.0], 0.45, base.prep_kp
    # facing +y (yaw pi/2): a world (0.5, 0.5) m jump asks 1 m/s forward and 1 m/s to the right, i.e. along world
    # +x (the left axis is -x); the pose moves against that sideways part by 0.05 s x 1 m/s, to x = -0.05
    a = _ctrl_yaw(base, pos, vel, [0.5, 0.5, 0.0], t, np.pi / 2)
    b = _ctrl_yaw(lean, pos, vel, [0.5, 0.5, 0.0], t, np.pi / 2)
    assert bool(a.use_prep) and bool(b.use_prep)
    np.testing.assert_allclose(a.action[0:2], 0.0, atol=1e-6)
    np.testing.assert_allclose(b.action[0:2], [kp * -0.05, 0.0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(b.action[2], a.action[2], rtol=1e-6)
    # a straight forward jump has no sideways part: the pose stays
    np.testing.assert_allclose(_ctrl_yaw(lean, pos, vel, [1.0, 0.0, 0.0], t, 0.0).action[0:2], 0.0, atol=1e-6)
    np.testing.assert_allclose(accel.lateral_lean(0.05, jnp.array([0.0, 2.0]), 0.0), [0.0, -0.1], atol=1e-7)
    with pytest.raises(ValueError, match="prep_lean_lateral"):
        _ctrl(lean, pos, vel, [0.5, 0.5, 0.0], t)  # no heading given
    with pytest.raises(ConfigError, match="prep_lean_lateral"):
        dataclasses.replace(base, prep_lean_lateral=0.3).validate()


def test_crouch_backward_discounts_the_backward_part_of_the_crouch_speed():
    """accel.crouch_backward: with crouch_speed, the crouch depth follows the lift-off speed with its backward part
    (heading frame) scaled by crouch_backward: 1 is the planar speed, 0 leaves a straight backward jump at
    prep_height and a backward-diagonal one with its sideways part; forward jumps are unchanged."""
    import dataclasses
    full = dataclasses.replace(AccelConfig(), crouch_height=0.10, crouch_time=0.3, crouch_speed=2.0).validate()
    none = dataclasses.replace(full, crouch_backward=0.0).validate()
    half = dataclasses.replace(full, crouch_backward=0.5).validate()
    pos, vel, feet_z, kp = [0.0, 0.0, 0.25], [0.0, 0.0, 0.0], 0.023, full.prep_kp
    az = lambda h: np.clip(kp * (feet_z + h - 0.25), -25.0, 25.0)
    # heading yaw = pi: world +x is backward
    for cfg, disp, yaw, h in ((full, [-1.0, 0.0, 0.0], 0.0, 0.10), (none, [-1.0, 0.0, 0.0], 0.0, full.prep_height),
                              (none, [1.0, 0.0, 0.0], np.pi, full.prep_height), (half, [-1.0, 0.0, 0.0], 0.0, 0.135),
                              (none, [1.0, 0.0, 0.0], 0.0, 0.10), (none, [-1.0, 0.5, 0.0], 0.0, 0.135),
                              (none, [-1.0, 0.0, 0.0], np.pi, 0.10)):
        out = _ctrl_yaw(cfg, pos, vel, disp, 0.25, yaw)
        assert bool(out.use_prep)
        np.testing.assert_allclose(out.action[2], az(h), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(accel.crouch_speed_of(0.0, jnp.array([-2.0, 1.0]), 0.0), 1.0, rtol=1e-6)
    with pytest.raises(ValueError, match="crouch_backward"):
        _ctrl(none, pos, vel, [-1.0, 0.0, 0.0], 0.25)
    with pytest.raises(ConfigError, match="crouch_backward"):
        dataclasses.replace(full, crouch_backward=1.5).validate()


def test_crouch_lateral_discounts_the_sideways_part_of_the_crouch_speed():
    """accel.crouch_lateral: the same discount on the lift-off speed's sideways part (heading frame): 0.5 halves a
    straight sideways jump's depth below prep_height, 0 leaves it at prep_height, a jump along the heading keeps its
    full crouch whatever the world axis; with both discounts at 1 the planar speed is used as before."""
    import dataclasses
    full = dataclasses.replace(AccelConfig(), crouch_height=0.10, crouch_time=0.3, crouch_speed=2.0).validate()
    half = dataclasses.replace(full, crouch_lateral=0.5).validate()
    none = dataclasses.replace(full, crouch_lateral=0.0).validate()
    pos, vel, feet_z, kp = [0.0, 0.0, 0.25], [0.0, 0.0, 0.0], 0.023, full.prep_kp
    az = lambda h: np.clip(kp * (feet_z + h - 0.25), -25.0, 25.0)
    # heading yaw = pi / 2: world +y is forward, world +x is the heading's right
    for cfg, disp, yaw, h in ((full, [0.0, 1.0, 0.0], 0.0, 0.10), (half, [0.0, 1.0, 0.0], 0.0, 0.135),
                              (none, [0.0, -1.0, 0.0], 0.0, full.prep_height), (none, [0.0, 1.0, 0.0], np.pi / 2, 0.10),
                              (half, [1.0, 0.0, 0.0], np.pi / 2, 0.135), (none, [1.0, 0.0, 0.0], 0.0, 0.10)):
        out = _ctrl_yaw(cfg, pos, vel, disp, 0.25, yaw)
        assert bool(out.use_prep)
        np.testing.assert_allclose(out.action[2], az(h), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(accel.crouch_speed_of(1.0, jnp.array([0.0, 2.0]), 0.0, 0.25), 0.5, rtol=1e-6)
    with pytest.raises(ValueError, match="crouch_backward"):  # the heading is needed, as for crouch_backward
        _ctrl(half, pos, vel, [0.0, 1.0, 0.0], 0.25)
    with pytest.raises(ConfigError, match="crouch_lateral"):
        dataclasses.replace(full, crouch_lateral=-0.1).validate()


def test_landing_yaw_hold_holds_the_target_heading_in_an_early_touch_down():
    """env.landing_yaw_hold: in an early touch-down the stance command's yaw is the landing target's and its yaw
    rate 0 (the WBC's yaw PD then holds the heading); elsewhere the command is unchanged."""
    from mjx_jump.controller import landing_yaw_hold, stance_command
    act6 = jnp.array([1.0, 2.0, 3.0, 4.0, 0.1, -0.2])
    c = stance_command("liftoff", jnp.array([0.1, 0.2, 0.3]), jnp.array([0.5, 0.0, 1.0]), jnp.array([0.0, 0.0, 0.7]),
                       act6, 1.5, 3.0, jnp.array(True))
    held = landing_yaw_hold(c, 0.4, jnp.array(True))
    np.testing.assert_allclose(held.rpy, [0.1, -0.2, 0.4])
    np.testing.assert_allclose(held.ang_vel, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(held.lin_acc, c.lin_acc)
    np.testing.assert_allclose(held.ang_acc, c.ang_acc)
    free = landing_yaw_hold(c, 0.4, jnp.array(False))
    np.testing.assert_allclose(free.to_vector(), c.to_vector())


def test_landing_yaw_hold_max_clips_the_held_heading():
    """env.landing_yaw_hold_max: the held heading is the current one plus the remaining yaw clipped to +-max (on
    the short way round); 0 holds the target's heading itself; the option needs landing_yaw_hold."""
    import dataclasses
    from mjx_jump.config import EnvConfig
    from mjx_jump.controller import held_heading, landing_yaw_hold, stance_command
    np.testing.assert_allclose(held_heading(1.2, 0.2, 0.0), 1.2)
    np.testing.assert_allclose(held_heading(1.2, 0.2, 0.3), 0.5, rtol=1e-6)
    np.testing.assert_allclose(held_heading(-1.0, 0.2, 0.3), -0.1, rtol=1e-5)
    np.testing.assert_allclose(held_heading(0.3, 0.2, 0.3), 0.3, rtol=1e-6)  # within reach: the target itself
    np.testing.assert_allclose(held_heading(-3.0, 3.0, 0.3), 3.0 + 0.2832, atol=1e-3)  # across +-pi: short way
    act6 = jnp.array([1.0, 2.0, 3.0, 4.0, 0.1, -0.2])
    c = stance_command("liftoff", jnp.zeros(3), jnp.zeros(3), jnp.array([0.0, 0.0, 0.7]), act6, 1.5, 3.0,
                       jnp.array(True))
    held = landing_yaw_hold(c, 2.0, jnp.array(True), 0.4)
    np.testing.assert_allclose(held.rpy, [0.1, -0.2, 1.1], rtol=1e-6)
    np.testing.assert_allclose(held.ang_vel, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(landing_yaw_hold(c, 2.0, jnp.array(False), 0.4).to_vector(), c.to_vector())
    assert dataclasses.replace(EnvConfig(), landing_yaw_hold=True, landing_yaw_hold_max=0.4).validate()
    with pytest.raises(ConfigError, match="landing_yaw_hold_max"):
        dataclasses.replace(EnvConfig(), landing_yaw_hold_max=0.4).validate()
    with pytest.raises(ConfigError, match="landing_yaw_hold_max"):
        dataclasses.replace(EnvConfig(), landing_yaw_hold=True, landing_yaw_hold_max=-0.1).validate()


def test_landing_yaw_hold_feedforward_keeps_the_commanded_heading():
    """env.landing_yaw_hold_feedforward: in an early touch-down the command's yaw stays the current heading (so the
    stance legs' IK targets do not twist the trunk), its yaw rate is 0 and kp x the held heading's error (clipped by
    landing_yaw_hold_max) is added to the yaw acceleration: the same yaw acceleration the WBC's PD gives to
    `landing_yaw_hold`; elsewhere the command is unchanged. The option needs landing_yaw_hold."""
    import dataclasses
    from mjx_jump.config import EnvConfig, WBCConfig
    from mjx_jump.controller import landing_yaw_hold, landing_yaw_hold_feedforward, stance_command
    from mjx_jump.robot import rot_log, rpy_to_rot
    act6 = jnp.array([1.0, 2.0, 3.0, 4.0, 0.0, 0.0])
    c = stance_command("liftoff", jnp.zeros(3), jnp.zeros(3), jnp.array([0.0, 0.0, 0.7]), act6, 1.5, 3.0,
                       jnp.array(True))
    kp, kd = WBCConfig().kp_base_ang[2], WBCConfig().kd_base_ang[2]
    for max_error, err in ((0.0, 0.5), (0.2, 0.2)):
        ff = landing_yaw_hold_feedforward(c, 1.2, jnp.array(True), kp, max_error)
        np.testing.assert_allclose(ff.rpy, c.rpy)
        np.testing.assert_allclose(ff.ang_vel, [0.0, 0.0, 0.0])
        np.testing.assert_allclose(ff.ang_acc, [0.0, 0.0, 4.0 + kp * err], rtol=1e-6)
        # the WBC's commanded world yaw acceleration (feed-forward + PD) at a level trunk turning at 1.5 rad/s
        # equals the pose hold's
        pose = landing_yaw_hold(c, 1.2, jnp.array(True), max_error)
        R = rpy_to_rot(c.rpy)
        wbc_acc = lambda cmd: cmd.ang_acc[2] + kp * rot_log(rpy_to_rot(cmd.rpy) @ R.T)[2] + kd * (cmd.ang_vel[2] - 1.5)
        np.testing.assert_allclose(wbc_acc(ff), wbc_acc(pose), rtol=1e-5)
    np.testing.assert_allclose(landing_yaw_hold_feedforward(c, 1.2, jnp.array(False), kp).to_vector(), c.to_vector())
    assert dataclasses.replace(EnvConfig(), landing_yaw_hold=True, landing_yaw_hold_feedforward=True).validate()
    with pytest.raises(ConfigError, match="landing_yaw_hold_feedforward"):
        dataclasses.replace(EnvConfig(), landing_yaw_hold_feedforward=True).validate()
    assert dataclasses.replace(EnvConfig(), landing_yaw_hold=True, landing_yaw_hold_feedforward=True,
                               landing_yaw_hold_kp=300.0).validate()
    with pytest.raises(ConfigError, match="landing_yaw_hold_kp"):
        dataclasses.replace(EnvConfig(), landing_yaw_hold=True, landing_yaw_hold_kp=300.0).validate()
    # pose_below: small errors through the command's yaw (the plain hold), large ones through the acceleration,
    # blended between; the WBC's commanded yaw acceleration is the plain hold's throughout
    for target, w in ((0.8, 1.0), (0.925, 0.5), (1.5, 0.0)):  # errors 0.1, 0.225, 0.8 with pose_below 0.15
        err = target - 0.7
        b = landing_yaw_hold_feedforward(c, target, jnp.array(True), kp, 0.0, 0.15)
        np.testing.assert_allclose(b.rpy[2], 0.7 + w * err, rtol=1e-5)
        np.testing.assert_allclose(b.ang_acc[2], 4.0 + (1.0 - w) * kp * err, rtol=1e-5)
        pose = landing_yaw_hold(c, target, jnp.array(True))
        np.testing.assert_allclose(wbc_acc(b), wbc_acc(pose), rtol=1e-5)
    with pytest.raises(ConfigError, match="landing_yaw_hold_pose_below"):
        dataclasses.replace(EnvConfig(), landing_yaw_hold=True, landing_yaw_hold_pose_below=0.15).validate()


def test_landing_yaw_hold_feedforward_from_picks_the_hold_by_the_commanded_yaw():
    """env.landing_yaw_hold_feedforward_from: the feed-forward hold's share is a step at the threshold on
    |commanded yaw| (short way round), or with _ramp |yaw| / threshold clipped to 1; a share of 0 gives the plain
    hold's command and 1 the feed-forward one's exactly, and in between both corrections are scaled by their share
    (so the WBC's commanded yaw acceleration is the plain hold's throughout). Both options are validated."""
    import dataclasses
    from mjx_jump.config import EnvConfig, WBCConfig
    from mjx_jump.controller import (blend_landing_holds, feedforward_share, landing_yaw_hold,
                                     landing_yaw_hold_feedforward, stance_command)
    from mjx_jump.robot import rot_log, rpy_to_rot
    for yaw, step, ramp in ((0.0, 0.0, 0.0), (0.4, 0.0, 0.5), (-0.79, 0.0, 0.9875), (0.8, 1.0, 1.0),
                            (-1.571, 1.0, 1.0), (2 * np.pi - 0.1, 0.0, 0.125)):
        assert float(feedforward_share(yaw, 0.8)) == step, yaw
        np.testing.assert_allclose(feedforward_share(yaw, 0.8, ramp=True), ramp, rtol=1e-5, atol=1e-6)
    act6 = jnp.array([1.0, 2.0, 3.0, 4.0, 0.0, 0.0])
    c = stance_command("liftoff", jnp.zeros(3), jnp.zeros(3), jnp.array([0.0, 0.0, 0.7]), act6, 1.5, 3.0,
                       jnp.array(True))
    kp, kd = WBCConfig().kp_base_ang[2], WBCConfig().kd_base_ang[2]
    R = rpy_to_rot(c.rpy)
    wbc_acc = lambda cmd: cmd.ang_acc[2] + kp * rot_log(rpy_to_rot(cmd.rpy) @ R.T)[2] + kd * (cmd.ang_vel[2] - 1.5)
    for early in (True, False):
        plain = landing_yaw_hold(c, 1.2, jnp.array(early))
        ff = landing_yaw_hold_feedforward(c, 1.2, jnp.array(early), kp)
        for share, want in ((0.0, plain), (1.0, ff)):
            got = blend_landing_holds(plain, ff, jnp.asarray(share))
            np.testing.assert_array_equal(got.to_vector(), want.to_vector())
        half = blend_landing_holds(plain, ff, jnp.asarray(0.25))
        want_yaw, want_acc = (0.7 + 0.75 * 0.5, 4.0 + 0.25 * kp * 0.5) if early else (0.7, 4.0)
        np.testing.assert_allclose(half.rpy, [0.0, 0.0, want_yaw], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(half.ang_acc, [0.0, 0.0, want_acc], rtol=1e-6)
        np.testing.assert_allclose(half.ang_vel, plain.ang_vel)
        np.testing.assert_allclose(wbc_acc(half), wbc_acc(plain), rtol=1e-5)
    on = dict(landing_yaw_hold=True, landing_yaw_hold_feedforward=True)
    assert dataclasses.replace(EnvConfig(), **on, landing_yaw_hold_feedforward_from=0.8,
                               landing_yaw_hold_feedforward_ramp=True).validate()
    with pytest.raises(ConfigError, match="landing_yaw_hold_feedforward_from"):
        dataclasses.replace(EnvConfig(), landing_yaw_hold=True, landing_yaw_hold_feedforward_from=0.8).validate()
    with pytest.raises(ConfigError, match="landing_yaw_hold_feedforward_from"):
        dataclasses.replace(EnvConfig(), **on, landing_yaw_hold_feedforward_from=-0.1).validate()
    with pytest.raises(ConfigError, match="landing_yaw_hold_feedforward_ramp"):
        dataclasses.replace(EnvConfig(), **on, landing_yaw_hold_feedforward_ramp=True).validate()


def test_stance_command_desired_yaw_rate():
    """env.desired_yaw_rate: the paper's zero angular velocity, the current yaw rate, or the acceleration
    controller's lift-off yaw rate, in stance only; the rest of the body command is the paper's interface."""
    import dataclasses
    from mjx_jump.config import EnvConfig
    from mjx_jump.controller import stance_command
    act6 = jnp.array([1.0, 2.0, 3.0, 4.0, 0.1, -0.2])
    args = (jnp.array([0.1, 0.2, 0.3]), jnp.array([0.5, 0.0, 1.0]), jnp.array([0.0, 0.0, 0.7]), act6, 1.5, 3.0)
    for mode, wz in (("zero", 0.0), ("current", 1.5), ("liftoff", 3.0)):
        c = stance_command(mode, *args, jnp.array(True))
        np.testing.assert_allclose(c.ang_vel, [0.0, 0.0, wz])
        np.testing.assert_allclose(c.rpy, [0.1, -0.2, 0.7])
        np.testing.assert_allclose(c.lin_acc, [1.0, 2.0, 3.0])
        np.testing.assert_allclose(c.ang_acc, [0.0, 0.0, 4.0])
        np.testing.assert_allclose(c.lin_vel, [0.5, 0.0, 1.0])
        np.testing.assert_allclose(stance_command(mode, *args, jnp.array(False)).ang_vel, 0.0)
    assert EnvConfig().desired_yaw_rate == "zero"  # the paper's interface by default
    with pytest.raises(ConfigError, match="desired_yaw_rate"):
        dataclasses.replace(EnvConfig(), desired_yaw_rate="spin").validate()


def test_swing_trajectory_endpoints_and_smoothness():
    cfg = SwingConfig()
    lo = kinematics.feet_under_hips(0.3)
    land = swing.raibert_landing(cfg, jnp.array([1.0, 0.0, 0.0]), jnp.array([0.8, 0.0, 0.0]))
    np.testing.assert_allclose(land[:, 0] - kinematics.feet_under_hips(cfg.landing_height)[:, 0],
                               cfg.raibert_time * 1.0 + cfg.raibert_gain * 0.2, rtol=1e-5)
    np.testing.assert_allclose(land[:, 2], -cfg.landing_height + 0.023, rtol=1e-5)
    # pitched nose-up by 0.2 rad: each foot lands the same height below its own hip
    c, s_ = np.cos(-0.2), np.sin(-0.2)
    R_rp = jnp.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]])
    tilted = swing.raibert_landing(cfg, jnp.zeros(3), jnp.zeros(3), R_rp)
    hips = kinematics.hip_points() @ R_rp.T
    np.testing.assert_allclose(tilted[:, 2] - hips[:, 2], -cfg.landing_height + 0.023, atol=1e-6)
    p0, v0 = swing.swing_trajectory(cfg, lo, land, 0.0, 0.5)
    np.testing.assert_allclose(p0, lo, atol=1e-6)
    np.testing.assert_allclose(v0[:, :2], 0.0, atol=1e-6)
    p1, v1 = swing.swing_trajectory(cfg, lo, land, cfg.reach_fraction * 0.5, 0.5)
    np.testing.assert_allclose(p1[:, :2], land[:, :2], atol=1e-6)
    np.testing.assert_allclose(v1[:, :2], 0.0, atol=1e-5)
    pm, _ = swing.swing_trajectory(cfg, lo, land, 0.25, 0.5)
    assert np.all(np.asarray(pm[:, 2]) > np.asarray(lo[:, 2] + (land[:, 2] - lo[:, 2]) * 0.0) - 1.0)
    # velocity is the derivative of position
    h = 1e-4
    pa, va = swing.swing_trajectory(cfg, lo, land, 0.1, 0.5)
    pb, _ = swing.swing_trajectory(cfg, lo, land, 0.1 + h, 0.5)
    np.testing.assert_allclose((pb - pa) / h, va, atol=2e-2)


def test_raibert_horizontal_drops_the_falling_speed_from_the_foot_offset():
    """swing.raibert_horizontal: in a rolled swing frame the default Raibert velocity carries the trunk's vertical
    speed into its sideways part (and so into the landing offset); the option reads the horizontal velocity only,
    rotated into the swing frame; upright, both agree."""
    from mjx_jump.robot import rot_z, rpy_to_rot
    base, horiz = SwingConfig(), SwingConfig(raibert_horizontal=True).validate()
    Rz, R_s = rot_z(0.4), rpy_to_rot(jnp.array([-0.5, 0.0, 0.0]))
    falling = Rz @ jnp.array([0.0, 0.0, -1.5])  # straight down
    leak = swing.raibert_velocity(base, falling, Rz, R_s)
    np.testing.assert_allclose(leak[1], -1.5 * np.sin(-0.5), rtol=1e-5)  # 0.72 m/s sideways in the swing frame
    np.testing.assert_allclose(swing.raibert_velocity(horiz, falling, Rz, R_s), 0.0, atol=1e-6)
    v = Rz @ jnp.array([0.3, 1.2, -1.5])
    np.testing.assert_allclose(swing.raibert_velocity(horiz, v, Rz, R_s), R_s.T @ jnp.array([0.3, 1.2, 0.0]),
                               rtol=1e-5, atol=1e-6)
    up = jnp.eye(3)
    np.testing.assert_allclose(swing.raibert_velocity(horiz, v, Rz, up)[0:2], swing.raibert_velocity(base, v, Rz, up)[0:2],
                               rtol=1e-5)
    with pytest.raises(ConfigError, match="raibert_horizontal"):
        SwingConfig(raibert_horizontal=1).validate()


def test_swing_frame_attitude_compensation():
    """compensation 1: the swing frame is the yaw frame; 0: it is the trunk's roll/pitch frame (legs rigid)."""
    from mjx_jump.robot import rpy_to_rot
    roll, pitch = jnp.float32(0.3), jnp.float32(-0.2)
    R_rp = rpy_to_rot(jnp.array([roll, pitch, 0.0]))  # trunk relative to the yaw frame
    np.testing.assert_allclose(swing.swing_frame(SwingConfig(attitude_compensation=1.0), roll, pitch), np.eye(3),
                               atol=1e-7)
    R_s = swing.swing_frame(SwingConfig(attitude_compensation=0.0), roll, pitch)
    np.testing.assert_allclose(R_s.T @ R_rp, np.eye(3), atol=1e-6)
    half = swing.swing_frame(SwingConfig(attitude_compensation=0.5), roll, pitch)
    assert 0.05 < float(jnp.arccos((jnp.trace(half.T @ R_rp) - 1) / 2)) < 0.3  # halfway, neither end
    with pytest.raises(ConfigError, match="attitude_compensation"):
        SwingConfig(attitude_compensation=1.5).validate()


def test_reward_terms_on_hand_made_states():
    cfg = env_preset("residual")
    up = jnp.ones(4, bool)
    r = reward_terms(cfg, jnp.array([1.0, 0.0]), jnp.array([1.0, 0.0, 0.0]), jnp.array([1.0, 0.0]), jnp.zeros(3),
                     up, jnp.ones(4))
    assert float(r["reward"]) == pytest.approx(4.0)  # on target, level, contacts as scheduled
    r = reward_terms(cfg, jnp.array([0.5, 0.0]), jnp.array([1.0, 0.0, 0.0]), jnp.array([1.0, 0.0]),
                     jnp.array([0.1, -0.2, 1.0]), jnp.array([True, False, True, True]), jnp.ones(4))
    assert float(r["r_position"]) == pytest.approx(-0.25)  # 0.5^2 / 1 m
    assert float(r["r_orientation"]) == pytest.approx(-0.05)  # yaw does not count
    assert float(r["r_contact"]) == pytest.approx(-1.0)
    assert float(r["reward"]) == pytest.approx(4.0 - 0.25 - 5 * 0.05 - 0.4)
    # in-place jump: the normaliser is min_jump_distance
    r = reward_terms(cfg, jnp.array([0.1, 0.0]), jnp.zeros(3), jnp.zeros(2), jnp.zeros(3), up, jnp.ones(4))
    assert float(r["r_position"]) == pytest.approx(-0.01 / cfg.min_jump_distance)
    # the heading term (ours): weighted by w_yaw, through the +-pi wrap, and not in the paper's reward
    yawed = dataclasses.replace(cfg, w_yaw=2.0)
    on_target = jnp.array([1.0, 0.0])
    r = reward_terms(yawed, on_target, jnp.array([1.0, 0.0, 3.0]), on_target, jnp.array([0.0, 0.0, -3.0]), up,
                     jnp.ones(4))
    gap = 2.0 * np.pi - 6.0
    assert float(r["r_yaw"]) == pytest.approx(-gap ** 2, rel=1e-5)
    assert float(r["reward"]) == pytest.approx(4.0 - 2.0 * gap ** 2, rel=1e-5)
    assert float(reward_terms(cfg, on_target, jnp.array([1.0, 0.0, 3.0]), on_target, jnp.zeros(3), up,
                              jnp.ones(4))["reward"]) == pytest.approx(4.0)


def test_landing_term_scores_each_jump_once_at_the_step_that_scores_it():
    """env.landing_term on hand-made values (normalised like the position term, the yaw error through the wrap); in
    the env, w_landing adds w_landing x r_landing to the reward on the step that scores a jump (the next cycle's
    first) and nothing on other steps, and r_landing is the scored jump's term; 0 keeps the paper's reward."""
    from mjx_jump.env import landing_term
    cfg = env_preset("residual")
    np.testing.assert_allclose(landing_term(cfg, 0.2, 0.0, jnp.array([1.0, 0.0, 0.0])), -0.04, rtol=1e-6)
    np.testing.assert_allclose(landing_term(cfg, 0.1, 3.0, jnp.array([0.0, 0.0, -3.0])),
                               -(0.01 / cfg.min_jump_distance + (2.0 * np.pi - 6.0) ** 2), rtol=1e-5)
    assert dataclasses.replace(cfg, w_landing=0.0).w_landing == 0.0 == cfg.w_landing  # the paper's reward
    with pytest.raises(ConfigError, match="w_landing"):
        env_preset("residual", w_landing=-1.0)

    w = 50.0
    env = make_env("controller_only", tasks=((0.3, 0.0, 0.0), (0.0, 0.0, 0.0)), init_yaw_range=0.0, w_landing=w)
    s0 = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(lambda s: env.step(s, jnp.zeros(6)))
    for clock, scores in ((500, True), (300, False)):
        s = jax.tree.map(np.asarray, step(s0.replace(info=s0.info.replace(clock=jnp.int32(clock)))))
        m = s.metrics
        paper = (cfg.alive_bonus + cfg.w_position * m["r_position"] + cfg.w_orientation * m["r_orientation"]
                 + cfg.w_contact * m["r_contact"])
        if scores:  # standing where the 0.3 m jump started: 0.3 m short, no turn
            assert np.isfinite(s.info.landing_error[0])
            expect = landing_term(cfg, s.info.landing_error[0], s.info.yaw_change[0], jnp.array([0.3, 0.0, 0.0]))
            np.testing.assert_allclose(m["r_landing"], expect, rtol=1e-5)
            assert float(m["r_landing"]) < -0.2
        else:
            assert float(m["r_landing"]) == 0.0 and np.isnan(s.info.landing_error[0])
        np.testing.assert_allclose(s.reward, paper + w * m["r_landing"], rtol=1e-5)


def test_each_termination_condition():
    cfg = env_preset("residual")
    assert not bool(terminated(cfg, 0.27, 1.0, 0.02))
    assert bool(terminated(cfg, 0.07, 1.0, 0.02))  # base below 8 cm
    assert bool(terminated(cfg, 0.27, 0.59, 0.02))  # tilted beyond acos(0.6)
    assert bool(terminated(cfg, 0.27, 1.0, -0.001))  # a non-foot body on the ground


def test_env_config_validation():
    with pytest.raises(ConfigError, match=r"EnvConfig.tasks\[1\]"):
        env_preset("residual", tasks=((0.0, 0.0, 0.0), (0.5, 0.0)))
    with pytest.raises(ConfigError, match="gait.stance"):
        env_preset("residual", **{"gait.stance": 0.5003})
    with pytest.raises(ConfigError, match="unknown"):
        make_env("nope")


@pytest.fixture(scope="module")
def one_jump():
    env = make_env("controller_only", tasks=((0.0, 0.0, 0.0),), init_yaw_range=0.0)
    assert env.episode_steps == 750 and env.action_size == 6 and env.observation_size == 29

    def run(key):
        s = env.reset(key)

        def body(s, _):
            s = env.step(s, jnp.zeros(6))
            return s, (s.reward, s.done, s.metrics["flight"], s.obs, s.stack.qp_x)
        return jax.lax.scan(body, s, None, length=env.episode_steps)

    final, traj = jax.jit(run)(jax.random.PRNGKey(0))
    return env, jax.tree.map(np.asarray, final), jax.tree.map(np.asarray, traj)


def test_one_full_jump_has_a_flight_phase(one_jump):
    """The controller alone lands an in-place jump, with the env's default QP: ADMM warm-started from the previous
    500 Hz step (the closed loop of the ADMM QP's own tests)."""
    env, final, (reward, done, flight, obs, qp_x) = one_jump
    assert env.cfg.stack.wbc.qp_impl == "admm" and env.cfg.stack.wbc.qp_warm_start
    assert done.max() == 0.0, "the controller alone must land an in-place jump"
    assert final.info.flight_time[0] >= 0.3, final.info.flight_time
    assert flight.sum() * env.dt >= 0.3
    assert final.info.apex[0] > 0.4  # base rises well above its 0.27 m stance
    assert final.info.landing_error[0] < 0.1
    assert final.info.jump_completed[0] == 1.0
    assert int(final.info.clock) == int(final.info.step) == 750  # gait.touchdown_reset off: the step count's clock
    assert np.all(np.isfinite(obs)) and obs.shape == (750, 29)
    assert reward.min() > 0.0  # alive bonus dominates while it jumps cleanly
    # the warm start is carried: the state holds the last solution (forces in N; 4 feet x 3), finite every step
    assert final.stack.qp_x.shape == (12,) and final.stack.qp_y.shape == (32,)
    assert qp_x.shape == (750, 12) and np.all(np.isfinite(qp_x)) and np.abs(qp_x).max() > 10.0


def test_touchdown_reset_starts_the_next_jump_at_the_touch_down():
    """With gait.touchdown_reset the env's control step reads the gait clock: feet on the ground in the late flight
    make this step the next cycle's first (the landed jump scored, the next target recorded, the controller in
    stance); in the early flight the clock stays, and the step count runs on either way."""
    env = make_env("controller_only", tasks=((0.0, 0.0, 0.0), (0.3, 0.0, 0.0)), init_yaw_range=0.0,
                   **{"gait.touchdown_reset": True})
    s0 = env.reset(jax.random.PRNGKey(0))  # standing: every foot on the ground
    control = jax.jit(lambda s: env.control(s, jnp.zeros(6)).state.info)
    late = jax.tree.map(np.asarray, control(s0.replace(info=s0.info.replace(clock=jnp.int32(250 + 200)))))
    assert int(late.clock) == 500 and int(late.step) == 0
    assert np.isfinite(late.landing_error[0]) and late.jump_completed[0] == 1.0
    np.testing.assert_allclose(late.target[:2] - late.jump_start[:2], [0.3, 0.0], atol=1e-5)
    early = jax.tree.map(np.asarray, control(s0.replace(info=s0.info.replace(clock=jnp.int32(250 + 50)))))
    assert int(early.clock) == 300 and np.isnan(early.landing_error[0])


def test_e2e_baseline_holds_joint_targets_at_50hz():
    env = make_env("e2e", tasks=((0.0, 0.0, 0.0),), init_yaw_range=0.0, init_joint_noise=0.0)
    assert env.action_size == 12 and env.observation_size == 29
    actions = jax.random.uniform(jax.random.PRNGKey(3), (60, 12), minval=-0.2, maxval=0.2)

    def run(key):
        s = env.reset(key)

        def body(s, a):
            s = env.step(s, a)
            return s, (s.controller.joint_target, s.done, s.stack.data.qpos[2])
        return jax.lax.scan(body, s, actions)[1]

    targets, done, z = jax.tree.map(np.asarray, jax.jit(run)(jax.random.PRNGKey(0)))
    changes = np.nonzero(np.any(np.diff(targets, axis=0) != 0, axis=1))[0] + 1
    np.testing.assert_array_equal(changes, np.arange(10, 60, 10))  # new target every 10 steps (50 Hz)
    stand = np.asarray(env.stack.stand_qpos(env.cfg.init_height)[7:])
    np.testing.assert_allclose(targets[0], stand + env.cfg.e2e_scale * np.asarray(actions[0]), rtol=1e-5, atol=1e-6)
    assert done.max() == 0 and z.min() > 0.2  # PD around the stand pose holds the robot up


def test_versatile_preset_leaves_the_paper_presets_alone():
    """The `versatile` preset validates and changes only the controller options it names; the paper's presets keep
    the paper's box, the all-axes fallback and the WBC's friction pyramid (stored runs depend on them)."""
    from mjx_jump.config import ENV_PRESETS, EnvConfig, replace
    v = env_preset("versatile")
    assert v.accel.feasibility == "reach" and v.accel.per_axis_fallback and v.desired_yaw_rate == "liftoff"
    assert v.stack.wbc.friction_coef < v.stack.sim.floor_friction  # the plan stays inside the floor's cone
    assert v.accel.crouch_height > 0.0 and v.accel.crouch_height >= v.accel.box_z[0]  # the deeper push crouch
    assert 0.0 < v.accel.push_acc_z < v.accel.max_lin_acc[2]  # the push planned at a sustainable acceleration
    # only the landing placement: closer under the hips, toward the capture point, the far side's feet clipped
    assert 0.0 <= v.swing.inward_max < SwingConfig().inward_max
    assert v.swing == replace(SwingConfig(), raibert_time=v.swing.raibert_time, capture_gain=v.swing.capture_gain,
                              inward_max=v.swing.inward_max)
    expected = replace(EnvConfig(), desired_yaw_rate=v.desired_yaw_rate, accel=v.accel, task_space=v.task_space,
                       swing=v.swing, landing_yaw_hold=v.landing_yaw_hold,
                       landing_yaw_hold_feedforward=v.landing_yaw_hold_feedforward,
                       landing_yaw_hold_pose_below=v.landing_yaw_hold_pose_below, w_yaw=v.w_yaw,
                       landing_yaw_hold_feedforward_from=v.landing_yaw_hold_feedforward_from,
                       landing_yaw_hold_feedforward_ramp=v.landing_yaw_hold_feedforward_ramp,
                       **{"stack.wbc.friction_coef": v.stack.wbc.friction_coef,
                          "stack.wbc.w_base_ang": v.stack.wbc.w_base_ang,
                          "stack.estimator.foot_velocity_noise": v.stack.estimator.foot_velocity_noise})
    assert v == expected
    # a landing foot's odometry is trusted less than the paper's filter does
    assert v.stack.estimator.foot_velocity_noise > EstimatorConfig().foot_velocity_noise
    for name in ("controller_only", "residual", "policy_only", "e2e", "residual_plus"):
        cfg = ENV_PRESETS[name]
        assert cfg.accel.feasibility == "box" and cfg.accel == AccelConfig(), name
        assert cfg.stack.wbc.friction_coef == 0.5, name
        assert cfg.swing == SwingConfig(), name
        assert cfg.w_yaw == 0.0, name  # the paper's reward
        assert cfg.stack.estimator == EstimatorConfig(), name  # the paper's filter


def test_versatile_controller_jumps_forward_finite():
    """One 0.6 m forward jump of the controller alone in the `versatile` preset: finite, no fall, lands within
    0.2 m of the target."""
    env = make_env("versatile", tasks=((0.6, 0.0, 0.0),), init_yaw_range=0.0, init_joint_noise=0.0)

    def run(key):
        def body(s, _):
            s = env.step(s, jnp.zeros(6))
            return s, s.obs
        return jax.lax.scan(body, env.reset(key), None, length=env.episode_steps)

    final, obs = jax.tree.map(np.asarray, jax.jit(run)(jax.random.PRNGKey(0)))
    assert np.all(np.isfinite(obs)) and final.done == 0.0
    assert final.info.jump_completed[0] == 1.0 and final.info.nonfinite_resets == 0
    assert final.info.landing_error[0] < 0.2, final.info.landing_error


def test_liftoff_lean_tilts_the_push_end_against_the_flight_roll():
    """accel.lean_roll / lean_pitch_backward: the stance action's (roll, pitch) ramps from 0 at lean_time before
    lift-off to lean_roll x the leftward and lean_pitch_backward x the backward part of the lift-off velocity (heading
    frame); a forward jump gets no pitch; off, the action's roll/pitch stay 0; the heading is needed."""
    import dataclasses
    base = AccelConfig()
    lean = dataclasses.replace(base, lean_roll=0.2, lean_pitch_backward=0.1, lean_time=0.1).validate()
    pos, vel = [0.0, 0.0, 0.25], [0.0, 0.0, 0.0]
    # facing +y (yaw pi/2): a world (-0.5, -0.25) m jump asks 1 m/s to the left (world -x) and 0.5 m/s backward
    for t, ramp in ((0.3, 0.0), (0.1, 0.0), (0.05, 0.5), (0.002, 0.98)):
        off = _ctrl_yaw(base, pos, vel, [-0.5, -0.25, 0.0], t, np.pi / 2)
        on = _ctrl_yaw(lean, pos, vel, [-0.5, -0.25, 0.0], t, np.pi / 2)
        np.testing.assert_allclose(off.action[4:6], 0.0, atol=0.0)
        np.testing.assert_allclose(on.action[4:6], [ramp * 0.2 * 1.0, ramp * 0.1 * 0.5], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(on.action[0:4], off.action[0:4], rtol=0.0, atol=0.0)  # the push itself unchanged
    # a forward-right jump: the roll leans the other way, no pitch
    out = _ctrl_yaw(lean, pos, vel, [0.5, -0.5, 0.0], 0.0, 0.0)
    np.testing.assert_allclose(out.action[4:6], [0.2 * -1.0, 0.0], rtol=1e-5, atol=1e-6)
    # out of stance the action is zero, lean included
    flight = accel.accel_controller(lean, jnp.asarray(pos), jnp.asarray(vel), 0.0, jnp.array([0.0, 0.0, 0.023]),
                                    jnp.array([0.0, 1.0, 0.0]), 0.0, 0.5, jnp.asarray(False), yaw=jnp.asarray(0.0))
    np.testing.assert_allclose(flight.action, 0.0, atol=0.0)
    with pytest.raises(ValueError, match="lean_roll"):
        _ctrl(lean, pos, vel, [0.0, 0.5, 0.0], 0.05)  # no heading given
    for field, value in (("lean_roll", 1.5), ("lean_pitch_backward", -2.0), ("lean_time", 0.0)):
        with pytest.raises(ConfigError, match=field):
            dataclasses.replace(base, **{field: value}).validate()
    from mjx_jump.config import ENV_PRESETS
    for name, env_cfg in ENV_PRESETS.items():  # off in every preset, as is the swing's lateral scale
        assert env_cfg.accel.lean_roll == 0.0 and env_cfg.accel.lean_pitch_backward == 0.0, name
        assert env_cfg.swing.raibert_lateral_scale == 1.0, name


def test_raibert_lateral_scale_shrinks_the_sideways_offset_only():
    """swing.raibert_lateral_scale: the landing points' sideways Raibert offset (swing frame y) is scaled, the
    fore-aft offset and the height are kept; 1 is Raibert's rule, 0 lands under the hips, above 1 further out."""
    import dataclasses
    base = SwingConfig()
    half = dataclasses.replace(base, raibert_lateral_scale=0.5).validate()
    v, v_des = jnp.array([0.6, 1.5, 0.3]), jnp.array([0.4, 2.0, 0.0])
    full_pts = np.asarray(swing.raibert_landing(base, v, v_des))
    half_pts = np.asarray(swing.raibert_landing(half, v, v_des))
    hips = np.asarray(kinematics.hip_points())
    off_y = 1.5 * base.raibert_time + base.raibert_gain * (1.5 - 2.0)
    np.testing.assert_allclose(full_pts[:, 1] - hips[:, 1], off_y, rtol=1e-5)
    np.testing.assert_allclose(half_pts[:, 1] - hips[:, 1], 0.5 * off_y, rtol=1e-5)
    np.testing.assert_allclose(half_pts[:, [0, 2]], full_pts[:, [0, 2]], rtol=0.0, atol=0.0)
    zero = dataclasses.replace(base, raibert_lateral_scale=0.0).validate()
    np.testing.assert_allclose(np.asarray(swing.raibert_landing(zero, v, v_des))[:, 1], hips[:, 1], atol=1e-7)
    wide = dataclasses.replace(base, raibert_lateral_scale=1.5).validate()
    np.testing.assert_allclose(np.asarray(swing.raibert_landing(wide, v, v_des))[:, 1] - hips[:, 1], 1.5 * off_y,
                               rtol=1e-5)
    for value in (-0.1, 2.5):
        with pytest.raises(ConfigError, match="raibert_lateral_scale"):
            dataclasses.replace(base, raibert_lateral_scale=value).validate()


def test_state_types_do_not_change_after_a_step():
    """Every leaf of the env's state keeps its shape, dtype and weak type from reset through a step (traced only,
    nothing compiled): otherwise each jitted function of the state compiles a second time on the second step (a
    Python loop over jit(step), deploy's control/physics split)."""
    env = make_env("controller_only")
    s0 = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    s1 = jax.eval_shape(lambda s: env.step(s, jnp.zeros(6)), s0)
    kind = lambda x: (x.shape, x.dtype, x.weak_type)
    assert jax.tree.structure(s0) == jax.tree.structure(s1)
    changed = [jax.tree_util.keystr(p) for (p, a), b in zip(jax.tree_util.tree_leaves_with_path(s0),
                                                            jax.tree.leaves(s1)) if kind(a) != kind(b)]
    assert not changed, changed


def test_zmp_limit_clips_the_brake_to_what_the_feet_support():
    """accel.zmp_limit: the fallback's horizontal acceleration keeps the point mass's zero-moment point (pos - h a /
    g) within the feet's extent on each heading axis; with every foot behind the body no brake is left; "all" clips
    the lift-off tracking command too; "off" leaves the action exactly as it was; the feet and heading are needed."""
    import dataclasses
    base = AccelConfig()
    fb = dataclasses.replace(base, zmp_limit="fallback").validate()
    every = dataclasses.replace(base, zmp_limit="all").validate()
    h = 0.30 - 0.023
    k = 9.81 / h
    ctrl = lambda cfg, pos, vel, disp, t, feet=FEET, yaw=0.0: accel.accel_controller(
        cfg, jnp.asarray(pos), jnp.asarray(vel), 0.0, FEET_CENTER, jnp.asarray(disp), t, 0.5, jnp.asarray(True),
        feet=jnp.asarray(feet), yaw=jnp.asarray(yaw))
    # landing at 1.3 m/s to the left, 0.1 m left of the feet's centre: the box sends it to the preparation pose
    pos, vel = [0.0, 0.1, 0.30], [0.0, 1.3, -0.5]
    off, on = ctrl(base, pos, vel, [0.0, 0.0, 0.0], 0.45), ctrl(fb, pos, vel, [0.0, 0.0, 0.0], 0.45)
    assert bool(off.use_prep) and bool(on.use_prep)
    assert float(off.action[1]) == -15.0  # the PD's full brake (max_lin_acc)
    left_edge = float(np.max(FEET[:, 1])) - 0.1  # the left feet 0.027 m left of the trunk
    np.testing.assert_allclose(on.action[1], -k * left_edge, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(on.action)[[0, 2, 3]], np.asarray(off.action)[[0, 2, 3]], rtol=0.0, atol=0.0)
    # every foot behind the body on the jump's side: no brake at all; a push away from the feet is kept up to the
    # rear edge's bound
    behind = FEET.copy()
    behind[:, 1] -= 0.25
    np.testing.assert_allclose(ctrl(fb, [0.0, 0.0, 0.30], vel, [0.0, 0.0, 0.0], 0.45, behind).action[1], 0.0,
                               atol=1e-6)
    a = accel.zmp_limited(jnp.array([0.0, 20.0]), jnp.array([0.0, 0.0, 0.30]), jnp.asarray(behind), 0.0)
    np.testing.assert_allclose(a, [0.0, -k * float(np.min(behind[:, 1]))], rtol=1e-5)
    # the heading frame: the same feet and state turned by 90 degrees give the turned acceleration
    c, s = 0.0, 1.0
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    turned = ctrl(fb, Rz @ np.array(pos), Rz @ np.array(vel), [0.0, 0.0, 0.0], 0.45, FEET @ Rz.T, np.pi / 2)
    np.testing.assert_allclose(turned.action[0:2], (Rz[:2, :2] @ np.asarray(on.action[0:2])), rtol=1e-5, atol=1e-5)
    # tracking (inside reach, late in the push): "fallback" leaves it, "all" clips it
    args = ([0.0, 0.0, 0.30], [0.0, 0.0, 2.0], [0.0, 0.6, 0.2], 0.02)
    assert not bool(ctrl(base, *args).use_prep)
    np.testing.assert_allclose(ctrl(fb, *args).action, ctrl(base, *args).action, rtol=0.0, atol=0.0)
    np.testing.assert_allclose(ctrl(every, *args).action[1], k * float(-np.min(FEET[:, 1])), rtol=1e-5)
    with pytest.raises(ValueError, match="zmp_limit"):
        accel.accel_controller(fb, jnp.asarray(pos), jnp.asarray(vel), 0.0, FEET_CENTER, jnp.zeros(3), 0.45, 0.5,
                               jnp.asarray(True), feet=jnp.asarray(FEET))  # no heading given
    with pytest.raises(ConfigError, match="zmp_limit"):
        dataclasses.replace(base, zmp_limit="brake").validate()


def test_capture_gain_blends_the_landing_offset_toward_the_capture_point():
    """swing.capture_gain: on each axis with c > 0 the landing offset is (1 - c) Raibert's + c v / omega (omega =
    sqrt(g / landing_height)), clipped to capture_max; an axis with c = 0 keeps Raibert's offset exactly, and the
    default (0, 0) leaves the landing points exactly as they were."""
    import dataclasses
    base = SwingConfig(raibert_time=0.05)
    v, v_des = jnp.array([0.6, 0.8, -0.3]), jnp.array([0.4, 0.5, 0.0])
    hips = np.asarray(kinematics.hip_points())
    raibert = np.asarray(swing.raibert_landing(base, v, v_des))
    off_raibert = 0.05 * np.array([0.6, 0.8]) + base.raibert_gain * np.array([0.2, 0.3])
    np.testing.assert_allclose(raibert[:, 0:2] - hips[:, 0:2], np.broadcast_to(off_raibert, (4, 2)), rtol=1e-5)
    t_c = np.sqrt(base.landing_height / 9.81)
    lat = dataclasses.replace(base, capture_gain=(0.0, 0.5)).validate()
    pts = np.asarray(swing.raibert_landing(lat, v, v_des))
    np.testing.assert_allclose(pts[:, 0], raibert[:, 0], rtol=0.0, atol=0.0)  # forward: Raibert's, to the bit
    np.testing.assert_allclose(pts[:, 2], raibert[:, 2], rtol=0.0, atol=0.0)
    np.testing.assert_allclose(pts[:, 1] - hips[:, 1], 0.5 * off_raibert[1] + 0.5 * 0.8 * t_c, rtol=1e-5)
    full = dataclasses.replace(base, capture_gain=(1.0, 1.0), capture_max=0.12).validate()
    pts = np.asarray(swing.raibert_landing(full, v, v_des))
    np.testing.assert_allclose(pts[:, 0:2] - hips[:, 0:2], np.broadcast_to([0.6 * t_c, 0.12], (4, 2)), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(swing.raibert_landing(full, -v, -v_des))[:, 1] - hips[:, 1], -0.12,
                               rtol=1e-5)
    for field, value in (("capture_gain", (0.0, 1.5)), ("capture_gain", (-0.1, 0.0)), ("capture_max", 0.3)):
        with pytest.raises(ConfigError, match=field):
            dataclasses.replace(base, **{field: value}).validate()
    from mjx_jump.config import ENV_PRESETS
    for name, env_cfg in ENV_PRESETS.items():  # sideways, halfway to the capture point, in the versatile preset only
        assert env_cfg.swing.capture_gain == ((0.0, 0.5) if name == "versatile" else (0.0, 0.0)), name
        assert env_cfg.accel.zmp_limit == "off", name
        assert env_cfg.accel.crouch_yaw == 0.0, name


def test_crouch_yaw_keeps_a_turning_jump_out_of_the_deep_crouch():
    """accel.crouch_yaw: with crouch_speed, the crouch's depth below prep_height is kept up to a lift-off yaw rate
    (the jump's remaining yaw / the 0.5 s flight) of crouch_yaw_from and shrinks linearly to none at crouch_yaw; a
    jump whose turn stays below crouch_yaw_from crouches exactly as before; 0 ignores the turn; it needs the crouch
    it scales."""
    import dataclasses
    full = dataclasses.replace(AccelConfig(), crouch_height=0.10, crouch_time=0.3, crouch_speed=2.0).validate()
    turn = dataclasses.replace(full, crouch_yaw=4.5, crouch_yaw_from=0.5).validate()
    pos, vel, feet_z, kp = [0.0, 0.0, 0.25], [0.0, 0.0, 0.0], 0.023, full.prep_kp
    az = lambda h: np.clip(kp * (feet_z + h - 0.25), -25.0, 25.0)
    depth = full.prep_height - 0.10
    # 1 m forward asks the full crouch; with 1.25 rad of yaw (2.5 rad/s) it keeps half of it, with 2.5 rad (5 rad/s)
    # none; 0.5 m with 0.75 rad: a quarter of the depth (1 m/s) times 0.75
    for disp, h_full, h_turn in (([1.0, 0.0, 0.0], 0.10, 0.10), ([1.0, 0.0, 1.25], 0.10, 0.10 + 0.5 * depth),
                                 ([1.0, 0.0, -2.5], 0.10, full.prep_height),
                                 ([0.5, 0.0, 0.75], 0.135, full.prep_height - 0.5 * 0.75 * depth)):
        a, b = _ctrl(full, pos, vel, disp, 0.25), _ctrl(turn, pos, vel, disp, 0.25)
        assert bool(a.use_prep) and bool(b.use_prep)
        np.testing.assert_allclose(a.action[2], az(h_full), rtol=1e-5)
        np.testing.assert_allclose(b.action[2], az(h_turn), rtol=1e-5)
    for yaw in (0.0, 0.2):  # a turn below crouch_yaw_from: the action to the bit
        np.testing.assert_allclose(_ctrl(turn, pos, vel, [0.8, 0.3, yaw], 0.25).action,
                                   _ctrl(full, pos, vel, [0.8, 0.3, yaw], 0.25).action, rtol=0.0, atol=0.0)
    np.testing.assert_allclose(accel.turn_crouch_scale(4.5, 0.5, jnp.array([0.0, -0.5, -1.5, 3.5, 5.0])),
                               [1.0, 1.0, 0.75, 0.25, 0.0])
    for cfg in (dataclasses.replace(AccelConfig(), crouch_yaw=4.0),
                dataclasses.replace(full, crouch_speed=0.0, crouch_yaw=4.0),
                dataclasses.replace(full, crouch_yaw=0.4)):
        with pytest.raises(ConfigError, match="crouch_yaw"):
            cfg.validate()
    with pytest.raises(ConfigError, match="crouch_yaw"):
        dataclasses.replace(full, crouch_yaw=-1.0).validate()


def test_govern_speed_plans_long_jump_turns_slower_and_leaves_the_rest():
    """accel.govern_speed: a jump faster than govern_speed that turns is planned with its planar speed above the cap
    removed in the share w of its turn (0 up to govern_yaw_from, 1 from govern_yaw_full); direction, vertical and
    yaw kept; a slow jump or a straight one gets the same action to the bit; off in every preset; the ramp must
    rise."""
    import dataclasses
    base = AccelConfig()
    gov = dataclasses.replace(base, govern_speed=1.4, govern_yaw_from=1.0, govern_yaw_full=2.0).validate()
    pos, vel = [0.0, 0.0, 0.25], [0.0, 0.0, 0.0]
    # 1 m at 90 deg of yaw (2 m/s, 3.1 rad/s: w = 1): planned at 1.4 m/s, same direction
    for disp, speed in (([0.6, 0.8, 1.5708], 1.4), ([0.6, -0.8, -0.75], 2.0 - 0.5 * 0.6), ([1.0, 0.0, 0.6], 2.0 - 0.2 * 0.6)):
        v = np.asarray(_ctrl(gov, pos, vel, disp, 0.25).v_liftoff)
        v0 = np.asarray(_ctrl(base, pos, vel, disp, 0.25).v_liftoff)
        np.testing.assert_allclose(np.hypot(v[0], v[1]), speed, rtol=1e-5)
        np.testing.assert_allclose(v[0:2] / np.hypot(v[0], v[1]), v0[0:2] / np.hypot(v0[0], v0[1]), rtol=1e-5)
        np.testing.assert_allclose(v[2:], v0[2:], rtol=0.0, atol=0.0)
    # outside the trigger: a straight 1 m jump, a 0.6 m (1.2 m/s) jump-turn, an in-place 90 deg turn: to the bit
    for disp in ([1.0, 0.0, 0.0], [0.0, -1.0, 0.4], [0.36, 0.48, 1.5708], [0.0, 0.0, 1.5708]):
        for t_left in (0.25, 0.02):
            a, b = _ctrl(gov, pos, vel, disp, t_left), _ctrl(base, pos, vel, disp, t_left)
            for x, y in ((a.action, b.action), (a.v_liftoff, b.v_liftoff), (a.liftoff_pos, b.liftoff_pos)):
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # the governed jump's push is planned for the lower speed: its predicted lift-off point moves in by 0.7
    a, b = _ctrl(gov, pos, vel, [0.6, 0.8, 1.5708], 0.25), _ctrl(base, pos, vel, [0.6, 0.8, 1.5708], 0.25)
    np.testing.assert_allclose(np.asarray(a.liftoff_pos[0:2]), 0.7 * np.asarray(b.liftoff_pos[0:2]), rtol=1e-5)
    with pytest.raises(ConfigError, match="govern_yaw_full"):
        dataclasses.replace(gov, govern_yaw_full=1.0).validate()
    with pytest.raises(ConfigError, match="govern_speed"):
        dataclasses.replace(base, govern_speed=-1.0).validate()
    from mjx_jump.config import ENV_PRESETS
    for name, env_cfg in ENV_PRESETS.items():  # off in every preset
        assert env_cfg.accel.govern_speed == 0.0, name


def test_plan_flight_plans_the_planar_speed_for_the_flight_the_push_gives():
    """accel.plan_flight: the lift-off velocity's planar part covers the displacement in plan_flight seconds instead
    of the scheduled flight (vertical and yaw parts unchanged); plan_speed_max caps that planar speed, direction
    kept, and leaves slower jumps as plan_flight makes them; plan_flight 0 is the paper's plan to the bit."""
    import dataclasses
    base = AccelConfig()
    pf = dataclasses.replace(base, plan_flight=0.4).validate()
    cap = dataclasses.replace(pf, plan_speed_max=2.0).validate()
    pos, vel = [0.0, 0.0, 0.25], [0.0, 0.0, 0.0]
    for disp in ([0.3, 0.0, 0.0], [-0.36, 0.48, 0.5], [0.6, -0.8, 0.0]):
        v0 = np.asarray(_ctrl(base, pos, vel, disp, 0.25).v_liftoff)
        v = np.asarray(_ctrl(pf, pos, vel, disp, 0.25).v_liftoff)
        np.testing.assert_allclose(v[0:2], np.asarray(disp[0:2]) / 0.4, rtol=1e-6)
        np.testing.assert_array_equal(v[2:], v0[2:])
        vc = np.asarray(_ctrl(cap, pos, vel, disp, 0.25).v_liftoff)
        speed = min(np.hypot(disp[0], disp[1]) / 0.4, 2.0)
        np.testing.assert_allclose(np.hypot(vc[0], vc[1]), speed, rtol=1e-5)
        np.testing.assert_allclose(vc[0:2] / np.hypot(*vc[0:2]), v[0:2] / np.hypot(*v[0:2]), rtol=1e-6)
    # the push is planned for it: the commanded planar acceleration grows with the planned speed
    a0 = np.asarray(_ctrl(base, pos, vel, [0.3, 0.0, 0.0], 0.25).action)
    a = np.asarray(_ctrl(pf, pos, vel, [0.3, 0.0, 0.0], 0.25).action)
    np.testing.assert_allclose(a[0], a0[0] * 0.5 / 0.4, rtol=1e-5)
    with pytest.raises(ConfigError, match="plan_flight"):
        dataclasses.replace(base, plan_flight=-0.1).validate()
    with pytest.raises(ConfigError, match="plan_speed_max"):
        dataclasses.replace(base, plan_speed_max=-1.0).validate()
    assert base.plan_flight == 0.0 and base.plan_speed_max == 0.0  # off by default: the paper's plan


def test_inward_max_keeps_the_far_sides_feet_from_crossing_under_the_trunk():
    """swing.inward_max: a sideways landing offset toward the body's midline moves each foot past its own hip by
    at most inward_max; outward offsets and the forward offset are kept, and the default (1: off) leaves the
    landing points exactly as they were."""
    import dataclasses
    base = SwingConfig(raibert_time=0.05, capture_gain=(0.0, 0.5))
    clipped = dataclasses.replace(base, inward_max=0.03).validate()
    v, v_des = jnp.array([0.3, -1.2, 0.0]), jnp.array([0.3, -1.0, 0.0])  # a jump to the right
    hips = np.asarray(kinematics.hip_points())
    free = np.asarray(swing.raibert_landing(base, v, v_des))
    out = np.asarray(swing.raibert_landing(clipped, v, v_des))
    shift = free[:, 1] - hips[:, 1]
    assert np.all(shift < -0.05)  # every foot moves right, the left ones past their hips toward the midline
    right, left = hips[:, 1] < 0, hips[:, 1] > 0
    np.testing.assert_array_equal(out[right], free[right])  # outward: kept
    np.testing.assert_allclose(out[left, 1] - hips[left, 1], -0.03, atol=1e-6)  # inward: clipped
    np.testing.assert_array_equal(out[:, [0, 2]], free[:, [0, 2]])
    np.testing.assert_allclose(np.asarray(swing.inward_clip(0.0, jnp.float32(0.1), jnp.asarray(hips[:, 1]))),
                               np.where(hips[:, 1] > 0, 0.1, 0.0), atol=1e-7)  # a left offset: the right feet held
    with pytest.raises(ConfigError, match="inward_max"):
        dataclasses.replace(base, inward_max=-0.1).validate()


def test_knee_clearance_raises_the_crouch_only_where_a_knee_would_reach_the_floor():
    """accel.knee_clearance: with the feet under the hips a deep crouch keeps its knees high and is left as it was;
    with the front feet 0.10 m ahead of their hips the same crouch would put the front knees on the floor, so the
    preparation pose is raised to the lowest height at which every knee (by inverse kinematics) is the clearance
    above the floor, and no further; accel.lowest_knee rises with the trunk."""
    import dataclasses
    crouch = dataclasses.replace(AccelConfig(), feasibility="reach", crouch_height=0.06, crouch_time=0.3).validate()
    guard = dataclasses.replace(crouch, knee_clearance=0.04).validate()
    pos, vel, disp, t_left, kp = [0.0, 0.0, 0.25], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.25, crouch.prep_kp

    def target(cfg, feet):
        out = accel.accel_controller(cfg, jnp.asarray(pos), jnp.asarray(vel), 0.0, FEET_CENTER, jnp.asarray(disp),
                                     t_left, 0.5, jnp.asarray(True), feet=jnp.asarray(feet), yaw=0.0)
        assert bool(out.use_prep)
        return pos[2] + float(out.action[2]) / kp  # the pose's height, from the PD at rest (below the clip)

    under = FEET.copy()
    ahead = FEET.copy()
    ahead[0:2, 0] += 0.10
    zs = np.linspace(0.10, 0.30, 9)
    knees = [float(accel.lowest_knee(jnp.array([0.0, 0.0, z]), 0.0, jnp.asarray(ahead))) for z in zs]
    assert np.all(np.diff(knees) > 0.0)
    np.testing.assert_allclose(target(crouch, under), 0.023 + 0.06, atol=1e-5)
    np.testing.assert_allclose(target(guard, under), 0.023 + 0.06, atol=1e-5)  # the knees already clear
    np.testing.assert_allclose(target(crouch, ahead), 0.023 + 0.06, atol=1e-5)
    z = target(guard, ahead)
    assert z > 0.15
    lowest = lambda h: float(accel.lowest_knee(jnp.array([0.0, 0.0, h]), 0.0, jnp.asarray(ahead)))
    assert lowest(0.023 + 0.06) < 0.0 < 0.04 - 1e-3 <= lowest(z) < 0.04 + 2e-3  # on the floor; raised just enough
    with pytest.raises(ValueError, match="knee_clearance"):
        accel.accel_controller(dataclasses.replace(AccelConfig(), knee_clearance=0.04).validate(), jnp.asarray(pos),
                               jnp.asarray(vel), 0.0, FEET_CENTER, jnp.asarray(disp), t_left, 0.5, jnp.asarray(True))
    with pytest.raises(ConfigError, match="knee_clearance"):
        dataclasses.replace(AccelConfig(), knee_clearance=-0.01).validate()
