"""Sim2sim: the controller (+ policy) on native MuJoCo (the C engine, CPU) and other solver settings, beside MJX.

Plant and controller. On `native*` physics the plant is a set of `mujoco.MjData` of the MjModel loaded from the
same MJCF and SimConfig as MJX's (robot.load_mj_model), optionally with other solver options, stepped by the C
engine with `mj_step2` (actuation, constraint solve, acceleration sensors, Euler integration) and `mj_step1`
(kinematics and the position/velocity sensors of the new state) - the same sense/advance split as
mjx_jump.physics. The controller + policy run as one jitted, vmapped JAX call per control step over all envs:
`JumpEnv.finish` of the previous step on the C engine's new qpos/qvel, then `JumpEnv.control` of the next one with
the C engine's sensordata (IMU quaternion, gyro, accelerometer) in place of MJX's. The controller's dynamics
(mass matrix, bias forces, Jacobians, foot kinematics, ground checks) come from its own MJX forward pass of that
state, its internal model; the C engine is the plant. Envs that terminated stop being stepped (their results are
latched, as in the MJX rollout). A step the C engine flags as unstable (mjWARN_BADQACC: it would reset the
data) is reported to the env as a non-finite state (termination reason 'nonfinite').

Physics (PHYSICS): `mjx`, `mjx_accurate` (MJX: Newton, 4 iterations, 8 line-search iterations, elliptic cones),
`native` (C engine, the scene's solver settings exactly: Euler dt 0.002, Newton, 1 iteration, 5 line-search
iterations, pyramidal cones), `native_accurate` (C engine: Newton, 100 iterations, 50 line-search iterations,
tolerance 1e-10, elliptic cones; no noslip: MJX has no equivalent and it changes the contact model rather than
its accuracy). Trials, tasks and statistics are mjx_jump.protocol's (Table 1, common random numbers).

CLI: `python -m mjx_jump.sim2sim [--checkpoint RUN] [--tasks ...] [--trials N] [--physics ...] --out DIR` writes
sim2sim.json and sim2sim.md.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_jump import cli, evaluate, policy, protocol, robot
from mjx_jump.config import ConfigError, EnvConfig, replace, to_json
from mjx_jump.env import JumpEnv
from mjx_jump.rollout import chunked_trials
from mjx_jump.reports import COLUMN_TITLES, fmt_stat, heading, write_report


@dataclasses.dataclass(frozen=True)
class Physics:
    engine: str  # "mjx" or "native"
    title: str
    description: str
    sim: tuple = ()  # SimConfig overrides (both engines: the MJX model and the C model)
    native_opt: tuple = ()  # MjModel.opt overrides of the C plant only (the controller's MJX model keeps the scene)


PHYSICS: dict[str, Physics] = {
    "mjx": Physics("mjx", "MJX (scene solver)",
                   "MJX; the scene's solver: Euler dt 0.002, Newton, 1 iteration, 5 line-search iterations, "
                   "pyramidal cones"),
    "mjx_accurate": Physics("mjx", "MJX accurate solver",
                            "MJX; Newton, 4 iterations, 8 line-search iterations, elliptic cones",
                            sim=(("solver_iterations", 4), ("ls_iterations", 8), ("cone", "elliptic"))),
    "native": Physics("native", "MuJoCo C (scene solver)",
                      "native MuJoCo (C engine, CPU, float64); the scene's solver exactly as MJX: Euler dt 0.002, "
                      "Newton, 1 iteration, 5 line-search iterations, pyramidal cones"),
    "native_accurate": Physics("native", "MuJoCo C accurate solver",
                               "native MuJoCo (C engine, CPU, float64); Newton, 100 iterations, 50 line-search "
                               "iterations, tolerance 1e-10, elliptic cones (Euler dt 0.002, no noslip)",
                               native_opt=(("iterations", 100), ("ls_iterations", 50), ("tolerance", 1e-10),
                                           ("cone", int(mujoco.mjtCone.mjCONE_ELLIPTIC)))),
}
DEFAULT_PHYSICS = ("mjx", "mjx_accurate", "native", "native_accurate")


def physics_env(env: JumpEnv, physics: str) -> JumpEnv:
    """The env whose MJX model a physics setting uses (a new JumpEnv only if its SimConfig changes)."""
    ph = PHYSICS[physics]
    if not ph.sim:
        return env
    return JumpEnv(replace(env.cfg, **{f"stack.sim.{k}": v for k, v in ph.sim}).validate())


def native_model(cfg: EnvConfig, physics: str = "native") -> mujoco.MjModel:
    """The C engine's MjModel: the same MJCF and SimConfig as the env's MJX model, plus `physics`' solver options."""
    ph = PHYSICS[physics]
    if ph.engine != "native":
        raise ConfigError(f"--physics {physics!r} is not a native MuJoCo setting")
    rc = cfg.stack.randomization
    if rc.physics or rc.push_velocity > 0.0:
        raise ConfigError("native MuJoCo: randomised physics (friction, masses, CoM) and pushes act on the MJX "
                          "model only; turn them off (controller-side randomisation - sensors, latency, motors - "
                          "is fine)")
    m = robot.load_mj_model(cfg.stack.sim)
    for k, v in ph.native_opt:
        setattr(m.opt, k, v)
    return m


class NativePlant:
    """N MjData of one MjModel, stepped with the sense/advance split (mj_step2 then mj_step1)."""

    def __init__(self, m: mujoco.MjModel, n: int, threads: int = 1):
        self.m = m
        self.datas = [mujoco.MjData(m) for _ in range(n)]
        self.n = n
        self.qpos = np.zeros((n, m.nq))
        self.qvel = np.zeros((n, m.nv))
        self.sensordata = np.zeros((n, m.nsensordata))
        self.unstable = np.zeros(n, bool)
        self._pool = ThreadPoolExecutor(threads) if threads > 1 else None  # mujoco releases the GIL in mj_step*
        self._chunks = np.array_split(np.arange(n), max(threads, 1))

    def _read(self, i, d):
        self.qpos[i] = d.qpos
        self.qvel[i] = d.qvel
        self.sensordata[i] = d.sensordata

    def reset(self, qpos, qvel=None):
        """State of every env; one forward pass fills the plant's sensors."""
        qpos = np.asarray(qpos, np.float64)
        qvel = np.zeros((self.n, self.m.nv)) if qvel is None else np.asarray(qvel, np.float64)
        for i, d in enumerate(self.datas):
            mujoco.mj_resetData(self.m, d)
            d.qpos[:] = qpos[i]
            d.qvel[:] = qvel[i]
            mujoco.mj_forward(self.m, d)
            self._read(i, d)
        self.unstable[:] = False

    def _step_idx(self, idx, tau, active):
        m = self.m
        bad = int(mujoco.mjtWarning.mjWARN_BADQACC)
        for i in idx:
            if not active[i]:
                continue
            d = self.datas[i]
            n_bad = d.warning[bad].number
            d.ctrl[:] = tau[i]
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)
            if d.warning[bad].number != n_bad:
                self.unstable[i] = True
            self._read(i, d)

    def step(self, tau, active=None):
        """Apply torques tau (N, 12) for one timestep to the envs with active[i] (others keep their state)."""
        tau = np.asarray(tau, np.float64)
        active = np.ones(self.n, bool) if active is None else np.asarray(active, bool)
        if self._pool is None:
            self._step_idx(range(self.n), tau, active)
        else:
            list(self._pool.map(lambda idx: self._step_idx(idx, tau, active), self._chunks))

    def observed(self):
        """(qpos, qvel, sensordata) float32 for the controller; NaN qpos for envs the C engine flagged unstable."""
        qpos = self.qpos.astype(np.float32)
        qpos[self.unstable] = np.nan
        return qpos, self.qvel.astype(np.float32), self.sensordata.astype(np.float32)


_NATIVE_FNS: dict = {}


def native_fns(env: JumpEnv, hidden: int):
    """Jitted, vmapped (start, cycle, last) of the controller side of a native rollout, cached per (cfg, hidden).

    start(s, sd, flat, norm) -> pending: control of step 0.
    cycle(pending, qpos, qvel, sd, ret, flat, norm) -> (pending', ret', done): finish of the step on the plant's new
    state, then control of the next step with the plant's sensors.
    last(pending, qpos, qvel, ret) -> (final State, ret').
    """
    key = (env.cfg, hidden)
    if key in _NATIVE_FNS:
        return _NATIVE_FNS[key]

    def plant_data(p, qpos, qvel):
        return p.state.stack.data.replace(qpos=qpos, qvel=qvel)

    def start(s, sd, flat, norm):
        return env.control(s, policy.apply(flat, norm, s.obs, hidden), sd)

    def cycle(p, qpos, qvel, sd, ret, flat, norm):
        s = env.finish(p, plant_data(p, qpos, qvel))
        p2 = env.control(s, policy.apply(flat, norm, s.obs, hidden), sd)
        return p2, ret + s.reward, s.done

    def last(p, qpos, qvel, ret):
        s = env.finish(p, plant_data(p, qpos, qvel))
        return s, ret + s.reward

    fns = (jax.jit(jax.vmap(start, in_axes=(0, 0, None, None))),
           jax.jit(jax.vmap(cycle, in_axes=(0, 0, 0, 0, 0, None, None))),
           jax.jit(jax.vmap(last)))
    _NATIVE_FNS[key] = fns
    return fns


def native_rollout(env: JumpEnv, m: mujoco.MjModel, keys, tasks, params=None, normalizer=None,
                   hidden: int = policy.HIDDEN, steps: int | None = None, threads: int = 1, trace: bool = False,
                   log: Callable[[str], None] | None = None, on_step: Callable | None = None):
    """Episodes of `env` (reset by keys (N, 2), tasks (N, J, 3)) on the C engine `m`. Returns (final State, returns
    (N,), trace) where trace (trace=True) is the plant's qpos and qvel after each step, (steps, N, nq / nv).
    `on_step(k, pending, plant)`, if given, sees step k's control (pending) and the plant before it is stepped
    (benchmarks/deploy_trace.py records the rollout through it)."""
    flat, norm = protocol.policy_or_zero(env, params, normalizer, hidden)
    start, cycle, last = native_fns(env, hidden)
    steps = env.episode_steps if steps is None else steps
    s0 = jax.jit(jax.vmap(env.reset))(jnp.asarray(keys), jnp.asarray(tasks, jnp.float32))
    n = s0.done.shape[0]
    plant = NativePlant(m, n, threads)
    plant.reset(np.asarray(s0.stack.data.qpos), np.asarray(s0.stack.data.qvel))
    p = start(s0, jnp.asarray(plant.observed()[2]), flat, norm)
    ret = jnp.zeros(n)
    active = np.ones(n, bool)
    qs, vs = [], []
    t0 = time.perf_counter()
    for k in range(steps):
        if on_step is not None:
            on_step(k, p, plant)
        plant.step(np.asarray(p.tau), active)
        qpos, qvel, sd = plant.observed()
        if trace:
            qs.append(plant.qpos.copy())
            vs.append(plant.qvel.copy())
        if k == steps - 1:
            s, ret = last(p, jnp.asarray(qpos), jnp.asarray(qvel), ret)
        else:
            p, ret, done = cycle(p, jnp.asarray(qpos), jnp.asarray(qvel), jnp.asarray(sd), ret, flat, norm)
            active = np.asarray(done) == 0
        if log and (k + 1) % 500 == 0:
            log(f"  step {k + 1}/{steps} ({time.perf_counter() - t0:.1f} s, {int(active.sum())}/{n} alive)")
    tr = (np.stack(qs), np.stack(vs)) if trace else None
    return s, ret, tr


def run_trials_native(env: JumpEnv, m: mujoco.MjModel, params, normalizer, tasks: np.ndarray, trials: int,
                      seed: int = 0, batch: int = protocol.DEFAULT_BATCH, hidden: int = policy.HIDDEN,
                      threads: int = 1, log: Callable[[str], None] | None = None) -> dict[str, np.ndarray]:
    """protocol.run_trials on the C engine: the same trials (chunked_trials: keys, task-major rows, chunks
    of `batch`), the same raw arrays with leading axes (T tasks, trials[, J jumps])."""
    def run_chunk(keys, rows_tasks):
        s, ret, _ = native_rollout(env, m, keys, rows_tasks, params, normalizer, hidden, threads=threads, log=log)
        return {**{k: np.asarray(getattr(s.info, k)) for k in protocol.RAW_KEYS}, "return": np.asarray(ret),
                "done": np.asarray(s.done)}

    return chunked_trials(run_chunk, tasks, env.n_jumps, trials, seed, batch, log)


def success_table(env: JumpEnv, physics: str, params=None, normalizer=None, tasks=protocol.DEFAULT_TASKS,
                  trials: int = protocol.DEFAULT_TRIALS, seed: int = 0, batch: int = protocol.DEFAULT_BATCH,
                  hidden: int = policy.HIDDEN, threads: int = 1, log=None) -> dict[str, dict]:
    """protocol.success_table under one physics setting: {task name: statistics (protocol.task_stats)}."""
    if physics not in PHYSICS:
        raise ConfigError(f"--physics {physics!r}: allowed: {', '.join(PHYSICS)}")
    named = protocol.resolve_tasks(tasks)
    if PHYSICS[physics].engine == "mjx":
        return protocol.success_table(physics_env(env, physics), params, normalizer, named, trials, seed, batch,
                                      hidden, log)
    raw = run_trials_native(env, native_model(env.cfg, physics), params, normalizer, np.array(list(named.values())),
                            trials, seed, batch, hidden, threads, log)
    return {name: protocol.task_stats({k: v[i] for k, v in raw.items()}, t) for i, (name, t) in enumerate(named.items())}


# ===============================================================================================================
# CLI.

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m mjx_jump.sim2sim",
        description="Success rates (the Table 1 protocol of python -m mjx_jump.evaluate) of the controller (+ a trained policy) under "
                    "several physics: MJX and native MuJoCo (C engine), each with the scene's solver and an accurate "
                    "one. Writes sim2sim.json and sim2sim.md in --out.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="physics:\n" + "".join(f"  {k:16s} {v.description}\n" for k, v in PHYSICS.items())
               + "\nexamples:\n"
               "  python -m mjx_jump.sim2sim --trials 20 --out runs/sim2sim_ctrl          # controller alone\n"
               "  python -m mjx_jump.sim2sim --checkpoint runs/res_s0 --physics native native_accurate --out DIR\n"
               "  python -m mjx_jump.sim2sim --merge gpu/sim2sim.json cpu/sim2sim.json --out DIR   # one table")
    p.add_argument("--checkpoint", default=None, metavar="DIR",
                   help="training run (or its checkpoints/ dir): its policy in the run's env; without: controller")
    p.add_argument("--step", type=int, default=None, help="checkpoint iteration (default: the latest)")
    p.add_argument("--preset", default=None, help="env preset (as python -m mjx_jump.evaluate)")
    p.add_argument("--tasks", nargs="+", default=list(protocol.DEFAULT_TASKS), metavar="TASK",
                   help=f"task names or 'dx,dy,dyaw' (default: {' '.join(protocol.DEFAULT_TASKS)})")
    p.add_argument("--trials", type=int, default=protocol.DEFAULT_TRIALS, help="trials per task")
    p.add_argument("--jumps-per-trial", type=int, default=protocol.DEFAULT_JUMPS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch", type=int, default=protocol.DEFAULT_BATCH,
                   help="most envs per chunk (MJX: per jitted call; native: per lock-step batch of MjData)")
    p.add_argument("--physics", nargs="+", default=list(DEFAULT_PHYSICS), choices=list(PHYSICS),
                   help=f"physics settings, one column each (default: {' '.join(DEFAULT_PHYSICS)})")
    p.add_argument("--threads", type=int, default=1, help="threads stepping the C engine (default 1)")
    p.add_argument("--controller-only", action="store_true", help="with --checkpoint: only the controller")
    p.add_argument("--compare-controller", action=argparse.BooleanOptionalAction, default=None,
                   help="with --checkpoint, also the controller alone (default: on)")
    p.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="env.FIELD=VALUE",
                   help="env config overrides, as python -m mjx_jump.evaluate --set")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory for sim2sim.json / sim2sim.md")
    p.add_argument("--merge", nargs="+", default=None, metavar="SIM2SIM_JSON",
                   help="instead of running: join the physics columns of earlier sim2sim.json reports of the same "
                        "evaluation (checkpoint, tasks, trials, seed, env), e.g. MJX columns from a GPU and native "
                        "ones from a CPU, into one table; each column keeps its own device and timing. A plain "
                        "`python -m mjx_jump.evaluate` success.json counts as the `mjx` column")
    p.add_argument("--quiet", action="store_true")
    return p


# What must agree for two reports' columns to share a table (the same trials from the same initial states).
_MERGE_KEYS = ("preset", "trials", "jumps_per_trial", "seed", "success_definition", "tasks", "columns", "env")


def from_evaluate_report(ev: dict) -> dict:
    """A `python -m mjx_jump.evaluate` report (success.json, no randomisation) as a sim2sim report with the one
    column `mjx`: evaluate runs the env's own MJX model with the scene's solver, which is that column exactly."""
    if "physics" in ev:
        return ev
    if "results" not in ev or "conditions" in ev:
        raise ValueError("not a sim2sim report nor a plain evaluate success table (robustness reports have "
                         "randomised conditions and cannot stand for the `mjx` column)")
    g, dt = ev["env"]["gait"], ev["env"]["stack"]["sim"]["timestep"]
    episode_steps = round((ev["jumps_per_trial"] * (g["stance"] + g["swing"]) + g["stance"]) / dt)
    steps = len(ev["columns"]) * len(ev["tasks"]) * ev["trials"] * episode_steps
    return {**ev, "physics": ["mjx"], "physics_descriptions": {"mjx": PHYSICS["mjx"].description},
            "mujoco_version": ev.get("mujoco_version", "(not recorded)"),
            "timing": {"mjx": {"wall_s": ev["wall_s"], "env_steps_per_s": steps / ev["wall_s"],
                               "device": ev["device"]}},
            "results": {"mjx": ev["results"]}}


def merge_reports(reports: list[dict]) -> dict:
    """One report with the physics columns of several (the same evaluation run on different machines); a plain
    evaluate success table counts as the `mjx` column (`from_evaluate_report`). Raises ValueError naming the first
    field that differs or a physics setting that appears twice."""
    if not reports:
        raise ValueError("merge_reports: no reports")
    reports = [from_evaluate_report(r) for r in reports]
    base = reports[0]
    ck = lambda r: None if r["checkpoint"] is None else (r["checkpoint"]["step"], r["checkpoint"]["preset"])
    for i, r in enumerate(reports[1:], 1):
        for k in _MERGE_KEYS + ("checkpoint",):
            a, b = (ck(base), ck(r)) if k == "checkpoint" else (base[k], r[k])
            if a != b:
                raise ValueError(f"report {i} differs from report 0 in {k!r}: {str(b)[:200]} vs {str(a)[:200]}")
    physics = [k for r in reports for k in r["physics"]]
    dup = sorted({k for k in physics if physics.count(k) > 1})
    if dup:
        raise ValueError(f"physics {dup} appear in more than one report")
    out = {k: base[k] for k in _MERGE_KEYS + ("checkpoint", "batch")}
    out.update({
        "command": " ; ".join(r["command"] for r in reports),
        "date": ", ".join(dict.fromkeys(r["date"] for r in reports)),
        "device": ", ".join(dict.fromkeys(r["device"] for r in reports)),
        "jax_version": ", ".join(dict.fromkeys(r["jax_version"] for r in reports)),
        "mujoco_version": ", ".join(dict.fromkeys(r["mujoco_version"] for r in reports)),
        "wall_s": sum(r["wall_s"] for r in reports), "physics": physics,
        "physics_descriptions": {k: v for r in reports for k, v in r["physics_descriptions"].items()},
        "timing": {k: v for r in reports for k, v in r["timing"].items()},
        "results": {k: v for r in reports for k, v in r["results"].items()},
        "merged_from": [r["command"] for r in reports],
    })
    return out


def _evaluate_plan(args) -> dict:
    """evaluate.plan of the same choices: the same env config, checkpoint and columns."""
    return evaluate.plan(checkpoint=args.checkpoint, step=args.step, preset=args.preset, tasks=args.tasks,
                         trials=args.trials, jumps_per_trial=args.jumps_per_trial, seed=args.seed, batch=args.batch,
                         out=args.out, overrides=args.overrides, controller_only=args.controller_only,
                         compare_controller=args.compare_controller)


def _cell(r: dict) -> str:
    return f"{100 * r['trial_success_rate']:.0f}% ({100 * r['jump_success_rate']:.1f}%)"


def to_markdown(report: dict) -> str:
    phys = report["physics"]
    lines = heading("Sim2sim: jump success rates across physics engines and solvers", report,
                    f"- date: {report['date']}; controller device: {report['device']}; "
                    f"mujoco {report['mujoco_version']}",
                    f"- {report['trials']} trials per task, {report['jumps_per_trial']} consecutive jumps per "
                    f"trial, seed {report['seed']}; trial i starts from the same state in every column",
                    f"- {report['success_definition']}") + ["", "Physics:", ""]
    for k in phys:
        t = report["timing"][k]
        lines.append(f"- **{PHYSICS[k].title}** (`{k}`): {PHYSICS[k].description}. Wall {t['wall_s']:.0f} s "
                     f"({t['env_steps_per_s']:.0f} env-steps/s, {t['device']}).")
    for col in report["columns"]:
        lines += ["", f"## {COLUMN_TITLES.get(col, col)}", "",
                  "Trial success rate (jump success rate in brackets) / landing error of successful jumps (m):", "",
                  "| Task | " + " | ".join(PHYSICS[k].title for k in phys) + " |", "|---|" + "---|" * len(phys)]
        for name in report["tasks"]:
            rs = [report["results"][k][col][name] for k in phys]
            lines.append(f"| {name} | " + " | ".join(f"{_cell(r)} / {fmt_stat(r['landing_error_m'])}"
                                                      for r in rs) + " |")
        lines += ["", "| Task | physics | trials | jump success | apex (m) | flight time (s) | yaw change (rad) "
                  "| terminations |", "|---|---|---|---|---|---|---|---|"]
        for name in report["tasks"]:
            for k in phys:
                r = report["results"][k][col][name]
                term = ", ".join(f"{a} {b}" for a, b in r["terminations"].items() if b) or "none"
                lines.append(f"| {name} | {k} | {r['trials']} | {100 * r['jump_success_rate']:.1f}% "
                             f"({r['jumps_succeeded']}/{r['jumps_attempted']}) | {fmt_stat(r['apex_height_m'])} "
                             f"| {fmt_stat(r['flight_time_s'])} | {fmt_stat(r['yaw_change_rad'])} | {term} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        cli.writable_dir(args.out, "--out")  # before anything compiles: a bad --out loses no results
    except ConfigError as e:
        parser.error(str(e))
    if args.merge:
        reports = []
        for path in args.merge:
            try:
                with open(path) as f:
                    reports.append(json.load(f))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
                parser.error(f"--merge {path!r}: cannot read it as a JSON report ({e})")
        try:
            report = merge_reports(reports)
        except ValueError as e:
            parser.error(f"--merge: {e}")
        md = write_report(args.out, "sim2sim", report, to_markdown(report))
        if not args.quiet:
            print(md, flush=True)
        return report
    if args.threads < 1:
        parser.error(f"--threads {args.threads}: must be >= 1")
    try:
        plan = _evaluate_plan(args)
        for ph in args.physics:
            if PHYSICS[ph].engine == "native":
                native_model(plan["cfg"], ph)  # refuses configs the C plant cannot reproduce, before compiling
    except ConfigError as e:
        parser.error(str(e))
    log = None if args.quiet else (lambda msg: print(msg, flush=True))
    dev = jax.devices()[0]
    device = f"{dev.platform} ({dev.device_kind}) x{jax.device_count()}"
    physics = list(dict.fromkeys(args.physics))
    results, timing = {}, {}
    t_all = time.perf_counter()
    for ph in physics:
        results[ph] = {}
        t0 = time.perf_counter()
        steps = 0
        for name, env, params, norm, hidden in plan["columns"]:
            if log:
                log(f"[sim2sim] {ph} / {name}: {len(plan['tasks'])} tasks x {args.trials} trials x {env.n_jumps} "
                    f"jumps ({env.episode_steps} steps per episode)")
            results[ph][name] = success_table(env, ph, params, norm, plan["tasks"], args.trials, args.seed,
                                              args.batch, hidden, args.threads, log)
            steps += len(plan["tasks"]) * args.trials * env.episode_steps
        wall = time.perf_counter() - t0
        eng = PHYSICS[ph].engine
        timing[ph] = {"wall_s": wall, "env_steps_per_s": steps / wall,
                      "device": device if eng == "mjx" else
                      f"C engine on CPU ({args.threads} thread{'s' * (args.threads > 1)}) + controller on {device}"}
    ckpt = plan["ckpt"]
    report = {
        "command": "python -m mjx_jump.sim2sim " + shlex.join(argv),
        "date": time.strftime("%Y-%m-%d %H:%M"), "device": device, "jax_version": jax.__version__,
        "mujoco_version": mujoco.__version__, "wall_s": time.perf_counter() - t_all,
        "checkpoint": None if ckpt is None else {"directory": ckpt.directory, "step": ckpt.step,
                                                 "preset": ckpt.config["preset"]},
        "preset": plan["preset"], "trials": args.trials, "jumps_per_trial": args.jumps_per_trial, "seed": args.seed,
        "batch": args.batch, "success_definition": protocol.SUCCESS_DEFINITION,
        "tasks": {k: list(v) for k, v in plan["tasks"].items()}, "physics": physics,
        "physics_descriptions": {k: PHYSICS[k].description for k in physics}, "timing": timing,
        "columns": [c[0] for c in plan["columns"]], "results": results, "env": to_json(plan["cfg"]),
    }
    md = write_report(args.out, "sim2sim", report, to_markdown(report))
    if log:
        print(md, flush=True)
        print(f"[sim2sim] wrote {os.path.join(args.out, 'sim2sim.json')} and sim2sim.md", flush=True)
    return report


if __name__ == "__main__":
    cli.run_main("sim2sim", main)
