"""What ends a continuous trial in a push fall (hazard_map.fall_kind "push": in the stance, at rest on four feet late
in it), step by step: the geom that reaches the floor, the crouch, the legs against their joint and torque limits,
the feet's slip and friction use, the whole-body QP's status, and the commanded against the realised acceleration.

    python experiments/push_falls.py --trials 48 --seed 0 --out /tmp/pf_s0 [--set FIELD=VALUE ...]

The trials are continuous_falls.py's (the same seeds, drawn targets and per-fall classification), recorded with more
per-step quantities. For each push fall, over its stance (the cycle's start to the termination) and at the fall:
  geom       the lowest non-foot geom at the fall and its clearance (< 0: touching, the body-contact test), the
             termination reason (height / upright / body contact)
  trunk      height, roll and pitch; the crouch: the height drop from the stance's highest point after step 80
  legs       per leg: the foot's offset from its hip pitch joint in the trunk frame (x forward, y left, z up), the
             hip-foot distance against thigh + calf, the knee angle against its folded limit, the joints within
             0.05 rad of a limit
  torque     the applied torque over the limit per joint (|tau| / limit), the share of the stance's crouch steps
             with a knee at >= 98 % of its limit; the QP's unclipped feed-forward over the limit
  feet       the feet's planar speed while in contact (slip), the planned forces' |F_t| / F_n against the WBC's
             friction coefficient, the planned normal forces (their sum against m g)
  QP         its status counts (0 SOLVED, 1 MAX_ITER, 2 PRIMAL_INFEASIBLE, 3 NONFINITE_INPUT) and max primal residual
  accel      the WBC's commanded base linear acceleration (feed-forward + PD, world z), the QP's planned one and the
             realised one (finite difference of the base velocity), each at the fall and over the crouch

For each landing and flight fall (`landing_detail`): the jump that landed or is in flight, its lift-off and the
touch-down before the fall (height, planar speed and its direction against the heading, vertical speed, roll /
pitch, body rates and the world yaw rate, the feet down), the push end's body rates (its last 0.15 s: the yaw
spin-up's window), the feet in the order they touch and each one's offset along the touch-down velocity at its
first contact against the capture point, the QP's status, lowest planned normal force and commanded acceleration
over the push's last 0.3 s and over the stance from touch-down to the fall, and the roll / pitch extremes.

Writes OUT/push_falls.json and OUT/push_traces.npz (the fall trials' per-step arrays: over the push fall's stance,
or from the previous cycle's start to a landing or flight fall).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import jax.numpy as jnp
import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import continuous_falls as CF  # noqa: E402
from experiments import trajectories as T  # noqa: E402
from experiments.hazard_map import fall_kind  # noqa: E402
from mjx_jump import kinematics  # noqa: E402
from mjx_jump.env import JumpEnv  # noqa: E402
from mjx_jump.reports import git_revision  # noqa: E402
from mjx_jump.robot import (CALF_LENGTH, GRAVITY, JOINT_LOWER, JOINT_UPPER, THIGH_LENGTH, TORQUE_LIMIT, TOTAL_MASS)  # noqa: E402

SCRIPT = "push_falls.py"
LEGS = ("FR", "FL", "RR", "RL")


def record(env: JumpEnv, keys, tasks) -> dict[str, np.ndarray]:
    """continuous_falls.record's arrays plus the legs, torques, planned forces, QP status and accelerations."""

    def legs(t, clearance):
        p, d0, d = t.pending, t.pending.state.stack.data, t.next.stack.data
        w = p.act.wbc
        return {"clearance": clearance, "q": d0.qpos[7:], "qd": d0.qvel[6:], "tau": p.act.tau,
                "tau_ff_raw": w.tau_ff_raw, "forces": w.forces, "a_plan": w.base_acc[:3],
                "a_real": (d.qvel[0:3] - d0.qvel[0:3]) / env.dt, "qp_status": w.qp.status, "qp_prim": w.qp.prim_res,
                "cmd_ok": w.command_ok, "w_body": d.qvel[3:6]}

    return CF.record(env, keys, tasks, extra=legs)


def _r(x, n=3):
    return round(float(x), n)


def push_detail(tr: dict, i: int, lo: int, step: int, dt: float, mu: float, geom_names: list[str]) -> dict:
    """The module docstring's quantities for trial i's push fall at `step`, its stance starting at `lo`."""
    seg = slice(lo, step + 1)
    tau = tr["tau"][i, seg]
    lim = np.asarray(TORQUE_LIMIT)
    z = tr["pos"][i, seg, 2]
    k_hi = lo + 80 + int(np.argmax(z[80:])) if z.size > 80 else lo
    crouch = slice(k_hi, step + 1)
    hips = np.asarray(kinematics.hip_points())
    feet_trunk = np.asarray(kinematics.foot_positions(jnp.asarray(tr["q"][i, step])))
    rel = feet_trunk - hips
    reach = np.linalg.norm(rel, axis=1) / (THIGH_LENGTH + CALF_LENGTH)
    qf = tr["q"][i, step]
    near = [f"{LEGS[j // 3]}.{('abd', 'hip', 'knee')[j % 3]}{'-' if qf[j] - JOINT_LOWER[j] < 0.05 else '+'}"
            for j in range(12) if min(qf[j] - JOINT_LOWER[j], JOINT_UPPER[j] - qf[j]) < 0.05]
    sat = np.abs(tau) / lim  # (T, 12)
    knees = [2, 5, 8, 11]
    F = tr["forces"][i, seg]  # (T, 4, 3) planned
    fn = F[..., 2]
    ft = np.linalg.norm(F[..., 0:2], axis=-1)
    cont = tr["contact"][i, seg].astype(bool)
    ratio = np.where(cont & (fn > 1.0), ft / np.maximum(fn, 1e-6), 0.0)
    xy = tr["feet"][i, max(lo - 1, 0):step + 1, :, 0:2]
    fv = (np.diff(xy, axis=0, prepend=xy[:1]) if lo == 0 else np.diff(xy, axis=0)) / dt  # (T, 4, 2)
    slip = np.where(cont, np.linalg.norm(fv, axis=-1), 0.0)
    st = tr["qp_status"][i, seg]
    cl = tr["clearance"][i, step]
    order = np.argsort(cl)[:3]
    a_cmd, a_plan, a_real = tr["a_cmd"][i, seg], tr["a_plan"][i, seg], tr["a_real"][i, seg]
    c0 = k_hi - lo
    return {
        "lowest_geoms": [[geom_names[int(g)], _r(cl[g], 4)] for g in order],
        "height_at_fall": _r(tr["pos"][i, step, 2]), "roll_pitch_at_fall": [_r(v) for v in tr["rpy"][i, step, 0:2]],
        "crouch_start_step_in_stance": int(c0), "height_at_crouch_start": _r(tr["pos"][i, k_hi, 2]),
        "height_min_in_stance": _r(z.min()), "vz_at_fall": _r(tr["vel"][i, step, 2]),
        "vz_min_in_crouch": _r(tr["vel"][i, crouch, 2].min()),
        "planar_speed_at_fall": _r(np.linalg.norm(tr["vel"][i, step, 0:2])),
        "feet_from_hips_trunk": {LEGS[j]: [_r(v) for v in rel[j]] for j in range(4)},
        "reach_share": {LEGS[j]: _r(reach[j]) for j in range(4)},
        "knee_angle": {LEGS[j]: _r(qf[3 * j + 2]) for j in range(4)}, "knee_lower_limit": _r(JOINT_LOWER[2]),
        "hip_angle": {LEGS[j]: _r(qf[3 * j + 1]) for j in range(4)},
        "abd_angle": {LEGS[j]: _r(qf[3 * j]) for j in range(4)},
        "joints_near_limit": near,
        "tau_over_limit_at_fall": {LEGS[j]: [_r(v, 2) for v in sat[-1, 3 * j:3 * j + 3]] for j in range(4)},
        "knee_saturated_share_crouch": _r(np.mean(sat[c0:, knees] >= 0.98), 2),
        "any_joint_saturated_share_crouch": _r(np.mean(np.any(sat[c0:] >= 0.98, axis=1)), 2),
        "tau_ff_raw_over_limit_max_crouch": _r((np.abs(tr["tau_ff_raw"][i, seg][c0:]) / lim).max(), 2),
        "slip_max_crouch": _r(slip[c0:].max()), "slip_at_fall": [_r(v) for v in slip[-1]],
        "friction_use_max_crouch": _r(ratio[c0:].max()), "friction_coef": mu,
        "normal_sum_over_mg_at_fall": _r(fn[-1].sum() / (TOTAL_MASS * GRAVITY)),
        "normal_sum_over_mg_min_crouch": _r(fn[c0:].sum(axis=1).min() / (TOTAL_MASS * GRAVITY)),
        "qp_status_counts_stance": {str(s): int(np.sum(st == s)) for s in np.unique(st)},
        "qp_prim_res_max_crouch": _r(tr["qp_prim"][i, seg][c0:].max(), 4),
        "a_cmd_z_at_fall": _r(a_cmd[-1, 2], 2), "a_plan_z_at_fall": _r(a_plan[-1, 2], 2),
        "a_real_z_at_fall": _r(a_real[-1, 2], 2),
        "a_cmd_z_min_crouch": _r(a_cmd[c0:, 2].min(), 2), "a_plan_z_min_crouch": _r(a_plan[c0:, 2].min(), 2),
        "a_real_z_min_crouch": _r(a_real[c0:, 2].min(), 2),
        "a_cmd_xy_max_crouch": _r(np.linalg.norm(a_cmd[c0:, 0:2], axis=1).max(), 2),
        "a_plan_xy_max_crouch": _r(np.linalg.norm(a_plan[c0:, 0:2], axis=1).max(), 2),
        "a_cmd_z_below_minus_g_steps": int(np.sum(a_cmd[c0:, 2] < -GRAVITY)),
    }


def mechanism(row: dict) -> str | None:
    """A fall's mechanism from its `landing_detail` (None without a fall; "push" for push falls):
    "rolled touch-down" = the touch-down before it rolled more than 0.3 rad toward the side it travels to, one foot
    (a rear one) alone on the ground for its first 10 steps; a flight fall is "unrecovered landing" where it left the
    ground from a stance that had not come back from its landing (|roll| >= 0.1 rad or vertical speed <= 0.3 m/s at
    the lift-off), else "clean lift-off, rolled touch-down" or "clean lift-off, other"."""
    kind = row.get("kind")
    if kind is None or kind == "push":
        return kind
    d = row["detail"]
    td, lo = d.get("touchdown"), d.get("liftoff")
    rolled = (td is not None and abs(td["roll"]) > 0.3 and (td["roll"] < 0) == (td["v_dir_vs_heading_deg"] > 0)
              and sum(k <= 10 for _, k in td["touch_order"]) == 1 and td["touch_order"][0][0][0] == "R")
    if kind == "landing":
        return "landing: rolled touch-down" if rolled else "landing: other"
    if lo is None or abs(lo["roll"]) >= 0.1 or lo["vz"] <= 0.3:
        return "flight: unrecovered landing"
    return "flight: clean lift-off, rolled touch-down" if rolled else "flight: clean lift-off, other"


def summarize(reports: list[dict]) -> dict:
    """Mechanism counts over push_falls.json reports, and every landing's fall risk by its touch-down roll and
    capture margin (a landing is fatal where it is the last touch-down before a landing or flight fall)."""
    rows = [t for r in reports for t in r["trials"]]
    counts: dict[str, int] = {}
    for t in rows:
        m = mechanism(t)
        if m is not None:
            counts[m] = counts.get(m, 0) + 1
    lands = []
    for t in rows:
        fatal = None
        if t["kind"] in ("landing", "flight") and t["landings"] and t["landings"][-1]["step"] <= t["fall"]["step"]:
            fatal = t["landings"][-1]["step"]
        lands += [(abs(x["roll"]), x["margin"], x["step"] == fatal) for x in t["landings"]]
    x = np.asarray(lands, float).reshape(-1, 3)

    def bins(col, edges):
        out = []
        for a, b in zip(edges[:-1], edges[1:]):
            m = (x[:, col] >= a) & (x[:, col] < b)
            out.append({"bin": [a, b], "landings": int(m.sum()), "fatal": int(x[m, 2].sum())})
        return out
    return {"falls": sum(t["fall"] is not None for t in rows), "mechanisms": counts, "landings": int(len(x)),
            "by_touchdown_roll": bins(0, [0.0, 0.2, 0.3, 0.4, 0.5, 0.6, 9.0]),
            "by_capture_margin": bins(1, [-9.0, -0.15, -0.1, -0.05, 0.0, 9.0])}


TRACE_KEYS = ("pos", "vel", "rpy", "feet", "contact", "a_cmd", "a_plan", "a_real", "q", "qd", "tau", "tau_ff_raw",
              "forces", "qp_status", "qp_prim", "clearance", "lowest_geom", "clock", "w_body")


def _state_at(tr: dict, i: int, k: int) -> dict:
    """The base's state at step k: height, planar speed and its direction against the heading (deg, 0 forward,
    90 left), vertical speed, roll / pitch, the body rates (trunk frame) and the world yaw rate, the feet down."""
    yaw = float(tr["rpy"][i, k, 2])
    v = CF._heading(tr["vel"][i, k, 0:2], yaw)
    w = tr["w_body"][i, k]
    rp = tr["rpy"][i, k]
    # world yaw rate from the body rates: the third row of R w (R from roll / pitch / yaw)
    cr, sr, cp, sp = math.cos(rp[0]), math.sin(rp[0]), math.cos(rp[1]), math.sin(rp[1])
    yaw_rate = -sp * w[0] + sr * cp * w[1] + cr * cp * w[2]
    return {"step": int(k), "height": _r(tr["pos"][i, k, 2]), "speed": _r(np.hypot(*v)),
            "v_dir_vs_heading_deg": _r(math.degrees(math.atan2(v[1], v[0])), 1), "vz": _r(tr["vel"][i, k, 2]),
            "roll": _r(rp[0]), "pitch": _r(rp[1]), "w_body": [_r(x) for x in w], "yaw_rate_world": _r(yaw_rate),
            "feet_down": [LEGS[j] for j in range(4) if tr["contact"][i, k, j] > 0.5]}


def _liftoff_step(tr: dict, i: int, lo: int, hi: int) -> int | None:
    """The first step in [lo, hi) with no foot down (the lift-off), None if the feet never leave."""
    off = np.flatnonzero(~tr["contact"][i, lo:hi].astype(bool).any(axis=1))
    return None if off.size == 0 else lo + int(off[0])


def _qp_window(tr: dict, i: int, lo: int, hi: int) -> dict:
    st = tr["qp_status"][i, lo:hi + 1]
    cont = tr["contact"][i, lo:hi + 1].astype(bool)
    fn = np.where(cont, tr["forces"][i, lo:hi + 1, :, 2], np.inf)
    a_cmd = tr["a_cmd"][i, lo:hi + 1]
    return {"qp_status_counts": {str(s): int(np.sum(st == s)) for s in np.unique(st)},
            "qp_max_iter_share": _r(np.mean(st == 1), 2),
            "planned_fn_min_in_contact": _r(np.min(fn)) if np.isfinite(np.min(fn)) else None,
            "a_cmd_z_min": _r(a_cmd[:, 2].min(), 2), "a_cmd_z_below_minus_g_steps": int(np.sum(a_cmd[:, 2] < -GRAVITY)),
            "a_cmd_xy_max": _r(np.linalg.norm(a_cmd[:, 0:2], axis=1).max(), 2)}


def _touch_order(tr: dict, i: int, k: int, span: int = 40) -> list[list]:
    """The feet in the order they first touch from step k on (each with its delay in steps)."""
    c = tr["contact"][i, k:k + span].astype(bool)
    first = [(int(np.flatnonzero(c[:, j])[0]), LEGS[j]) for j in range(4) if c[:, j].any()]
    return [[leg, d] for d, leg in sorted(first)]


def landing_detail(tr: dict, i: int, f: dict, lands: list[dict], n_stance: int, n_cycle: int, dt: float,
                   geom_names: list[str]) -> dict:
    """For a landing or flight fall: the flight that ended (or is under way) from its lift-off to the fall, the
    touch-down that preceded the fall (landing falls, and flight falls after an early touch-down), and what ended
    the trial. Landing falls: the jump that landed is cycle - 1 (or the cycle's own, after an early touch-down);
    flight falls: the cycle's jump, in flight."""
    at = CF._clock_steps(tr, i)
    step = f["step"]
    cycle = f["cycle"]
    jump = f["jump_landed"]["index"] if f["jump_landed"] is not None else cycle
    lo = at(jump * n_cycle + n_stance - 40)
    k_lo = _liftoff_step(tr, i, lo, step + 1)
    td = [d for d in lands if d["jump"] == jump and d["step"] <= step]
    out = {"jump": jump, "reason": f["reason"], "lowest_geoms": [[geom_names[int(g)], _r(tr["clearance"][i, step, g], 4)]
                                                             for g in np.argsort(tr["clearance"][i, step])[:2]],
           "at_fall": _state_at(tr, i, step)}
    if k_lo is not None:
        out["liftoff"] = _state_at(tr, i, k_lo)
        out["steps_liftoff_to_fall"] = int(step - k_lo)
        seg = slice(k_lo, step + 1)
        rp = tr["rpy"][i, seg, 0:2]
        out["flight_roll_pitch_absmax"] = [_r(np.abs(rp[:, 0]).max()), _r(np.abs(rp[:, 1]).max())]
        # the stance before lift-off: its last 0.15 s (the yaw spin-up's window) -- roll / pitch rates built there
        w = tr["w_body"][i, max(k_lo - 75, 0):k_lo + 1]
        out["push_end_w_body_absmax"] = [_r(x) for x in np.abs(w).max(axis=0)]
        out["push_qp"] = _qp_window(tr, i, max(k_lo - 150, 0), k_lo)
    if td:
        k = td[-1]["step"]
        land = td[-1]
        out["touchdown"] = {**_state_at(tr, i, k), "touch_order": _touch_order(tr, i, k), "margin": land["margin"],
                            "capture": land["capture"], "edge_along_v": land["edge_along_v"],
                            "feet_mean_along_v": land["feet_mean_along_v"],
                            "scheduled_touchdown_step": land["scheduled_touchdown_step"],
                            "early_steps": int(land["scheduled_touchdown_step"] - k)}
        out["steps_touchdown_to_fall"] = int(step - k)
        out["stance_qp"] = _qp_window(tr, i, k, step)
        seg = slice(k, step + 1)
        out["stance_roll_pitch_absmax"] = [_r(np.abs(tr["rpy"][i, seg, 0]).max()), _r(np.abs(tr["rpy"][i, seg, 1]).max())]
        # feet placement against the capture point along the touch-down velocity, each foot at its first contact
        yaw = float(tr["rpy"][i, k, 2])
        v = np.asarray(land["v_heading"])
        u = v / max(np.linalg.norm(v), 1e-6)
        along = {}
        for leg, d in _touch_order(tr, i, k):
            j = LEGS.index(leg)
            rel = CF._heading(tr["feet"][i, k + d, j, 0:2] - tr["pos"][i, k + d, 0:2], yaw)
            along[leg] = _r(float(rel @ u))
        out["touchdown"]["feet_along_v_at_contact"] = along
    return out


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog=f"python experiments/{SCRIPT}", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    CF.trial_arguments(p, trials=48)
    p.add_argument("--out", default=os.path.join("runs", "push_falls"))
    p.add_argument("--summarize", nargs="+", default=None, metavar="DIR",
                   help="only summarize earlier runs' OUT/push_falls.json (mechanisms, landing risk); no simulation")
    args = p.parse_args(argv)
    if args.summarize:
        reports = []
        for d in args.summarize:
            with open(os.path.join(d, "push_falls.json")) as f:
                reports.append(json.load(f))
        rep = summarize(reports)
        print(json.dumps(rep, indent=1))
        return rep
    t0 = time.perf_counter()
    cfg, env, keys, tasks = CF.trials_of(args)
    tr = record(env, keys, tasks)
    n_stance = int(round(cfg.gait.stance / env.dt))
    n_cycle = n_stance + int(round(cfg.gait.swing / env.dt))
    m = env.stack.mj_model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in env.stack.ground.geom_ids]
    trials, traces = [], {}
    for i in range(args.trials):
        lands = CF.landings(tr, i, n_stance, n_cycle, env.n_jumps)
        f = CF.fall(tr, i, tasks, lands, n_stance, n_cycle, env.dt, names)
        row = {"trial": i, "fall": f, "kind": None if f is None else fall_kind(f)}
        row["landings"] = lands
        row["tasks"] = [CF.task_label(t) for t in tasks[i]]
        if row["kind"] == "push":
            lo = CF._clock_steps(tr, i)(f["cycle"] * n_cycle)
            row["push"] = push_detail(tr, i, lo, f["step"], env.dt, cfg.stack.wbc.friction_coef, names)
            traces.update({f"t{i}_{k}": tr[k][i, lo:f["step"] + 1] for k in TRACE_KEYS})
        elif row["kind"] in ("landing", "flight"):
            row["detail"] = landing_detail(tr, i, f, lands, n_stance, n_cycle, env.dt, names)
            lo = CF._clock_steps(tr, i)(max(f["cycle"] - 1, 0) * n_cycle)
            traces.update({f"t{i}_{k}": tr[k][i, lo:f["step"] + 1] for k in TRACE_KEYS})
        trials.append(row)
    # the QP's MAX_ITER share over every trial's live steps: the push crouch's window (scheduled stance), the other
    # steps with a foot down (the landing, early touch-downs included), and the steps with no foot down
    k = tr["clock"] % n_cycle
    live = np.cumsum(tr["done"] > 0.5, axis=1) == 0
    crouch_steps = int(round(cfg.accel.crouch_time / env.dt))
    down = tr["contact"].astype(bool).any(axis=-1)
    crouch = (k < n_stance) & (k >= n_stance - crouch_steps)
    phases = {"crouch": crouch, "other_feet_down": down & ~crouch, "airborne": ~down & ~crouch}
    qp_share = {name: _r(np.mean(tr["qp_status"][live & m] == 1), 3) for name, m in phases.items()}
    a_z = tr["a_cmd"][..., 2]
    below_g = {name: _r(np.mean(a_z[live & m] < -GRAVITY), 4) for name, m in phases.items()}
    report = {"command": T.command_line(SCRIPT, argv), "preset": args.preset, "sets": args.set,
              "qp_max_iter_share": qp_share, "a_cmd_z_below_minus_g_share": below_g,
              "git_revision": git_revision(), "geom_names": names, "trials": trials,
              "falls": sum(t["fall"] is not None for t in trials),
              "attempted": sum(env.n_jumps if t["fall"] is None else min(t["fall"]["jumps_succeeded"] + 1, env.n_jumps)
                               for t in trials),
              "kinds": {k: sum(t["kind"] == k for t in trials) for k in ("push", "landing", "flight")},
              "wall_s": round(time.perf_counter() - t0, 1)}
    os.makedirs(args.out, exist_ok=True)
    T.write_json(os.path.join(args.out, "push_falls.json"), report)
    np.savez_compressed(os.path.join(args.out, "push_traces.npz"), **traces)
    print(f"falls {report['falls']} of {report['attempted']} attempted, kinds {report['kinds']}, wall {report['wall_s']} s")
    print(f"QP MAX_ITER share {qp_share}; commanded a_z below -g {below_g}")
    for t in trials:
        if t["kind"] in ("landing", "flight"):
            f, d = t["fall"], t["detail"]
            print(f"trial {t['trial']}: {t['kind']} {f['reason']} step {f['step']} jump {d['jump']} "
                  f"{f['jump_landed']} | lo {d.get('liftoff')} | td {d.get('touchdown')} | fall {d['at_fall']} "
                  f"geoms {d['lowest_geoms']} sqp {d.get('stance_qp')}")
        if t["kind"] == "push":
            f, d = t["fall"], t["push"]
            print(f"trial {t['trial']}: {f['reason']} step {f['step']} stance +{f['step_in_phase']} prepared "
                  f"{f['jump_prepared']} | {d['lowest_geoms'][0]} h {d['height_at_fall']} rp "
                  f"{d['roll_pitch_at_fall']} knees {d['knee_angle']} near {d['joints_near_limit']} kneesat "
                  f"{d['knee_saturated_share_crouch']} qp {d['qp_status_counts_stance']} a_cmd_z_min "
                  f"{d['a_cmd_z_min_crouch']} a_real_z_min {d['a_real_z_min_crouch']}")
    return report


if __name__ == "__main__":
    main()
