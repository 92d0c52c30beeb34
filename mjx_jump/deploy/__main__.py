"""`python -m mjx_jump.deploy {bundle,bench,run}`: make a deployment bundle, benchmark the step, run a robot."""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_jump import cli
from mjx_jump.config import ConfigError, env_preset, from_json
from mjx_jump.deploy.plant import NativeRobot, run
from mjx_jump.deploy.step import (DeployController, JumpQueue, compile_counter, no_gc_pauses, nominal,
                                  percentiles_ms, safe_command)
from mjx_jump.export import BundleError, export_bundle, export_bundle_from_checkpoint, read_bundle


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        return f"{names[0]} ({len(names)} cores)" if names else platform.processor()
    except OSError:
        return platform.processor() or "unknown CPU"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mjx_jump.deploy",
                                description="Deploy the controller (+ policy) on one robot at 500 Hz.",
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="examples:\n"
                                "  python -m mjx_jump.deploy bundle --checkpoint experiments/results/residual_plus "
                                "--out runs/B\n"
                                "  python -m mjx_jump.deploy bench --bundle runs/B --ticks 10000 --json bench.json\n"
                                "  python -m mjx_jump.deploy run --bundle runs/B --plant native --seconds 10")
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("bundle", help="make a deployment bundle from a training run (or a preset: the controller)")
    src = b.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", metavar="RUN", help="training run directory (or its checkpoints/)")
    src.add_argument("--preset", help="an env preset, the controller alone (no policy)")
    b.add_argument("--step", type=int, default=None, help="checkpoint iteration (default: the latest)")
    b.add_argument("--out", required=True, metavar="DIR", help="bundle directory to write")
    for name, hlp in (("bench", "latency of the controller step over --ticks ticks (not paced)"),
                      ("run", "step a robot at wall-clock 500 Hz")):
        s = sub.add_parser(name, help=hlp)
        s.add_argument("--bundle", required=True, metavar="DIR")
        s.add_argument("--plant", choices=["native"], default="native", help="the robot: native MuJoCo")
        s.add_argument("--trial", type=int, default=0, help="initial state of the protocol's trial i (seed --seed)")
        s.add_argument("--seed", type=int, default=0)
        s.add_argument("--jumps", nargs="+", default=None, metavar="DX,DY,DYAW",
                       help="the jump queue (default: the bundle config's task list, the paper's 5-jump episode)")
        s.add_argument("--no-foot-contact", action="store_true",
                       help="the robot reports no foot contact (the controller's kinematic estimate instead)")
        s.add_argument("--json", default=None, metavar="FILE", help="write the report as JSON")
        s.add_argument("--quiet", action="store_true")
        if name == "bench":
            s.add_argument("--ticks", type=int, default=10000)
        else:
            s.add_argument("--seconds", type=cli.finite_float, default=10.0)
            s.add_argument("--compare-sim2sim", action="store_true",
                           help="also run sim2sim's native rollout from the same initial state (landing errors)")
    return p


def _jumps(args, cfg) -> list:
    if args.jumps is None:
        return [list(t) for t in cfg.tasks]
    out = []
    for text in args.jumps:
        try:
            v = [float(x) for x in text.split(",")]
        except ValueError:
            v = []
        if len(v) != 3 or not np.all(np.isfinite(v)):
            raise ConfigError(f"--jumps {text!r}: a jump is dx,dy,dyaw (three finite numbers)")
        out.append(v)
    return out


def _setup(args, parser):
    """(controller, plant, initial state) for bench/run; argument and bundle errors end the program in one line."""
    if args.json is not None:
        try:
            cli.writable_file(args.json, "--json", (".json",))
        except ConfigError as e:
            parser.error(str(e))
    if args.trial < 0 or not 0 <= args.seed < 2 ** 32:
        parser.error(f"--trial {args.trial} / --seed {args.seed}: trial >= 0, seed in [0, 2**32)")
    try:
        header = read_bundle(args.bundle)
        cfg = from_json(header["env_config"]).validate()
        jumps = _jumps(args, cfg)
    except (BundleError, ConfigError, FileNotFoundError) as e:
        sys.exit(f"error: {e}")
    from mjx_jump.rollout import trial_keys
    from mjx_jump.sim2sim import native_model

    try:
        m = native_model(cfg)
    except ConfigError as e:
        sys.exit(f"error: --plant native: {e}")
    # The protocol's trial: env.reset of its key with the queued jumps as the task list (sim2sim's initial state).
    from mjx_jump.env import JumpEnv
    env = JumpEnv(dataclasses.replace(nominal(cfg), tasks=tuple(tuple(j) for j in jumps)).validate())
    key = trial_keys(args.seed, args.trial + 1)[args.trial]
    s0 = jax.jit(env.reset)(key, jnp.asarray(jumps, jnp.float32))
    qpos, qvel = np.asarray(s0.stack.data.qpos, np.float64), np.asarray(s0.stack.data.qvel, np.float64)
    plant = NativeRobot(m, cfg, qpos, qvel, foot_contact=not args.no_foot_contact)
    try:
        ctrl = DeployController(args.bundle, model_sha=plant.model_sha256, commands=JumpQueue(jumps))
    except BundleError as e:
        plant.write(safe_command(cfg.stack.motor))  # the robot gets the damped stand, never nothing
        sys.exit(f"error: {e} (sent the safe command: damped stand)")
    return ctrl, plant, env, s0, key, jumps


def _write(args, report: dict) -> None:
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)
    if not args.quiet:
        print(json.dumps({k: v for k, v in report.items() if k not in ("jumps", "env")}, indent=1))


def _header(args, ctrl) -> dict:
    return {"command": "python -m mjx_jump.deploy " + " ".join(sys.argv[1:]), "date": time.strftime("%Y-%m-%d %H:%M"),
            "cpu": cpu_name(), "jax_version": jax.__version__, "bundle": os.path.abspath(args.bundle),
            "bundle_source": ctrl.header.get("source"), "model_sha256": ctrl.header["model"]["sha256"],
            "trial": args.trial, "seed": args.seed,
            "jax_cpu_async_dispatch": bool(jax.config.values["jax_cpu_enable_async_dispatch"]),
            "jax_enable_x64": bool(jax.config.jax_enable_x64), "xla_flags": os.environ.get("XLA_FLAGS", "")}


def main(argv=None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    log = None if getattr(args, "quiet", False) else (lambda msg: print(msg, flush=True))
    if args.cmd == "bundle":
        try:
            cli.writable_dir(args.out, "--out")
            if args.preset is not None:
                if args.step is not None:
                    raise ConfigError("--step needs --checkpoint")
                out = export_bundle(args.out, env_preset(args.preset), source={"preset": args.preset})
            else:
                out = export_bundle_from_checkpoint(args.checkpoint, args.out, args.step)
        except ConfigError as e:
            parser.error(str(e))
        except (BundleError, OSError, ValueError, RuntimeError) as e:
            sys.exit(f"error: {e}")
        h = read_bundle(out)
        print(f"bundle {out}: model {h['model']['sha256'][:12]}, config {h['config_sha256'][:12]}, "
              f"policy {'none (the controller alone)' if h['policy'] is None else h['policy']['file']}")
        return h
    if args.cmd == "bench" and args.ticks < 1:
        parser.error(f"--ticks {args.ticks}: must be >= 1")
    if args.cmd == "run" and args.seconds <= 0:
        parser.error(f"--seconds {args.seconds}: must be > 0")
    ctrl, plant, env, s0, key, jumps = _setup(args, parser)
    if args.cmd == "bench":
        report = bench(ctrl, plant, args.ticks, base_pos=np.asarray(s0.stack.data.qpos[0:3]), log=log)
        report = {**_header(args, ctrl), **report}
        _write(args, report)
        return report
    ticks = int(round(args.seconds / ctrl.dt))
    report = run(ctrl, plant, ticks, realtime=True, base_pos=np.asarray(s0.stack.data.qpos[0:3]), log=log)
    report = {**_header(args, ctrl), "plant": "native", "seconds": args.seconds, **report}
    if args.compare_sim2sim:
        report["sim2sim_native"] = sim2sim_reference(ctrl, env, key, jumps, log)
        n = min(len(report["landing_error_m"]), len(jumps))
        d = np.abs(np.asarray(report["landing_error_m"][:n]) - np.asarray(report["sim2sim_native"][:n]))
        report["landing_error_diff_m"] = [float(x) for x in d]
    _write(args, report)
    return report


def bench(ctrl: DeployController, plant: NativeRobot, ticks: int, base_pos=None, log=None) -> dict:
    """Latency of ctrl.step over `ticks` ticks on the plant's sensors (the plant stepped between ticks, untimed,
    not paced): wall time, the process's CPU time (cpu_*, all its threads: not counting waits for a core on a shared
    machine), and the compiles during them."""
    ctrl.reset(plant.read(), base_pos)
    lat, cpu = np.zeros(ticks), np.zeros(ticks)
    counter = compile_counter()
    counter.count, counter.active = 0, True
    try:
        with no_gc_pauses():
            for k in range(ticks):
                s = plant.read()
                t, c = time.perf_counter(), time.process_time()
                cmd = ctrl.step(s)
                lat[k], cpu[k] = time.perf_counter() - t, time.process_time() - c
                plant.write(cmd)
                if log and (k + 1) % 2000 == 0:
                    log(f"[bench] {k + 1}/{ticks}: p50 {1e3 * np.median(lat[:k + 1]):.3f} ms")
    finally:
        counter.active = False
    return {"ticks": ticks, **percentiles_ms(lat), "deadline_misses": int(np.sum(lat > 2e-3)),
            "compiles_during_ticks": counter.count, "fault": ctrl.fault, "falls": int(plant.fell()),
            **{f"cpu_{k}": v for k, v in percentiles_ms(cpu).items()}, "load_average": os.getloadavg()}


def sim2sim_reference(ctrl: DeployController, env, key, jumps, log=None) -> list:
    """sim2sim's native rollout (the batched env on the C engine) of the same trial: its landing errors."""
    from mjx_jump.sim2sim import native_model, native_rollout

    if log:
        log("[deploy] sim2sim native rollout of the same initial state (compiles its own functions)")
    params = None if ctrl.header["policy"] is None else ctrl.params
    norm = None if ctrl.header["policy"] is None else ctrl.norm
    s, _, _ = native_rollout(env, native_model(env.cfg), np.asarray(key)[None], np.asarray(jumps, np.float32)[None],
                             params, norm, ctrl.fn.hidden)
    return [float(x) for x in np.asarray(s.info.landing_error)[0]]


if __name__ == "__main__":
    # One robot's tick is a small program called 500 times a second: run it inline on the calling thread instead
    # of handing it to JAX's dispatch thread and waiting for it (two thread wake-ups per tick, each a wait for a
    # core on a loaded machine). The compiled code is the same. Set before JAX makes its CPU client (it has not
    # yet here); JAX_CPU_ENABLE_ASYNC_DISPATCH in the environment overrides it.
    if "JAX_CPU_ENABLE_ASYNC_DISPATCH" not in os.environ:
        jax.config.update("jax_cpu_enable_async_dispatch", False)
    cli.run_main("deploy", main)
