"""What limits the forward push: a per-step trace of one stance of the controller alone (RESULTS.md, "maximum
forward distance").

    python experiments/push_diagnosis.py [--distance 1.0] [--lateral 0.0] [--jumps 2] [--stance 1] [--every 10]
        [--attitude-every 0] [--wbc-angular] [--set FIELD=VALUE ...] [--out experiments/results/push_diagnosis.json]

One episode of --jumps identical forward jumps, no initial noise, seed 0. For the stance that launches jump
--stance (0 = the first), every --every control steps: the acceleration controller's command (= the WBC's linear
feed-forward: its body command's pose and velocity are the current ones, so the linear PD adds nothing), whether it
is in its preparation-pose fallback, the whole-body plan's base acceleration, the true realised acceleration
(finite difference of the true base velocity), the QP's status and residuals, which QP rows are active (friction
pyramid faces, normal-force bounds, torque rows), the motors' torque against the limit and the torque-speed fade,
joint speeds, and each leg's hip-foot distance against full extension. A summary over the stance says how many
steps each constraint was active, the lift-off velocity, the whole robot's angular momentum split (trunk, legs) at
the first step after the scheduled lift-off, the trunk's largest rates in the flight and its attitude and rates at
the first touch-down, and where the feet are then and at lift-off relative to their hips (the swing's sweep).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402
from mjx_jump.config import DEFAULT_CONTROLLER_PRESET, TaskSpaceConfig, env_preset, replace  # noqa: E402
from mjx_jump.env import TERM_REASONS, JumpEnv  # noqa: E402
from mjx_jump.evaluate import _git_revision  # noqa: E402

SCRIPT = "push_diagnosis.py"


def trace(env: JumpEnv, wbc_angular: bool = False) -> dict:
    import jax
    import jax.numpy as jnp

    from mjx_jump import kinematics
    from mjx_jump.robot import quat_to_rot, rot_to_rpy
    from mjx_jump.robot import CALF_LENGTH, SPEED_LIMIT, THIGH_LENGTH, TORQUE_LIMIT
    from mjx_jump.stack import full_precision

    mu, fmax = env.cfg.stack.wbc.friction_coef, env.cfg.stack.wbc.f_max
    fade0 = env.cfg.stack.motor.speed_fade_start
    tau_lim, vmax = jnp.asarray(TORQUE_LIMIT), jnp.asarray(SPEED_LIMIT)
    reach = THIGH_LENGTH + CALF_LENGTH

    @full_precision
    def body(s, _):
        p = env.control(s, jnp.zeros(env.action_size))
        w = p.act.wbc
        d = p.state.stack.data
        s2 = env.finish(p, env.advance(p))
        F = w.forces  # (4, 3) world
        fz = jnp.maximum(F[:, 2], 1e-6)
        qd = d.qvel[6:]
        tau_grf = -(w.contact_jacobian.T @ F.reshape(12))[6:]
        r = kinematics.foot_positions(d.qpos[7:])
        hips = kinematics.hip_points()
        rec = {
            "a_cmd": w.base_acc_cmd[:3], "a_plan": w.base_acc[:3],
            "a_real": (s2.stack.data.qvel[:3] - d.qvel[:3]) / env.dt,
            "vel": s2.stack.data.qvel[:3], "height": d.qpos[2],
            "force_sum": jnp.sum(F, 0), "fz_max": jnp.max(F[:, 2]),
            "friction_ratio": jnp.max(jnp.linalg.norm(F[:, :2], axis=1) / fz),
            "friction_active": jnp.sum((jnp.abs(F[:, 0]) >= 0.98 * mu * fz) | (jnp.abs(F[:, 1]) >= 0.98 * mu * fz)),
            "fmax_active": jnp.sum(F[:, 2] >= 0.98 * fmax),
            "tau_ff_at_limit": jnp.sum(jnp.abs(w.tau_ff_raw) >= 0.98 * tau_lim),
            "tau_ff_ratio": jnp.max(jnp.abs(w.tau_ff_raw) / tau_lim),
            # per joint type (abduction, hip, knee), the largest over the legs; and per leg pair the normal force
            "tau_ff_ratio_joint": jnp.max((jnp.abs(w.tau_ff_raw) / tau_lim).reshape(4, 3), axis=0),
            "speed_ratio_joint": jnp.max((jnp.abs(qd) / vmax).reshape(4, 3), axis=0),
            "fz_front_rear": jnp.array([F[0, 2] + F[1, 2], F[2, 2] + F[3, 2]]),
            # the feed-forward torque split into the part the planned ground forces need (-J_c^T F) and the rest
            # (the legs' own inertia, bias and the joints' passive damping and friction), per joint type
            "tau_grf_ratio_joint": jnp.max((jnp.abs(tau_grf) / tau_lim).reshape(4, 3), axis=0),
            "tau_rest_ratio_joint": jnp.max((jnp.abs(w.tau_ff_raw - tau_grf) / tau_lim).reshape(4, 3), axis=0),
            "tau_applied_ratio": jnp.max(jnp.abs(p.tau) / tau_lim),
            "tau_ff_vs_applied": jnp.max(jnp.abs(w.tau_ff - p.tau)),
            "speed_ratio": jnp.max(jnp.abs(qd) / vmax),
            "faded": jnp.sum((jnp.abs(qd) > fade0 * vmax) & (p.tau * qd > 0)),
            "leg_ext": jnp.max(jnp.linalg.norm(r - hips, axis=1) / reach),
            "qp_status": w.qp.status, "qp_prim_res": w.qp.prim_res, "qp_dual_res": w.qp.dual_res,
            "rpy": rot_to_rpy(quat_to_rot(d.qpos[3:7])),
            "ang_vel": d.qvel[3:6],  # trunk frame (roll, pitch, yaw rates)
            "knee_ratio_legs": jnp.abs(w.tau_ff_raw[2::3]) / tau_lim[2::3],  # FR, FL, RR, RL
            "contacts": jnp.sum(env.stack.foot_contact(p.state.stack)),
            "qpos": d.qpos, "qvel": d.qvel,  # for the angular momentum split (momentum_split), C model
            "yaw_acc_cmd": w.base_acc_cmd[5], "yaw_acc_plan": w.base_acc[5],
        }
        if p.state.controller.flight_rotation is not None:  # swing.flight_attitude: the legs' counter-rotation
            rec["flight_rotation"] = p.state.controller.flight_rotation
        if wbc_angular:  # the WBC's commanded and planned base angular acceleration (trunk frame)
            rec["ang_acc_cmd"], rec["ang_acc_plan"] = w.base_acc_cmd[3:6], w.base_acc[3:6]
        return s2, rec

    s0 = env.reset(jax.random.PRNGKey(0))
    fin, tr = jax.jit(lambda s: jax.lax.scan(body, s, None, length=env.episode_steps))(s0)
    tr = jax.device_get(tr)
    return {k: np.asarray(v) for k, v in tr.items()}, np.asarray(fin.info.landing_error), \
        np.asarray(fin.info.used_prep), (int(fin.info.term_reason), int(fin.info.term_step))


def momentum_split(mj_model, qpos, qvel) -> dict:
    """The whole robot's angular momentum about its centre of mass (world frame, MuJoCo's subtree_angmom of the
    trunk, the tree's root) and the trunk's own part of it (its spin I w plus its centre of mass's orbit about the
    robot's), from one state; the legs' part is the difference. Also the rate a rigid robot with that momentum
    would turn at (the whole robot's inertia about its centre of mass, at this pose)."""
    import mujoco

    d = mujoco.MjData(mj_model)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(mj_model, d)
    mujoco.mj_subtreeVel(mj_model, d)
    c, vc = d.subtree_com[1].copy(), d.subtree_linvel[1].copy()
    total = d.subtree_angmom[1].copy()
    R = d.xmat[1].reshape(3, 3)
    w = R @ qvel[3:6]  # free joint's angular velocity is in the trunk frame
    Ri = d.ximat[1].reshape(3, 3)
    I_w = Ri @ np.diag(mj_model.body_inertia[1]) @ Ri.T
    r_t = d.xipos[1] - c
    v_t = qvel[0:3] + np.cross(w, d.xipos[1] - d.xpos[1]) - vc
    trunk = I_w @ w + mj_model.body_mass[1] * np.cross(r_t, v_t)
    # composite inertia of the whole robot about its CoM (world frame)
    I_all = np.zeros((3, 3))
    for b in range(1, mj_model.nbody):
        Rb = d.ximat[b].reshape(3, 3)
        r = d.xipos[b] - c
        I_all += Rb @ np.diag(mj_model.body_inertia[b]) @ Rb.T + mj_model.body_mass[b] * (np.dot(r, r) * np.eye(3)
                                                                                          - np.outer(r, r))
    a = np.arctan2(R[1, 0], R[0, 0])  # heading: report in the heading frame (x forward, y left)
    yaw_frame = np.array([[np.cos(a), np.sin(a), 0.0], [-np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return {"total": yaw_frame @ total, "trunk": yaw_frame @ trunk, "legs": yaw_frame @ (total - trunk),
            "rigid_rate": yaw_frame @ np.linalg.solve(I_all, total), "trunk_rate": yaw_frame @ w}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--distance", type=float, default=1.0)
    p.add_argument("--lateral", type=float, default=0.0, help="sideways part of each jump (m, left positive)")
    p.add_argument("--yaw", type=float, default=0.0, help="yaw of each jump (rad, left positive)")
    p.add_argument("--momentum-every", type=int, default=0, metavar="N",
                   help="also print, every N steps from 0.1 s before the traced stance's lift-off to the next "
                        "touch-down, the whole robot's angular momentum about its centre of mass and the trunk's and "
                        "legs' parts of it (heading frame, N m s), and the rigid-body rate it would give (0: off)")
    p.add_argument("--attitude-every", type=int, default=0, metavar="N",
                   help="also print the trunk's roll/pitch/yaw, velocity, height, feet in contact and total ground "
                        "force every N steps of the whole episode (0: off)")
    p.add_argument("--wbc-angular", action="store_true",
                   help="also record and print the WBC's commanded and planned base angular acceleration (trunk "
                        "frame, rad/s^2) in the stance rows (off: the scan records what earlier runs did)")
    p.add_argument("--jumps", type=int, default=2)
    p.add_argument("--stance", type=int, default=1, help="which stance to print (0 = the first)")
    p.add_argument("--every", type=int, default=10)
    p.add_argument("--landing", action="store_true", help="also print the touch-down before that stance, every 5 steps")
    p.add_argument("--preset", default=DEFAULT_CONTROLLER_PRESET)
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    # The traced jumps are the ones asked for: a preset's training task space (versatile) would draw others.
    base = env_preset(a.preset, tasks=((a.distance, a.lateral, a.yaw),) * a.jumps, init_joint_noise=0.0,
                      init_yaw_range=0.0, task_space=TaskSpaceConfig())
    if a.set:
        base = replace(base, **T.parse_sets(a.set, base)).validate()
    env = JumpEnv(base)
    tr, err, prep, (term_reason, term_step) = trace(env, a.wbc_angular)
    for k in range(0, len(tr["rpy"]), a.attitude_every) if a.attitude_every > 0 else ():
        print(f"step {k} t {k * env.dt:.3f} rpy {np.round(tr['rpy'][k], 3)} w {np.round(tr['ang_vel'][k], 2)} "
              f"v {np.round(tr['vel'][k], 2)} h "
              f"{tr['height'][k]:.3f} feet {int(tr['contacts'][k])} F {np.round(tr['force_sum'][k], 0)}", flush=True)
    ns, nc = int(round(base.gait.stance / env.dt)), int(round((base.gait.stance + base.gait.swing) / env.dt))
    k0 = nc * a.stance
    rows = []
    steps = list(range(k0, k0 + ns, a.every))
    if a.landing and a.stance > 0:
        steps = list(range(k0 - 50, k0 + 150, 5)) + [k for k in steps if k >= k0 + 150]
    for k in steps:
        r = {"step": k, "t_left": round((k0 + ns - k) * env.dt, 3),
             **{key: np.round(np.asarray(v[k], np.float64), 3).tolist() for key, v in tr.items()}}
        rows.append(r)
        print(f"{r['t_left']:.3f} a_cmd {np.round(r['a_cmd'], 1)} plan {np.round(r['a_plan'], 1)} real "
              f"{np.round(r['a_real'], 1)} v {np.round(r['vel'], 2)} h {r['height']:.3f} F {np.round(r['force_sum'], 0)}"
              f" fr {r['friction_ratio']:.2f}/{r['friction_active']} fz {r['fz_max']:.0f} tauff {r['tau_ff_ratio']:.2f}"
              f" tau {r['tau_applied_ratio']:.2f} [a,h,k] {np.round(r['tau_ff_ratio_joint'], 2)} sp {r['speed_ratio']:.2f}"
              f" [a,h,k] {np.round(r['speed_ratio_joint'], 2)} grf/rest [h,k] {np.round(r['tau_grf_ratio_joint'][1:], 2)}/"
              f"{np.round(r['tau_rest_ratio_joint'][1:], 2)} fz f/r {np.round(r['fz_front_rear'], 0)} fade {r['faded']} ext {r['leg_ext']:.2f}"
              f" yaw acc cmd/plan {r['yaw_acc_cmd']:.1f}/{r['yaw_acc_plan']:.1f} rpy {np.round(r['rpy'], 2)} w {np.round(r['ang_vel'], 2)} knee {np.round(r['knee_ratio_legs'], 2)} qp {r['qp_status']} {r['qp_prim_res']:.1e} c{r['contacts']}"
              + (f" ang acc cmd/plan {np.round(r['ang_acc_cmd'], 0)}/{np.round(r['ang_acc_plan'], 0)}"
                 if a.wbc_angular else ""), flush=True)
    st = slice(k0, k0 + ns)
    momentum = []
    for k in range(k0 + ns - 50, min(k0 + nc + 10, len(tr["qpos"])), a.momentum_every) if a.momentum_every > 0 else ():
        m = momentum_split(env.stack.mj_model, np.asarray(tr["qpos"][k], np.float64), np.asarray(tr["qvel"][k], np.float64))
        momentum.append({"step": k, "t_from_liftoff": round((k - (k0 + ns - 1)) * env.dt, 3), "contacts": int(tr["contacts"][k]),
                         "rpy": np.round(tr["rpy"][k], 3).tolist(), **{key: np.round(v, 3).tolist() for key, v in m.items()}})
        r = momentum[-1]
        # (what the scan records changes how XLA compiles the episode, and so its rounding: the counter-rotation is
        # recorded only where the option is on, so the default trace stays the one earlier runs made)
        extra = {key: np.round(np.asarray(tr[key][k], np.float64), 3).tolist() for key in ("flight_rotation",)
                 if key in tr}
        r.update(extra)
        print(f"L t {r['t_from_liftoff']:+.3f} c{r['contacts']} rpy {r['rpy']} total {r['total']} trunk {r['trunk']} "
              f"legs {r['legs']} rigid rate {r['rigid_rate']} trunk rate {r['trunk_rate']} {extra}", flush=True)
    summary = {key: int(np.sum(tr[key][st] > 0)) for key in ("friction_active", "fmax_active", "tau_ff_at_limit",
                                                              "faded")}
    summary["qp_not_solved_steps"] = int(np.sum(tr["qp_status"][st] != 0))  # qp.SOLVED
    summary["liftoff_vel"] = np.round(tr["vel"][k0 + ns - 1], 3).tolist()
    summary["liftoff_ang_vel"] = np.round(tr["ang_vel"][k0 + ns - 1], 3).tolist()
    # the attitude where the env scores the jump (the next cycle's start: the scheduled touch-down)
    summary["scored_rpy"] = np.round(tr["rpy"][k0 + nc - 1], 3).tolist() if k0 + nc <= len(tr["rpy"]) else None
    # the traced jump's flight: the trunk's largest rates (trunk frame) from lift-off to the first touch-down, and its
    # attitude and rates there; and the whole robot's angular momentum split at the first flight step
    lo = k0 + ns
    down = [k for k in range(lo + 10, min(k0 + nc + ns, len(tr["contacts"]))) if tr["contacts"][k] > 0]
    td = down[0] if down else min(k0 + nc, len(tr["contacts"]) - 1)
    summary["flight_max_abs_rate"] = np.round(np.max(np.abs(tr["ang_vel"][lo:td]), axis=0), 3).tolist()
    summary["touchdown_step"] = int(td)
    summary["touchdown_rpy"] = np.round(tr["rpy"][td], 3).tolist()
    summary["touchdown_ang_vel"] = np.round(tr["ang_vel"][td], 3).tolist()
    # where the feet are at that touch-down: their mean offset from their hips (trunk frame x, y; Raibert places
    # them ahead of the hips in the direction of travel)
    from mjx_jump import kinematics
    off = np.asarray(kinematics.foot_positions(tr["qpos"][td][7:]) - kinematics.hip_points())
    summary["touchdown_feet_from_hips_xy"] = np.round(off[:, :2].mean(axis=0), 3).tolist()
    # and at the first flight step (the swing's start): the difference is the swing's sweep in the trunk frame
    off_lo = np.asarray(kinematics.foot_positions(tr["qpos"][lo][7:]) - kinematics.hip_points())
    summary["liftoff_feet_from_hips_xy"] = np.round(off_lo[:, :2].mean(axis=0), 3).tolist()
    summary["sweep_xy"] = np.round((off - off_lo)[:, :2].mean(axis=0), 3).tolist()
    # the touch-down offset in the heading frame (the trunk's roll and pitch undone): where the feet land in the world
    # relative to their hips, which is what brakes the landing
    from mjx_jump.robot import rpy_to_rot
    R_rp = np.asarray(rpy_to_rot(np.array([tr["rpy"][td][0], tr["rpy"][td][1], 0.0])))
    summary["touchdown_feet_from_hips_heading_xy"] = np.round((off @ R_rp.T)[:, :2].mean(axis=0), 3).tolist()
    m = momentum_split(env.stack.mj_model, np.asarray(tr["qpos"][lo], np.float64), np.asarray(tr["qvel"][lo], np.float64))
    summary["liftoff_momentum"] = {key: np.round(v, 3).tolist() for key, v in m.items()}
    summary["landing_error_m"] = np.round(err, 3).tolist()
    summary["used_prep"] = prep.tolist()
    # why and when the episode ended early (landing errors scored after that are of a fallen robot)
    summary["termination"] = {"reason": TERM_REASONS[term_reason], "step": term_step}
    print(summary, flush=True)
    out = {"command": T.command_line(SCRIPT, argv), "device": T.device_label(), "date": time.strftime("%Y-%m-%d"),
           "git_revision": _git_revision(), "wall_s_including_compile": round(time.perf_counter() - t0, 1),
           "summary": summary, "rows": rows, "momentum": momentum}
    if a.out:
        T.write_json(a.out, out)
    return out


if __name__ == "__main__":
    main()
