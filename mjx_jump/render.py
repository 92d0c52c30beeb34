"""Offscreen rendering of Go1 rollouts to MP4/GIF with MuJoCo's renderer."""
from __future__ import annotations

import contextlib
import importlib
import importlib.util
import os
import subprocess
import sys
import warnings

import mujoco
import numpy as np

from mjx_jump import cli
from mjx_jump.config import ConfigError

# GL backends tried in order when MUJOCO_GL is unset: EGL (GPU machines; also Mesa's llvmpipe where libegl-mesa0 is
# installed), then OSMesa (CPU-only machines: apt-get install libosmesa6). The choice is stored in MUJOCO_GL.
BACKENDS = ("egl", "osmesa")
_GL_MODULES = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa", "glfw": "mujoco.glfw", "glx": "mujoco.glfw"}
INSTALL_HINT = ("install OSMesa (apt-get install -y --no-install-recommends libosmesa6) or Mesa EGL "
                "(apt-get install -y libegl1 libopengl0 libegl-mesa0 libgl1-mesa-dri); or set MUJOCO_GL=egl|osmesa")
_PROBE = ("import mujoco\nwith mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8) as r:\n"
          "    assert r.render().shape == (8, 8, 3)")
TRACK = dict(distance=1.4, azimuth=100.0, elevation=-28.0)  # free camera (m, deg): a side view, +x to the right
TRACK_LOOKAT_DZ = -0.05  # m: look a little below the trunk so that the legs are in the middle of the frame
TRACK_TAU = 0.15  # s, time constant of the zero-lag (forward-backward) low-pass on the camera's lookat
MARKER_RGBA = ((1.0, 0.35, 0.1, 1.0), (0.1, 0.8, 0.25, 1.0), (0.2, 0.5, 1.0, 1.0), (1.0, 0.85, 0.1, 1.0))
MARKER_SIZE = (0.06, 0.003, 0.0)  # disc: radius, half-thickness (m)
GIF_MAX_FPS = 25  # GIFs keep every k-th frame so that they play at <= 25 fps (smaller files)


def _probe(backend: str) -> str | None:
    """None if a fresh Python process can render with MUJOCO_GL=backend, else the last line of its error."""
    env = {**os.environ, "MUJOCO_GL": backend}
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        with warnings.catch_warnings():  # JAX warns on any fork; fork+exec is safe
            warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
            p = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        return "timed out"
    return None if p.returncode == 0 else ((p.stderr.strip().splitlines() or ["exit %d" % p.returncode])[-1])


def gl_backend() -> str:
    """The GL backend: MUJOCO_GL if set, else the first of BACKENDS that renders (each probed in a child process,
    since a failed EGL start leaves PyOpenGL unusable for OSMesa). Sets os.environ["MUJOCO_GL"] to the choice.

    MuJoCo reads MUJOCO_GL once, at `import mujoco` (which `import mjx_jump` already did), so `_renderer` hands the
    chosen backend's GLContext to mujoco.Renderer itself. On CPU machines this is OSMesa (or EGL on Mesa's
    llvmpipe), on GPU machines EGL.
    """
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"].lower().strip()
    errors = {}
    for b in BACKENDS:
        if (errors.setdefault(b, _probe(b))) is None:
            os.environ["MUJOCO_GL"] = b
            return b
    tried = "; ".join(f"MUJOCO_GL={b}: {e}" for b, e in errors.items())
    raise RuntimeError(f"no offscreen OpenGL backend works (tried {tried}); {INSTALL_HINT}")


@contextlib.contextmanager
def _renderer(model: mujoco.MjModel, height: int, width: int):
    """mujoco.Renderer on the gl_backend() context: mujoco's module-level GLContext class is swapped for the
    chosen one only while the renderer is constructed (the renderer keeps its context), then restored."""
    backend = gl_backend()
    gl = sys.modules[mujoco.Renderer.__module__].gl_context
    old = getattr(gl, "GLContext", None)
    try:
        gl.GLContext = importlib.import_module(_GL_MODULES.get(backend, "mujoco.glfw")).GLContext
        r = mujoco.Renderer(model, height, width)
    except ValueError:
        raise  # size larger than the model's offscreen buffer: mujoco's message says what to change
    except Exception as e:  # noqa: BLE001 (GL start-up fails with many exception types)
        raise RuntimeError(f"offscreen rendering with MUJOCO_GL={backend} failed ({e!r}); {INSTALL_HINT}") from e
    finally:
        gl.GLContext = old
    try:
        yield r
    finally:
        r.close()


def frame_indices(n_steps: int, fps: float, dt: float) -> np.ndarray:
    """Indices of the states shown at `fps` frames per second from `n_steps` states `dt` apart (first is 0)."""
    if not 0 < fps <= 1.0 / dt + 1e-9:
        raise ValueError(f"fps={fps} must be in (0, 1/dt = {1.0 / dt:g}]")
    n = int(np.floor((n_steps - 1) * dt * fps + 1e-9)) + 1
    return np.minimum(np.round(np.arange(n) / (fps * dt)).astype(int), n_steps - 1)


def smooth_track(pos: np.ndarray, frame_dt: float, tau: float = TRACK_TAU) -> np.ndarray:
    """Zero-lag low-pass of a (F, 3) trajectory: exponential smoothing run forwards, then backwards."""
    a = 1.0 - np.exp(-frame_dt / tau) if tau > 0 else 1.0
    out = np.array(pos, np.float64)
    for _ in range(2):  # forwards, then backwards over the reversed array
        for k in range(1, len(out)):
            out[k] = out[k - 1] + a * (out[k] - out[k - 1])
        out = out[::-1]
    return np.ascontiguousarray(out)


def _add_markers(scene: mujoco.MjvScene, target: np.ndarray) -> None:
    for j, p in enumerate(target):
        if scene.ngeom >= scene.maxgeom:
            raise RuntimeError(f"scene full ({scene.maxgeom} geoms): cannot draw {len(target)} markers")
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], int(mujoco.mjtGeom.mjGEOM_CYLINDER), np.array(MARKER_SIZE),
                            p + np.array([0.0, 0.0, MARKER_SIZE[1]]), np.eye(3).ravel(),
                            np.array(MARKER_RGBA[j % len(MARKER_RGBA)], np.float32))
        scene.ngeom += 1


def render_frames(mj_model: mujoco.MjModel, qpos, *, width: int = 480, height: int = 360, camera: str = "track",
                  fps: float = 50, dt: float = 0.002, target=None) -> np.ndarray:
    """(F, H, W, 3) uint8 frames of the (T, nq) states `qpos` (`dt` apart), shown at `fps`.

    camera: "track" (free camera following the smoothed trunk position at TRACK distance/azimuth/elevation),
    "fixed" (the same camera held on the first frame's trunk position) or the name of a camera in the model.
    target: optional (K, 3) points (e.g. landing points, z=0 on the floor) drawn as coloured discs.
    """
    qpos = np.asarray(qpos, np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != mj_model.nq or len(qpos) == 0:
        raise ValueError(f"qpos must be (T, {mj_model.nq}) with T >= 1, got {qpos.shape}")
    target = None if target is None else np.asarray(target, np.float64).reshape(-1, 3)
    idx = frame_indices(len(qpos), fps, dt)
    cam = mujoco.MjvCamera()
    if camera in ("track", "fixed"):
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.distance, cam.azimuth, cam.elevation = TRACK["distance"], TRACK["azimuth"], TRACK["elevation"]
        lookat = smooth_track(qpos[idx, :3], 1.0 / fps) if camera == "track" else np.tile(qpos[0, :3], (len(idx), 1))
        lookat[:, 2] += TRACK_LOOKAT_DZ
    else:
        cam.type, cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, mujoco.mj_name2id(
            mj_model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam.fixedcamid < 0:
            raise ValueError(f"camera {camera!r}: use 'track', 'fixed' or one of the model's cameras")
    d = mujoco.MjData(mj_model)
    frames = np.empty((len(idx), height, width, 3), np.uint8)
    with _renderer(mj_model, height, width) as r:
        for k, i in enumerate(idx):
            d.qpos[:] = qpos[i]
            mujoco.mj_forward(mj_model, d)
            if cam.type == mujoco.mjtCamera.mjCAMERA_FREE:
                cam.lookat[:] = lookat[k]
            r.update_scene(d, cam)
            if target is not None:
                _add_markers(r.scene, target)
            r.render(out=frames[k])
    return frames


def save_video(frames, path: str, fps: float) -> str:
    """Write (F, H, W, 3) uint8 frames to `path` and return it.

    .gif: Pillow, one shared 128-colour palette, no dithering, every k-th frame so that it plays at <= GIF_MAX_FPS;
    Pillow merges identical consecutive frames (adding their durations). .mp4: H.264 via imageio-ffmpeg (bundles
    an ffmpeg binary); odd sizes lose a pixel row/column (yuv420p).
    """
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be a non-empty (F, H, W, 3) uint8 array, got {frames.dtype} {frames.shape}")
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".gif", ".mp4"):
        raise ValueError(f"{path!r}: unsupported extension {ext!r} (use .gif or .mp4)")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    if ext == ".gif":
        from PIL import Image
        skip = max(1, int(np.ceil(fps / GIF_MAX_FPS - 1e-9)))
        frames = frames[::skip]
        sample = np.concatenate(frames[:: max(1, len(frames) // 8)][:8], axis=0)
        palette = Image.fromarray(sample).quantize(colors=128, method=Image.Quantize.MEDIANCUT)
        imgs = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
        imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(round(1000.0 * skip / fps)), loop=0)
        return path
    try:
        import imageio_ffmpeg
    except ImportError as e:
        raise RuntimeError("MP4 output needs the imageio-ffmpeg package (pip install 'imageio-ffmpeg>=0.5,<1'); "
                           "or write a .gif") from e
    h, w = frames.shape[1] // 2 * 2, frames.shape[2] // 2 * 2  # yuv420p needs even sizes
    writer = imageio_ffmpeg.write_frames(path, (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                         macro_block_size=2, ffmpeg_log_level="error")
    with warnings.catch_warnings():  # ffmpeg starts here (fork+exec): JAX's fork warning does not apply
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f[:h, :w]))
    writer.close()
    return path


def render_rollout(mj_model: mujoco.MjModel, qpos, path: str, **kw) -> str:
    """Render the (T, nq) 500 Hz states `qpos` and save them to `path`; `kw` as render_frames (fps included)."""
    return save_video(render_frames(mj_model, qpos, **kw), path, kw.get("fps", 50))


def stack_rollout(mode: str = "stand", steps: int = 1000, stack=None):
    """(mj_model, (steps + 1, 19) qpos) of one Go1 on CPU under Stack standing ("stand") or tracking a 1 Hz
    +-3 cm / +-0.1 rad pitch sine ("sine"), all four feet in stance; the first row is the initial state."""
    import jax
    import jax.numpy as jnp

    from mjx_jump.rollout import SineCommand
    from mjx_jump.stack import Stack

    if mode not in ("stand", "sine"):
        raise ValueError(f"mode {mode!r}: use 'stand' or 'sine'")
    stack = stack or Stack()
    amp = (0.03, 0.1) if mode == "sine" else (0.0, 0.0)
    cmd = SineCommand.stand(0.27, amp_pos=(0.0, 0.0, amp[0]), amp_rpy=(0.0, amp[1], 0.0), freq_hz=1.0)
    contact, zeros = jnp.ones(4), jnp.zeros((4, 3))

    def body(s, _):
        s, _ = stack.step(s, cmd(s.step * stack.dt), zeros, zeros, contact)
        return s, s.data.qpos

    @jax.jit  # init inside the jit too: run eagerly, mjx.make_data/forward take ~30 s of op-by-op dispatch on CPU
    def run(qpos0):
        state = stack.init(qpos0)
        return jnp.concatenate([state.data.qpos[None], jax.lax.scan(body, state, None, length=steps)[1]])

    return stack.mj_model, np.asarray(run(jnp.asarray(stack.stand_qpos())))


def env_rollout(preset: str, seed: int = 0, steps: int | None = None):
    """(mj_model, qpos (T+1, 19), landing targets (J, 3)) of one zero-action episode of a jumping-env preset."""
    import jax
    import jax.numpy as jnp

    from mjx_jump.rollout import episode, zero_actor
    from mjx_jump.env import make_env

    env = make_env(preset)
    steps = env.episode_steps if steps is None else steps

    def run(key):  # the state before every step, then the final one; the target after every step
        s, _, (qpos, targets) = episode(env, zero_actor(env), key, length=steps,
                                        collect=lambda t: (t.state.stack.data.qpos, t.next.info.target))
        return jnp.concatenate([qpos, s.stack.data.qpos[None]]), targets

    qpos, targets = jax.jit(run)(jax.random.PRNGKey(seed))
    qpos, targets = np.asarray(qpos), np.asarray(targets)
    n_cycle = int(round((env.cfg.gait.stance + env.cfg.gait.swing) / env.dt))
    marks = targets[::n_cycle][: env.n_jumps]  # the target recorded at the start of each jump
    return env.stack.mj_model, qpos, np.concatenate([marks[:, :2], np.zeros((len(marks), 1))], axis=1)


def check_args(a) -> None:
    """Every check of main's arguments that needs no simulation (raises ConfigError naming the flag): the output
    file and its extension, --steps, --fps, the frame size against the scene's offscreen buffer, --preset and
    --camera against the model that will be rendered."""
    from mjx_jump.config import ENV_PRESETS, StackConfig
    from mjx_jump.robot import load_mj_model

    out = cli.writable_file(a.out, "--out", (".gif", ".mp4"))
    if out.lower().endswith(".mp4") and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise ConfigError(f"--out {a.out!r}: MP4 output needs the imageio-ffmpeg package (pip install "
                          "'imageio-ffmpeg>=0.5,<1'); or write a .gif")
    if a.steps is not None and a.steps < 1:
        raise ConfigError(f"--steps {a.steps}: must be >= 1")
    if not 0 < a.fps <= 500:
        raise ConfigError(f"--fps {a.fps:g}: allowed range is (0, 500] (500 Hz states)")
    if a.preset is not None and a.preset not in ENV_PRESETS:
        raise ConfigError(f"--preset {a.preset!r}: allowed: {', '.join(ENV_PRESETS)}")
    sim = (ENV_PRESETS[a.preset].stack if a.preset is not None else StackConfig()).sim
    m = load_mj_model(sim)
    for flag, v, most in (("--width", a.width, m.vis.global_.offwidth), ("--height", a.height, m.vis.global_.offheight)):
        if not 1 <= v <= most:
            raise ConfigError(f"{flag} {v}: allowed range is [1, {most}] (the scene's offscreen buffer)")
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(m.ncam)]
    if a.camera not in ("track", "fixed", *names):
        raise ConfigError(f"--camera {a.camera!r}: use 'track', 'fixed'" + "".join(f", {n!r}" for n in names))


def main(argv=None):
    """Render a Go1 rollout (CPU) to a GIF or MP4. Now: the control stack standing or tracking a sine."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m mjx_jump.render", description=main.__doc__)
    p.add_argument("--out", required=True, help="output file, .gif (Pillow) or .mp4 (needs imageio-ffmpeg)")
    p.add_argument("--steps", type=int, default=None,
                   help="500 Hz control steps to simulate (default 1000 = 2 s; with --preset the whole episode)")
    p.add_argument("--fps", type=cli.finite_float, default=25,
                   help="video frame rate, <= 500 (the control rate); states are subsampled (default 25)")
    p.add_argument("--width", type=int, default=480, help="frame width, px (<= 640, the scene's buffer; default 480)")
    p.add_argument("--height", type=int, default=360, help="frame height, px (<= 480; default 360)")
    p.add_argument("--mode", choices=("stand", "sine"), default="stand",
                   help="stand: hold 0.27 m; sine: 1 Hz +-3 cm height and +-0.1 rad pitch sine (default stand)")
    p.add_argument("--camera", default="track", help="'track' (follow the trunk), 'fixed', or a model camera name")
    p.add_argument("--preset", default=None,
                   help="render one episode of the jumping env with this preset (e.g. controller_only) instead of "
                        "--mode; --steps then defaults to the whole episode; landing targets are drawn as discs")
    p.add_argument("--seed", type=int, default=0, help="episode seed for --preset (default 0)")
    a = p.parse_args(argv)
    try:
        check_args(a)
    except ConfigError as e:
        p.error(str(e))
    gl_backend()  # fail fast, before the rollout, if nothing can render
    target = None
    if a.preset is not None:
        mj_model, qpos, target = env_rollout(a.preset, a.seed, a.steps)
    else:
        mj_model, qpos = stack_rollout(a.mode, 1000 if a.steps is None else a.steps)
    path = render_rollout(mj_model, qpos, a.out, width=a.width, height=a.height, fps=a.fps, camera=a.camera,
                          target=target)
    print(f"{path}: {len(frame_indices(len(qpos), a.fps, 0.002))} frames at {a.fps:g} fps, "
          f"{os.path.getsize(path) / 1e3:.0f} kB (MUJOCO_GL={os.environ['MUJOCO_GL']})")


if __name__ == "__main__":
    cli.run_main("render", main)
