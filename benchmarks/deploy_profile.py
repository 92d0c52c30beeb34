"""Where the deploy tick's time goes: each stage of DeployController's step compiled and timed on its own.

    PYTHONPATH=$PWD python benchmarks/deploy_profile.py --bundle B [--ticks 300] [--reps 2000] [--json F]

Stages (the tick's own functions, called on the inputs of a real tick after --ticks ticks on the native plant):
policy (observation + MLP), sense (the internal model's MJX forward pass + the Kalman filter), filter (the filter
alone), controller (Controller.step: acceleration controller, swing), wbc_plan (IK, Jacobians, the QP's matrices),
qp (the QP solve in the deploy step's form; qp_unrolled: the env's), and the whole tick (compiled as deployed) and DeployController.step (the tick + host work).
Wall time and the process's CPU time per call, p50 / p99 in ms.
"""
import argparse
import dataclasses
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_jump import estimator, gait, policy, qp, wbc
from mjx_jump.deploy.__main__ import cpu_name
from mjx_jump.deploy.plant import NativeRobot
from mjx_jump.deploy.step import DeployController
from mjx_jump.env import JumpEnv
from mjx_jump.rollout import trial_keys
from mjx_jump.sim2sim import native_model
from mjx_jump.stack import StackState


def timeit(fn, args, reps):
    c = jax.jit(fn).lower(*args).compile()
    for _ in range(20):
        jax.block_until_ready(c(*args))
    w, p = np.zeros(reps), np.zeros(reps)
    for i in range(reps):
        t, u = time.perf_counter(), time.process_time()
        jax.block_until_ready(c(*args))
        w[i], p[i] = time.perf_counter() - t, time.process_time() - u
    pct = lambda x, q: float(np.percentile(x, q) * 1e3)
    return {"p50_ms": pct(w, 50), "p99_ms": pct(w, 99), "cpu_p50_ms": pct(p, 50), "cpu_p99_ms": pct(p, 99)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bundle", required=True)
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    ctrl = DeployController(a.bundle)
    fn, cfg = ctrl.fn, ctrl.cfg
    env = JumpEnv(cfg)
    s0 = jax.jit(env.reset)(trial_keys(0, 1)[0])
    plant = NativeRobot(native_model(cfg), cfg, np.asarray(s0.stack.data.qpos), np.asarray(s0.stack.data.qvel))
    ctrl.commands.push(cfg.tasks[0])
    ctrl.reset(plant.read(), np.asarray(s0.stack.data.qpos[0:3]))
    for _ in range(a.ticks):
        plant.write(ctrl.step(plant.read()))
    s = plant.read()
    x = fn.pack(s, ctrl.task)
    st = ctrl.state
    stack, env_, c = fn.stack, fn.env, fn.controller
    ph = gait.phase(st.step, fn.dt, cfg.gait)
    quat, gyro, accel, q, qd = (jnp.asarray(v, jnp.float32) for v in (s.quat, s.gyro, s.accel, s.q, s.qd))
    P, N, H = ctrl.params, ctrl.norm, fn.hidden
    res = {}
    res["policy"] = timeit(lambda est, quat, gyro, q: policy.apply(P, N, env_.observe(
        est.position, est.velocity, quat, gyro, q, st.jump_start, st.target, ph), H), (st.est, quat, gyro, q), a.reps)
    ss = StackState(data=fn._data0.replace(qpos=jnp.concatenate([st.est.position, quat, q]),
                                           qvel=jnp.concatenate([st.est.velocity, gyro, qd])),
                    est=st.est, step=st.step, qp_x=st.qp_x, qp_y=st.qp_y, qp_rho=st.qp_rho)
    sd = jnp.zeros(stack.mj_model.nsensordata).at[stack.s_quat].set(quat).at[stack.s_gyro].set(gyro)
    sd = sd.at[stack.s_acc].set(accel)
    touch = jnp.asarray(s.foot_contact, jnp.float32)
    res["sense"] = timeit(lambda ss, sd: stack.sense(ss, touch, sd)[1].bias, (ss, sd), a.reps)
    res["filter"] = timeit(lambda e: estimator.update(e, cfg.stack.estimator, fn.dt, quat, gyro, accel, q, qd, touch).x,
                           (st.est,), a.reps)
    ss2, view = jax.jit(lambda ss, sd: stack.sense(ss, touch, sd))(ss, sd)
    cont = c.contact(ph, touch > 0.5)
    res["controller"] = timeit(lambda cs, v: c.step(cs, v, ph, cont, st.target, jnp.zeros(6), st.jump_start)[1].foot_pos,
                               (st.controller, view), a.reps)
    _, inp, _ = jax.jit(lambda cs, v: c.step(cs, v, ph, cont, st.target, jnp.zeros(6), st.jump_start))(st.controller, view)
    wc = cfg.stack.wbc
    res["wbc_plan"] = timeit(lambda v, i: wbc.qp_problem(wc, v, i.command, i.foot_pos, i.foot_vel, i.contact),
                             (view, inp), a.reps)
    Pm, qv, A, lo, up = jax.jit(lambda v, i: wbc.qp_problem(wc, v, i.command, i.foot_pos, i.foot_vel,
                                                             i.contact))(view, inp)
    z = jnp.zeros(())
    warm = qp.QPSolution(x=st.qp_x, y=st.qp_y, prim_res=z, dual_res=z, status=jnp.zeros((), jnp.int32),
                         iterations=jnp.zeros((), jnp.int32), rho=st.qp_rho)
    for name, form in (("qp", dict(unroll=False, matmul="dot")), ("qp_unrolled", dict(unroll=True, matmul="reduce"))):
        opts = dataclasses.replace(wbc.QP_POLISH[wc.qp_polish], **form)  # the deploy step's form / the env's
        res[name] = timeit(lambda P_, q_, A_, l_, u_, w: qp.solve(P_, q_, A_, l_, u_, iters=wc.qp_iterations,
                                                                   impl=wc.qp_impl, warm_start=w, options=opts).x,
                           (Pm, qv, A, lo, up, warm), a.reps)
    tick, packed = ctrl._tick, ctrl._state
    for _ in range(20):
        jax.block_until_ready(tick(*packed, x))
    w, p = np.zeros(a.reps), np.zeros(a.reps)
    for i in range(a.reps):
        t, u = time.perf_counter(), time.process_time()
        jax.block_until_ready(tick(*packed, x))
        w[i], p[i] = time.perf_counter() - t, time.process_time() - u
    res["tick"] = {"p50_ms": float(np.median(w) * 1e3), "p99_ms": float(np.percentile(w, 99) * 1e3),
                   "cpu_p50_ms": float(np.median(p) * 1e3), "cpu_p99_ms": float(np.percentile(p, 99) * 1e3)}
    out = {"cpu": cpu_name(), "load_average": os.getloadavg(), "bundle": os.path.abspath(a.bundle),
           "reps": a.reps, "stages": res}
    for k, v in res.items():
        print(f"{k:12s} wall p50 {v['p50_ms']:.3f} p99 {v['p99_ms']:.3f} | cpu p50 {v['cpu_p50_ms']:.3f} "
              f"p99 {v['cpu_p99_ms']:.3f} ms", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
