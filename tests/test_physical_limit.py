"""experiments/physical_limit.py: the open-loop push, the rollout's feasibility test and the CEM search, on the
script's tiny size (8 samples x 2 iterations of 0.3 s rollouts). The one compiled search runs the sideways
objective, whose per-side push is the most general curve set; the others differ from it only in the pure
functions decode / joint_targets / objective_value, tested here without a rollout."""
import json
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from experiments import physical_limit as PL  # noqa: E402
from mjx_jump import robot  # noqa: E402
from mjx_jump.config import ConfigError, MotorConfig  # noqa: E402


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("physical_limit")
    out, png = str(d / "limit.json"), str(d / "limit.png")
    result, trace = PL.run(["--size", "tiny", "--objective", "lateral", "--out", out, "--plot", png,
                            "--no-crosscheck", "--seed", "1"])
    return result, trace, out, png


def test_push_targets_symmetry_rate_and_landing():
    cfg = PL.PushConfig(objective="yaw", degree=3).validate()
    z = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, cfg.n_params), jnp.float32)
    push = PL.decode(cfg, z)
    stand = jnp.asarray(robot.STAND_JOINTS, jnp.float32)
    q0, _ = PL.joint_targets(cfg, push, stand, 0.0)
    assert np.allclose(q0, stand, atol=1e-6)  # every push starts at the stand pose
    t, h = 0.1, 1e-4
    q, qd = PL.joint_targets(cfg, push, stand, t)
    fd = (PL.joint_targets(cfg, push, stand, t + h)[0] - PL.joint_targets(cfg, push, stand, t - h)[0]) / (2 * h)
    assert np.allclose(qd, fd, atol=2e-2)  # the velocity target is the target's time derivative
    off = np.asarray(q - stand).reshape(4, 3)
    # FR/FL: hip = mirror + twist on the right (-) and left (+); abduction shift and knee equal on both sides
    assert np.isclose(off[0, 0], off[1, 0]) and np.isclose(off[0, 2], off[1, 2])
    assert not np.isclose(off[0, 1], off[1, 1])
    late = float(jnp.max(push.duration)) + 0.01
    q_land, qd_land = PL.joint_targets(cfg, push, stand, late)
    land = np.asarray(push.landing)
    assert np.allclose(np.asarray(q_land - stand).reshape(4, 3)[:, 1:], land[[0, 0, 1, 1]], atol=1e-6)
    assert np.all(np.asarray(qd_land) == 0.0)
    fwd = PL.PushConfig(objective="forward").validate()
    qf, _ = PL.joint_targets(fwd, PL.decode(fwd, z[: fwd.n_params]), stand, 0.1)
    offf = np.asarray(qf - stand).reshape(4, 3)
    assert np.allclose(offf[0], offf[1]) and np.allclose(offf[2], offf[3]) and np.all(offf[:, 0] == 0.0)


def _mirror(q_off):
    """The left-right mirror image of (4, 3) joint offsets: FR <-> FL, RR <-> RL, abduction negated."""
    return np.asarray(q_off)[[1, 0, 3, 2]] * np.array([-1.0, 1.0, 1.0])


def _swap_sides(cfg, z):
    """Parameters of the sideways push with the right and left groups' blocks exchanged."""
    c, n, n_land = len(cfg.curves), cfg.degree, len(cfg.landing_joints)
    z = np.asarray(z)
    dur, ctrl, land = z[:2], z[2:2 + 2 * c * n].reshape(2, c * n), z[2 + 2 * c * n:].reshape(2, n_land)
    return jnp.asarray(np.concatenate([dur[::-1], ctrl[::-1].reshape(-1), land[::-1].reshape(-1)]), jnp.float32)


def test_lateral_push_is_per_side_and_mirror_consistent():
    cfg = PL.PushConfig(objective="lateral", degree=3).validate()
    assert cfg.n_params == 2 + 2 * 3 * 3 + 2 * 3  # durations, (abduction, hip, knee) x degree per side, landing
    z = jnp.asarray(np.random.default_rng(3).uniform(-1, 1, cfg.n_params), jnp.float32)
    stand = jnp.asarray(robot.STAND_JOINTS, jnp.float32)
    push, mirrored = PL.decode(cfg, z), PL.decode(cfg, _swap_sides(cfg, z))
    assert not np.isclose(float(push.duration[0]), float(push.duration[1]))
    late = float(jnp.max(push.duration)) + 0.01
    for t in (0.03, float(jnp.min(push.duration)) + 0.005, late):  # both pushing, one landed, both landed
        q, qd = PL.joint_targets(cfg, push, stand, t)
        qm, qdm = PL.joint_targets(cfg, mirrored, stand, t)
        off, offm = np.asarray(q - stand).reshape(4, 3), np.asarray(qm - stand).reshape(4, 3)
        assert np.allclose(offm, _mirror(off), atol=1e-6), t
        assert np.allclose(np.asarray(qdm).reshape(4, 3), _mirror(np.asarray(qd).reshape(4, 3)), atol=1e-5), t
        assert np.allclose(off[0], off[2]) and np.allclose(off[1], off[3])  # front and rear legs of a side agree
        assert not np.allclose(off[0], off[1])  # the two sides push differently
    # landing: every joint of the posture, the abduction outward (a left foot to +y, a right foot to -y)
    land = np.asarray(push.landing)
    off = np.asarray(PL.joint_targets(cfg, push, stand, late)[0] - stand).reshape(4, 3)
    assert np.allclose(off[1], land[1], atol=1e-6) and np.allclose(off[0], land[0] * [-1, 1, 1], atol=1e-6)
    out = jnp.ones(cfg.n_params).at[2 + 3:2 + 3 * 3].set(0.0).at[2 + 9 + 3:2 + 18].set(0.0)  # abduction curves only
    off = np.asarray(PL.joint_targets(cfg, PL.decode(cfg, out), stand, 0.1)[0] - stand).reshape(4, 3)
    assert off[1, 0] > 0.1 and off[0, 0] < -0.1 and np.allclose(off[:, 1:], 0.0)


def _track(**over):
    base = dict(phase=jnp.array(2), ended=jnp.array(True), at_rest=jnp.array(True), failed=jnp.array(False),
                alive_steps=jnp.array(100), t_lo=0.0, pos_lo=jnp.zeros(3), vel_lo=jnp.zeros(3), yaw_rate_lo=0.0,
                yaw_lo=0.0, t_td=0.3, pos_td=jnp.array([0.4, 0.0, 0.3]), yaw_td=0.0, pos_end=jnp.zeros(3),
                yaw_end=0.0, pos_last=jnp.zeros(3), apex=0.4, yaw=0.0, prev_yaw=0.0, tau_ratio=jnp.zeros(12),
                speed_ratio=jnp.zeros(12))
    return PL.Track(**{**base, **over})


def test_lateral_objectives_measure_leftward_travel():
    q0 = np.zeros(19, np.float32)
    q0[3] = 1.0  # start heading along +x: left is +y
    tr = _track(pos_lo=jnp.array([0.1, 0.2, 0.3]), pos_td=jnp.array([0.15, 0.7, 0.3]),
                pos_end=jnp.array([0.15, 0.9, 0.3]), pos_last=jnp.array([0.15, 0.8, 0.3]))
    assert float(PL.objective_value("lateral", tr, q0)) == pytest.approx(0.5)  # lift-off to touch-down only
    assert float(PL.objective_value("lateral_displacement", tr, q0)) == pytest.approx(0.8)  # the kept travel
    assert float(PL.objective_value("forward", tr, q0)) == pytest.approx(0.05)
    right = _track(pos_lo=jnp.zeros(3), pos_td=jnp.array([0.0, -0.4, 0.3]))
    assert float(PL.objective_value("lateral", right, q0)) == pytest.approx(-0.4)  # one side: a right jump scores < 0
    q90 = q0.copy()
    q90[3], q90[6] = np.cos(np.pi / 4), np.sin(np.pi / 4)  # heading +y: left is -x
    assert np.allclose(PL.left_axis(q90), [-1.0, 0.0], atol=1e-6)
    tr90 = _track(pos_lo=jnp.zeros(3), pos_td=jnp.array([-0.3, 0.1, 0.3]))
    assert float(PL.objective_value("lateral", tr90, q90)) == pytest.approx(0.3)


def test_config_validation():
    with pytest.raises(ConfigError, match="objective"):
        PL.PushConfig(objective="sideways").validate()
    with pytest.raises(ConfigError, match="landing_abduction_range"):
        PL.PushConfig(objective="lateral", landing_abduction_range=-0.1).validate()
    with pytest.raises(ConfigError, match="push_duration"):
        PL.PushConfig(push_duration=(0.5, 0.2)).validate()
    with pytest.raises(ConfigError, match="samples"):
        PL.CEMConfig(samples=10, restarts=4).validate()


def test_score_ranks_feasible_above_failed_above_grounded():
    plant = PL.Plant.__new__(PL.Plant)  # score() only reads cfg, steps and qpos0
    plant.cfg, plant.steps, plant.qpos0 = PL.PushConfig(), 100, np.zeros(19, np.float32)
    good = plant.score(_track())
    fell = plant.score(_track(failed=jnp.array(True), alive_steps=50))
    grounded = plant.score(_track(phase=jnp.array(0)))
    sliding = plant.score(_track(at_rest=jnp.array(False)))
    assert not bool(sliding[1]) and float(sliding[2]) < 0.0  # landed but still moving: not a feasible jump
    assert bool(good[1]) and float(good[2]) == pytest.approx(0.4)
    assert not bool(fell[1]) and -10.0 < float(fell[2]) < -9.0
    assert not bool(grounded[1]) and float(grounded[2]) < -18.0


def test_tiny_search_output_and_monotone_best(tiny_run):
    result, _, out, png = tiny_run
    on_disk = json.load(open(out))
    assert on_disk["command"].startswith("python experiments/physical_limit.py --size tiny --objective lateral")
    for k in ("git_revision", "device", "timing", "best", "history", "push_config", "cem_config", "sim", "motor"):
        assert k in on_disk, k
    assert on_disk["status"] == "done" and len(on_disk["history"]) == 2
    assert os.path.isfile(png)
    so_far = [h["best_score_so_far"] for h in result["history"]]
    assert so_far[1] >= so_far[0]  # CEM keeps (or improves) its best
    assert so_far[-1] == pytest.approx(max(h["best_score"] for h in result["history"]))
    best = result["best"]
    assert len(best["params"]) == PL.PushConfig(objective="lateral").n_params
    assert best["objective"] == "lateral" and len(best["push"]["landing"][0]) == 3  # abduction, hip, knee
    # the replay of the best parameters reproduces the search's score
    assert best["search_score"] == pytest.approx(so_far[-1], abs=1e-3)
    assert set(best) >= {"feasible", "objective_value", "torque_peak_ratio", "speed_peak_ratio", "flew"}
    if best["flew"]:
        for k in ("liftoff_com_velocity_m_s", "flight_time_s", "ballistic_com", "friction_use_peak", "apex_trunk_m",
                  "liftoff_lateral_velocity_m_s", "roll_at_touchdown_rad", "max_abs_roll_rad"):
            assert k in best, k
        v = best["liftoff_trunk_velocity_m_s"]
        assert best["liftoff_lateral_velocity_m_s"] == pytest.approx(v[1], abs=1e-5)  # start heading +x
        assert best["max_abs_roll_rad"] >= abs(best["roll_at_liftoff_rad"])
        if best["landed_on_feet"]:
            assert best["lateral_flight_distance_m"] == pytest.approx(best["objective_value"], abs=1e-5)


def test_rollout_torques_are_the_motor_model_within_limits(tiny_run):
    _, trace, _, _ = tiny_run
    tau, q, qd = trace["tau"], trace["q"], trace["qd"]
    lim = robot.TORQUE_LIMIT
    assert np.all(np.abs(tau) <= lim + 1e-5)
    again = jax.vmap(lambda *a: robot.motor_torque(MotorConfig(), *a, jnp.zeros(12)))(
        q, qd, trace["q_des"], trace["qd_des"])
    assert np.allclose(tau, np.asarray(again), atol=1e-4)
    fast = (np.abs(qd) >= robot.SPEED_LIMIT) & (tau * qd > 0)
    assert not fast.any()  # no torque accelerates a joint past its speed limit
    assert np.abs(tau).max() > 1.0  # the push did act


def test_time_limit_and_ballistic_range():
    assert not PL.out_of_time(100.0, [5.0], None)
    assert not PL.out_of_time(100.0, [5.0, 4.0], 200.0)
    assert PL.out_of_time(100.0, [5.0, 40.0], 150.0)  # 100 + 2 * 40 + 20 > 150
    assert PL.out_of_time(190.0, [], 200.0)  # the replays and writes alone would overrun
    v = 3.0
    assert PL.best_angle_range(v, 0.0) == pytest.approx(v ** 2 / robot.GRAVITY)  # 45 degrees on level ground
    # a drop lengthens the best range; brute force over launch angles agrees
    ang = np.linspace(0.0, np.pi / 2, 20001)
    vx, vz, h = v * np.cos(ang), v * np.sin(ang), 0.1
    brute = np.max(vx * (vz + np.sqrt(vz ** 2 + 2 * robot.GRAVITY * h)) / robot.GRAVITY)
    assert PL.best_angle_range(v, h) == pytest.approx(brute, rel=1e-6)
