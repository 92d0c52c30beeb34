"""Why jump-turns fall short of the command (RESULTS.md, "jump-turn"): the controller alone under variants of the
controllers' yaw limits, same initial states and tasks in every variant.

    python experiments/turn_limit.py [--yaws 0.785 1.571] [--jumps 2] [--trials 3]
        [--variant NAME:FIELD=VALUE,FIELD=VALUE ...] [--out experiments/results/turn_limit.json]

Variants (default): the controller as configured; the per-axis fallback (the acceleration controller's yaw push
may use the whole stance instead of the last ~0.1 s, as for the forward push, forward_limit.py); no yaw damping in
the whole-body controller (kd_base_ang z = 0: the paper's interface sets the desired angular velocity to 0, so the
WBC's derivative term brakes the commanded turn with kd * yaw rate); both; both with a doubled yaw-acceleration
clip; both with the controller's friction pyramid at 0.7 (the simulated floor is 0.8, the default 0.5); the
current yaw rate as the desired one (env.desired_yaw_rate="current": no yaw damping in the WBC's PD nor in the
stance legs' joint velocity targets, which the IK computes from the body command's angular velocity); the
acceleration controller's lift-off yaw rate as the desired one ("liftoff": damping toward the commanded turn);
each of the last two also with the per-axis fallback.

Per variant and commanded yaw per jump: the yaw change of every jump (heading at touch-down minus heading at the
jump's start, the env's yaw_change), the world-z angular velocity at each scheduled lift-off (the last stance
step), and the mean in flight. Holding the lift-off rate for the whole scheduled swing would turn dyaw if it were
the lift-off velocity the acceleration controller asks for: the remaining yaw / swing.

Then a trace per --trace-variants (default: the default configuration and "both"; no initial noise, --trace-yaw,
the stance that launches the second jump): every 25 steps the WBC's commanded yaw acceleration (the acceleration
controller's, zero in its preparation-pose fallback, plus the WBC's PD), the yaw acceleration its QP planned, the
measured one (mean over the preceding 25 steps) and the yaw rate.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402
from experiments.forward_limit import parse_variant, record_variants  # noqa: E402
from mjx_jump.rollout import episode, zero_actor  # noqa: E402
from mjx_jump.config import env_preset  # noqa: E402
from mjx_jump.reports import git_revision as _git_revision  # noqa: E402
from mjx_jump.env import JumpEnv  # noqa: E402

SCRIPT = "turn_limit.py"
_BOTH = "accel.per_axis_fallback=True,stack.wbc.kd_base_ang=(20.0,20.0,0.0)"
VARIANTS = ["default:", "per_axis:accel.per_axis_fallback=True", "no_yaw_damping:stack.wbc.kd_base_ang=(20.0,20.0,0.0)",
            f"both:{_BOTH}", f"both_double_yaw_acc:{_BOTH},accel.max_yaw_acc=120.0",
            f"both_friction_0.7:{_BOTH},stack.wbc.friction_coef=0.7",
            "rate_current:desired_yaw_rate=current",
            "rate_current_per_axis:desired_yaw_rate=current,accel.per_axis_fallback=True",
            "rate_liftoff:desired_yaw_rate=liftoff",
            "rate_liftoff_per_axis:desired_yaw_rate=liftoff,accel.per_axis_fallback=True"]


def turn_trace(dyaw: float, overrides: dict, every: int = 25) -> list[dict]:
    """The stance launching the second of two `dyaw` in-place jump-turns, controller alone, with `overrides`."""
    import jax

    env = JumpEnv(env_preset("controller_only", tasks=((0.0, 0.0, dyaw),) * 2, init_joint_noise=0.0,
                             init_yaw_range=0.0, **overrides))

    def collect(t):
        w = t.pending.act.wbc
        return {"yaw_acc_wbc_cmd": w.base_acc_cmd[5], "yaw_acc_planned": w.base_acc[5],
                "yaw_rate": t.next.stack.data.qvel[5], "qp_status": w.qp.status}

    def run(key):
        return episode(env, zero_actor(env), key, collect=collect)[2]

    tr = jax.device_get(jax.jit(run)(jax.random.PRNGKey(0)))
    ns, nc = int(round(env.cfg.gait.stance / env.dt)), int(round((env.cfg.gait.stance + env.cfg.gait.swing) / env.dt))
    rate = np.asarray(tr["yaw_rate"], np.float64)
    rows = []
    for k in list(range(nc, nc + ns, every)) + [nc + ns - 1]:
        k0 = max(k - every, 0)  # measured yaw acceleration: the mean over the preceding window
        rows.append({"step": k, "time_left_s": round((nc + ns - k) * env.dt, 3),
                     **{key: round(float(np.asarray(v[k])), 3) for key, v in tr.items()},
                     "yaw_acc_measured": round(float((rate[k] - rate[k0]) / ((k - k0) * env.dt)), 3)})
        r = rows[-1]
        print(f"[turn_limit] trace, {r['time_left_s']:.3f} s left: WBC yaw acc cmd {r['yaw_acc_wbc_cmd']:7.2f}, "
              f"planned {r['yaw_acc_planned']:7.2f}, measured {r['yaw_acc_measured']:7.2f} rad/s^2, yaw rate "
              f"{r['yaw_rate']:5.2f} rad/s", flush=True)
    return rows


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--yaws", type=float, nargs="+", default=[math.pi / 4, math.pi / 2], help="yaw per jump [rad]")
    p.add_argument("--jumps", type=int, default=2, help="consecutive identical jump-turns per episode")
    p.add_argument("--trials", type=int, default=3, help="episodes per yaw (initial states of trial_keys)")
    p.add_argument("--variant", nargs="+", default=VARIANTS, metavar="NAME:FIELD=VALUE,...")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trace-yaw", type=float, default=math.pi / 2, help="yaw per jump of the trace (0: no trace)")
    p.add_argument("--trace-variants", nargs="+", default=["default", "both", "rate_liftoff_per_axis"], metavar="NAME",
                   help="variants (by name) to trace")
    p.add_argument("--out", default=os.path.join(T.RESULTS_DIR, "turn_limit.json"))
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    base = env_preset("controller_only", tasks=((0.0, 0.0, 1.0),) * a.jumps)
    variants = [parse_variant(v, base) for v in a.variant]
    unknown = sorted(set(a.trace_variants) - {n for n, _ in variants})
    if unknown:
        raise SystemExit(f"--trace-variants {unknown}: not among the variants {[n for n, _ in variants]}")
    rows = []
    for name, ov, env, tr in record_variants(variants, a.yaws, 2, a.trials, a.jumps, a.seed):
        ns, nc = int(tr["n_stance"]), int(tr["n_cycle"])
        liftoff = [nc * j + ns - 1 for j in range(a.jumps)]
        flight = (tr["foot_contact"].sum(-1) == 0) & (tr["done"] < 0.5)
        for yi, dyaw in enumerate(a.yaws):
            sl = slice(yi * a.trials, (yi + 1) * a.trials)
            wz = tr["yaw_rate"][sl]
            fl = flight[sl]
            rows.append({
                "variant": name, "overrides": {k: v for k, v in ov.items()}, "dyaw_rad": dyaw,
                "needed_rate_if_turned_in_flight_rad_s": dyaw / env.cfg.gait.swing,
                "yaw_change_rad": tr["jump_yaw_change"][sl].tolist(),
                "jump_completed": tr["jump_completed"][sl].tolist(),
                "liftoff_yaw_rate_rad_s": wz[:, liftoff].tolist(),
                "flight_yaw_rate_mean_rad_s": float(wz[fl].mean()) if fl.any() else None,
                "flight_time_s": tr["jump_flight_time"][sl].tolist(),
            })
            r = rows[-1]
            ych = np.degrees(np.nanmean(r["yaw_change_rad"]))
            print(f"[turn_limit] {name} dyaw={math.degrees(dyaw):.0f} deg: yaw per jump {ych:.1f} deg, lift-off "
                  f"rate {np.round(r['liftoff_yaw_rate_rad_s'], 2).tolist()} rad/s, flight mean "
                  f"{r['flight_yaw_rate_mean_rad_s'] or float('nan'):.2f}", flush=True)
    trace = {}
    for name in a.trace_variants if a.trace_yaw > 0 else []:
        print(f"[turn_limit] trace of {name}", flush=True)
        trace[name] = turn_trace(a.trace_yaw, dict(variants)[name])
    out = {"command": T.command_line(SCRIPT, argv), "device": T.device_label(), "date": time.strftime("%Y-%m-%d"),
           "git_revision": _git_revision(), "wall_s_including_compile": round(time.perf_counter() - t0, 1),
           "what": __doc__.split("\n\n")[0], "gait": {"stance_s": base.gait.stance, "swing_s": base.gait.swing},
           "rows": rows, "trace": {"dyaw_rad": a.trace_yaw, "variants": trace}}
    T.write_json(a.out, out)
    print(f"[turn_limit] wrote {a.out}", flush=True)
    return out


if __name__ == "__main__":
    main()
