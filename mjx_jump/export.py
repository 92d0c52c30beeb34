"""Versioned, self-contained policy file (`.npz`: MLP weights, observation normaliser, JSON header); NumPy loader;
and the deployment bundle (policy + controller config + model hash) that mjx_jump.deploy runs."""
from __future__ import annotations

# The loader half of this module (load_policy, ExportedPolicy) uses only the standard library and NumPy, so a
# copy of this one file runs an exported policy without JAX or the training code. The exporter half imports
# mjx_jump lazily.
#
# File layout (format FORMAT, version VERSION), one `.npz` (np.savez, no pickles):
#   header  uint8   UTF-8 JSON: format, version, obs_size, act_size, hidden, activation, obs_names,
#                   action_names, normalizer {count, std_min, clip}, action {clip, scale, meaning}, env_config
#                   (the training env's config), training (preset, seed, iteration, ars config, source, ...)
#   w1 (D, H), b1 (H,), w2 (H, A), b2 (A,)   float32: action = tanh(z @ w1 + b1) @ w2 + b2
#   obs_mean (D,), obs_std (D,)              float32: z = clip((obs - mean) / max(std, std_min), -clip, clip)
#                                            (z = obs while normalizer.count == 0, as in training)
# The action is what the env receives: unclipped; the env clips it to [-1, 1] and scales it (`residual`).

import argparse
import json
import os
import sys

import numpy as np

FORMAT = "mjx_jump.policy"
VERSION = 1
ARRAYS = ("w1", "b1", "w2", "b2", "obs_mean", "obs_std")

_LEGS = ("FR", "FL", "RR", "RL")
ACTION_NAMES = {"stance": ("acc_x", "acc_y", "acc_z", "yaw_acc", "roll", "pitch"),
                "e2e": tuple(f"{leg}_{j}" for leg in _LEGS for j in ("hip", "thigh", "calf"))}


class PolicyFormatError(ValueError):
    """The file is not an exported policy this loader can read (format, version or contents)."""


# ----------------------------------------------------------------------------------------------- loader
class ExportedPolicy:
    """A loaded policy: `policy(obs)` -> action, for obs (..., D) (any float dtype; computed in float32)."""

    def __init__(self, header: dict, arrays: dict):
        self.header = header
        self.obs_size, self.act_size, self.hidden = header["obs_size"], header["act_size"], header["hidden"]
        self.w1, self.b1, self.w2, self.b2 = (arrays[k] for k in ("w1", "b1", "w2", "b2"))
        self.obs_mean, self.obs_std = arrays["obs_mean"], arrays["obs_std"]
        norm = header["normalizer"]
        self.normalized = norm["count"] > 0
        self._scale = np.maximum(self.obs_std, np.float32(norm["std_min"])).astype(np.float32)
        self._clip = np.float32(norm["clip"])
        act = header["action"]
        self._act_clip = np.float32(act["clip"])
        self._act_scale = np.asarray(act["scale"], np.float32)

    @property
    def env_config(self) -> dict:
        return self.header["env_config"]

    def normalize(self, obs):
        obs = np.asarray(obs, np.float32)
        if obs.shape[-1:] != (self.obs_size,):
            raise ValueError(f"observation has shape {obs.shape}; this policy takes (..., {self.obs_size}) "
                             f"({', '.join(self.header['obs_names'])})")
        if not self.normalized:
            return obs
        return np.clip((obs - self.obs_mean) / self._scale, -self._clip, self._clip)

    def __call__(self, obs):
        """Action (..., A), float32, unclipped (exactly what training fed the env)."""
        h = np.tanh(self.normalize(obs) @ self.w1 + self.b1)
        return (h @ self.w2 + self.b2).astype(np.float32)

    def residual(self, obs):
        """The physical command the env derives from the action: clip to +-1, times the action scale."""
        return np.clip(self(obs), -self._act_clip, self._act_clip) * self._act_scale

    def __repr__(self):
        t = self.header.get("training", {})
        return (f"ExportedPolicy({FORMAT} v{self.header['version']}: MLP {self.obs_size}-{self.hidden}-"
                f"{self.act_size} {self.header['activation']}, preset {t.get('preset')!r}, "
                f"iteration {t.get('iteration')})")


def _require(cond, path, msg):
    if not cond:
        raise PolicyFormatError(f"{path}: {msg}")


def load_policy(path: str) -> ExportedPolicy:
    """Read and validate an exported policy file; raises PolicyFormatError naming what is wrong."""
    try:
        with np.load(path, allow_pickle=False) as z:
            files = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as e:
        if isinstance(e, FileNotFoundError):
            raise
        raise PolicyFormatError(f"{path}: not a readable .npz policy file ({type(e).__name__}: {e})") from e
    _require("header" in files, path, f"no 'header' entry: not a {FORMAT} file (entries: {sorted(files)})")
    try:
        header = json.loads(files.pop("header").tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PolicyFormatError(f"{path}: the header is not valid UTF-8 JSON ({e})") from e
    _require(isinstance(header, dict) and header.get("format") == FORMAT, path,
             f"format {header.get('format') if isinstance(header, dict) else header!r} is not {FORMAT!r}")
    v = header.get("version")
    _require(isinstance(v, int) and not isinstance(v, bool), path, f"version {v!r} is not an integer")
    _require(v <= VERSION, path, f"{FORMAT} version {v} was written by a newer exporter; this loader reads "
                                 f"versions <= {VERSION} (update export.py)")
    _require(v >= 1, path, f"{FORMAT} version {v} does not exist (versions 1..{VERSION})")
    for k in ("obs_size", "act_size", "hidden", "activation", "normalizer", "action", "obs_names",
              "action_names", "env_config", "training"):
        _require(k in header, path, f"header lacks {k!r}")
    _require(header["activation"] == "tanh", path, f"activation {header['activation']!r}: only 'tanh' is known")
    missing = [k for k in ARRAYS if k not in files]
    _require(not missing, path, f"missing arrays {missing}")
    D, H, A = header["obs_size"], header["hidden"], header["act_size"]
    want = {"w1": (D, H), "b1": (H,), "w2": (H, A), "b2": (A,), "obs_mean": (D,), "obs_std": (D,)}
    for k, shape in want.items():
        x = files[k]
        _require(x.shape == shape and x.dtype == np.float32, path,
                 f"array {k!r} is {x.dtype}{list(x.shape)}; expected float32{list(shape)} for an MLP {D}-{H}-{A}")
        _require(bool(np.all(np.isfinite(x))), path, f"array {k!r} has non-finite entries")
    _require(len(header["obs_names"]) == D and len(header["action_names"]) == A, path,
             "obs_names / action_names do not match obs_size / act_size")
    _require(len(header["action"]["scale"]) == A, path, "action.scale does not match act_size")
    return ExportedPolicy(header, files)


# --------------------------------------------------------------------------------------------- exporter
def export_policy(path: str, params, normalizer, env_cfg_dict: dict, meta: dict | None = None,
                  hidden: int | None = None) -> str:
    """Write the policy `params` (flat, as trained: an MLP of `hidden` units, None: policy.HIDDEN) with `normalizer`
    (policy.Normalizer) and the training env's config (`config.to_json(EnvConfig)`, as stored in checkpoints) to
    ONE file `path` (.npz; written to a temporary name, then renamed). `meta`: training info stored under
    header['training'] (JSON-serialisable). Returns `path`."""
    from mjx_jump import policy  # the exporter needs the training code; the loader above does not
    from mjx_jump.env import obs_layout

    obs_names = [name for _, names in obs_layout() for name in names]

    params = np.asarray(params, np.float32)
    mean = np.asarray(normalizer.mean, np.float32)
    D = mean.shape[-1]
    H = policy.HIDDEN if hidden is None else int(hidden)
    A = policy.act_size_of(params.shape[-1], D, H)
    tree = policy.unflatten(params, D, A, H)["params"]
    arrays = {"w1": tree["Dense_0"]["kernel"], "b1": tree["Dense_0"]["bias"],
              "w2": tree["Dense_1"]["kernel"], "b2": tree["Dense_1"]["bias"],
              "obs_mean": mean, "obs_std": np.asarray(normalizer.std, np.float32)}
    arrays = {k: np.ascontiguousarray(np.asarray(v, np.float32)) for k, v in arrays.items()}
    control = env_cfg_dict.get("control", "stance")
    if control == "e2e":
        action = {"clip": 1.0, "scale": [float(env_cfg_dict["e2e_scale"])] * A,
                  "meaning": "joint position offsets from the stand pose (rad) = clip(a, -1, 1) * scale"}
    else:
        action = {"clip": 1.0, "scale": [float(x) for x in env_cfg_dict["action_scale"]],
                  "meaning": ("residual added to the acceleration controller's [ax, ay, az, yaw_acc, roll, "
                              "pitch]" if env_cfg_dict.get("use_controller", True) else
                              "stance command [ax, ay, az, yaw_acc, roll, pitch]") + " = clip(a, -1, 1) * scale"}
    header = {"format": FORMAT, "version": VERSION, "obs_size": D, "act_size": A, "hidden": H,
              "activation": "tanh",
              "obs_names": obs_names if D == len(obs_names) else [f"obs_{i}" for i in range(D)],
              "action_names": list(ACTION_NAMES.get(control, ())) if len(ACTION_NAMES.get(control, ())) == A
              else [f"action_{i}" for i in range(A)],
              "normalizer": {"count": float(np.asarray(normalizer.count)), "std_min": policy.STD_MIN,
                             "clip": policy.CLIP},
              "action": action, "env_config": env_cfg_dict, "training": dict(meta or {})}
    blob = np.frombuffer(json.dumps(header, sort_keys=True).encode("utf-8"), np.uint8)
    path = os.fspath(path)
    if os.path.isdir(path):
        raise IsADirectoryError(f"{path!r} is a directory; give the policy file's name (e.g. policy.npz)")
    tmp = path + ".tmp.npz"
    try:
        np.savez(tmp, header=blob, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):  # a failed write leaves nothing behind
            os.remove(tmp)
    return path


def export_checkpoint(run_dir: str, out: str, step: int | None = None) -> str:
    """Export checkpoint `step` (default: the latest) of a training run (`run_dir` or its `checkpoints/`)."""
    import jax.numpy as jnp

    from mjx_jump import ars, checkpoint, policy

    ck = os.path.join(run_dir, "checkpoints")
    ck = ck if os.path.isdir(ck) else run_dir
    if not os.path.isdir(ck):
        raise FileNotFoundError(f"{run_dir}: no such run directory")
    mngr = checkpoint.make_manager(ck)
    cfg = checkpoint.saved_config(mngr, step)
    for k in ("obs_size", "param_count", "env"):
        if k not in cfg:
            raise ValueError(f"{ck}: the checkpoint's config has no {k!r}; not a mjx_jump.train checkpoint")
    like = ars.ARSState(params=jnp.zeros(cfg["param_count"], jnp.float32),
                        normalizer=policy.init_normalizer(cfg["obs_size"]), key=jnp.zeros(2, jnp.uint32),
                        iteration=jnp.zeros((), jnp.int32))
    state = checkpoint.restore(mngr, like, cfg, step)
    it = int(state.iteration)
    meta = {"preset": cfg.get("preset"), "seed": (cfg.get("ars") or {}).get("seed"), "iteration": it,
            "ars": cfg.get("ars"), "source": os.path.join(os.path.abspath(ck), str(it))}
    return export_policy(out, state.params, state.normalizer, cfg["env"], meta, cfg.get("hidden", policy.HIDDEN))


# ------------------------------------------------------------------------------------------- deployment bundle
# A directory (format BUNDLE_FORMAT, version BUNDLE_VERSION):
#   bundle.json        format, version, env_config (the controller's whole config, config.to_json), config_sha256,
#                      model {sha256 (model_sha256), scene, nq, nv, nu}, policy (null: the controller alone) {file,
#                      state_file, hidden, obs_size, act_size, sha256 of both files}, source, created, versions
#   policy.npz         the exported policy (export_policy's format: readable with NumPy alone)
#   policy_state.npz   params (flat), norm_count, norm_mean, norm_m2: the arrays policy.apply takes, bit for bit
# Every mismatch is refused by load_bundle with BundleError, one line naming the file and what differs.

BUNDLE_FORMAT = "mjx_jump.deploy_bundle"
BUNDLE_VERSION = 1
BUNDLE_FILE = "bundle.json"

# The MjModel fields that define the dynamics and sensors the controller's internal model assumes (not names or
# file paths: a copy of the MJCF elsewhere hashes the same; a changed mass, joint, geom or option does not).
_MODEL_FIELDS = ("nq", "nv", "nu", "nbody", "njnt", "ngeom", "nsensor", "nsensordata", "body_parentid", "body_pos",
                 "body_quat", "body_ipos", "body_iquat", "body_mass", "body_inertia", "jnt_type", "jnt_qposadr",
                 "jnt_dofadr", "jnt_pos", "jnt_axis", "jnt_range", "dof_damping", "dof_armature",
                 "dof_frictionloss", "geom_type", "geom_bodyid", "geom_size", "geom_pos", "geom_quat",
                 "actuator_trnid", "actuator_gear", "actuator_ctrlrange", "sensor_type", "sensor_objid",
                 "sensor_adr", "sensor_dim", "site_pos", "site_quat", "site_bodyid", "pair_friction")


class BundleError(ValueError):
    """A deployment bundle that cannot be used here (format, version, files, config or model mismatch)."""


def model_sha256(m) -> str:
    """SHA-256 of a mujoco.MjModel's dynamics (_MODEL_FIELDS, and the timestep, gravity and solver options)."""
    import hashlib

    h = hashlib.sha256()
    for k in _MODEL_FIELDS:
        x = np.ascontiguousarray(np.asarray(getattr(m, k)))
        h.update(f"{k}|{x.dtype.str}|{x.shape}|".encode())
        h.update(x.tobytes())
    o = m.opt
    h.update(repr((float(o.timestep), tuple(float(g) for g in o.gravity), int(o.integrator), int(o.cone),
                   int(o.solver), int(o.iterations), int(o.ls_iterations))).encode())
    return h.hexdigest()


def _file_sha256(path: str) -> str:
    import hashlib

    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _config_sha256(env_config: dict) -> str:
    import hashlib

    return hashlib.sha256(json.dumps(env_config, sort_keys=True).encode("utf-8")).hexdigest()


def export_bundle(out: str, env_cfg, params=None, normalizer=None, hidden: int | None = None,
                  source: dict | None = None) -> str:
    """Write a deployment bundle directory `out` for the controller of `env_cfg` (config.EnvConfig) with the policy
    `params` (flat) and `normalizer` (None: the controller alone). Written beside `out` and renamed (a failed
    write leaves nothing). Returns `out`."""
    import shutil
    import tempfile
    import time

    import jax

    from mjx_jump import policy, robot
    from mjx_jump.config import to_json

    out = os.path.abspath(os.fspath(out))
    if os.path.exists(out) and not (os.path.isdir(out) and os.path.isfile(os.path.join(out, BUNDLE_FILE))):
        raise BundleError(f"{out}: exists and is not a deployment bundle; refusing to overwrite it")
    if env_cfg.gait.touchdown_reset:
        from mjx_jump.deploy.step import nominal

        nominal(env_cfg)  # refuses what a robot cannot run, naming the field
    env_json = to_json(env_cfg.validate())
    m = robot.load_mj_model(env_cfg.stack.sim)
    header = {"format": BUNDLE_FORMAT, "version": BUNDLE_VERSION, "env_config": env_json,
              "config_sha256": _config_sha256(env_json),
              "model": {"sha256": model_sha256(m), "scene": env_json["stack"]["sim"]["scene"], "nq": int(m.nq),
                        "nv": int(m.nv), "nu": int(m.nu)},
              "policy": None, "source": dict(source or {}), "created": time.strftime("%Y-%m-%d %H:%M:%S"),
              "versions": {"jax": jax.__version__, "mujoco": __import__("mujoco").__version__}}
    tmp = tempfile.mkdtemp(prefix=".bundle_tmp_", dir=os.path.dirname(out))
    try:
        if params is not None:
            hidden = policy.HIDDEN if hidden is None else int(hidden)
            params = np.asarray(params, np.float32)
            if normalizer is None:
                from mjx_jump.env import OBS_SIZE

                normalizer = policy.init_normalizer(OBS_SIZE)
            export_policy(os.path.join(tmp, "policy.npz"), params, normalizer, env_json, source, hidden)
            np.savez(os.path.join(tmp, "policy_state.npz"), params=params,
                     norm_count=np.asarray(normalizer.count, np.float32),
                     norm_mean=np.asarray(normalizer.mean, np.float32), norm_m2=np.asarray(normalizer.m2, np.float32))
            D = int(np.asarray(normalizer.mean).shape[-1])
            header["policy"] = {"file": "policy.npz", "state_file": "policy_state.npz", "hidden": hidden,
                                "obs_size": D, "act_size": policy.act_size_of(params.shape[-1], D, hidden),
                                "sha256": {f: _file_sha256(os.path.join(tmp, f))
                                           for f in ("policy.npz", "policy_state.npz")}}
        with open(os.path.join(tmp, BUNDLE_FILE), "w") as f:
            json.dump(header, f, indent=1, sort_keys=True)
        if os.path.isdir(out):
            shutil.rmtree(out)
        os.replace(tmp, out)
    finally:
        if os.path.isdir(tmp):
            shutil.rmtree(tmp)
    return out


def export_bundle_from_checkpoint(run_dir: str, out: str, step: int | None = None) -> str:
    """A deployment bundle of checkpoint `step` (default: the latest) of a training run, in the run's env config."""
    from mjx_jump.checkpoint import load_checkpoint
    from mjx_jump.config import from_json

    ck = load_checkpoint(run_dir, step)
    cfg = from_json(ck.config["env"])
    source = {"checkpoint": ck.directory, "step": ck.step, "preset": ck.config.get("preset")}
    return export_bundle(out, cfg, ck.params, ck.normalizer, ck.config["hidden"], source)


def read_bundle(path: str) -> dict:
    """The bundle's header after checking its format, version, files and config hash (not yet the model: see
    load_bundle). Raises BundleError (one line) or FileNotFoundError."""
    path = os.fspath(path)
    hp = os.path.join(path, BUNDLE_FILE)
    if not os.path.isdir(path):
        raise FileNotFoundError(f"--bundle {path!r}: no such directory (make one with python -m mjx_jump.deploy "
                                f"bundle --checkpoint RUN --out {path})")
    if not os.path.isfile(hp):
        raise BundleError(f"{path}: no {BUNDLE_FILE}: not a deployment bundle")
    try:
        with open(hp) as f:
            h = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise BundleError(f"{hp}: not readable JSON ({e})") from None
    if not isinstance(h, dict) or h.get("format") != BUNDLE_FORMAT:
        raise BundleError(f"{hp}: format {h.get('format') if isinstance(h, dict) else h!r} is not {BUNDLE_FORMAT!r}")
    v = h.get("version")
    if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= BUNDLE_VERSION:
        raise BundleError(f"{hp}: bundle version {v!r}; this deploy reads versions 1..{BUNDLE_VERSION}")
    for k in ("env_config", "config_sha256", "model", "policy"):
        if k not in h:
            raise BundleError(f"{hp}: lacks {k!r}")
    if _config_sha256(h["env_config"]) != h["config_sha256"]:
        raise BundleError(f"{hp}: env_config does not match its config_sha256 (edited by hand?); re-make the bundle")
    pol = h["policy"]
    if pol is not None:
        for f in (pol["file"], pol["state_file"]):
            fp = os.path.join(path, f)
            if not os.path.isfile(fp):
                raise BundleError(f"{path}: {f} is missing")
            if _file_sha256(fp) != pol["sha256"][f]:
                raise BundleError(f"{fp}: contents do not match the bundle's sha256; re-make the bundle")
    return h


def load_bundle(path: str, model_sha: str | None = None):
    """(EnvConfig, policy params or None, policy.Normalizer or None, hidden, header) of a bundle, after
    read_bundle's checks and the model check: the model its config names (SimConfig.scene on this machine), and
    `model_sha` if given (the robot's own, e.g. a plant's model_sha256), must hash to the bundle's model sha256.
    Raises BundleError (one line) on any mismatch."""
    import jax.numpy as jnp

    from mjx_jump import policy, robot
    from mjx_jump.config import ConfigError, from_json

    h = read_bundle(path)
    try:
        cfg = from_json(h["env_config"]).validate()
    except ConfigError as e:
        raise BundleError(f"{path}: its config does not load here ({e})") from None
    want = h["model"]["sha256"]
    got = model_sha256(robot.load_mj_model(cfg.stack.sim))
    if got != want:
        raise BundleError(f"{path}: made for model {want[:12]}, but {cfg.stack.sim.scene} here is model {got[:12]}; "
                          f"re-make the bundle for this model")
    if model_sha is not None and model_sha != want:
        raise BundleError(f"{path}: made for model {want[:12]}, but the robot reports model {model_sha[:12]}")
    pol = h["policy"]
    if pol is None:
        return cfg, None, None, policy.HIDDEN, h
    with np.load(os.path.join(path, pol["state_file"]), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    from mjx_jump.accel import ACTION_SIZE
    from mjx_jump.env import OBS_SIZE

    obs_size, act_size = OBS_SIZE, 12 if cfg.control == "e2e" else ACTION_SIZE
    if (pol["obs_size"], pol["act_size"]) != (obs_size, act_size):
        raise BundleError(f"{path}: its policy takes {pol['obs_size']} observations and gives {pol['act_size']} "
                          f"actions; its controller ({cfg.control}) has {obs_size} and {act_size}")
    params = jnp.asarray(arrays["params"], jnp.float32)
    if params.shape != (policy.param_count(obs_size, act_size, pol["hidden"]),):
        raise BundleError(f"{path}: {params.shape} parameters do not form an MLP {obs_size}-{pol['hidden']}-"
                          f"{act_size}")
    norm = policy.Normalizer(jnp.asarray(arrays["norm_count"]), jnp.asarray(arrays["norm_mean"]),
                             jnp.asarray(arrays["norm_m2"]))
    return cfg, params, norm, int(pol["hidden"]), h


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m mjx_jump.export",
                                description="Export a trained policy to one self-contained file (load it with "
                                            "export.load_policy: NumPy only).")
    p.add_argument("--checkpoint", required=True, metavar="RUN_DIR", help="training run directory (--out of "
                   "mjx_jump.train) or its checkpoints/ directory")
    p.add_argument("--out", required=True, help="policy file to write (.npz)")
    p.add_argument("--step", type=int, default=None, help="checkpoint iteration (default: the latest)")
    args = p.parse_args(argv)
    from mjx_jump import cli
    from mjx_jump.config import ConfigError

    try:
        cli.writable_file(args.out, "--out")
    except ConfigError as e:
        p.error(str(e))
    try:
        path = export_checkpoint(args.checkpoint, args.out, args.step)
    except (OSError, ValueError, RuntimeError) as e:
        sys.exit(f"error: {e}")
    print(load_policy(path), "->", path)
    return path


if __name__ == "__main__":
    from mjx_jump import cli
    cli.run_main("export", main)
