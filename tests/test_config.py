"""Configuration validation: bad fields fail with their name, value and allowed range, before compiling."""
import pytest

from mjx_jump.config import ConfigError, SimConfig, StackConfig, WBCConfig, replace, stack_preset
from mjx_jump.stack import Stack


@pytest.mark.parametrize("overrides, message", [
    ({"sim.timestep": 0.5}, r"SimConfig.timestep = 0.5: allowed range is \[0.0001, 0.01\]"),
    ({"sim.solver_iterations": 0}, r"SimConfig.solver_iterations = 0"),
    ({"sim.solver_iterations": 2.5}, r"must be an integer"),
    ({"sim.cone": "round"}, r"SimConfig.cone = 'round'"),
    ({"sim.scene": "/nonexistent.xml"}, r"SimConfig.scene .* does not exist"),
    ({"motor.kp": (1.0, 2.0)}, r"MotorConfig.kp .* tuple of 3"),
    ({"motor.kd": (1.0, -2.0, 1.0)}, r"MotorConfig.kd"),
    ({"wbc.friction_coef": 0.0}, r"WBCConfig.friction_coef = 0.0"),
    ({"wbc.f_min": 300.0}, r"WBCConfig.f_min"),
    ({"wbc.qp_iterations": 1000}, r"WBCConfig.qp_iterations = 1000: allowed range is \[1, 200\]"),
    ({"estimator.accel_noise": float("nan")}, r"EstimatorConfig.accel_noise = nan"),
])
def test_bad_fields_are_named(overrides, message):
    with pytest.raises(ConfigError, match=message):
        stack_preset("default", **overrides)


def test_unknown_names():
    with pytest.raises(ConfigError, match="unknown"):
        stack_preset("nope")
    with pytest.raises(ConfigError, match="has no field 'wbcc'"):
        replace(StackConfig(), **{"wbcc.f_min": 1.0})


def test_stack_validates_before_building():
    with pytest.raises(ConfigError, match="WBCConfig.f_max"):
        Stack(StackConfig(wbc=WBCConfig(f_max=-1.0)))
    assert stack_preset("accurate_physics").sim == SimConfig(solver_iterations=4, ls_iterations=8)
