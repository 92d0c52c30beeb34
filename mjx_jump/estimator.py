"""Linear Kalman filter for base position and velocity from the IMU and stance-leg kinematics (MIT-style)."""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_jump import kinematics, linalg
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
#
# Every matrix of this model acts on the x, y and z components alike and separately (A, B, C, Q and the noise R
# are per-axis copies, R diagonal), so a covariance that starts block-diagonal over the axes stays so: the filter
# is exactly three independent 6-state filters, one per axis, on [p_a, v_a, p_foot_1..4,a] with 4 position and 4
# velocity rows (and, for z, the 4 foot-height rows). `update` runs those three (12-row innovation solves,
# padded rows for x and y are exact no-ops); `update_joint` is the 18-state, 28-row form it equals (the
# reference the tests compare with).
NX = 18
NA = 6  # states per axis: p, v, 4 feet
AXIS_INDEX = np.array([[a, 3 + a, 6 + a, 9 + a, 12 + a, 15 + a] for a in range(3)])  # (3, 6) into x
_COV_AXES = np.array([0, 2])  # covariance blocks propagated: x (shared with y) and z
_XYZ = np.array([0, 0, 1])  # those two blocks -> the three axes


@struct.dataclass
class EstimatorState:
    x: jnp.ndarray  # (18,) [p (3), v (3), feet (12)]
    P: jnp.ndarray  # (3, 6, 6) covariance of each axis' [p_a, v_a, p_foot_1..4,a] (cross-axis blocks are 0)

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
    P = jnp.broadcast_to(jnp.diag(jnp.array([1e-4, 1e-2, 1e-4, 1e-4, 1e-4, 1e-4])), (3, NA, NA))
    return EstimatorState(x=x, P=P)


def full_covariance(P_axes) -> jnp.ndarray:
    """(3, 6, 6) per-axis blocks -> the (18, 18) covariance of x."""
    full = jnp.zeros((NX, NX), P_axes.dtype)
    for a in range(3):
        idx = AXIS_INDEX[a]
        full = full.at[np.ix_(idx, idx)].set(P_axes[a])
    return full


def axis_covariance(P_full) -> jnp.ndarray:
    """(18, 18) covariance -> its (3, 6, 6) per-axis diagonal blocks."""
    return jnp.stack([P_full[np.ix_(AXIS_INDEX[a], AXIS_INDEX[a])] for a in range(3)])


@functools.lru_cache(maxsize=8)
def _axis_model(dt: float):
    """Constant per-axis (A, B, C) of the filter: A (6, 6), B (6,), C (3, 12, 6); the x and y axes have no
    height rows (zero rows 8-11)."""
    A = np.eye(NA)
    A[0, 1] = dt
    B = np.zeros(NA)
    B[1] = dt
    C = np.zeros((3, 12, NA))
    for i in range(4):
        C[:, i, 0] = 1.0
        C[:, i, 2 + i] = -1.0
        C[:, 4 + i, 1] = 1.0
        C[2, 8 + i, 2 + i] = 1.0
    return A, B, C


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


def _measure(q, qd, gyro, R):
    """Leg-kinematics measurements in the world frame: (-(R r_i), -(R (w x r_i + J_i qd_i))), each (4, 3)."""
    r = kinematics.foot_positions(q)  # (4, 3)
    rv = kinematics.foot_velocities(q, qd)  # (4, 3)
    return -(r @ R.T), -((jnp.cross(gyro[None, :], r) + rv) @ R.T)


def update(state: EstimatorState, cfg: EstimatorConfig, dt: float, base_quat, gyro, accel, q, qd,
           contact) -> EstimatorState:
    """One predict + correct step. contact: (4,) in [0, 1], 1 = stance (trusted), 0 = swing.

    Three per-axis 6-state filters (see the model note above); equal to `update_joint` up to float rounding."""
    A, B, C = (jnp.asarray(a, jnp.float32) for a in _axis_model(float(dt)))
    R = quat_to_rot(base_quat)
    a_world = R @ accel + jnp.array([0.0, 0.0, -GRAVITY])
    xa = state.x.reshape(NA, 3).T  # (3, 6): row a = x[AXIS_INDEX[a]]

    # Predict (per axis: p += dt v, v += dt a_a, feet constant).
    xa = xa @ A.T + a_world[:, None] * B[None, :]
    swing = 1.0 - contact
    foot_q = cfg.foot_process_noise**2 + swing * cfg.swing_foot_process_noise**2  # (4,)
    q_diag = dt * jnp.concatenate([jnp.array([cfg.position_process_noise**2, cfg.accel_noise**2]), foot_q])
    # The covariance and the gain depend on the contact weights alone, and the x and y filters share their model,
    # noise and initial covariance (`init`), so their covariances stay equal: they are propagated once, for x
    # (reused for y), and once for z. state.P[1] (y) is read as equal to state.P[0].
    P = A @ state.P[_COV_AXES] @ A.T + jnp.diag(q_diag)  # (2, 6, 6): x (= y), z

    y_pos, y_vel = _measure(q, qd, gyro, R)
    is_z = jnp.array([0.0, 0.0, 1.0], xa.dtype)
    y = jnp.concatenate([y_pos.T, y_vel.T, jnp.broadcast_to(FOOT_RADIUS * is_z[:, None], (3, 4))], axis=1)  # (3, 12)
    used = (contact >= 0.5).astype(xa.dtype)
    rows = jnp.concatenate([jnp.broadcast_to(used, (3, 4)), jnp.broadcast_to(used, (3, 4)),
                            is_z[:, None] * used[None, :]], axis=1)  # (3, 12)
    C = C * rows[:, :, None]
    y = y * rows
    trust = 1.0 + (cfg.swing_measurement_scale - 1.0) * swing
    r_h = jnp.where(is_z[:, None] > 0, trust[None, :] * cfg.foot_height_noise**2, 1.0)  # x, y: padded rows
    Rn = jnp.concatenate([jnp.broadcast_to(trust * cfg.foot_position_noise**2, (3, 4)),
                          jnp.broadcast_to(trust * cfg.foot_velocity_noise**2, (3, 4)), r_h], axis=1)  # (3, 12)

    # Correct (Joseph form): the gain for x (= y) and z, batched, then the three axes' states.
    Cc, Rc = C[_COV_AXES], Rn[_COV_AXES]  # the x and y rows are equal
    CP = Cc @ P  # (2, 12, 6)
    S = CP @ jnp.swapaxes(Cc, 1, 2) + jax.vmap(jnp.diag)(Rc)
    # P C^T S^-1 by an unrolled Cholesky inverse of S (SPD: R > 0), no pivot loops (mjx_jump.linalg)
    K = jnp.swapaxes(jax.vmap(linalg.spd_solve)(S, CP), 1, 2)  # (2, 6, 12)
    IKC = jnp.eye(NA) - K @ Cc
    P = IKC @ P @ jnp.swapaxes(IKC, 1, 2) + (K * Rc[:, None, :]) @ jnp.swapaxes(K, 1, 2)
    P = 0.5 * (P + jnp.swapaxes(P, 1, 2))[_XYZ]  # (3, 6, 6)
    K = K[_XYZ]  # (3, 6, 12)
    xa = xa + jnp.einsum("aij,aj->ai", K, y - jnp.einsum("aij,aj->ai", C, xa))
    x = xa.T.reshape(NX)
    ok = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(P))
    # Non-finite sensor input: keep the prediction-free previous estimate (documented safe output).
    return EstimatorState(x=jnp.where(ok, x, state.x), P=jnp.where(ok, P, state.P))


def update_joint(state: EstimatorState, cfg: EstimatorConfig, dt: float, base_quat, gyro, accel, q, qd,
                 contact) -> EstimatorState:
    """The same step as one 18-state filter with a 28-row innovation solve (the reference form of `update`;
    ~8x the arithmetic). Takes and returns the (3, 6, 6) per-axis covariance like `update`."""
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
    P = A @ full_covariance(state.P) @ A.T + Q

    # Measurements from leg kinematics (trunk frame) rotated to the world frame.
    y_pos, y_vel = _measure(q, qd, gyro, R)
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
    P = axis_covariance(0.5 * (P + P.T))
    ok = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(P))
    return EstimatorState(x=jnp.where(ok, x, state.x), P=jnp.where(ok, P, state.P))


def body_velocity(state: EstimatorState, base_quat):
    """Estimated base velocity in the trunk frame."""
    return quat_to_rot(base_quat).T @ state.velocity


