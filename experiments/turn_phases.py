"""Where a jump turns and how it lands: the yaw of each jump split by phase, the flight's yaw rate and the
touch-down attitude, controller alone (RESULTS.md, "jump-turns and the flight's pitch").

    python experiments/turn_phases.py [--preset versatile] [--task 0 0 1.571] [--jumps 3] [--trials 4]
        [--set FIELD=VALUE ...] [--out FILE.json]

--trials episodes of --jumps identical jumps (dx, dy, dyaw) from evaluate.trial_keys(--seed, --trials), the same
initial states as `python -m mjx_jump.evaluate` and experiments/capability.py. Per jump (of trials alive at its
scheduled lift-off): the trunk's yaw turned in the stance that launches it (cycle start to the scheduled lift-off),
from the scheduled lift-off to the first touch-down (the flight, all feet off the floor in between), and from the
first touch-down to the scheduled one (where the env scores the jump); the flight-mean yaw rate (world z, all feet
off the floor); the flight time; roll and pitch at the first touch-down and the number of feet down at that
step; and the largest |yaw rate| between the first and the scheduled touch-down. Failures are listed with the step
and phase they happen in.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402
from mjx_jump import evaluate as E  # noqa: E402
from mjx_jump.config import DEFAULT_CONTROLLER_PRESET, ENV_PRESETS, TaskSpaceConfig, replace  # noqa: E402
from mjx_jump.env import TERM_REASONS, JumpEnv  # noqa: E402

SCRIPT = "turn_phases.py"


def jump_phases(tr: dict, i: int) -> list[dict]:
    """Per jump of episode i of a trajectories.record output: the phase split described in the module docstring
    (None where the jump did not get that far)."""
    ns, nc = int(tr["n_stance"]), int(tr["n_cycle"])
    n_jumps = tr["tasks"].shape[1]
    yaw = np.unwrap(tr["rpy"][i, :, 2])
    down = tr["foot_contact"][i].astype(bool)
    done = tr["done"][i] > 0.5
    rows = []
    for j in range(n_jumps):
        s0, lo, end = nc * j, nc * j + ns - 1, nc * (j + 1) - 1  # cycle start, scheduled lift-off, scheduled touch-down
        row = {"jump": j, "alive_at_liftoff": bool(not done[lo])}
        if done[lo]:
            rows.append(row)
            continue
        row["yaw_stance_rad"] = float(yaw[lo] - yaw[s0])
        air = np.where(~down[lo:end].any(-1))[0]
        if air.size == 0:
            row["flight"] = False
            rows.append(row)
            continue
        a = lo + air[0]
        later = np.where(down[a:end + 1].any(-1))[0]
        td = a + later[0] if later.size else end
        row.update({
            "flight": True, "flight_time_s": float((td - a) * tr["dt"]),
            "yaw_flight_rad": float(yaw[td] - yaw[lo]),
            "flight_yaw_rate_rad_s": float(tr["ang_vel"][i, a:td, 2].mean()) if td > a else None,
            "yaw_after_touchdown_rad": float(yaw[end] - yaw[td]),
            "yaw_total_rad": float(yaw[end] - yaw[s0]),
            "touchdown_roll_pitch_rad": [float(v) for v in tr["rpy"][i, td, :2]],
            "touchdown_feet": int(down[td].sum()),
            "max_abs_yaw_rate_after_touchdown_rad_s": float(np.abs(tr["ang_vel"][i, td:end + 1, 2]).max()),
            "alive_at_scheduled_touchdown": bool(not done[end])})
        rows.append(row)
    return rows


def summary(per_trial: list[list[dict]]) -> dict:
    jumps = [r for t in per_trial for r in t if r.get("flight")]
    mean = lambda k: float(np.mean([r[k] for r in jumps if r.get(k) is not None])) if jumps else None
    out = {k: mean(k) for k in ("yaw_stance_rad", "yaw_flight_rad", "yaw_after_touchdown_rad", "yaw_total_rad",
                                "flight_yaw_rate_rad_s", "flight_time_s", "max_abs_yaw_rate_after_touchdown_rad_s")}
    if jumps:
        out["touchdown_pitch_rad"] = float(np.mean([r["touchdown_roll_pitch_rad"][1] for r in jumps]))
        out["touchdown_abs_roll_rad"] = float(np.mean([abs(r["touchdown_roll_pitch_rad"][0]) for r in jumps]))
        out["touchdown_feet"] = float(np.mean([r["touchdown_feet"] for r in jumps]))
    out["jumps_with_flight"] = len(jumps)
    return out


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default=DEFAULT_CONTROLLER_PRESET, choices=sorted(ENV_PRESETS))
    p.add_argument("--task", type=float, nargs=3, default=[0.0, 0.0, 1.571], metavar=("DX", "DY", "DYAW"))
    p.add_argument("--jumps", type=int, default=3)
    p.add_argument("--trials", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    base = replace(ENV_PRESETS[a.preset], task_space=TaskSpaceConfig())
    if a.set:
        base = replace(base, **T.parse_sets(a.set, base))
    if base.gait.touchdown_reset:  # the phase split reads the schedule off the step count
        p.error("--set gait.touchdown_reset=True: the phase split needs the step count's schedule")
    env = JumpEnv(E.trial_env_config(base.validate(), a.jumps))
    tr = T.record(env, keys=np.asarray(E.trial_keys(a.seed, a.trials)), tasks=np.asarray([a.task] * a.jumps, np.float32))
    per_trial = [jump_phases(tr, i) for i in range(a.trials)]
    failures = [{"trial": i, "step": int(tr["term_step"][i]), "reason": TERM_REASONS[int(tr["term_reason"][i])],
                 "cycle": int(tr["term_step"][i]) // int(tr["n_cycle"]),
                 "phase": "stance" if int(tr["term_step"][i]) % int(tr["n_cycle"]) < int(tr["n_stance"]) else "flight"}
                for i in range(a.trials) if tr["done"][i, -1] > 0.5]
    s = summary(per_trial)
    s["trial_success_rate"] = 1.0 - len(failures) / a.trials
    out = {"command": T.command_line(SCRIPT, argv), "device": T.device_label(), "date": time.strftime("%Y-%m-%d"),
           "preset": a.preset, "set": a.set, "task": a.task, "summary": s, "failures": failures,
           "per_trial": per_trial, "wall_s_including_compile": round(time.perf_counter() - t0, 1)}
    print(f"[turn_phases] {a.preset} {a.set} task {a.task}: success {100 * s['trial_success_rate']:.0f} %; yaw per jump "
          + ", ".join(f"{k} {v:+.3f}" for k, v in s.items() if isinstance(v, float) and k != "trial_success_rate"),
          flush=True)
    for f in failures:
        print(f"[turn_phases] failure: {f}", flush=True)
    if a.out:
        T.write_json(a.out, out)
    return out


if __name__ == "__main__":
    main()
