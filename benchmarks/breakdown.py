"""Per-stage cost of one 500 Hz step: each stage jitted alone, vmapped over the same batch of standing Go1s.

Usage:  python benchmarks/breakdown.py --envs 4096 --out benchmarks/results/breakdown.json

Stages: physics sense (position/velocity forward pass), Kalman filter update, WBC planning (IK, task
accelerations, dynamics, QP assembly), QP solve, motors + physics advance (actuation, contact solve,
integration), and for reference the whole stack step and the whole jumping-env step. Times are the median of
`--repeats` calls (each blocked on), in ms per call for the whole batch, and the share of the stack step; beside
them, the kernels each stage launches when compiled alone (benchmarks/kernel_count.py's count of its HLO), and
for the whole stack and env steps their launches attributed to the stages (named scopes in the compiled step).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp

sys.path[:0] = [os.path.dirname(os.path.dirname(os.path.abspath(__file__))), os.path.dirname(os.path.abspath(__file__))]
import kernel_count  # noqa: E402
import throughput  # noqa: E402
from mjx_jump import estimator, physics, qp, robot, wbc  # noqa: E402
from mjx_jump.env import make_env  # noqa: E402
from mjx_jump.rollout import SineCommand  # noqa: E402
from mjx_jump.stack import full_precision  # noqa: E402


def bench(fn, *args, repeats=20):
    jax.block_until_ready(fn(*args))  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="stack config overrides, e.g. wbc.qp_impl=admm wbc.qp_warm_start=True")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    stack_cfg, _ = throughput.stack_config(p, a.overrides)
    n = a.envs
    env = make_env("controller_only", stack=stack_cfg)
    stack = env.stack
    mx = stack.mjx_model
    cfg = stack.cfg
    cmd = SineCommand.stand(0.27)(0.0)
    z43 = jnp.zeros((4, 3))
    ones = jnp.ones(4)
    keys = jax.random.split(jax.random.PRNGKey(0), n)

    @jax.jit
    def make_states(keys):
        def one(k):
            q = jnp.asarray(stack.stand_qpos()).at[7:].add(jax.random.uniform(k, (12,), minval=-0.03, maxval=0.03))
            return stack.init(q)
        return jax.vmap(one)(keys)

    states = make_states(keys)
    env_states = jax.jit(jax.vmap(env.reset))(keys)
    sensed, views = jax.jit(jax.vmap(lambda s: stack.sense(s, ones)))(states)
    problems = jax.jit(jax.vmap(full_precision(lambda v: wbc.qp_problem(cfg.wbc, v, cmd, z43, z43, ones))))(views)
    outs = jax.jit(jax.vmap(full_precision(lambda v: wbc.wbc(cfg.wbc, v, cmd, z43, z43, ones))))(views)

    def sense_only(s):
        return physics.sense(mx, s.data).qfrc_bias

    def kf(sd, v):
        return estimator.update(sd.est, cfg.estimator, stack.dt, v.base_quat, v.gyro, jnp.array([0, 0, 9.81]),
                                v.q, v.qd, ones).x

    def plan(v):  # every output kept, so XLA cannot prune the IK and dynamics assembly
        with jax.default_matmul_precision("highest"):
            return wbc._plan(cfg.wbc, v, cmd, z43, z43, ones)

    def solve(pr):
        return qp.solve(*pr, iters=cfg.wbc.qp_iterations, impl=cfg.wbc.qp_impl).x  # cold start

    def advance(sd, v, o):
        tau = robot.motor_torque(cfg.motor, v.q, v.qd, o.q_des, o.qd_des, o.tau_ff)
        return physics.advance(mx, sd.data, tau).qpos

    stages = {
        "physics_sense": (sense_only, (states,)),
        "kalman_filter": (kf, (sensed, views)),
        "wbc_plan": (plan, (views,)),
        "qp_solve": (solve, (problems,)),
        "motors_physics_advance": (advance, (sensed, views, outs)),
        "stack_step": (lambda s: stack.step(s, cmd, z43, z43, ones)[0].data.qpos, (states,)),
        "env_step": (lambda s: env.step(s, jnp.zeros(6)).obs, (env_states,)),
    }
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind}, envs {n}")
    res, ops = {}, {}
    for name, (fn, args) in stages.items():
        compiled = jax.jit(jax.vmap(fn)).lower(*args).compile()
        ops[name] = kernel_count.count_hlo(compiled.as_text())  # kernels launched by this stage alone
        res[name] = bench(compiled, *args, repeats=a.repeats)
    total = res["stack_step"]
    rows = []
    for name, ms in res.items():
        k = ops[name]
        rows.append({"stage": name, "ms": ms, "share_of_stack_step": ms / total, "steps_per_s": n / (ms / 1e3),
                     "launches": k["launches"], "while_trips": k["while_trips"],
                     "launches_by_stage": k["by_stage"]})
        print(f"{name:>24} {ms:9.3f} ms  {ms / total * 100:6.1f} %  {n / (ms / 1e3):14,.0f} env-steps/s  "
              f"{k['launches']:7.0f} launches  {k['while_trips']:4.0f} while trips")
    for name in ("stack_step", "env_step"):  # where the whole step's launches come from (named stage scopes)
        by = ops[name]["by_stage"]
        print(f"{name} launches by stage: " + ", ".join(f"{k} {by.get(k, 0.0):.0f}"
                                                         for k in kernel_count.STAGES + ("other",)))
    if a.out:
        with open(a.out, "w") as f:
            json.dump({"device": dev.device_kind, "envs": n, "date": time.strftime("%Y-%m-%d"),
                       "qp_iterations": cfg.wbc.qp_iterations, "qp_impl": cfg.wbc.qp_impl,
                       "overrides": a.overrides, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
