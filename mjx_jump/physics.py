"""One MJX physics step split in two: `sense` (positions, velocities, sensors) and `advance` (forces, integration).

`mjx.step` runs the whole forward pass and then integrates. A controller needs the mass matrix, bias forces and
kinematics of the *current* state before it can choose the torques, and calling `mjx.forward` for that and then
`mjx.step` would run the position/velocity stages twice. Here the controller reads `sense(m, d)`, and
`advance(m, d, ctrl)` runs only the stages that depend on the controls (actuation, acceleration, constraint
solve, acceleration sensors) and the integrator, so one 500 Hz step costs one forward pass.
`advance(m, sense(m, d), d.ctrl)` equals `mjx.step(m, d)` (tested).
"""
from __future__ import annotations

from mujoco import mjx
from mujoco.mjx._src import forward as _fwd
from mujoco.mjx._src import sensor as _sensor
from mujoco.mjx._src import solver as _solver
from mujoco.mjx._src.types import IntegratorType


def sense(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """Position and velocity stages of the forward pass: kinematics, mass matrix, contacts, bias, sensors."""
    d = _fwd.fwd_position(m, d)
    d = _sensor.sensor_pos(m, d)
    d = _fwd.fwd_velocity(m, d)
    d = _sensor.sensor_vel(m, d)
    return d


def advance(m: mjx.Model, d: mjx.Data, ctrl) -> mjx.Data:
    """Apply `ctrl` to a sensed state, solve the contact dynamics and integrate one timestep."""
    d = d.replace(ctrl=ctrl)
    d = _fwd.fwd_actuation(m, d)
    d = _fwd.fwd_acceleration(m, d)
    if d._impl.efc_J.size == 0:
        d = d.replace(qacc=d.qacc_smooth)
    else:
        d = _solver.solve(m, d)
        d = _sensor.sensor_acc(m, d)
    if m.opt.integrator == IntegratorType.EULER:
        return _fwd.euler(m, d)
    if m.opt.integrator == IntegratorType.RK4:
        return _fwd.rungekutta4(m, d)
    if m.opt.integrator == IntegratorType.IMPLICITFAST:
        return _fwd.implicit(m, d)
    raise NotImplementedError(f"integrator {m.opt.integrator} not supported")


def step(m: mjx.Model, d: mjx.Data, ctrl) -> mjx.Data:
    """sense + advance: one physics step with controls that do not depend on the sensed state."""
    return advance(m, sense(m, d), ctrl)
