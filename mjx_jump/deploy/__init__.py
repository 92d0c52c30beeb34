"""Deploying the controller (+ policy) on one robot at 500 Hz: the single-robot step, the Robot interface and its
native-MuJoCo stand-in, the real-time loop and the latency benchmark (`python -m mjx_jump.deploy`)."""
from mjx_jump.deploy.step import (QUAT_TOL, CompileCounter, DeployController, DeployState, Fault, JumpQueue,
                                  MotorCommand, Sensors, StepFn, compile_counter, safe_command)

__all__ = ["QUAT_TOL", "CompileCounter", "DeployController", "DeployState", "Fault", "JumpQueue", "MotorCommand",
           "Sensors", "StepFn", "compile_counter", "safe_command"]
