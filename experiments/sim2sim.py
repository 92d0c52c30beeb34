"""Sim2sim table (issue 7): Table 1 tasks under MJX and native MuJoCo, each with the scene's and an accurate solver.

    python experiments/sim2sim.py --trials 40                                   # controller alone, CPU
    python experiments/sim2sim.py --checkpoint runs/res_s0 --trials 100 --physics mjx mjx_accurate   # on the GPU

Runs `python -m mjx_jump.sim2sim` (see its --help for the physics settings) into experiments/results/sim2sim/
(sim2sim.json, sim2sim.md) and writes experiments/results/sim2sim.md: that table with the command, the device of
each column and --note text at the top. Extra arguments are passed through to the CLI.
"""
from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from mjx_jump import sim2sim  # noqa: E402

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=os.path.join(RESULTS, "sim2sim"), help="CLI output directory")
    p.add_argument("--markdown", default=os.path.join(RESULTS, "sim2sim.md"), help="the table with notes")
    p.add_argument("--note", action="append", default=[], help="a line for the top of the Markdown (repeatable)")
    a, rest = p.parse_known_args(argv)
    report = sim2sim.main([*rest, "--out", a.out])
    md = sim2sim.to_markdown(report)
    notes = [f"> {n}" for n in a.note]
    head = [f"Made by `python experiments/sim2sim.py {' '.join(argv if argv is not None else sys.argv[1:])}` "
            f"(raw results: `{os.path.relpath(a.out, os.path.dirname(os.path.dirname(RESULTS)))}/sim2sim.json`).", ""]
    with open(a.markdown, "w") as f:
        f.write(md.split("\n", 1)[0] + "\n\n" + "\n".join(head + notes + ([""] if notes else []))
                + md.split("\n", 1)[1])
    print(f"wrote {a.markdown}")


if __name__ == "__main__":
    main()
