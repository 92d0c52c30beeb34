"""Omni-directional jumping (paper Fig. 4 left): bird's-eye CoM paths in the trained and unseen directions.

    python experiments/fig_omni.py                                   # controller alone (CPU, interim)
    python experiments/fig_omni.py --checkpoint runs/res_s0          # controller + policy next to it

Every direction is one episode of --jumps consecutive identical jumps from the same initial state (trial key 0 of
--seed, facing +x), tasks as data (one compiled function for all directions). Directions: --directions N evenly
spaced, starting forward; the four directions of the training episode (forward 1 m, backward 0.5 m, left 0.2 m,
right 0.2 m; a checkpoint's own env tasks when given) are "seen", the rest unseen.

Distance per direction (--distance): by default the training envelope, the half-ellipses through the trained
tasks (semi-axes 1 m forward, 0.5 m backward, 0.2 m sideways): the trained directions get exactly their trained
jumps and every unseen direction a distance between its neighbours', so the test is of interpolation in direction
alone. A number gives every direction that distance instead (e.g. 0.3: longer than any trained sideways jump).

Landing: the true CoM at the scheduled touch-down (the env's landing-error instant). Overshoot check: the signed
error along the desired direction (> 0 overshoot), for forward vs backward (paper: the controller overshoots
forward and undershoots backward jumps).

Writes OUT.png and OUT.json (default experiments/results/fig_omni).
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

from mjx_jump.config import EnvConfig  # noqa: E402

SCRIPT = "fig_omni.py"
DEFAULT_OUT = os.path.join(T.RESULTS_DIR, "fig_omni")


def envelope_distance(angle: float, forward: float = 1.0, backward: float = 0.5, side: float = 0.2) -> float:
    """Distance on the half-ellipses through the trained jumps at direction `angle` (rad, 0 = forward, + = left)."""
    c, s = math.cos(angle), math.sin(angle)
    a = forward if c >= 0 else backward
    return 1.0 / math.sqrt((c / a) ** 2 + (s / side) ** 2)


def trained_directions(tasks) -> list[float]:
    return sorted({round(math.degrees(math.atan2(t[1], t[0])), 6) % 360.0 for t in tasks if math.hypot(t[0], t[1]) > 1e-6})


def training_envelope(tasks) -> dict:
    """Semi-axes from the training tasks (largest distance forward, backward and sideways); paper defaults if absent."""
    f = max([t[0] for t in tasks if t[0] > 0 and abs(t[1]) < 1e-6] or [1.0])
    b = max([-t[0] for t in tasks if t[0] < 0 and abs(t[1]) < 1e-6] or [0.5])
    s = max([abs(t[1]) for t in tasks if abs(t[0]) < 1e-6 and abs(t[1]) > 0] or [0.2])
    return {"forward": float(f), "backward": float(b), "side": float(s)}


def build_parser():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    T.add_common_args(p, DEFAULT_OUT)
    p.add_argument("--directions", type=int, default=12, help="evenly spaced directions (default 12: every 30 deg)")
    p.add_argument("--distance", type=float, default=None,
                   help="one distance [m] for every direction (default: the training envelope, see above)")
    p.add_argument("--jumps", type=int, default=1, help="consecutive identical jumps per direction (default 1)")
    return p


def main(argv=None) -> dict:
    args = build_parser().parse_args(argv)
    command = T.command_line(SCRIPT, argv)
    t0 = time.perf_counter()
    if args.directions < 1 or args.jumps < 1:
        raise SystemExit("--directions and --jumps must be >= 1")
    run = T.load_run(args.checkpoint, args.step) if args.checkpoint else None
    cols = T.standard_columns(args, args.jumps, run)
    train_tasks = run.cfg.tasks if run is not None else EnvConfig().tasks
    seen = trained_directions(train_tasks)
    env_axes = training_envelope(train_tasks)
    angles = [2 * math.pi * i / args.directions for i in range(args.directions)]
    dists = [args.distance if args.distance is not None else envelope_distance(a, **env_axes) for a in angles]
    tasks = np.array([[[d * math.cos(a), d * math.sin(a), 0.0]] * args.jumps for a, d in zip(angles, dists)],
                     np.float32)
    keys = np.repeat(np.asarray(T.trial_keys(args.seed, 1)), len(angles), axis=0)  # the same start everywhere

    results = {}
    trajs = {}
    for col in cols:
        tr = col.record(keys, tasks)
        trajs[col.name] = tr
        rows = []
        for i, (a, d) in enumerate(zip(angles, dists)):
            lands = T.landings(tr, i)
            deg_a = round(math.degrees(a), 6) % 360.0
            rows.append({"angle_deg": deg_a, "distance_m": d, "task": [float(v) for v in tasks[i, 0]],
                         "seen_in_training": any(abs(deg_a - s) < 1e-3 for s in seen),
                         "episode_terminated": bool(tr["done"][i, -1] > 0), "jumps": lands,
                         "landing_error_m": _mean([j["landing_error_m"] for j in lands if j["completed"]]),
                         "along_error_m": _mean([j["along_error_m"] for j in lands if j["completed"]]),
                         "across_error_m": _mean([j["across_error_m"] for j in lands if j["completed"]])})
        results[col.name] = {"directions": rows, "overshoot_check": overshoot_check(rows)}

    report = T.header(command, cols, t0, args)
    report.update({
        "what": "omni-directional jumping: landing errors per direction (paper Fig. 4 left); along_error > 0 = "
                "overshoot along the desired direction, across_error > 0 = to the left of it",
        "paper": "the framework interpolates between the 4 trained directions; the controller tends to overshoot "
                 "forward jumps and undershoot backward jumps",
        "jumps_per_direction": args.jumps, "distance": args.distance if args.distance is not None else
        {"training_envelope": env_axes}, "trained_directions_deg": seen, "columns": results})
    report["wall_s_including_compile"] = round(time.perf_counter() - t0, 1)
    T.write_json(args.out + ".json", report)
    if not args.no_plot:
        plot(args.out + ".png", cols, trajs, results, command, report["label"])
    for name, r in results.items():
        print(f"{name}: " + ", ".join(f"{d['angle_deg']:.0f}deg err {_f(d['landing_error_m'])} along "
                                      f"{_f(d['along_error_m'])}" for d in r["directions"]))
        print(f"  {r['overshoot_check']['verdict']}")
    return report


def _mean(xs):
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else None


def _f(x):
    return "-" if x is None else f"{x:+.3f}"


def overshoot_check(rows: list[dict]) -> dict:
    """Signed along-direction error of the straight forward (0 deg) and backward (180 deg) jumps, and the means
    over the forward half (|angle| < 90 deg) and the backward half (|angle| > 90 deg)."""
    def pick(pred):
        return _mean([r["along_error_m"] for r in rows if pred(r["angle_deg"])])

    fwd, bwd = pick(lambda a: abs(a) < 1e-3), pick(lambda a: abs(a - 180.0) < 1e-3)
    fwd_half = pick(lambda a: a < 90.0 - 1e-3 or a > 270.0 + 1e-3)
    bwd_half = pick(lambda a: 90.0 + 1e-3 < a < 270.0 - 1e-3)
    if fwd is None or bwd is None:
        verdict = "not checked: the forward or backward jump did not complete"
    else:
        pattern = fwd > 0 > bwd
        verdict = (f"paper's pattern {'reproduced' if pattern else 'not reproduced'}: forward along-error "
                   f"{fwd:+.3f} m ({'overshoot' if fwd > 0 else 'undershoot'}), backward {bwd:+.3f} m "
                   f"({'overshoot' if bwd > 0 else 'undershoot'})")
    return {"forward_along_error_m": fwd, "backward_along_error_m": bwd, "forward_half_mean_along_error_m": fwd_half,
            "backward_half_mean_along_error_m": bwd_half,
            "paper_pattern_reproduced": None if fwd is None or bwd is None else bool(fwd > 0 > bwd),
            "verdict": verdict}


def plot(path, cols, trajs, results, command, label):
    plt = T.pyplot()
    if plt is None:
        return None
    n = len(cols)
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 5.4), squeeze=False)
    for ax, col in zip(axes[0], cols):
        tr, rows = trajs[col.name], results[col.name]["directions"]
        for i, r in enumerate(rows):
            c = "tab:blue" if r["seen_in_training"] else "tab:orange"
            alive = T.alive_mask(tr, i)
            xy = tr["pos"][i, alive, :2] - tr["jump_start"][i, 0, :2]
            ax.plot(xy[:, 0], xy[:, 1], color=c, lw=1.2, alpha=0.9)
            for j in r["jumps"]:
                o = np.asarray(tr["jump_start"][i, 0, :2])
                tx, ty = np.asarray(j["target_xy"]) - o
                ax.plot(tx, ty, "x", color=c, ms=7, mew=1.8)
                lx, ly = np.asarray(j["landing_xy"]) - o
                ax.plot(lx, ly, "o", color=c, ms=3, mfc="none" if not j["completed"] else c)
            if r["episode_terminated"]:
                ax.plot(xy[-1, 0], xy[-1, 1], marker="$\\times$", color="red", ms=9)
        ax.plot([], [], color="tab:blue", label="seen in training")
        ax.plot([], [], color="tab:orange", label="unseen direction")
        ax.plot([], [], "kx", label="desired landing")
        ax.plot([], [], "ko", ms=3, label="CoM at scheduled touch-down")
        ax.plot(0, 0, "k^", ms=6, label="start (facing +x)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        oc = results[col.name]["overshoot_check"]
        ax.set_title(f"{col.name}\nforward along-error {_f(oc['forward_along_error_m'])} m, "
                     f"backward {_f(oc['backward_along_error_m'])} m", fontsize=9)
        ax.legend(fontsize=7, loc="lower left")
    return T.save_figure(fig, path, command, label, title="Omni-directional jumping: bird's-eye CoM paths")


if __name__ == "__main__":
    main()
