"""mjx_jump: continuous versatile Go1 jumping as a pure-JAX stack vmapped over MuJoCo MJX instances."""
import contextlib as _contextlib
import importlib.util as _importlib_util
import io as _io
import sys as _sys


def _is_missing_warp_notice(line: str) -> bool:
    """MJX's optional Warp backend prints these two lines (with print, not logging) on import when the `warp`
    package is absent; we use MJX's JAX backend, so that is the expected state, not an error."""
    return (line.startswith(("Failed to import warp:", "Failed to import mujoco_warp:"))
            and "No module named 'warp'" in line)


def _import_mjx_quietly() -> None:
    """Import mujoco.mjx with its missing-Warp notice dropped; any other output of the import is passed on, and
    nothing is dropped where Warp is installed (an import error then is a real one)."""
    if "mujoco.mjx" in _sys.modules or _importlib_util.find_spec("warp") is not None:
        return
    buf = _io.StringIO()
    try:
        with _contextlib.redirect_stdout(buf):
            import mujoco.mjx  # noqa: F401
    finally:
        _sys.stdout.write("".join(ln for ln in buf.getvalue().splitlines(keepends=True)
                                  if not _is_missing_warp_notice(ln)))


_import_mjx_quietly()

from mjx_jump import config, estimator, kinematics, physics, qp, robot, wbc  # noqa: E402, F401
from mjx_jump.rollout import SineCommand, make_rollout, rollout  # noqa: E402, F401
from mjx_jump.stack import Stack, StackState, StepInfo  # noqa: E402, F401
from mjx_jump.wbc import BodyCommand  # noqa: E402, F401
from mjx_jump.env import JumpEnv, make_env  # noqa: E402, F401

__version__ = "0.1.0"
