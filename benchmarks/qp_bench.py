"""QP solver benchmark on a batch of realistic WBC problems: old (eigh/trsm) solver vs the fused one.

Usage:  python benchmarks/qp_bench.py --batch 1024 4096 16384 --out benchmarks/results/qp_bench.json
        python benchmarks/qp_bench.py --batch 64 256 --repeats 5          (CPU smoke test, ~2 min)

Problems: `wbc.qp_problem` on standing Go1s (as benchmarks/breakdown.py builds them) with random joint offsets,
random commanded base accelerations (friction / torque rows become active) and, for a quarter of them, a
diagonal pair of feet in swing.  Each variant is jitted and vmapped over the batch; times are the median of
`--repeats` calls (each blocked on), ms per call for the whole batch.  Variants:
  old            qp.solve impl='library' (dots, triangular_solve, eigh polish; the CPU default), 20 it
  new-<it>[-np]  qp.solve impl='fused' (the GPU default) at <it> iterations (-np: polish=False), default QPOptions
  alt-<impl>-20  (--impls) impl='fused' at 20 iterations with other QPOptions(matvec, linsolve), named matvec-linsolve:
                 matvecs reduce (broadcast-multiply + jnp.sum) / unroll (sums of column terms); solves cinv
                 (Cholesky, triangular inverse, two matvecs) / inv (sweep-operator inverse: less accurate,
                 fails the OSQP tests) / chol (Cholesky + unrolled substitutions)
Accuracy on the first `--acc-n` problems of the first batch: against float64 OSQP (eps 1e-9, polished) if osqp
imports, else against the old solver at 40 iterations; max |x - x_ref| (N), worst bound violation (N, Nm),
worst relative objective error, and the SOLVED count.  HLO: op counts of each compiled executable (first
batch size), whole program and inside loop bodies (per iteration: the IPM loop dominates): lines with
`fusion(`, `custom-call(`, ` dot(`, `triangular-solve(` -- a proxy for kernel launches.
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import re
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
from mjx_jump import qp, wbc  # noqa: E402
from mjx_jump.env import make_env  # noqa: E402
from mjx_jump.rollout import SineCommand  # noqa: E402
from mjx_jump.stack import full_precision  # noqa: E402

HLO_KEYS = ("fusion(", "custom-call(", " dot(", "triangular-solve(")
IMPLS = {f"{mv}-{ls}": (mv, ls) for ls in ("cinv", "inv", "chol") for mv in ("reduce", "unroll")}
DEFAULT_IMPL = f"{qp.QPOptions().matvec}-{qp.QPOptions().linsolve}"


def make_problems(n, seed=0):
    """(P, q, A, l, u) batches of n WBC QPs (float32, on the default device)."""
    env = make_env("controller_only")
    stack, cfg = env.stack, env.stack.cfg
    base = SineCommand.stand(0.27)(0.0).to_vector()
    k_q, k_acc, k_sw, k_pair = jax.random.split(jax.random.PRNGKey(seed), 4)

    @jax.jit
    @full_precision
    def build(kq, kacc, ksw, kpair):
        def one(kq, kacc, ksw, kpair):
            q = jnp.asarray(stack.stand_qpos()).at[7:].add(jax.random.uniform(kq, (12,), minval=-0.05, maxval=0.05))
            s = stack.init(q)
            view = stack.sense(s, jnp.ones(4))[1]
            acc = jax.random.normal(kacc, (6,)) * jnp.array([3.0, 3.0, 4.0, 10.0, 10.0, 10.0])
            cmd = wbc.BodyCommand.from_vector(base.at[12:].add(acc))
            pair = jnp.where(jax.random.bernoulli(kpair), jnp.array([1.0, 0.0, 0.0, 1.0]),
                             jnp.array([0.0, 1.0, 1.0, 0.0]))
            contact = jnp.where(jax.random.uniform(ksw) < 0.25, pair, jnp.ones(4))
            z43 = jnp.zeros((4, 3))
            return wbc.qp_problem(cfg.wbc, view, cmd, z43, z43, contact)
        return jax.vmap(one)(kq, kacc, ksw, kpair)

    ks = [jax.random.split(k, n) for k in (k_q, k_acc, k_sw, k_pair)]
    return tuple(jnp.asarray(v, jnp.float32) for v in build(*ks)), cfg.wbc.qp_iterations


def hlo_counts(text):
    """Op counts of the whole HLO module and of its while-loop bodies (incl. computations they call)."""
    comps, cur = {}, None
    for line in text.splitlines():
        line = re.sub(r"/\*.*?\*/", "", line)
        m = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if m and "=" not in line.split("{")[0]:
            cur = m.group(1)
            comps[cur] = []
        elif line.startswith("}"):
            cur = None
        elif cur is not None:
            comps[cur].append(line)
    count = lambda lines: {k.strip(" (") or k: sum(k in ln for ln in lines) for k in HLO_KEYS}
    bodies = set(re.findall(r"body=%?([\w.\-]+)", text))
    seen, todo = set(), list(bodies)
    while todo:                      # non-fusion computations called from loop bodies (nested loops, calls)
        c = todo.pop()
        if c in seen or c not in comps:
            continue
        seen.add(c)
        for ln in comps[c]:
            if "fusion(" in ln:
                continue
            todo += re.findall(r"(?:body|condition|to_apply|calls|branch_computations)=\{?%?([\w.\-]+)", ln)
    total = count(text.splitlines())
    loop = count([ln for c in seen for ln in comps[c]])
    return {"total": total, "in_loops": loop, "hlo_lines": len(text.splitlines())}


def timed(fn, args, repeats):
    jax.block_until_ready(fn(*args))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts) * 1e3


@contextlib.contextmanager
def _quiet_fd1():
    """OSQP's C code prints 'Polishing not needed ...' on fd 1 even with verbose=False."""
    sys.stdout.flush()
    fd = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


def osqp_refs(P, q, A, l, u):
    """Float64 OSQP (eps 1e-9, polished) solutions, or None without osqp."""
    try:
        import osqp
        import scipy.sparse as sp
    except ImportError:
        return None
    xs = []
    for i in range(len(q)):
        lo, hi = np.where(np.isinf(l[i]), -np.inf, l[i]), np.where(np.isinf(u[i]), np.inf, u[i])
        s = osqp.OSQP()
        s.setup(P=sp.csc_matrix(np.triu(P[i])), q=q[i], A=sp.csc_matrix(A[i]), l=lo, u=hi, eps_abs=1e-9,
                eps_rel=1e-9, polishing=True, max_iter=200000, verbose=False)
        with _quiet_fd1():
            r = s.solve(raise_error=False)
        if r.info.status != "solved":
            return None
        xs.append(r.x)
    return np.stack(xs)


def accuracy(probs64, x, x_ref, status):
    P, q, A, l, u = probs64
    x = np.asarray(x, np.float64)
    Ax = np.einsum("bij,bj->bi", A, x)
    viol = np.max(np.maximum(np.maximum(Ax - u, l - Ax), 0.0), axis=1)
    obj = lambda z: 0.5 * np.einsum("bi,bij,bj->b", z, P, z) + np.einsum("bi,bi->b", q, z)
    rel = np.abs(obj(x) - obj(x_ref)) / np.maximum(1.0, np.abs(obj(x_ref)))
    return {"max_force_err_N": float(np.abs(x - x_ref).max()), "max_violation": float(viol.max()),
            "max_rel_obj_err": float(rel.max()), "p90_rel_obj_err": float(np.quantile(rel, 0.9)), "solved": int(np.sum(np.asarray(status) == qp.SOLVED)),
            "n": len(q)}


def variants(iters_list, impls):
    """(name, qp.solve keyword arguments, matvec-linsolve name or None) of each variant."""
    out = [("old", {"iters": 20, "impl": "library"}, None)]
    for it in iters_list:
        for pol in (True, False):
            out.append((f"new-{it}" + ("" if pol else "-np"), {"iters": it, "polish": pol, "impl": "fused"},
                        DEFAULT_IMPL))
    for impl in impls:
        if impl != DEFAULT_IMPL:
            mv, ls = IMPLS[impl]
            out.append((f"alt-{impl}-20", {"iters": 20, "impl": "fused",
                                           "options": qp.QPOptions(matvec=mv, linsolve=ls)}, impl))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, nargs="+", default=[1024, 4096, 16384])
    p.add_argument("--iters", type=int, nargs="+", default=[20, 15, 12, 10])
    p.add_argument("--impls", nargs="*", default=[], choices=list(IMPLS),
                   help="other implementation switches to time at 20 iterations (alt-<impl>-20), e.g. reduce-chol")
    p.add_argument("--only", nargs="*", default=None, help="run only these variant names (e.g. old new-12)")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--acc-n", type=int, default=64)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    dev = jax.devices()[0]
    nmax = max(a.batch)
    t0 = time.perf_counter()
    probs, cfg_iters = make_problems(nmax)
    print(f"device: {dev.device_kind} ({dev.platform}); batches {a.batch}; {nmax} problems built in "
          f"{time.perf_counter() - t0:.1f} s; default implementation {DEFAULT_IMPL}; WBC config iterations {cfg_iters}")
    acc_n = min(a.acc_n, min(a.batch))
    probs64 = [np.asarray(v[:acc_n], np.float64) for v in probs]
    x_ref = osqp_refs(*probs64)
    ref_name = "osqp float64"
    if x_ref is None:
        ref_name = "old solver float32, 40 iterations"
        x_ref = np.asarray(jax.jit(jax.vmap(functools.partial(qp.solve, iters=40, impl="library")))(
            *[v[:acc_n] for v in probs]).x, np.float64)
    print(f"accuracy reference: {ref_name} on {acc_n} problems")
    rows = []

    def dump(rows):                  # after every variant: a run cut short still leaves its rows
        if a.out:
            with open(a.out, "w") as f:
                json.dump({"device": dev.device_kind, "platform": dev.platform, "jax": jax.__version__,
                           "date": time.strftime("%Y-%m-%d"), "batches": a.batch, "repeats": a.repeats,
                           "default_impl": DEFAULT_IMPL, "accuracy_reference": ref_name, "rows": rows}, f, indent=1)

    for name, kw, impl in variants(a.iters, a.impls):
        if a.only is not None and name not in a.only:
            continue
        fn = jax.vmap(functools.partial(qp.solve, **kw))
        row = {"variant": name, "impl": impl, **{k: v for k, v in kw.items() if k in ("iters", "polish")},
               "ms": {}, "compile_s": {}}
        for bi, nb in enumerate(a.batch):
            args = tuple(v[:nb] for v in probs)
            tc = time.perf_counter()
            comp = jax.jit(fn).lower(*args).compile()
            row["compile_s"][nb] = time.perf_counter() - tc
            if bi == 0:
                row["hlo"] = hlo_counts(comp.as_text())
                sol = comp(*args)
                row["accuracy"] = accuracy(probs64, np.asarray(sol.x[:acc_n]), x_ref, sol.status[:acc_n])
                row["solved_frac_batch"] = float(np.mean(np.asarray(sol.status) == qp.SOLVED))
            row["ms"][nb] = timed(comp, args, a.repeats)
        rows.append(row)
        dump(rows)
        h, acc = row["hlo"], row["accuracy"]
        print(f"{name:>18} " + " ".join(f"{row['ms'][nb]:9.3f}" for nb in a.batch)
              + f"  | err {acc['max_force_err_N']:.1e} N viol {acc['max_violation']:.1e} obj {acc['max_rel_obj_err']:.1e}"
              f" solved {acc['solved']}/{acc['n']} (batch {row['solved_frac_batch'] * 100:.1f} %)"
              f" | HLO loop/total fusion {h['in_loops']['fusion']}/{h['total']['fusion']}"
              f" custom-call {h['in_loops']['custom-call']}/{h['total']['custom-call']}"
              f" dot {h['in_loops']['dot']}/{h['total']['dot']}"
              f" trsm {h['in_loops']['triangular-solve']}/{h['total']['triangular-solve']}"
              f" | compile {max(row['compile_s'].values()):.0f} s", flush=True)
    print(f"(columns: ms per batch call for batch {a.batch})")
    base = next((r for r in rows if r["variant"] == "old"), None)
    if base is not None:
        for r in rows[1:]:
            print(f"{r['variant']:>18} speed-up vs old: "
                  + " ".join(f"{base['ms'][nb] / r['ms'][nb]:6.2f}x" for nb in a.batch))


if __name__ == "__main__":
    main()
