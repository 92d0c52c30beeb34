"""How far float32 round-off moves the WBC's QP solution on the 66 hard in-loop QPs (tests/data/qp_inloop_hard.npz,
recorded warm starts, the active_set polish): the XLA ADMM unrolled, as loops and with XLA dots, and the one-kernel
form (impl="admm_kernel", Pallas's interpreter on a CPU), each against float64 OSQP and against the first.

Usage:  python benchmarks/qp_kernel_spread.py [--block 4]
"""
import argparse
import dataclasses
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from mjx_jump import qp, wbc  # noqa: E402

DATA = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "data",
                    "qp_inloop_hard.npz")
KEYS = ("P", "q", "A", "l", "u", "warm_x", "warm_y", "warm_rho")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--block", type=int, default=qp.QPOptions().kernel_block)
    p.add_argument("--polish", default="active_set")
    a = p.parse_args(argv)
    rec = dict(np.load(DATA))
    args = [jnp.asarray(rec[k]) for k in KEYS]
    res = {}
    for tag, impl, kw in (("xla unrolled", "admm", dict(unroll=True)), ("xla loops", "admm", dict(unroll=False)),
                          ("xla dots", "admm", dict(unroll=False, matmul="dot")),
                          (f"kernel b{a.block}", "admm_kernel", dict(unroll=True, kernel_block=a.block))):
        o = dataclasses.replace(wbc.QP_POLISH[a.polish], **kw)

        def one(P, q, A, l, u, wx, wy, wr, o=o, impl=impl):
            z = jnp.zeros((), P.dtype)
            ws = qp.QPSolution(x=wx, y=wy, prim_res=z, dual_res=z, status=jnp.zeros((), jnp.int32),
                               iterations=jnp.zeros((), jnp.int32), rho=wr)
            return qp.solve(P, q, A, l, u, iters=20, impl=impl, warm_start=ws, options=o)
        s = jax.jit(jax.vmap(one))(*args)
        res[tag] = np.asarray(s.x, np.float64)
        e = np.abs(res[tag] - rec["x_ref"]).max(1)
        d = np.abs(res[tag] - res["xla unrolled"]).max(1)
        print(f"{tag:>14}: worst |x - x_osqp| {e.max():.3g} N, status {np.bincount(np.asarray(s.status), minlength=4)}"
              f"; |x - x_(xla unrolled)| median {np.median(d):.2g}, p90 {np.quantile(d, 0.9):.2g}, max {d.max():.3g} N",
              flush=True)


if __name__ == "__main__":
    main()
