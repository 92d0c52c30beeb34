"""Domain randomisation: config validation, sampling ranges, model fields, delay line, motors, noise, pushes."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import randomize, robot
from mjx_jump.config import ConfigError, MotorConfig, RandomizationConfig, StackConfig
from mjx_jump.env import make_env
from mjx_jump.stack import Stack, StackInput

FAST_COMPILE = True  # short runs: compile time dominates (conftest._fast_compile)

ALL = RandomizationConfig(friction=(0.4, 1.0), mass_scale=(0.9, 1.1), com_shift=0.02, motor_strength=(0.9, 1.1),
                          kp_scale=(0.8, 1.2), kd_scale=(0.8, 1.2), latency=(0.0, 0.01), gyro_noise=0.05,
                          accel_noise=0.2, orientation_noise=0.01, joint_pos_noise=0.005, joint_vel_noise=0.1,
                          push_velocity=0.3, push_interval=0.1)


@pytest.mark.parametrize("field,value,msg", [
    ("friction", (1.0, 0.4), "low must not exceed high"),
    ("friction", (0.4,), "must be a tuple of 2"),
    ("mass_scale", (0.1, 1.0), r"allowed range is \[0.5, 2.0\]"),
    ("latency", (0.0, 0.05), r"latency = \(0.0, 0.05\): allowed range is \[0.0, 0.02\]"),
    ("gyro_noise", -1.0, "gyro_noise = -1.0"),
    ("push_interval", 0.0, "push_interval"),
])
def test_validation_names_field_and_range(field, value, msg):
    with pytest.raises(ConfigError, match=msg):
        RandomizationConfig(**{field: value}).validate()


def test_off_by_default():
    cfg = RandomizationConfig()
    assert not cfg.enabled and not cfg.physics and not cfg.sensors and cfg.latency_steps(0.002) == 0
    assert ALL.validate().enabled and ALL.physics and ALL.sensors and ALL.latency_steps(0.002) == 5


def test_samples_stay_in_their_ranges():
    keys = jax.random.split(jax.random.PRNGKey(3), 512)
    s = jax.vmap(lambda k: randomize.sample(ALL, k, 14, 0.8, 0.002))(keys)
    f, lat = np.asarray(s.friction), np.asarray(s.latency_steps)
    assert f.min() >= 0.4 and f.max() <= 1.0 and f.std() > 0.1
    assert set(np.unique(lat)) == {0, 1, 2, 3, 4, 5}
    m = np.asarray(s.mass_scale)
    assert np.all(m[:, 0] == 1.0) and m[:, 1:].min() >= 0.9 and m[:, 1:].max() <= 1.1
    assert np.abs(np.asarray(s.com_offset)).max() <= 0.02
    n = randomize.nominal(14, 0.8)
    assert float(n.friction) == pytest.approx(0.8) and np.all(np.asarray(n.mass_scale) == 1.0)
    assert int(n.latency_steps) == 0 and np.all(np.asarray(n.strength) == 1.0)


def test_model_fields_replaced_only_when_configured():
    _, m = robot.load_models()
    s = randomize.sample(ALL, jax.random.PRNGKey(0), m.nbody, 0.8, 0.002)
    m2 = randomize.apply_model(ALL, m, s)
    np.testing.assert_allclose(np.asarray(m2.pair_friction[:, 0:2]), float(s.friction), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(m2.body_mass), np.asarray(m.body_mass) * np.asarray(s.mass_scale),
                               rtol=1e-6)
    np.testing.assert_allclose(np.asarray(m2.body_ipos[1]), np.asarray(m.body_ipos[1]) + np.asarray(s.com_offset),
                               atol=1e-7)
    only_friction = RandomizationConfig(friction=(0.5, 0.5))
    m3 = randomize.apply_model(only_friction, m, s)
    assert m3.body_mass is m.body_mass and m3.body_ipos is m.body_ipos


def test_motor_strength_and_gain_scales():
    q = jnp.zeros(12)
    base = robot.motor_torque(MotorConfig(), q, q, q + 0.05, q, q)
    half = robot.motor_torque(MotorConfig(), q, q, q + 0.05, q, q, strength=0.5)
    np.testing.assert_allclose(half, 0.5 * base, rtol=1e-6)
    stiff = robot.motor_torque(MotorConfig(), q, q, q + 0.05, q, q, kp_scale=1.2)
    np.testing.assert_allclose(stiff, 1.2 * base, rtol=1e-6)


def test_sensor_noise_statistics():
    keys = jax.random.split(jax.random.PRNGKey(1), 4000)
    quat = jnp.array([1.0, 0.0, 0.0, 0.0])
    out = jax.vmap(lambda k: randomize.sensor_noise(ALL, k, quat, jnp.zeros(3), jnp.zeros(3), jnp.zeros(12),
                                                    jnp.zeros(12)))(keys)
    qn, gyro, acc, q, qd = (np.asarray(v) for v in out)
    np.testing.assert_allclose(np.linalg.norm(qn, axis=1), 1.0, atol=1e-6)
    assert gyro.std() == pytest.approx(0.05, rel=0.05) and acc.std() == pytest.approx(0.2, rel=0.05)
    assert q.std() == pytest.approx(0.005, rel=0.05) and qd.std() == pytest.approx(0.1, rel=0.05)
    tilt = 2 * np.arcsin(np.linalg.norm(qn[:, 1:], axis=1))
    assert np.sqrt(np.mean(tilt ** 2)) == pytest.approx(0.01 * np.sqrt(3), rel=0.1)


@pytest.fixture(scope="module")
def held_stack():
    """A standing Go1 held by the motors' PD loop (no WBC), with a 3-step command delay and pushes."""
    cfg = RandomizationConfig(latency=(0.006, 0.006), push_velocity=0.5, push_interval=0.02)
    st = Stack(StackConfig(randomization=cfg))
    q0 = st.stand_qpos()

    def run(q_des_seq):
        s = st.init(q0, key=jax.random.PRNGKey(0))

        def body(s, q_des):
            s, view = st.sense(s, jnp.ones(4))
            s, act = st.control(s, view, StackInput(joint_target=q_des))
            s2, info = st.finish(s, act, st.advance(s, act))
            return s2, (info.tau, s.data.qvel[0:2], s2.data.qvel[0:2])
        return jax.lax.scan(body, s, q_des_seq)[1]
    return st, q0, jax.jit(run)


def test_latency_delays_commands_by_whole_steps(held_stack):
    st, q0, run = held_stack
    assert st.delay_steps == 3
    q_des = jnp.tile(jnp.asarray(q0[7:], jnp.float32), (12, 1))
    q_des = q_des.at[4:].add(0.2)  # step change at control step 4
    tau = np.asarray(run(q_des)[0])
    jump = np.abs(np.diff(tau[:, 0]))
    assert int(np.argmax(jump)) + 1 == 4 + 3  # the torque responds 3 steps (6 ms) after the command


def test_pushes_change_base_velocity_on_schedule(held_stack):
    st, q0, run = held_stack
    _, v_before, v_after = (np.asarray(x) for x in run(jnp.tile(jnp.asarray(q0[7:], jnp.float32), (25, 1))))
    dv = np.linalg.norm(v_after - v_before, axis=1)
    every = 10  # push_interval 0.02 s at 500 Hz
    pushed = dv > 0.02
    assert np.all(pushed[every - 1::every]) and not np.any(np.delete(pushed, np.s_[every - 1::every]))
    assert dv.max() <= 0.5 + 0.05


def test_env_with_every_factor_runs_and_differs_per_episode():
    env = make_env("controller_only", **{"stack.randomization": ALL, "tasks": ((0.0, 0.0, 0.0),),
                                         "gait.stance": 0.1, "gait.swing": 0.1})

    def roll(key):
        s = env.reset(key)

        def body(s, _):
            s = env.step(s, jnp.zeros(6))
            return s, (s.obs, s.stack.data.qvel[3:6])
        return jax.lax.scan(body, s, None, length=20)

    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    s, (obs, gyro_true) = jax.jit(jax.vmap(roll))(keys)
    assert np.all(np.isfinite(np.asarray(obs))) and np.all(np.asarray(s.done) == 0)
    assert float(s.stack.dr.friction[0]) != float(s.stack.dr.friction[1])
    # the observation's gyro (entries 9:12) is the noisy IMU, not the true rate: noise reaches the policy
    noise = np.asarray(obs)[..., 9:12] - np.asarray(gyro_true)
    assert 0.02 < noise.std() < 0.1  # gyro_noise 0.05
    nominal = make_env("controller_only", tasks=((0.0, 0.0, 0.0),))
    assert jax.eval_shape(nominal.reset, keys[0]).stack.dr is None  # off by default: no sample, no delay line
