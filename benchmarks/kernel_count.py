"""Kernel launches and while-loop trips per env step, counted in the compiled (optimised) HLO of one batched step.

Usage:  python benchmarks/kernel_count.py --envs 4096 [--what raw stack env] [--set wbc.qp_iterations=12 ...]
            [--out benchmarks/results/kernels.json]

Why: at <= 4096 envs the GPU step time of the stack barely grows with the batch (it is latency-bound), so what it
costs is the number of kernels XLA launches per step and the while-loop trips (on the GPU each trip of a while
loop evaluates its condition on the device and copies the predicate to the host before the next trip, unless the
loop is captured in a command buffer). This script compiles the step for the current backend, walks the HLO
module from ENTRY through while bodies/conditions (weighted by XLA's known trip counts), conditionals (the most
expensive branch) and calls, and counts every instruction that becomes a kernel or a library call (fusions,
custom calls, copies, unfused ops); parameters, constants, tuples, get-tuple-element and bitcasts launch nothing.
Divide a measured step time by the count to get the time per launch. On the CPU the count describes the CPU
program (XLA fuses differently there); the GPU count is the one that explains GPU times.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time

import jax

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.dirname(HERE), HERE]
import throughput  # noqa: E402

from mjx_jump.env import make_env  # noqa: E402
from mjx_jump.stack import Stack  # noqa: E402

FREE = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast", "after-all", "partition-id",
        "replica-id", "opt-barrier", "add-dependency"}
_HEADER = re.compile(r"^(ENTRY\s+)?%?([\w.\-]+)\s.*\{\s*$")
_TRIP = re.compile(r'"known_trip_count":\{"n":"(\d+)"\}')
_OP_NAME = re.compile(r'op_name="([^"]*)"')
_WRAPPED = re.compile(r"^[\w]+\((.+)\)$")
# The stack's stages, as jax.named_scope names in mjx_jump/stack.py and mjx_jump/wbc.py (they reach the HLO
# metadata's op_name); a launch is attributed to the innermost one on its op_name path, else to "other".
STAGES = ("physics_sense", "kalman_filter", "wbc_plan", "qp_solve", "motors", "physics_advance")


def stage_of(line: str) -> str:
    """The stage an HLO instruction line belongs to, from its metadata op_name (innermost stage scope)."""
    m = _OP_NAME.search(line)
    if not m:
        return "other"
    for p in reversed(m.group(1).split("/")):
        while (w := _WRAPPED.match(p)) is not None:  # transformed scopes print as e.g. vmap(kalman_filter)
            p = w.group(1)
        if p in STAGES:
            return p
    return "other"


def _opcode(line: str) -> str | None:
    """`%x = TYPE opcode(...)` -> opcode (TYPE may be a parenthesised tuple)."""
    if " = " not in line:
        return None
    rest = line.split(" = ", 1)[1].lstrip()
    if rest.startswith("("):  # tuple type: skip the balanced parentheses
        depth = 0
        for i, ch in enumerate(rest):
            depth += ch == "("
            depth -= ch == ")"
            if depth == 0:
                rest = rest[i + 1:].lstrip()
                break
    else:
        rest = rest.split(" ", 1)[1] if " " in rest else ""
    m = re.match(r"([a-z][\w\-]*)\(", rest)
    return m.group(1) if m else None


def parse_module(text: str) -> tuple[dict[str, list[str]], str]:
    """HLO text -> ({computation name: instruction lines}, entry name)."""
    comps, entry, cur = {}, None, None
    for raw in text.splitlines():
        line = raw.strip()
        if cur is None:
            m = _HEADER.match(line)
            if m and not line.startswith("HloModule"):
                cur = m.group(2)
                comps[cur] = []
                if m.group(1):
                    entry = cur
            continue
        if line == "}":
            cur = None
            continue
        comps[cur].append(line)
    if entry is None:
        raise ValueError("no ENTRY computation in the HLO text")
    return comps, entry


def _called(line: str, key: str) -> list[str]:
    m = re.search(key + r"=\{?([%\w.\-, ]+)\}?", line)
    return [c.strip().lstrip("%") for c in m.group(1).split(",")] if m else []


def count(comps: dict[str, list[str]], name: str, memo=None) -> dict:
    """{'launches', 'while_trips', 'by_opcode', 'by_stage'} of one execution of computation `name`."""
    memo = {} if memo is None else memo
    if name in memo:
        return memo[name]
    out = {"launches": 0.0, "while_trips": 0.0, "by_opcode": {}, "by_stage": {}}

    def add(sub: dict, w: float = 1.0):
        out["launches"] += w * sub["launches"]
        out["while_trips"] += w * sub["while_trips"]
        for key in ("by_opcode", "by_stage"):
            for k, v in sub[key].items():
                out[key][k] = out[key].get(k, 0.0) + w * v

    def launch(op: str, line: str):
        out["launches"] += 1
        out["by_opcode"][op] = out["by_opcode"].get(op, 0.0) + 1
        st = stage_of(line)
        out["by_stage"][st] = out["by_stage"].get(st, 0.0) + 1

    for line in comps.get(name, []):
        op = _opcode(line)
        if op is None or op in FREE:
            continue
        if op == "while":
            trips = _TRIP.search(line)
            n = float(trips.group(1)) if trips else 1.0
            body = _called(line, "body")
            cond = _called(line, "condition")
            for c in body:
                add(count(comps, c, memo), n)
            for c in cond:
                add(count(comps, c, memo), n + 1)
            out["while_trips"] += n
        elif op == "conditional":
            branches = _called(line, "branch_computations") or (_called(line, "true_computation")
                                                              + _called(line, "false_computation"))
            subs = [count(comps, c, memo) for c in branches]
            if subs:
                add(max(subs, key=lambda s: s["launches"]))
            launch("conditional", line)
        elif op == "call":
            for c in _called(line, "to_apply"):
                add(count(comps, c, memo))
        else:
            launch(op, line)
    memo[name] = out
    return out


def count_hlo(text: str) -> dict:
    comps, entry = parse_module(text)
    return count(comps, entry)


def build(what: str, stack_cfg, n: int):
    """(jitted batched one-step function, example batched input) for `what`: benchmarks/throughput.py's programs
    (raw physics under its PD servo, the stack standing, the jumping env under the policy) with one step per
    call, so the counted program is the timed one."""
    if what == "env":
        env = make_env("residual", stack=stack_cfg)
        return throughput.make_env_step(env, 1), throughput.env_states(env, n)
    stack = Stack(stack_cfg)
    states = throughput.stack_states(stack, n)
    if what == "raw":
        return throughput.make_raw(stack, 1), states.data
    return throughput.make_full(stack, 1), states


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, default=4096)
    p.add_argument("--what", choices=["env", "stack", "raw"], nargs="+", default=["raw", "stack", "env"])
    p.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="stack config overrides (dotted), e.g. wbc.qp_iterations=12")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    if a.envs < 1:
        p.error("--envs must be >= 1")
    stack_cfg, ov = throughput.stack_config(p, a.overrides)
    dev = jax.devices()[0]
    res = {"device": dev.device_kind, "platform": dev.platform, "jax": jax.__version__,
           "date": time.strftime("%Y-%m-%d"), "envs": a.envs, "overrides": ov,
           "xla_flags": os.environ.get("XLA_FLAGS", ""),
           "command": "python benchmarks/kernel_count.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "counts": {}}
    for what in a.what:
        fn, x = build(what, stack_cfg, a.envs)
        t0 = time.perf_counter()
        text = fn.lower(x).compile().as_text()
        c = count_hlo(text)
        top = sorted(c["by_opcode"].items(), key=lambda kv: -kv[1])[:8]
        res["counts"][what] = {**c, "compile_s": time.perf_counter() - t0}
        print(f"[kernels] {dev.device_kind} {what} x{a.envs}: {c['launches']:.0f} launches/step, "
              f"{c['while_trips']:.0f} while trips/step; top: " + ", ".join(f"{k} {v:.0f}" for k, v in top),
              flush=True)
        print("[kernels]   by stage: " + ", ".join(f"{k} {c['by_stage'].get(k, 0.0):.0f}" for k in STAGES + ("other",)),
              flush=True)
    if a.out:
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        with open(a.out, "w") as f:
            json.dump(res, f, indent=1)
    return res


if __name__ == "__main__":
    main()
