"""Issue 6: wall-clock time from start (compile included) until the ARS-trained residual reaches the paper's Table 1.

    python benchmarks/time_to_table.py --run-dir runs/ttt --out benchmarks/results/time_to_table.json
        [--eval-every 5] [--trials 100] [--max-minutes 10] [--keep-training] [--set ars.num_directions=512 ars.top_directions=256 ...]

Trains the `residual` preset (or --preset residual_plus) with `python -m mjx_jump.train` (GPU-sized ARS settings, `--size gpu`, plus --set
overrides) in this process, into --run-dir with a checkpoint every --eval-every iterations, and at each of them
evaluates the centre policy with `evaluate.success_table` (--trials trials of 5 consecutive jumps per Table-1 task) beside the controller alone on the same trials (common random
numbers). It stops when both hold:
  * every task's trial success is at least the paper's (forward 100 %, backward 80 %, left 100 %, right 100 %,
    jump-turn 100 %), and
  * the policy's mean episode return, pooled over those trials, exceeds the controller alone's
(the controller alone already meets the success rates in simulation, so the return criterion is what training
has to earn). Reports the time to that point, training env-steps/s, iterations/min, and the compile times.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from mjx_jump import evaluate, train  # noqa: E402
from mjx_jump.config import ENV_PRESETS  # noqa: E402
from mjx_jump.env import JumpEnv, make_env  # noqa: E402

# trainable presets whose policy is a residual on the controller: the controller alone is their baseline
RESIDUAL_PRESETS = [p for p in train.trainable_presets() if ENV_PRESETS[p].use_controller]
PAPER_TABLE = {"forward": 1.0, "backward": 0.8, "left": 1.0, "right": 1.0, "jump_turn": 1.0}


def pooled_return(table: dict) -> float:
    n = sum(r["trials"] for r in table.values())
    return sum(r["return"]["mean"] * r["trials"] for r in table.values()) / n


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", choices=sorted(train.SIZES), default="gpu")
    p.add_argument("--preset", choices=RESIDUAL_PRESETS, default="residual",
                   help="a trainable preset with the controller (the table compares it with the controller alone)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-every", type=int, default=5)
    p.add_argument("--trials", type=int, default=100)
    p.add_argument("--jumps-per-trial", type=int, default=5)
    p.add_argument("--tasks", nargs="+", default=list(PAPER_TABLE), help="Table-1 task names (thresholds: paper's)")
    p.add_argument("--max-iterations", type=int, default=1000)
    p.add_argument("--max-minutes", type=float, default=10.0)
    p.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default=None, help="JSON report")
    p.add_argument("--run-dir", required=True,
                   help="training run directory (checkpoints/, progress.csv, config.json as written by "
                        "python -m mjx_jump.train; `python -m mjx_jump.evaluate --checkpoint RUN_DIR` reads it)")
    p.add_argument("--keep-training", action="store_true",
                   help="go on training after the table is reached (until --max-iterations / --max-minutes)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --run-dir (time_to_table_s then counts from this call, not the run's start)")
    a = p.parse_args(argv)
    unknown = [t for t in a.tasks if t not in PAPER_TABLE]
    if unknown or a.eval_every < 1 or a.trials < 1 or a.max_minutes <= 0:
        p.error(f"--tasks must be among {list(PAPER_TABLE)} (got {unknown}); --eval-every, --trials >= 1; "
                "--max-minutes > 0")
    t_start = time.perf_counter()
    size = train.SIZES[a.size]
    env_ov, ars_ov = train.parse_overrides(a.overrides, a.preset, size["env"])
    env = make_env(a.preset, **{**size["env"], **env_ov})
    cfg = dataclasses.replace(size["ars"], seed=a.seed, **ars_ov).validate()
    eval_env = JumpEnv(evaluate.trial_env_config(env.cfg, a.jumps_per_trial))
    t0 = time.perf_counter()
    baseline = evaluate.success_table(eval_env, None, None, a.tasks, a.trials, a.seed)
    first_eval = time.perf_counter() - t0  # includes the evaluation's compile
    base_ret = pooled_return(baseline)
    print(f"[time_to_table] controller-only eval {first_eval:.1f} s, pooled return {base_ret:.1f}", flush=True)
    log, rows, reached = [], [], []

    def on_iteration(state, row) -> bool:
        rows.append(row)
        it = int(row["iteration"])
        if it % a.eval_every:
            return False
        table = evaluate.success_table(eval_env, state.params, state.normalizer, a.tasks, a.trials, a.seed)
        ret = pooled_return(table)
        ok = all(table[t]["trial_success_rate"] >= PAPER_TABLE[t] for t in a.tasks) and ret > base_ret
        ev = {"iteration": it, "elapsed_s": time.perf_counter() - t_start, "pooled_return": ret,
              "success": {t: table[t]["trial_success_rate"] for t in a.tasks},
              "accurate": {t: table[t]["accurate_trial_rate"] for t in a.tasks}, "reached": ok}
        log.append(ev)
        print(f"[time_to_table] iter {it}: {ev['elapsed_s']:.0f} s, return {ret:.1f} (controller {base_ret:.1f}), "
              f"success {ev['success']}", flush=True)
        if ok:
            reached.append(ev)
        return ok and not a.keep_training

    remaining = a.max_minutes - (time.perf_counter() - t_start) / 60.0
    train_argv = ["--size", a.size, "--preset", a.preset, "--seed", str(a.seed), "--out", a.run_dir,
                  "--iterations", str(a.max_iterations), "--checkpoint-every", str(a.eval_every),
                  "--time-limit", f"{max(remaining, 0.01):.3f}", "--no-progress"]
    if a.resume:
        train_argv.append("--resume")
    if a.overrides:
        train_argv += ["--set", *a.overrides]
    state = train.main(train_argv, on_iteration=on_iteration)
    train_s = sum(float(r["wall_s"]) for r in rows)
    steps = sum(float(r["env_steps"]) for r in rows)
    reached = reached[0] if reached else None
    dev = jax.devices()[0]
    out = {"command": "python benchmarks/time_to_table.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "preset": a.preset, "device": dev.device_kind, "n_devices": len(jax.devices()), "date": time.strftime("%Y-%m-%d"),
           "ars": dataclasses.asdict(cfg), "episode_steps": env.episode_steps,
           "train_compile_s": rows[0]["compile_s"] if rows else None, "run_dir": a.run_dir, "controller_eval_s": first_eval, "controller_return": base_ret,
           "controller_success": {t: baseline[t]["trial_success_rate"] for t in a.tasks},
           "iterations": int(state.iteration), "train_env_steps_per_s": steps / train_s if train_s else None,
           "iterations_per_min": 60 * len(rows) / train_s if train_s else None,
           "time_to_table_s": None if reached is None else reached["elapsed_s"], "reached": reached,
           "evaluations": log, "wall_s": time.perf_counter() - t_start}
    if a.out:
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o))
    print(f"[time_to_table] time to table: {out['time_to_table_s']} s after {out['iterations']} iterations", flush=True)
    return out


if __name__ == "__main__":
    main()
