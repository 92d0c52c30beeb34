"""Where the continuous protocol's falls come from: the per-jump fall probability by the jump's target, from the fall
traces of experiments/continuous_falls.py.

    python experiments/continuous_falls.py --trials 48 --seed 0 --out /tmp/cf_s0      # one trace per seed
    python experiments/hazard_map.py /tmp/cf_s0 /tmp/cf_s1 /tmp/cf_s2 --out /tmp/hazard

A jump is attempted if every jump before it in its trial succeeded; it falls if the trial terminates between its own
cycle's start (its stance) and the next cycle's start (the next jump's stance), i.e. on the gait clock's cycle the
trace's fall names (a fall in the final stance after the last jump counts against the last jump, as versatility.py's
success does). Per attempted jump: its target in the heading frame at its cycle's start (distance, direction
counter-clockwise from the heading, |yaw|), and the previous jump's target and the speed it touched down with (the
first foot down after its flight; continuous_falls.landings). The first jump of a trial starts from rest.

Tables: the fall probability by distance (0-0.33 / 0.33-0.66 / 0.66-1 m), direction (|direction| forward < 22.5,
diagonal-forward < 67.5, sideways < 112.5, diagonal-back < 157.5, back) and |yaw| (< 30 / 30-60 / > 60 deg), each
alone and crossed, with counts and each bin's share of all falls. Prediction: the rank AUC of single features, and
the held-out log-likelihood (folds by trial) of logistic models on the current target, the previous landing, and
both, over the jumps that have a previous landing. The falls' kinds (fall_kind) and the same crossed tables with
each fall blamed on the jump that caused it ("caused": a landing fall on the jump that landed).

Writes OUT/hazard_map.json (default runs/hazard_map) and prints the tables as markdown.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402

SCRIPT = "hazard_map.py"
DIST_EDGES = (0.0, 0.33, 0.66, math.inf)
DIST_NAMES = ("0-0.33", "0.33-0.66", "0.66-1")
DIR_EDGES = (0.0, 22.5, 67.5, 112.5, 157.5, math.inf)
DIR_NAMES = ("forward", "diag-fwd", "sideways", "diag-back", "back")
YAW_EDGES = (0.0, 30.0, 60.0, math.inf)
YAW_NAMES = ("<30", "30-60", ">60")


def _bin(x: float, edges, names) -> str:
    for lo, hi, n in zip(edges[:-1], edges[1:], names):
        if lo <= x < hi:
            return n
    return names[-1]


def abs_direction(task: dict) -> float:
    """|direction| in [0, 180] deg from the heading (left and right alike); an in-place jump counts as forward."""
    d = task["direction_deg"]
    return 0.0 if d is None else abs((d + 180.0) % 360.0 - 180.0)


def fall_kind(fall: dict) -> str:
    """"flight" (in the jump's own scheduled flight, an early touch-down's landing included), "push" (in the stance,
    at rest on four feet late in it: the push crouch) or "landing" (in the stance, still moving after the previous
    jump's touch-down)."""
    if fall["scheduled_phase"] == "flight":
        return "flight"
    v = fall.get("v_along_at_fall")
    if fall["cycle"] == 0 or (fall["feet_down"] == 4 and abs(v or 0.0) < 0.3 and fall["step_in_phase"] > 100):
        return "push"
    return "landing"


def jump_rows(report: dict, seed) -> list[dict]:
    """One row per attempted jump of a continuous_falls.json report (module docstring). `caused` blames a landing
    fall on the jump that landed (the previous one) and a push or flight fall on the jump itself."""
    rows = []
    for t in report["trials"]:
        tasks, fall = t["tasks"], t["fall"]
        n = len(tasks)
        fell_at = None if fall is None else min(int(fall["cycle"]), n - 1)
        kind = None if fall is None else fall_kind(fall)
        blamed = None if fall is None else (fell_at - 1 if kind == "landing" and fell_at > 0 else fell_at)
        last = n - 1 if fell_at is None else fell_at
        lands = {d["jump"]: d for d in t["landings"]}
        for j in range(last + 1):
            task, prev = tasks[j], tasks[j - 1] if j > 0 else None
            pl = lands.get(j - 1)
            row = {"seed": seed, "trial": t["trial"], "jump": j, "fell": fell_at == j,
                   "fall_kind": kind if fell_at == j else None, "caused": blamed == j,
                   "distance": task["distance_m"], "direction": task["direction_deg"],
                   "abs_direction": abs_direction(task), "abs_yaw": abs(task["yaw_deg"]),
                   "prev_distance": None if prev is None else prev["distance_m"],
                   "prev_abs_yaw": None if prev is None else abs(prev["yaw_deg"]),
                   "prev_abs_direction": None if prev is None else abs_direction(prev),
                   "prev_speed": None if pl is None else pl["speed"],
                   "prev_margin": None if pl is None else pl["margin"],
                   "prev_roll": None if pl is None else abs(pl["roll"])}
            if pl is not None and task["direction_deg"] is not None and task["distance_m"] > 1e-6:
                # the landing velocity's angle to this jump's direction (both in nearly the same heading frame)
                v = pl["v_heading"]
                a = math.degrees(math.atan2(v[1], v[0])) - task["direction_deg"]
                row["prev_turn_deg"] = abs((a + 180.0) % 360.0 - 180.0)
            else:
                row["prev_turn_deg"] = None
            row["dist_bin"] = _bin(row["distance"], DIST_EDGES, DIST_NAMES)
            row["dir_bin"] = _bin(row["abs_direction"], DIR_EDGES, DIR_NAMES)
            row["yaw_bin"] = _bin(row["abs_yaw"], YAW_EDGES, YAW_NAMES)
            rows.append(row)
    return rows


def table(rows: list[dict], keys: tuple[str, ...], names: tuple[tuple[str, ...], ...], outcome: str = "fell"
          ) -> list[dict]:
    falls = sum(r[outcome] for r in rows)
    out = []
    for combo in itertools.product(*names):
        m = [r for r in rows if all(r[k] == c for k, c in zip(keys, combo))]
        f = sum(r[outcome] for r in m)
        out.append({"bin": combo, "jumps": len(m), "falls": f, "p_fall": f / len(m) if m else None,
                    "share_of_falls": f / falls if falls else None})
    return out


def auc(score: np.ndarray, y: np.ndarray) -> float:
    """P(score of a fall > score of a non-fall), ties half (Mann-Whitney)."""
    pos, neg = score[y], score[~y]
    if pos.size == 0 or neg.size == 0:
        return float("nan")
    gt = (pos[:, None] > neg[None, :]).mean()
    eq = (pos[:, None] == neg[None, :]).mean()
    return float(gt + 0.5 * eq)


def fit_logistic(X: np.ndarray, y: np.ndarray, l2: float = 1e-2, iters: int = 50) -> np.ndarray:
    """Newton's method on the L2-penalised log-likelihood; X has its intercept column."""
    w = np.zeros(X.shape[1])
    reg = l2 * np.eye(X.shape[1])
    reg[0, 0] = 0.0
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-X @ w))
        g = X.T @ (p - y) + reg @ w
        H = X.T @ (X * (p * (1 - p))[:, None]) + reg + 1e-9 * np.eye(X.shape[1])
        step = np.linalg.solve(H, g)
        w -= step
        if np.max(np.abs(step)) < 1e-8:
            break
    return w


def heldout_loglik(X: np.ndarray, y: np.ndarray, groups: np.ndarray, folds: int = 6) -> tuple[float, float]:
    """Mean held-out log-likelihood per jump and the held-out AUC, folds by trial (a trial's jumps stay together)."""
    X = np.column_stack([np.ones(len(X)), (X - X.mean(0)) / np.maximum(X.std(0), 1e-9)])
    ug = np.unique(groups)
    fold_of = {g: i % folds for i, g in enumerate(np.random.default_rng(0).permutation(ug))}
    f = np.array([fold_of[g] for g in groups])
    ll, pred = np.zeros(len(y)), np.zeros(len(y))
    for k in range(folds):
        tr, te = f != k, f == k
        w = fit_logistic(X[tr], y[tr].astype(float))
        p = np.clip(1.0 / (1.0 + np.exp(-X[te] @ w)), 1e-6, 1 - 1e-6)
        ll[te] = np.where(y[te], np.log(p), np.log(1 - p))
        pred[te] = p
    return float(ll.mean()), auc(pred, y)


def _md_table(title: str, rows: list[dict], header: str) -> str:
    lines = [f"**{title}**", "", f"| {header} | jumps | falls | P(fall) | share of falls |", "|---|---:|---:|---:|---:|"]
    for r in rows:
        p = "–" if r["p_fall"] is None else f"{100 * r['p_fall']:.1f} %"
        s = "–" if r["share_of_falls"] is None else f"{100 * r['share_of_falls']:.1f} %"
        lines.append(f"| {' / '.join(r['bin'])} | {r['jumps']} | {r['falls']} | {p} | {s} |")
    return "\n".join(lines)


def prediction(rows: list[dict]) -> dict:
    """Single-feature AUCs and held-out logistic fits over the attempted jumps with a previous landing."""
    m = [r for r in rows if r["prev_speed"] is not None]
    y = np.array([r["fell"] for r in m])
    g = np.array([f"{r['seed']}/{r['trial']}" for r in m])

    def col(k, default=0.0):
        return np.array([default if r[k] is None else r[k] for r in m], float)

    sideways = np.abs(np.sin(np.radians(col("abs_direction"))))
    feats = {"distance": col("distance"), "abs_yaw": col("abs_yaw"), "sideways |sin dir|": sideways,
             "distance x (|sin dir| + |yaw|/90)": col("distance") * (sideways + col("abs_yaw") / 90.0),
             "prev_speed": col("prev_speed"), "prev_margin (negated)": -col("prev_margin"),
             "prev_roll": col("prev_roll"), "prev_distance": col("prev_distance"),
             "prev_abs_yaw": col("prev_abs_yaw"), "prev_turn_deg": col("prev_turn_deg")}
    single = {k: auc(v, y) for k, v in feats.items()}
    cur = np.column_stack([col("distance"), col("abs_yaw"), sideways, np.cos(np.radians(col("abs_direction"))),
                           col("distance") * col("abs_yaw"), col("distance") * sideways])
    prev = np.column_stack([col("prev_speed"), col("prev_margin"), col("prev_roll")])
    prev_speed = col("prev_speed")[:, None]
    p0 = y.mean()
    models = {"base rate": (float(p0 * np.log(p0) + (1 - p0) * np.log(1 - p0)), 0.5),
              "current target (6 terms)": heldout_loglik(cur, y, g),
              "previous landing speed": heldout_loglik(prev_speed, y, g),
              "previous landing (speed, margin, roll)": heldout_loglik(prev, y, g),
              "current target + previous landing": heldout_loglik(np.column_stack([cur, prev]), y, g)}
    return {"jumps": len(m), "falls": int(y.sum()), "single_feature_auc": single,
            "models_heldout": {k: {"loglik_per_jump": v[0], "auc": v[1]} for k, v in models.items()}}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog=f"python experiments/{SCRIPT}", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("traces", nargs="+", help="continuous_falls.py output folders (or their JSON files)")
    p.add_argument("--out", default=os.path.join("runs", "hazard_map"))
    args = p.parse_args(argv)
    rows = []
    for k, path in enumerate(args.traces):
        f = os.path.join(path, "continuous_falls.json") if os.path.isdir(path) else path
        with open(f) as fh:
            rep = json.load(fh)
        rows += jump_rows(rep, k)
    tables = {
        "distance": table(rows, ("dist_bin",), (DIST_NAMES,)),
        "direction": table(rows, ("dir_bin",), (DIR_NAMES,)),
        "abs_yaw": table(rows, ("yaw_bin",), (YAW_NAMES,)),
        "distance x abs_yaw": table(rows, ("dist_bin", "yaw_bin"), (DIST_NAMES, YAW_NAMES)),
        "distance x direction": table(rows, ("dist_bin", "dir_bin"), (DIST_NAMES, DIR_NAMES)),
        "distance x direction x abs_yaw": table(rows, ("dist_bin", "dir_bin", "yaw_bin"),
                                                (DIST_NAMES, DIR_NAMES, YAW_NAMES)),
    }
    spd = [r for r in rows if r["prev_speed"] is not None]
    speed_edges = (0.0, 0.4, 0.7, 1.0, 1.2, math.inf)
    speed_names = ("<0.4", "0.4-0.7", "0.7-1.0", "1.0-1.2", ">1.2")
    for r in spd:
        r["speed_bin"] = _bin(r["prev_speed"], speed_edges, speed_names)
    tables["previous landing speed (m/s)"] = table(spd, ("speed_bin",), (speed_names,))
    # the same blamed on the jump that caused it (a landing fall on the jump that landed)
    tables["caused: distance x abs_yaw"] = table(rows, ("dist_bin", "yaw_bin"), (DIST_NAMES, YAW_NAMES), "caused")
    tables["caused: distance x direction"] = table(rows, ("dist_bin", "dir_bin"), (DIST_NAMES, DIR_NAMES), "caused")
    kinds = {k: sum(r["fall_kind"] == k for r in rows) for k in ("push", "landing", "flight")}
    first = [r for r in rows if r["jump"] == 0]
    report = {"command": T.command_line(SCRIPT, argv), "traces": args.traces, "jumps_attempted": len(rows),
              "falls": int(sum(r["fell"] for r in rows)), "first_jump": {"jumps": len(first),
                                                                         "falls": int(sum(r["fell"] for r in first))},
              "fall_kinds": kinds, "tables": tables, "prediction": prediction(rows), "rows": rows}
    os.makedirs(args.out, exist_ok=True)
    T.write_json(os.path.join(args.out, "hazard_map.json"), report)
    print(f"{report['falls']} falls of {report['jumps_attempted']} attempted jumps; kinds {kinds}")
    for name, tb in tables.items():
        print(_md_table(name, tb, name), end="\n\n")
    pr = report["prediction"]
    print(f"prediction over {pr['jumps']} jumps with a previous landing ({pr['falls']} falls)")
    for k, v in pr["single_feature_auc"].items():
        print(f"  AUC {k}: {v:.3f}")
    for k, v in pr["models_heldout"].items():
        print(f"  held-out {k}: log-lik/jump {v['loglik_per_jump']:.4f}, AUC {v['auc']:.3f}")
    return report


if __name__ == "__main__":
    main()
