"""Whole-body controller (after MIT WBIC): IK for joint targets, and a QP for feed-forward torques and forces."""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from mjx_jump import kinematics, linalg, qp
from mjx_jump.config import WBCConfig
from mjx_jump.robot import (GRAVITY, JOINT_LOWER, JOINT_UPPER, SPEED_LIMIT, TORQUE_LIMIT, TOTAL_MASS,
                            quat_to_rot, rot_exp, rot_log, rot_to_rpy, rpy_to_rot, skew)

# Kinematic part. WBIC stacks tasks (body orientation > body position > swing feet) in the null space of the
# stance-foot contacts: dq += (J_i N_pre)^+ (e_i - J_i dq). For a quadruped with 3-DoF legs and point feet every
# task is realisable (the stance legs alone fix the body's 6 DoF), so the hierarchy's solution is exactly
# "each stance leg keeps its foot where it is while the body moves to the commanded pose; each swing leg puts
# its foot at its target", which we compute with closed-form leg IK instead of pseudo-inverses.
#
# Dynamic part. q''_cmd = base acceleration command (feed-forward + task PD) with the stance legs' joint
# accelerations that keep the feet still (J q'' = -(...)) and the swing legs' that track their foot targets.
# The QP of WBIC over z = [d_fb (6), d_f (3 per foot)] with the floating-base rows of the dynamics as equality
# constraints; since the 6x6 base block M_bb is invertible, d_fb = M_bb^-1 (J_b^T F - b) is eliminated and
# the QP is over the 12 foot forces F alone:
#   min  sum_k w_k d_fb,k^2 + w_f |F - F_des|^2
#   s.t. friction pyramid and normal-force bounds for stance feet, swing feet's rows free (their F only
#        enters the cost, so F_swing = F_des,swing = 0 exactly), joint torques within limits.
# Then tau_ff = (M q'' + c - J_c^T F)[6:] with q'' = q''_cmd + [d_fb; 0]. F_des = m (a_cmd + g) / n_stance.
# Approximation: forces act at the foot sphere's centre (2.3 cm above the contact point); the resulting
# moment on the calf is < 0.3 N m at the forces seen.

N_ROWS = 32  # 4 feet x (4 pyramid faces + 1 normal force) + 12 torque limits
# WBCConfig.qp_polish -> the QP's options (read by qp_impl="admm" and "admm_kernel"). "active_set": two primal-dual
# active-set passes from ADMM's guess, then six single-change iterations that repair the rows it got wrong at
# touch-down; a penalty of 1e4 in their equality-QP solves, since in the preconditioned problem the working rows'
# singular values are small where the force cost is weak and a smaller one leaves the multipliers unconverged; each
# solve inverts its matrix by sweeps (linsolve "inv": half the sequential steps of Cholesky + triangular inverse).
# "active_set_fast": see below.
DUAL_ITERS = 48
QP_POLISH = {
    "none": qp.QPOptions(),
    "active_set": qp.QPOptions(polish_passes=2, polish_steps=4, polish_swaps=6, polish_rho=1e4, linsolve="inv"),
    # The same finish with fewer, cheaper solves: two passes and six single changes, each change a Sherman-Morrison
    # update of the equality-QP inverse instead of a new one, then one new inverse on the final working set. The
    # penalty stays at active_set's 1e4: at larger ones a drop's update cancels in float32, and which CPU's rounding
    # it meets decides whether the bar holds.
    "active_set_fast": qp.QPOptions(polish_passes=2, polish_steps=4, polish_swaps=6, polish_rho=1e4,
                                    polish_update="rank1"),
    # A dual active-set finish (mjx_jump.qp.dual) from the cost's minimiser after ADMM's iterations: its working
    # sets stay linearly independent, so it cannot cycle where the primal finish above does; the count covers one
    # add per active row at the solution plus the drops on the way (12 forces: at most 12 independent rows).
    "dual": qp.QPOptions(dual_iters=DUAL_ITERS),
}


@struct.dataclass
class BodyCommand:
    """The WBC's 18-D body command: pose, velocity and acceleration of the 6 base DoFs (world frame)."""

    pos: jax.Array  # (3,) trunk origin position
    rpy: jax.Array  # (3,) roll, pitch, yaw
    lin_vel: jax.Array  # (3,)
    ang_vel: jax.Array  # (3,) world frame
    lin_acc: jax.Array  # (3,)
    ang_acc: jax.Array  # (3,) world frame

    @staticmethod
    def from_vector(v) -> "BodyCommand":
        """[pos 3, rpy 3, lin_vel 3, ang_vel 3, lin_acc 3, ang_acc 3] -> BodyCommand."""
        v = jnp.asarray(v)
        if v.shape[-1:] != (18,):
            raise ValueError(f"body command vector must have 18 entries in its last axis, got shape {v.shape}")
        return BodyCommand(*(v[..., i:i + 3] for i in range(0, 18, 3)))

    def to_vector(self):
        return jnp.concatenate([self.pos, self.rpy, self.lin_vel, self.ang_vel, self.lin_acc, self.ang_acc], -1)

    def check_shapes(self) -> "BodyCommand":
        for name in ("pos", "rpy", "lin_vel", "ang_vel", "lin_acc", "ang_acc"):
            shape = jnp.shape(getattr(self, name))
            if shape[-1:] != (3,):
                raise ValueError(f"BodyCommand.{name} must have shape (..., 3), got {shape}")
        return self


@struct.dataclass
class RobotView:
    """What the controller knows about the robot at one control step."""

    base_pos: jax.Array  # (3,) estimated
    base_vel: jax.Array  # (3,) estimated, world frame
    base_quat: jax.Array  # (4,) IMU orientation (w, x, y, z)
    gyro: jax.Array  # (3,) IMU angular velocity, trunk frame
    q: jax.Array  # (12,) joint encoders
    qd: jax.Array  # (12,)
    mass_matrix: jax.Array  # (18, 18) from the physics model at (orientation, q)
    bias: jax.Array  # (18,) Coriolis, centrifugal, gravity and passive (damping) forces


@struct.dataclass
class WBCOutput:
    q_des: jax.Array  # (12,)
    qd_des: jax.Array  # (12,)
    tau_ff: jax.Array  # (12,) feed-forward torques (clipped to the limits)
    tau_ff_raw: jax.Array  # (12,) before clipping
    forces: jax.Array  # (4, 3) planned ground-reaction forces, world frame
    base_acc: jax.Array  # (6,) base acceleration realised in the plan (world lin, trunk-frame ang)
    base_acc_cmd: jax.Array  # (6,) commanded (feed-forward + PD), same frames
    qdd: jax.Array  # (18,) planned generalised acceleration (qvel coordinates)
    contact_jacobian: jax.Array  # (12, 18) world-frame foot Jacobians used (swing feet zeroed)
    qp: qp.QPSolution
    command_ok: jax.Array  # () bool: command and inputs finite (else a hold-still command was used)
    # (12,) factors on the motors' kp / kd per joint (WBCConfig.stance_kp_scale / stance_kd_scale on the stance
    # legs, 1 on the swing legs); None where the config leaves every gain as it is.
    kp_scale: jax.Array | None = None
    kd_scale: jax.Array | None = None




def _safe_command(cmd: BodyCommand, view: RobotView):
    """Non-finite commands are replaced by 'hold the current pose' (documented safe output)."""
    ok = jnp.all(jnp.isfinite(cmd.to_vector()))
    R = quat_to_rot(view.base_quat)
    hold = BodyCommand(view.base_pos, rot_to_rpy(R), jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), jnp.zeros(3))
    cmd = jax.tree.map(lambda a, b: jnp.where(ok, a, b), cmd, hold)
    return cmd, ok


def qp_problem(cfg: WBCConfig, view: RobotView, cmd: BodyCommand, foot_pos_des, foot_vel_des, contact):
    """The WBC's QP (P, q, A, l, u) for these inputs, as `wbc` builds it (for benchmarks and tests)."""
    p = _plan(cfg, view, cmd, foot_pos_des, foot_vel_des, contact)
    return p["P"], p["q"], p["A"], p["l"], p["u"]


def wbc(cfg: WBCConfig, view: RobotView, cmd: BodyCommand, foot_pos_des, foot_vel_des, contact,
        warm_start: qp.QPSolution | None = None, qp_unroll: bool | None = None,
        qp_matmul: str | None = None) -> WBCOutput:
    """Motor impedance commands for a body command, swing-foot targets (trunk frame, (4,3)) and contact mask.

    warm_start: a previous QP solution (x (12,), y (N_ROWS,)) to start the QP from (qp.solve warm_start).
    qp_unroll: the ADMM iterations and set-up factorisations unrolled (True) or as loops (False) instead of
    QP_POLISH's choice (None); the same steps, but XLA's CPU fusion of the unrolled form is several times slower for
    one robot. qp_matmul: QPOptions.matmul instead of QP_POLISH's (None): "dot" for one robot on a CPU.
    Matmul precision is the caller's (Stack.control sets full float32)."""
    with jax.named_scope("wbc_plan"):  # stage names for benchmarks/kernel_count.py (metadata only)
        p = _plan(cfg, view, cmd, foot_pos_des, foot_vel_des, contact)
    options = QP_POLISH[cfg.qp_polish]
    if qp_unroll is not None:
        options = dataclasses.replace(options, unroll=qp_unroll)
    if qp_matmul is not None:
        options = dataclasses.replace(options, matmul=qp_matmul)
    if cfg.qp_rho_band:
        options = dataclasses.replace(options, rho_carry_band=cfg.qp_rho_band)
    with jax.named_scope("qp_solve"):
        sol = qp.solve(p["P"], p["q"], p["A"], p["l"], p["u"], iters=cfg.qp_iterations, impl=cfg.qp_impl,
                       warm_start=warm_start, options=options)
    F = sol.x
    d_fb = p["G"] @ F - p["g0"]
    tau_raw = p["T"] @ F + p["t0"]
    tau_lim = jnp.asarray(TORQUE_LIMIT)
    tau_ff = jnp.clip(tau_raw, -tau_lim, tau_lim)
    q_des = jnp.clip(p["q_des"], jnp.asarray(JOINT_LOWER), jnp.asarray(JOINT_UPPER))
    qdd = p["qdd_cmd"].at[:6].add(d_fb)
    kp_scale = kd_scale = None
    if cfg.stance_gains:
        kp_scale, kd_scale = stance_gain_scales(cfg, contact)
    return WBCOutput(q_des=q_des, qd_des=p["qd_des"], tau_ff=tau_ff, tau_ff_raw=tau_raw, forces=F.reshape(4, 3),
                     base_acc=qdd[:6], base_acc_cmd=p["base_acc_cmd"], qdd=qdd, contact_jacobian=p["Jc"],
                     qp=sol, command_ok=p["ok"], kp_scale=kp_scale, kd_scale=kd_scale)


def stance_gain_scales(cfg: WBCConfig, contact):
    """(kp factors (12,), kd factors (12,)): the config's stance factors on the joints of the legs the WBC treats as
    in contact (contact > 0.5, as its force plan does), 1 on the others."""
    stance = jnp.repeat(jnp.asarray(contact) > 0.5, 3)
    one = jnp.ones((), jnp.result_type(contact, float))
    return (jnp.where(stance, cfg.stance_kp_scale, one).astype(one.dtype),
            jnp.where(stance, cfg.stance_kd_scale, one).astype(one.dtype))


def _plan(cfg, view, cmd, foot_pos_des, foot_vel_des, contact):
    """Everything up to the QP: joint targets, commanded accelerations, and the QP over foot forces."""
    cmd, ok = _safe_command(cmd, view)
    feet_ok = jnp.all(jnp.isfinite(foot_pos_des)) & jnp.all(jnp.isfinite(foot_vel_des))
    r0 = kinematics.foot_positions(view.q)
    foot_pos_des = jnp.where(feet_ok, foot_pos_des, r0)
    foot_vel_des = jnp.where(feet_ok, foot_vel_des, 0.0)
    ok = ok & feet_ok
    stance = contact > 0.5  # (4,)

    R = quat_to_rot(view.base_quat)
    w_b = view.gyro
    q, qd = view.q, view.qd
    r = r0  # (4, 3) feet, trunk frame
    J = kinematics.leg_jacobians(q)  # (4, 3, 3)
    rv = jnp.einsum("lij,lj->li", J, qd.reshape(4, 3))
    jdqd = kinematics.foot_bias_accelerations(q, qd)

    # ---- Commanded base acceleration: feed-forward + PD on the estimated state (world frame).
    R_des = rpy_to_rot(cmd.rpy)
    a_lin = cmd.lin_acc + jnp.asarray(cfg.kp_base_lin) * (cmd.pos - view.base_pos) \
        + jnp.asarray(cfg.kd_base_lin) * (cmd.lin_vel - view.base_vel)
    e_ori = rot_log(R_des @ R.T)
    a_ang_w = cmd.ang_acc + jnp.asarray(cfg.kp_base_ang) * e_ori + jnp.asarray(cfg.kd_base_ang) * (cmd.ang_vel - R @ w_b)
    a_ang_b = R.T @ a_ang_w
    base_acc_cmd = jnp.concatenate([a_lin, a_ang_b])

    # ---- Kinematic part: joint position and velocity targets, for the stance legs those of the trunk at the
    # commanded attitude and rate, or (WBCConfig.stance_attitude="planned") at the planned rotation's.
    if cfg.stance_attitude == "planned":  # static config
        h = cfg.stance_attitude_horizon
        w_w = R @ w_b
        R_stance = rot_exp(w_w * h + 0.5 * h * h * a_ang_w) @ R
        w_stance_b = R.T @ (w_w + h * a_ang_w)
    else:
        R_stance, w_stance_b = R_des, R.T @ cmd.ang_vel
    stance_target = (r @ R.T + (view.base_pos - cmd.pos)) @ R_stance  # R_stance^T (p_foot - p_des)
    target = jnp.where(stance[:, None], stance_target, foot_pos_des)
    q_des = kinematics.inverse_kinematics(target)
    stance_vel = -(R.T @ cmd.lin_vel)[None, :] - jnp.cross(w_stance_b[None, :], r)
    vel_target = jnp.where(stance[:, None], stance_vel, foot_vel_des)
    qd_des = kinematics.solve_legs(J, vel_target, cfg.damping).reshape(12)
    qd_des = jnp.clip(qd_des, -jnp.asarray(SPEED_LIMIT), jnp.asarray(SPEED_LIMIT))

    # ---- Joint accelerations: stance feet stay still, swing feet track their targets.
    drift = (R.T @ a_lin)[None, :] + jnp.cross(a_ang_b[None, :], r) \
        + jnp.cross(w_b[None, :], jnp.cross(w_b[None, :], r)) + 2.0 * jnp.cross(w_b[None, :], rv) + jdqd
    swing_acc = cfg.kp_swing * (foot_pos_des - r) + cfg.kd_swing * (foot_vel_des - rv) - jdqd
    leg_rhs = jnp.where(stance[:, None], -drift, swing_acc)
    qdd_legs = kinematics.solve_legs(J, leg_rhs, cfg.damping).reshape(12)
    qdd_cmd = jnp.concatenate([base_acc_cmd, qdd_legs])

    # ---- Contact Jacobian (world frame, w.r.t. qvel), swing feet zeroed: (12, 18).
    m = stance.astype(q.dtype)
    Jc = jnp.zeros((4, 3, 18))
    Jc = Jc.at[:, :, 0:3].set(jnp.eye(3))
    Jc = Jc.at[:, :, 3:6].set(-jnp.einsum("ij,ljk->lik", R, jax.vmap(skew)(r)))
    legs = jnp.einsum("ij,ljk->lik", R, J)  # (4, 3, 3)
    for i in range(4):
        Jc = Jc.at[i, :, 6 + 3 * i:9 + 3 * i].set(legs[i])
    Jc = (Jc * m[:, None, None]).reshape(12, 18)

    # ---- QP over the 12 foot forces (delta_fb eliminated).
    M = view.mass_matrix
    h = M @ qdd_cmd + view.bias
    Mbb, Mjb = M[:6, :6], M[6:, :6]
    Jb, Jj = Jc[:, :6], Jc[:, 6:]
    Mbb_inv = linalg.spd_inverse(Mbb)  # the base block of M is SPD; unrolled, no pivot loops (reads its lower half)
    G = Mbb_inv @ Jb.T  # (6, 12): d_fb = G F - g0
    g0 = Mbb_inv @ h[:6]
    W = jnp.array([cfg.w_base_lin] * 3 + [cfg.w_base_ang] * 3)
    n_stance = jnp.sum(m)
    f_total = TOTAL_MASS * (a_lin + jnp.array([0.0, 0.0, GRAVITY]))
    F_des = (m[:, None] * f_total[None, :] / jnp.maximum(n_stance, 1.0)).reshape(12)
    P = 2.0 * (G.T @ (W[:, None] * G) + cfg.w_force * jnp.eye(12))
    qv = -2.0 * (G.T @ (W * g0) + cfg.w_force * F_des)
    T = Mjb @ G - Jj.T  # (12, 12): tau = T F + t0
    t0 = h[6:] - Mjb @ g0

    mu = cfg.friction_coef
    inf = jnp.inf
    A_foot = jnp.array([[1.0, 0.0, -mu], [-1.0, 0.0, -mu], [0.0, 1.0, -mu], [0.0, -1.0, -mu], [0.0, 0.0, 1.0]])
    A_f = jnp.kron(jnp.eye(4), A_foot)  # (20, 12)
    lo_foot = jnp.array([-inf, -inf, -inf, -inf, cfg.f_min])
    up_foot = jnp.array([0.0, 0.0, 0.0, 0.0, cfg.f_max])
    lo_f = jnp.where(stance[:, None], lo_foot[None, :], -inf).reshape(20)
    up_f = jnp.where(stance[:, None], up_foot[None, :], inf).reshape(20)
    tau_lim = jnp.asarray(TORQUE_LIMIT)
    coupled = jnp.max(jnp.abs(T), axis=1) > 1e-6  # rows the forces cannot change are left to the clip
    lo_t = jnp.where(coupled, -tau_lim - t0, -inf)
    up_t = jnp.where(coupled, tau_lim - t0, inf)
    A = jnp.concatenate([A_f, T], axis=0)
    lo = jnp.concatenate([lo_f, lo_t])
    up = jnp.concatenate([up_f, up_t])
    return {"P": P, "q": qv, "A": A, "l": lo, "u": up, "G": G, "g0": g0, "T": T, "t0": t0, "q_des": q_des,
            "qd_des": qd_des, "qdd_cmd": qdd_cmd, "base_acc_cmd": base_acc_cmd, "Jc": Jc, "ok": ok}
