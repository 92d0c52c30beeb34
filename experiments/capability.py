"""Capability maxima in simulation: the longest forward jump, the largest turn per jump and the
highest jump that still succeed in >= --threshold of the trials (paper, real robot: 60 cm forward, 90 degrees,
50 cm high).

    python experiments/capability.py [--checkpoint RUN_DIR] [--trials 100] [--out experiments/results/capability]

Distance and turn: one compiled evaluation over a grid of custom tasks ('dx,0,0' and '0,0,dyaw', tasks are data),
--jumps-per-trial consecutive identical jumps per trial, as in `python -m mjx_jump.evaluate`. Reported per grid
point: trial success, mean landing error and the achieved yaw per jump. A capability is what the robot achieves
while succeeding, not what it was asked: the maximum is the largest achieved value (yaw per jump; forward flight
estimated as commanded - landing error, i.e. assuming it lands short on the line, the pattern the omni figure
shows) over grid points whose success >= threshold, with the command that produced it. Height: the apex is set by the flight time (v_z = g t_swing / 2), so the flight
duration `gait.swing` is swept (one compile per value), in-place jumps; the reported height is the mean apex of
the trunk (base origin) over successful jumps.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402
from mjx_jump import evaluate  # noqa: E402
from mjx_jump.config import DEFAULT_CONTROLLER_PRESET, ENV_PRESETS, env_preset, replace  # noqa: E402
from mjx_jump.env import JumpEnv  # noqa: E402

SCRIPT = "capability.py"
DEFAULT_OUT = os.path.join(T.RESULTS_DIR, "capability")


def _max_ok(rows: list[dict], key: str, threshold: float):
    ok = [r for r in rows if r["success"] >= threshold]
    return max(ok, key=lambda r: r[key]) if ok else None


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=None, metavar="RUN_DIR", help="trained run (default: controller alone)")
    p.add_argument("--preset", default=DEFAULT_CONTROLLER_PRESET, choices=sorted(ENV_PRESETS),
                   help="without --checkpoint: the env preset whose controller runs alone (default versatile, ours; controller_only is the paper's)")
    p.add_argument("--trials", type=int, default=8)
    p.add_argument("--jumps-per-trial", type=int, default=3)
    p.add_argument("--threshold", type=float, default=0.9)
    p.add_argument("--distances", type=float, nargs="+", default=[0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.5])
    p.add_argument("--turns", type=float, nargs="+", default=[0.25, 0.5, 0.785, 1.0, 1.3, 1.571, 2.0])
    p.add_argument("--swings", type=float, nargs="*", default=[0.4, 0.5, 0.6],
                   help="flight durations (s) for the height sweep (empty: skip it)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                   help="EnvConfig overrides on top of the run's (or --preset's) env, e.g. "
                        "yaw_rate_feedthrough=True accel.per_axis_fallback=True")
    p.add_argument("--out", default=DEFAULT_OUT)
    a = p.parse_args(argv)
    if a.trials < 1 or a.jumps_per_trial < 1 or not 0 < a.threshold <= 1:
        p.error("--trials and --jumps-per-trial must be >= 1 and --threshold in (0, 1]")
    t0 = time.time()
    if a.checkpoint:
        ck = evaluate.load_checkpoint(a.checkpoint)
        base = evaluate.env_config_from_json(ck.config["env"])
        params, norm, hidden = ck.params, ck.normalizer, int(ck.config["hidden"])
        label = f"controller + policy ({a.checkpoint})"
    else:
        base, params, norm, hidden = env_preset(a.preset), None, None, 256
        label = "controller only" + ("" if a.preset == "controller_only" else f" ({a.preset})")
    if a.set:
        base = replace(base, **T.parse_sets(a.set, base)).validate()
        label += " [" + ", ".join(a.set) + "]"
    env = JumpEnv(evaluate.trial_env_config(base, a.jumps_per_trial))
    tasks = {f"fwd_{d:g}": (d, 0.0, 0.0) for d in a.distances}
    tasks.update({f"turn_{y:g}": (0.0, 0.0, y) for y in a.turns})
    table = evaluate.success_table(env, params, norm, tasks, a.trials, a.seed, a.batch, hidden)

    def row(name, value):
        r = table[name]
        return {"commanded": value, "success": r["trial_success_rate"], "landing_error_m": r["landing_error_m"]["mean"],
                "yaw_per_jump_rad": r["yaw_change_rad"]["mean"], "apex_m": r["apex_height_m"]["mean"],
                "terminations": r["terminations"], "term_step": r["per_trial"]["term_step"]}

    dist = [row(f"fwd_{d:g}", d) for d in a.distances]
    turn = [row(f"turn_{y:g}", y) for y in a.turns]
    height = []
    for sw in a.swings:
        cfg = dataclasses.replace(base, gait=dataclasses.replace(base.gait, swing=sw)).validate()
        env_h = JumpEnv(evaluate.trial_env_config(cfg, a.jumps_per_trial))
        r = evaluate.success_table(env_h, params, norm, ["in_place"], a.trials, a.seed, a.batch, hidden)["in_place"]
        height.append({"swing_s": sw, "success": r["trial_success_rate"], "apex_m": r["apex_height_m"]["mean"],
                       "flight_time_s": r["flight_time_s"]["mean"]})
    for r in dist:  # along-line flight, assuming a short landing on the line (the omni figure's pattern)
        r["achieved_estimate_m"] = None if r["landing_error_m"] is None else r["commanded"] - r["landing_error_m"]
    best_d = _max_ok([r for r in dist if r["achieved_estimate_m"] is not None], "achieved_estimate_m", a.threshold)
    best_t = _max_ok([r for r in turn if r["yaw_per_jump_rad"] is not None], "yaw_per_jump_rad", a.threshold)
    best_h = _max_ok([h for h in height if h["apex_m"] is not None], "apex_m", a.threshold)
    command = T.command_line(SCRIPT, argv)
    out = {"command": command, "label": label, "device": T.device_label(), "date": time.strftime("%Y-%m-%d"),
           "trials": a.trials, "jumps_per_trial": a.jumps_per_trial, "threshold": a.threshold,
           "forward": dist, "turn": turn, "height": height,
           # the capability is what the robot achieves while succeeding, not what it was asked
           "max_forward_achieved_estimate_m": None if best_d is None else best_d["achieved_estimate_m"],
           "max_forward_at_commanded_m": None if best_d is None else best_d["commanded"],
           "max_turn_achieved_rad": None if best_t is None else best_t["yaw_per_jump_rad"],
           "max_turn_at_commanded_rad": None if best_t is None else best_t["commanded"],
           "max_apex_m": None if best_h is None else best_h["apex_m"],
           "paper_real_robot": {"height_m": 0.5, "forward_m": 0.6, "turn_rad": 1.571},
           "wall_s": time.time() - t0}
    T.write_json(a.out + ".json", out)
    print(f"[capability] {label}: forward ~{out['max_forward_achieved_estimate_m']} m (asked "
          f"{out['max_forward_at_commanded_m']}), turn {out['max_turn_achieved_rad']} rad per jump (asked "
          f"{out['max_turn_at_commanded_rad']}), apex {out['max_apex_m']} m; wrote {a.out}.json", flush=True)
    return out


if __name__ == "__main__":
    main()
