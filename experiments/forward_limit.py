"""Why forward jumps saturate near 0.5 m (RESULTS.md, "maximum forward distance"): the controller alone under
variants of the acceleration controller's limits, same initial states and tasks in every variant.

    python experiments/forward_limit.py [--distances 0.6 1.0 1.5] [--jumps 2] [--trials 3]
        [--variant NAME:FIELD=VALUE,FIELD=VALUE ...] [--out experiments/results/forward_limit.json]

Per variant (default: the controller as configured, a wider kinematic box in xy, in z, a doubled acceleration
clip, all three, and the per-axis fallback, which lets the horizontal push use the whole stance) and
commanded distance: landing error of every jump, the peak horizontal speed of the trunk in stance, and the speed
at each scheduled lift-off (the last stance step). A ballistic flight of gait.swing seconds needs
distance / swing m/s at lift-off. If a limit of the acceleration controller binds, widening it lengthens the jump.

Then a trace of the push (default configuration, no initial noise, --trace-distance, the stance that launches the
second jump): every 25 steps the commanded and the whole-body plan's base acceleration, the planned ground forces,
the number of motors whose feed-forward torque hit its limit, the QP status and the true base velocity. The
controller falls back to its preparation pose while the predicted lift-off point lies outside the kinematic box;
the trace shows for how much of the stance that happens.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402
from mjx_jump import cli  # noqa: E402
from mjx_jump.rollout import episode, zero_actor  # noqa: E402
from mjx_jump.config import env_preset  # noqa: E402
from mjx_jump.reports import git_revision as _git_revision  # noqa: E402
from mjx_jump.env import JumpEnv  # noqa: E402
from mjx_jump.robot import TORQUE_LIMIT  # noqa: E402

SCRIPT = "forward_limit.py"
VARIANTS = ["default:", "wide_box_xy:accel.box_xy=(0.3,0.08)", "wide_box_z:accel.box_z=(0.08,0.45)",
            "double_acc:accel.max_lin_acc=(30.0,30.0,25.0)",
            "all_three:accel.box_xy=(0.3,0.08),accel.box_z=(0.08,0.45),accel.max_lin_acc=(30.0,30.0,25.0)",
            "per_axis:accel.per_axis_fallback=True"]


def parse_variant(text: str, base) -> tuple[str, dict]:
    name, items = cli.named_sets(text, "--variant")
    return name, T.parse_sets(items, base)


def record_variants(variants, values, axis: int, trials: int, jumps: int, seed: int):
    """For each (name, overrides) of `variants`: the controller alone on `jumps` identical jumps whose task has
    `values[i]` on `axis` (0 forward distance, 2 yaw), `trials` initial states per value (trial_keys(seed), the same
    in every variant); rows of the batch are value-major. Yields (name, overrides, env, trajectories)."""
    keys = np.tile(np.asarray(T.trial_keys(seed, trials)), (len(values), 1))
    tasks = np.zeros((len(values) * trials, jumps, 3), np.float32)
    tasks[:, :, axis] = np.repeat(values, trials)[:, None]
    template = tuple(tuple(1.0 if i == axis else 0.0 for i in range(3)) for _ in range(jumps))
    for name, ov in variants:
        env = JumpEnv(env_preset("controller_only", tasks=template, **ov))
        yield name, ov, env, T.record(env, keys=keys, tasks=tasks)


def push_trace(distance: float, every: int = 25) -> list[dict]:
    """The stance launching the second of two `distance` m forward jumps, controller alone, default config."""
    import jax
    import jax.numpy as jnp

    env = JumpEnv(env_preset("controller_only", tasks=((distance, 0.0, 0.0),) * 2, init_joint_noise=0.0,
                             init_yaw_range=0.0))

    def collect(t):
        w = t.pending.act.wbc
        return {"a_cmd": w.base_acc_cmd[:3], "a_plan": w.base_acc[:3], "force_sum": jnp.sum(w.forces, 0),
                "torque_limited": jnp.sum(jnp.abs(w.tau_ff_raw) > jnp.asarray(TORQUE_LIMIT)),
                "qp_status": w.qp.status, "vel": t.next.stack.data.qvel[:3]}

    def run(key):
        return episode(env, zero_actor(env), key, collect=collect)[2]

    tr = jax.device_get(jax.jit(run)(jax.random.PRNGKey(0)))
    ns, nc = int(round(env.cfg.gait.stance / env.dt)), int(round((env.cfg.gait.stance + env.cfg.gait.swing) / env.dt))
    rows = []
    for k in range(nc, nc + ns, every):
        rows.append({"step": k, "time_left_s": round((nc + ns - k) * env.dt, 3),
                     **{key: np.round(np.asarray(v[k], np.float64), 2).tolist() for key, v in tr.items()}})
        r = rows[-1]
        print(f"[forward_limit] push, {r['time_left_s']:.2f} s left: a_cmd {r['a_cmd']}, a_plan {r['a_plan']}, "
              f"forces {r['force_sum']} N, torque-limited {r['torque_limited']}, v {r['vel']}", flush=True)
    return rows


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--distances", type=float, nargs="+", default=[0.6, 1.0, 1.5])
    p.add_argument("--jumps", type=int, default=2, help="consecutive identical jumps per episode")
    p.add_argument("--trials", type=int, default=3, help="episodes per distance (initial states of trial_keys)")
    p.add_argument("--variant", nargs="+", default=VARIANTS, metavar="NAME:FIELD=VALUE,...")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trace-distance", type=float, default=1.0, help="distance of the push trace (0: no trace)")
    p.add_argument("--out", default=os.path.join(T.RESULTS_DIR, "forward_limit.json"))
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    base = env_preset("controller_only", tasks=((1.0, 0.0, 0.0),) * a.jumps)
    variants = [parse_variant(v, base) for v in a.variant]
    rows = []
    for name, ov, env, tr in record_variants(variants, a.distances, 0, a.trials, a.jumps, a.seed):
        speed = np.linalg.norm(tr["lin_vel"][..., :2], axis=-1)  # (B, T)
        ns, nc = int(tr["n_stance"]), int(tr["n_cycle"])
        liftoff = [nc * j + ns - 1 for j in range(a.jumps)]
        for di, d in enumerate(a.distances):
            sl = slice(di * a.trials, (di + 1) * a.trials)
            stance = tr["stance"][sl].astype(bool)
            rows.append({
                "variant": name, "overrides": {k: v for k, v in ov.items()}, "distance_m": d,
                "needed_liftoff_speed_m_s": d / env.cfg.gait.swing,
                "landing_error_m": tr["jump_landing_error"][sl].tolist(),
                "jump_completed": tr["jump_completed"][sl].tolist(),
                "peak_stance_speed_m_s": float(np.max(np.where(stance, speed[sl], 0.0))),
                "liftoff_speed_m_s": speed[sl][:, liftoff].tolist(),
            })
            r = rows[-1]
            print(f"[forward_limit] {name} d={d}: landing error {np.round(r['landing_error_m'], 3).tolist()}, "
                  f"lift-off speed {np.round(r['liftoff_speed_m_s'], 2).tolist()} m/s (needed "
                  f"{r['needed_liftoff_speed_m_s']:.2f}), peak {r['peak_stance_speed_m_s']:.2f}", flush=True)
    trace = push_trace(a.trace_distance) if a.trace_distance > 0 else []
    out = {"command": T.command_line(SCRIPT, argv), "device": T.device_label(), "date": time.strftime("%Y-%m-%d"),
           "git_revision": _git_revision(),
           "wall_s_including_compile": round(time.perf_counter() - t0, 1), "what": __doc__.split("\n\n")[0],
           "gait": {"stance_s": base.gait.stance, "swing_s": base.gait.swing}, "rows": rows, "push_trace": {"distance_m": a.trace_distance, "rows": trace}}
    T.write_json(a.out, out)
    print(f"[forward_limit] wrote {a.out}", flush=True)
    return out


if __name__ == "__main__":
    main()
