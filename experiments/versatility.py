"""Versatility protocols: omni-directional, continuous and jump-turn accuracy of one controller (+ policy).

    python experiments/versatility.py --checkpoint runs/versatile --trials 100            # the policy
    python experiments/versatility.py --trials 2                                          # the controller alone
    python experiments/versatility.py --preset controller_only --trials 2                 # the paper's controller
    python experiments/versatility.py --preset residual_plus --protocols omni continuous --trials 2

Protocols (task sets from mjx_jump.tasks; episodes through mjx_jump.evaluate's public functions; every trial
starts from evaluate.trial_keys(--seed, --trials), as Table 1):
  omni        --directions (12) headings x --distances (0.3 0.6 1.0 m), each trial --jumps-per-trial identical
              jumps (evaluate.success_table): success and accurate-landing rate per cell (evaluate.ACCURACY_DEFINITION)
  continuous  --continuous-jumps (20) consecutive jumps per trial, each to a target drawn afresh from the task space
              (any direction, distance up to --max-distance, yaw up to +---max-yaw-deg; mjx_jump.tasks.sample
              by env.draw_tasks, the draws env.reset makes, then run as evaluate.run_episodes): fraction of trials without a fall, fraction of jumps
              accurate (of the attempted jumps, and of all scheduled jumps)
  turn        in-place jump-turns of --turn-yaws-deg per jump (evaluate.success_table): success, accuracy, yaw per
              jump; flight-mean yaw rate (mean world-z angular velocity with all feet off the ground, as
              experiments/fig_jump_turn.py) over the first --rate-trials trials, against the paper's 3.5 rad/s

Writes OUT/versatility.json and OUT/versatility.md (default OUT: RUN/eval/versatility with --checkpoint, else
runs/versatility_PRESET).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402
from mjx_jump import evaluate as E  # noqa: E402
from mjx_jump import policy  # noqa: E402
from mjx_jump import tasks as TS  # noqa: E402
from mjx_jump.config import (DEFAULT_CONTROLLER_PRESET, ENV_PRESETS, ConfigError, EnvConfig,  # noqa: E402
                             TaskSpaceConfig, replace)
from mjx_jump.env import TERM_REASONS, JumpEnv  # noqa: E402

SCRIPT = "versatility.py"
PROTOCOLS = ("omni", "continuous", "turn")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"python experiments/{SCRIPT}", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=None, metavar="RUN",
                   help="training run (python -m mjx_jump.train --out) or its checkpoints/; without it the "
                        "controller alone on --preset")
    p.add_argument("--step", type=int, default=None, help="checkpoint step (default: the latest)")
    p.add_argument("--preset", default=None,
                   help="env preset without --checkpoint (default versatile, ours; controller_only is the paper's; one whose zero action is the "
                        "controller: controller_only, residual, residual_plus, versatile)")
    p.add_argument("--compare-controller", action="store_true",
                   help="with --checkpoint: also the controller alone on the run's env")
    p.add_argument("--protocols", nargs="+", choices=PROTOCOLS, default=list(PROTOCOLS))
    p.add_argument("--trials", type=int, default=E.DEFAULT_TRIALS, help="trials per cell / task (default 100)")
    p.add_argument("--batch", type=int, default=E.DEFAULT_BATCH, help="envs per compiled call (default 1024)")
    p.add_argument("--seed", type=int, default=0, help="seed of the trials' initial states (and continuous tasks)")
    p.add_argument("--out", default=None, help="output directory")
    p.add_argument("--jumps-per-trial", type=int, default=E.DEFAULT_JUMPS,
                   help="identical consecutive jumps per omni / turn trial (default 5, as Table 1)")
    p.add_argument("--directions", type=int, default=TS.OMNI_DIRECTIONS, help="omni: headings (default 12)")
    p.add_argument("--distances", type=float, nargs="+", default=list(TS.OMNI_DISTANCES),
                   help="omni: distances in m (default 0.3 0.6 1.0)")
    p.add_argument("--continuous-jumps", type=int, default=TS.CONTINUOUS_JUMPS,
                   help="continuous: jumps per trial (default 20)")
    p.add_argument("--max-distance", type=float, default=1.0, help="continuous: largest distance, m (default 1)")
    p.add_argument("--max-yaw-deg", type=float, default=90.0, help="continuous: largest |yaw| per jump (default 90)")
    p.add_argument("--turn-yaws-deg", type=float, nargs="+", default=list(TS.TURN_YAWS_DEG),
                   help="turn: yaw per jump in degrees (default +-30 +-45 +-60 +-90)")
    p.add_argument("--rate-trials", type=int, default=4,
                   help="turn: trials per yaw recorded step by step for the flight-mean yaw rate (default 4; 0: none)")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                   help="EnvConfig overrides, e.g. gait.stance=0.1 stack.wbc.qp_iterations=10")
    return p


@dataclasses.dataclass
class Column:
    """One controller (+ policy) to evaluate: its run's (or preset's) EnvConfig with --set applied and the task space
    off (the protocols give the tasks), and the protocols' envs built from it."""

    name: str
    cfg: EnvConfig
    params: jax.Array | None
    normalizer: policy.Normalizer | None
    hidden: int
    env: JumpEnv | None = None  # omni / turn: jumps_per_trial jumps, tasks passed to reset
    continuous_env: JumpEnv | None = None  # continuous: --continuous-jumps jumps, tasks passed to reset
    continuous_space: JumpEnv | None = None  # the same with the task space on: the tasks its reset would draw


def resolve(args) -> dict:
    """Validated plan from the args; raises ConfigError naming the flag before anything compiles."""
    for flag, v, lo in (("--trials", args.trials, 1), ("--batch", args.batch, 1), ("--rate-trials", args.rate_trials, 0)):
        if v < lo:
            raise ConfigError(f"{flag} {v}: must be >= {lo}")
    if args.checkpoint is None and (args.step is not None or args.compare_controller):
        raise ConfigError("--step / --compare-controller need --checkpoint")
    if args.checkpoint is not None and args.preset is not None:
        raise ConfigError("--preset is for the controller alone: with --checkpoint the run's env is used")
    omni = TS.omni_tasks(args.directions, args.distances)
    turns = TS.turn_tasks(args.turn_yaws_deg)
    space = TS.continuous_space(args.max_distance, math.radians(args.max_yaw_deg))
    columns = []
    if args.checkpoint is not None:
        run = T.load_run(args.checkpoint, args.step)
        base = run.cfg
        columns.append(Column(run.preset, base, run.params, run.normalizer, run.hidden))
        if args.compare_controller:
            columns.append(Column(E.CONTROLLER_COLUMN, dataclasses.replace(base, use_controller=True, control="stance"),
                                  None, None, run.hidden))
        out = args.out or os.path.join(os.path.dirname(run.directory), "eval", "versatility")
    else:
        preset = args.preset or DEFAULT_CONTROLLER_PRESET
        if preset not in ENV_PRESETS:
            raise ConfigError(f"--preset {preset!r}: allowed: {', '.join(ENV_PRESETS)}")
        base = ENV_PRESETS[preset]
        if not base.use_controller or base.control != "stance":
            raise ConfigError(f"--preset {preset!r}: its zero action is not the controller; pass --checkpoint")
        columns.append(Column(f"{E.CONTROLLER_COLUMN} ({preset})", base, None, None, policy.HIDDEN))
        out = args.out or os.path.join("runs", f"versatility_{preset}")
    if os.path.exists(out) and not os.path.isdir(out):
        raise ConfigError(f"--out {out!r}: exists and is not a directory")
    for c in columns:
        cfg = replace(c.cfg, **T.parse_sets(args.set, c.cfg))
        c.cfg = dataclasses.replace(cfg, task_space=TaskSpaceConfig()).validate()  # the protocols set the tasks
        c.env = JumpEnv(E.trial_env_config(c.cfg, args.jumps_per_trial))
        # The continuous tasks are drawn outside the episode and passed to reset (the same episodes, env.draw_tasks),
        # so the protocol runs on the omni runner's config and shares its compile when the jump counts are equal.
        c.continuous_space = JumpEnv(TS.continuous_config(c.cfg, space, args.continuous_jumps))
        c.continuous_env = JumpEnv(E.trial_env_config(c.cfg, args.continuous_jumps))
        if c.params is not None:
            acts = policy.act_size_of(int(c.params.shape[-1]), c.env.observation_size, c.hidden)
            if acts != c.env.action_size:
                raise ConfigError(f"--checkpoint {args.checkpoint!r}: the policy gives {acts} actions; its env "
                                  f"takes {c.env.action_size}")
    return {"columns": columns, "omni": omni, "turns": turns, "space": space, "out": out}


def run_continuous(col: Column, keys: np.ndarray, batch: int, log=None) -> dict[str, np.ndarray]:
    """The continuous trials of `keys`: each trial's tasks as its reset would draw them from the task space
    (env.draw_tasks), run through evaluate.run_episodes in chunks of width min(batch, len(keys)); per-trial arrays
    with leading axis len(keys), the drawn tasks included."""
    tasks = np.asarray(jax.jit(jax.vmap(col.continuous_space.draw_tasks))(jnp.asarray(keys)))
    raw = E.run_episodes(col.continuous_env, col.params, col.normalizer, keys, tasks, batch, col.hidden, log)
    return {**raw, "tasks": tasks}


def _stat(x) -> dict:
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    return {"mean": float(x.mean()), "std": float(x.std())} if x.size else {"mean": None, "std": None}


def continuous_stats(raw: dict[str, np.ndarray]) -> dict:
    """Statistics of continuous trials (arrays (N,) / (N, J) / tasks (N, J, 3)): success as evaluate's
    SUCCESS_DEFINITION (a jump succeeds if the robot is alive at its touch-down, the last one also through the final
    stance), accuracy per jump against that jump's own task (evaluate.accurate_jumps)."""
    trial_ok = raw["done"] == 0
    jump_ok = raw["jump_completed"] > 0.5
    jump_ok[:, -1] &= trial_ok
    jump_ok = np.cumprod(jump_ok, axis=1).astype(bool)
    n, n_jumps = jump_ok.shape
    attempted = np.concatenate([np.ones((n, 1), bool), jump_ok[:, :-1]], axis=1)
    tasks = raw["tasks"]
    pos_ok = np.zeros((n, n_jumps), bool)
    yaw_ok = np.zeros((n, n_jumps), bool)
    for i in range(n):
        for j in range(n_jumps):
            p, y = E.accurate_jumps(raw["landing_error"][i, j:j + 1], raw["yaw_change"][i, j:j + 1], tasks[i, j])
            pos_ok[i, j], yaw_ok[i, j] = p[0], y[0]
    accurate = jump_ok & pos_ok & yaw_ok
    dist = np.hypot(tasks[..., 0], tasks[..., 1])
    edges = np.linspace(0.0, max(float(dist.max()), 1e-6), 4)
    by_distance = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = attempted & (dist >= lo) & ((dist < hi) | (hi == edges[-1]))
        by_distance.append({"distance_m": [float(lo), float(hi)], "jumps_attempted": int(m.sum()),
                            "accurate_jump_rate": float((accurate & m).sum() / m.sum()) if m.any() else None})
    yaw_err = np.abs(raw["yaw_change"] - tasks[..., 2])
    # the same split by the jump's |commanded yaw|: where falls and heading errors come from among the turns
    abs_yaw = np.abs(tasks[..., 2])
    yaw_edges = np.linspace(0.0, max(float(abs_yaw.max()), 1e-6), 4)
    by_yaw = []
    for lo, hi in zip(yaw_edges[:-1], yaw_edges[1:]):
        m = attempted & (abs_yaw >= lo) & ((abs_yaw < hi) | (hi == yaw_edges[-1]))
        by_yaw.append({"abs_yaw_rad": [float(lo), float(hi)], "jumps_attempted": int(m.sum()),
                       "jumps_failed": int((m & ~jump_ok).sum()),
                       "accurate_jump_rate": float((accurate & m).sum() / m.sum()) if m.any() else None,
                       "accurate_yaw_jump_rate": float((yaw_ok & jump_ok & m).sum() / m.sum()) if m.any() else None,
                       "yaw_error_rad": _stat(yaw_err[jump_ok & m])})
    return {
        "trials": int(n), "jumps_per_trial": int(n_jumps),
        "trial_success_rate": float(trial_ok.mean()),
        "jump_success_rate": float(jump_ok.sum() / attempted.sum()),
        "jumps_attempted": int(attempted.sum()), "jumps_succeeded": int(jump_ok.sum()),
        "accurate_jump_rate": float(accurate.sum() / attempted.sum()),
        "accurate_of_scheduled_jumps": float(accurate.sum() / (n * n_jumps)),
        "accurate_position_jump_rate": float((jump_ok & pos_ok).sum() / attempted.sum()),
        "accurate_yaw_jump_rate": float((jump_ok & yaw_ok).sum() / attempted.sum()),
        "accurate_by_distance": by_distance,
        "accurate_by_abs_yaw": by_yaw,
        "landing_error_m": _stat(raw["landing_error"][jump_ok]),
        "yaw_error_rad": _stat(yaw_err[jump_ok]),
        "task_distance_m": _stat(dist), "task_abs_yaw_rad": _stat(np.abs(tasks[..., 2])),
        "return": _stat(raw["return"]),
        "terminations": {r: int(np.sum(raw["term_reason"] == i)) for i, r in enumerate(TERM_REASONS) if i > 0},
        "per_trial": {"success": [bool(v) for v in trial_ok], "jumps_succeeded": [int(v) for v in jump_ok.sum(1)],
                      "jumps_accurate": [int(v) for v in accurate.sum(1)]},
    }


def _slim(stats: dict) -> dict:
    return {k: v for k, v in stats.items() if k != "per_trial"}


def flight_yaw_rates(env: JumpEnv, col: Column, turns: dict, keys: np.ndarray) -> dict[str, dict]:
    """{turn name: flight-mean yaw rate over the recorded trials} from experiments/trajectories.record and
    fig_jump_turn.turn_stats (its definition: mean world-z angular velocity over the airborne steps of completed
    jumps)."""
    from experiments.fig_jump_turn import turn_stats

    names, yaws = list(turns), [t[2] for t in turns.values()]
    r = keys.shape[0]
    rec_keys = np.tile(keys, (len(names), 1))
    rec_tasks = np.repeat(np.asarray([[[0.0, 0.0, y]] * env.n_jumps for y in yaws], np.float32), r, axis=0)
    tr = T.record(env, col.params, col.normalizer, rec_keys, rec_tasks, col.hidden)
    out = {}
    for k, (name, y) in enumerate(zip(names, yaws)):
        rates = [turn_stats(tr, k * r + i, y)["turning_rate_flight_mean_rad_s"] for i in range(r)]
        rates = [v for v in rates if v is not None]
        out[name] = {"rate_trials": r, "flight_yaw_rate_rad_s": _stat(rates),
                     "abs_flight_yaw_rate_vs_paper": (abs(float(np.mean(rates))) / TS.PAPER_TURN_RATE
                                                      if rates else None)}
    return out


def evaluate_column(col: Column, plan: dict, args, log) -> dict:
    res = {"name": col.name}
    keys = np.asarray(E.trial_keys(args.seed, args.trials))
    env = col.env
    if "omni" in args.protocols:
        log(f"[{col.name}] omni: {len(plan['omni'])} cells x {args.trials} trials x {args.jumps_per_trial} jumps")
        table = E.success_table(env, col.params, col.normalizer, plan["omni"], args.trials, args.seed, args.batch,
                                col.hidden, log)
        rates = [s["accurate_jump_rate"] for s in table.values()]
        res["omni"] = {"cells": {k: _slim(v) for k, v in table.items()},
                       "min_accurate_jump_rate": float(min(rates)), "mean_accurate_jump_rate": float(np.mean(rates)),
                       "min_trial_success_rate": float(min(s["trial_success_rate"] for s in table.values()))}
    if "continuous" in args.protocols:
        log(f"[{col.name}] continuous: {args.trials} trials x {args.continuous_jumps} jumps")
        raw = run_continuous(col, keys, args.batch, log)
        res["continuous"] = continuous_stats(raw)
    if "turn" in args.protocols:
        log(f"[{col.name}] turn: {len(plan['turns'])} yaws x {args.trials} trials x {args.jumps_per_trial} jumps")
        table = E.success_table(env, col.params, col.normalizer, plan["turns"], args.trials, args.seed, args.batch,
                                col.hidden, log)
        res["turn"] = {"tasks": {k: _slim(v) for k, v in table.items()}}
        if args.rate_trials:
            rates = flight_yaw_rates(env, col, plan["turns"], keys[:min(args.rate_trials, args.trials)])
            for k, v in rates.items():
                res["turn"]["tasks"][k].update(v)
    return res


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def to_markdown(report: dict) -> str:
    lines = [f"# Versatility protocols: {', '.join(c['name'] for c in report['columns'])}", "",
             f"`{report['command']}`", "", f"Device {report['device']}, {report['trials']} trials, seed "
             f"{report['seed']}, git {report['git_revision']}. {E.ACCURACY_DEFINITION}", ""]
    for col in report["columns"]:
        lines += [f"## {col['name']}", ""]
        if "omni" in col:
            o = col["omni"]
            cells = o["cells"]
            dists = sorted({round(math.hypot(*c["task"][:2]), 6) for c in cells.values()})
            lines += [f"### Omni-directional: accurate-landing rate (trial success) per cell, "
                      f"{report['jumps_per_trial']} identical jumps per trial", "",
                      "| direction | " + " | ".join(f"{d:g} m" for d in dists) + " |",
                      "|---|" + "---:|" * len(dists)]
            rows: dict[str, list[str]] = {}
            for c in cells.values():
                deg = math.degrees(math.atan2(c["task"][1], c["task"][0])) % 360.0
                rows.setdefault(f"{deg:.0f} deg", []).append(f"{_pct(c['accurate_jump_rate'])} "
                                                            f"({_pct(c['trial_success_rate'])})")
            lines += [f"| {k} | " + " | ".join(v) + " |" for k, v in rows.items()]
            lines += ["", f"Accurate-landing rate: min {_pct(o['min_accurate_jump_rate'])}, mean "
                      f"{_pct(o['mean_accurate_jump_rate'])}; trial success min {_pct(o['min_trial_success_rate'])}.",
                      ""]
        if "continuous" in col:
            c = col["continuous"]
            le = c["landing_error_m"]["mean"]
            lines += [f"### Continuous: {c['jumps_per_trial']} consecutive jumps to random targets", "",
                      "| trials without a fall | jumps accurate (of attempted) | of scheduled | position ok | yaw ok "
                      "| landing error (m) |", "|---:|---:|---:|---:|---:|---:|",
                      f"| {_pct(c['trial_success_rate'])} | {_pct(c['accurate_jump_rate'])} | "
                      f"{_pct(c['accurate_of_scheduled_jumps'])} | {_pct(c['accurate_position_jump_rate'])} | "
                      f"{_pct(c['accurate_yaw_jump_rate'])} | {'-' if le is None else f'{le:.3f}'} |", "",
                      "Accurate by task distance: " + ", ".join(
                          f"{b['distance_m'][0]:.2f}-{b['distance_m'][1]:.2f} m {_pct(b['accurate_jump_rate'])}"
                          for b in c["accurate_by_distance"]) + ".", ""]
        if "turn" in col:
            lines += [f"### Jump-turn: in place, {report['jumps_per_trial']} identical jumps per trial (paper: "
                      f"{TS.PAPER_TURN_RATE} rad/s in the air)", "",
                      "| yaw per jump | trial success | accurate | yaw per jump achieved (deg) | flight yaw rate "
                      "(rad/s) |", "|---|---:|---:|---:|---:|"]
            for name, t in col["turn"]["tasks"].items():
                yc = t["yaw_change_rad"]["mean"]
                fr = t.get("flight_yaw_rate_rad_s", {}).get("mean")
                lines.append(f"| {math.degrees(t['task'][2]):+.0f} deg | {_pct(t['trial_success_rate'])} | "
                             f"{_pct(t['accurate_jump_rate'])} | {'-' if yc is None else f'{math.degrees(yc):+.1f}'} | "
                             f"{'-' if fr is None else f'{fr:+.2f}'} |")
            lines.append("")
    return "\n".join(lines)


def main(argv=None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        plan = resolve(args)
    except ConfigError as e:
        parser.error(str(e))
    t0 = time.perf_counter()

    def log(msg):
        print(msg, flush=True)

    first = plan["columns"][0]
    report = T.header(T.command_line(SCRIPT, argv), [T.Column(first.name, first.env)], t0, args)
    report.update({"trials": args.trials, "seed": args.seed, "batch": args.batch, "jumps_per_trial": args.jumps_per_trial,
              "protocols": list(args.protocols), "accuracy_definition": E.ACCURACY_DEFINITION,
              "success_definition": E.SUCCESS_DEFINITION,
              "continuous_task_space": dataclasses.asdict(plan["space"]),
              "paper_turn_rate_rad_s": TS.PAPER_TURN_RATE,
              "columns": [evaluate_column(c, plan, args, log) for c in plan["columns"]]})
    report["wall_s_including_compile"] = round(time.perf_counter() - t0, 1)
    os.makedirs(plan["out"], exist_ok=True)
    T.write_json(os.path.join(plan["out"], "versatility.json"), report)
    md = to_markdown(report)
    with open(os.path.join(plan["out"], "versatility.md"), "w") as f:
        f.write(md + "\n")
    print(md)
    print(f"wrote {plan['out']}/versatility.json, versatility.md ({report['wall_s_including_compile']} s)")
    return report


if __name__ == "__main__":
    main()
