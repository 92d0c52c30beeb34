"""The reward-landscape notebook's survey, run as a script (GPU), saved for the notebook to load.

    python experiments/landscape_survey.py [--size gpu] [--out experiments/results/landscape_gpu.npz]
    MJX_JUMP_NB_SIZE=gpu MJX_JUMP_NB_LOAD=experiments/results/landscape_gpu.npz \
        jupyter nbconvert --to notebook --execute --inplace notebooks/reward_landscape.ipynb

The notebook computes the same survey itself when MJX_JUMP_NB_LOAD is unset (mjx_jump.landscape.study); this
script exists so that a GPU machine without Jupyter can produce the committed outputs. Writes OUT (.npz, arrays
and metadata) and OUT with .json (roughness per preset, the command, device, revision, wall time).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402
from mjx_jump import landscape  # noqa: E402
from mjx_jump.reports import git_revision as _git_revision  # noqa: E402

SCRIPT = "landscape_survey.py"
PRESETS = ("residual", "policy_only", "e2e")


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", choices=sorted(landscape.SIZES), default="gpu")
    p.add_argument("--presets", nargs="+", default=list(PRESETS))
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                   help="EnvConfig overrides for every preset, e.g. stack.wbc.qp_impl=admm stack.wbc.qp_warm_start=True")
    p.add_argument("--out", default=os.path.join(T.RESULTS_DIR, "landscape_gpu.npz"))
    p.add_argument("--merge", nargs="+", default=None, metavar="NPZ",
                   help="instead of surveying, merge these outputs (one per preset, e.g. from separate processes on "
                        "the GPU) into --out, with their commands and wall times in its metadata")
    a = p.parse_args(argv)
    if a.merge:
        return merge(a.merge, a.out, argv)
    t0 = time.perf_counter()
    from mjx_jump.config import env_preset
    overrides = T.parse_sets(a.set, env_preset(a.presets[0]))
    res = landscape.study(a.presets, a.size, env_overrides=overrides)
    meta = {"command": T.command_line(SCRIPT, argv), "size": a.size, "device": T.device_label(),
            "date": time.strftime("%Y-%m-%d"), "git_revision": _git_revision(),
            "wall_s_including_compile": round(time.perf_counter() - t0, 1), "settings": landscape.SIZES[a.size],
            "env_overrides": {k: str(v) for k, v in overrides.items()}}
    return write(a.out, res, meta)


def write(out: str, res: dict, meta: dict) -> dict:
    """Save the study (.npz) and its summary (.json beside it: meta + roughness per preset); print the summary."""
    landscape.save_study(out, res, meta)
    summary = {**meta, "roughness": {k: {"center_return": float(r["lines"][:, len(r["alphas"]) // 2].mean()),
                                         "rough_1d": r["rough_1d"], "rough_2d": r["rough_2d"]}
                                     for k, r in res.items()}}
    T.write_json(os.path.splitext(out)[0] + ".json", summary)
    for k, r in summary["roughness"].items():
        lip = sum(x["lipschitz"] for x in r["rough_1d"]) / len(r["rough_1d"])
        print(f"[landscape] {k}: r(0) {r['center_return']:.0f}, mean 1-D Lipschitz {lip:.1f}, "
              f"2-D local maxima {r['rough_2d']['local_maxima']}", flush=True)
    print(f"[landscape] wrote {out} ({meta['wall_s_including_compile']} s)", flush=True)
    return summary


def merge(paths, out: str, argv=None) -> dict:
    """One study from several (disjoint presets, same size and settings): the merged metadata keeps each part's
    command, device, revision and wall time under "parts", and the wall time is their sum."""
    res, parts = {}, []
    for path in paths:
        r, m = landscape.load_study(path)
        if set(r) & set(res):
            raise SystemExit(f"--merge: preset(s) {sorted(set(r) & set(res))} appear twice (in {path})")
        if parts and (m["size"], m.get("settings")) != (parts[0]["size"], parts[0].get("settings")):
            raise SystemExit(f"--merge: {path} has size {m['size']!r} / settings {m.get('settings')}, the first part "
                             f"{parts[0]['size']!r} / {parts[0].get('settings')}")
        res.update(r)
        parts.append({k: v for k, v in m.items() if k != "presets"})
    first = parts[0]
    meta = {"command": T.command_line(SCRIPT, argv), "size": first["size"], "device": first["device"],
            "date": first["date"], "git_revision": first["git_revision"], "settings": first.get("settings"),
            "env_overrides": first.get("env_overrides"),
            "wall_s_including_compile": round(sum(p["wall_s_including_compile"] for p in parts), 1), "parts": parts}
    return write(out, res, meta)


if __name__ == "__main__":
    main()
