"""The WBC's QP alone: the XLA ADMM solver (jit(vmap(qp.solve impl="admm"))) against the same solver as one Pallas
kernel (impl="admm_kernel", mjx_jump.qp.kernel), on batches of the hard in-loop QPs.

Usage (GPU):  python benchmarks/qp_kernel_bench.py --batch 4096 16384 --blocks 1 2 4 8 --warps 1 4 \
                  --out benchmarks/results/qp_kernel.json
       (CPU smoke test, the kernel in Pallas's interpreter):  python benchmarks/qp_kernel_bench.py --batch 64 \
                  --blocks 4 --warps 4 --repeats 1

Problems: tests/data/qp_inloop_hard.npz (66 QPs the WBC met in the loop: lift-off, touch-down, partial contact,
stance, flight) tiled to each batch size, each from the warm start (x, y, rho) the loop gave it, as the WBC solves
them (WBCConfig's iterations; the polish named by --polish, wbc.QP_POLISH). Per variant: compile time (lower +
compile), the best of --repeats calls (blocked on), ms per call and microseconds per problem, its kernel count
(custom calls + fusions in the compiled HLO, a proxy for launches), and for the kernel the worst |x - x_xla|
(N) and the fraction of equal statuses against the XLA solver at the same polish. A variant that fails to
compile (e.g. a Triton resource limit at a large block) is recorded with its error and skipped.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
from mjx_jump import qp, wbc  # noqa: E402
from mjx_jump.config import WBCConfig  # noqa: E402

DATA = os.path.join(os.path.dirname(HERE), "tests", "data", "qp_inloop_hard.npz")
KEYS = ("P", "q", "A", "l", "u", "warm_x", "warm_y", "warm_rho")


def problems(n):
    rec = dict(np.load(DATA))
    idx = np.arange(n) % len(rec["q"])
    return [jnp.asarray(rec[k][idx], jnp.float32) for k in KEYS]


def solver(impl, options, iters):
    def one(P, q, A, l, u, wx, wy, wr):
        z = jnp.zeros((), P.dtype)
        ws = qp.QPSolution(x=wx, y=wy, prim_res=z, dual_res=z, status=jnp.zeros((), jnp.int32),
                           iterations=jnp.zeros((), jnp.int32), rho=wr)
        s = qp.solve(P, q, A, l, u, iters=iters, impl=impl, warm_start=ws, options=options)
        return s.x, s.y, s.status, s.rho
    return jax.jit(jax.vmap(one))


def measure(f, args, repeats):
    t0 = time.perf_counter()
    compiled = f.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    txt = compiled.as_text()
    kernels = txt.count("custom-call(") + txt.count(" fusion(")
    out = jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return out, {"compile_s": compile_s, "ms": 1e3 * min(times), "hlo_kernels": kernels}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, nargs="+", default=[4096, 16384])
    p.add_argument("--polish", nargs="+", default=["active_set", "none"], choices=["none", "active_set"])
    p.add_argument("--blocks", type=int, nargs="+", default=[4], help="kernel_block values (powers of two)")
    p.add_argument("--warps", type=int, nargs="+", default=[4], help="kernel_warps values (Triton num_warps)")
    p.add_argument("--matmul", nargs="+", default=["reduce"], choices=["reduce", "dot"],
                   help="QPOptions.matmul of the kernel (dot: 2-D Triton dots, only with block 1; others skipped)")
    p.add_argument("--unroll", choices=["auto", "loops", "both"], default="auto",
                   help="QPOptions.unroll of the kernel: auto (None: unrolled on an accelerator), loops (False), both")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    iters = WBCConfig().qp_iterations
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} ({dev.platform}), jax {jax.__version__}, {iters} ADMM iterations", flush=True)
    rows = []

    def save():
        if a.out:
            os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
            with open(a.out, "w") as f:
                json.dump({"device": dev.device_kind, "platform": dev.platform, "jax": jax.__version__,
                           "iters": iters, "rows": rows}, f, indent=1)

    unrolls = {"auto": [None], "loops": [False], "both": [None, False]}[a.unroll]
    for n in a.batch:
        args = problems(n)
        for polish in a.polish:
            base = wbc.QP_POLISH[polish]
            ref, r = measure(solver("admm", base, iters), args, a.repeats)
            row = {"batch": n, "polish": polish, "impl": "admm", **r}
            rows.append(row)
            print(f"{n:>6} {polish:>10} admm (XLA)                 {r['ms']:9.3f} ms  "
                  f"{1e3 * r['ms'] / n:8.3f} us/QP  compile {r['compile_s']:6.1f} s  kernels {r['hlo_kernels']}",
                  flush=True)
            save()
            for unroll in unrolls:
                for block in a.blocks:
                    for warps, matmul in ((w, mm) for w in a.warps for mm in a.matmul):
                        if matmul == "dot" and block != 1:
                            continue
                        o = dataclasses.replace(base, kernel_block=block, kernel_warps=warps, unroll=unroll,
                                                matmul=matmul)
                        name = f"admm_kernel b{block} w{warps} u{'auto' if unroll is None else 'loops'} {matmul}"
                        row = {"batch": n, "polish": polish, "impl": "admm_kernel", "block": block, "warps": warps,
                               "unroll": unroll, "matmul": matmul}
                        try:
                            out, r = measure(solver("admm_kernel", o, iters), args, a.repeats)
                        except Exception as e:  # noqa: BLE001 (a Triton resource limit, say: record, go on)
                            row["error"] = f"{type(e).__name__}: {str(e)[:400]}"
                            rows.append(row)
                            print(f"{n:>6} {polish:>10} {name:<33} FAILED {row['error'][:200]}", flush=True)
                            save()
                            continue
                        dx = float(np.abs(np.asarray(out[0]) - np.asarray(ref[0])).max())
                        same = float(np.mean(np.asarray(out[2]) == np.asarray(ref[2])))
                        row.update(r, max_dx=dx, same_status=same)
                        xla_ms = next(x["ms"] for x in rows if x["batch"] == n and x["polish"] == polish
                                      and x["impl"] == "admm")
                        row["speedup_vs_xla"] = xla_ms / r["ms"]
                        rows.append(row)
                        print(f"{n:>6} {polish:>10} {name:<33} {r['ms']:9.3f} ms  {1e3 * r['ms'] / n:8.3f} us/QP  "
                              f"compile {r['compile_s']:6.1f} s  kernels {r['hlo_kernels']}  "
                              f"x{row['speedup_vs_xla']:.2f}"
                              f"  max|dx| {dx:.3g} N  same status {same:.3f}", flush=True)
                        save()


if __name__ == "__main__":
    main()
