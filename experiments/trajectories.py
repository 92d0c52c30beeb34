"""Per-step trajectories of JumpEnv episodes, and what the figure scripts (experiments/fig_*.py) share.

    from experiments.trajectories import record
    traj = record(env, params, normalizer, keys=jax.random.split(jax.random.PRNGKey(0), 4), tasks=tasks)

`record` runs one jitted, vmapped `lax.scan` over `env.episode_steps` (one compiled function per (EnvConfig,
hidden), cached) and returns NumPy arrays with a leading batch axis B and a time axis T = env.episode_steps:

  time (T,)              s, time at the end of each step: (k + 1) * dt
  pos, lin_vel (B,T,3)   true base position and linear velocity, world frame, after the step
  rpy (B,T,3)            true roll, pitch, yaw (rad, yaw wrapped to [-pi, pi]; np.unwrap it for plots)
  ang_vel (B,T,3)        true base angular velocity, world frame; yaw_rate = ang_vel[..., 2] (world z)
  ang_vel_body (B,T,3)   the same in the trunk frame (MuJoCo's free-joint qvel[3:6])
  est_pos (B,T,3)        the state estimator's base position
  foot_contact (B,T,4)   feet FR, FL, RR, RL touching the floor, as the env measures it for step k (its reward's
                         contact term and contact_mismatch metric): foot sphere within 2 mm of the floor at the
                         step's sensing
  desired_contact (B,T,4) the schedule during step k (1 = stance)
  stance (B,T)           scheduled stance (all feet down) during step k; cycle (B,T) the jump cycle index;
                         clock (B,T) the gait clock it ran on (the step index unless gait.touchdown_reset)
  done (B,T)             1 once terminated (latched); reward (B,T)
  action (B,T,A)         the policy's raw output (the env clips it to [-1, 1]; zeros for the controller alone)
  target, jump_start (B,T,3)  the current jump's landing target and start, (x, y, yaw), true frame
  and per-episode arrays from the final env info: jump_landing_error, jump_yaw_change, jump_completed, jump_apex,
  jump_flight_time (B,J), term_reason, term_step (B,), tasks (B,J,3); scalars dt, n_stance, n_cycle.

The step is exactly `env.step` (mjx_jump.episode), recording the pending step's foot heights on the way.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from mjx_jump import gait, policy  # noqa: E402
from mjx_jump.config import (ENV_PRESETS, PAPER_CONTROLLER_PRESET, ConfigError, EnvConfig,  # noqa: E402
                             parse_overrides, replace)
from mjx_jump.env import JumpEnv  # noqa: E402
from mjx_jump.rollout import episode, policy_actor  # noqa: E402
from mjx_jump.robot import LEGS, quat_to_rot, rot_to_rpy  # noqa: E402
from mjx_jump.stack import full_precision  # noqa: E402

RESULTS_DIR = os.path.join("experiments", "results")
CONTROLLER = "controller only"
OURS = "controller + policy"
POLICY_ONLY = "policy only"
FINAL_KEYS = {"landing_error": "jump_landing_error", "yaw_change": "jump_yaw_change",
              "jump_completed": "jump_completed", "apex": "jump_apex", "flight_time": "jump_flight_time",
              "term_reason": "term_reason", "term_step": "term_step", "tasks": "tasks"}

_RECORDERS: dict = {}


def _recorder(env: JumpEnv, hidden: int):
    cache_key = (env.cfg, hidden)
    if cache_key in _RECORDERS:
        return _RECORDERS[cache_key]
    dt, gcfg = env.dt, env.cfg.gait

    def collect(t):
        p, s2, a = t.pending, t.next, t.action
        ph = gait.phase(p.state.info.clock, dt, gcfg)  # the schedule this step ran on
        d = s2.stack.data
        R = quat_to_rot(d.qpos[3:7])
        w_body = d.qvel[3:6]
        return {
            "pos": d.qpos[0:3], "lin_vel": d.qvel[0:3], "rpy": rot_to_rpy(R), "ang_vel": R @ w_body,
            "ang_vel_body": w_body, "est_pos": s2.stack.est.position,
            "foot_contact": env.stack.foot_contact(p.state.stack).astype(jnp.float32),
            "desired_contact": ph.contact, "stance": ph.stance, "cycle": ph.cycle, "clock": ph.step,
            "done": s2.done, "reward": s2.reward, "action": jnp.asarray(a, jnp.float32),
            "target": s2.info.target, "jump_start": s2.info.jump_start,
        }

    def one(key, tasks, flat, norm):
        s, _, traj = episode(env, policy_actor(flat, norm, hidden), key, tasks, collect=full_precision(collect))
        final = {v: getattr(s.info, k) for k, v in FINAL_KEYS.items()}
        return traj, final

    fn = jax.jit(jax.vmap(one, in_axes=(0, 0, None, None)))
    _RECORDERS[cache_key] = fn
    return fn


def record(env: JumpEnv, params=None, normalizer=None, keys=None, tasks=None, hidden: int = policy.HIDDEN
           ) -> dict[str, np.ndarray]:
    """Per-step trajectories of B episodes (see the module docstring for the arrays).

    params/normalizer: flat MLP parameters and observation normaliser (policy.apply); None = zero parameters, i.e.
    the controller alone in the controller_only/residual presets. keys: (B, 2) PRNG keys, one key (2,) or None
    (PRNGKey(0)); tasks: None (the env's configured sequence), (J, 3) for every episode or (B, J, 3), with
    J = env.n_jumps; B is taken from whichever of keys/tasks has a batch axis (the other is broadcast).
    """
    from mjx_jump.protocol import policy_or_zero

    keys = jax.random.PRNGKey(0) if keys is None else jnp.asarray(keys)
    keys = keys[None] if keys.ndim == 1 else keys
    tasks = np.asarray(env.tasks if tasks is None else tasks, np.float32)
    tasks = tasks[None] if tasks.ndim == 2 else tasks
    if tasks.shape[1:] != (env.n_jumps, 3):
        raise ValueError(f"tasks must have shape (B, {env.n_jumps}, 3) or ({env.n_jumps}, 3), got {tasks.shape}")
    b = max(keys.shape[0], tasks.shape[0])
    if keys.shape[0] not in (1, b) or tasks.shape[0] not in (1, b):
        raise ValueError(f"batch sizes of keys ({keys.shape[0]}) and tasks ({tasks.shape[0]}) differ")
    keys = jnp.broadcast_to(keys, (b,) + keys.shape[1:])
    tasks = np.broadcast_to(tasks, (b,) + tasks.shape[1:])
    flat, norm = policy_or_zero(env, params, normalizer, hidden)
    traj, final = jax.device_get(_recorder(env, hidden)(keys, jnp.asarray(tasks), flat, norm))
    out = {k: np.asarray(v) for k, v in {**traj, **final}.items()}
    n_stance = int(round(env.cfg.gait.stance / env.dt))
    out.update(time=(np.arange(env.episode_steps) + 1) * env.dt, yaw_rate=out["ang_vel"][..., 2],
               dt=np.float64(env.dt), n_stance=np.int64(n_stance),
               n_cycle=np.int64(n_stance + int(round(env.cfg.gait.swing / env.dt))))
    return out


def landings(traj: dict, i: int) -> list[dict]:
    """Per jump of episode i: start, target and landing (x, y) at the scheduled touch-down (the env's landing-error
    instant: the first step of the next cycle senses the state after step index n_cycle * (j + 1) - 1), the landing
    error and its signed components along the desired direction (> 0: overshoot) and across it (> 0: left)."""
    out = []
    n_jumps, n_cycle = traj["tasks"].shape[1], int(traj["n_cycle"])
    for j in range(n_jumps):
        # the step before the one that starts cycle j + 1 (on the gait clock: n_cycle * (j + 1) - 1 unless
        # gait.touchdown_reset moved it); the episode's last step if the clock never got there
        starts = np.flatnonzero(traj["clock"][i] == n_cycle * (j + 1)) if "clock" in traj else np.array([n_cycle * (j + 1)])
        k = min(int(starts[0]) if starts.size else traj["pos"].shape[1], traj["pos"].shape[1]) - 1
        start, target, land = traj["jump_start"][i, k], traj["target"][i, k], traj["pos"][i, k, :2]
        want = target[:2] - start[:2]
        dist = float(np.linalg.norm(want))
        err = land - target[:2]
        u = want / dist if dist > 1e-6 else np.full(2, np.nan)
        out.append({
            "jump": j, "start_xy": [float(v) for v in start[:2]], "target_xy": [float(v) for v in target[:2]],
            "landing_xy": [float(v) for v in land], "desired_distance_m": dist,
            "landing_error_m": float(np.linalg.norm(err)),
            "along_error_m": float(err @ u) if dist > 1e-6 else None,
            "across_error_m": float(u[0] * err[1] - u[1] * err[0]) if dist > 1e-6 else None,
            "completed": bool(traj["jump_completed"][i, j] > 0.5 and (j < n_jumps - 1 or traj["done"][i, -1] == 0)),
            "apex_m": float(traj["jump_apex"][i, j]), "flight_time_s": float(traj["jump_flight_time"][i, j]),
            "yaw_change_rad": float(traj["jump_yaw_change"][i, j]),
        })
    return out


# ===============================================================================================================
# What the figure scripts share: runs, envs, columns, the CLI, outputs.

@dataclasses.dataclass
class Run:
    """A trained policy: its env config, parameters and where it came from."""

    cfg: EnvConfig
    params: jax.Array
    normalizer: policy.Normalizer
    hidden: int
    preset: str
    directory: str
    step: int


def load_run(path: str, step: int | None = None) -> Run:
    """A training run (python -m mjx_jump.train --out DIR) via mjx_jump.checkpoint.load_checkpoint."""
    from mjx_jump.checkpoint import load_checkpoint
    from mjx_jump.config import from_json

    ck = load_checkpoint(path, step)
    cfg = from_json(ck.config["env"])
    return Run(cfg, ck.params, ck.normalizer, int(ck.config["hidden"]), str(ck.config["preset"]), ck.directory,
               ck.step)


def trial_config(base: EnvConfig, n_jumps: int, args=None) -> EnvConfig:
    """`base` with n_jumps placeholder jumps (the tasks are passed to reset), the robot starting facing +x
    (init_yaw_range 0), and the CLI's --stance/--swing/--set overrides."""
    ov: dict = {"tasks": ((0.0, 0.0, 0.0),) * n_jumps, "init_yaw_range": 0.0}
    if args is not None:
        if getattr(args, "stance", None) is not None:
            ov["gait.stance"] = float(args.stance)
        if getattr(args, "swing", None) is not None:
            ov["gait.swing"] = float(args.swing)
        ov.update(parse_sets(getattr(args, "set", None) or [], base))
    return replace(base, **ov).validate()


def parse_sets(items: Sequence[str], base: EnvConfig) -> dict:
    """['stack.wbc.qp_iterations=10', 'env.init_joint_noise=0'] -> EnvConfig overrides (an 'env.' prefix is
    optional)."""
    return parse_overrides(items, {"env": base}, bare="env", example="stack.wbc.qp_iterations=10",
                           refuse={("env", "tasks"): "each script sets its own tasks"})["env"]


@dataclasses.dataclass
class Column:
    """One controller to run: a label, its env, parameters (None = zero = controller alone) and hidden size."""

    name: str
    env: JumpEnv
    params: jax.Array | None = None
    normalizer: policy.Normalizer | None = None
    hidden: int = policy.HIDDEN

    def record(self, keys, tasks) -> dict:
        return record(self.env, self.params, self.normalizer, keys, tasks, self.hidden)


def controller_column(base: EnvConfig, n_jumps: int, args=None, hidden: int = policy.HIDDEN) -> Column:
    """The acceleration controller alone (zero residual) on `base`'s env (residual/controller_only semantics)."""
    cfg = dataclasses.replace(base, use_controller=True, control="stance")
    return Column(CONTROLLER, JumpEnv(trial_config(cfg, n_jumps, args)), hidden=hidden)


def run_column(run: Run, n_jumps: int, args=None, name: str | None = None) -> Column:
    names = {"residual": OURS, "residual_plus": OURS, "versatile": OURS, "controller_only": OURS, "policy_only": POLICY_ONLY,
             "e2e": "end-to-end"}
    env = JumpEnv(trial_config(run.cfg, n_jumps, args))
    acts = policy.act_size_of(int(run.params.shape[-1]), env.observation_size, run.hidden)
    if acts != env.action_size:
        raise ConfigError(f"{run.directory}: the policy gives {acts} actions; its env takes {env.action_size}")
    return Column(name or names.get(run.preset, run.preset), env, run.params, run.normalizer, run.hidden)


def standard_columns(args, n_jumps: int, run: Run | None = None) -> list[Column]:
    """--checkpoint given (or `run`): [controller + policy, controller only] on the run's env; else [controller
    only] on --preset (the figures reproduce the paper's: controller_only unless named)."""
    if run is None and getattr(args, "checkpoint", None):
        run = load_run(args.checkpoint, getattr(args, "step", None))
    if run is not None:
        if getattr(args, "preset", None):
            raise ConfigError("--preset is for the controller alone: with --checkpoint the run's env is used")
        return [run_column(run, n_jumps, args), controller_column(run.cfg, n_jumps, args, run.hidden)]
    preset = getattr(args, "preset", None) or PAPER_CONTROLLER_PRESET
    if preset not in ENV_PRESETS or not ENV_PRESETS[preset].use_controller:
        raise ConfigError(f"--preset {preset!r}: one whose zero action is the controller: "
                          f"{', '.join(p for p, c in ENV_PRESETS.items() if c.use_controller)}")
    return [controller_column(ENV_PRESETS[preset], n_jumps, args)]


def add_common_args(p, default_out: str, checkpoint: bool = True) -> None:
    if checkpoint:
        p.add_argument("--checkpoint", default=None, metavar="RUN_DIR",
                       help="training run directory (python -m mjx_jump.train --out) or its checkpoints/ directory; "
                            "without it: the controller alone, labelled as such")
        p.add_argument("--step", type=int, default=None, help="checkpoint step (default: the latest)")
        p.add_argument("--preset", default=None, help="without --checkpoint: the preset whose controller runs alone "
                       "(default controller_only, the paper's; versatile is ours)")
    p.add_argument("--out", default=default_out, help="output path stem: writes STEM.png and STEM.json "
                   "(default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the initial state (joint noise)")
    p.add_argument("--stance", type=float, default=None, help="override gait.stance [s] (tests: 0.1)")
    p.add_argument("--swing", type=float, default=None, help="override gait.swing [s] (tests: 0.1)")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                   help="further EnvConfig overrides, e.g. stack.wbc.qp_iterations=10 init_joint_noise=0")
    p.add_argument("--no-plot", action="store_true", help="JSON only (no matplotlib needed)")


def command_line(script: str, argv: Sequence[str] | None) -> str:
    argv = sys.argv[1:] if argv is None else list(argv)
    return shlex.join(["python", f"experiments/{script}"] + [str(a) for a in argv])


def device_label() -> str:
    d = jax.devices()[0]
    return "CPU" if d.platform == "cpu" else str(d.device_kind)


def header(command: str, columns: Sequence[Column], t0: float, args) -> dict:
    """Top of every JSON: the exact command first, then what ran where."""
    from mjx_jump.reports import git_revision as _git_revision

    return {
        "command": command,
        "label": f"{', '.join(c.name for c in columns)}, {device_label()}",
        "checkpoint": getattr(args, "checkpoint", None),
        "device": device_label(), "date": time.strftime("%Y-%m-%d"), "git_revision": _git_revision(),
        "wall_s_including_compile": round(time.perf_counter() - t0, 1),
        "gait": {"stance_s": columns[0].env.cfg.gait.stance, "swing_s": columns[0].env.cfg.gait.swing},
        "episode_steps": columns[0].env.episode_steps, "dt": columns[0].env.dt,
    }


def write_json(path: str, obj: dict) -> str:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(obj, f, indent=1, default=_json_default)
        f.write("\n")
    return path


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def pyplot():
    """matplotlib.pyplot with the Agg backend, or None (and a note that only the JSON is written) if matplotlib is
    not installed."""
    try:
        import matplotlib
    except ImportError:
        print("matplotlib is not installed: no PNG (the JSON is written)")
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path: str, command: str, label: str, title: str | None = None, bottom: float = 0.04) -> str:
    """PNG at 100 dpi with the command as a footnote and in the PNG metadata (Description); with `title`, first
    the suptitle "title\n[label]" and a tight layout above the footnote's `bottom` strip."""
    if title is not None:
        fig.suptitle(f"{title}\n[{label}]", fontsize=10)
        fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.text(0.005, 0.003, f"{label}  |  {command}", fontsize=5.5, color="0.35", ha="left", va="bottom",
             wrap=True)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=100, metadata={"Title": os.path.basename(path), "Description": command,
                                         "Comment": label, "Software": "mjx_jump experiments"})
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path


def shade(ax, t: np.ndarray, mask: np.ndarray, **kw) -> None:
    """Shade the time spans where mask is true (axvspan per run of consecutive true steps)."""
    mask = np.asarray(mask, bool)
    if not mask.any():
        return
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    kw = {"color": "0.85", "lw": 0, "zorder": 0, **kw}
    for a, b in zip(edges[0::2], edges[1::2]):
        ax.axvspan(t[a] - dt, t[b - 1], **kw)
        kw.pop("label", None)


def alive_mask(traj: dict, i: int) -> np.ndarray:
    """Steps of episode i before termination (the terminating step included)."""
    done = traj["done"][i] > 0
    first = np.argmax(done) if done.any() else done.size
    m = np.zeros(done.size, bool)
    m[: first + 1] = True
    return m


def rms(x: np.ndarray) -> float | None:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x ** 2))) if x.size else None


def trial_keys(seed: int, n: int) -> jax.Array:
    """Key of trial i = fold_in(PRNGKey(seed), i), as mjx_jump.protocol."""
    from mjx_jump.protocol import trial_keys as tk
    return tk(seed, n)


def deg(x) -> float:
    return float(np.degrees(x))


LEG_NAMES = LEGS
PI = math.pi
