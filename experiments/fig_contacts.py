"""Foot contacts (paper Fig. 7): policy only vs controller + policy (ours), as 4-feet x time rasters.

    python experiments/fig_contacts.py                                # controller alone + the schedule (CPU, interim)
    python experiments/fig_contacts.py --checkpoint-ours runs/res_s0 --checkpoint-policy-only runs/po_s0

One episode of the training sequence (in place, 1 m forward, 0.5 m back, 0.2 m left, 0.2 m right; the ours
checkpoint's own env tasks when given; --jumps N keeps the first N) per controller, from the same initial state
(trial key 0 of --seed, facing +x). The controller alone (zero residual) is always shown for reference; each
checkpoint runs in its own stored env (policy only: use_controller False). Dark = foot in contact; the top row is
the desired (scheduled) contact.

Numbers (JSON), over the steps before any termination: contact-mismatch fraction (feet x steps where the measured
contact differs from the schedule: the env's r_contact term), fraction of time with all feet down / all feet off,
flight time per jump and how many jumps had a real flight (>= 0.3 s all feet off). Paper: the policy-only ablation
"keeps legs in contact most of the times"; ours "achieves consistent, high flight times for each jump".

Writes OUT.png and OUT.json (default experiments/results/fig_contacts).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402

from mjx_jump.config import ENV_PRESETS, EnvConfig  # noqa: E402
from mjx_jump.evaluate import REAL_FLIGHT_S  # noqa: E402

SCRIPT = "fig_contacts.py"
DEFAULT_OUT = os.path.join(T.RESULTS_DIR, "fig_contacts")


def build_parser():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint-ours", default=None, metavar="RUN_DIR",
                   help="training run of the residual policy (preset residual)")
    p.add_argument("--checkpoint-policy-only", default=None, metavar="RUN_DIR",
                   help="training run of the policy-only ablation (preset policy_only)")
    T.add_common_args(p, DEFAULT_OUT, checkpoint=False)
    p.add_argument("--jumps", type=int, default=None, help="keep the first N jumps of the training sequence")
    return p


def contact_stats(tr: dict, i: int) -> dict:
    alive = T.alive_mask(tr, i)
    c, d = tr["foot_contact"][i, alive] > 0.5, tr["desired_contact"][i, alive] > 0.5
    lands = T.landings(tr, i)
    ft = [j["flight_time_s"] for j in lands]
    return {
        "steps": int(alive.sum()), "episode_terminated": bool(tr["done"][i, -1] > 0),
        "contact_mismatch_fraction": float(np.mean(c != d)),
        "contact_mismatch_fraction_per_foot": {leg: float(np.mean(c[:, k] != d[:, k])) for k, leg in
                                               enumerate(T.LEG_NAMES)},
        "all_feet_down_fraction": float(np.mean(c.all(-1))), "all_feet_off_fraction": float(np.mean(~c.any(-1))),
        "contact_fraction": float(np.mean(c)), "desired_contact_fraction": float(np.mean(d)),
        "flight_time_per_jump_s": ft, "jumps_completed": int(sum(j["completed"] for j in lands)),
        "real_flights": int(sum(f >= REAL_FLIGHT_S for f in ft)),
    }


def main(argv=None) -> dict:
    args = build_parser().parse_args(argv)
    command = T.command_line(SCRIPT, argv)
    t0 = time.perf_counter()
    ours = T.load_run(args.checkpoint_ours) if args.checkpoint_ours else None
    po = T.load_run(args.checkpoint_policy_only) if args.checkpoint_policy_only else None
    base_tasks = (ours or po).cfg.tasks if (ours or po) else EnvConfig().tasks
    if args.jumps is not None:
        if not 1 <= args.jumps <= len(base_tasks):
            raise SystemExit(f"--jumps {args.jumps}: allowed range is [1, {len(base_tasks)}]")
        base_tasks = base_tasks[: args.jumps]
    n = len(base_tasks)
    cols = []
    if po is not None:
        cols.append(T.run_column(po, n, args, T.POLICY_ONLY))
    if ours is not None:
        cols.append(T.run_column(ours, n, args, T.OURS))
    ctrl_base = ours.cfg if ours is not None else ENV_PRESETS["controller_only"]
    cols.append(T.controller_column(ctrl_base, n, args, ours.hidden if ours is not None else T.policy.HIDDEN))
    tasks = np.asarray(base_tasks, np.float32)[None]
    keys = np.asarray(T.trial_keys(args.seed, 1))
    trajs, results = {}, {}
    for col in cols:
        tr = trajs[col.name] = col.record(keys, tasks)
        results[col.name] = contact_stats(tr, 0)

    report = T.header(command, cols, t0, args)
    report.update({
        "what": "foot contacts over the training episode (paper Fig. 7): measured vs scheduled",
        "paper": "policy only: does not jump high enough and keeps legs in contact most of the time; controller + "
                 "policy: consistent, high flight times for each jump",
        "checkpoint_ours": args.checkpoint_ours, "checkpoint_policy_only": args.checkpoint_policy_only,
        "tasks": [list(map(float, t)) for t in base_tasks], "legs": list(T.LEG_NAMES), "columns": results})
    report.pop("checkpoint", None)
    report["wall_s_including_compile"] = round(time.perf_counter() - t0, 1)
    T.write_json(args.out + ".json", report)
    if not args.no_plot:
        plot(args.out + ".png", cols, trajs, results, command, report["label"])
    for name, r in results.items():
        print(f"{name}: mismatch {r['contact_mismatch_fraction']:.3f}, all feet down {r['all_feet_down_fraction']:.3f}"
              f", off {r['all_feet_off_fraction']:.3f}, flights {['%.2f' % f for f in r['flight_time_per_jump_s']]}")
    return report


def plot(path, cols, trajs, results, command, label):
    plt = T.pyplot()
    if plt is None:
        return None
    fig, axes = plt.subplots(len(cols), 1, figsize=(8, 1.55 * len(cols) + 0.9), sharex=True, squeeze=False)
    for ax, col in zip(axes[:, 0], cols):
        tr = trajs[col.name]
        t = tr["time"]
        alive = T.alive_mask(tr, 0)
        img = np.concatenate([tr["desired_contact"][0][None, :, 0], tr["foot_contact"][0].T], 0).astype(float)
        img[1:, ~alive] = np.nan
        ax.imshow(img, aspect="auto", cmap="Greys", vmin=0, vmax=1.25, interpolation="nearest",
                  extent=(t[0] - float(tr["dt"]), t[-1], img.shape[0] - 0.5, -0.5))
        ax.axhline(0.5, color="tab:blue", lw=1)
        ax.set_yticks(range(img.shape[0]), ["desired"] + list(T.LEG_NAMES), fontsize=7)
        if not alive.all():
            ax.axvline(t[alive][-1], color="red", lw=1.2)
        r = results[col.name]
        ax.set_title(f"{col.name}: contact mismatch {r['contact_mismatch_fraction']:.3f}, all feet off "
                     f"{r['all_feet_off_fraction']:.3f} of the time"
                     + (" (terminated: red line)" if r["episode_terminated"] else ""), fontsize=8.5)
    axes[-1, 0].set_xlabel("time [s]")
    return T.save_figure(fig, path, command, label, title="Foot contacts (dark = contact)")


if __name__ == "__main__":
    main()
