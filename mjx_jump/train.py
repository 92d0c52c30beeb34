"""Training entry point: `python -m mjx_jump.train --preset residual --seed 0 --out runs/NAME [overrides]`."""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import sys
import time

import jax
import jax.numpy as jnp

from mjx_jump import ars, checkpoint, cli, policy
from mjx_jump.config import ENV_PRESETS, ConfigError, env_preset, from_json, to_json
from mjx_jump.config import parse_overrides as parse_overrides_of
from mjx_jump.env import make_env
from mjx_jump.rollout import episode, policy_actor

RUN_FILES = ("config.json", "progress.csv", "checkpoints", "tb")  # what a run directory holds

# --size: ARS preset, env overrides, iterations, checkpoint interval.
SIZES = {
    # 2 CPU cores: one in-place jump per episode (750 steps), N=4 -> 9 rollouts/iteration, a few minutes in all.
    "cpu": {"ars": ars.ARS_PRESETS["cpu"], "env": {"tasks": ((0.0, 0.0, 0.0),)}, "iterations": 8,
            "checkpoint_every": 2},
    # One GPU: the paper's 5-jump episodes (2750 steps), N=256 -> 513 rollouts/iteration.
    "gpu": {"ars": ars.ARS_PRESETS["gpu"], "env": {}, "iterations": 500, "checkpoint_every": 10},
    # One GPU, the whole task space (--preset versatile): N=2048 -> 4097 rollouts/iteration (ars.ARS_PRESETS says
    # why), the paper's 5-jump episode length; a checkpoint every 5 iterations so a call cut off at its
    # limit loses little (--time-limit stops cleanly; --resume continues).
    "gpu_versatile": {"ars": ars.ARS_PRESETS["gpu_versatile"], "env": {}, "iterations": 2000,
                      "checkpoint_every": 5},
    # Two CPU cores, the whole task space (--preset versatile): N=16 on common tasks, 2 episodes each -> 66 rollouts
    # of the 5-jump episode per iteration. A check of the task-space training path, not a way to a policy: with
    # 8 of 16 directions in a 9k-parameter space each update is mostly noise (experiments/RESULTS.md).
    "cpu_versatile": {"ars": ars.ARS_PRESETS["cpu_versatile"], "env": {}, "iterations": 500,
                      "checkpoint_every": 2},
}
CSV_FIELDS = ["iteration", "wall_s", "episodes_per_s", "env_steps_per_s", "return_mean", "return_max",
              "return_min", "return_center", "sigma_r", "update_norm", "param_norm", "nonfinite_returns",
              "update_skipped", "episodes", "env_steps", "live_steps", "ep_len_mean", "total_env_steps"]


def trainable_presets() -> list[str]:
    return [p for p in ("residual", "policy_only", "e2e", "residual_plus", "versatile") if p in ENV_PRESETS]


# --------------------------------------------------------------------------------------------- config overrides
def parse_overrides(items: list[str], preset: str, env_base: dict) -> tuple[dict, dict]:
    """['env.tasks=((0,0,0),)', 'ars.num_directions=8', ...] -> (env overrides, ARS overrides) (config.parse_overrides
    on the preset's EnvConfig with `env_base` applied and on ARSConfig)."""
    ov = parse_overrides_of(items, {"env": env_preset(preset, **env_base), "ars": ars.ARSConfig()})
    return ov["env"], ov["ars"]


# --------------------------------------------------------------------------------------------------- evaluation
def make_evaluate(env, hidden: int = policy.HIDDEN):
    """`evaluate(params (M, P), normalizer, keys (M, 2)) -> (returns (M,), obs stats (M,))`: one episode of
    `env.episode_steps` steps per row; return = sum of rewards; statistics of the observations the policy acted
    on while the env was not terminated."""
    def fold(acc, t):
        ret, st = acc
        return ret + t.next.reward, policy.add_sample(st, t.state.obs, t.state.done == 0)

    def one(flat, norm, key):
        init = (jnp.zeros((), jnp.float32), policy.init_normalizer(env.observation_size))
        _, (ret, st), _ = episode(env, policy_actor(flat, norm, hidden), key, fold=(init, fold))
        return ret, st

    return jax.vmap(one, in_axes=(0, None, 0))


# ------------------------------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m mjx_jump.train",
        description="Train the residual jumping policy with ARS V2-t (Yang et al. 2023, Training the Residual "
                    "Policy). Writes progress.csv, tb/ (TensorBoard), config.json and checkpoints/ in --out.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n"
               "  python -m mjx_jump.train --out runs/cpu_smoke                      # CPU default, minutes\n"
               "  python -m mjx_jump.train --size gpu --preset residual --seed 0 --out runs/res_s0\n"
               "  python -m mjx_jump.train --size gpu --out runs/res_s0 --resume     # continue after a stop\n"
               "  ... --set ars.num_directions=64 ars.top_directions=16 env.stack.wbc.qp_iterations=15\n"
               "  ... --set 'env.tasks=((0.0,0,0),(0.3,0,0))'")
    p.add_argument("--preset", default="residual",
                   help=f"env preset to train: {', '.join(trainable_presets())} (default residual). "
                        "controller_only has no policy: it is evaluation only.")
    p.add_argument("--seed", type=int, default=None, help="seed of the policy init and of ARS (default 0)")
    p.add_argument("--seeds", type=int, nargs="+", default=None, metavar="SEED",
                   help="train several seeds at once in ONE batched program (jax.vmap over the runs: one compile, "
                        "and on a GPU, where the stack is latency-bound, S seeds cost far less than S runs). Each "
                        "seed gets its own complete run directory OUT/sSEED (progress.csv, tb/, config.json, "
                        "checkpoints/), the same run as --seed SEED --out OUT/sSEED up to float round-off; "
                        "--resume continues all of them (same iteration). Not with --seed")
    p.add_argument("--out", required=True, help="run directory (created); logs, config and checkpoints go here")
    p.add_argument("--size", choices=sorted(SIZES), default="cpu",
                   help="cpu (default): N=4, b=2, one in-place jump (750 steps), 8 iterations, a few minutes on "
                        "2 cores. gpu: N=256, b=128, the paper's 5-jump episodes (2750 steps), 500 iterations. "
                        "gpu_versatile: N=2048, b=1024, 2000 iterations, a checkpoint every 5 (for --preset "
                        "versatile). cpu_versatile: N=16, b=8 on common tasks, 2 episodes each (--preset "
                        "versatile on a CPU: checks the task-space path; too few directions to learn).")
    p.add_argument("--iterations", type=int, default=None,
                   help="total ARS iterations to reach (with --resume: including those already done); "
                        "default from --size")
    p.add_argument("--resume", action="store_true",
                   help="continue from the latest checkpoint in --out/checkpoints (same --preset/--size/--seed/"
                        "--set as the original run, else an error); starts fresh if there is none")
    p.add_argument("--checkpoint-every", type=int, default=None,
                   help="save a checkpoint every K iterations (and after the last); default from --size")
    p.add_argument("--keep", type=int, default=3, help="keep the last M checkpoints (default 3)")
    p.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="override config fields, validated: env.FIELD=VALUE (EnvConfig, dotted for nested, e.g. "
                        "env.init_yaw_range=0.5) or ars.FIELD=VALUE (ARSConfig: num_directions, top_directions, "
                        "step_size, noise_std, episodes_per_direction, normalize_observations, eval_center, "
                        "common_tasks, seed); values are Python literals")
    p.add_argument("--hidden", type=int, default=policy.HIDDEN, metavar="H",
                   help=f"hidden units of the residual MLP (default {policy.HIDDEN}, the paper's). A small layer "
                        "(e.g. 8-16) has few enough parameters for the few directions of a CPU-sized run to "
                        "carry a gradient; evaluate, export and deploy read it from the run")
    p.add_argument("--time-limit", type=float, default=None, metavar="MINUTES",
                   help="stop cleanly (checkpoint saved) before an iteration that would end past this many minutes "
                        "of wall-clock time from the start (compile included); --resume continues later")
    p.add_argument("--no-progress", action="store_true", help="no tqdm progress bar (one log line per iteration)")
    return p


def resolve(args) -> dict:
    """Validated run configuration from parsed args (raises ConfigError naming the bad field)."""
    if args.preset == "controller_only":
        raise ConfigError("--preset controller_only is the hand-designed controller alone (no policy): it is "
                          "evaluation only, there is nothing to train. Train 'residual' or 'policy_only'.")
    if args.preset not in trainable_presets():
        raise ConfigError(f"--preset {args.preset!r}: trainable presets are {trainable_presets()}")
    size = SIZES[args.size]
    env_ov, ars_ov = parse_overrides(args.overrides, args.preset, size["env"])
    env_overrides = {**size["env"], **env_ov}
    env_cfg = env_preset(args.preset, **env_overrides)
    if args.seed is not None and args.seeds is not None:
        raise ConfigError("--seed and --seeds: give one of them (--seeds trains several seeds in one program)")
    seeds = list(args.seeds) if args.seeds is not None else [0 if args.seed is None else args.seed]
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {seeds}: each seed at most once")
    for sd in seeds:
        if not 0 <= sd <= 2 ** 31 - 1:
            raise ConfigError(f"--seed(s) {sd}: allowed range is 0 .. {2 ** 31 - 1}")
    ars_cfg = dataclasses.replace(size["ars"], seed=seeds[0])
    try:
        ars_cfg = dataclasses.replace(ars_cfg, **ars_ov).validate()
    except TypeError as e:
        raise ConfigError(f"--set ars.*: {e}") from None
    if "seed" in ars_ov:
        if args.seeds is not None:
            raise ConfigError("--set ars.seed with --seeds: give the seeds with --seeds alone")
        seeds = [ars_cfg.seed]
    iterations = size["iterations"] if args.iterations is None else args.iterations
    every = size["checkpoint_every"] if args.checkpoint_every is None else args.checkpoint_every
    for name, v in (("--iterations", iterations), ("--checkpoint-every", every), ("--keep", args.keep)):
        if v < 1:
            raise ConfigError(f"{name} = {v}: must be >= 1")
    if args.time_limit is not None and not args.time_limit > 0:
        raise ConfigError(f"--time-limit = {args.time_limit}: must be > 0 minutes")
    if not 1 <= args.hidden <= 4096:
        raise ConfigError(f"--hidden = {args.hidden}: allowed range is 1 .. 4096")
    return {"preset": args.preset, "size": args.size, "env_cfg": env_cfg, "env_overrides": env_overrides,
            "ars_cfg": ars_cfg, "seeds": seeds, "iterations": iterations, "checkpoint_every": every, "keep": args.keep,
            "hidden": args.hidden}


def _read_csv(path: str, upto: int) -> list[dict]:
    """Rows of iterations 1..`upto` (the restored checkpoint) of an earlier progress.csv, one per iteration (the
    last written wins); rows past it, and a torn last line left by a kill mid-write, are dropped."""
    if not os.path.exists(path):
        return []
    rows = {}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            if None in r or None in r.values() or not r["iteration"].isdigit():
                continue
            if 1 <= int(r["iteration"]) <= upto:
                rows[int(r["iteration"])] = r
    return [rows[i] for i in sorted(rows)]


def _write_csv_atomic(path: str, rows: list[dict]):
    """Header + `rows`, written to a temporary file and renamed over `path` (a kill leaves old or new, never
    a truncated log)."""
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def current_record(saved: dict) -> dict:
    """A checkpoint's compatibility record as this version writes it: its env and ARS configs read back through the
    config round-trip, so a field added since (with the default that keeps its old behaviour) compares equal and only
    real changes refuse a resume. A record that no longer reads (a field removed) is compared as stored."""
    try:
        return {**saved, "env": to_json(from_json(saved["env"])),
                "ars": to_json(from_json(saved["ars"], ars.ARSConfig()))}
    except (KeyError, TypeError, ConfigError):
        return saved


def _open_run(out: str, run: dict, ars_cfg: ars.ARSConfig, env, resume: bool, fail) -> dict:
    """One seed's run directory: checkpoint manager, the compatibility record, and the initial or restored state."""
    obs_size, act_size, hidden = env.observation_size, env.action_size, run["hidden"]
    compat = {"preset": run["preset"], "env": to_json(run["env_cfg"]), "ars": to_json(ars_cfg),
              "obs_size": obs_size, "act_size": act_size, "hidden": hidden,
              "param_count": policy.param_count(obs_size, act_size, hidden)}
    found = [f for f in RUN_FILES if os.path.exists(os.path.join(out, f))]
    if found and not resume:
        fail(f"{out} already holds a training run ({', '.join(found)}); pass --resume to continue it, or choose "
             "a new or empty --out (nothing was written)")
    os.makedirs(out, exist_ok=True)
    mngr = checkpoint.make_manager(os.path.join(out, "checkpoints"), every=run["checkpoint_every"], keep=run["keep"])
    params0 = policy.init_params(jax.random.fold_in(jax.random.PRNGKey(ars_cfg.seed), 1), obs_size, act_size, hidden)
    state = ars.init_state(ars_cfg, params0, obs_size)
    last = checkpoint.latest_step(mngr)
    if last is not None and not resume:
        fail(f"{out} already has checkpoints (latest: iteration {last}); pass --resume to continue or "
             "choose another --out")
    if last is not None:
        try:
            state = checkpoint.restore(mngr, state, compat, normalize=current_record)
        except checkpoint.CheckpointMismatch as e:
            sys.exit(f"error: {e}\n(pass the same --preset/--size/--seed/--set as the original run; see "
                     f"{os.path.join(out, 'config.json')})")
        except checkpoint.CheckpointCorrupt as e:
            sys.exit(f"error: {e}")
    return {"out": out, "seed": ars_cfg.seed, "compat": compat, "mngr": mngr, "state": state,
            "start": int(state.iteration)}


def main(argv=None, on_iteration=None) -> ars.ARSState:
    """The CLI. SIGINT (Ctrl-C) and SIGTERM (kill, timeout, schedulers) during training let the iteration in hand
    finish and save its checkpoint, then exit with 128 + the signal number after one line saying so; before
    training starts they exit at once (nothing to save). `on_iteration(state, row) -> bool`, if given, is called
    after every iteration's checkpoint with the CSV row (plus `compile_s` and `elapsed_s` since this call
    began); True stops training there (the final checkpoint is still written). `benchmarks/time_to_table.py`
    evaluates through it. Returns the final state (with --seeds: the seeds' states stacked on a leading axis, in
    --seeds order)."""
    with cli.SignalStop() as stop:
        try:
            return _main(argv, on_iteration, stop)
        except cli.Interrupted as e:
            stop.caught()
            print(f"[train] stopped by {e.name} {e.detail or 'before training started; nothing to save'}",
                  file=sys.stderr, flush=True)
            raise SystemExit(e.exit_code) from None


def _main(argv, on_iteration, stop: cli.SignalStop) -> ars.ARSState:
    t_call = time.perf_counter()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        run = resolve(args)
        cli.writable_dir(args.out, "--out")
    except ConfigError as e:
        parser.error(str(e))
    batched = args.seeds is not None
    if batched and on_iteration is not None:
        raise ValueError("train.main: on_iteration is for single-seed runs (--seed), not --seeds")
    env = make_env(run["preset"], **run["env_overrides"])
    ars_cfg = run["ars_cfg"]
    out = os.path.abspath(args.out)
    runs = [_open_run(os.path.join(out, f"s{sd}") if batched else out, run, dataclasses.replace(ars_cfg, seed=sd),
                      env, args.resume, parser.error) for sd in run["seeds"]]
    starts = {r["start"] for r in runs}
    if len(starts) > 1:
        sys.exit("error: the seeds' checkpoints are at different iterations ("
                 + ", ".join(f"s{r['seed']}: {r['start']}" for r in runs) + "); --seeds resumes them together only "
                 "from the same iteration (resume each with --seed SEED --out DIR/sSEED --resume)")
    start = starts.pop()
    if start >= run["iterations"]:
        print(f"[train] {out} is already at iteration {start} (--iterations {run['iterations']}): nothing to "
              "train; raise --iterations to continue", flush=True)
        return ars.stack_states([r["state"] for r in runs]) if batched else runs[0]["state"]
    for r in runs:
        info = {**r["compat"], "size": run["size"], "seed": r["seed"], "iterations": run["iterations"],
                "checkpoint_every": run["checkpoint_every"], "keep": run["keep"],
                "episode_steps": env.episode_steps, "devices": [str(d) for d in jax.devices()],
                "argv": list(sys.argv[1:] if argv is None else argv), "resumed_from": start,
                "batched_seeds": run["seeds"] if batched else None}
        with open(os.path.join(r["out"], "config.json"), "w") as f:
            json.dump(info, f, indent=2)

    mesh = ars.make_mesh()
    repl = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    it_fn = ars.make_iteration(ars_cfg, make_evaluate(env, run["hidden"]), mesh, batched=batched)
    state = ars.stack_states([r["state"] for r in runs]) if batched else runs[0]["state"]
    state = jax.device_put(state, repl)
    seeds_txt = f"seeds {run['seeds']} batched" if batched else f"seed {ars_cfg.seed}"
    print(f"[train] {run['preset']} / {run['size']}: N={ars_cfg.num_directions} b={ars_cfg.top_directions} "
          f"E={ars_cfg.episodes_per_direction}, {env.episode_steps} steps/episode, "
          f"{runs[0]['compat']['param_count']} params, {seeds_txt}, {len(jax.devices())} device(s); iterations "
          f"{start} -> {run['iterations']}; out {out}", flush=True)
    t0 = time.perf_counter()
    deadline = None if args.time_limit is None else t0 + 60.0 * args.time_limit
    step = it_fn.lower(state).compile()
    compile_s = time.perf_counter() - t0
    print(f"[train] compiled in {compile_s:.1f} s", flush=True)

    from tensorboardX import SummaryWriter
    from tqdm import tqdm

    for r in runs:
        r["csv"] = os.path.join(r["out"], "progress.csv")
        _write_csv_atomic(r["csv"], _read_csv(r["csv"], start) if start else [])  # rows past the checkpoint go
        r["tb"] = SummaryWriter(os.path.join(r["out"], "tb"), purge_step=start + 1 if start else None)
    bar = tqdm(range(start, run["iterations"]), initial=start, total=run["iterations"], desc="ARS",
               disable=args.no_progress, dynamic_ncols=True)
    files = []
    stop.defer()  # from here a signal lets the iteration in hand finish and save; the loop then stops
    try:
        files = [open(r["csv"], "a", newline="") for r in runs]
        writers = [csv.DictWriter(f, CSV_FIELDS) for f in files]
        dt = 0.0
        for _ in bar:
            if stop.requested:
                break
            t = time.perf_counter()
            if deadline is not None and t + dt > deadline:
                print(f"[train] --time-limit {args.time_limit} min reached after iteration "
                      f"{int(runs[0]['state'].iteration)}; --resume continues", flush=True)
                break
            state, m_all = step(state)
            m_all = jax.device_get(m_all)
            dt = time.perf_counter() - t
            msgs = []
            for k, (r, f, w) in enumerate(zip(runs, files, writers)):
                r["state"] = ars.unstack_state(state, k) if batched else state
                m = {key: float(v[k] if batched else v) for key, v in m_all.items()}
                it = int(r["state"].iteration)
                steps_per_iter = m["episodes"] * env.episode_steps
                row = {"iteration": it, "wall_s": dt, "episodes_per_s": len(runs) * m["episodes"] / dt,
                       "env_steps_per_s": len(runs) * steps_per_iter / dt, "env_steps": steps_per_iter,
                       "ep_len_mean": m["live_steps"] / m["episodes"], "total_env_steps": it * steps_per_iter,
                       **m}
                row = {key: row.get(key, "") for key in CSV_FIELDS}
                w.writerow(row)
                f.flush()
                for key, v in row.items():
                    if key != "iteration" and v != "":
                        r["tb"].add_scalar(f"ars/{key}", v, it)
                r["tb"].flush()
                checkpoint.save(r["mngr"], r["state"], r["compat"])
                msgs.append(f"{m['return_mean']:.1f}/{m['return_max']:.1f}")
            msg = (f"ret {' '.join(msgs)} eps/s {row['episodes_per_s']:.1f} "
                   f"steps/s {row['env_steps_per_s']:.0f}")
            if args.no_progress:
                print(f"[train] iter {it}: {msg}", flush=True)
            bar.set_postfix_str(msg)
            if on_iteration is not None and on_iteration(
                    state, {**row, "compile_s": compile_s, "elapsed_s": time.perf_counter() - t_call}):
                print(f"[train] stopped by the caller after iteration {it}", flush=True)
                break
    finally:
        bar.close()
        for f in files:
            f.close()
        for r in runs:
            r["tb"].close()
            checkpoint.save(r["mngr"], r["state"], r["compat"], force=True)
    if stop.requested:
        raise cli.Interrupted(stop.signum, f"after iteration {int(runs[0]['state'].iteration)}; checkpoint saved in "
                                           f"{out}; --resume continues")
    print(f"[train] done: iteration {int(runs[0]['state'].iteration)}, checkpoints {runs[0]['mngr'].all_steps()}"
          + (f" in each of {', '.join(os.path.relpath(r['out'], out) for r in runs)}" if batched else ""),
          flush=True)
    return state


if __name__ == "__main__":
    main()
