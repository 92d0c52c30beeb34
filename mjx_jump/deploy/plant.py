"""The Robot interface (read sensors / write a motor command), native MuJoCo as a stand-in robot, and the loop."""
from __future__ import annotations

import os
import time
from typing import Protocol

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_jump import robot
from mjx_jump.config import EnvConfig
from mjx_jump.deploy.step import (DeployController, MotorCommand, Sensors, compile_counter, no_gc_pauses,
                                  percentiles_ms, safe_command)
from mjx_jump.env import jump_target, terminated
from mjx_jump.export import model_sha256
from mjx_jump.robot import quat_to_rot, rot_to_rpy


class Robot(Protocol):
    """What the loop needs of a robot. A Go1 binding (unitree_legged_sdk's low-level UDP interface) implements it
    as: `read` = one LowState (IMU quaternion, gyroscope, accelerometer; per motor q, dq; foot force sensors
    thresholded into foot_contact (a tick fresher than the env's contact sensor, which NativeRobot reproduces);
    its tick as `t`), `write` = one LowCmd with, per motor, q, dq, tau, Kp, Kd
    from the MotorCommand (the SDK's motor order FR, FL, RR, RL x hip, thigh, calf is ours), `model_sha256` = None
    (the bundle is checked against the MJCF of its config instead)."""

    dt: float  # s, the control period

    @property
    def model_sha256(self) -> str | None: ...

    def read(self) -> Sensors: ...

    def write(self, cmd: MotorCommand) -> None: ...


class NativeRobot:
    """A simulated Go1 on native MuJoCo (the C engine, as sim2sim's plant): `write` applies the command through
    the motor model (robot.motor_torque, on the plant's own joint state) and integrates one timestep (mj_step2,
    then mj_step1 for the new state's sensors); `read` returns that state's IMU and encoders, and the foot contact
    of the state the last command was computed on, as the env's contact sensor reads it (Stack.foot_contact: the
    feet's poses of the previous sensed step; at reset, of the reset state). The stand-in robot is the simulator
    the policy was trained and scored on: a contact one tick fresher changes every touchdown's and lift-off's tick
    for the filter and the gait's contact logic. Simulated time advances by `dt` per write, so a late loop makes no
    stale sensors here: it only misses its wall-clock deadline."""

    def __init__(self, m: mujoco.MjModel, cfg: EnvConfig, qpos, qvel=None, foot_contact: bool = True):
        self.m, self.d = m, mujoco.MjData(m)
        self.dt = float(m.opt.timestep)
        self.cfg = cfg
        self.foot_contact = foot_contact
        self._sl = {k: self._sensor(k) for k in ("orientation", "gyro", "accelerometer")}
        self._feet = robot.foot_geom_ids(m)
        self._ground = robot.GroundCheck.from_model(m)
        self._sha = model_sha256(m)
        self._dtype = np.float64 if jax.config.jax_enable_x64 else np.float32  # what the compiled plant takes
        f64 = lambda *s: jax.ShapeDtypeStruct(s, self._dtype)
        z12 = f64(12)
        # The plant's motor model and fall check, compiled before the loop (the plant never compiles mid-run).
        self._motor = jax.jit(lambda q, qd, a, b, c, kp, kd: robot.motor_torque(
            cfg.stack.motor, q, qd, a, b, c, kp=kp, kd=kd)).lower(z12, z12, z12, z12, z12, z12, z12).compile()
        self._fell = jax.jit(lambda qpos, gx, gm: terminated(
            cfg, qpos[2], quat_to_rot(qpos[3:7])[2, 2], jnp.min(self._ground.clearance(gx, gm)))).lower(
            f64(m.nq), f64(m.ngeom, 3), f64(m.ngeom, 9)).compile()
        self.unstable = False
        self.reset(qpos, qvel)

    def _sensor(self, name: str) -> slice:
        i = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SENSOR, name)
        return slice(int(self.m.sensor_adr[i]), int(self.m.sensor_adr[i] + self.m.sensor_dim[i]))

    @property
    def model_sha256(self) -> str:
        return self._sha

    def reset(self, qpos, qvel=None) -> None:
        mujoco.mj_resetData(self.m, self.d)
        self.d.qpos[:] = np.asarray(qpos, np.float64)
        self.d.qvel[:] = 0.0 if qvel is None else np.asarray(qvel, np.float64)
        mujoco.mj_forward(self.m, self.d)
        self._contact = self._touching()
        self.unstable = False

    def _touching(self) -> np.ndarray:
        """(4,) bool: the feet of the current state touching the floor (robot.foot_touching)."""
        return robot.foot_touching(self.d.geom_xpos[self._feet, 2])

    @property
    def time(self) -> float:
        return float(self.d.time)

    def read(self) -> Sensors:
        d, f = self.d, lambda x: np.asarray(x, np.float32)
        contact = self._contact.copy() if self.foot_contact else None
        return Sensors(quat=f(d.sensordata[self._sl["orientation"]]), gyro=f(d.sensordata[self._sl["gyro"]]),
                       accel=f(d.sensordata[self._sl["accelerometer"]]), q=f(d.qpos[7:]), qd=f(d.qvel[6:]),
                       foot_contact=contact, t=float(d.time))

    def write(self, cmd: MotorCommand) -> None:
        d = self.d
        # The controller's float32 view of the state (sim2sim's too), in the compiled motor model's dtype
        f = lambda x: np.asarray(np.asarray(x, np.float32), self._dtype)
        # The motor model applies the command's own per-joint kp/kd, as a robot's motors do.
        tau = self._motor(f(d.qpos[7:]), f(d.qvel[6:]), f(cmd.q_des), f(cmd.qd_des), f(cmd.tau_ff), f(cmd.kp),
                          f(cmd.kd))
        bad = int(mujoco.mjtWarning.mjWARN_BADQACC)
        n_bad = d.warning[bad].number
        d.ctrl[:] = np.asarray(tau, np.float64)
        self._contact = self._touching()  # the next read's contact: this (sensed) state's feet, as the env's
        mujoco.mj_step2(self.m, d)
        mujoco.mj_step1(self.m, d)
        self.unstable |= d.warning[bad].number != n_bad

    def fell(self) -> bool:
        """The env's termination test (height, uprightness, body-ground contact) on the true state."""
        d, f = self.d, lambda x: np.asarray(np.asarray(x, np.float32), self._dtype)
        return self.unstable or bool(self._fell(f(d.qpos), f(d.geom_xpos), f(d.geom_xmat)))


def _wait_until(t: float) -> None:
    """Sleep until ~0.2 ms before `t` (perf_counter), then spin: sleep alone overshoots by ~0.1 ms."""
    while True:
        left = t - time.perf_counter()
        if left <= 0:
            return
        if left > 3e-4:
            time.sleep(left - 2e-4)


def run(ctrl: DeployController, plant: NativeRobot, ticks: int, realtime: bool = True, base_pos=None,
        log=None) -> dict:
    """Step `plant` with `ctrl` for `ticks` ticks, paced at wall-clock 1/dt when `realtime`. Returns the report:
    per-tick compute latency of ctrl.step (p50/p99/max ms wall; cpu_*: the process's CPU time, all its threads),
    deadline misses (ticks whose compute took more than 2 ms), late ticks (started more than one period after they
    were due), compiles during ticks, falls, and per
    jump its task, the landing error (m from the target at the next cycle's start, as the env scores it, on the
    plant's true state) and whether it completed (no fall before)."""
    dt = ctrl.dt
    ctrl.reset(plant.read(), base_pos)
    n_cycle = ctrl.fn.n_cycle
    f32 = lambda x: np.asarray(x, np.float32)
    # The env's jump target from the plant's true pose (compiled before the loop, like everything it calls).
    aim = jax.jit(lambda qpos, task: jump_target(qpos[0:3], rot_to_rpy(quat_to_rot(qpos[3:7]))[2], task)).lower(
        jax.ShapeDtypeStruct((plant.m.nq,), jnp.float32), jax.ShapeDtypeStruct((3,), jnp.float32)).compile()
    target = np.asarray(aim(f32(plant.d.qpos), ctrl.task)[1])
    jumps, lat, cpu = [], np.zeros(ticks), np.zeros(ticks)
    late, fell_at = 0, None
    counter = compile_counter()
    counter.count, counter.active = 0, True
    t0 = time.perf_counter()
    try:
        with no_gc_pauses():
            for k in range(ticks):
                due = t0 + k * dt
                if realtime:
                    _wait_until(due)
                if time.perf_counter() - due > dt:
                    late += 1
                s = plant.read()
                new_cycle = k > 0 and k % n_cycle == 0
                if new_cycle:  # score the jump that just landed (the env's JumpEnv._new_cycle, on the true state)
                    jumps.append({"task": [float(v) for v in ctrl.task], "completed": fell_at is None,
                                  "landing_error_m": float(np.linalg.norm(plant.d.qpos[0:2] - target[:2]))})
                ta, ca = time.perf_counter(), time.process_time()
                cmd = ctrl.step(s)
                lat[k], cpu[k] = time.perf_counter() - ta, time.process_time() - ca
                if new_cycle:
                    target = np.asarray(aim(f32(plant.d.qpos), ctrl.task)[1])
                plant.write(cmd)
                if fell_at is None and plant.fell():
                    fell_at = k
                    if log:
                        log(f"[deploy] fell at tick {k} (t = {plant.time:.3f} s)")
                if log and (k + 1) % 1000 == 0:
                    log(f"[deploy] tick {k + 1}/{ticks}: p50 {1e3 * np.median(lat[:k + 1]):.3f} ms, "
                        f"p99 {1e3 * np.percentile(lat[:k + 1], 99):.3f} ms so far")
    except BaseException:
        # Ctrl-C, SIGTERM or an error out of the loop: the robot is not left on its last command
        plant.write(safe_command(ctrl.fn.cfg.stack.motor))
        raise
    finally:
        counter.active = False
    return {"ticks": ticks, **percentiles_ms(lat), "deadline_misses": int(np.sum(lat > 2e-3)), "late_ticks": late,
            "compiles_during_ticks": counter.count, "falls": int(fell_at is not None), "fell_at_tick": fell_at,
            "fault": ctrl.fault, "used_prep": ctrl.used_prep, "jumps": jumps,
            "landing_error_m": [j["landing_error_m"] for j in jumps], "wall_s": time.perf_counter() - t0,
            **{f"cpu_{k}": v for k, v in percentiles_ms(cpu).items()}, "load_average": os.getloadavg()}
