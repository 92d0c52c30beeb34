"""Robustness table of issue 7 (domain randomisation): experiments/results/robustness.md and robustness.json.

    python experiments/robustness.py --checkpoint runs/res_s0              # the acceptance run (GPU, 100 trials)
    python experiments/robustness.py --trials 8                            # controller alone, interim (CPU)
    python experiments/robustness.py --checkpoint runs/res_s0 --randomize sweep --out runs/robustness_sweep

A thin front end of `python -m mjx_jump.evaluate --randomize ...` with this experiment's defaults: the paper's
Table 1 tasks, the `paper` conditions (nominal; friction 0.4-1.0, mass +-10 %, motor strength +-10 %, latency
0-10 ms, each alone and all together) and --out experiments/results. Any other evaluate flag passes through; the
files record the equivalent evaluate command, the device and the date at the top.
"""
from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from mjx_jump import evaluate  # noqa: E402

RESULTS = os.path.join("experiments", "results")
DEFAULTS = {"--tasks": list(evaluate.DEFAULT_TASKS), "--randomize": ["paper"], "--out": [RESULTS]}


def with_defaults(argv: list[str]) -> list[str]:
    """argv plus this experiment's defaults for the flags it does not set."""
    given = {a.split("=", 1)[0] for a in argv if a.startswith("--")}
    extra = []
    for flag, vals in DEFAULTS.items():
        if flag not in given:
            extra += [flag] + vals
    return list(argv) + extra


def main(argv=None):
    return evaluate.main(with_defaults(list(sys.argv[1:] if argv is None else argv)))


if __name__ == "__main__":
    main()
