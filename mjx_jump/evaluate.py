"""Evaluation: batched episode rollouts of a JumpEnv, per-jump statistics and success-rate tables.

Library:
  * `make_episode_fn(env, action_fn)` / `summarize(env, out)`: one jitted, vmapped episode per seed with the env's
    configured task sequence (used by experiments/controller_only.py).
  * `success_table(env, params, normalizer, tasks, trials, seed, batch)`: the paper's Table 1 protocol for one
    policy (or the controller alone, params=None): every (task, trial) pair is one episode of `env.n_jumps`
    consecutive identical jumps; tasks are data (passed to env.reset), so all tasks and trials share one compiled
    function. `run_trials` gives the raw per-trial arrays.

  * `parse_condition` / `expand_conditions` / `robustness_table`: robustness sweeps over domain-randomisation
    conditions (issue 7): one success table per condition (RandomizationConfig), nominal first.

CLI (`python -m mjx_jump.evaluate --help`): success-rate tables (success.json, success.md) for a training run's
checkpoint, next to the controller alone, like the paper's Table 1; with `--randomize SPEC ...` the same per
domain-randomisation condition (robustness.json, robustness.md).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjx_jump import policy
from mjx_jump.config import ENV_PRESETS, ConfigError, EnvConfig, RandomizationConfig, replace
from mjx_jump.env import TERM_REASONS, JumpEnv, State


def make_episode_fn(env: JumpEnv, action_fn: Callable[[State], jax.Array] | None = None):
    """Jitted `run(keys) -> summary` over a batch of seeds: one full episode per key, under one jit.

    action_fn(state) gives the action (default: zeros, the controller alone). The summary holds per-env,
    per-jump arrays (apex, flight_time, landing_error, yaw_change, jump_completed), the return, and the
    termination reason/step; no per-step trajectories are kept (cheap at thousands of envs).
    """
    action_fn = action_fn or (lambda s: jnp.zeros(env.action_size))

    def one(key):
        s0 = env.reset(key)

        def body(s, _):
            s = env.step(s, action_fn(s))
            return s, s.reward

        s, rewards = jax.lax.scan(body, s0, None, length=env.episode_steps)
        keys = ("apex", "flight_time", "landing_error", "yaw_change", "jump_completed", "used_prep",
                "term_reason", "term_step", "tasks")
        out = {k: getattr(s.info, k) for k in keys}
        out["return"] = jnp.sum(rewards)
        out["done"] = s.done
        return out

    return jax.jit(jax.vmap(one))


def summarize(env: JumpEnv, out: dict) -> dict:
    """Success rates and per-jump statistics (mean/std over envs) as plain Python for JSON."""
    out = jax.tree.map(np.asarray, out)
    n = out["return"].shape[0]
    completed = out["jump_completed"] > 0.5  # (N, J): the jump finished without termination
    jumps = []
    for j in range(env.n_jumps):
        ok = completed[:, j]
        def stat(x, ok=ok, j=j):
            return {"mean": float(np.nanmean(x[ok, j])) if ok.any() else None,
                    "std": float(np.nanstd(x[ok, j])) if ok.any() else None}
        jumps.append({
            "task": [float(v) for v in out["tasks"][0, j]],
            "success_rate": float(ok.mean()),
            "flight_time_s": stat(out["flight_time"]), "apex_height_m": stat(out["apex"]),
            "landing_error_m": stat(out["landing_error"]), "yaw_change_rad": stat(out["yaw_change"]),
            "real_flight_rate": float(np.mean(out["flight_time"][ok, j] >= 0.3)) if ok.any() else 0.0,
        })
    reasons = {r: int(np.sum(out["term_reason"] == i)) for i, r in enumerate(TERM_REASONS) if i > 0}
    return {
        "episodes": n,
        "episode_success_rate": float(np.mean(out["done"] == 0)),
        "return_mean": float(out["return"].mean()), "return_std": float(out["return"].std()),
        "terminations": reasons,
        "jumps": jumps,
    }


# ===============================================================================================================
# Success-rate protocol (paper, Table 1).

# Jump-turn: an in-place jump that turns by pi/4 (45 deg) per jump, half the paper's real-robot maximum of 90 deg
# per jump (Sec. Real-World Deployment); its simulated jump-turn averages ~3.5 rad/s in the air (Fig. 5, right).
JUMP_TURN_YAW = math.pi / 4
# Named tasks: (dx forward [m], dy left [m], dyaw [rad]) per jump, in the trunk's heading frame at the start of each
# jump (env semantics: every jump is relative to the pose it starts from). forward/backward/left/right are the
# directions and distances of the paper's training episode (1 m, 0.5 m, 0.2 m, 0.2 m).
TASKS: dict[str, tuple[float, float, float]] = {
    "in_place": (0.0, 0.0, 0.0),
    "forward": (1.0, 0.0, 0.0),
    "backward": (-0.5, 0.0, 0.0),
    "left": (0.0, 0.2, 0.0),
    "right": (0.0, -0.2, 0.0),
    "jump_turn": (0.0, 0.0, JUMP_TURN_YAW),
}
DEFAULT_TASKS = ("forward", "backward", "left", "right", "jump_turn")  # the rows of the paper's Table 1
DEFAULT_TRIALS = 100
DEFAULT_JUMPS = 5  # consecutive jumps per trial: as many as the paper's training episode
DEFAULT_BATCH = 1024
MAX_JUMPS = 50
REAL_FLIGHT_S = 0.3  # a "real" flight: all four feet off the ground for at least this long
SUCCESS_DEFINITION = (
    "A trial is one episode from a randomised initial state (env.reset: joint noise, heading) with J consecutive "
    "identical jumps of the task, then one stance period; it succeeds if it triggers no early termination (base "
    "below min_height, trunk tilted past min_upright, a non-foot body touching the ground, or non-finite state). "
    "Jump j succeeds if the robot has not terminated by its touch-down (the start of cycle j+1; the last jump also "
    "needs the final stance); jump success rate = successful jumps / attempted jumps (jumps after a termination "
    "are not attempted). Statistics (landing error, apex, flight time, yaw change) are over successful jumps. "
    "Trial i of every task and column starts from the same initial state (common random numbers).")
# Accurate landing: a stricter reading than "did not fall" (a policy that stands in place succeeds by the definition
# above). A successful jump is accurate if its landing error (m) <= ABS + REL * commanded distance and its yaw error
# |yaw change - commanded yaw| (rad) <= ABS + REL * |commanded yaw|; an accurate trial succeeds with every jump accurate.
ACCURACY_ABS, ACCURACY_REL = 0.10, 0.25
ACCURACY_DEFINITION = (
    f"Accurate jump: a successful jump that lands within {ACCURACY_ABS:g} m + {ACCURACY_REL:.0%} of the commanded "
    f"distance of its target and turns within {ACCURACY_ABS:g} rad + {ACCURACY_REL:.0%} of the commanded yaw; an "
    "accurate trial is a successful trial whose jumps are all accurate.")


def accurate_jumps(landing_error: np.ndarray, yaw_change: np.ndarray, task: Sequence[float]):
    """(position, yaw) boolean masks, same shape as the inputs, of jumps within ACCURACY_DEFINITION's position and
    yaw tolerances (NaN never is); a jump is accurate where both hold."""
    dist, dyaw = float(np.hypot(task[0], task[1])), float(task[2])
    with np.errstate(invalid="ignore"):
        pos = landing_error <= ACCURACY_ABS + ACCURACY_REL * dist
        yaw = np.abs(yaw_change - dyaw) <= ACCURACY_ABS + ACCURACY_REL * abs(dyaw)
    return pos, yaw


def parse_task(text: str, flag: str = "--tasks") -> tuple[str, tuple[float, float, float]]:
    """'forward' -> ('forward', (1, 0, 0)); '0.3,0,0.5' -> ('0.3,0,0.5', (0.3, 0, 0.5)). Raises ConfigError."""
    text = str(text).strip()
    if text[:1] + text[-1:] in ("()", "[]"):
        text = text[1:-1].strip()
    if text in TASKS:
        return text, TASKS[text]
    parts = text.split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(parts) != 3 or len(vals) != 3:
        raise ConfigError(f"{flag} {text!r}: unknown task; allowed: {', '.join(TASKS)} or a custom 'dx,dy,dyaw' "
                          f"(metres forward, metres left, radians, per jump, e.g. '0.3,0,0.5')")
    if not all(math.isfinite(v) for v in vals) or max(abs(vals[0]), abs(vals[1])) > 2.0 or abs(vals[2]) > 3.2:
        raise ConfigError(f"{flag} {text!r}: allowed range is dx, dy in [-2, 2] m and dyaw in [-3.2, 3.2] rad")
    return text, vals


def resolve_tasks(tasks) -> dict[str, tuple[float, float, float]]:
    """Names, 'dx,dy,dyaw' strings, (dx, dy, dyaw) triples or a {name: triple} mapping -> {name: triple}."""
    if isinstance(tasks, Mapping):
        return {str(k): parse_task(",".join(str(float(x)) for x in v))[1] for k, v in tasks.items()}
    if isinstance(tasks, str):
        tasks = [tasks]
    out = {}
    for t in tasks:
        name, vals = parse_task(t if isinstance(t, str) else ",".join(str(float(x)) for x in t))
        out[name] = vals
    if not out:
        raise ConfigError("--tasks: at least one task is needed")
    return out


def trial_env_config(cfg: EnvConfig, jumps_per_trial: int) -> EnvConfig:
    """`cfg` with `jumps_per_trial` jumps per episode (placeholder tasks: the real ones are passed to reset)."""
    if isinstance(jumps_per_trial, bool) or not isinstance(jumps_per_trial, int) or not 1 <= jumps_per_trial <= MAX_JUMPS:
        raise ConfigError(f"--jumps-per-trial {jumps_per_trial!r}: allowed range is [1, {MAX_JUMPS}]")
    return dataclasses.replace(cfg, tasks=((0.0, 0.0, 0.0),) * jumps_per_trial).validate()


_RUNNERS: dict = {}


def _runner(env: JumpEnv, hidden: int):
    """Jitted `run(keys (B, 2), tasks (B, J, 3), flat params, normalizer) -> per-row arrays`, cached by
    (EnvConfig, hidden) so every evaluation of an equal config reuses the compiled function."""
    cache_key = (env.cfg, hidden)
    if cache_key in _RUNNERS:
        return _RUNNERS[cache_key]

    def one(key, tasks, flat, norm):
        s0 = env.reset(key, tasks)

        def body(s, _):
            s = env.step(s, policy.apply(flat, norm, s.obs, hidden))
            return s, s.reward

        s, rewards = jax.lax.scan(body, s0, None, length=env.episode_steps)
        out = {k: getattr(s.info, k) for k in ("apex", "flight_time", "landing_error", "yaw_change", "jump_completed",
                                      "term_reason", "term_step")}
        out["return"] = jnp.sum(rewards)
        out["done"] = s.done
        return out

    fn = jax.jit(jax.vmap(one, in_axes=(0, 0, None, None)))
    _RUNNERS[cache_key] = fn
    return fn


def trial_keys(seed: int, trials: int) -> jax.Array:
    """Key of trial i = fold_in(PRNGKey(seed), i): independent of the batch size and of the task."""
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(trials, dtype=jnp.uint32))


def _policy_or_zero(env: JumpEnv, params, normalizer, hidden: int):
    """Zero parameters stand for the controller alone: the MLP's output is exactly 0 (as a fresh policy's), so the
    controller column and the policy column share one compiled function."""
    if params is None:
        params = jnp.zeros(policy.param_count(env.observation_size, env.action_size, hidden), jnp.float32)
    params = jnp.asarray(params, jnp.float32)
    a = policy.act_size_of(params.shape[-1], env.observation_size, hidden)
    if a != env.action_size:
        raise ConfigError(f"policy has {a} outputs; the env ({env.cfg.control}, use_controller="
                          f"{env.cfg.use_controller}) takes {env.action_size} actions")
    return params, normalizer if normalizer is not None else policy.init_normalizer(env.observation_size)


def run_trials(env: JumpEnv, params, normalizer, tasks: np.ndarray, trials: int, seed: int = 0,
               batch: int = DEFAULT_BATCH, hidden: int = policy.HIDDEN, log: Callable[[str], None] | None = None
               ) -> dict[str, np.ndarray]:
    """Raw results of `trials` episodes per task: arrays with leading axes (T tasks, trials[, J jumps]).

    tasks: (T, 3) of (dx, dy, dyaw), each repeated for all `env.n_jumps` jumps of a trial. All T * trials episodes
    go through one compiled function in chunks of width W = min(batch, T * trials) envs (the last chunk padded with
    copies of its last row), so memory is bounded by `batch`.

    Reproducibility: a trial's result depends only on (env config, policy, seed, trial index, task) and the width
    W: it is bit-identical wherever the trial falls among the chunks and whatever else runs beside it. Different
    widths agree only to float rounding: XLA compiles differently-shaped batches into differently-rounded code
    (about 1 ulp per step), and the contact dynamics amplify that over thousands of steps (mm in landing error,
    up to ~0.02 rad in yaw); success outcomes differ only in marginal trials.
    """
    if trials < 1 or batch < 1:
        raise ConfigError(f"trials = {trials}, batch = {batch}: both must be >= 1")
    tasks = np.asarray(tasks, np.float32).reshape(-1, 3)
    n_tasks, n_jumps = tasks.shape[0], env.n_jumps
    flat, norm = _policy_or_zero(env, params, normalizer, hidden)
    fn = _runner(env, hidden)
    keys = np.asarray(trial_keys(seed, trials))
    rows_keys = np.tile(keys, (n_tasks, 1))  # task-major: row = task * trials + trial
    rows_tasks = np.repeat(np.repeat(tasks[:, None, :], n_jumps, axis=1), trials, axis=0)
    n = rows_keys.shape[0]
    chunk = min(batch, n)
    parts = []
    for start in range(0, n, chunk):
        idx = np.minimum(np.arange(start, start + chunk), n - 1)  # pad the last chunk with its last row
        t0 = time.perf_counter()
        out = jax.device_get(fn(jnp.asarray(rows_keys[idx]), jnp.asarray(rows_tasks[idx]), flat, norm))
        parts.append({k: v[: min(chunk, n - start)] for k, v in out.items()})
        if log:
            log(f"  episodes {start + len(parts[-1]['done'])}/{n} ({time.perf_counter() - t0:.1f} s)")
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return {k: v.reshape((n_tasks, trials) + v.shape[1:]) for k, v in out.items()}


def _stat(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    return {"mean": float(x.mean()), "std": float(x.std())} if x.size else {"mean": None, "std": None}


def task_stats(raw: dict[str, np.ndarray], task: Sequence[float]) -> dict:
    """Statistics of one task from `run_trials` arrays with leading axis (trials,); see SUCCESS_DEFINITION."""
    trial_ok = raw["done"] == 0  # (N,)
    jump_ok = raw["jump_completed"] > 0.5  # (N, J): alive at the touch-down of jump j
    jump_ok[:, -1] &= trial_ok  # the last jump's landing also needs the final stance
    jump_ok = np.cumprod(jump_ok, axis=1).astype(bool)
    n, n_jumps = jump_ok.shape
    attempted = np.concatenate([np.ones((n, 1), bool), jump_ok[:, :-1]], axis=1)
    ok = jump_ok
    pos_ok, yaw_ok = accurate_jumps(raw["landing_error"], raw["yaw_change"], task)
    accurate = ok & pos_ok & yaw_ok
    return {
        "task": [float(v) for v in task],
        "trials": int(n), "jumps_per_trial": int(n_jumps),
        "trial_success_rate": float(trial_ok.mean()),
        "jump_success_rate": float(ok.sum() / attempted.sum()),
        "jumps_attempted": int(attempted.sum()), "jumps_succeeded": int(ok.sum()),
        "landing_error_m": _stat(raw["landing_error"][ok]), "apex_height_m": _stat(raw["apex"][ok]),
        "flight_time_s": _stat(raw["flight_time"][ok]), "yaw_change_rad": _stat(raw["yaw_change"][ok]),
        "yaw_error_rad": _stat(np.abs(raw["yaw_change"][ok] - float(task[2]))),
        "accurate_jump_rate": float(accurate.sum() / attempted.sum()),
        "accurate_trial_rate": float(np.mean(trial_ok & accurate.all(axis=1))),
        "accurate_position_jump_rate": float((ok & pos_ok).sum() / attempted.sum()),
        "accurate_yaw_jump_rate": float((ok & yaw_ok).sum() / attempted.sum()),
        "real_flight_rate": float(np.mean(raw["flight_time"][ok] >= REAL_FLIGHT_S)) if ok.any() else None,
        "return": _stat(raw["return"]),
        "terminations": {r: int(np.sum(raw["term_reason"] == i)) for i, r in enumerate(TERM_REASONS) if i > 0},
        "per_trial": {"success": [bool(v) for v in trial_ok], "jumps_succeeded": [int(v) for v in ok.sum(1)],
                      "term_reason": [TERM_REASONS[int(v)] for v in raw["term_reason"]],
                      "term_step": [int(v) for v in raw["term_step"]]},
    }


def success_table(env: JumpEnv, params=None, normalizer=None, tasks=DEFAULT_TASKS, trials: int = DEFAULT_TRIALS,
                  seed: int = 0, batch: int = DEFAULT_BATCH, hidden: int = policy.HIDDEN,
                  log: Callable[[str], None] | None = None) -> dict[str, dict]:
    """{task name: statistics} of `trials` trials per task for one policy (params=None: the controller alone).

    env: a JumpEnv whose `n_jumps` is the number of consecutive jumps per trial (see `trial_env_config`); its own
    configured tasks are ignored. tasks: names from TASKS, 'dx,dy,dyaw' strings, triples or {name: triple}.
    params/normalizer: flat MLP parameters and observation normaliser (policy.apply). See SUCCESS_DEFINITION.
    """
    named = resolve_tasks(tasks)
    raw = run_trials(env, params, normalizer, np.array(list(named.values())), trials, seed, batch, hidden, log)
    return {name: task_stats({k: v[i] for k, v in raw.items()}, t) for i, (name, t) in enumerate(named.items())}


# ===============================================================================================================
# Robustness sweeps (issue 7): one success table per domain-randomisation condition.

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
# Issue 7's acceptance set: the trained residual policy keeps >= 90 % success under each factor alone and all together.
ACCEPTANCE_FACTORS = {"friction": (0.4, 1.0), "mass_scale": (0.9, 1.1), "motor_strength": (0.9, 1.1),
                      "latency": (0.0, 0.01)}
ACCEPTANCE_SUCCESS = 0.9
ACCEPTANCE_TEXT = ("issue 7: the trained residual policy keeps >= 90 % success under friction 0.4-1.0, mass +-10 %, "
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
    "paper": _preset_paper,  # issue 7's acceptance set: each factor alone, then all together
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
    from mjx_jump.train import _jsonable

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
        out[label] = {"randomization": _jsonable(rc), "results": res,
                      "overall": {c: overall_stats(r) for c, r in res.items()}}
    return out


# ===============================================================================================================
# Checkpoints of training runs.

def env_config_from_json(d: Mapping, base: EnvConfig | None = None) -> EnvConfig:
    """The EnvConfig stored by train.py (config.json / checkpoint config 'env'): lists -> tuples, repo-relative
    asset paths -> absolute. Fields missing from `d` keep `base`'s value (checkpoints of older versions), except
    those in config.STORED_DEFAULTS, whose default changed since: they get the value they had before."""
    from mjx_jump.config import STORED_DEFAULTS
    from mjx_jump.train import PROJECT_DIR, _coerce

    def build(obj, data, path):
        names = {f.name for f in dataclasses.fields(obj)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"--checkpoint: stored env config has unknown fields {path}{unknown} (written by "
                              f"another version of mjx_jump?)")
        kw = {}
        for f in dataclasses.fields(obj):
            if f.name not in data:
                if f"{path}{f.name}" in STORED_DEFAULTS:  # the field's value before it was stored
                    kw[f.name] = STORED_DEFAULTS[f"{path}{f.name}"]
                continue
            cur, val = getattr(obj, f.name), data[f.name]
            if dataclasses.is_dataclass(cur):
                kw[f.name] = build(cur, val, f"{path}{f.name}.")
            else:
                val = _coerce(val, cur)
                if f.name == "scene" and isinstance(val, str) and not os.path.isabs(val):
                    val = os.path.join(PROJECT_DIR, val)
                kw[f.name] = val
        return dataclasses.replace(obj, **kw)

    return build(base or EnvConfig(), dict(d), "")


@dataclasses.dataclass
class LoadedCheckpoint:
    directory: str  # the checkpoints/ directory
    step: int
    config: dict  # what train.py stored with it (preset, env, ars, obs_size, act_size, hidden, param_count)
    params: jax.Array
    normalizer: policy.Normalizer


def checkpoint_dir(path: str) -> str:
    """A run directory (with checkpoints/) or its checkpoints/ directory -> the checkpoints/ directory."""
    if not os.path.isdir(path):
        raise ConfigError(f"--checkpoint {path!r}: no such directory (pass a training run's --out directory or "
                          f"its checkpoints/ directory)")
    sub = os.path.join(path, "checkpoints")
    return os.path.abspath(sub if os.path.isdir(sub) else path)


def load_checkpoint(path: str, step: int | None = None) -> LoadedCheckpoint:
    """Policy parameters, normaliser and stored config of checkpoint `step` (default: the latest) of a run."""
    from mjx_jump import ars, checkpoint

    ck = checkpoint_dir(path)
    steps = sorted(int(s) for s in os.listdir(ck) if s.isdigit() and os.path.isdir(os.path.join(ck, s)))
    if not steps:
        raise ConfigError(f"--checkpoint {path!r}: no checkpoints in {ck}")
    if step is not None and step not in steps:
        raise ConfigError(f"--step {step}: not among the checkpoints of {ck}; allowed: {steps}")
    mngr = checkpoint.make_manager(ck, every=1, keep=max(len(steps), 1) + 1000)
    step = steps[-1] if step is None else step
    try:
        saved = checkpoint.saved_config(mngr, step)
    except (OSError, ValueError, RuntimeError) as e:  # unreadable / corrupt (checkpoint.CheckpointCorrupt)
        raise ConfigError(f"--checkpoint {path!r}: cannot read step {step}: {e}") from e
    for k in ("obs_size", "act_size", "param_count", "env", "preset"):
        if k not in saved:
            raise ConfigError(f"--checkpoint {path!r}: stored config of step {step} lacks {k!r} (not written by "
                              f"python -m mjx_jump.train?)")
    hidden = int(saved.get("hidden", policy.HIDDEN))
    like = ars.init_state(ars.ARSConfig(), jnp.zeros(int(saved["param_count"]), jnp.float32), int(saved["obs_size"]))
    try:
        state = checkpoint.restore(mngr, like, saved, step)  # checks the stored leaf shapes (and checksum)
    except (OSError, ValueError, RuntimeError) as e:
        raise ConfigError(f"--checkpoint {path!r}: cannot restore step {step}: {e}") from e
    if policy.param_count(int(saved["obs_size"]), int(saved["act_size"]), hidden) != state.params.shape[-1]:
        raise ConfigError(f"--checkpoint {path!r}: {state.params.shape[-1]} parameters do not form an MLP "
                          f"{saved['obs_size']}-{hidden}-{saved['act_size']}")
    return LoadedCheckpoint(ck, step, {**saved, "hidden": hidden}, state.params, state.normalizer)


# ===============================================================================================================
# CLI.

POLICY_COLUMN = {"residual": "controller+policy", "residual_plus": "controller+policy", "policy_only": "policy_only",
                 "e2e": "e2e"}
CONTROLLER_COLUMN = "controller_only"
COLUMN_TITLES = {"controller+policy": "Controller + Policy", "controller_only": "Controller Only",
                 "policy_only": "Policy Only", "e2e": "End-to-end"}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m mjx_jump.evaluate",
        description="Success rates of jumping tasks, like the paper's Table 1 (Yang et al. 2023), for a trained "
                    "policy and the controller alone. Each task runs --trials trials of --jumps-per-trial jumps. "
                    f"{SUCCESS_DEFINITION} Writes success.json and success.md in --out.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="tasks (dx forward m, dy left m, dyaw rad per jump, relative to the pose each jump starts from):\n"
               + "".join(f"  {k:10s} {v[0]:+.2f}, {v[1]:+.2f}, {v[2]:+.3f}\n" for k, v in TASKS.items())
               + "  or a custom 'dx,dy,dyaw', e.g. '0.3,0.3,0' or '(-0.3,0,0)' (parenthesise a leading minus)\n"
               "  jump_turn turns pi/4 per jump: half the paper's 90 deg real-robot maximum per jump\n\n"
               "examples:\n"
               "  python -m mjx_jump.evaluate --checkpoint runs/res_s0                # Table 1, 100 trials/task\n"
               "  python -m mjx_jump.evaluate --checkpoint runs/res_s0 --step 200 --tasks forward '0.5,0.5,0'\n"
               "  python -m mjx_jump.evaluate --trials 256 --out runs/eval_ctrl       # the controller alone\n"
               "  ... --set env.init_yaw_range=0 env.stack.wbc.qp_iterations=15\n"
               "  python -m mjx_jump.evaluate --checkpoint runs/res_s0 --randomize paper   # robustness.md\n"
               "  python -m mjx_jump.evaluate --trials 8 --randomize friction=0.2:0.4 'mass_scale=0.9,latency=0.01'")
    p.add_argument("--checkpoint", default=None, metavar="DIR",
                   help="training run directory (python -m mjx_jump.train --out) or its checkpoints/ directory: "
                        "evaluates its policy in the run's env config. Without it: the controller alone.")
    p.add_argument("--step", type=int, default=None, help="checkpoint iteration to load (default: the latest)")
    p.add_argument("--preset", default=None,
                   help=f"env preset ({', '.join(ENV_PRESETS)}). Without --checkpoint: default controller_only "
                        "(zero action; presets without the controller are refused). With --checkpoint: evaluate "
                        "the policy in this preset instead of the run's own env config (observation and action "
                        "sizes must match the checkpoint).")
    p.add_argument("--tasks", nargs="+", default=list(DEFAULT_TASKS), metavar="TASK",
                   help=f"task names or 'dx,dy,dyaw' (default: {' '.join(DEFAULT_TASKS)}, the paper's Table 1)")
    p.add_argument("--trials", type=int, default=DEFAULT_TRIALS, help=f"trials per task (default {DEFAULT_TRIALS})")
    p.add_argument("--jumps-per-trial", type=int, default=DEFAULT_JUMPS,
                   help=f"consecutive jumps per trial, in [1, {MAX_JUMPS}] (default {DEFAULT_JUMPS}, the length "
                        "of the paper's training episode)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the initial states; trial i uses fold_in(PRNGKey(seed), i) for every task and "
                        "column (default 0)")
    p.add_argument("--batch", type=int, default=DEFAULT_BATCH,
                   help=f"most envs per jitted call (default {DEFAULT_BATCH}); all (task, trial) episodes of a "
                        "column run in chunks of min(batch, tasks x trials). Per-trial results are bit-identical "
                        "for the same chunk width, and agree to float rounding across widths (XLA rounds "
                        "differently-shaped batches differently)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output directory for success.json / success.md (default: <run>/eval/step_<K> with "
                        "--checkpoint, else runs/eval_<preset>)")
    p.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="env.FIELD=VALUE",
                   help="override env config fields (EnvConfig, dotted for nested, Python literals), validated, e.g. "
                        "env.gait.swing=0.4; applied to every column. env.tasks is set by --tasks/--jumps-per-trial")
    p.add_argument("--controller-only", action="store_true",
                   help="evaluate only the controller (zero residual), even with --checkpoint (its env config is "
                        "used)")
    p.add_argument("--compare-controller", action=argparse.BooleanOptionalAction, default=None,
                   help="with --checkpoint, also evaluate the controller alone in the same env (same initial states) "
                        "for a second column, as in the paper's Table 1 (default: on)")
    p.add_argument("--randomize", nargs="+", action="extend", default=[], metavar="SPEC",
                   help="robustness sweep: evaluate every column under each domain-randomisation condition SPEC "
                        "(one row each, after the nominal row; each condition replaces the env's randomisation and "
                        "compiles once) and write robustness.json / robustness.md instead of success.*. "
                        f"{RANDOMIZE_SPEC_HELP}. E.g. friction=0.4:1.0 latency=0:0.01 "
                        "'friction=0.4:1.0,latency=0:0.01' gyro_noise=0.05 push_velocity=0.5; presets: paper = "
                        "friction 0.4:1, mass_scale 0.9:1.1, motor_strength 0.9:1.1, latency 0:0.01, each alone "
                        "and all together (issue 7's acceptance set); sweep = each factor alone at a few levels")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def _env_overrides(items: list[str], base: EnvConfig) -> dict:
    from mjx_jump.train import _coerce, _field, _parse_value

    ov = {}
    for item in items:
        key, eq, text = item.partition("=")
        section, _, name = key.strip().partition(".")
        if not eq or not name or section != "env":
            raise ConfigError(f"--set {item!r}: expected env.FIELD=VALUE (dotted for nested fields, e.g. "
                              f"env.stack.wbc.qp_iterations=10)")
        if name == "tasks":
            raise ConfigError(f"--set {item!r}: the jumps are set by --tasks and --jumps-per-trial")
        ov[name] = _coerce(_parse_value(text), _field(base, name, section))
    return ov


def resolve(args) -> dict:
    """Validated evaluation plan from parsed args; raises ConfigError naming the flag before anything compiles."""
    if args.trials < 1:
        raise ConfigError(f"--trials {args.trials}: must be >= 1")
    if args.batch < 1:
        raise ConfigError(f"--batch {args.batch}: must be >= 1")
    if not 1 <= args.jumps_per_trial <= MAX_JUMPS:
        raise ConfigError(f"--jumps-per-trial {args.jumps_per_trial}: allowed range is [1, {MAX_JUMPS}]")
    if not 0 <= args.seed < 2 ** 32:
        raise ConfigError(f"--seed {args.seed}: allowed range is [0, 2**32)")
    if args.preset is not None and args.preset not in ENV_PRESETS:
        raise ConfigError(f"--preset {args.preset!r}: allowed: {', '.join(ENV_PRESETS)}")
    if args.checkpoint is None and args.step is not None:
        raise ConfigError("--step needs --checkpoint")
    if args.checkpoint is None and args.compare_controller:
        raise ConfigError("--compare-controller needs --checkpoint (without it the controller alone is evaluated)")
    tasks = resolve_tasks(args.tasks)
    conditions = expand_conditions(args.randomize) if args.randomize else None

    ckpt = None
    if args.checkpoint is not None:
        ckpt = load_checkpoint(args.checkpoint, args.step)
        preset = args.preset or ckpt.config["preset"]
        base = ENV_PRESETS[preset] if args.preset else env_config_from_json(ckpt.config["env"])
    else:
        preset = args.preset or "controller_only"
        base = ENV_PRESETS[preset]
        if not base.use_controller or base.control != "stance":
            raise ConfigError(f"--preset {preset!r} without --checkpoint: the zero action is not the controller in "
                              f"this preset; use controller_only (or residual), or pass --checkpoint")
    cfg = trial_env_config(replace(base, **_env_overrides(args.overrides, base)), args.jumps_per_trial)
    env = JumpEnv(cfg)

    columns = []  # (name, env, params, normalizer, hidden); issue 7's --randomize adds conditions per column
    if ckpt is not None and not args.controller_only:
        if (ckpt.config["obs_size"], ckpt.config["act_size"]) != (env.observation_size, env.action_size):
            raise ConfigError(
                f"--checkpoint {args.checkpoint!r}: its policy takes {ckpt.config['obs_size']} observations and gives "
                f"{ckpt.config['act_size']} actions (preset {ckpt.config['preset']!r}); --preset {preset!r} has "
                f"{env.observation_size} and {env.action_size}")
        columns.append((POLICY_COLUMN.get(preset, preset), env, ckpt.params, ckpt.normalizer, ckpt.config["hidden"]))
    compare = args.controller_only or ckpt is None or args.compare_controller in (None, True)
    if compare:
        ctrl_cfg = dataclasses.replace(cfg, use_controller=True, control="stance").validate()
        columns.append((CONTROLLER_COLUMN, env if ctrl_cfg == cfg else JumpEnv(ctrl_cfg), None, None,
                        ckpt.config["hidden"] if ckpt and ctrl_cfg == cfg else policy.HIDDEN))
    if args.out is not None:
        out = args.out
    elif ckpt is not None:
        out = os.path.join(os.path.dirname(ckpt.directory), "eval", f"step_{ckpt.step}")
    else:
        out = os.path.join("runs", f"eval_{preset}")
    for rc in (conditions or {}).values():
        for _, env_c, *_ in columns:
            with_randomization(env_c.cfg, rc)  # validated before anything compiles
    return {"tasks": tasks, "ckpt": ckpt, "preset": preset, "cfg": cfg, "columns": columns, "out": out,
            "conditions": conditions}


def write_report(out_dir: str, stem: str, report: dict, markdown: str) -> str:
    """Write `stem`.json (the report) and `stem`.md (its Markdown) into out_dir; returns the Markdown."""
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, f"{stem}.json"), "w") as f:
        json.dump(report, f, indent=1)
    with open(os.path.join(out_dir, f"{stem}.md"), "w") as f:
        f.write(markdown)
    return markdown


def _fmt(s: dict, digits: int = 3) -> str:
    return "–" if s["mean"] is None else f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"


def to_markdown(report: dict) -> str:
    cols = report["columns"]
    ck = report["checkpoint"]
    lines = ["# Jump success rates", "",
             f"- command: `{report['command']}`",
             f"- date: {report['date']}; device: {report['device']}; wall time {report['wall_s']:.1f} s",
             f"- policy: {ck['directory']} step {ck['step']} (preset {ck['preset']})" if ck else
             "- policy: none (the controller alone)",
             (f"- env preset: {report['preset']}; {report['trials']} trials per task, "
              f"{report['jumps_per_trial']} consecutive jumps per trial, seed {report['seed']}"),
             f"- {report['success_definition']}", "",
             "Trial success rate (jump success rate in brackets):", "",
             "| Task | dx (m), dy (m), dyaw (rad) | " + " | ".join(COLUMN_TITLES.get(c, c) for c in cols) + " |",
             "|---|---|" + "---|" * len(cols)]
    for name, t in report["tasks"].items():
        cells = [f"{100 * r['trial_success_rate']:.0f}% ({100 * r['jump_success_rate']:.1f}%)"
                 for r in (report["results"][c][name] for c in cols)]
        lines.append(f"| {name} | {t[0]:g}, {t[1]:g}, {t[2]:.3g} | " + " | ".join(cells) + " |")
    if all("accurate_trial_rate" in r for c in cols for r in report["results"][c].values()):  # older reports lack it
        lines += ["", (f"Accurate trials (accurate jumps; jumps within the position tolerance; jumps within the yaw "
                       f"tolerance). {ACCURACY_DEFINITION}"), "",
                  "| Task | " + " | ".join(COLUMN_TITLES.get(c, c) for c in cols) + " |", "|---|" + "---|" * len(cols)]
        for name in report["tasks"]:
            lines.append(f"| {name} | " + " | ".join(
                f"{100 * r['accurate_trial_rate']:.0f}% ({100 * r['accurate_jump_rate']:.0f}%; "
                f"{100 * r['accurate_position_jump_rate']:.0f}%; {100 * r['accurate_yaw_jump_rate']:.0f}%)"
                for r in (report["results"][c][name] for c in cols)) + " |")
    for c in cols:
        lines += ["", f"## {COLUMN_TITLES.get(c, c)}", "",
                  ("| task | trials | trial success | jump success | landing error (m) | apex (m) | flight time (s) "
                   "| yaw change (rad) | terminations |"), "|---|---|---|---|---|---|---|---|---|"]
        for name, r in report["results"][c].items():
            term = ", ".join(f"{k} {v}" for k, v in r["terminations"].items() if v) or "none"
            lines.append(f"| {name} | {r['trials']} | {100 * r['trial_success_rate']:.1f}% | "
                         f"{100 * r['jump_success_rate']:.1f}% ({r['jumps_succeeded']}/{r['jumps_attempted']}) | "
                         f"{_fmt(r['landing_error_m'])} | {_fmt(r['apex_height_m'])} | {_fmt(r['flight_time_s'])} | "
                         f"{_fmt(r['yaw_change_rad'])} | {term} |")
    return "\n".join(lines) + "\n"


def _caveats(report: dict) -> list[str]:
    notes = []
    if not report["device"].startswith("gpu") and not report["device"].startswith("cuda"):
        notes.append(f"run on {report['device'].split(' ')[0].upper()}, not the GPU")
    if report["checkpoint"] is None:
        notes.append("the controller alone (no trained policy)")
    if report["trials"] < DEFAULT_TRIALS:
        notes.append(f"only {report['trials']} trials per task (the protocol asks for >= {DEFAULT_TRIALS})")
    return notes


def robustness_markdown(report: dict) -> str:
    cols = report["columns"]
    ck = report["checkpoint"]
    conds = report["conditions"]
    tasks = list(report["tasks"])
    notes = _caveats(report)
    lines = ["# Robustness to domain randomisation", "",
             f"- command: `{report['command']}`",
             (f"- date: {report['date']}; device: {report['device']}; wall time {report['wall_s']:.1f} s; "
              f"source {report.get('git') or 'unknown'}"),
             f"- policy: {ck['directory']} step {ck['step']} (preset {ck['preset']})" if ck else
             "- policy: none (the controller alone)",
             (f"- env preset: {report['preset']}; tasks {', '.join(tasks)}; {report['trials']} trials per task and "
              f"condition, {report['jumps_per_trial']} consecutive jumps per trial, seed {report['seed']}"),
             ("- conditions: each row draws its factors per episode, uniformly in LOW:HIGH (one number on a range "
              "factor = fixed; mass_scale per link, motor_strength per motor); every other factor nominal. latency "
              "in s (2 ms steps), noise = Gaussian std per step, push_velocity = largest push (m/s, every "
              "push_interval s). Trial i starts from the same initial state in every row and column."),
             f"- {report['success_definition']}"]
    if notes:
        lines += ["", f"**Interim result: {'; '.join(notes)}.** Not the acceptance run (that needs the trained "
                  f"residual policy, >= {DEFAULT_TRIALS} trials per task, on the GPU)."]
    acc = report["acceptance"]
    lines += ["", "## Acceptance criterion", "", f"Criterion ({acc['criterion']}); judged on the trial success "
              "rate pooled over the tasks, per condition of the acceptance set "
              f"({'; '.join(acc['conditions'])}), and on the worst single task.", ""]
    if acc["missing"]:
        lines.append(f"Not evaluated: conditions missing from this run: {'; '.join(acc['missing'])} "
                     "(add --randomize paper).")
    else:
        for c in cols:
            a = acc["columns"][c]
            meets = "**yes**" if a["pooled_ok"] else "**no**"
            lines.append(f"- {COLUMN_TITLES.get(c, c)}: >= {100 * acc['threshold']:.0f} % in every acceptance "
                         f"condition: {meets} (worst condition {a['worst_condition']}: "
                         f"{100 * a['worst_condition_success_rate']:.1f} %); every task >= "
                         f"{100 * acc['threshold']:.0f} %: {'yes' if a['every_task_ok'] else 'no'} (worst "
                         f"{a['worst_task']} under {a['worst_task_condition']}: "
                         f"{100 * a['worst_task_success_rate']:.1f} %)")
        if ck is None:
            lines.append("- The criterion concerns the trained residual policy: this run has none, so it neither "
                         "meets nor fails it (the controller alone is the baseline).")
        elif notes:
            lines.append(f"- Interim: {'; '.join(notes)}.")
    lines += ["", "## Trial success rate, pooled over tasks (jump success rate in brackets)", "",
              "| Condition | " + " | ".join(COLUMN_TITLES.get(c, c) for c in cols) + " |",
              "|---|" + "---|" * len(cols)]
    for label, cd in conds.items():
        cells = [f"{100 * cd['overall'][c]['trial_success_rate']:.1f}% ({100 * cd['overall'][c]['jump_success_rate']:.1f}%)"
                 for c in cols]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    for c in cols:
        lines += ["", f"## {COLUMN_TITLES.get(c, c)}: trial success per task", "",
                  "| Condition | " + " | ".join(tasks) + " | overall | jump success | landing error (m) | terminations |",
                  "|---|" + "---|" * (len(tasks) + 4)]
        for label, cd in conds.items():
            o = cd["overall"][c]
            term = ", ".join(f"{k} {v}" for k, v in o["terminations"].items() if v) or "none"
            err = "–" if o["landing_error_m"] is None else f"{o['landing_error_m']:.3f}"
            lines.append(f"| {label} | " + " | ".join(f"{100 * cd['results'][c][t]['trial_success_rate']:.0f}%"
                                                     for t in tasks)
                         + f" | {100 * o['trial_success_rate']:.1f}% | {100 * o['jump_success_rate']:.1f}% | {err} "
                         f"| {term} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        plan = resolve(args)
    except ConfigError as e:
        parser.error(str(e))
    from mjx_jump.train import _jsonable

    log = None if args.quiet else (lambda m: print(m, flush=True))
    t0 = time.perf_counter()
    if plan["conditions"] is not None:
        return _main_robustness(args, argv, plan, log, t0)
    results = {}
    for name, env, params, norm, hidden in plan["columns"]:
        if log:
            log(f"[evaluate] {name}: {len(plan['tasks'])} tasks x {args.trials} trials x {env.n_jumps} jumps "
                f"({env.episode_steps} steps per episode)")
        results[name] = success_table(env, params, norm, plan["tasks"], args.trials, args.seed, args.batch, hidden,
                                      log)
    report = {**_report_header(args, argv, plan, t0), "columns": list(results), "results": results,
              "env": _jsonable(plan["cfg"])}
    md = write_report(plan["out"], "success", report, to_markdown(report))
    if log:
        print(md.split("\n## ")[0], flush=True)
        print(f"[evaluate] wrote {os.path.join(plan['out'], 'success.json')} and success.md", flush=True)
    return report


def _git_revision() -> str | None:
    """$MJX_JUMP_REVISION if set (a run from an exported snapshot of a commit, which has no .git of its own and
    would otherwise report whatever repository encloses it); else HEAD of the source tree, '+dirty' with
    uncommitted changes to tracked files under mjx_jump/; None outside git."""
    import subprocess

    if os.environ.get("MJX_JUMP_REVISION"):
        return os.environ["MJX_JUMP_REVISION"]

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "mjx_jump"], cwd=root,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("+dirty" if dirty else "")


def _report_header(args, argv, plan, t0) -> dict:
    ckpt = plan["ckpt"]
    dev = jax.devices()[0]
    return {
        "command": "python -m mjx_jump.evaluate " + shlex.join(argv),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "device": f"{dev.platform} ({dev.device_kind}) x{jax.device_count()}",
        "jax_version": jax.__version__, "git": _git_revision(),
        "wall_s": time.perf_counter() - t0,
        "checkpoint": None if ckpt is None else {"directory": ckpt.directory, "step": ckpt.step,
                                                 "preset": ckpt.config["preset"]},
        "preset": plan["preset"], "trials": args.trials, "jumps_per_trial": args.jumps_per_trial,
        "seed": args.seed, "batch": args.batch, "success_definition": SUCCESS_DEFINITION,
        "accuracy_definition": ACCURACY_DEFINITION,
        "tasks": {k: list(v) for k, v in plan["tasks"].items()},
    }


def _main_robustness(args, argv, plan, log, t0) -> dict:
    from mjx_jump.train import _jsonable

    conds = robustness_table(plan["columns"], plan["conditions"], plan["tasks"], args.trials, args.seed, args.batch,
                             log)
    columns = [c[0] for c in plan["columns"]]
    report = {**_report_header(args, argv, plan, t0), "columns": columns, "condition_order": list(conds),
              "acceptance": acceptance(conds, columns), "conditions": conds, "env": _jsonable(plan["cfg"])}
    report["caveats"] = _caveats(report)
    md = write_report(plan["out"], "robustness", report, robustness_markdown(report))
    if log:
        print(md.split("\n## ")[0] + "\n## " + "\n## ".join(md.split("\n## ")[1:3]), flush=True)
        print(f"[evaluate] wrote {os.path.join(plan['out'], 'robustness.json')} and robustness.md", flush=True)
    return report


if __name__ == "__main__":
    main()
