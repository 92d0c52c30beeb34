"""Linear Kalman filter for base position and velocity from the IMU and stance-leg kinematics (MIT-style)."""
from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_jump import kinematics
from mjx_jump.config import EstimatorConfig
from mjx_jump.robot import FOOT_RADIUS, GRAVITY, quat_to_rot

# State x = [p (3), v (3), p_foot_1..4 (12)], world frame; p is the trunk origin.
# Process:     p += dt v,  v += dt (R a_imu + g),  feet constant (random walk; large for swing feet).
# Measurements per foot i (3 + 3 + 1):
#   p - p_foot_i = -R r_i                    (leg kinematics, r_i = foot in trunk frame)
#   v            = -R (w x r_i + J_i qd_i)   (leg odometry: a stance foot does not move)
#   p_foot_i,z   = FOOT_RADIUS               (a stance foot is on the floor)
# Swing feet give no measurement, so only stance legs correct the state. The filter reads the
# accelerometer of the previous step (the one that integrated into the current velocity), as a real IMU lags.
NX = 18


@struct.dataclass
class EstimatorState:
    x: jnp.ndarray  # (18,)
    P: jnp.ndarray  # (18, 18)

    @property
    def position(self):
        return self.x[0:3]

    @property
    def velocity(self):
        return self.x[3:6]


def init(base_pos, base_quat, q, cfg: EstimatorConfig = EstimatorConfig()) -> EstimatorState:
    """Filter initialised at a known base position (the robot starts where it is told), velocity 0."""
    R = quat_to_rot(base_quat)
    feet = base_pos + kinematics.foot_positions(q) @ R.T
    x = jnp.concatenate([base_pos, jnp.zeros(3), feet.reshape(12)])
    P = jnp.diag(jnp.concatenate([jnp.full(3, 1e-4), jnp.full(3, 1e-2), jnp.full(12, 1e-4)]))
    return EstimatorState(x=x, P=P)


@functools.lru_cache(maxsize=8)
def _model(dt: float):
    """Constant (A, B, C) of the filter, built once per timestep in NumPy (trace-time constants)."""
    A = np.eye(NX)
    A[0:3, 3:6] = dt * np.eye(3)
    B = np.zeros((NX, 3))
    B[3:6] = dt * np.eye(3)
    C = np.zeros((28, NX))
    for i in range(4):
        C[3 * i:3 * i + 3, 0:3] = np.eye(3)
        C[3 * i:3 * i + 3, 6 + 3 * i:9 + 3 * i] = -np.eye(3)
        C[12 + 3 * i:15 + 3 * i, 3:6] = np.eye(3)
        C[24 + i, 8 + 3 * i] = 1.0
    return A, B, C


def update(state: EstimatorState, cfg: EstimatorConfig, dt: float, base_quat, gyro, accel, q, qd,
           contact) -> EstimatorState:
    """One predict + correct step. contact: (4,) in [0, 1], 1 = stance (trusted), 0 = swing."""
    A, B, C = (jnp.asarray(a, jnp.float32) for a in _model(float(dt)))
    R = quat_to_rot(base_quat)
    a_world = R @ accel + jnp.array([0.0, 0.0, -GRAVITY])

    # Predict.
    x = A @ state.x + B @ a_world
    swing = 1.0 - contact
    foot_q = jnp.repeat(cfg.foot_process_noise**2 + swing * cfg.swing_foot_process_noise**2, 3)
    Q = jnp.diag(jnp.concatenate([
        jnp.full(3, dt * cfg.position_process_noise**2),
        jnp.full(3, dt * cfg.accel_noise**2),
        dt * foot_q,
    ]))
    P = A @ state.P @ A.T + Q

    # Measurements from leg kinematics (trunk frame) rotated to the world frame.
    r = kinematics.foot_positions(q)  # (4, 3)
    rv = kinematics.foot_velocities(q, qd)  # (4, 3)
    y_pos = -(r @ R.T)  # (4, 3)
    y_vel = -((jnp.cross(gyro[None, :], r) + rv) @ R.T)
    y = jnp.concatenate([y_pos.reshape(12), y_vel.reshape(12), jnp.full(4, FOOT_RADIUS)])
    # Feet with contact < 0.5 give no measurement (their rows of C are zeroed: an exact "not measured");
    # contact in [0.5, 1) (e.g. the edges of stance) inflates the measurement noise.
    used = (contact >= 0.5).astype(x.dtype)
    rows = jnp.concatenate([jnp.repeat(used, 3), jnp.repeat(used, 3), used])
    C = C * rows[:, None]
    y = y * rows
    trust = 1.0 + (cfg.swing_measurement_scale - 1.0) * swing  # noise variance multiplier per foot
    Rn = jnp.diag(jnp.concatenate([
        jnp.repeat(trust, 3) * cfg.foot_position_noise**2,
        jnp.repeat(trust, 3) * cfg.foot_velocity_noise**2,
        trust * cfg.foot_height_noise**2,
    ]))

    # Correct (Joseph form keeps P symmetric positive definite in float32).
    S = C @ P @ C.T + Rn
    K = jnp.linalg.solve(S, C @ P).T  # P C^T S^-1 (S, P symmetric)
    x = x + K @ (y - C @ x)
    IKC = jnp.eye(NX) - K @ C
    P = IKC @ P @ IKC.T + K @ Rn @ K.T
    P = 0.5 * (P + P.T)
    ok = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(P))
    # Non-finite sensor input: keep the prediction-free previous estimate (documented safe output).
    return EstimatorState(x=jnp.where(ok, x, state.x), P=jnp.where(ok, P, state.P))


def body_velocity(state: EstimatorState, base_quat):
    """Estimated base velocity in the trunk frame."""
    return quat_to_rot(base_quat).T @ state.velocity


