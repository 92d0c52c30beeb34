"""Learning curves of accuracy: accurate-landing rate (per Table-1 task and the minimum over them) and return against
wall time and training episodes, and the time from start to "accurate on all five Table-1 tasks".

    python experiments/fig_accuracy_curves.py --runs versatile=experiments/results/versatile \
        residual_plus=experiments/results/residual_plus [--label 'one H100']
        [--out experiments/results/fig_accuracy_curves] [--no-plot]

Each run is a `benchmarks/time_to_table.py --run-dir` directory: accuracy_curve.jsonl (one line per evaluation:
elapsed wall time from the run's first call, compile and evaluations included; training episodes so far; per-task
rates; pooled return) and accuracy_curve_meta.json (criterion tasks, the controller-alone baseline, the calls and
their devices). The accurate-landing rate is the protocol's per-jump `accurate_jump_rate`. A directory holding
only the older time_to_table.json report (experiments/results/residual, residual_plus) is read too: its
evaluations logged the per-trial accurate rate alone, which is never above the per-jump rate (an accurate trial has
every jump accurate), so its curve and its time to accurate are conservative; its episodes come from progress.csv.

Time to accurate: the elapsed time (and iteration, episodes) of the run's first evaluation meeting
time_to_table.py's accuracy criterion on the criterion tasks (every task: accurate-landing rate >= 0.9 and trial
success >= 0.99), recomputed here from the logged rates; None if no evaluation met it. Writes PNG + JSON (command
on top) under experiments/results/.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks import time_to_table as ttt  # noqa: E402
from experiments.trajectories import command_line, pyplot, save_figure, write_json  # noqa: E402

LEGACY_FILE = "time_to_table.json"


def _episodes_by_iteration(run_dir: str) -> dict[int, float]:
    """Cumulative training episodes after each iteration of a run's progress.csv."""
    rows = ttt.progress_rows(run_dir, 10 ** 9)
    total, out = 0.0, {}
    for r in rows:
        total += float(r["episodes"])
        out[int(r["iteration"])] = total
    return out


def load_run(run_dir: str) -> dict:
    """One run's evaluations, normalised: iteration, elapsed_s, episodes, success, accurate (per task), pooled_return;
    with the criterion tasks, the controller alone's return, the devices and which accuracy rate was logged."""
    curve = os.path.join(run_dir, ttt.CURVE_FILE)
    if os.path.exists(curve):
        with open(os.path.join(run_dir, ttt.META_FILE)) as f:
            meta = json.load(f)
        evs = [{"iteration": e["iteration"], "elapsed_s": e["elapsed_s"], "episodes": e["episodes"],
                "success": e["success"], "accurate": e["accurate_jump"], "accurate_trial": e["accurate_trial"],
                "pooled_return": e["pooled_return"]} for e in ttt.read_jsonl(curve)]
        return {"dir": run_dir, "source": ttt.CURVE_FILE, "accurate_rate": "accurate_jump_rate",
                "tasks": meta["criterion_tasks"], "controller_return": meta["baseline"]["pooled_return"],
                "controller_accurate": meta["baseline"]["accurate_jump"], "preset": meta["settings"]["preset"],
                "devices": sorted({c["device"] for c in meta["calls"]}), "calls": len(meta["calls"]),
                "evaluations": evs}
    legacy = os.path.join(run_dir, LEGACY_FILE)
    if os.path.exists(legacy):
        with open(legacy) as f:
            rep = json.load(f)
        if any("accurate" not in e for e in rep["evaluations"]):
            raise SystemExit(f"--runs: {legacy} logged no accuracy rates (a time_to_table.py older than its "
                             "accurate rates); nothing to plot")
        eps = _episodes_by_iteration(run_dir)
        evs = [{"iteration": e["iteration"], "elapsed_s": e["elapsed_s"], "episodes": eps.get(e["iteration"]),
                "success": e["success"], "accurate": e["accurate"], "accurate_trial": e["accurate"],
                "pooled_return": e["pooled_return"]} for e in rep["evaluations"]]
        tasks = list(rep["evaluations"][0]["success"]) if evs else []
        return {"dir": run_dir, "source": f"{LEGACY_FILE} (per-trial accurate rate only)",
                "accurate_rate": "accurate_trial_rate", "tasks": tasks, "controller_return": rep["controller_return"],
                "controller_accurate": None, "preset": rep.get("preset"), "devices": [rep.get("device")],
                "calls": 1, "evaluations": evs}
    raise SystemExit(f"--runs: {run_dir!r} has neither {ttt.CURVE_FILE} nor {LEGACY_FILE} (is it a "
                     "benchmarks/time_to_table.py --run-dir?)")


def time_to_accurate(run: dict) -> dict:
    """The first evaluation meeting the accuracy criterion on the run's criterion tasks (None fields if none)."""
    hit = next((e for e in run["evaluations"] if ttt.meets(
        "accuracy", {"success": e["success"], "accurate_jump": e["accurate"]}, run["tasks"])), None)
    return {"time_to_accurate_s": None if hit is None else hit["elapsed_s"],
            "iteration_to_accurate": None if hit is None else hit["iteration"],
            "episodes_to_accurate": None if hit is None else hit["episodes"]}


def series(run: dict) -> dict:
    evs = run["evaluations"]
    tasks = list(run["tasks"])
    for e in evs:  # then the extra tasks, in the order logged
        tasks += [t for t in e["accurate"] if t not in tasks]
    nan = float("nan")
    return {
        "iteration": [e["iteration"] for e in evs], "elapsed_s": [e["elapsed_s"] for e in evs],
        "episodes": [nan if e["episodes"] is None else e["episodes"] for e in evs],
        "accurate": {t: [e["accurate"].get(t, nan) for e in evs] for t in tasks},
        "success": {t: [e["success"].get(t, nan) for e in evs] for t in tasks},
        "min_accurate": [min(e["accurate"][t] for t in run["tasks"]) for e in evs],
        "min_success": [min(e["success"][t] for t in run["tasks"]) for e in evs],
        "pooled_return": [e["pooled_return"] for e in evs],
    }


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", nargs="+", required=True, metavar="NAME=DIR",
                   help="time_to_table.py run directories, each with a name for the legend")
    p.add_argument("--label", default="", help="provenance label in the title (e.g. 'one H100, 2026-12-17')")
    p.add_argument("--out", default=os.path.join("experiments", "results", "fig_accuracy_curves"))
    p.add_argument("--no-plot", action="store_true")
    a = p.parse_args(argv)
    t0 = time.time()
    runs = {}
    for item in a.runs:
        name, eq, d = item.partition("=")
        if not eq or not name or not d:
            raise SystemExit(f"--runs {item!r}: expected NAME=DIR")
        if name in runs:
            raise SystemExit(f"--runs: name {name!r} given twice")
        runs[name] = load_run(d)
    command = command_line("fig_accuracy_curves.py", argv)
    out = {"command": command, "label": a.label, "date": time.strftime("%Y-%m-%d"),
           "criterion": ttt.CRITERIA["accuracy"], "runs": {}}
    for name, r in runs.items():
        out["runs"][name] = {**{k: v for k, v in r.items() if k != "evaluations"}, **time_to_accurate(r),
                             "evaluations": len(r["evaluations"]), "curve": series(r)}
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    write_json(a.out + ".json", out)
    plt = None if a.no_plot else pyplot()
    if plt is not None:
        plot(plt, out, a.out + ".png", command, a.label)
    for name, r in out["runs"].items():
        t = r["time_to_accurate_s"]
        print(f"[fig_accuracy_curves] {name}: " + (
            f"accurate on all {len(r['tasks'])} tasks after {t:.0f} s (iteration {r['iteration_to_accurate']}, "
            f"{r['episodes_to_accurate']} episodes)" if t is not None else
            f"never accurate on all {len(r['tasks'])} tasks (best minimum {r['accurate_rate']} "
            f"{max(r['curve']['min_accurate'], default=float('nan')):.2f} over {r['evaluations']} evaluations)"))
    print(f"[fig_accuracy_curves] wrote {a.out}.json in {time.time() - t0:.1f} s")
    return out


def plot(plt, out: dict, path: str, command: str, label: str) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharey="row")
    styles = ["-", "--", ":", "-.", (0, (5, 1, 1, 1)), (0, (1, 3))]
    task_style, task_handles = {}, {}  # one line style per task name, the same in every run
    for r in out["runs"].values():
        for t in r["curve"]["accurate"]:
            task_style.setdefault(t, styles[len(task_style) % len(styles)])
    for k, (name, r) in enumerate(out["runs"].items()):
        c = f"C{k}"
        s = r["curve"]
        xs = (np.array(s["elapsed_s"], float) / 60.0, np.array(s["episodes"], float))
        hit = (r["time_to_accurate_s"], r["episodes_to_accurate"])
        for col, x in enumerate(xs):
            ax = axes[0, col]
            for t, y in s["accurate"].items():
                ax.plot(x, y, color=c, ls=task_style[t], lw=0.9, alpha=0.55)
                task_handles.setdefault(t + ("" if t in r["tasks"] else " (extra)"), task_style[t])
            ax.plot(x, s["min_accurate"], color=c, lw=2.2, marker="o", ms=3,
                    label=f"{name}: min over {len(r['tasks'])} tasks ({r['accurate_rate']})")
            if r["controller_accurate"] is not None:
                ax.axhline(min(r["controller_accurate"][t] for t in r["tasks"]), color=c, ls="--", lw=1,
                           label=f"{name}: controller alone, min" if col == 0 else None)
            axes[1, col].plot(x, s["pooled_return"], color=c, lw=1.8, marker="o", ms=3, label=f"{name}: policy")
            axes[1, col].axhline(r["controller_return"], color=c, ls="--", lw=1, label=f"{name}: controller alone")
            if hit[col] is not None:
                v = hit[col] / 60.0 if col == 0 else hit[col]
                for row in (0, 1):
                    axes[row, col].axvline(v, color=c, ls=":", lw=1.2)
    for col, xl in enumerate(("wall time from start, compile and evaluations included [min]", "training episodes")):
        axes[0, col].axhline(ttt.ACCURATE_JUMP_RATE, color="k", lw=0.8, ls="--")
        axes[1, col].set_xlabel(xl)
    axes[0, 0].set_ylabel("accurate-landing rate")
    axes[1, 0].set_ylabel("pooled Table-1 episode return")
    axes[0, 0].set_ylim(-0.03, 1.03)
    axes[0, 0].legend(fontsize=7, loc="lower right")
    if task_handles:
        axes[0, 1].legend([plt.Line2D([], [], color="0.3", ls=ls, lw=0.9) for ls in task_handles.values()],
                          list(task_handles), fontsize=7, loc="lower right", title="per task", title_fontsize=7)
    axes[1, 0].legend(fontsize=7)
    times = "; ".join(f"{n}: " + ("never" if r["time_to_accurate_s"] is None else f"{r['time_to_accurate_s']:.0f} s")
                      for n, r in out["runs"].items())
    save_figure(fig, path, command, label or "accuracy curves",
                title=f"Learning curves of accuracy (dotted: accurate on all Table-1 tasks; {times})", bottom=0.05)


if __name__ == "__main__":
    main()
