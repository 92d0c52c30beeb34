"""Record `deploy run`'s native loop and sim2sim's native rollout of the same trial tick by tick, and compare them.

    PYTHONPATH=$PWD python benchmarks/deploy_trace.py --bundle runs/B_rp --ticks 5000 --out runs/trace.npz
    PYTHONPATH=$PWD python benchmarks/deploy_trace.py --compare runs/trace.npz

Per tick k (both paths): the plant's qpos / qvel before the tick's command (float64), the sensors the controller
read (float32: IMU quaternion, gyro, accelerometer, joints, foot contact), the motor command (q_des, qd_des, tau_ff,
kp, kd), the torques applied, the filter state after the tick's update, the tick count (gait phase) and the jump's
start and target as the controller holds them. `--compare` prints the first tick where each quantity differs and
the landing errors of both. `--fresh-contact`: deploy with the plant's
contact read from the state it has just stepped to (a tick fresher than the env's contact sensor). Variants that change only rounding (for the noise floor): `--base-state` (deploy's
internal model on the plant's base state), `--sim2sim-batch 2` (sim2sim's rollout vmapped over two copies of the
trial), `--qp-env-form` (deploy's QP unrolled with multiply-sum products, as the env's), `--qp-env-products`
(only its products as the env's), `--x64` (both
controllers in float64), `--exact-reset` (deploy's filter started from the plant's qpos, as the env's reset starts
it, not from its float32 sensors), `--sensors-x64` (with --x64: both plants' state unrounded to the controllers; the
two paths then differ only by their programs' float64 rounding). The QP's carried penalty (`qp_rho`, with
wbc.qp_rho_carry) is recorded too.
"""
from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np


def _float64_sensors() -> None:
    """Both plants hand the controllers their state unrounded (float64) instead of as float32 readings: the
    deploy plant's sensors and motor-model inputs, sim2sim's observed state. A float64 run then starts both paths
    from the same numbers and differs only by the two programs' own float64 rounding (a diagnostic: this replaces
    the plants' methods for the process)."""
    import mujoco

    from mjx_jump.deploy.plant import NativeRobot
    from mjx_jump.deploy.step import Sensors
    from mjx_jump.sim2sim import NativePlant

    f = lambda x: np.array(x, np.float64)

    def read(self):
        d, sl = self.d, self._sl
        return Sensors(quat=f(d.sensordata[sl["orientation"]]), gyro=f(d.sensordata[sl["gyro"]]),
                       accel=f(d.sensordata[sl["accelerometer"]]), q=f(d.qpos[7:]), qd=f(d.qvel[6:]),
                       foot_contact=self._contact.copy() if self.foot_contact else None, t=float(d.time))

    def write(self, cmd):
        d = self.d
        d.ctrl[:] = np.asarray(self._motor(f(d.qpos[7:]), f(d.qvel[6:]), f(cmd.q_des), f(cmd.qd_des), f(cmd.tau_ff),
                                           f(cmd.kp), f(cmd.kd)), np.float64)
        self._contact = self._touching()
        mujoco.mj_step2(self.m, d)
        mujoco.mj_step1(self.m, d)

    NativeRobot.read, NativeRobot.write = read, write
    NativePlant.observed = lambda self: (self.qpos.copy(), self.qvel.copy(), self.sensordata.copy())


def _setup(bundle: str, trial: int, seed: int, qp_form: dict | None = None):
    from mjx_jump.config import from_json
    from mjx_jump.deploy.step import DeployController, JumpQueue, nominal
    from mjx_jump.deploy.plant import NativeRobot
    from mjx_jump.env import JumpEnv
    from mjx_jump.export import read_bundle
    from mjx_jump.rollout import trial_keys
    from mjx_jump.sim2sim import native_model

    cfg = from_json(read_bundle(bundle)["env_config"]).validate()
    jumps = [list(t) for t in cfg.tasks]
    env = JumpEnv(dataclasses.replace(nominal(cfg), tasks=tuple(tuple(j) for j in jumps)).validate())
    key = trial_keys(seed, trial + 1)[trial]
    s0 = jax.jit(env.reset)(key, jnp.asarray(jumps, jnp.float32))
    m = native_model(cfg)
    qpos, qvel = np.asarray(s0.stack.data.qpos, np.float64), np.asarray(s0.stack.data.qvel, np.float64)
    plant = NativeRobot(m, cfg, qpos, qvel)
    ctrl = DeployController(bundle, model_sha=plant.model_sha256, commands=JumpQueue(jumps), **(qp_form or {}))
    return cfg, env, key, jumps, s0, m, plant, ctrl


def record_deploy(ctrl, plant, ticks: int, base_pos, base_state: bool = False, fresh_contact: bool = False,
                  exact_reset: bool = False) -> dict:
    """deploy.plant.run's loop, unpaced, recording every tick. fresh_contact: the foot contact of the state just
    read (the plant's contact timing before it read the env's). exact_reset: the filter started from the plant's
    own orientation and joints (as the env's reset starts it) instead of their float32 sensor readings."""
    s = plant.read()
    if exact_reset:
        s.quat, s.q = plant.d.qpos[3:7].copy(), plant.d.qpos[7:].copy()
    ctrl.reset(s, base_pos)
    n_cycle = ctrl.fn.n_cycle
    rec = {k: [] for k in ("qpos", "qvel", "quat", "gyro", "accel", "q", "qd", "contact", "q_des", "qd_des",
                           "tau_ff", "kp", "kd", "tau", "est_x", "step", "jump_start", "target", "qp_rho")}
    from mjx_jump.env import jump_target
    from mjx_jump.robot import quat_to_rot, rot_to_rpy

    landing = []
    aim = jax.jit(lambda qpos, task: jump_target(qpos[0:3], rot_to_rpy(quat_to_rot(qpos[3:7]))[2], task))
    target = np.asarray(aim(np.asarray(plant.d.qpos, np.float32), ctrl.task)[1])
    for k in range(ticks):
        s = plant.read()
        if base_state:
            s.base_state = np.concatenate([plant.d.qpos[0:3], plant.d.qvel[0:3]]).astype(np.float32)
        if fresh_contact:
            s.foot_contact = plant._touching()
        if k > 0 and k % n_cycle == 0:
            landing.append(float(np.linalg.norm(plant.d.qpos[0:2] - target[:2])))
        rec["qpos"].append(plant.d.qpos.copy())
        rec["qvel"].append(plant.d.qvel.copy())
        for f in ("quat", "gyro", "accel", "q", "qd"):
            rec[f].append(np.asarray(getattr(s, f)).copy())
        rec["contact"].append(np.asarray(s.foot_contact, bool).copy())
        cmd = ctrl.step(s)
        if k > 0 and k % n_cycle == 0:
            target = np.asarray(aim(np.asarray(plant.d.qpos, np.float32), ctrl.task)[1])
        for f in ("q_des", "qd_des", "tau_ff", "kp", "kd"):
            rec[f].append(np.asarray(getattr(cmd, f)).copy())
        st = ctrl.state
        rec["est_x"].append(np.asarray(st.est.x))
        rec["step"].append(int(st.step))
        rec["jump_start"].append(np.asarray(st.jump_start))
        rec["target"].append(np.asarray(st.target))
        rec["qp_rho"].append(np.asarray(np.nan if st.qp_rho is None else st.qp_rho))
        plant.write(cmd)
        rec["tau"].append(plant.d.ctrl.copy())
    out = {k: np.stack([np.asarray(v) for v in vs]) for k, vs in rec.items()}
    out["landing"] = np.asarray(landing)
    out["fault"] = np.asarray(str(ctrl.fault))
    return out


def record_sim2sim(env, m, key, jumps, params, norm, hidden, ticks: int, batch: int = 1) -> dict:
    """sim2sim.native_rollout of the trial (`batch` copies of it), recording env 0 every tick through its hook."""
    from mjx_jump.sim2sim import native_rollout

    st = env.stack
    rec = {k: [] for k in FIELDS}
    kp0 = np.tile(np.asarray(env.cfg.stack.motor.kp, np.float32), 4)
    kd0 = np.tile(np.asarray(env.cfg.stack.motor.kd, np.float32), 4)
    contact = []  # the contact the env read at tick k: Stack.foot_contact of tick k-1's state (at 0: the reset's)

    def on_step(k, p, plant):
        qpos, qvel, sd = plant.observed()
        rec["qpos"].append(plant.qpos[0].copy())
        rec["qvel"].append(plant.qvel[0].copy())
        rec["quat"].append(sd[0, st.s_quat])
        rec["gyro"].append(sd[0, st.s_gyro])
        rec["accel"].append(sd[0, st.s_acc])
        rec["q"].append(qpos[0, 7:])
        rec["qd"].append(qvel[0, 6:])
        feet = np.asarray(jax.vmap(st.foot_contact)(p.state.stack))[0]  # control leaves the state's data as it was
        rec["contact"].append(contact[-1] if contact else feet)
        contact.append(feet)
        w = p.act.wbc
        rec["q_des"].append(np.asarray(w.q_des)[0])
        rec["qd_des"].append(np.asarray(w.qd_des)[0])
        rec["tau_ff"].append(np.asarray(w.tau_ff)[0])
        ks = np.ones(12, np.float32) if w.kp_scale is None else np.asarray(w.kp_scale)[0]
        kds = np.ones(12, np.float32) if w.kd_scale is None else np.asarray(w.kd_scale)[0]
        rec["kp"].append(kp0 * ks)
        rec["kd"].append(kd0 * kds)
        rec["tau"].append(np.asarray(p.tau, np.float64)[0])
        rec["est_x"].append(np.asarray(p.state.stack.est.x)[0])
        rec["step"].append(int(np.asarray(p.state.info.clock)[0]) + 1)
        rec["jump_start"].append(np.asarray(p.state.info.jump_start_est)[0])
        rec["target"].append(np.asarray(p.state.info.target_est)[0])
        rho = p.state.stack.qp_rho
        rec["qp_rho"].append(np.asarray(np.nan if rho is None else np.asarray(rho)[0]))

    keys = np.repeat(np.asarray(key)[None], batch, 0)
    tasks = np.repeat(np.asarray(jumps, np.float32)[None], batch, 0)
    s, _, _ = native_rollout(env, m, keys, tasks, params, norm, hidden, steps=ticks, on_step=on_step)
    out = {k: np.stack([np.asarray(v) for v in vs]) for k, vs in rec.items()}
    out["landing"] = np.asarray(s.info.landing_error)[0]
    out["landing_all"] = np.asarray(s.info.landing_error)
    return out


FIELDS = ("qpos", "qvel", "quat", "gyro", "accel", "q", "qd", "contact", "est_x", "step", "jump_start", "target",
          "q_des", "qd_des", "tau_ff", "kp", "kd", "tau", "qp_rho")


def compare(a: dict, b: dict, names=("deploy", "sim2sim"), show: int = 3) -> dict:
    """First tick where each recorded quantity differs (exactly, and by more than 1e-6 relative), and by how much."""
    n = min(len(a["qpos"]), len(b["qpos"]))
    res = {}
    for f in FIELDS:
        if f not in a or f not in b:  # (a recording made before the field was recorded)
            continue
        x, y = np.asarray(a[f][:n], np.float64).reshape(n, -1), np.asarray(b[f][:n], np.float64).reshape(n, -1)
        d = np.abs(x - y)
        scale = np.maximum(np.abs(x), np.abs(y))
        per = d.max(axis=1)
        rel = (d / np.maximum(scale, 1e-30)).max(axis=1)
        first = int(np.argmax(per > 0)) if np.any(per > 0) else None
        first_rel = int(np.argmax(rel > 1e-6)) if np.any(rel > 1e-6) else None
        res[f] = {"first_tick": first, "abs_at_first": None if first is None else float(per[first]),
                  "rel_at_first": None if first is None else float(rel[first]),
                  "entry_at_first": None if first is None else int(np.argmax(d[first])),
                  "first_tick_rel_1e-6": first_rel,
                  "max_abs_first_100": float(per[:100].max()), "max_abs_first_1000": float(per[:1000].max()),
                  "max_abs": float(per.max())}
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bundle", default="runs/B_rp")
    p.add_argument("--ticks", type=int, default=5000)
    p.add_argument("--trial", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="write both recordings to this .npz")
    p.add_argument("--only", choices=["deploy", "sim2sim", "both"], default="both")
    p.add_argument("--base-state", action="store_true", help="deploy: the plant's base state for the internal model")
    p.add_argument("--fresh-contact", action="store_true",
                   help="deploy: the foot contact of the state just read (the plant's old contact timing)")
    p.add_argument("--qp-env-form", action="store_true",
                   help="deploy: the QP in the env's form (unrolled, multiply-sum products) instead of deploy's")
    p.add_argument("--qp-env-products", action="store_true",
                   help="deploy: the QP's set-up products as the env's (multiply-sum), its iterations still a loop")
    p.add_argument("--exact-reset", action="store_true",
                   help="deploy: the filter started from the plant's qpos, not its float32 sensors (the env's reset)")
    p.add_argument("--sensors-x64", action="store_true",
                   help="with --x64: both plants' state to the controllers unrounded (float64), not float32 readings")
    p.add_argument("--sim2sim-batch", type=int, default=1)
    p.add_argument("--x64", action="store_true", help="jax_enable_x64 (both controllers in float64)")
    p.add_argument("--compare", nargs="+", default=None, metavar="NPZ",
                   help="compare recordings instead: one file (its deploy vs its sim2sim) or two (PREFIX:FILE, "
                        "e.g. deploy:a.npz sim2sim:b.npz)")
    args = p.parse_args(argv)
    if args.compare:
        recs = []
        for spec in args.compare:
            if ":" in spec:
                pre, f = spec.split(":", 1)
                z = np.load(f)
                recs.append(({k[len(pre) + 1:]: z[k] for k in z.files if k.startswith(pre + "_")}, f"{pre}:{f}"))
            else:
                z = np.load(spec)
                for pre in ("deploy", "sim2sim"):
                    recs.append(({k[len(pre) + 1:]: z[k] for k in z.files if k.startswith(pre + "_")},
                                 f"{pre}:{spec}"))
        (a, na), (b, nb) = recs[:2]
        res = compare(a, b)
        print(f"{na} vs {nb}")
        for f, r in res.items():
            print(f"  {f:10s} first differs at tick {r['first_tick']} (abs {r['abs_at_first']}, rel "
                  f"{r['rel_at_first']}, entry {r['entry_at_first']}); first rel>1e-6 at {r['first_tick_rel_1e-6']}; "
                  f"max abs first 100 / 1000 / all: {r['max_abs_first_100']:.3g} / {r['max_abs_first_1000']:.3g} / "
                  f"{r['max_abs']:.3g}")
        n = min(len(a["landing"]), len(b["landing"]), 5)
        la, lb = np.asarray(a["landing"])[:n], np.asarray(b["landing"])[:n]
        print("  landing errors (m):", np.round(la, 5), np.round(lb, 5))
        print("  |difference| (mm):", np.round(1e3 * np.abs(la - lb), 2))
        return res
    if args.x64:
        jax.config.update("jax_enable_x64", True)
    if args.sensors_x64:
        if not args.x64:
            p.error("--sensors-x64 needs --x64")
        _float64_sensors()
    cfg, env, key, jumps, s0, m, plant, ctrl = _setup(args.bundle, args.trial, args.seed,
                                                        dict(qp_unroll=None, qp_matmul=None) if args.qp_env_form
                                                        else dict(qp_matmul=None) if args.qp_env_products else None)
    out = {}
    if args.only in ("deploy", "both"):
        t = time.perf_counter()
        d = record_deploy(ctrl, plant, args.ticks, np.asarray(s0.stack.data.qpos[0:3]), args.base_state,
                          args.fresh_contact, args.exact_reset)
        print(f"deploy: {time.perf_counter() - t:.0f} s, landing {np.round(d['landing'][:5], 5)}", flush=True)
        out.update({f"deploy_{k}": v for k, v in d.items()})
    if args.only in ("sim2sim", "both"):
        t = time.perf_counter()
        params = None if ctrl.header["policy"] is None else ctrl.params
        norm = None if ctrl.header["policy"] is None else ctrl.norm
        s = record_sim2sim(env, m, key, jumps, params, norm, ctrl.fn.hidden, min(args.ticks, env.episode_steps),
                           args.sim2sim_batch)
        print(f"sim2sim: {time.perf_counter() - t:.0f} s, landing {np.round(s['landing'][:5], 5)}", flush=True)
        out.update({f"sim2sim_{k}": v for k, v in s.items()})
    if args.out:
        np.savez_compressed(args.out, **out)
    if args.only == "both":
        res = compare(d, s)
        for f, r in res.items():
            print(f"  {f:10s} first differs at tick {r['first_tick']} (abs {r['abs_at_first']}, rel "
                  f"{r['rel_at_first']}, entry {r['entry_at_first']}); max abs first 100 / 1000 / all: "
                  f"{r['max_abs_first_100']:.3g} / {r['max_abs_first_1000']:.3g} / {r['max_abs']:.3g}")
        n = min(len(d["landing"]), len(s["landing"]), 5)
        print("  |landing difference| (mm):", np.round(1e3 * np.abs(d["landing"][:n] - s["landing"][:n]), 2))


if __name__ == "__main__":
    main()
