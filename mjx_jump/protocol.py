"""The paper's Table-1 protocol: named tasks, the success and accuracy definitions, trials with common random
numbers, and per-task statistics (`success_table`); `make_episode_fn` / `summarize` for the env's own tasks."""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjx_jump import policy
from mjx_jump.config import ConfigError, EnvConfig
from mjx_jump.env import TERM_REASONS, JumpEnv, State
from mjx_jump.rollout import chunked, chunked_trials, episode, episode_return, policy_actor, zero_actor
# trial_keys (common random numbers) is part of the protocol's public names.
from mjx_jump.rollout import trial_keys  # noqa: F401


def make_episode_fn(env: JumpEnv, action_fn: Callable[[State], jax.Array] | None = None):
    """Jitted `run(keys) -> summary` over a batch of seeds: one full episode per key (the env's configured tasks),
    under one jit.

    action_fn(state) gives the action (default: zeros, the controller alone). The summary holds per-env,
    per-jump arrays (apex, flight_time, landing_error, yaw_change, jump_completed), the return, and the
    termination reason/step; no per-step trajectories are kept (cheap at thousands of envs).
    """
    act = action_fn or zero_actor(env)

    def one(key):
        s, _, rewards = episode(env, act, key, collect=episode_return)
        out = {k: getattr(s.info, k) for k in RAW_KEYS + ("used_prep", "tasks")}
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
# The versatility bar: a controller is accurate on a task when this share of its jumps is accurate and this share of
# its trials succeeds (the bar `time_to_table --criterion accuracy` times).
ACCURATE_JUMP_RATE, ACCURATE_SUCCESS_RATE = 0.9, 0.99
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
# Per-episode results of a trial: per-jump arrays (J,) and the termination reason and step.
RAW_KEYS = ("apex", "flight_time", "landing_error", "yaw_change", "jump_completed", "term_reason", "term_step")


def _runner(env: JumpEnv, hidden: int):
    """Jitted `run(keys (B, 2), tasks (B, J, 3), flat params, normalizer) -> per-row arrays`, cached by
    (EnvConfig, hidden) so every evaluation of an equal config reuses the compiled function."""
    cache_key = (env.cfg, hidden)
    if cache_key in _RUNNERS:
        return _RUNNERS[cache_key]

    def one(key, tasks, flat, norm):
        s, _, rewards = episode(env, policy_actor(flat, norm, hidden), key, tasks, collect=episode_return)
        out = {k: getattr(s.info, k) for k in RAW_KEYS}
        out["return"] = jnp.sum(rewards)
        out["done"] = s.done
        return out

    fn = jax.jit(jax.vmap(one, in_axes=(0, 0, None, None)))
    _RUNNERS[cache_key] = fn
    return fn


def policy_or_zero(env: JumpEnv, params, normalizer, hidden: int):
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
    flat, norm = policy_or_zero(env, params, normalizer, hidden)
    fn = _runner(env, hidden)

    def run_chunk(keys, rows_tasks):
        return jax.device_get(fn(jnp.asarray(keys), jnp.asarray(rows_tasks), flat, norm))

    return chunked_trials(run_chunk, tasks, env.n_jumps, trials, seed, batch, log)


def run_episodes(env: JumpEnv, params, normalizer, keys, tasks, batch: int = DEFAULT_BATCH,
                 hidden: int = policy.HIDDEN, log: Callable[[str], None] | None = None) -> dict[str, np.ndarray]:
    """Raw results of one episode per row: keys (N, 2), tasks (N, n_jumps, 3) of each row's own jumps; arrays with
    leading axis N. The compiled function is run_trials' (one per env config and width), so protocols with other
    task sets on an equal config share its compile."""
    if batch < 1:
        raise ConfigError(f"batch = {batch}: must be >= 1")
    flat, norm = policy_or_zero(env, params, normalizer, hidden)
    fn = _runner(env, hidden)
    keys, tasks = np.asarray(keys), np.asarray(tasks, np.float32)
    if tasks.shape != (keys.shape[0], env.n_jumps, 3):
        raise ValueError(f"tasks must have shape ({keys.shape[0]}, {env.n_jumps}, 3), got {tasks.shape}")

    def run_chunk(k, t):
        return jax.device_get(fn(jnp.asarray(k), jnp.asarray(t), flat, norm))

    return chunked(run_chunk, (keys, tasks), batch, log)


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
