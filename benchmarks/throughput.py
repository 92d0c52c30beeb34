"""Throughput of raw MJX physics vs the full 500 Hz stack (estimator + WBC + QP + physics) on one device.

Usage:  python benchmarks/throughput.py --envs 1024 4096 16384 --steps 500 --out benchmarks/results/throughput.json

Raw physics = our scene (same MJX model and solver options) stepped with `physics.step` under a joint PD servo
computed inside the step (the cheapest controller that keeps the robot standing); full stack = `Stack.step`
(estimator, WBC IK, QP, motors, physics) under the standing command; env (`--only env` or `all`) = the jumping
env's step with the residual policy acting (gait scheduler, acceleration and swing controllers, policy MLP, the
stack, reward and termination: what ARS rolls out); all states on device, one jitted `lax.scan` of `--steps`
steps per call. `--set wbc.qp_iterations=12 ...` overrides stack config fields (dotted, as config.replace).
Compile time = lower + compile of the jitted call. Memory = XLA's memory analysis of the compiled call
(arguments + outputs + temporaries), also per env. Steps/s counts env-steps.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from mjx_jump import physics, policy  # noqa: E402
from mjx_jump.config import ConfigError, parse_overrides, replace, stack_preset  # noqa: E402
from mjx_jump.env import make_env  # noqa: E402
from mjx_jump.rollout import SineCommand  # noqa: E402
from mjx_jump.stack import Stack  # noqa: E402


def make_raw(stack: Stack, n_steps: int):
    mx = stack.mjx_model
    q0 = jnp.asarray(stack.stand_qpos())[7:]

    def run(states):
        def one(d):
            def body(d, _):
                ctrl = 100.0 * (q0 - d.qpos[7:]) - 2.0 * d.qvel[6:]
                return physics.step(mx, d, ctrl), None
            return jax.lax.scan(body, d, None, length=n_steps)[0]
        return jax.vmap(one)(states)
    return jax.jit(run)


def make_full(stack: Stack, n_steps: int):
    cmd = SineCommand.stand(0.27)
    z43 = jnp.zeros((4, 3))
    ones = jnp.ones(4)

    def run(states):
        def one(s):
            def body(s, _):
                s, _info = stack.step(s, cmd(s.step * stack.dt), z43, z43, ones)
                return s, None
            return jax.lax.scan(body, s, None, length=n_steps)[0]
        return jax.vmap(one)(states)
    return jax.jit(run)


def make_env_step(env, n_steps: int):
    """The jumping env's step under the residual policy (random, small output weights: the MLP is computed)."""
    params = 0.01 * policy.init_params(jax.random.PRNGKey(1), env.observation_size, env.action_size)
    norm = policy.init_normalizer(env.observation_size)

    def run(states):
        def one(s):
            def body(s, _):
                return env.step(s, policy.apply(params, norm, s.obs)), None
            return jax.lax.scan(body, s, None, length=n_steps)[0]
        return jax.vmap(one)(states)
    return jax.jit(run)


def stack_states(stack: Stack, n: int):
    """n standing stack states, built under jit so the pytree matches what the jitted step returns (else the
    second call recompiles)."""
    return jax.jit(lambda: jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + x.shape),
                                        stack.init(stack.stand_qpos())))()


def env_states(env, n: int):
    """n reset jumping-env states (keys 0..n-1 of PRNGKey(0))."""
    return jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))


def time_fn(fn, states, n_steps, n_envs, repeats):
    """Compile explicitly (lower + compile: the compile time), read XLA's memory analysis of the executable (device
    memory it needs: arguments + outputs + temporaries, minus donated aliases; per env = / n_envs), then time."""
    t0 = time.perf_counter()
    compiled = fn.lower(states).compile()
    compile_s = time.perf_counter() - t0
    mem = {}
    try:
        ma = compiled.memory_analysis()
        total = (ma.argument_size_in_bytes + ma.output_size_in_bytes + ma.temp_size_in_bytes
                 - ma.alias_size_in_bytes)
        mem = {"bytes": int(total), "temp_bytes": int(ma.temp_size_in_bytes), "bytes_per_env": total / n_envs}
    except Exception as e:  # not every backend reports it
        mem = {"error": repr(e)}
    out = jax.block_until_ready(compiled(states))  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(out))
        times.append(time.perf_counter() - t0)
    best = min(times)
    return {"steps_per_s": n_envs * n_steps / best, "compile_s": compile_s, "run_s": best, "memory": mem}


def stack_config(parser, overrides, preset: str = "default"):
    """(StackConfig, parsed overrides) of the --set KEY=VALUE overrides on a stack preset; a bad field or value
    ends the command through parser.error, naming it, before anything compiles (shared by the benchmarks)."""
    try:
        ov = parse_overrides(overrides, {"stack": stack_preset(preset)}, bare="stack",
                             example="wbc.qp_iterations=12")["stack"]
        return replace(stack_preset(preset), **ov).validate(), ov
    except ConfigError as e:
        parser.error(str(e))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, nargs="+", default=[64])
    p.add_argument("--steps", type=int, default=200, help="steps per jitted call")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--preset", default="default", help="stack preset (mjx_jump.config.STACK_PRESETS)")
    p.add_argument("--only", choices=["raw", "full", "env", "both", "all"], default="both",
                   help="both = raw + full stack; all = raw + full stack + jumping env with the policy")
    p.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="stack config overrides, e.g. wbc.qp_iterations=12 wbc.qp_impl=library")
    p.add_argument("--out", default=None, help="JSON file for the results")
    a = p.parse_args(argv)
    stack_cfg, overrides = stack_config(p, a.overrides, a.preset)
    stack = Stack(stack_cfg)
    env = make_env("residual", stack=stack_cfg) if a.only in ("env", "all") else None
    dev = jax.devices()[0]
    rows = []
    print(f"device: {dev.device_kind} ({dev.platform}), jax {jax.__version__}, preset {a.preset}", flush=True)
    print(f"{'envs':>7} {'raw steps/s':>14} {'full steps/s':>14} {'ratio':>7} {'raw compile':>12} {'full compile':>13} "
          f"{'raw KiB/env':>12} {'full KiB/env':>13}")
    for n in a.envs:
        states = stack_states(stack, n)
        row = {"envs": n, "steps_per_call": a.steps}
        if a.only in ("raw", "both", "all"):
            row["raw"] = time_fn(make_raw(stack, a.steps), states.data, a.steps, n, a.repeats)
        if a.only in ("full", "both", "all"):
            row["full"] = time_fn(make_full(stack, a.steps), states, a.steps, n, a.repeats)
        if env is not None:
            row["env"] = time_fn(make_env_step(env, a.steps), env_states(env, n), a.steps, n, a.repeats)
        for k in ("full", "env"):
            if "raw" in row and k in row:
                row["ratio" if k == "full" else "env_ratio"] = row[k]["steps_per_s"] / row["raw"]["steps_per_s"]
        rows.append(row)
        g = lambda k, f: row.get(k, {}).get(f, float("nan"))
        kib = lambda r, k: r.get(k, {}).get("memory", {}).get("bytes_per_env", float("nan")) / 1024
        print(f"{n:>7} {g('raw', 'steps_per_s'):>14,.0f} {g('full', 'steps_per_s'):>14,.0f} "
              f"{row.get('ratio', float('nan')):>7.3f} {g('raw', 'compile_s'):>11.1f}s {g('full', 'compile_s'):>12.1f}s "
              f"{kib(row, 'raw'):>12.1f} {kib(row, 'full'):>13.1f}", flush=True)
        if "env" in row:
            print(f"{'':>7} env (policy + controllers + stack): {g('env', 'steps_per_s'):,.0f} steps/s, ratio to raw "
                  f"{row.get('env_ratio', float('nan')):.3f}, compile {g('env', 'compile_s'):.1f} s, "
                  f"{kib(row, 'env'):.1f} KiB/env", flush=True)
    result = {"device": dev.device_kind, "platform": dev.platform, "jax": jax.__version__,
              "host": platform.node(), "date": time.strftime("%Y-%m-%d"), "preset": a.preset,
              "overrides": overrides, "xla_flags": os.environ.get("XLA_FLAGS", ""),
              "command": "python benchmarks/throughput.py " + " ".join(sys.argv[1:] if argv is None else argv),
              "rows": rows}
    if a.out:
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        with open(a.out, "w") as f:
            json.dump(result, f, indent=1)
    return result


if __name__ == "__main__":
    main()
