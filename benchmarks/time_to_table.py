"""Wall-clock time from start (compile included) until an ARS-trained residual meets a Table-1 criterion, and the
learning curve of success, accuracy and return on the way.

    python benchmarks/time_to_table.py --run-dir runs/ttt --out benchmarks/results/time_to_table.json
        [--preset residual|residual_plus|versatile] [--size gpu|gpu_versatile] [--criterion paper|accuracy]
        [--eval-every 5] [--trials 100] [--extra-tasks 0,0,1.571 ...] [--max-minutes 10] [--keep-training]
        [--resume] [--set ars.num_directions=512 ars.top_directions=256 ...]

Trains --preset with `python -m mjx_jump.train` (`--size`, plus --set overrides) in this process, into --run-dir
with a checkpoint every --eval-every iterations, and at each of them evaluates the centre policy with
`evaluate.success_table` (--trials trials of --jumps-per-trial consecutive jumps per task; the controller alone
once, on the same trials: common random numbers). It stops at the first evaluation that meets --criterion
(unless --keep-training), at --max-iterations, or when --max-minutes of this call are spent:

  * paper (default): every --tasks task's trial success is at least the paper's (forward 100 %, backward 80 %,
    left 100 %, right 100 %, jump-turn 100 %) and the policy's mean episode return, pooled over those trials,
    exceeds the controller alone's (the controller alone already meets the success rates in simulation, so the
    return is what training has to earn);
  * accuracy ("accurate on all five Table-1 tasks"): on every --tasks task, the accurate-landing rate is at least
    0.9 and the trial success rate at least 0.99 (ACCURATE_JUMP_RATE, ACCURATE_SUCCESS_RATE). The accurate-landing
    rate is the protocol's per-jump rate (`accurate_jump_rate`: accurate jumps / attempted jumps,
    ACCURACY_DEFINITION in mjx_jump/protocol.py); the per-trial rate (every jump of the trial accurate) is logged
    beside it.
Both criteria are evaluated and logged at every evaluation; --criterion picks the one that stops the run and
gives time_to_table_s. --extra-tasks are evaluated and logged with the others but are in neither criterion.

The learning curve lives in the run directory, so a call killed by a time limit keeps it and a --resume call
appends to it:
  * accuracy_curve.jsonl, one JSON line per evaluation: iteration, elapsed_s, training episodes and env-steps so
    far (progress.csv), per-task success / accurate-landing / accurate-trial rates and returns, the pooled
    return, both criteria;
  * accuracy_clock.jsonl, the elapsed time after every iteration;
  * accuracy_curve_meta.json, the evaluation settings, the controller-alone baseline and one record per call.
elapsed_s counts from the start of the run's first call (compile, the baseline's and every evaluation included):
a --resume call restarts the clock at its value at the checkpoint it restores and adds its own time (its compile
included); iterations past that checkpoint (lost with a killed call) and their evaluations are dropped, as train
drops their progress.csv rows. A resumed run that was trained without this script has no clock: it starts from
the progress.csv training time (flagged in the meta file).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from mjx_jump import checkpoint, evaluate, policy, train  # noqa: E402
from mjx_jump.config import ENV_PRESETS, ConfigError  # noqa: E402
from mjx_jump.env import JumpEnv, make_env  # noqa: E402

# trainable presets whose policy is a residual on the controller: the controller alone is their baseline
RESIDUAL_PRESETS = [p for p in train.trainable_presets() if ENV_PRESETS[p].use_controller]
PAPER_TABLE = {"forward": 1.0, "backward": 0.8, "left": 1.0, "right": 1.0, "jump_turn": 1.0}
from mjx_jump.protocol import ACCURATE_JUMP_RATE, ACCURATE_SUCCESS_RATE  # noqa: E402
CRITERIA = {
    "paper": "every task's trial success >= the paper's Table 1 (forward/left/right/jump-turn 100 %, backward "
             "80 %) and the pooled mean return > the controller alone's on the same trials",
    "accuracy": f"accurate on all five Table-1 tasks: on every task accurate_jump_rate >= {ACCURATE_JUMP_RATE:g} "
                f"and trial_success_rate >= {ACCURATE_SUCCESS_RATE:g}",
}
CURVE_FILE, CLOCK_FILE, META_FILE = "accuracy_curve.jsonl", "accuracy_clock.jsonl", "accuracy_curve_meta.json"
# evaluation settings a --resume call must share with the run's first call (else its curve would mix protocols)
SHARED_SETTINGS = ("preset", "size", "seed", "overrides", "tasks", "extra_tasks", "trials", "jumps_per_trial")


def pooled_return(table: dict) -> float:
    n = sum(r["trials"] for r in table.values())
    return sum(r["return"]["mean"] * r["trials"] for r in table.values()) / n


def rates(table: dict) -> dict:
    """Per-task rates of a `success_table` result, as logged in CURVE_FILE."""
    return {"success": {t: r["trial_success_rate"] for t, r in table.items()},
            "accurate_jump": {t: r["accurate_jump_rate"] for t, r in table.items()},
            "accurate_trial": {t: r["accurate_trial_rate"] for t, r in table.items()},
            "return": {t: r["return"]["mean"] for t, r in table.items()}}


def meets(criterion: str, ev: dict, tasks, controller_return: float | None = None) -> bool:
    """Whether the evaluation `ev` (rates() keys plus pooled_return) meets `criterion` on `tasks` (see CRITERIA)."""
    if criterion == "paper":
        return (all(ev["success"][t] >= PAPER_TABLE[t] for t in tasks)
                and controller_return is not None and ev["pooled_return"] > controller_return)
    if criterion == "accuracy":
        return all(ev["success"][t] >= ACCURATE_SUCCESS_RATE and ev["accurate_jump"][t] >= ACCURATE_JUMP_RATE
                   for t in tasks)
    raise ValueError(f"criterion {criterion!r}: one of {list(CRITERIA)}")


# ------------------------------------------------------------------------------------- the run directory's curve
def read_jsonl(path: str, upto: int | None = None) -> list[dict]:
    """Records of a JSON-lines file with iteration <= `upto` (all if None), one per iteration (the last written
    wins), in iteration order; a torn last line left by a kill mid-write is dropped."""
    if not os.path.exists(path):
        return []
    out = {}
    with open(path) as f:
        for line in f:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(rec, dict) and isinstance(rec.get("iteration"), int) and (upto is None
                                                                                      or rec["iteration"] <= upto):
                out[rec["iteration"]] = rec
    return [out[i] for i in sorted(out)]


def write_jsonl_atomic(path: str, records: list[dict]) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        for r in records:
            f.write(json.dumps(r, default=_json_default) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def append_jsonl(path: str, record: dict) -> None:
    """One line, flushed to disk before returning (a kill afterwards keeps it)."""
    with open(path, "a") as f:
        f.write(json.dumps(record, default=_json_default) + "\n")
        f.flush()
        os.fsync(f.fileno())


def progress_rows(run_dir: str, upto: int) -> list[dict]:
    """progress.csv rows of iterations 1..`upto` (what train keeps on resuming from checkpoint `upto`)."""
    path = os.path.join(run_dir, "progress.csv")
    if not os.path.exists(path):
        return []
    rows = {}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            if None in r or None in r.values() or not str(r.get("iteration", "")).isdigit():
                continue
            if 1 <= int(r["iteration"]) <= upto:
                rows[int(r["iteration"])] = r
    return [rows[i] for i in sorted(rows)]


def resume_start(run_dir: str) -> int:
    """The iteration `train --resume` restores in `run_dir` (its latest checkpoint; 0 if none)."""
    d = os.path.join(run_dir, "checkpoints")
    if not os.path.isdir(d):
        return 0
    step = checkpoint.latest_step(checkpoint.make_manager(d, every=1, keep=10 ** 9))
    return 0 if step is None else int(step)


def resume_curve(run_dir: str, start: int) -> dict:
    """The curve of `run_dir` as of checkpoint `start`: its evaluations and clock rows up to `start` (the files
    rewritten without those past it), the clock's value there (`offset_s`) and where it came from, and the
    training totals (episodes, env-steps, ARS iteration time) of progress.csv up to `start`."""
    rows = progress_rows(run_dir, start)
    evals = read_jsonl(os.path.join(run_dir, CURVE_FILE), start)
    clock = read_jsonl(os.path.join(run_dir, CLOCK_FILE), start)
    write_jsonl_atomic(os.path.join(run_dir, CURVE_FILE), evals)
    write_jsonl_atomic(os.path.join(run_dir, CLOCK_FILE), clock)
    k, offset, source = 0, 0.0, "none"
    if clock:
        k, offset, source = clock[-1]["iteration"], float(clock[-1]["elapsed_s"]), "clock"
    # iterations after the last clock row (a kill between checkpoint and hook, or a run trained without this
    # script): their training time only
    extra = [float(r["wall_s"]) for r in rows if int(r["iteration"]) > k]
    if extra:
        offset += sum(extra)
        source = "clock+progress.csv" if clock else "progress.csv (earlier calls' compile and evaluations unknown)"
    return {"evaluations": evals, "offset_s": offset if start else 0.0, "clock_source": source if start else "none",
            "episodes": sum(float(r["episodes"]) for r in rows), "env_steps": sum(float(r["env_steps"]) for r in rows),
            "train_s": sum(float(r["wall_s"]) for r in rows)}


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _write_json(path: str, obj: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, default=_json_default)
        f.write("\n")
    os.replace(tmp, path)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", choices=sorted(train.SIZES), default="gpu")
    p.add_argument("--preset", choices=RESIDUAL_PRESETS, default="residual",
                   help="a trainable preset with the controller (the table compares it with the controller alone)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hidden", type=int, default=policy.HIDDEN, help="hidden units of the residual MLP (train --hidden)")
    p.add_argument("--criterion", choices=sorted(CRITERIA), default="paper",
                   help=("what stops the run and gives time_to_table_s: "
                         + "; ".join(f"{k}: {v}" for k, v in CRITERIA.items())).replace("%", "%%"))
    p.add_argument("--eval-every", type=int, default=5)
    p.add_argument("--trials", type=int, default=100)
    p.add_argument("--jumps-per-trial", type=int, default=5)
    p.add_argument("--tasks", nargs="+", default=list(PAPER_TABLE), help="Table-1 task names (thresholds: paper's)")
    p.add_argument("--extra-tasks", nargs="+", default=[], metavar="TASK",
                   help="more tasks to evaluate and log (not in the criteria): names of evaluate.TASKS or "
                        "'dx,dy,dyaw' per jump (metres forward, metres left, radians), e.g. 0,0,1.571 (a 90 deg "
                        "turn) or 0.6,0,0. Table 1's forward task is already the 1 m forward jump")
    p.add_argument("--max-iterations", type=int, default=1000)
    p.add_argument("--max-minutes", type=float, default=10.0, help="wall-clock budget of this call")
    p.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default=None, help="JSON report")
    p.add_argument("--run-dir", required=True,
                   help="training run directory (checkpoints/, progress.csv, config.json as written by "
                        "python -m mjx_jump.train; `python -m mjx_jump.evaluate --checkpoint RUN_DIR` reads it), "
                        f"and the learning curve ({CURVE_FILE}, {CLOCK_FILE}, {META_FILE})")
    p.add_argument("--keep-training", action="store_true",
                   help="go on training after the criterion is met (until --max-iterations / --max-minutes)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --run-dir and append to its curve (elapsed time counts from the run's "
                        "first call)")
    return p


def main(argv=None) -> dict:
    t_start = time.perf_counter()
    p = build_parser()
    a = p.parse_args(argv)
    unknown = [t for t in a.tasks if t not in PAPER_TABLE]
    if unknown or a.eval_every < 1 or a.trials < 1 or a.max_minutes <= 0:
        p.error(f"--tasks must be among {list(PAPER_TABLE)} (got {unknown}); --eval-every, --trials >= 1; "
                "--max-minutes > 0")
    try:
        extra = dict(evaluate.parse_task(t, "--extra-tasks") for t in a.extra_tasks)
    except ConfigError as e:
        p.error(str(e))
    if set(extra) & set(a.tasks):
        p.error(f"--extra-tasks {sorted(set(extra) & set(a.tasks))}: already in --tasks")
    run_dir = os.path.abspath(a.run_dir)
    ours = [f for f in (CURVE_FILE, CLOCK_FILE, META_FILE, *train.RUN_FILES)
            if os.path.exists(os.path.join(run_dir, f))]
    if ours and not a.resume:
        p.error(f"{run_dir} already holds a run ({', '.join(ours)}); pass --resume to continue it and its curve, or "
                "choose a new or empty --run-dir (nothing was written)")
    settings = {"preset": a.preset, "size": a.size, "seed": a.seed, "overrides": list(a.overrides),
                "tasks": list(a.tasks), "extra_tasks": {k: list(v) for k, v in extra.items()}, "trials": a.trials,
                "jumps_per_trial": a.jumps_per_trial}
    meta_path = os.path.join(run_dir, META_FILE)
    meta = None
    if a.resume and os.path.exists(meta_path):
        with open(meta_path) as f:
            meta = json.load(f)
    if meta is not None:
        diff = [k for k in SHARED_SETTINGS if meta["settings"].get(k) != settings[k]]
        if diff:
            p.error("--resume: " + "; ".join(f"{k} was {meta['settings'].get(k)!r}, now {settings[k]!r}" for k in diff)
                    + f" (the curve's evaluation settings are in {meta_path}; keep them, or use a new --run-dir)")
    os.makedirs(run_dir, exist_ok=True)
    start = resume_start(run_dir) if a.resume else 0
    past = resume_curve(run_dir, start) if a.resume else {
        "evaluations": [], "offset_s": 0.0, "clock_source": "none", "episodes": 0.0, "env_steps": 0.0, "train_s": 0.0}
    offset = past["offset_s"]

    def elapsed() -> float:
        return offset + time.perf_counter() - t_start

    size = train.SIZES[a.size]
    env_ov, ars_ov = train.parse_overrides(a.overrides, a.preset, size["env"])
    env = make_env(a.preset, **{**size["env"], **env_ov})
    cfg = dataclasses.replace(size["ars"], seed=a.seed, **ars_ov).validate()
    eval_env = JumpEnv(evaluate.trial_env_config(env.cfg, a.jumps_per_trial))
    eval_tasks = {**{t: evaluate.TASKS[t] for t in a.tasks}, **extra}
    dev = jax.devices()[0]
    if meta is None or meta.get("baseline") is None:
        t0 = time.perf_counter()
        table = evaluate.success_table(eval_env, None, None, eval_tasks, a.trials, a.seed)
        base = {**rates(table), "pooled_return": pooled_return({t: table[t] for t in a.tasks}),
                "eval_s": time.perf_counter() - t0, "device": dev.device_kind}  # eval_s includes its compile
        meta = {"settings": settings, "criteria": CRITERIA, "criterion_tasks": list(a.tasks),
                "accuracy_definition": evaluate.ACCURACY_DEFINITION, "accurate_landing_rate": "accurate_jump_rate",
                "baseline": base, "calls": []}
        print(f"[time_to_table] controller-only eval {base['eval_s']:.1f} s, pooled return "
              f"{base['pooled_return']:.1f}", flush=True)
    base = meta["baseline"]
    base_ret = base["pooled_return"]
    call = len(meta["calls"])
    meta["calls"].append({"call": call, "date": time.strftime("%Y-%m-%d %H:%M:%S"), "device": dev.device_kind,
                          "n_devices": len(jax.devices()), "start_iteration": start, "offset_s": offset,
                          "clock_source": past["clock_source"], "criterion": a.criterion,
                          "eval_every": a.eval_every, "command": _command(argv)})
    _write_json(meta_path, meta)
    log = list(past["evaluations"])
    totals = {k: past[k] for k in ("episodes", "env_steps", "train_s")}
    rows = []

    def first_met(criterion):
        return next((ev for ev in log if ev["meets"][criterion]), None)

    def on_iteration(state, row) -> bool:
        rows.append(row)
        it = int(row["iteration"])
        for k, col in (("episodes", "episodes"), ("env_steps", "env_steps"), ("train_s", "wall_s")):
            totals[k] += float(row[col])
        ok = False
        if it % a.eval_every == 0:
            t0 = time.perf_counter()
            # on the host, as the baseline's zeros: the training state's mesh sharding would compile the
            # evaluation a second time
            params, norm = jax.device_get((state.params, state.normalizer))
            table = evaluate.success_table(eval_env, params, norm, eval_tasks, a.trials, a.seed, hidden=a.hidden)
            ev = {"iteration": it, "elapsed_s": None, "call": call, "call_elapsed_s": None,
                  "eval_s": time.perf_counter() - t0, **totals, **rates(table),
                  "pooled_return": pooled_return({t: table[t] for t in a.tasks}), "controller_return": base_ret}
            ev["min_accurate_jump"] = min(ev["accurate_jump"][t] for t in a.tasks)
            ev["min_success"] = min(ev["success"][t] for t in a.tasks)
            ev["meets"] = {c: meets(c, ev, a.tasks, base_ret) for c in CRITERIA}
            call_s = time.perf_counter() - t_start  # one clock read: elapsed_s is offset_s + call_elapsed_s
            ev["elapsed_s"], ev["call_elapsed_s"] = offset + call_s, call_s
            ok = ev["meets"][a.criterion]
            ev["reached"] = ok
            append_jsonl(os.path.join(run_dir, CURVE_FILE), ev)
            log.append(ev)
            print(f"[time_to_table] iter {it}: {ev['elapsed_s']:.0f} s, {ev['episodes']:.0f} episodes, return "
                  f"{ev['pooled_return']:.1f} (controller {base_ret:.1f}), success {ev['success']}, accurate "
                  f"(per jump) {ev['accurate_jump']}, {a.criterion} criterion {'met' if ok else 'not met'}",
                  flush=True)
        append_jsonl(os.path.join(run_dir, CLOCK_FILE), {"iteration": it, "elapsed_s": elapsed(), "call": call})
        return ok and not a.keep_training

    done_before = first_met(a.criterion)
    try:
        if done_before is not None and not a.keep_training:
            print(f"[time_to_table] {run_dir} met the {a.criterion} criterion at iteration "
                  f"{done_before['iteration']} ({done_before['elapsed_s']:.0f} s): nothing to train "
                  "(--keep-training goes on)", flush=True)
        else:
            remaining = a.max_minutes - (time.perf_counter() - t_start) / 60.0
            train_argv = ["--size", a.size, "--preset", a.preset, "--seed", str(a.seed), "--out", run_dir,
                          "--iterations", str(a.max_iterations), "--checkpoint-every", str(a.eval_every),
                          "--time-limit", f"{max(remaining, 0.01):.3f}", "--no-progress", "--hidden", str(a.hidden)]
            if a.resume:
                train_argv.append("--resume")
            if a.overrides:
                train_argv += ["--set", *a.overrides]
            train.main(train_argv, on_iteration=on_iteration)
    finally:  # also when training stops on a signal (train exits 128 + signal): the report of what was done
        out = report(a, argv, cfg, env, dev, meta, log, rows, start, totals, run_dir, t_start, elapsed())
    return out


def _command(argv) -> str:
    return "python benchmarks/time_to_table.py " + " ".join(argv if argv is not None else sys.argv[1:])


def report(a, argv, cfg, env, dev, meta, log, rows, start, totals, run_dir, t_start, elapsed_s) -> dict:
    train_s = sum(float(r["wall_s"]) for r in rows)
    steps = sum(float(r["env_steps"]) for r in rows)
    reached = next((ev for ev in log if ev["meets"][a.criterion]), None)
    base = meta["baseline"]
    out = {"command": _command(argv), "preset": a.preset, "size": a.size, "device": dev.device_kind,
           "n_devices": len(jax.devices()), "date": time.strftime("%Y-%m-%d"),
           "ars": dataclasses.asdict(cfg), "episode_steps": env.episode_steps,
           "criterion": a.criterion, "criterion_definition": CRITERIA[a.criterion], "criterion_tasks": list(a.tasks),
           "accurate_landing_rate": "accurate_jump_rate (per jump; ACCURACY_DEFINITION)",
           "accuracy_definition": evaluate.ACCURACY_DEFINITION,
           "train_compile_s": rows[0]["compile_s"] if rows else None, "run_dir": run_dir,
           "curve": os.path.join(run_dir, CURVE_FILE), "call": len(meta["calls"]) - 1, "resumed_from": start,
           "elapsed_offset_s": meta["calls"][-1]["offset_s"],
           "controller_eval_s": base["eval_s"], "controller_return": base["pooled_return"],
           "controller_success": base["success"], "controller_accurate_jump": base["accurate_jump"],
           "iterations": int(rows[-1]["iteration"]) if rows else start, "episodes": totals["episodes"],
           "train_env_steps_per_s": steps / train_s if train_s else None,
           "iterations_per_min": 60 * len(rows) / train_s if train_s else None,
           "time_to_table_s": None if reached is None else reached["elapsed_s"],
           "episodes_to_table": None if reached is None else reached["episodes"], "reached": reached,
           "evaluations": log, "wall_s": time.perf_counter() - t_start, "elapsed_s": elapsed_s}
    if a.out:
        _write_json(a.out, out)
    print(f"[time_to_table] time to the {a.criterion} criterion: {out['time_to_table_s']} s (from the run's start) "
          f"after {out['iterations']} iterations; curve {out['curve']}", flush=True)
    return out


if __name__ == "__main__":
    main()
