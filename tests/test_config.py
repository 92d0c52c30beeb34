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


def _bounded_fields():
    import dataclasses

    from mjx_jump import ars, config
    classes = (config.SimConfig, config.MotorConfig, config.EstimatorConfig, config.WBCConfig,
               config.RandomizationConfig, config.GaitConfig, config.AccelConfig, config.SwingConfig,
               config.EnvConfig, ars.ARSConfig)
    return [(c, f) for c in classes for f in dataclasses.fields(c) if "range" in f.metadata or "choices" in
            f.metadata or f.metadata.get("flag")]


@pytest.mark.parametrize("cls, field", _bounded_fields(), ids=lambda x: getattr(x, "__name__", getattr(x, "name", "")))
def test_every_declared_field_is_validated(cls, field):
    """The range beside each field is what validate() enforces: a value past it fails, naming class and field."""
    m = field.metadata
    if "choices" in m:
        bad = "not-" + str(m["choices"][0])
    elif m.get("flag"):
        bad = 1
    else:
        hi = m["range"][1]
        over = hi + 1.0 if hi < 1e6 else hi * 2.0
        bad = (over, over) if m.get("interval") else over if m.get("length") is None else (over,) * m["length"]
        if m.get("integer") and not m.get("interval"):
            bad = int(over)
    with pytest.raises(ConfigError, match=rf"{cls.__name__}\.{field.name} = "):
        dataclasses_replace(cls(), **{field.name: bad}).validate()


def dataclasses_replace(obj, **kw):
    import dataclasses
    return dataclasses.replace(obj, **kw)


def test_parse_overrides_coerces_and_names_the_item():
    from mjx_jump.config import EnvConfig, parse_overrides
    ov = parse_overrides(["env.gait.swing=1", "env.action_scale=[1, 2, 3, 4, 5, 6]", "env.use_controller=false"],
                         {"env": EnvConfig()})["env"]
    assert ov == {"gait.swing": 1.0, "action_scale": (1.0, 2.0, 3.0, 4.0, 5.0, 6.0), "use_controller": False}
    assert parse_overrides(["gait.swing=0.4"], {"env": EnvConfig()}, bare="env")["env"] == {"gait.swing": 0.4}
    with pytest.raises(ConfigError, match=r"--set 'ars.seed=1': expected env.FIELD=VALUE"):
        parse_overrides(["ars.seed=1"], {"env": EnvConfig()})
    with pytest.raises(ConfigError, match=r"--set env.gait.swung: unknown field 'swung' of GaitConfig"):
        parse_overrides(["env.gait.swung=1"], {"env": EnvConfig()})
    with pytest.raises(ConfigError, match="set elsewhere"):
        parse_overrides(["env.tasks=()"], {"env": EnvConfig()}, refuse={("env", "tasks"): "set elsewhere"})


def test_to_json_from_json_round_trip_and_stored_defaults():
    import json

    from mjx_jump.config import EnvConfig, env_preset, from_json, to_json
    cfg = env_preset("residual_plus", **{"stack.randomization.friction": (0.4, 1.0), "stack.wbc.qp_iterations": 7})
    data = json.loads(json.dumps(to_json(cfg)))
    assert data["stack"]["sim"]["scene"] == "assets/go1/scene.xml"  # repo-relative
    assert from_json(data) == cfg
    old = from_json({k: v for k, v in data.items() if k != "stack"} | {"stack": {"wbc": {}}})
    assert (old.stack.wbc.qp_impl, old.stack.wbc.qp_warm_start, old.stack.wbc.qp_rho_carry) == ("auto", False, False)
    assert from_json({}, EnvConfig().gait) == EnvConfig().gait  # another dataclass: no stored defaults
