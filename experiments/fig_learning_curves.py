"""Learning curves (paper Fig. learning_curves): mean +- 1 std over seeds of the ARS return against training episodes.

    python experiments/fig_learning_curves.py --runs residual=runs/residual_s0,runs/residual_s1,runs/residual_s2 \
        policy_only=runs/policy_only_s0,... e2e=runs/e2e_s0,... [--controller-only RETURN]

Each run is a `python -m mjx_jump.train --out DIR` directory; its progress.csv gives, per iteration, the
cumulative episode count (iteration x episodes per iteration) and the mean return of the iteration's perturbed
rollouts (`return_mean`) and of the unperturbed policy (`return_center`, the curve plotted: it is the policy being
learnt). Seeds of one method are aligned on a common episode grid (linear interpolation, no extrapolation past
the shortest run). The controller-only line is a constant: its mean return on the training episodes, from `--controller-only`
(e.g. the mean `return_center` of the residual runs' first iteration, whose centre policy is the zero residual).

Data efficiency (computed, not eyeballed): E2E's final return R* = the mean over seeds of E2E's last point;
ratio = (episodes the residual needs until its seed-mean curve first reaches R*) / (episodes E2E used to reach
its own final point). < 1 means the residual is more sample-efficient. None when the residual never reaches R*.
Writes PNG + JSON (command on top) under experiments/results/.
"""
from __future__ import annotations

import argparse
import csv
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments.trajectories import command_line, pyplot, save_figure, write_json  # noqa: E402

METHODS = ("residual", "policy_only", "e2e")
LABELS = {"residual": "controller + policy (ours)", "policy_only": "policy only", "e2e": "end-to-end"}


def read_run(path: str, column: str = "return_center") -> tuple[np.ndarray, np.ndarray]:
    """(cumulative training episodes, return) per iteration of one training run."""
    f = os.path.join(path, "progress.csv")
    if not os.path.exists(f):
        raise SystemExit(f"--runs: {path!r} has no progress.csv (is it a `python -m mjx_jump.train --out` directory?)")
    with open(f, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get(column, "") not in ("", None)]
    if not rows:
        raise SystemExit(f"--runs: {f} has no rows with a {column!r} value")
    it = np.array([int(r["iteration"]) for r in rows], float)
    eps = np.array([float(r["episodes"]) for r in rows], float)
    return np.cumsum(eps) if np.all(np.diff(it) == 1) else it * eps, np.array([float(r[column]) for r in rows])


def aggregate(runs: list[tuple[np.ndarray, np.ndarray]], points: int = 200) -> dict:
    """Seed mean/std on a common episode grid up to the shortest run."""
    end = min(x[-1] for x, _ in runs)
    start = max(x[0] for x, _ in runs)
    grid = np.linspace(start, end, points) if end > start else np.array([end])
    ys = np.stack([np.interp(grid, x, y) for x, y in runs])
    return {"episodes": grid, "mean": ys.mean(0), "std": ys.std(0), "seeds": len(runs),
            "final_mean": float(np.mean([y[-1] for _, y in runs])),
            "final_episodes": float(np.mean([x[-1] for x, _ in runs]))}


def data_efficiency(residual: dict, e2e: dict) -> dict:
    target = e2e["final_mean"]
    hit = np.nonzero(residual["mean"] >= target)[0]
    need = float(residual["episodes"][hit[0]]) if hit.size else None
    return {"e2e_final_return": target, "e2e_episodes": e2e["final_episodes"], "residual_episodes_to_reach": need,
            "ratio": None if need is None else need / e2e["final_episodes"]}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", nargs="+", required=True, metavar="METHOD=DIR[,DIR...]",
                   help=f"training runs per method ({', '.join(METHODS)}), seeds comma-separated")
    p.add_argument("--controller-only", type=float, default=None, metavar="RETURN",
                   help="mean episode return of the controller alone (a horizontal line)")
    p.add_argument("--column", default="return_center", choices=["return_center", "return_mean", "return_max"])
    p.add_argument("--label", default="", help="provenance label in the title (e.g. 'one H100, 2026-12-13')")
    p.add_argument("--out", default=os.path.join("experiments", "results", "fig_learning_curves"))
    p.add_argument("--no-plot", action="store_true")
    a = p.parse_args(argv)
    t0 = time.time()
    groups: dict[str, list[str]] = {}
    for item in a.runs:
        method, eq, dirs = item.partition("=")
        if not eq or method not in METHODS or not dirs:
            raise SystemExit(f"--runs {item!r}: expected METHOD=DIR[,DIR...] with METHOD in {METHODS}")
        groups.setdefault(method, []).extend(d for d in dirs.split(",") if d)
    curves = {m: aggregate([read_run(d, a.column) for d in ds]) for m, ds in groups.items()}
    command = command_line("fig_learning_curves.py", argv)
    out = {"command": command, "label": a.label, "column": a.column, "date": time.strftime("%Y-%m-%d"),
           "runs": groups, "controller_only_return": a.controller_only,
           "curves": {m: {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in c.items()}
                      for m, c in curves.items()}}
    if "residual" in curves and "e2e" in curves:
        out["data_efficiency"] = data_efficiency(curves["residual"], curves["e2e"])
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    write_json(a.out + ".json", out)
    plt = None if a.no_plot else pyplot()
    if plt is not None:
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        for m, c in curves.items():
            ax.plot(c["episodes"], c["mean"], label=f"{LABELS[m]} ({c['seeds']} seeds)")
            ax.fill_between(c["episodes"], c["mean"] - c["std"], c["mean"] + c["std"], alpha=0.25)
        if a.controller_only is not None:
            ax.axhline(a.controller_only, color="k", ls="--", lw=1, label="controller only")
        ax.set_xlabel("training episodes")
        ax.set_ylabel(f"episode return ({a.column})")
        ax.legend(fontsize=8)
        save_figure(fig, a.out + ".png", command, a.label or "learning curves",
                    title="Learning curves (paper Fig. learning_curves)", bottom=0.1)
    print(f"[fig_learning_curves] wrote {a.out}.json in {time.time() - t0:.1f} s"
          + (f"; data efficiency {out['data_efficiency']}" if "data_efficiency" in out else ""))
    return out


if __name__ == "__main__":
    main()
