"""The WBC's in-loop QPs, recorded as the controller meets them, and a solver configuration scored on them.

Usage:  python benchmarks/qp_inloop.py record --out benchmarks/results/qp_inloop.npz [--size tiny|cpu|gpu]
                                       [--preset versatile] [--set env.stack.wbc.qp_rho_band=10 ...]
        python benchmarks/qp_inloop.py score benchmarks/results/qp_inloop.npz --configs inloop admm20 library20
                                       [--json out.json]

record: the controller alone (make_env(--preset), default "controller_only", with the --set overrides: its jump
sequence, or the task space's draws, and its WBC settings) for a few episodes (--envs, one reset key each),
every 500 Hz step's QP (P, q, A, l, u), the warm start the WBC gave it (x, y, rho) and the in-loop solution,
through a recording wrapper around qp.solve (host callback; recording only, the solve is unchanged). Each QP is
tagged with its phase from the sequence of contact masks the WBC used (stance feet = finite normal-force rows):
  flight      no stance foot (every row free);
  liftoff     stance feet, within --window steps before a flight step;
  touchdown   stance feet, within --window steps after a flight step, all four feet down;
  touchdown_partial  as touchdown with only some feet down (early touch-down of some feet);
  partial     1-3 stance feet otherwise;
  stance      all four feet otherwise.
The float64 reference (OSQP, eps 1e-9, polished; scipy's SLSQP where OSQP fails) is solved once and stored.

score: each configuration re-solves every recorded QP from the recorded warm start (the in-loop x, y, rho), in
float32, vmapped; 'inloop' scores the recorded solutions themselves. Per phase: worst and p99 force error
max|x - x_ref| (N), worst bound violation of the friction-pyramid faces, the normal-force bounds and the torque
rows (N, Nm, float64), the MAX_ITER fraction and the non-finite count.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from unittest import mock

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
from mjx_jump import qp  # noqa: E402

sys.path.insert(0, HERE)
from qp_bench import _quiet_fd1  # noqa: E402  (OSQP's C code prints on fd 1 even with verbose=False)

PHASES = ("stance", "liftoff", "flight", "touchdown", "touchdown_partial", "partial")
SIZES = {"tiny": {"envs": 1, "steps": 700}, "cpu": {"envs": 3, "steps": None}, "gpu": {"envs": 8, "steps": None}}
PYRAMID = np.array([5 * k + i for k in range(4) for i in range(4)])
NORMAL = np.array([5 * k + 4 for k in range(4)])
TORQUE = np.arange(20, 32)
FIELDS = ("P", "q", "A", "l", "u", "warm_x", "warm_y", "warm_rho", "x", "y", "rho", "status")


# ---------------------------------------------------------------- recording

def record(n_envs: int, steps: int | None, seed: int = 0, preset: str = "controller_only", overrides=None):
    """Run the controller-alone env (an env preset with zero actions, e.g. 'versatile'; `overrides`: dotted
    EnvConfig fields) for n_envs episodes, returning the stacked QP records (dict of arrays) with env and step
    indices."""
    from mjx_jump.env import make_env
    env = make_env(preset, **(overrides or {}))
    n_steps = env.episode_steps if steps is None else min(steps, env.episode_steps)
    rows = []
    solve = qp.solve

    def recording_solve(P, q, A, l, u, *, warm_start=None, **kw):
        sol = solve(P, q, A, l, u, warm_start=warm_start, **kw)
        z = jnp.zeros((), P.dtype)
        w = warm_start
        wx, wy = (w.x, w.y) if w is not None else (jnp.zeros_like(q), jnp.zeros_like(l))
        wr = w.rho if w is not None and w.rho is not None else z
        jax.debug.callback(lambda *a: rows.append([np.asarray(v) for v in a]), P, q, A, l, u, wx, wy, wr,
                           sol.x, sol.y, sol.rho if sol.rho is not None else z, sol.status, ordered=True)
        return sol

    @jax.jit
    def episode(key):
        s = env.reset(key)

        def body(s, _):
            s = env.step(s, jnp.zeros(6))
            return s, s.done
        return jax.lax.scan(body, s, None, length=n_steps)[1]

    out = {k: [] for k in FIELDS + ("env", "step")}
    with mock.patch.object(qp, "solve", recording_solve):  # wbc calls qp.solve through the package
        for e in range(n_envs):
            rows.clear()
            done = np.asarray(episode(jax.random.PRNGKey(seed + e)))
            jax.effects_barrier()
            if len(rows) != n_steps:
                raise RuntimeError(f"expected one QP per step ({n_steps}), recorded {len(rows)}")
            n = n_steps if not done.any() else int(np.argmax(done)) + 1  # up to the terminating step
            for k, v in zip(FIELDS, zip(*rows[:n])):
                out[k].append(np.stack(v))
            out["env"].append(np.full(n, e))
            out["step"].append(np.arange(n))
    return {k: np.concatenate(v) for k, v in out.items()}


def phases(u, env, window: int):
    """Phase index (into PHASES) of each QP from the contact masks (finite normal-force upper bounds)."""
    n_feet = np.isfinite(u[:, NORMAL]).sum(1)
    tag = np.where(n_feet == 4, 0, 5)
    tag = np.where(n_feet == 0, 2, tag)
    for e in np.unique(env):
        idx = np.flatnonzero(env == e)
        fl = n_feet[idx] == 0
        for j in np.flatnonzero(fl):
            before = idx[max(0, j - window):j]
            after = idx[j + 1:j + 1 + window]
            tag[before[n_feet[before] > 0]] = 1
            a = after[n_feet[after] > 0]
            tag[a] = np.where(n_feet[a] == 4, 3, 4)
    return tag


def reference(P, q, A, l, u):
    """Float64 solutions (x (N, n)) and which solver gave each: OSQP at eps 1e-9, polished; SLSQP where OSQP fails."""
    import osqp
    import scipy.optimize as so
    import scipy.sparse as sp
    xs, how = [], []
    for i in range(len(q)):
        lo, hi = np.where(l[i] <= -1e20, -np.inf, l[i]), np.where(u[i] >= 1e20, np.inf, u[i])
        s = osqp.OSQP()
        Pi = 0.5 * (P[i] + P[i].T)
        s.setup(P=sp.csc_matrix(np.triu(Pi)), q=q[i], A=sp.csc_matrix(A[i]), l=lo, u=hi, eps_abs=1e-9, eps_rel=1e-9,
                polishing=True, max_iter=200000, verbose=False)
        with _quiet_fd1():
            r = s.solve(raise_error=False)
        if r.info.status in ("solved", "solved inaccurate") and np.all(np.isfinite(r.x)):
            xs.append(r.x)
            how.append(0)
            continue
        Ai = A[i]
        cons = [{"type": "ineq", "fun": lambda x, A=Ai, lo=lo: np.nan_to_num(A @ x - lo, posinf=1e9)},
                {"type": "ineq", "fun": lambda x, A=Ai, hi=hi: np.nan_to_num(hi - A @ x, posinf=1e9)}]
        r = so.minimize(lambda x: 0.5 * x @ Pi @ x + q[i] @ x, np.zeros(len(q[i])), jac=lambda x: Pi @ x + q[i],
                        constraints=cons, method="SLSQP", options={"ftol": 1e-14, "maxiter": 1000})
        xs.append(r.x)
        how.append(1)
    return np.stack(xs), np.asarray(how)


# ---------------------------------------------------------------- scoring

CONFIGS = {
    # name: qp.solve keyword arguments (warm: start from the recorded warm start, as in the loop)
    "admm20": dict(impl="admm", iters=20, warm=True),
    "admm40": dict(impl="admm", iters=40, warm=True),
    "admm20_cold": dict(impl="admm", iters=20, warm=False),
    # the WBC's qp_polish options (mjx_jump.wbc.QP_POLISH) on ADMM 20, warm
    "active_set": dict(impl="admm", iters=20, warm=True, polish="active_set"),
    "active_set_fast": dict(impl="admm", iters=20, warm=True, polish="active_set_fast"),
    "dual": dict(impl="admm", iters=20, warm=True, polish="dual"),
    "library20": dict(impl="library", iters=20, warm=False),
    "library15": dict(impl="library", iters=15, warm=False),
    "library12": dict(impl="library", iters=12, warm=False),
    "fused20": dict(impl="fused", iters=20, warm=False),
    "fused12": dict(impl="fused", iters=12, warm=False),
}
# qpax (Tracy et al., a pure-JAX batched primal-dual interior point; pip install qpax): "qpax" or "qpax<N>" for
# max_iter N (default 30), its own tolerance 1e-5, cold.


def config_kwargs(name):
    """qp.solve keyword arguments of a configuration: a CONFIGS name, optionally with QPOptions fields appended
    as name:field=value,field=value (e.g. admm20:alpha=1.8)."""
    base, _, opts = name.partition(":")
    kw = dict(CONFIGS[base])
    if "polish" in kw:
        from mjx_jump import wbc
        kw["options"] = wbc.QP_POLISH[kw.pop("polish")]
    if opts:
        fields = {}
        for item in opts.split(","):
            k, v = item.split("=")
            fields[k] = (v == "True") if v in ("True", "False") else int(v) if v.lstrip("-").isdigit() else _num(v)
        kw["options"] = dataclasses.replace(kw.get("options", qp.QPOptions()), **fields)
    return kw


def _num(v):
    try:
        return float(v)
    except ValueError:
        return v                   # a string option (matvec, linsolve)


def solve_config(rec, name, chunk: int = 4096):
    """(x, status, seconds per compiled batch: the best of 3 re-solves of the first chunk) of every recorded QP
    under one configuration, float32."""
    if name == "inloop":
        return rec["x"].astype(np.float64), rec["status"], float("nan")
    if name.startswith("qpax"):
        return _solve_qpax(rec, int(name[4:] or 30), chunk)
    kw = config_kwargs(name)
    warm = kw.pop("warm")

    def one(P, q, A, l, u, wx, wy, wr):
        ws = None
        if warm:
            z = jnp.zeros((), P.dtype)
            ws = qp.QPSolution(x=wx, y=wy, prim_res=z, dual_res=z, status=jnp.zeros((), jnp.int32),
                               iterations=jnp.zeros((), jnp.int32), rho=wr if kw["impl"] == "admm" else None)
        return qp.solve(P, q, A, l, u, warm_start=ws, **kw)
    f = jax.jit(jax.vmap(one))
    keys = ("P", "q", "A", "l", "u", "warm_x", "warm_y", "warm_rho")
    xs, st = [], []
    for i in range(0, len(rec["q"]), chunk):
        sol = f(*(jnp.asarray(rec[k][i:i + chunk], jnp.float32) for k in keys))
        xs.append(np.asarray(sol.x, np.float64))
        st.append(np.asarray(sol.status))
    return np.concatenate(xs), np.concatenate(st), _batch_seconds(f, rec, keys, chunk)


def _batch_seconds(f, rec, keys, chunk):
    args = [jnp.asarray(rec[k][:chunk], jnp.float32) for k in keys]
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def _solve_qpax(rec, max_iter, chunk):
    """qpax.solve_qp on every recorded QP: l <= A x <= u as G x <= h (both sides; an infinite side becomes the
    row 0 x <= 1, so the shapes stay fixed; an equality row gives two opposite rows: the WBC's QPs have none).
    status: SOLVED where qpax reports convergence, else MAX_ITER."""
    import qpax

    def one(P, q, A, l, u):
        n = q.shape[0]
        fl, fu = jnp.isfinite(l) & (l > -1e20), jnp.isfinite(u) & (u < 1e20)
        G = jnp.concatenate([jnp.where(fu[:, None], A, 0.0), jnp.where(fl[:, None], -A, 0.0)])
        h = jnp.concatenate([jnp.where(fu, u, 1.0), jnp.where(fl, -l, 1.0)])
        x, _, _, _, conv, _ = qpax.solve_qp(P, q, jnp.zeros((0, n), P.dtype), jnp.zeros((0,), P.dtype), G, h,
                                            max_iter=max_iter)
        return x, jnp.where(conv, qp.SOLVED, qp.MAX_ITER)
    f = jax.jit(jax.vmap(one))
    xs, st = [], []
    for i in range(0, len(rec["q"]), chunk):
        x, s = f(*(jnp.asarray(rec[k][i:i + chunk], jnp.float32) for k in ("P", "q", "A", "l", "u")))
        xs.append(np.asarray(x, np.float64))
        st.append(np.asarray(s))
    return np.concatenate(xs), np.concatenate(st), _batch_seconds(f, rec, ("P", "q", "A", "l", "u"), chunk)


def score(rec, x, status):
    """Per phase (and 'all'): accuracy against rec['x_ref'] and bound violations (float64)."""
    A, l, u, x_ref = rec["A"], rec["l"], rec["u"], rec["x_ref"]
    finite = np.all(np.isfinite(x), 1)
    xf = np.where(finite[:, None], x, 0.0)
    Ax = np.einsum("bij,bj->bi", A, xf)
    with np.errstate(invalid="ignore"):
        viol = np.maximum(np.maximum(Ax - u, l - Ax), 0.0)
    viol = np.where(np.isnan(viol), 0.0, viol)
    err = np.abs(xf - x_ref).max(1)
    out = {}
    for ph, name in [(None, "all")] + list(enumerate(PHASES)):
        sel = np.ones(len(x), bool) if ph is None else rec["phase"] == ph
        if not sel.any():
            continue
        e = err[sel & finite]
        out[name] = {
            "n": int(sel.sum()),
            "force_err_max": float(e.max()) if e.size else float("nan"),
            "force_err_p99": float(np.quantile(e, 0.99)) if e.size else float("nan"),
            "viol_pyramid": float(viol[sel][:, PYRAMID].max()),
            "viol_normal": float(viol[sel][:, NORMAL].max()),
            "viol_torque": float(viol[sel][:, TORQUE].max()),
            "max_iter_frac": float(np.mean(status[sel] == qp.MAX_ITER)),
            "nonfinite": int((~finite[sel]).sum()),
        }
    return out


def table(results):
    cols = ("n", "force_err_max", "force_err_p99", "viol_pyramid", "viol_normal", "viol_torque", "max_iter_frac",
            "nonfinite")  # (batch_s: in the printed line per configuration and the json's 'all')
    lines = [f"{'config':>24} {'phase':>18} " + " ".join(f"{c:>13}" for c in cols)]
    for name, res in results.items():
        for ph, r in res.items():
            lines.append(f"{name:>24} {ph:>18} " + " ".join(
                f"{r[c]:13d}" if isinstance(r[c], int) else f"{r[c]:13.3g}" for c in cols))
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("--out", required=True)
    r.add_argument("--size", choices=list(SIZES), default="tiny")
    r.add_argument("--envs", type=int, default=None)
    r.add_argument("--steps", type=int, default=None, help="steps per episode (default: the size's; cpu/gpu: all)")
    r.add_argument("--window", type=int, default=25, help="steps around a flight phase tagged liftoff / touchdown")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--preset", default="controller_only", help="env preset, run with zero actions (controller alone)")
    r.add_argument("--set", action="append", default=[], metavar="env.FIELD=VALUE",
                   help="EnvConfig override, e.g. env.stack.wbc.qp_rho_carry=False (repeatable)")
    s = sub.add_parser("score")
    s.add_argument("npz")
    s.add_argument("--configs", nargs="+", default=["inloop", "admm20", "library20"],
                   help=f"inloop, qpax[N] or one of {list(CONFIGS)}, optionally name:field=value,... (QPOptions)")
    s.add_argument("--json", default=None)
    a = p.parse_args(argv)
    if a.cmd == "record":
        for name, v in (("--envs", a.envs), ("--steps", a.steps), ("--window", a.window)):
            if v is not None and v < 1:
                p.error(f"{name} must be >= 1, got {v}")
        if os.path.isdir(a.out):
            p.error(f"--out {a.out} is a folder; give a .npz file")
        from mjx_jump.config import ConfigError, env_preset
        from mjx_jump.fields import parse_overrides
        try:
            overrides = parse_overrides(a.set, {"env": env_preset(a.preset)}, bare="env")["env"]
            env_preset(a.preset, **overrides)  # the cross-field rules too, before anything compiles
        except ConfigError as e:
            p.error(str(e))
        size = SIZES[a.size]
        t0 = time.perf_counter()
        rec = record(a.envs or size["envs"], a.steps or size["steps"], a.seed, a.preset, overrides)
        t1 = time.perf_counter()
        rec["phase"] = phases(rec["u"], rec["env"], a.window)
        rec["x_ref"], rec["ref_solver"] = reference(*(rec[k].astype(np.float64) for k in ("P", "q", "A", "l", "u")))
        np.savez_compressed(a.out, **rec)
        counts = {ph: int(np.sum(rec["phase"] == i)) for i, ph in enumerate(PHASES)}
        print(f"recorded {len(rec['q'])} QPs in {t1 - t0:.0f} s, reference in {time.perf_counter() - t1:.0f} s "
              f"(SLSQP fallbacks {int(rec['ref_solver'].sum())}); phases {counts} -> {a.out}")
        return
    rec = dict(np.load(a.npz))
    results = {}
    for name in a.configs:
        t0 = time.perf_counter()
        x, status, batch_s = solve_config(rec, name)
        results[name] = score(rec, x, status)
        results[name]["all"]["batch_s"] = batch_s
        print(f"{name}: solved and scored in {time.perf_counter() - t0:.0f} s; one batch of all "
              f"{len(rec['q'])} QPs, compiled: {batch_s * 1e3:.1f} ms", flush=True)
    print(table(results))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"npz": a.npz, "configs": a.configs, "results": results}, f, indent=1)


if __name__ == "__main__":
    main()
