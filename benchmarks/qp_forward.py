"""The forward jump under several WBC QP configurations: landing error, lift-off velocity and the planned and
realised ground forces per phase of the jump, same initial states in every configuration (where an accurate QP
and an approximate one make the jump differ).

    python benchmarks/qp_forward.py [--preset versatile] [--task forward] [--trials 16]
        [--config NAME:FIELD=VALUE,FIELD=VALUE ...] [--bin STEPS] [--json out.json]

Each configuration is evaluate's controller-alone column (`mjx_jump.evaluate.plan`: the preset, the task, the
--set overrides of the configuration, 5 jumps per trial, trial i from trial_keys(seed)[i]), run once through
`rollout.episode` with a collect function that keeps, per 500 Hz step, the WBC's planned foot forces and stance
mask (feet whose contact-Jacobian rows are non-zero), the MJX contact forces of the four foot-floor pairs (world
frame), the true base position and velocity, the whole-body centre of mass and the commanded and planned
base accelerations. Per jump:

  landing error     |landing - target| at the next cycle's start (the env's own number, from its info);
  shortfall         along the jump's direction, target - landing (positive = short);
  lift-off          the last step with a foot on the floor before the flight (MJX contact forces all zero):
                    centre-of-mass velocity along the jump and vertical;
  flight time       the env's (steps with every foot off the floor);
  distance parts    along the jump: cycle start -> lift-off (stance), lift-off -> touch-down (flight), touch-down
                    -> next cycle start (after);
  crouch and push   the horizontal push's start (first stance step after the landing window whose commanded
                    forward acceleration exceeds PUSH_ACC), the centre of mass's vertical speed and the base height
                    there, the crouch's lowest base height, and how long the feet carry less than 1 N in all;
  phases            push (scheduled stance after its first 0.1 s) split into its first and second half,
                    landing (steps of the scheduled swing, and the first 0.1 s of the next stance): per phase the
                    planned and the realised forward impulse (sum of the feet's force along the jump's direction x
                    dt, N s), the worst and mean planned |F_t| / F_n of a stance foot planned to carry more than
                    RATIO_MIN_N, the worst planned friction-pyramid violation max(|F_x|, |F_y|) - mu F_n and
                    normal-force violation (N), the realised |F_t| / F_n of the contacts carrying more than 20 N, and
                    the steps whose feed-forward torque was clipped;
  profile           per --bin steps of the cycle, averaged over trials and jumps: planned and realised forward and
                    normal force (sums over the feet), the worst pyramid and normal-force violations, commanded and
                    planned base acceleration (forward, vertical), centre-of-mass and base vertical speed, base
                    height.

Per configuration it prints mean +- standard error over the trials (jumps of a trial averaged first), and the
paired difference to the first configuration (same trial, same jump).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from mjx_jump import cli, evaluate, gait  # noqa: E402
from mjx_jump.rollout import episode, trial_keys, zero_actor  # noqa: E402
from mjx_jump.stack import full_precision  # noqa: E402

DEFAULT_CONFIGS = ["admm20:", "active_set:env.stack.wbc.qp_polish='active_set'"]
LANDING_S = 0.1  # the part of a stance counted as the landing
RATIO_MIN_N = 5.0  # planned |F_t| / F_n only of feet planned to carry more than this (the ratio of a foot near
# f_min says nothing about the push)
PUSH_ACC = 4.0  # m/s^2 of commanded forward acceleration that marks the horizontal push's start
BIN = 25  # steps per bin of the cycle's profile
PROFILE = ("prof_fx_plan", "prof_fx_real", "prof_fz_plan", "prof_fz_real", "prof_viol", "prof_nviol", "prof_tau_clip",
           "prof_ax_cmd", "prof_ax_plan", "prof_az_cmd", "prof_az_plan", "prof_vx", "prof_vz", "prof_vz_base", "prof_z_base")


def parse_config(text: str) -> tuple[str, list[str]]:
    return cli.named_sets(text, "--config")


def record(env, keys, tasks):
    """Per-step arrays (B, T, ...) and the final info's per-jump arrays of the controller alone."""
    from mujoco.mjx._src import support
    dt, gcfg = env.dt, env.cfg.gait
    model = env.stack.mjx_model

    def collect(t):
        w = t.pending.act.wbc
        ph = gait.phase(t.pending.state.info.clock, dt, gcfg)
        d = t.next.stack.data

        def realised(i):
            f = support.contact_force(model, d, i)[:3]  # contact frame: normal, two tangents (then torques)
            con = d._impl.contact if hasattr(d, "_impl") else d.contact
            return con.frame[i].T @ f  # world frame (the frame's rows are its axes)
        return {"F_plan": w.forces, "mask": jnp.any(w.contact_jacobian.reshape(4, 3, -1) != 0, axis=(1, 2)),
                "F_real": jnp.stack([realised(i) for i in range(4)]), "pos": d.qpos[0:3], "vel": d.qvel[0:3],
                "com": d.subtree_com[1], "stance": ph.stance, "cycle": ph.cycle,
                "a_cmd": w.base_acc_cmd[:3], "a_plan": w.base_acc[:3],
                "tau_over": jnp.sum(jnp.abs(w.tau_ff_raw) > jnp.abs(w.tau_ff) + 1e-3),
                "target": t.next.info.target, "start": t.next.info.jump_start}

    def one(key, task):
        s, _, tr = episode(env, zero_actor(env), key, task, collect=full_precision(collect))
        return tr, {"landing_error": s.info.landing_error, "flight_time": s.info.flight_time,
                    "apex": s.info.apex, "done": s.done}

    tr, fin = jax.device_get(jax.jit(jax.vmap(one))(jnp.asarray(keys), jnp.asarray(tasks)))
    return {k: np.asarray(v) for k, v in {**tr, **fin}.items()}


def per_jump(r: dict, env, bin_steps: int = BIN) -> dict:
    """Per (trial, jump) quantities of `record`'s arrays: a dict of (B, J) arrays, and the per-bin profile
    arrays (B, J, n_bins) of the cycle (BIN steps each)."""
    dt = env.dt
    w = env.cfg.stack.wbc
    mu, f_min, f_max = w.friction_coef, w.f_min, w.f_max
    ns, nc = int(round(env.cfg.gait.stance / dt)), int(round((env.cfg.gait.stance + env.cfg.gait.swing) / dt))
    nl = int(round(LANDING_S / dt))
    B, T = r["pos"].shape[:2]
    J = env.n_jumps
    com_vel = np.gradient(r["com"], dt, axis=1)
    out = {k: np.full((B, J), np.nan) for k in (
        "landing_error", "shortfall", "flight_time", "apex", "lo_vx", "lo_vz", "lo_step", "sched_lo_vx",
        "distance", "dist_stance", "dist_flight", "dist_after", "push_start_s", "crouch_min_z", "crouch_unloaded_s",
        "vz_at_push", "z_at_push")}
    nb = nc // bin_steps
    for k in PROFILE:
        out[k] = np.full((B, J, nb), np.nan)
    phases = ("push1", "push2", "landing")
    for ph in phases:
        for k in ("imp_plan", "imp_real", "ratio_max", "ratio_mean", "viol_max", "nviol_max", "real_ratio_max",
                  "real_ratio_mean", "steps_viol", "steps_tau_clip"):
            out[f"{ph}_{k}"] = np.full((B, J), np.nan)
    for b in range(B):
        for j in range(J):
            c0, c1 = nc * j, nc * (j + 1)  # cycle start (the landing of the previous jump is scored there)
            if c1 >= T:
                continue
            start, target = r["start"][b, c0, :2], r["target"][b, c0, :2]
            u = (target - start) / max(np.linalg.norm(target - start), 1e-9)
            land = r["pos"][b, c1 - 1, :2]  # the state the env scores at step c1's start
            out["landing_error"][b, j] = r["landing_error"][b, j]
            out["shortfall"][b, j] = (target - land) @ u
            out["flight_time"][b, j], out["apex"][b, j] = r["flight_time"][b, j], r["apex"][b, j]
            touching = np.linalg.norm(r["F_real"][b, c0:c1], axis=-1) > 1e-6  # (nc, 4)
            air = ~touching.any(1)
            k_air = np.flatnonzero(air[ns // 2:]) + ns // 2
            if k_air.size == 0:
                continue
            lo = c0 + k_air[0] - 1  # last step in contact
            td = c0 + k_air[-1] + 1  # first step in contact after the flight
            out["lo_step"][b, j] = lo - c0
            out["lo_vx"][b, j] = com_vel[b, lo, :2] @ u
            out["lo_vz"][b, j] = com_vel[b, lo, 2]
            out["sched_lo_vx"][b, j] = com_vel[b, c0 + ns - 1, :2] @ u
            x = r["pos"][b, :, :2] @ u
            out["distance"][b, j] = x[c1 - 1] - x[c0 - 1 if c0 else 0]
            out["dist_stance"][b, j] = x[lo] - x[c0 - 1 if c0 else 0]
            out["dist_flight"][b, j] = x[td] - x[lo]
            out["dist_after"][b, j] = x[c1 - 1] - x[td]
            # the horizontal push's start: the first stance step after the landing window whose commanded forward
            # acceleration exceeds PUSH_ACC (the acceleration controller's feasibility test switching to the push)
            a_fwd = r["a_cmd"][b, c0 + nl:c0 + ns, :2] @ u
            k_push = np.flatnonzero(a_fwd > PUSH_ACC)
            if k_push.size:
                kp = c0 + nl + k_push[0]
                out["push_start_s"][b, j] = (kp - c0) * dt
                out["vz_at_push"][b, j] = com_vel[b, kp, 2]
                out["z_at_push"][b, j] = r["pos"][b, kp, 2]
            out["crouch_min_z"][b, j] = r["pos"][b, c0 + nl:c0 + ns, 2].min()
            out["crouch_unloaded_s"][b, j] = np.sum(np.sum(r["F_real"][b, c0 + nl:c0 + ns, :, 2], -1) < 1.0) * dt
            # phase windows: push halves in the scheduled stance after the landing window, landing = the swing's
            # contact steps and the next stance's first LANDING_S
            sched = np.arange(c0, c0 + ns)
            push = sched[nl:]
            win = {"push1": push[: len(push) // 2], "push2": push[len(push) // 2:],
                   "landing": np.concatenate([np.arange(c0 + ns, c1), np.arange(c1, min(c1 + nl, T))])}
            cyc = np.arange(c0, c1)
            Fp, Fr, m = r["F_plan"][b, cyc], r["F_real"][b, cyc], r["mask"][b, cyc]
            viol = np.where(m, np.max(np.abs(Fp[..., :2]), axis=-1) - mu * Fp[..., 2], 0.0).clip(0.0).max(-1)
            per_step = {"prof_fx_plan": np.sum((Fp[..., :2] @ u) * m, -1), "prof_fx_real": np.sum(Fr[..., :2] @ u, -1),
                        "prof_fz_plan": np.sum(Fp[..., 2] * m, -1), "prof_fz_real": np.sum(Fr[..., 2], -1),
                        "prof_viol": viol, "prof_tau_clip": (r["tau_over"][b, cyc] > 0).astype(float),
                        "prof_nviol": np.where(m, f_min - Fp[..., 2], 0.0).clip(0.0).max(-1),
                        "prof_ax_cmd": r["a_cmd"][b, cyc, :2] @ u, "prof_ax_plan": r["a_plan"][b, cyc, :2] @ u,
                        "prof_az_cmd": r["a_cmd"][b, cyc, 2], "prof_az_plan": r["a_plan"][b, cyc, 2],
                        "prof_vx": com_vel[b, cyc, :2] @ u, "prof_vz": com_vel[b, cyc, 2],
                        "prof_vz_base": r["vel"][b, cyc, 2], "prof_z_base": r["pos"][b, cyc, 2]}
            for k, v in per_step.items():
                out[k][b, j] = v[: nb * bin_steps].reshape(nb, bin_steps).mean(1)
            for ph, idx in win.items():
                Fp, Fr, m = r["F_plan"][b, idx], r["F_real"][b, idx], r["mask"][b, idx]  # (n, 4, 3), (n, 4)
                out[f"{ph}_imp_plan"][b, j] = float(np.sum((Fp[..., :2] @ u) * m) * dt)
                out[f"{ph}_imp_real"][b, j] = float(np.sum(Fr[..., :2] @ u) * dt)
                ratio = np.linalg.norm(Fp[..., :2], axis=-1) / np.maximum(Fp[..., 2], 1e-6)
                viol = np.max(np.abs(Fp[..., :2]), axis=-1) - mu * Fp[..., 2]
                nviol = np.maximum(f_min - Fp[..., 2], Fp[..., 2] - f_max)
                carried = m & (Fp[..., 2] > RATIO_MIN_N)
                if m.any():
                    if carried.any():
                        out[f"{ph}_ratio_max"][b, j] = ratio[carried].max()
                        out[f"{ph}_ratio_mean"][b, j] = ratio[carried].mean()
                    out[f"{ph}_viol_max"][b, j] = max(viol[m].max(), 0.0)
                    out[f"{ph}_nviol_max"][b, j] = max(nviol[m].max(), 0.0)
                    out[f"{ph}_steps_viol"][b, j] = float(np.any((viol > 0.5) & m, axis=1).sum())
                out[f"{ph}_steps_tau_clip"][b, j] = float(np.sum(r["tau_over"][b, idx] > 0))
                loaded = Fr[..., 2] > 20.0
                if loaded.any():
                    rr = np.linalg.norm(Fr[..., :2], axis=-1)[loaded] / Fr[..., 2][loaded]
                    out[f"{ph}_real_ratio_max"][b, j] = rr.max()
                    out[f"{ph}_real_ratio_mean"][b, j] = rr.mean()
    return out


def summarize(pj: dict) -> dict:
    """Mean and standard error over trials (each trial's jumps averaged first) of every per-jump array."""
    s = {}
    for k, v in pj.items():
        t = np.nanmean(v, axis=1)
        t = t[np.isfinite(t)]
        s[k] = {"mean": float(t.mean()), "se": float(t.std(ddof=1) / np.sqrt(len(t))) if len(t) > 1 else None,
                "n": int(len(t))}
    return s


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="versatile")
    p.add_argument("--task", default="forward")
    p.add_argument("--trials", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", nargs="+", default=DEFAULT_CONFIGS, metavar="NAME:FIELD=VALUE,...")
    p.add_argument("--bin", type=int, default=BIN, help="steps per bin of the cycle's profile")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    keys = np.asarray(trial_keys(a.seed, a.trials))
    results, base = {}, None
    for text in a.config:
        name, sets = parse_config(text)
        t0 = time.perf_counter()
        pl = evaluate.plan(preset=a.preset, tasks=[a.task], trials=a.trials, seed=a.seed, overrides=sets)
        env = pl["columns"][0][1]
        task = np.asarray(list(pl["tasks"].values())[0], np.float32)
        tasks = np.broadcast_to(task, (a.trials, env.n_jumps, 3))
        r = record(env, keys, tasks)
        pj = per_jump(r, env, a.bin)
        prof = {k: pj.pop(k) for k in PROFILE}
        s = summarize(pj)
        if base is None:
            base, base_prof = pj, prof
        diff = summarize({k: pj[k] - base[k] for k in pj})
        results[name] = {"overrides": sets, "summary": s, "paired_diff_to_first": diff,
                         "profile_mean": {k: np.nanmean(v, (0, 1)).tolist() for k, v in prof.items()},
                         "profile_diff_to_first": {k: np.nanmean(v - base_prof[k], (0, 1)).tolist()
                                                   for k, v in prof.items()},
                         "profile_bin_s": a.bin * env.dt,
                         "trial_landing_error": np.nanmean(pj["landing_error"], 1).tolist(),
                         "failed_trials": int(np.sum(r["done"] > 0)), "wall_s": round(time.perf_counter() - t0, 1)}
        line = lambda k: (f"{s[k]['mean']:.4f} +- {s[k]['se'] or 0:.4f} (diff {diff[k]['mean']:+.4f} +- "
                          f"{diff[k]['se'] or 0:.4f})")
        print(f"[qp_forward] {name} {sets} ({results[name]['wall_s']} s, {results[name]['failed_trials']} failed)",
              flush=True)
        for k in s:
            print(f"    {k:24s} {line(k)}", flush=True)
        for k in PROFILE:
            print(f"    {k:14s} " + " ".join(f"{x:7.1f}" for x in results[name]["profile_mean"][k]), flush=True)
            print(f"    {'  diff':14s} " + " ".join(f"{x:7.1f}" for x in results[name]["profile_diff_to_first"][k]),
                  flush=True)
    out = {"command": "python benchmarks/qp_forward.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "date": time.strftime("%Y-%m-%d %H:%M"), "device": str(jax.devices()[0]), "trials": a.trials,
           "task": a.task, "preset": a.preset, "results": results}
    if a.json:
        os.makedirs(os.path.dirname(a.json) or ".", exist_ok=True)
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
        print(f"[qp_forward] wrote {a.json}", flush=True)
    return out


if __name__ == "__main__":
    main()
