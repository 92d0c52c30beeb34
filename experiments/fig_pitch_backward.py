"""Pitch during backward jumps (paper Fig. 6): controller only vs controller + policy, stance phase shaded.

    python experiments/fig_pitch_backward.py                             # controller alone (CPU, interim)
    python experiments/fig_pitch_backward.py --checkpoint runs/res_s0    # controller + policy vs controller only

One episode of --jumps consecutive backward jumps (default 3 x 0.5 m, the training episode's backward jump) per
controller, from the same initial state (trial key 0 of --seed, facing +x). Pitch is the true trunk pitch (rad,
positive = nose down in MuJoCo's y-axis convention: rot_to_rpy of the base quaternion); the reference is 0.

Numbers (JSON), over the steps before any termination: RMS and max |pitch| in the scheduled stance phase, in the
scheduled swing phase and overall; the same over measured flight (all feet off the ground). Paper: the controller
alone keeps pitch closer to the reference in stance but deviates much more in swing; the residual policy shifts
pitch slightly in stance and lowers the overall deviation.

Writes OUT.png and OUT.json (default experiments/results/fig_pitch_backward).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402

SCRIPT = "fig_pitch_backward.py"
DEFAULT_OUT = os.path.join(T.RESULTS_DIR, "fig_pitch_backward")


def build_parser():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    T.add_common_args(p, DEFAULT_OUT)
    p.add_argument("--distance", type=float, default=0.5, help="backward distance per jump [m] (default 0.5)")
    p.add_argument("--jumps", type=int, default=3, help="consecutive backward jumps (default 3)")
    return p


def pitch_stats(tr: dict, i: int) -> dict:
    alive = T.alive_mask(tr, i)
    pitch = tr["rpy"][i, :, 1]
    stance = tr["stance"][i].astype(bool)
    flight = tr["foot_contact"][i].sum(-1) == 0

    def block(mask):
        x = pitch[mask & alive]
        return {"rms_deg": T.deg(T.rms(x)) if x.size else None,
                "max_abs_deg": T.deg(np.abs(x).max()) if x.size else None, "steps": int(x.size)}

    lands = T.landings(tr, i)
    return {"stance": block(stance), "swing": block(~stance), "overall": block(np.ones_like(stance)),
            "measured_flight": block(flight),
            "episode_terminated": bool(tr["done"][i, -1] > 0),
            "jumps_completed": int(sum(j["completed"] for j in lands)),
            "landing_error_m": [j["landing_error_m"] for j in lands],
            "along_error_m": [j["along_error_m"] for j in lands]}


def main(argv=None) -> dict:
    args = build_parser().parse_args(argv)
    command = T.command_line(SCRIPT, argv)
    t0 = time.perf_counter()
    if args.jumps < 1:
        raise SystemExit("--jumps must be >= 1")
    cols = T.standard_columns(args, args.jumps)
    tasks = np.array([[[-abs(args.distance), 0.0, 0.0]] * args.jumps], np.float32)
    keys = np.asarray(T.trial_keys(args.seed, 1))
    trajs, results = {}, {}
    for col in cols:
        tr = trajs[col.name] = col.record(keys, tasks)
        results[col.name] = pitch_stats(tr, 0)

    report = T.header(command, cols, t0, args)
    report.update({
        "what": "trunk pitch during consecutive backward jumps (paper Fig. 6); phases are the scheduled ones",
        "paper": "controller only: pitch closer to the reference in stance, much larger deviations in swing; "
                 "controller + policy: slight pitch shift in stance, lower overall deviation",
        "task": [float(v) for v in tasks[0, 0]], "jumps": args.jumps, "columns": results})
    if T.OURS in results and T.CONTROLLER in results:
        o, c = results[T.OURS], results[T.CONTROLLER]
        report["comparison"] = {ph: {"ours_rms_deg": o[ph]["rms_deg"], "controller_rms_deg": c[ph]["rms_deg"]}
                                for ph in ("stance", "swing", "overall")}
        if None not in (o["overall"]["rms_deg"], c["overall"]["rms_deg"], o["swing"]["rms_deg"],
                        c["swing"]["rms_deg"]):
            report["comparison"]["paper_pattern_reproduced"] = bool(
                o["overall"]["rms_deg"] < c["overall"]["rms_deg"] and o["swing"]["rms_deg"] < c["swing"]["rms_deg"])
    report["wall_s_including_compile"] = round(time.perf_counter() - t0, 1)
    T.write_json(args.out + ".json", report)
    if not args.no_plot:
        plot(args.out + ".png", cols, trajs, results, command, report["label"])
    for name, r in results.items():
        print(f"{name}: pitch RMS stance {_f(r['stance']['rms_deg'])}, swing {_f(r['swing']['rms_deg'])}, overall "
              f"{_f(r['overall']['rms_deg'])} deg; jumps completed {r['jumps_completed']}/{args.jumps}")
    return report


def _f(x):
    return "-" if x is None else f"{x:.2f}"


def plot(path, cols, trajs, results, command, label):
    plt = T.pyplot()
    if plt is None:
        return None
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    tr0 = trajs[cols[0].name]
    t = tr0["time"]
    T.shade(ax, t, tr0["stance"][0].astype(bool), label="stance (scheduled)")
    colors = {T.OURS: "tab:blue", T.CONTROLLER: "tab:red"}
    for col in cols:
        tr = trajs[col.name]
        alive = T.alive_mask(tr, 0)
        r = results[col.name]
        ax.plot(t[alive], np.degrees(tr["rpy"][0, alive, 1]), color=colors.get(col.name, "k"), lw=1.3,
                label=f"{col.name} (RMS stance {_f(r['stance']['rms_deg'])}, swing {_f(r['swing']['rms_deg'])}, "
                      f"all {_f(r['overall']['rms_deg'])} deg)")
        if r["episode_terminated"]:
            ax.plot(t[alive][-1], np.degrees(tr["rpy"][0, alive, 1])[-1], "x", color="red", ms=8)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("pitch [deg]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return T.save_figure(fig, path, command, label, title="Pitch during backward jumps (shaded: stance phase)")


if __name__ == "__main__":
    main()
