"""Domain randomisation: per-episode samples of physical, actuator and sensor parameters, and their application."""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct
from mujoco import mjx
from mujoco.mjx._src import math as mjx_math

from mjx_jump.config import RandomizationConfig

TRUNK_BODY = 1  # body id of the trunk (world is 0)


@struct.dataclass
class DomainSample:
    """One episode's draw. Factors that are off hold their nominal value (1, 0, ...), so one code path serves all."""

    friction: jax.Array  # () foot-floor sliding friction
    mass_scale: jax.Array  # (nbody,) factor on each link's mass and rotational inertia
    com_offset: jax.Array  # (3,) trunk centre-of-mass offset, m
    strength: jax.Array  # (12,) factor on each motor's torque
    kp_scale: jax.Array  # ()
    kd_scale: jax.Array  # ()
    latency_steps: jax.Array  # () int32, command delay in control steps
    key: jax.Array  # (2,) uint32 raw key for the per-step noise and pushes (advanced every step)


def _uniform(key, rng, shape=(), nominal=1.0):
    if rng is None:
        return jnp.full(shape, nominal, jnp.float32)
    return jax.random.uniform(key, shape, jnp.float32, rng[0], rng[1])


def sample(cfg: RandomizationConfig, key, nbody: int, nominal_friction: float, dt: float) -> DomainSample:
    """Draw one episode's parameters (uniform in each configured range)."""
    ks = jax.random.split(key, 8)
    if cfg.latency is None:
        lat = jnp.zeros((), jnp.int32)
    else:
        lo, hi = int(round(cfg.latency[0] / dt)), int(round(cfg.latency[1] / dt))
        lat = jax.random.randint(ks[6], (), lo, hi + 1, jnp.int32)
    com = jax.random.uniform(ks[2], (3,), jnp.float32, -1.0, 1.0) * cfg.com_shift
    mass = _uniform(ks[1], cfg.mass_scale, (nbody,)).at[0].set(1.0)  # the world body has no mass
    return DomainSample(friction=_uniform(ks[0], cfg.friction, nominal=nominal_friction), mass_scale=mass,
                        com_offset=com, strength=_uniform(ks[3], cfg.motor_strength, (12,)),
                        kp_scale=_uniform(ks[4], cfg.kp_scale), kd_scale=_uniform(ks[5], cfg.kd_scale),
                        latency_steps=lat, key=ks[7])


def nominal(nbody: int, nominal_friction: float) -> DomainSample:
    """The sample of the nominal robot (every factor at its nominal value)."""
    return sample(RandomizationConfig(), jax.random.PRNGKey(0), nbody, nominal_friction, 1.0)


def apply_model(cfg: RandomizationConfig, m: mjx.Model, s: DomainSample) -> mjx.Model:
    """The MJX model of this episode: only the configured fields are replaced (static choice), so a model without
    randomised physics stays the constant it was."""
    if cfg.friction is not None:
        m = m.replace(pair_friction=m.pair_friction.at[:, 0:2].set(s.friction))
    if cfg.mass_scale is not None:
        m = m.replace(body_mass=m.body_mass * s.mass_scale, body_inertia=m.body_inertia * s.mass_scale[:, None])
    if cfg.com_shift > 0.0:
        m = m.replace(body_ipos=m.body_ipos.at[TRUNK_BODY].add(s.com_offset))
    return m


def next_keys(s: DomainSample, n: int):
    """(sample with its key advanced, n fresh keys) for this step's noise and pushes."""
    ks = jax.random.split(s.key, n + 1)
    return s.replace(key=ks[0]), ks[1:]


def sensor_noise(cfg: RandomizationConfig, key, quat, gyro, accel, q, qd):
    """Noisy IMU (orientation tilted by a small random rotation, gyro, accelerometer) and encoders."""
    k = jax.random.split(key, 5)
    n = lambda i, shape, std: std * jax.random.normal(k[i], shape, jnp.float32)
    if cfg.orientation_noise > 0.0:
        half = 0.5 * n(0, (3,), cfg.orientation_noise)  # small-angle rotation, quaternion (1, half)
        quat = mjx_math.normalize(mjx_math.quat_mul(quat, jnp.concatenate([jnp.ones(1), half])))
    gyro = gyro + n(1, (3,), cfg.gyro_noise)
    accel = accel + n(2, (3,), cfg.accel_noise)
    q = q + n(3, q.shape, cfg.joint_pos_noise)
    qd = qd + n(4, qd.shape, cfg.joint_vel_noise)
    return quat, gyro, accel, q, qd


def push(cfg: RandomizationConfig, key, qvel, step, dt: float):
    """Add a horizontal base velocity change of uniform direction and magnitude up to push_velocity, every
    push_interval seconds."""
    every = max(int(round(cfg.push_interval / dt)), 1)
    k1, k2 = jax.random.split(key)
    ang = jax.random.uniform(k1, (), jnp.float32, -jnp.pi, jnp.pi)
    mag = jax.random.uniform(k2, (), jnp.float32, 0.0, cfg.push_velocity)
    due = ((step + 1) % every) == 0
    dv = jnp.where(due, mag, 0.0) * jnp.array([jnp.cos(ang), jnp.sin(ang)])
    return qvel.at[0:2].add(dv)
