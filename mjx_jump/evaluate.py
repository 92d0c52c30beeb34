"""CLI of the success-rate evaluation (`python -m mjx_jump.evaluate --help`): the paper's Table 1 (success.json,
success.md) for a training run's checkpoint beside the controller alone; with `--randomize SPEC ...` the same per
domain-randomisation condition (robustness.json, robustness.md).

The protocol is `mjx_jump.protocol`, the conditions `mjx_jump.robustness`, the writers `mjx_jump.reports`, the
checkpoint loading `mjx_jump.checkpoint`; their public names are re-exported here (`evaluate.success_table`, ...).
`plan(...)` resolves the CLI's choices from Python (sim2sim builds its columns with it).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import sys
import time

import jax

from mjx_jump import cli, policy
from mjx_jump.checkpoint import LoadedCheckpoint, checkpoint_dir, load_checkpoint
from mjx_jump.config import (DEFAULT_CONTROLLER_PRESET, ENV_PRESETS, PAPER_CONTROLLER_PRESET, ConfigError,
                             RandomizationConfig, parse_overrides, replace, to_json)
from mjx_jump.config import from_json as env_config_from_json
from mjx_jump.env import JumpEnv
from mjx_jump.protocol import (
    ACCURACY_ABS, ACCURACY_DEFINITION, ACCURACY_REL, DEFAULT_BATCH, DEFAULT_JUMPS, DEFAULT_TASKS, DEFAULT_TRIALS,
    JUMP_TURN_YAW, MAX_JUMPS, REAL_FLIGHT_S, SUCCESS_DEFINITION, TASKS, accurate_jumps, make_episode_fn, parse_task,
    policy_or_zero, resolve_tasks, run_episodes, run_trials, success_table, summarize, task_stats, trial_env_config, trial_keys)
from mjx_jump.reports import COLUMN_TITLES, caveats, fmt_stat, robustness_markdown, success_markdown, write_report
from mjx_jump.reports import git_revision as _git_revision
from mjx_jump.robustness import (
    ACCEPTANCE_FACTORS, NOMINAL, RANDOMIZE_PRESETS, RANDOMIZE_SPEC_HELP, acceptance, condition_label,
    expand_conditions, parse_condition, robustness_table, with_randomization)

to_markdown = success_markdown
__all__ = [  # the library names callers use as evaluate.NAME
    "ACCEPTANCE_FACTORS", "ACCURACY_ABS", "ACCURACY_DEFINITION", "ACCURACY_REL", "COLUMN_TITLES", "ConfigError",
    "DEFAULT_BATCH", "DEFAULT_JUMPS", "DEFAULT_TASKS", "DEFAULT_TRIALS", "JUMP_TURN_YAW", "LoadedCheckpoint",
    "MAX_JUMPS", "NOMINAL", "RANDOMIZE_PRESETS", "REAL_FLIGHT_S", "RandomizationConfig", "SUCCESS_DEFINITION", "TASKS",
    "acceptance", "accurate_jumps", "build_parser", "checkpoint_dir", "condition_label", "env_config_from_json",
    "expand_conditions", "fmt_stat", "load_checkpoint", "main", "make_episode_fn", "parse_condition", "parse_task",
    "plan", "policy_or_zero", "resolve", "resolve_tasks", "robustness_markdown", "robustness_table", "run_episodes",
    "run_trials",
    "success_table", "summarize", "task_stats", "to_markdown", "trial_env_config", "trial_keys", "with_randomization",
    "write_report"]
POLICY_COLUMN = {"residual": "controller+policy", "residual_plus": "controller+policy",
                 "versatile": "controller+policy", "policy_only": "policy_only",
                 "e2e": "e2e"}
CONTROLLER_COLUMN = "controller_only"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m mjx_jump.evaluate",
        description="Success rates of jumping tasks, like the paper's Table 1 (Yang et al. 2023), for a trained "
                    "policy and the controller alone. Each task runs --trials trials of --jumps-per-trial jumps. "
                    f"{SUCCESS_DEFINITION} Writes success.json and success.md in --out.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="tasks (dx forward m, dy left m, dyaw rad per jump, relative to the pose each jump starts from):\n"
               + "".join(f"  {k:10s} {v[0]:+.2f}, {v[1]:+.2f}, {v[2]:+.3f}\n" for k, v in TASKS.items())
               + "  or a custom 'dx,dy,dyaw', e.g. '0.3,0.3,0' or '(-0.3,0,0)' (parenthesise a leading minus)\n"
               "  jump_turn turns pi/4 per jump: half the paper's 90 deg real-robot maximum per jump\n\n"
               "examples:\n"
               "  python -m mjx_jump.evaluate --checkpoint runs/res_s0                # Table 1, 100 trials/task\n"
               "  python -m mjx_jump.evaluate --checkpoint runs/res_s0 --step 200 --tasks forward '0.5,0.5,0'\n"
               "  python -m mjx_jump.evaluate --trials 256 --out runs/eval_ctrl       # the controller alone\n"
               "  ... --set env.init_yaw_range=0 env.stack.wbc.qp_iterations=15\n"
               "  python -m mjx_jump.evaluate --checkpoint runs/res_s0 --randomize paper   # robustness.md\n"
               "  python -m mjx_jump.evaluate --trials 8 --randomize friction=0.2:0.4 'mass_scale=0.9,latency=0.01'")
    p.add_argument("--checkpoint", default=None, metavar="DIR",
                   help="training run directory (python -m mjx_jump.train --out) or its checkpoints/ directory: "
                        "evaluates its policy in the run's env config. Without it: the controller alone.")
    p.add_argument("--step", type=int, default=None, help="checkpoint iteration to load (default: the latest)")
    p.add_argument("--preset", default=None,
                   help=f"env preset ({', '.join(ENV_PRESETS)}). Without --checkpoint: the controller alone "
                        f"(zero action) of this preset, default {DEFAULT_CONTROLLER_PRESET} (ours; "
                        f"{PAPER_CONTROLLER_PRESET} is the paper's controller; presets without the controller are "
                        "refused). With --checkpoint: evaluate "
                        "the policy in this preset instead of the run's own env config (observation and action "
                        "sizes must match the checkpoint).")
    p.add_argument("--tasks", nargs="+", default=list(DEFAULT_TASKS), metavar="TASK",
                   help=f"task names or 'dx,dy,dyaw' (default: {' '.join(DEFAULT_TASKS)}, the paper's Table 1)")
    p.add_argument("--trials", type=int, default=DEFAULT_TRIALS, help=f"trials per task (default {DEFAULT_TRIALS})")
    p.add_argument("--jumps-per-trial", type=int, default=DEFAULT_JUMPS,
                   help=f"consecutive jumps per trial, in [1, {MAX_JUMPS}] (default {DEFAULT_JUMPS}, the length "
                        "of the paper's training episode)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the initial states; trial i uses fold_in(PRNGKey(seed), i) for every task and "
                        "column (default 0)")
    p.add_argument("--batch", type=int, default=DEFAULT_BATCH,
                   help=f"most envs per jitted call (default {DEFAULT_BATCH}); all (task, trial) episodes of a "
                        "column run in chunks of min(batch, tasks x trials). Per-trial results are bit-identical "
                        "for the same chunk width, and agree to float rounding across widths (XLA rounds "
                        "differently-shaped batches differently)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output directory for success.json / success.md (default: <run>/eval/step_<K> with "
                        "--checkpoint, else runs/eval_<preset>)")
    p.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="env.FIELD=VALUE",
                   help="override env config fields (EnvConfig, dotted for nested, Python literals), validated, e.g. "
                        "env.gait.swing=0.4; applied to every column. env.tasks is set by --tasks/--jumps-per-trial")
    p.add_argument("--controller-only", action="store_true",
                   help="evaluate only the controller (zero residual), even with --checkpoint (its env config is "
                        "used)")
    p.add_argument("--compare-controller", action=argparse.BooleanOptionalAction, default=None,
                   help="with --checkpoint, also evaluate the controller alone in the same env (same initial states) "
                        "for a second column, as in the paper's Table 1 (default: on)")
    p.add_argument("--randomize", nargs="+", action="extend", default=[], metavar="SPEC",
                   help="robustness sweep: evaluate every column under each domain-randomisation condition SPEC "
                        "(one row each, after the nominal row; each condition replaces the env's randomisation and "
                        "compiles once) and write robustness.json / robustness.md instead of success.*. "
                        f"{RANDOMIZE_SPEC_HELP}. E.g. friction=0.4:1.0 latency=0:0.01 "
                        "'friction=0.4:1.0,latency=0:0.01' gyro_noise=0.05 push_velocity=0.5; presets: paper = "
                        "friction 0.4:1, mass_scale 0.9:1.1, motor_strength 0.9:1.1, latency 0:0.01, each alone "
                        "and all together (the robustness acceptance set); sweep = each factor alone at a few levels")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def resolve(args) -> dict:
    """Validated evaluation plan from parsed args; raises ConfigError naming the flag before anything compiles."""
    if args.trials < 1:
        raise ConfigError(f"--trials {args.trials}: must be >= 1")
    if args.batch < 1:
        raise ConfigError(f"--batch {args.batch}: must be >= 1")
    if not 1 <= args.jumps_per_trial <= MAX_JUMPS:
        raise ConfigError(f"--jumps-per-trial {args.jumps_per_trial}: allowed range is [1, {MAX_JUMPS}]")
    if not 0 <= args.seed < 2 ** 32:
        raise ConfigError(f"--seed {args.seed}: allowed range is [0, 2**32)")
    if args.preset is not None and args.preset not in ENV_PRESETS:
        raise ConfigError(f"--preset {args.preset!r}: allowed: {', '.join(ENV_PRESETS)}")
    if args.checkpoint is None and args.step is not None:
        raise ConfigError("--step needs --checkpoint")
    if args.checkpoint is None and args.compare_controller:
        raise ConfigError("--compare-controller needs --checkpoint (without it the controller alone is evaluated)")
    tasks = resolve_tasks(args.tasks)
    conditions = expand_conditions(args.randomize) if args.randomize else None

    ckpt = None
    if args.checkpoint is not None:
        ckpt = load_checkpoint(args.checkpoint, args.step)
        preset = args.preset or ckpt.config["preset"]
        base = ENV_PRESETS[preset] if args.preset else env_config_from_json(ckpt.config["env"])
    else:
        preset = args.preset or DEFAULT_CONTROLLER_PRESET
        base = ENV_PRESETS[preset]
        if not base.use_controller or base.control != "stance":
            raise ConfigError(f"--preset {preset!r} without --checkpoint: the zero action is not the controller in "
                              f"this preset; use {DEFAULT_CONTROLLER_PRESET} or {PAPER_CONTROLLER_PRESET}, or pass --checkpoint")
    ov = parse_overrides(args.overrides, {"env": base}, refuse={
        ("env", "tasks"): "the jumps are set by --tasks and --jumps-per-trial"})["env"]
    cfg = trial_env_config(replace(base, **ov), args.jumps_per_trial)
    env = JumpEnv(cfg)

    columns = []  # (name, env, params, normalizer, hidden); --randomize adds conditions per column
    if ckpt is not None and not args.controller_only:
        if (ckpt.config["obs_size"], ckpt.config["act_size"]) != (env.observation_size, env.action_size):
            raise ConfigError(
                f"--checkpoint {args.checkpoint!r}: its policy takes {ckpt.config['obs_size']} observations and gives "
                f"{ckpt.config['act_size']} actions (preset {ckpt.config['preset']!r}); --preset {preset!r} has "
                f"{env.observation_size} and {env.action_size}")
        columns.append((POLICY_COLUMN.get(preset, preset), env, ckpt.params, ckpt.normalizer, ckpt.config["hidden"]))
    compare = args.controller_only or ckpt is None or args.compare_controller in (None, True)
    if compare:
        ctrl_cfg = dataclasses.replace(cfg, use_controller=True, control="stance").validate()
        columns.append((CONTROLLER_COLUMN, env if ctrl_cfg == cfg else JumpEnv(ctrl_cfg), None, None,
                        ckpt.config["hidden"] if ckpt and ctrl_cfg == cfg else policy.HIDDEN))
    if args.out is not None:
        out = args.out
    elif ckpt is not None:
        out = os.path.join(os.path.dirname(ckpt.directory), "eval", f"step_{ckpt.step}")
    else:
        out = os.path.join("runs", f"eval_{preset}")
    for rc in (conditions or {}).values():
        for _, env_c, *_ in columns:
            with_randomization(env_c.cfg, rc)  # validated before anything compiles
    return {"tasks": tasks, "ckpt": ckpt, "preset": preset, "cfg": cfg, "columns": columns, "out": out,
            "conditions": conditions}


PLAN_DEFAULTS = {"checkpoint": None, "step": None, "preset": None, "tasks": DEFAULT_TASKS, "trials": DEFAULT_TRIALS,
                 "jumps_per_trial": DEFAULT_JUMPS, "seed": 0, "batch": DEFAULT_BATCH, "out": None, "overrides": (),
                 "controller_only": False, "compare_controller": None, "randomize": ()}


def plan(**choices) -> dict:
    """`resolve` from Python: the CLI's choices as keyword arguments named after its flags (PLAN_DEFAULTS, e.g.
    plan(checkpoint="runs/res_s0", tasks=["forward"], trials=8)); the same validation and ConfigError messages."""
    unknown = sorted(set(choices) - set(PLAN_DEFAULTS))
    if unknown:
        raise TypeError(f"plan(): unknown choices {unknown}; allowed: {sorted(PLAN_DEFAULTS)}")
    return resolve(argparse.Namespace(**{**PLAN_DEFAULTS, **choices}))


def main(argv=None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        plan = resolve(args)
        cli.writable_dir(plan["out"], "--out")  # before anything compiles: a bad --out loses no results
    except ConfigError as e:
        parser.error(str(e))
    log = None if args.quiet else (lambda m: print(m, flush=True))
    t0 = time.perf_counter()
    if plan["conditions"] is not None:
        return _main_robustness(args, argv, plan, log, t0)
    results = {}
    for name, env, params, norm, hidden in plan["columns"]:
        if log:
            log(f"[evaluate] {name}: {len(plan['tasks'])} tasks x {args.trials} trials x {env.n_jumps} jumps "
                f"({env.episode_steps} steps per episode)")
        results[name] = success_table(env, params, norm, plan["tasks"], args.trials, args.seed, args.batch, hidden,
                                      log)
    report = {**_report_header(args, argv, plan, t0), "columns": list(results), "results": results,
              "env": to_json(plan["cfg"])}
    md = write_report(plan["out"], "success", report, success_markdown(report))
    if log:
        print(md.split("\n## ")[0], flush=True)
        print(f"[evaluate] wrote {os.path.join(plan['out'], 'success.json')} and success.md", flush=True)
    return report


def _report_header(args, argv, plan, t0) -> dict:
    ckpt = plan["ckpt"]
    dev = jax.devices()[0]
    return {
        "command": "python -m mjx_jump.evaluate " + shlex.join(argv),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "device": f"{dev.platform} ({dev.device_kind}) x{jax.device_count()}",
        "jax_version": jax.__version__, "git": _git_revision(),
        "wall_s": time.perf_counter() - t0,
        "checkpoint": None if ckpt is None else {"directory": ckpt.directory, "step": ckpt.step,
                                                 "preset": ckpt.config["preset"]},
        "preset": plan["preset"], "trials": args.trials, "jumps_per_trial": args.jumps_per_trial,
        "seed": args.seed, "batch": args.batch, "success_definition": SUCCESS_DEFINITION,
        "accuracy_definition": ACCURACY_DEFINITION,
        "tasks": {k: list(v) for k, v in plan["tasks"].items()},
    }


def _main_robustness(args, argv, plan, log, t0) -> dict:
    conds = robustness_table(plan["columns"], plan["conditions"], plan["tasks"], args.trials, args.seed, args.batch,
                             log)
    columns = [c[0] for c in plan["columns"]]
    report = {**_report_header(args, argv, plan, t0), "columns": columns, "condition_order": list(conds),
              "acceptance": acceptance(conds, columns), "conditions": conds, "env": to_json(plan["cfg"])}
    report["caveats"] = caveats(report)
    md = write_report(plan["out"], "robustness", report, robustness_markdown(report))
    if log:
        print(md.split("\n## ")[0] + "\n## " + "\n## ".join(md.split("\n## ")[1:3]), flush=True)
        print(f"[evaluate] wrote {os.path.join(plan['out'], 'robustness.json')} and robustness.md", flush=True)
    return report


if __name__ == "__main__":
    cli.run_main("evaluate", main)
