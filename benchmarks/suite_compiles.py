"""Where the test suite's time goes: the compile log of `MJX_JUMP_COMPILE_LOG=DIR pytest ...` (tests/conftest.py)
summed per test file, per test and per compiled function.

    MJX_JUMP_COMPILE_LOG=/tmp/clog python -m pytest -q -n 2 --dist loadfile
    python benchmarks/suite_compiles.py /tmp/clog [--top 30]

Trace and lowering are Python-side (once per new jit or shape); backend compile is XLA's (a persistent-cache hit
counts its read time only)."""
from __future__ import annotations

import argparse
import collections
import glob
import json
import os


def load(log_dir):
    rows = []
    for path in sorted(glob.glob(os.path.join(log_dir, "*.jsonl"))):
        with open(path) as f:
            rows += [json.loads(line) for line in f if line.strip()]
    return rows


def summarise(rows, top=30):
    by_file, by_test, by_fun = (collections.defaultdict(collections.Counter) for _ in range(3))
    for r in rows:
        test = r["test"] or "(collection)"
        by_file[test.split("::")[0]][r["event"]] += r["s"]
        by_test[test][r["event"]] += r["s"]
        by_fun[(test.split("::")[0], r["fun"])][r["event"]] += r["s"]
    events = ("jaxpr_trace_duration", "jaxpr_to_mlir_module_duration", "backend_compile_duration")
    lines = []
    for title, table in (("per file", by_file), ("per test", by_test), ("per file and function", by_fun)):
        lines.append(f"## {title}: trace / lower / compile / total s")
        for key, c in sorted(table.items(), key=lambda kv: -sum(kv[1].values()))[:top]:
            name = key if isinstance(key, str) else f"{key[0]} {key[1]}"
            lines.append(" ".join(f"{c[e]:7.1f}" for e in events) + f" {sum(c.values()):7.1f}  {name}")
    total = collections.Counter()
    for c in by_file.values():
        total.update(c)
    lines.append("total: " + ", ".join(f"{e.split('_')[1]} {total[e]:.0f} s" for e in events))
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log_dir")
    p.add_argument("--top", type=int, default=30)
    a = p.parse_args(argv)
    print(summarise(load(a.log_dir), a.top))


if __name__ == "__main__":
    main()
