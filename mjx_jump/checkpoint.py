"""Orbax checkpoints of ARS training state (params, normaliser, RNG, iteration, config), atomic, last-M kept, and
loading a training run's policy for evaluation (`load_checkpoint`)."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from mjx_jump import policy
from mjx_jump.ars import ARSConfig, ARSState, init_state
from mjx_jump.config import ConfigError


class CheckpointMismatch(ValueError):
    """The checkpoint was written by a run with another configuration; nothing was restored or overwritten."""


class CheckpointCorrupt(RuntimeError):
    """A checkpoint directory is unreadable or its arrays fail their checksum; nothing was restored or
    overwritten. Policy: refuse (never fall back silently); the message names the directory, the earlier
    checkpoints, and how to resume from the previous one (move the broken one aside)."""


def make_manager(directory: str, every: int = 10, keep: int = 3) -> ocp.CheckpointManager:
    """Checkpoints under `directory`/<iteration>/{state,config}: one every `every` iterations (see `save`), the
    last `keep` kept. Orbax writes each into a temporary directory and renames it when complete (atomic)."""
    if every < 1 or keep < 1:
        raise ValueError(f"checkpoint every = {every}, keep = {keep}: both must be >= 1")
    opts = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False,
                                        should_save_fn=lambda step, last: step % every == 0)
    return ocp.CheckpointManager(os.path.abspath(directory), options=opts)


def _to_tree(state: ARSState) -> dict:
    n = state.normalizer
    return {"params": state.params, "normalizer": {"count": n.count, "mean": n.mean, "m2": n.m2},
            "key": state.key, "iteration": state.iteration}


def _from_tree(t: dict) -> ARSState:
    n = t["normalizer"]
    return ARSState(params=t["params"], normalizer=policy.Normalizer(n["count"], n["mean"], n["m2"]),
                    key=t["key"], iteration=t["iteration"])


def _signature(state: ARSState, config: dict) -> dict:
    """The config as JSON plus the state's leaf shapes/dtypes (so a structurally different state never loads)."""
    shapes = {jax.tree_util.keystr(p): [list(np.shape(x)), str(np.asarray(x).dtype)]
              for p, x in jax.tree_util.tree_leaves_with_path(_to_tree(state))}
    return json.loads(json.dumps({"config": config, "state_shapes": shapes}))


def _digest(tree: dict) -> str:
    """SHA-256 over every leaf's path, dtype, shape and bytes (stored with the checkpoint, checked on restore)."""
    h = hashlib.sha256()
    for p, x in jax.tree_util.tree_leaves_with_path(tree):
        x = np.ascontiguousarray(np.asarray(x))
        h.update(f"{jax.tree_util.keystr(p)}|{x.dtype}|{x.shape}|".encode())
        h.update(x.tobytes())
    return h.hexdigest()


def _diff(saved, now, prefix="") -> list[str]:
    if isinstance(saved, dict) and isinstance(now, dict):
        out = []
        for k in sorted(set(saved) | set(now), key=str):
            name = f"{prefix}.{k}" if prefix else str(k)
            if k not in saved:
                out.append(f"{name}: not in the checkpoint, now {now[k]!r}")
            elif k not in now:
                out.append(f"{name}: checkpoint has {saved[k]!r}, now absent")
            else:
                out += _diff(saved[k], now[k], name)
        return out
    return [] if saved == now else [f"{prefix}: checkpoint has {saved!r}, now {now!r}"]


def save(mngr: ocp.CheckpointManager, state: ARSState, config: dict, force: bool = False) -> bool:
    """Save `state` under its iteration number if due (iteration % every == 0) or `force`; returns whether it
    saved. `config` (JSON-serialisable) is stored beside the arrays."""
    step = int(state.iteration)
    if step in mngr.all_steps():
        return False
    tree = jax.tree.map(np.asarray, _to_tree(state))
    meta = {**_signature(state, config), "state_sha256": _digest(tree)}
    saved = mngr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(tree),
                                                    config=ocp.args.JsonSave(meta)),
                      force=force)
    mngr.wait_until_finished()
    return bool(saved)


def latest_step(mngr: ocp.CheckpointManager) -> int | None:
    return mngr.latest_step()


def _corrupt(mngr: ocp.CheckpointManager, step: int, why: str) -> CheckpointCorrupt:
    d = os.path.join(str(mngr.directory), str(step))
    earlier = [s for s in mngr.all_steps() if s < step]
    hint = (f"to resume from the previous checkpoint (iteration {earlier[-1]}), move the broken one aside: "
            f"mv {d} {d}.corrupt" if earlier else "there is no earlier checkpoint: start a new --out")
    return CheckpointCorrupt(f"checkpoint {d} is corrupt or unreadable ({why}); nothing was restored or "
                             f"overwritten. Earlier checkpoints: {earlier or 'none'}; {hint}")


def _read_meta(mngr: ocp.CheckpointManager, step: int | None) -> tuple[int, dict]:
    step = mngr.latest_step() if step is None else step
    if step is None:
        raise FileNotFoundError(f"no checkpoint in {mngr.directory}")
    if step not in mngr.all_steps():
        raise FileNotFoundError(f"no checkpoint {step} in {mngr.directory} (there are {mngr.all_steps()})")
    try:
        meta = mngr.restore(step, args=ocp.args.Composite(config=ocp.args.JsonRestore()))["config"]
        if not (isinstance(meta, dict) and isinstance(meta.get("config"), dict) and "state_shapes" in meta):
            raise ValueError("its config item lacks 'config' / 'state_shapes'")
    except Exception as e:  # orbax / tensorstore / json raise many types; all mean the same here
        raise _corrupt(mngr, step, f"config: {type(e).__name__}: {str(e)[:300]}") from e
    return step, meta


def saved_config(mngr: ocp.CheckpointManager, step: int | None = None) -> dict:
    """The config stored with checkpoint `step` (default: the latest)."""
    return _read_meta(mngr, step)[1]["config"]


def restore(mngr: ocp.CheckpointManager, like: ARSState, config: dict, step: int | None = None,
            normalize: Callable[[dict], dict] | None = None) -> ARSState:
    """Restore checkpoint `step` (default: the latest) into the structure of `like`, after checking that it was
    saved with the same `config` and state shapes (the stored config read through `normalize` first, if given:
    the caller's way to bring a record an older version wrote up to date); raises CheckpointMismatch (naming every
    differing field)
    otherwise, and CheckpointCorrupt if the checkpoint cannot be read or its arrays fail the SHA-256 stored
    with them (checkpoints written before the checksum existed are read unchecked). Reads only. Incomplete
    saves (orbax's `<step>.orbax-checkpoint-tmp*` directories, left by a kill mid-save) are not checkpoints:
    the latest complete one is used, and orbax replaces the temporary directory when that step is saved again."""
    step, saved = _read_meta(mngr, step)
    digest = saved.pop("state_sha256", None)
    if normalize is not None:
        saved["config"] = normalize(saved["config"])
    diffs = _diff(saved, _signature(like, config))
    if diffs:
        raise CheckpointMismatch(f"checkpoint {mngr.directory}/{step} was written with another configuration "
                                 f"(nothing restored or overwritten):\n  " + "\n  ".join(diffs))
    target = jax.tree.map(np.asarray, _to_tree(like))
    try:
        out = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(target)))["state"]
        out = jax.tree.map(lambda x, t: np.asarray(x, t.dtype), out, target)
    except Exception as e:
        raise _corrupt(mngr, step, f"state: {type(e).__name__}: {str(e)[:300]}") from e
    if digest is not None and _digest(out) != digest:
        raise _corrupt(mngr, step, "state arrays do not match the SHA-256 saved with them")
    return _from_tree(jax.tree.map(jax.numpy.asarray, out))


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
    ck = checkpoint_dir(path)
    steps = sorted(int(s) for s in os.listdir(ck) if s.isdigit() and os.path.isdir(os.path.join(ck, s)))
    if not steps:
        raise ConfigError(f"--checkpoint {path!r}: no checkpoints in {ck}")
    if step is not None and step not in steps:
        raise ConfigError(f"--step {step}: not among the checkpoints of {ck}; allowed: {steps}")
    mngr = make_manager(ck, every=1, keep=max(len(steps), 1) + 1000)
    step = steps[-1] if step is None else step
    try:
        saved = saved_config(mngr, step)
    except (OSError, ValueError, RuntimeError) as e:  # unreadable / corrupt (checkpoint.CheckpointCorrupt)
        raise ConfigError(f"--checkpoint {path!r}: cannot read step {step}: {e}") from e
    for k in ("obs_size", "act_size", "param_count", "env", "preset"):
        if k not in saved:
            raise ConfigError(f"--checkpoint {path!r}: stored config of step {step} lacks {k!r} (not written by "
                              f"python -m mjx_jump.train?)")
    hidden = int(saved.get("hidden", policy.HIDDEN))
    like = init_state(ARSConfig(), jnp.zeros(int(saved["param_count"]), jnp.float32), int(saved["obs_size"]))
    try:
        state = restore(mngr, like, saved, step)  # checks the stored leaf shapes (and checksum)
    except (OSError, ValueError, RuntimeError) as e:
        raise ConfigError(f"--checkpoint {path!r}: cannot restore step {step}: {e}") from e
    if policy.param_count(int(saved["obs_size"]), int(saved["act_size"]), hidden) != state.params.shape[-1]:
        raise ConfigError(f"--checkpoint {path!r}: {state.params.shape[-1]} parameters do not form an MLP "
                          f"{saved['obs_size']}-{hidden}-{saved['act_size']}")
    return LoadedCheckpoint(ck, step, {**saved, "hidden": hidden}, state.params, state.normalizer)
