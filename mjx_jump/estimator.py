"""Linear Kalman filter for base position and velocity from the IMU and stance-leg kinematics (MIT-style)."""
from __future__ import annotations

import functools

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
# Swing feet give no measurement, so only stance legs correct the state. With
# EstimatorConfig.touchdown_velocity_delay > 0 a foot's odometry row waits that long after its touch-down: in the
# first steps of contact the foot is still moving (impact, bounce, the swing's own velocity), so the "does not move"
# row is false there, and at the filter's trust it snaps the estimate toward the swing leg's velocity. With
# EstimatorConfig.odometry_gate > 0 a row is also left out where it disagrees with the predicted velocity by more than
# the gate (a foot that bounces or slides at any time). The filter reads the
# accelerometer of the previous step (the one that integrated into the current velocity), as a real IMU lags.
#
# Every matrix of this model acts on the x, y and z components alike and separately (A, B, C, Q and the noise R
# are per-axis copies, R diagonal), so a covariance that starts block-diagonal over the axes stays so: the filter
# is exactly three independent 6-state filters, one per axis, on [p_a, v_a, p_foot_1..4,a] with 4 position and 4
# velocity rows (and, for z, the 4 foot-height rows). `update` runs those three with the rows folded in one
# at a time (scalar updates, elementwise only); `update_joint` is the 18-state, 28-row batch form it equals (the
# reference the tests compare with).
NX = 18
NA = 6  # states per axis: p, v, 4 feet
AXIS_INDEX = np.array([[a, 3 + a, 6 + a, 9 + a, 12 + a, 15 + a] for a in range(3)])  # (3, 6) into x
# Index tuples, made arrays where they are used (jnp.asarray, under the caller's x64 setting): a module-level NumPy
# index array is converted once per process and cached, so indexing with it in float64 after float32 fails.
_COV_AXES = (0, 2)  # covariance blocks propagated: x (shared with y) and z
_XYZ = (0, 0, 1)  # those two blocks -> the three axes


@struct.dataclass
class EstimatorState:
    x: jnp.ndarray  # (18,) [p (3), v (3), feet (12)]
    P: jnp.ndarray  # (3, 6, 6) covariance of each axis' [p_a, v_a, p_foot_1..4,a] (cross-axis blocks are 0)
    # (4,) s each foot has been trusted without a break (EstimatorConfig.touchdown_velocity_delay > 0; else None)
    contact_time: jnp.ndarray | None = None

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
    contact_time = None
    if cfg.touchdown_velocity_delay > 0.0:  # static config: the robot starts standing, its feet settled
        contact_time = jnp.full(4, cfg.touchdown_velocity_delay, x.dtype)
    return EstimatorState(x=x, P=P, contact_time=contact_time)


def odometry_feet(state: EstimatorState, cfg: EstimatorConfig, dt: float, used, y_vel, v_pred):
    """((4,) contact times after this step, (4,) 0/1 feet whose leg-odometry row is used): every trusted foot
    (`used`), less, with cfg.touchdown_velocity_delay > 0, those not yet trusted for longer than it, and with
    cfg.odometry_gate > 0 those whose odometry (y_vel (4, 3)) differs from the predicted velocity v_pred (3,) by
    more than it."""
    contact_time = state.contact_time
    if cfg.touchdown_velocity_delay > 0.0:  # static config
        contact_time = jnp.where(used > 0.0, state.contact_time + dt, 0.0)
        used = used * (contact_time > cfg.touchdown_velocity_delay + 0.5 * dt)
    if cfg.odometry_gate > 0.0:  # static config
        used = used * (jnp.linalg.norm(y_vel - v_pred, axis=1) <= cfg.odometry_gate)
    return contact_time, used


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


def _correct_row(P, x, terms, y, r):
    """Fold one scalar measurement y_a = c . x_a + noise (variance r) into the covariance blocks and the states.

    P (2, 6, 6): the x (= y) and z covariance blocks; x (3, 6): the three axes' states; terms: [(state index,
    coefficient (2,) per block)], the nonzeros of c (0 = not measured: an exact no-op); y (3,) per axis.
    P - (P c)(P c)^T / s with s = c P c + r is the Kalman update by this row alone (symmetric by construction);
    for a diagonal noise covariance a sequence of them equals the batch update over all rows."""
    pc = linalg.pairwise_sum([c[:, None] * P[:, :, i] for i, c in terms])  # (2, 6) = P c
    s = linalg.pairwise_sum([c * pc[:, i] for i, c in terms]) + r  # (2,)
    P = P - pc[:, :, None] * pc[:, None, :] / s[:, None, None]
    gain = (pc / s[:, None])[jnp.asarray(_XYZ)]  # (3, 6)
    e = y - linalg.pairwise_sum([c[jnp.asarray(_XYZ)] * x[:, i] for i, c in terms])  # (3,) innovations
    return P, x + gain * e[:, None]


def update(state: EstimatorState, cfg: EstimatorConfig, dt: float, base_quat, gyro, accel, q, qd,
           contact) -> EstimatorState:
    """One predict + correct step. contact: (4,) in [0, 1], 1 = stance (trusted), 0 = swing.

    The three per-axis 6-state filters of the model note above, with the measurement rows folded in one at a time
    (the noise is diagonal, so this is the batch update exactly) and every product written out over the model's
    sparsity (each row of C has one or two unit entries): elementwise arithmetic on the covariance blocks, no
    matrix products, no solves. The four leg-odometry rows measure the same state (v) and are folded as one,
    their precision-weighted mean (exact for independent noise). Equal to `update_joint` (the 18-state, 28-row
    batch form) up to float rounding."""
    R = quat_to_rot(base_quat)
    a_world = R @ accel + jnp.array([0.0, 0.0, -GRAVITY])
    x = state.x.reshape(NA, 3).T  # (3, 6): row a = x[AXIS_INDEX[a]]
    dtype = x.dtype

    # Predict (per axis: p += dt v, v += dt a_a, feet constant): P <- A P A^T + Q with A = I + dt e_p e_v^T.
    x = x.at[:, 0].add(dt * x[:, 1]).at[:, 1].add(dt * a_world)
    # The covariance and gain depend on the contact weights and the feet's odometry use alone (one choice for all
    # three axes), and the x and y filters share their model, noise and initial covariance (`init`), so their
    # covariances stay equal: they are propagated once, for x (reused for y), and once for z. state.P[1] (y) is read
    # as equal to state.P[0].
    P = state.P[jnp.asarray(_COV_AXES)]  # (2, 6, 6)
    P = P.at[:, 0, :].add(dt * P[:, 1, :])
    P = P.at[:, :, 0].add(dt * P[:, :, 1])
    swing = 1.0 - contact
    foot_q = cfg.foot_process_noise**2 + swing * cfg.swing_foot_process_noise**2  # (4,)
    P = P + jnp.diag(dt * jnp.concatenate([jnp.array([cfg.position_process_noise**2, cfg.accel_noise**2]), foot_q]))

    # Correct: feet with contact < 0.5 give no measurement; contact in [0.5, 1) inflates the measurement noise.
    y_pos, y_vel = _measure(q, qd, gyro, R)  # (4, 3) each, world frame
    used = (contact >= 0.5).astype(dtype)
    contact_time, vel_used = odometry_feet(state, cfg, dt, used, y_vel, x[:, 1])
    trust = 1.0 + (cfg.swing_measurement_scale - 1.0) * swing  # noise variance multiplier per foot
    both, z_only = jnp.ones(2, dtype), jnp.array([0.0, 1.0], dtype)  # the height rows exist for z only
    for i in range(4):  # p - p_foot_i
        P, x = _correct_row(P, x, [(0, used[i] * both), (2 + i, -used[i] * both)], y_pos[i],
                            trust[i] * cfg.foot_position_noise**2)
    w = vel_used / (trust * cfg.foot_velocity_noise**2)  # (4,) precisions of the velocity rows
    w_sum = jnp.sum(w)
    seen = (w_sum > 0).astype(dtype)
    w_sum = jnp.where(w_sum > 0, w_sum, 1.0)
    P, x = _correct_row(P, x, [(1, seen * both)], (w @ y_vel) / w_sum, 1.0 / w_sum)  # v, all legs at once
    for i in range(4):  # p_foot_i,z
        P, x = _correct_row(P, x, [(2 + i, used[i] * z_only)], jnp.full(3, FOOT_RADIUS, dtype),
                            trust[i] * cfg.foot_height_noise**2)

    P = P[jnp.asarray(_XYZ)]  # (3, 6, 6)
    x = x.T.reshape(NX)
    ok = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(P))
    # Non-finite sensor input: keep the prediction-free previous estimate (documented safe output).
    return EstimatorState(x=jnp.where(ok, x, state.x), P=jnp.where(ok, P, state.P), contact_time=contact_time)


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
    contact_time, vel_used = odometry_feet(state, cfg, dt, used, y_vel, x[3:6])
    rows = jnp.concatenate([jnp.repeat(used, 3), jnp.repeat(vel_used, 3), used])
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
    return EstimatorState(x=jnp.where(ok, x, state.x), P=jnp.where(ok, P, state.P), contact_time=contact_time)


def body_velocity(state: EstimatorState, base_quat):
    """Estimated base velocity in the trunk frame."""
    return quat_to_rot(base_quat).T @ state.velocity


