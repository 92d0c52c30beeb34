"""Why the continuous protocol's trials fall: per landing, the touch-down's velocity, where the feet land against the
capture point, and for every fall the phase it happens in and the targets of the jumps around it.

    python experiments/continuous_falls.py --trials 6                          # the versatile controller alone
    python experiments/continuous_falls.py --trials 24 --set accel.crouch_yaw=4.0 --out /tmp/cf

The trials are versatility.py's continuous ones (the same seeds and drawn targets: evaluate.trial_keys(--seed),
env.draw_tasks on the task space of --max-distance / --max-yaw-deg), recorded step by step by a program of their
own, so a marginal trial may end differently from versatility.py's run of the same trial (another compiled batch).

Per landing (the first step with a foot on the ground after a flight), in the heading frame at touch-down:
  v          the base's planar velocity (forward, left) and speed
  feet       the four feet's mean offset from the base's ground point, and the most advanced foot's offset along
             the velocity (the support polygon's edge in the direction of travel, once the feet are down)
  capture    |v| / omega, omega = sqrt(g / h), h the base height at touch-down: how far ahead of the base a point
             mass must put its support to stop (the linear inverted pendulum's capture point)
  margin     edge - capture (< 0: the capture point is outside the feet, so no stance force stops the body without
             tipping it over the edge)
Per fall: the step, the lowest non-foot body (what touched the floor in a body contact), the scheduled phase
(stance / flight of its cycle), the time since the last touch-down, the number of feet down, the jump just landed
(for a fall in a flight: that flight's jump) and the jump being prepared (their targets: direction, distance, yaw),
and the stance's commanded horizontal acceleration along the landing velocity (negative: a brake), the largest error
of the filter's velocity estimate (what the controller acts on) against the true velocity since that touch-down, and
with --trace-every K > 0 a per-step trace every K steps from 10 steps before that touch-down to the fall: feet down,
height, true and estimated velocity, roll and pitch, the commanded base acceleration, the lowest body's clearance.

Writes OUT/continuous_falls.json (default runs/continuous_falls).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402
from mjx_jump import evaluate as E  # noqa: E402
from mjx_jump import kinematics  # noqa: E402
from mjx_jump import tasks as TS  # noqa: E402
from mjx_jump.config import DEFAULT_CONTROLLER_PRESET, ENV_PRESETS, TaskSpaceConfig, replace  # noqa: E402
from mjx_jump.env import TERM_REASONS, JumpEnv  # noqa: E402
from mjx_jump.reports import git_revision  # noqa: E402
from mjx_jump.robot import GRAVITY, quat_to_rot, rot_to_rpy  # noqa: E402
from mjx_jump.rollout import episode, zero_actor  # noqa: E402
from mjx_jump.stack import full_precision  # noqa: E402

SCRIPT = "continuous_falls.py"


def record(env: JumpEnv, keys, tasks, extra=None) -> dict[str, np.ndarray]:
    """Per-step arrays (B, T, ...) of the controller alone: base pose and velocity, feet (world), foot contact,
    the WBC's commanded base acceleration, the gait clock each step ran on; extra(t, clearance) -> dict adds a
    caller's per-step arrays of the same transition t."""

    @full_precision
    def collect(t):
        p, s2 = t.pending, t.next
        d = s2.stack.data
        R = quat_to_rot(d.qpos[3:7])
        feet = d.qpos[0:3] + kinematics.foot_positions(d.qpos[7:]) @ R.T
        clearance = env.stack.ground.clearance(d.geom_xpos, d.geom_xmat)
        out = {"lowest_geom": jnp.argmin(clearance), "lowest_clearance": jnp.min(clearance), "pos": d.qpos[0:3],
               "vel": d.qvel[0:3], "est_vel": p.state.stack.est.velocity, "rpy": rot_to_rpy(R), "feet": feet,
               "contact": env.stack.foot_contact(p.state.stack), "a_cmd": p.act.wbc.base_acc_cmd[:3],
               "done": s2.done, "clock": p.state.info.clock}
        return out if extra is None else {**out, **extra(t, clearance)}

    def one(key, tk):
        s, _, tr = episode(env, zero_actor(env), key, tk, collect=collect)
        return tr, {"term_reason": s.info.term_reason, "term_step": s.info.term_step,
                    "jump_completed": s.info.jump_completed, "landing_error": s.info.landing_error,
                    "yaw_change": s.info.yaw_change}

    tr, fin = jax.device_get(jax.jit(jax.vmap(one))(jnp.asarray(keys), jnp.asarray(tasks)))
    return {k: np.asarray(v) for k, v in {**tr, **fin}.items()}


def _heading(v, yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])


def task_label(task) -> dict:
    dx, dy, dyaw = (float(v) for v in task)
    return {"direction_deg": round(math.degrees(math.atan2(dy, dx)) % 360.0, 1) if math.hypot(dx, dy) > 1e-6
            else None, "distance_m": round(math.hypot(dx, dy), 3), "yaw_deg": round(math.degrees(dyaw), 1)}


def landings(tr: dict, i: int, n_stance: int, n_cycle: int, n_jumps: int) -> list[dict]:
    """Per flight of episode i that ends in a touch-down before any termination: the touch-down's state (module
    docstring)."""
    contact = tr["contact"][i].astype(bool)
    alive = tr["done"][i] < 0.5
    at = _clock_steps(tr, i)
    out = []
    for j in range(n_jumps):
        lo = at(j * n_cycle + n_stance)  # the scheduled lift-off of jump j
        hi = min(at((j + 1) * n_cycle + n_stance), contact.shape[0])
        seg = contact[lo:hi].any(axis=1)
        off = np.flatnonzero(~seg)
        if off.size == 0:
            continue
        td_rel = np.flatnonzero(seg[off[0]:])
        if td_rel.size == 0:
            continue
        k = lo + off[0] + td_rel[0]
        if not alive[k]:
            break
        pos, vel, yaw = tr["pos"][i, k], tr["vel"][i, k], float(tr["rpy"][i, k, 2])
        v = _heading(vel[:2], yaw)
        speed = float(np.hypot(*v))
        rel = np.array([_heading(f[:2] - pos[:2], yaw) for f in tr["feet"][i, k]])
        u = v / speed if speed > 1e-6 else np.zeros(2)
        h = float(pos[2])
        capture = speed / math.sqrt(GRAVITY / max(h, 1e-3))
        edge = float(np.max(rel @ u))
        out.append({"jump": j, "step": int(k), "scheduled_touchdown_step": at((j + 1) * n_cycle),
                    "v_heading": [round(float(x), 3) for x in v], "speed": round(speed, 3), "height": round(h, 3),
                    "feet_mean_heading": [round(float(x), 3) for x in rel.mean(0)],
                    "feet_mean_along_v": round(float(rel.mean(0) @ u), 3), "edge_along_v": round(edge, 3),
                    "capture": round(capture, 3), "margin": round(edge - capture, 3),
                    "roll": round(float(tr["rpy"][i, k, 0]), 3), "pitch": round(float(tr["rpy"][i, k, 1]), 3)})
    return out


def _clock_steps(tr: dict, i: int):
    """The first step of episode i whose gait clock has reached a clock value (the clock never runs back; without
    gait.touchdown_reset it is the step count)."""
    clock = tr["clock"][i] if "clock" in tr else np.arange(tr["contact"].shape[1])
    return lambda c: int(np.searchsorted(clock, c, side="left"))


def fall_trace(tr: dict, i: int, lo: int, hi: int, every: int, dt: float, geom_names: list[str]) -> list[dict]:
    """Rows every `every` steps of episode i from step lo to hi (hi always included), times relative to lo + 10."""
    def r(a):
        return [round(float(x), 3) for x in a]

    rows = []
    for k in sorted(set(range(max(lo, 0), hi + 1, every)) | {hi}):
        rows.append({"step": k, "t_s": round((k - lo - 10) * dt, 3), "feet_down": "".join(
            str(int(c)) for c in tr["contact"][i, k]), "height": round(float(tr["pos"][i, k, 2]), 3),
            "vel": r(tr["vel"][i, k]), "est_vel": r(tr["est_vel"][i, k]) if "est_vel" in tr else None,
            "roll_pitch": r(tr["rpy"][i, k, :2]), "a_cmd": r(tr["a_cmd"][i, k]),
            "lowest_body": geom_names[int(tr["lowest_geom"][i, k])],
            "lowest_clearance": round(float(tr["lowest_clearance"][i, k]), 4)})
    return rows


def fall(tr: dict, i: int, tasks: np.ndarray, lands: list[dict], n_stance: int, n_cycle: int, dt: float,
         geom_names: list[str], trace_every: int = 0) -> dict | None:
    step = int(tr["term_step"][i])
    if step < 0:
        return None
    cycle, k = divmod(int(tr["clock"][i, step]) if "clock" in tr else step, n_cycle)
    contact = tr["contact"][i].astype(bool)
    before = [d for d in lands if d["step"] <= step]
    last = before[-1] if before else None
    n_jumps = tasks.shape[1]
    feet_down = int(contact[step].sum())
    # feet down over the 50 steps before the fall, and whether the robot left the ground during the scheduled stance
    window = contact[max(step - 50, 0):step + 1].sum(axis=1)
    stance_lo = _clock_steps(tr, i)(cycle * n_cycle)
    early_liftoff = bool(k < n_stance and np.any(~contact[stance_lo + 10:step + 1].any(axis=1)))
    out = {"step": step, "reason": TERM_REASONS[int(tr["term_reason"][i])], "cycle": cycle,
           "lowest_body": geom_names[int(tr["lowest_geom"][i, step])], "height_at_fall": round(float(tr["pos"][i, step, 2]), 3),
           "scheduled_phase": "stance" if k < n_stance else "flight", "step_in_phase": int(k if k < n_stance else k - n_stance),
           "feet_down": feet_down, "feet_down_last_50_mean": round(float(window.mean()), 2),
           "left_ground_in_stance": early_liftoff,
           "jumps_succeeded": int(np.cumprod(tr["jump_completed"][i] > 0.5).sum())}
    if last is not None:
        u = np.asarray(last["v_heading"]) / max(last["speed"], 1e-6)
        seg = slice(last["step"], step + 1)
        yaw = tr["rpy"][i, last["step"], 2]
        a_along = np.array([_heading(a[:2], yaw) @ u for a in tr["a_cmd"][i, seg]])
        v_along = np.array([_heading(v[:2], yaw) @ u for v in tr["vel"][i, seg]])
        out.update({"since_touchdown_s": round((step - last["step"]) * dt, 3), "last_landing": last,
                    "a_cmd_along_v_mean": round(float(a_along.mean()), 2),
                    "a_cmd_along_v_min": round(float(a_along.min()), 2),
                    "v_along_at_fall": round(float(v_along[-1]), 3),
                    "roll_at_fall": round(float(tr["rpy"][i, step, 0]), 3),
                    "pitch_at_fall": round(float(tr["rpy"][i, step, 1]), 3)})
        if "est_vel" in tr:  # the filter's error since the touch-down, per axis
            err = np.abs(tr["est_vel"][i, seg] - tr["vel"][i, seg]).max(axis=0)
            out["est_vel_error_max_since_touchdown"] = [round(float(x), 3) for x in err]
        if trace_every > 0:
            out["trace"] = fall_trace(tr, i, last["step"] - 10, step, trace_every, dt, geom_names)
    landed = cycle - 1 if k < n_stance else cycle  # the jump whose landing the fall follows (flight: the jump itself)
    if k < n_stance and last is not None and last["jump"] == cycle:  # an early touch-down then a fall in its flight
        landed = cycle
    out["jump_landed"] = None if landed < 0 else {"index": landed, **task_label(tasks[i, landed])}
    nxt = cycle if k < n_stance else cycle + 1
    out["jump_prepared"] = None if nxt >= n_jumps else {"index": nxt, **task_label(tasks[i, nxt])}
    return out


def trial_arguments(p: argparse.ArgumentParser, trials: int) -> None:
    """The continuous protocol's trials (versatility.py's): preset, --set, trials, seed, jumps and the task space."""
    p.add_argument("--preset", default=DEFAULT_CONTROLLER_PRESET)
    p.add_argument("--trials", type=int, default=trials)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--continuous-jumps", type=int, default=TS.CONTINUOUS_JUMPS)
    p.add_argument("--max-distance", type=float, default=1.0)
    p.add_argument("--max-yaw-deg", type=float, default=90.0)
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE")


def trials_of(args):
    """(cfg, trial env, trial keys, drawn tasks) of trial_arguments' args: the same trials and targets as
    versatility.py's continuous protocol."""
    base = ENV_PRESETS[args.preset]
    cfg = replace(base, **T.parse_sets(args.set, base))
    cfg = replace(cfg, task_space=TaskSpaceConfig()).validate()
    space = TS.continuous_space(args.max_distance, math.radians(args.max_yaw_deg))
    draw = JumpEnv(TS.continuous_config(cfg, space, args.continuous_jumps))
    env = JumpEnv(E.trial_env_config(cfg, args.continuous_jumps))
    keys = np.asarray(E.trial_keys(args.seed, args.trials))
    tasks = np.asarray(jax.jit(jax.vmap(draw.draw_tasks))(jnp.asarray(keys)))
    return cfg, env, keys, tasks


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog=f"python experiments/{SCRIPT}", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    trial_arguments(p, trials=6)
    p.add_argument("--out", default=os.path.join("runs", "continuous_falls"))
    p.add_argument("--trace-every", type=int, default=0, metavar="K",
                   help="per fall, a step trace every K steps from its last touch-down (0: none)")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    cfg, env, keys, tasks = trials_of(args)
    tr = record(env, keys, tasks)
    n_stance = int(round(cfg.gait.stance / env.dt))
    n_cycle = n_stance + int(round(cfg.gait.swing / env.dt))
    m = env.stack.mj_model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in env.stack.ground.geom_ids]
    trials = []
    for i in range(args.trials):
        lands = landings(tr, i, n_stance, n_cycle, env.n_jumps)
        trials.append({"trial": i, "tasks": [task_label(t) for t in tasks[i]], "landings": lands,
                       "fall": fall(tr, i, tasks, lands, n_stance, n_cycle, env.dt, names, args.trace_every)})
    report = {"command": T.command_line(SCRIPT, argv), "preset": args.preset, "sets": args.set,
              "git_revision": git_revision(), "trials": trials,
              "wall_s": round(time.perf_counter() - t0, 1)}
    os.makedirs(args.out, exist_ok=True)
    T.write_json(os.path.join(args.out, "continuous_falls.json"), report)
    print(summary(report))
    return report


def summary(report: dict) -> str:
    lines = []
    for t in report["trials"]:
        f = t["fall"]
        if f is None:
            lines.append(f"trial {t['trial']}: no fall ({len(t['landings'])} landings)")
            continue
        ll = f.get("last_landing") or {}
        lines.append(
            f"trial {t['trial']}: {f['reason']} ({f['lowest_body']}, height {f['height_at_fall']}) at step {f['step']} (cycle {f['cycle']}, {f['scheduled_phase']} +"
            f"{f['step_in_phase']}), {f['jumps_succeeded']} jumps ok; landed {f['jump_landed']}; prepared "
            f"{f['jump_prepared']}; since touch-down {f.get('since_touchdown_s')} s, feet down {f['feet_down']} "
            f"(mean {f['feet_down_last_50_mean']} over 50 steps), left ground in stance {f['left_ground_in_stance']}; "
            f"touch-down v {ll.get('v_heading')} |v| {ll.get('speed')}, feet mean {ll.get('feet_mean_heading')}, "
            f"edge {ll.get('edge_along_v')}, capture {ll.get('capture')}, margin {ll.get('margin')}, roll/pitch "
            f"{ll.get('roll')}/{ll.get('pitch')}; a_cmd along v mean {f.get('a_cmd_along_v_mean')} min "
            f"{f.get('a_cmd_along_v_min')}; v along at fall {f.get('v_along_at_fall')}; roll/pitch at fall "
            f"{f.get('roll_at_fall')}/{f.get('pitch_at_fall')}; filter's velocity error since touch-down (max, "
            f"x y z) {f.get('est_vel_error_max_since_touchdown')}")
    ok = [d for t in report["trials"] for d in t["landings"]]
    if ok:
        m = np.array([d["margin"] for d in ok])
        lines.append(f"landings: {len(ok)}, margin mean {m.mean():+.3f} m, min {m.min():+.3f}, "
                     f"share < 0: {np.mean(m < 0):.2f}")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
