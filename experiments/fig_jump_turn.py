"""Continuous jump-turn (paper Fig. 4 right): z angular velocity over time, foot contact shaded.

    python experiments/fig_jump_turn.py                              # controller alone (CPU, interim)
    python experiments/fig_jump_turn.py --checkpoint runs/res_s0     # controller + policy next to it

Each --yaws value (rad per jump) is one episode of --jumps consecutive in-place jumps turning that much each
(task (0, 0, dyaw), as evaluate's jump_turn = pi/4), from the same initial state (trial key 0 of --seed, facing
+x). Default sweep: pi/8, pi/4, 3 pi/8, pi/2 (pi/2 = the paper's real-robot maximum of 90 deg per jump).

Numbers (JSON), over the jumps completed without termination:
  yaw per jump: the env's yaw_change (heading at touch-down minus heading at the jump's start)
  turning rate in flight: mean world-z angular velocity over the steps with all four feet off the ground
  turning rate per cycle: yaw per jump / (stance + swing)   (the average over whole jump cycles)
  peak yaw rate
Paper: "an average turning rate of about 3.5 rad/s" (simulation, Fig. 4 right) and "a maximum turning rate of 90
degrees per jump" (real robot).

Writes OUT.png and OUT.json (default experiments/results/fig_jump_turn).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402

SCRIPT = "fig_jump_turn.py"
DEFAULT_OUT = os.path.join(T.RESULTS_DIR, "fig_jump_turn")
DEFAULT_YAWS = (math.pi / 8, math.pi / 4, 3 * math.pi / 8, math.pi / 2)
PAPER_RATE = 3.5  # rad/s
PAPER_MAX_YAW_DEG = 90.0


def build_parser():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    T.add_common_args(p, DEFAULT_OUT)
    p.add_argument("--yaws", type=float, nargs="+", default=list(DEFAULT_YAWS),
                   help="yaw per jump [rad], one episode each (default pi/8 pi/4 3pi/8 pi/2)")
    p.add_argument("--jumps", type=int, default=4, help="consecutive jump-turns per episode (default 4)")
    return p


def turn_stats(tr: dict, i: int, dyaw: float) -> dict:
    n_jumps, n_cycle = tr["tasks"].shape[1], int(tr["n_cycle"])
    lands = T.landings(tr, i)
    ok = np.array([j["completed"] for j in lands])
    alive = T.alive_mask(tr, i)
    in_jumps = tr["cycle"][i] < n_jumps
    flight = (tr["foot_contact"][i].sum(-1) == 0) & alive & in_jumps
    # only steps of completed jumps
    jump_ok = np.zeros_like(alive)
    for j, good in enumerate(ok):
        if good:
            jump_ok[j * n_cycle:(j + 1) * n_cycle] = True
    flight &= jump_ok
    swing = (~tr["stance"][i]) & jump_ok
    wz = tr["yaw_rate"][i]
    yaw = np.array([j["yaw_change_rad"] for j in lands])
    cycle_s = n_cycle * float(tr["dt"])
    return {
        "dyaw_rad": float(dyaw), "dyaw_deg": T.deg(dyaw), "jumps": n_jumps, "jumps_completed": int(ok.sum()),
        "episode_terminated": bool(tr["done"][i, -1] > 0),
        "yaw_per_jump_rad": [float(v) for v in yaw],
        "yaw_per_jump_mean_deg": T.deg(yaw[ok].mean()) if ok.any() else None,
        "yaw_per_jump_max_deg": T.deg(yaw[ok].max()) if ok.any() else None,
        "turning_rate_flight_mean_rad_s": float(wz[flight].mean()) if flight.any() else None,
        "turning_rate_swing_mean_rad_s": float(wz[swing].mean()) if swing.any() else None,
        "turning_rate_cycle_mean_rad_s": float(yaw[ok].mean() / cycle_s) if ok.any() else None,
        "peak_yaw_rate_rad_s": float(wz[jump_ok].max()) if jump_ok.any() else None,
        "flight_time_s": [j["flight_time_s"] for j in lands],
    }


def main(argv=None) -> dict:
    args = build_parser().parse_args(argv)
    command = T.command_line(SCRIPT, argv)
    t0 = time.perf_counter()
    if args.jumps < 1 or not args.yaws:
        raise SystemExit("--jumps must be >= 1 and --yaws non-empty")
    cols = T.standard_columns(args, args.jumps)
    tasks = np.array([[[0.0, 0.0, y]] * args.jumps for y in args.yaws], np.float32)
    keys = np.repeat(np.asarray(T.trial_keys(args.seed, 1)), len(args.yaws), axis=0)
    trajs, results = {}, {}
    for col in cols:
        tr = trajs[col.name] = col.record(keys, tasks)
        results[col.name] = [turn_stats(tr, i, y) for i, y in enumerate(args.yaws)]

    report = T.header(command, cols, t0, args)
    report.update({
        "what": "continuous jump-turn: world-z angular velocity and yaw per jump (paper Fig. 4 right)",
        "paper": {"turning_rate_rad_s": PAPER_RATE, "turning_rate_note": "'average turning rate of about 3.5 rad/s' "
                  "(simulation, Fig. 4 right)", "max_yaw_per_jump_deg": PAPER_MAX_YAW_DEG,
                  "max_yaw_note": "real robot (Sec. Transfer to the real robot)"},
        "columns": results})
    report["wall_s_including_compile"] = round(time.perf_counter() - t0, 1)
    T.write_json(args.out + ".json", report)
    if not args.no_plot:
        plot(args.out + ".png", cols, trajs, results, args.yaws, command, report["label"])
    for name, rows in results.items():
        for r in rows:
            print(f"{name}: dyaw {r['dyaw_deg']:.1f} deg: completed {r['jumps_completed']}/{r['jumps']}, yaw/jump "
                  f"{_f(r['yaw_per_jump_mean_deg'])} deg, flight rate {_f(r['turning_rate_flight_mean_rad_s'])}, "
                  f"cycle rate {_f(r['turning_rate_cycle_mean_rad_s'])}, peak {_f(r['peak_yaw_rate_rad_s'])} rad/s")
    return report


def _f(x):
    return "-" if x is None else f"{x:.2f}"


def plot(path, cols, trajs, results, yaws, command, label):
    plt = T.pyplot()
    if plt is None:
        return None
    n = len(yaws)
    fig, axes = plt.subplots(n, 1, figsize=(7.5, 1.9 * n + 0.8), sharex=True, squeeze=False)
    colors = {T.OURS: "tab:blue", T.CONTROLLER: "tab:gray", T.POLICY_ONLY: "tab:red"}
    main_col = cols[0]
    for i, ax in enumerate(axes[:, 0]):
        tr0 = trajs[main_col.name]
        t = tr0["time"]
        contact = (tr0["foot_contact"][i].sum(-1) > 0) & T.alive_mask(tr0, i)
        T.shade(ax, t, contact, label=f"foot contact ({main_col.name})")
        for col in cols:
            tr = trajs[col.name]
            alive = T.alive_mask(tr, i)
            r = results[col.name][i]
            ax.plot(t[alive], tr["yaw_rate"][i, alive], color=colors.get(col.name, "k"), lw=1.2,
                    label=f"{col.name}: {_f(r['yaw_per_jump_mean_deg'])} deg/jump, flight "
                          f"{_f(r['turning_rate_flight_mean_rad_s'])} rad/s")
        ax.axhline(PAPER_RATE, color="tab:green", ls="--", lw=0.8, label="paper ~3.5 rad/s")
        ax.set_ylim(min(-0.3, ax.get_ylim()[0]), max(4.2, ax.get_ylim()[1]))
        ax.set_ylabel("$\\omega_z$ [rad/s]")
        ax.set_title(f"jump-turn {T.deg(yaws[i]):.1f} deg per jump", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    return T.save_figure(fig, path, command, label, bottom=0.03,
                         title="Continuous jump-turn: z angular velocity (world frame); shaded: any foot in contact")


if __name__ == "__main__":
    main()
