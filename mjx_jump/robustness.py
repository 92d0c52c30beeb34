"""Robustness sweeps: domain-randomisation conditions (specs, presets, labels), one success table per condition,
and the acceptance criterion (>= 90 % success under the paper's ranges)."""
from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

from mjx_jump.config import ConfigError, EnvConfig, RandomizationConfig, to_json
from mjx_jump.env import JumpEnv
from mjx_jump.protocol import DEFAULT_BATCH, DEFAULT_TASKS, DEFAULT_TRIALS, resolve_tasks, success_table

# Factors of RandomizationConfig: (low, high) ranges (default None = off) and single numbers (default 0 = off).
RANGE_FACTORS = tuple(f.name for f in dataclasses.fields(RandomizationConfig) if f.default is None)
SCALAR_FACTORS = tuple(f.name for f in dataclasses.fields(RandomizationConfig) if f.default is not None)
FACTOR_UNITS = {"friction": "sliding friction coefficient", "mass_scale": "factor on each link's mass and inertia",
                "com_shift": "m, trunk CoM shift per axis", "motor_strength": "factor on each motor's torque",
                "kp_scale": "factor on kp", "kd_scale": "factor on kd",
                "latency": "s, command delay, rounded to 2 ms steps", "gyro_noise": "rad/s std",
                "accel_noise": "m/s^2 std", "orientation_noise": "rad std", "joint_pos_noise": "rad std",
                "joint_vel_noise": "rad/s std", "push_velocity": "m/s, largest push", "push_interval": "s between pushes"}
NOMINAL = "nominal"
# The robustness acceptance set: the trained residual policy keeps >= 90 % success under each factor alone and all together.
ACCEPTANCE_FACTORS = {"friction": (0.4, 1.0), "mass_scale": (0.9, 1.1), "motor_strength": (0.9, 1.1),
                      "latency": (0.0, 0.01)}
ACCEPTANCE_SUCCESS = 0.9
ACCEPTANCE_TEXT = ("robustness acceptance: the trained residual policy keeps >= 90 % success under friction 0.4-1.0, mass +-10 %, "
                   "motor strength +-10 % and 0-10 ms latency (each alone and all together)")


def _num(v: float) -> str:
    return f"{v:g}"


def condition_label(rc: RandomizationConfig) -> str:
    """Canonical spec of a condition: 'nominal' or 'factor=low:high,...' in field order (a fixed range x:x as 'x');
    parse_condition(condition_label(rc)) == rc."""
    parts = []
    default = RandomizationConfig()
    for f in dataclasses.fields(RandomizationConfig):
        v = getattr(rc, f.name)
        if v == getattr(default, f.name):
            continue
        if f.name in RANGE_FACTORS:
            parts.append(f"{f.name}={_num(v[0])}" if v[0] == v[1] else f"{f.name}={_num(v[0])}:{_num(v[1])}")
        else:
            parts.append(f"{f.name}={_num(v)}")
    return ",".join(parts) or NOMINAL


def _range(lo: float, hi: float | None = None) -> tuple[float, float]:
    return (lo, lo if hi is None else hi)


def _preset_paper() -> list[RandomizationConfig]:
    alone = [RandomizationConfig(**{k: v}) for k, v in ACCEPTANCE_FACTORS.items()]
    return alone + [RandomizationConfig(**ACCEPTANCE_FACTORS)]


def _preset_sweep() -> list[RandomizationConfig]:
    R = RandomizationConfig
    out = [R(friction=r) for r in ((0.2, 0.4), (0.4, 0.4), (0.4, 1.0), (1.0, 1.5))]
    out += [R(mass_scale=_range(v)) for v in (0.8, 0.9, 1.1, 1.2)]
    out += [R(com_shift=v) for v in (0.01, 0.02)]
    out += [R(motor_strength=_range(v)) for v in (0.7, 0.8, 0.9, 1.1)]
    out += [R(kp_scale=_range(v)) for v in (0.8, 1.2)] + [R(kd_scale=_range(v)) for v in (0.8, 1.2)]
    out += [R(latency=_range(v)) for v in (0.0, 0.005, 0.01, 0.015, 0.02)]
    for f, levels in (("gyro_noise", (0.05, 0.2)), ("accel_noise", (0.2, 1.0)), ("orientation_noise", (0.01, 0.05)),
                      ("joint_pos_noise", (0.005, 0.02)), ("joint_vel_noise", (0.1, 0.5))):
        out += [R(**{f: v}) for v in levels]
    out += [R(push_velocity=v) for v in (0.25, 0.5, 1.0)]
    return out


RANDOMIZE_PRESETS: dict[str, Callable[[], list[RandomizationConfig]]] = {
    "paper": _preset_paper,  # the acceptance set: each factor alone, then all together
    "sweep": _preset_sweep,  # each factor alone at a few levels
}
RANDOMIZE_SPEC_HELP = (
    "SPEC: 'nominal', a preset (" + ", ".join(RANDOMIZE_PRESETS) + ") or FACTOR=VALUE[,FACTOR=VALUE...]; a range "
    "factor (" + ", ".join(RANGE_FACTORS) + ") takes LOW:HIGH (uniform per episode; per link for mass_scale, per "
    "motor for motor_strength) or one number (fixed); the others (" + ", ".join(SCALAR_FACTORS) + ") one number")


def parse_condition(spec: str, flag: str = "--randomize") -> RandomizationConfig:
    """'friction=0.4:1.0,latency=0:0.01' -> RandomizationConfig(friction=(0.4, 1.0), latency=(0.0, 0.01)).

    'nominal' -> RandomizationConfig() (off). Raises ConfigError naming the flag, the spec, the factor, the value and
    the allowed values or range (RandomizationConfig.validate)."""
    text = str(spec).strip()
    if text == NOMINAL:
        return RandomizationConfig()
    if not text:
        raise ConfigError(f"{flag} {spec!r}: empty; {RANDOMIZE_SPEC_HELP}")
    kw: dict = {}
    for item in text.split(","):
        name, eq, value = (x.strip() for x in item.partition("="))
        if not eq:
            raise ConfigError(f"{flag} {spec!r}: {item.strip()!r} is not FACTOR=VALUE; {RANDOMIZE_SPEC_HELP}")
        if name not in RANGE_FACTORS + SCALAR_FACTORS:
            raise ConfigError(f"{flag} {spec!r}: unknown factor {name!r}; factors are "
                              f"{', '.join(RANGE_FACTORS + SCALAR_FACTORS)} (presets: {', '.join(RANDOMIZE_PRESETS)})")
        if name in kw:
            raise ConfigError(f"{flag} {spec!r}: factor {name!r} given twice")
        parts = value.split(":")
        if len(parts) > (2 if name in RANGE_FACTORS else 1):
            want = "LOW:HIGH or one number" if name in RANGE_FACTORS else "one number (not a range)"
            raise ConfigError(f"{flag} {spec!r}: {name}={value!r}: takes {want} ({FACTOR_UNITS.get(name, '')})")
        try:
            nums = [float(p) for p in parts]
        except ValueError:
            raise ConfigError(f"{flag} {spec!r}: {name}={value!r}: malformed number "
                              f"({'LOW:HIGH or one number' if name in RANGE_FACTORS else 'one number'}, "
                              f"{FACTOR_UNITS.get(name, '')})") from None
        kw[name] = _range(*nums) if name in RANGE_FACTORS else nums[0]
    try:
        return RandomizationConfig(**kw).validate()
    except ConfigError as e:
        name = str(e).partition(".")[2].partition(" ")[0]
        raise ConfigError(f"{flag} {spec!r}: {e} ({name}: {FACTOR_UNITS.get(name, '')})") from None


def expand_conditions(specs: Sequence[str] | str, flag: str = "--randomize") -> dict[str, RandomizationConfig]:
    """Specs and presets -> {canonical label: RandomizationConfig}, nominal first, duplicates dropped."""
    if isinstance(specs, str):
        specs = [specs]
    out = {NOMINAL: RandomizationConfig()}
    for spec in specs:
        text = str(spec).strip()
        conds = RANDOMIZE_PRESETS[text]() if text in RANDOMIZE_PRESETS else [parse_condition(text, flag)]
        for rc in conds:
            out.setdefault(condition_label(rc), rc.validate())
    return out


def with_randomization(cfg: EnvConfig, rc: RandomizationConfig) -> EnvConfig:
    """`cfg` with its domain randomisation replaced by `rc`."""
    return dataclasses.replace(cfg, stack=dataclasses.replace(cfg.stack, randomization=rc)).validate()


def overall_stats(per_task: Mapping[str, dict]) -> dict:
    """Pooled over the tasks of one condition and column: trial and jump success, worst task, landing error."""
    rs = list(per_task.values())
    trials = sum(r["trials"] for r in rs)
    ok = sum(r["trial_success_rate"] * r["trials"] for r in rs)
    att, succ = sum(r["jumps_attempted"] for r in rs), sum(r["jumps_succeeded"] for r in rs)
    worst = min(per_task, key=lambda k: per_task[k]["trial_success_rate"])
    errs = [(r["landing_error_m"]["mean"], r["jumps_succeeded"]) for r in rs if r["landing_error_m"]["mean"] is not None]
    terms: dict[str, int] = {}
    for r in rs:
        for k, v in r["terminations"].items():
            terms[k] = terms.get(k, 0) + v
    return {"trials": trials, "trial_success_rate": ok / trials, "jump_success_rate": succ / att if att else 0.0,
            "worst_task": worst, "worst_task_success_rate": per_task[worst]["trial_success_rate"],
            "landing_error_m": sum(e * n for e, n in errs) / sum(n for _, n in errs) if errs else None,
            "terminations": terms}


def acceptance(conditions: Mapping[str, dict], columns: Sequence[str]) -> dict:
    """Issue 7's criterion per column: pooled trial success >= 90 % in each condition of the acceptance set (and
    whether every task does); how far the worst condition is."""
    need = [condition_label(rc) for rc in _preset_paper()]
    missing = [c for c in need if c not in conditions]
    out = {"criterion": ACCEPTANCE_TEXT, "threshold": ACCEPTANCE_SUCCESS, "conditions": need, "missing": missing,
           "columns": {}}
    if missing:
        return out
    for col in columns:
        ov = {c: conditions[c]["overall"][col] for c in need}
        worst = min(need, key=lambda c: ov[c]["trial_success_rate"])
        worst_task = min(need, key=lambda c: ov[c]["worst_task_success_rate"])
        out["columns"][col] = {
            "pooled_ok": all(o["trial_success_rate"] >= ACCEPTANCE_SUCCESS for o in ov.values()),
            "every_task_ok": all(o["worst_task_success_rate"] >= ACCEPTANCE_SUCCESS for o in ov.values()),
            "worst_condition": worst, "worst_condition_success_rate": ov[worst]["trial_success_rate"],
            "worst_task_condition": worst_task, "worst_task": ov[worst_task]["worst_task"],
            "worst_task_success_rate": ov[worst_task]["worst_task_success_rate"],
        }
    return out


def robustness_table(columns: Sequence[tuple], conditions: Mapping[str, RandomizationConfig], tasks=DEFAULT_TASKS,
                     trials: int = DEFAULT_TRIALS, seed: int = 0, batch: int = DEFAULT_BATCH,
                     log: Callable[[str], None] | None = None) -> dict[str, dict]:
    """{condition label: {"randomization", "results": {column: {task: stats}}, "overall": {column: pooled}}}.

    columns: (name, env, params, normalizer, hidden) as in the CLI plan; each condition replaces the env's
    randomisation (one compiled function per condition and distinct env config). Trial i starts from the same
    initial state in every condition and column (its domain draw comes from the same key, so it differs only by
    the condition's ranges)."""
    out = {}
    for label, rc in conditions.items():
        envs: dict = {}
        res = {}
        for name, env, params, norm, hidden in columns:
            cfg = with_randomization(env.cfg, rc)
            env_c = envs.setdefault(cfg, env if cfg == env.cfg else JumpEnv(cfg))
            if log:
                log(f"[evaluate] {label} / {name}: {len(resolve_tasks(tasks))} tasks x {trials} trials x "
                    f"{env_c.n_jumps} jumps")
            res[name] = success_table(env_c, params, norm, tasks, trials, seed, batch, hidden, log)
        out[label] = {"randomization": to_json(rc), "results": res,
                      "overall": {c: overall_stats(r) for c, r in res.items()}}
    return out
