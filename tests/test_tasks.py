"""The task space (mjx_jump.tasks): the sampler, its env hook, the versatile preset and the versatility protocols."""
import dataclasses
import json
import math
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import ars, policy, tasks
from mjx_jump.config import ENV_PRESETS, ConfigError, EnvConfig, TaskSpaceConfig, env_preset
from mjx_jump.env import make_env

FAST_COMPILE = True  # short runs: compile time dominates (conftest._fast_compile)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
from experiments import versatility  # noqa: E402
N = 4000


@pytest.fixture(scope="module")
def draws():
    """N episodes of 3 jumps from a space with every option on: (tasks (N, 3, 3), fixed (3, 3), space)."""
    space = TaskSpaceConfig(enabled=True, distance=(0.2, 0.8), max_yaw=1.0, fixed_sequence_prob=0.25,
                            in_place_fraction=0.1, turn_fraction=0.2).validate()
    fixed = np.array([[0.5, 0.0, 0.0], [0.0, 0.3, 0.1], [-0.4, 0.0, 0.0]], np.float32)
    keys = jax.random.split(jax.random.PRNGKey(0), N)
    out = jax.jit(lambda k: tasks.sample_batch(k, space, 3, fixed))(keys)
    return np.asarray(out), fixed, space


def test_sampler_ranges_and_shares(draws):
    t, fixed, space = draws
    assert t.shape == (N, 3, 3) and t.dtype == np.float32
    is_fixed = np.all(t == fixed, axis=(1, 2))
    assert abs(is_fixed.mean() - 0.25) < 0.03
    d = t[~is_fixed].reshape(-1, 3)
    dist, yaw = np.hypot(d[:, 0], d[:, 1]), d[:, 2]
    still = dist == 0.0
    moving = ~still
    assert np.all(dist[moving] >= 0.2 - 1e-6) and np.all(dist[moving] <= 0.8 + 1e-6)
    assert np.all(np.abs(yaw) <= 1.0 + 1e-6)
    # in place 10 %, pure turns 20 %, the rest moving (with a turn too: turn_while_moving)
    in_place = still & (yaw == 0.0)
    assert abs(in_place.mean() - 0.1) < 0.02 and abs((still & (yaw != 0.0)).mean() - 0.2) < 0.025
    assert abs(moving.mean() - 0.7) < 0.025 and np.mean(yaw[moving] != 0.0) > 0.99
    # directions cover every quadrant about evenly, distance and yaw spread over their ranges
    quad = np.floor_divide(np.arctan2(d[moving, 1], d[moving, 0]) + math.pi, math.pi / 2).astype(int) % 4
    assert np.all(np.abs(np.bincount(quad, minlength=4) / moving.sum() - 0.25) < 0.03)
    assert dist[moving].min() < 0.25 and dist[moving].max() > 0.75 and abs(dist[moving].mean() - 0.5) < 0.02
    assert yaw.min() < -0.95 and yaw.max() > 0.95 and abs(yaw[yaw != 0].mean()) < 0.05


def test_sampler_is_pure_and_options_work():
    space = TaskSpaceConfig(enabled=True)
    batch = jax.jit(tasks.sample_batch, static_argnums=(1, 2))
    k = jax.random.PRNGKey(3)
    keys = jax.random.split(k, 500)
    a, b = np.asarray(batch(keys, space, 5)), np.asarray(batch(keys, space, 5))
    assert np.array_equal(a, b) and len({x.tobytes() for x in a}) == 500
    # default fixed sequence: the paper's, repeated to n_jumps
    always = dataclasses.replace(space, fixed_sequence_prob=1.0)
    np.testing.assert_array_equal(np.asarray(batch(keys[:1], always, 7))[0],
                                  np.asarray(tasks.PAPER_SEQUENCE + tasks.PAPER_SEQUENCE[:2], np.float32))
    assert tasks.PAPER_SEQUENCE == EnvConfig().tasks
    flat = np.asarray(batch(keys, dataclasses.replace(space, turn_while_moving=False), 4))
    assert np.all(flat[..., 2] == 0.0) and np.all(np.hypot(flat[..., 0], flat[..., 1]) <= 1.0 + 1e-6)
    turns = np.asarray(batch(keys, dataclasses.replace(space, turn_fraction=1.0), 4))
    assert np.all(turns[..., :2] == 0.0) and np.abs(turns[..., 2]).max() > 1.5
    with pytest.raises(ConfigError, match="n_jumps"):
        tasks.sample(k, space, 0)


@pytest.mark.parametrize("field,value", [("distance", (0.0, 2.5)), ("distance", (1.5, 1.0)), ("distance", None),
                                         ("max_yaw", -0.1),
                                         ("fixed_sequence_prob", 1.2), ("turn_fraction", -0.5), ("enabled", 1)])
def test_task_space_validation_names_the_field(field, value):
    with pytest.raises(ConfigError, match=f"TaskSpaceConfig.{field}"):
        dataclasses.replace(TaskSpaceConfig(), **{field: value}).validate()
    with pytest.raises(ConfigError, match="in_place_fraction \\+ turn_fraction"):
        TaskSpaceConfig(in_place_fraction=0.6, turn_fraction=0.5).validate()
    with pytest.raises(ConfigError, match="EnvConfig.task_space"):
        EnvConfig(task_space={"enabled": True}).validate()


def test_versatile_preset_and_train_size():
    from mjx_jump import train

    cfg = env_preset("versatile")
    assert cfg.task_space.enabled and cfg.desired_yaw_rate == "liftoff" and cfg.tasks == tasks.PAPER_SEQUENCE
    # besides the task space, only the controller options the preset names differ from residual_plus
    plus = ENV_PRESETS["residual_plus"]
    assert dataclasses.replace(cfg, task_space=TaskSpaceConfig()) == dataclasses.replace(
        plus, accel=cfg.accel, swing=cfg.swing,
        stack=dataclasses.replace(plus.stack, wbc=cfg.stack.wbc, estimator=cfg.stack.estimator),
        landing_yaw_hold=cfg.landing_yaw_hold, landing_yaw_hold_feedforward=cfg.landing_yaw_hold_feedforward,
        landing_yaw_hold_pose_below=cfg.landing_yaw_hold_pose_below, w_yaw=cfg.w_yaw,
        landing_yaw_hold_feedforward_from=cfg.landing_yaw_hold_feedforward_from,
        landing_yaw_hold_feedforward_ramp=cfg.landing_yaw_hold_feedforward_ramp)
    assert cfg.w_yaw > 0.0 and plus.w_yaw == 0.0  # the heading term is the versatile preset's, not the paper's
    assert cfg.stack.wbc == dataclasses.replace(plus.stack.wbc, friction_coef=cfg.stack.wbc.friction_coef,
                                                w_base_ang=cfg.stack.wbc.w_base_ang)
    assert cfg.stack.estimator == dataclasses.replace(plus.stack.estimator,
                                                      foot_velocity_noise=cfg.stack.estimator.foot_velocity_noise)
    assert all(not p.task_space.enabled for n, p in ENV_PRESETS.items() if n != "versatile")
    args = train.build_parser().parse_args(["--preset", "versatile", "--size", "gpu_versatile", "--out", "x"])
    run = train.resolve(args)
    assert run["ars_cfg"].num_directions == 2048 and run["ars_cfg"].top_directions == 1024
    assert run["checkpoint_every"] == 5 and run["env_cfg"] == cfg
    # the existing sizes are unchanged
    assert train.SIZES["gpu"]["ars"] == ars.ARSConfig() and train.SIZES["gpu"]["checkpoint_every"] == 10
    assert train.SIZES["cpu"]["ars"].num_directions == 4
    # the CPU size for the task space: common tasks, the task space's own episodes
    run = train.resolve(train.build_parser().parse_args(["--preset", "versatile", "--size", "cpu_versatile",
                                                         "--out", "x"]))
    assert run["ars_cfg"].common_tasks and run["env_cfg"] == cfg
    # a --set reaches the task space
    args = train.build_parser().parse_args(["--preset", "versatile", "--out", "x", "--set",
                                            "env.task_space.distance=(0.2,0.8)"])
    assert train.resolve(args)["env_cfg"].task_space.distance == (0.2, 0.8)


def test_stored_configs_round_trip():
    """Stored configs without the field load with the task space off (old runs unchanged); the versatile one
    round-trips through config.json's JSON."""
    from mjx_jump.evaluate import env_config_from_json
    from mjx_jump.config import to_json as _jsonable

    old = _jsonable(ENV_PRESETS["residual_plus"])
    del old["task_space"]
    assert env_config_from_json(json.loads(json.dumps(old))) == ENV_PRESETS["residual_plus"]
    v = env_preset("versatile")
    assert env_config_from_json(json.loads(json.dumps(_jsonable(v)))) == v


def test_antithetic_pairs_share_tasks():
    """ARS gives a direction's + and - rollouts the same episode key, so the tasks the env samples from it are the
    same: with returns that depend on the tasks alone, every r+ - r- is 0 (no update) while returns vary."""
    space = TaskSpaceConfig(enabled=True)

    def evaluate(pb, norm, keys):
        r = jax.vmap(lambda k: jnp.sum(tasks.sample(k, space, 5) ** 2))(keys)
        return r, jax.vmap(policy.batch_stats)(jnp.zeros((pb.shape[0], 2, 3)))

    cfg = ars.ARSConfig(num_directions=6, top_directions=3, seed=1)
    _, m = ars.make_iteration(cfg, evaluate, ars.make_mesh())(ars.init_state(cfg, jnp.zeros(8), 3))
    assert float(m["sigma_r"]) > 0.0 and float(m["update_norm"]) == 0.0


@pytest.fixture(scope="module")
def hooked():
    """A 3-jump env with the task space on and its jitted reset (one compile per call signature)."""
    env = make_env("versatile", tasks=tasks.PAPER_SEQUENCE[:3])
    return env, jax.jit(env.reset)


def test_env_hook(hooked):
    env, reset = hooked
    key = jax.random.PRNGKey(5)
    s = reset(key)
    want = tasks.sample(jax.random.fold_in(key, 11), env.cfg.task_space, 3, env.tasks)
    np.testing.assert_array_equal(np.asarray(s.info.tasks), np.asarray(want))
    np.testing.assert_array_equal(np.asarray(env.draw_tasks(key)), np.asarray(want))  # what protocols draw outside
    others = [np.asarray(reset(jax.random.PRNGKey(i)).info.tasks) for i in range(6, 10)]
    assert all(not np.array_equal(o, np.asarray(s.info.tasks)) for o in others)
    # the sampled tasks are all that changes: reset with them given explicitly (the path without the task space)
    # is the same state, leaf for leaf
    s_given = reset(key, s.info.tasks)
    for a, b in zip(jax.tree.leaves(s), jax.tree.leaves(s_given)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # explicit tasks override the sampling
    explicit = jnp.asarray([[0.3, 0.0, 0.0]] * 3)
    np.testing.assert_array_equal(np.asarray(reset(key, explicit).info.tasks), np.asarray(explicit))


def test_env_without_task_space_never_samples(monkeypatch):
    """Task space off (every preset but versatile): reset traces exactly as before the hook, which is never
    reached; the same env with it on does reach it."""
    import mjx_jump.env as env_mod

    def boom(*a, **k):
        raise AssertionError("sampled")

    monkeypatch.setattr(env_mod, "sample_tasks", boom)
    key = jax.random.PRNGKey(0)
    # reset samples exactly when cfg.task_space.enabled, so one traced preset stands for the others
    assert [n for n, c in ENV_PRESETS.items() if c.task_space.enabled] == ["versatile"]
    jax.eval_shape(make_env("controller_only", tasks=((0.0, 0.0, 0.0),)).reset, key)
    with pytest.raises(AssertionError, match="sampled"):
        jax.eval_shape(make_env("versatile", tasks=((0.0, 0.0, 0.0),)).reset, key)


# ------------------------------------------------------------------------------------------------- protocols
def test_protocol_task_sets():
    omni = tasks.omni_tasks()
    assert len(omni) == 36
    t = np.asarray(list(omni.values()))
    np.testing.assert_allclose(sorted(set(np.round(np.hypot(t[:, 0], t[:, 1]), 6))), [0.3, 0.6, 1.0])
    ang = np.unique(np.round(np.degrees(np.arctan2(t[:, 1], t[:, 0])), 3) % 360)
    np.testing.assert_allclose(ang, np.arange(0, 360, 30), atol=1e-3)
    assert omni["dir000.0_1m"] == (1.0, 0.0, 0.0) and omni["dir090.0_0.3m"] == (0.0, 0.3, 0.0)
    turns = tasks.turn_tasks()
    assert max(abs(v[2]) for v in turns.values()) == pytest.approx(math.pi / 2)
    assert all(v[:2] == (0.0, 0.0) for v in turns.values())
    cfg = tasks.continuous_config(EnvConfig(), tasks.continuous_space(), 20)
    assert len(cfg.tasks) == 20 and cfg.task_space.enabled and cfg.task_space.fixed_sequence_prob == 0.0
    with pytest.raises(ConfigError, match="--directions"):
        tasks.omni_tasks(0)
    with pytest.raises(ConfigError, match="--continuous-jumps"):
        tasks.continuous_config(EnvConfig(), tasks.continuous_space(), 60)


def test_continuous_stats_scores_each_jump_against_its_task():
    v = versatility
    raw = {"done": np.array([0.0, 1.0]), "jump_completed": np.array([[1.0, 1.0, 1.0], [1.0, 0.0, 0.0]]),
           "tasks": np.array([[[1.0, 0, 0], [0, 0.2, 0], [0, 0, 1.0]], [[0.4, 0, 0], [0.4, 0, 0], [0.4, 0, 0]]]),
           # errors vs tolerance 0.1 + 0.25 d: 0.3 <= 0.35 ok; 0.2 > 0.15 not; yaw 0.9 vs 1.0 ok (<= 0.35)
           "landing_error": np.array([[0.3, 0.2, 0.05], [0.1, np.nan, np.nan]]),
           "yaw_change": np.array([[0.0, 0.0, 0.9], [0.0, np.nan, np.nan]]),
           "return": np.array([1.0, 0.5]), "term_reason": np.array([0, 1])}
    s = v.continuous_stats(raw)
    assert s["trial_success_rate"] == 0.5 and s["jumps_attempted"] == 5 and s["jumps_succeeded"] == 4
    assert s["accurate_jump_rate"] == pytest.approx(3 / 5) and s["accurate_of_scheduled_jumps"] == pytest.approx(3 / 6)
    assert s["per_trial"]["jumps_accurate"] == [2, 1] and s["terminations"]["height"] == 1
    # split by |commanded yaw| (thirds of the largest): the fall is a no-turn jump's, the one turn accurate
    small, middle, large = s["accurate_by_abs_yaw"]
    assert (small["jumps_attempted"], small["jumps_failed"], small["accurate_jump_rate"]) == (4, 1, pytest.approx(0.5))
    assert middle["jumps_attempted"] == 0 and middle["accurate_jump_rate"] is None
    assert (large["jumps_attempted"], large["jumps_failed"], large["accurate_yaw_jump_rate"]) == (1, 0, 1.0)
    assert large["yaw_error_rad"]["mean"] == pytest.approx(0.1) and large["abs_yaw_rad"] == [pytest.approx(2 / 3), 1.0]




def test_the_controller_a_user_gets_is_ours_and_the_papers_is_one_preset_away(tmp_path):
    """With no preset and no checkpoint, the evaluation CLIs run `versatile`'s controller alone; --preset
    controller_only gives the paper's."""
    from mjx_jump import evaluate

    ours = evaluate.plan(tasks=["in_place"], out=str(tmp_path / "a"))
    assert ours["preset"] == "versatile" and ours["cfg"].accel == ENV_PRESETS["versatile"].accel
    assert [c[0] for c in ours["columns"]] == [evaluate.CONTROLLER_COLUMN]
    paper = evaluate.plan(tasks=["in_place"], preset="controller_only", out=str(tmp_path / "b"))
    assert paper["preset"] == "controller_only" and paper["cfg"].accel == EnvConfig().accel
    v = versatility.resolve(versatility.build_parser().parse_args(["--out", str(tmp_path / "v")]))
    assert [c.name for c in v["columns"]] == [f"{evaluate.CONTROLLER_COLUMN} (versatile)"]
