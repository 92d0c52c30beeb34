"""mjx_jump: continuous versatile Go1 jumping as a pure-JAX stack vmapped over MuJoCo MJX instances."""
from mjx_jump import config, estimator, kinematics, physics, qp, robot, wbc  # noqa: F401
from mjx_jump.rollout import SineCommand, make_rollout, rollout  # noqa: F401
from mjx_jump.stack import Stack, StackState, StepInfo  # noqa: F401
from mjx_jump.wbc import BodyCommand  # noqa: F401
from mjx_jump.env import JumpEnv, make_env  # noqa: F401

__version__ = "0.1.0"
