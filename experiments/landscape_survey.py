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
from mjx_jump.evaluate import _git_revision  # noqa: E402

SCRIPT = "landscape_survey.py"
PRESETS = ("residual", "policy_only", "e2e")


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", choices=sorted(landscape.SIZES), default="gpu")
    p.add_argument("--presets", nargs="+", default=list(PRESETS))
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                   help="EnvConfig overrides for every preset, e.g. stack.wbc.qp_impl=admm stack.wbc.qp_warm_start=True")
    p.add_argument("--out", default=os.path.join(T.RESULTS_DIR, "landscape_gpu.npz"))
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    from mjx_jump.config import env_preset
    overrides = T.parse_sets(a.set, env_preset(a.presets[0]))
    res = landscape.study(a.presets, a.size, env_overrides=overrides)
    meta = {"command": T.command_line(SCRIPT, argv), "size": a.size, "device": T.device_label(),
            "date": time.strftime("%Y-%m-%d"), "git_revision": _git_revision(),
            "wall_s_including_compile": round(time.perf_counter() - t0, 1), "settings": landscape.SIZES[a.size],
            "env_overrides": {k: str(v) for k, v in overrides.items()}}
    landscape.save_study(a.out, res, meta)
    summary = {**meta, "roughness": {k: {"center_return": float(r["lines"][:, len(r["alphas"]) // 2].mean()),
                                         "rough_1d": r["rough_1d"], "rough_2d": r["rough_2d"]}
                                     for k, r in res.items()}}
    T.write_json(os.path.splitext(a.out)[0] + ".json", summary)
    for k, r in summary["roughness"].items():
        lip = sum(x["lipschitz"] for x in r["rough_1d"]) / len(r["rough_1d"])
        print(f"[landscape] {k}: r(0) {r['center_return']:.0f}, mean 1-D Lipschitz {lip:.1f}, "
              f"2-D local maxima {r['rough_2d']['local_maxima']}", flush=True)
    print(f"[landscape] wrote {a.out} in {meta['wall_s_including_compile']} s", flush=True)
    return summary


if __name__ == "__main__":
    main()
