"""Offscreen rendering (mjx_jump.render) on CPU: frames show the robot, markers draw, GIF/MP4 files round-trip.

Skipped, with the reason, where no offscreen GL backend works (CI: apt-get install -y libosmesa6).
"""
import os

import numpy as np
import pytest

from mjx_jump import render

W, H = 96, 72
pytestmark = pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # subprocess (fork+exec) after JAX start
STEPS = 45  # 0.09 s at 500 Hz; 10 frames at 100 fps


@pytest.fixture(scope="module")
def backend():
    try:
        return render.gl_backend()
    except RuntimeError as e:
        pytest.skip(f"offscreen OpenGL unavailable: {e}")


@pytest.fixture(scope="module")
def standing(stack, backend):
    return render.stack_rollout("stand", STEPS, stack)


def test_frame_indices_subsample_500hz():
    assert render.frame_indices(1001, 50, 0.002).tolist() == list(range(0, 1001, 10))
    assert len(render.frame_indices(1000, 25, 0.002)) == 50
    with pytest.raises(ValueError):
        render.frame_indices(10, 600, 0.002)


def test_smooth_track_has_no_lag_and_keeps_constants():
    x = np.linspace(0.0, 4.0, 201)[:, None] * np.ones(3)  # 1 m/s ramp at 50 fps
    s = render.smooth_track(x, 0.02)
    assert np.allclose(render.smooth_track(np.ones((5, 3)), 0.02), 1.0)
    assert np.max(np.abs(s[50:-50] - x[50:-50])) < 1e-3  # away from the ends: no lag (forward-backward)
    assert np.max(np.abs(s - x)) < 0.2  # ends: at most ~ speed x TRACK_TAU


def test_no_backend_error_names_what_was_tried(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(render, "_probe", lambda b: f"no {b} here")
    with pytest.raises(RuntimeError, match=r"MUJOCO_GL=egl: no egl here; MUJOCO_GL=osmesa: no osmesa here.*libosmesa6"):
        render.gl_backend()


def test_rollout_frames_are_not_blank(standing):
    mj_model, qpos = standing
    assert qpos.shape == (STEPS + 1, 19) and np.all(np.isfinite(qpos))
    frames = render.render_frames(mj_model, qpos, width=W, height=H, fps=100)
    assert frames.shape == (10, H, W, 3) and frames.dtype == np.uint8
    assert frames.reshape(len(frames), -1, 3).astype(float).std(axis=1).mean() > 10.0


def test_robot_is_in_view(standing):
    mj_model, qpos = standing
    away = qpos[0].copy()
    away[0] += 100.0  # the fixed camera stays on the first frame's trunk position
    f = render.render_frames(mj_model, np.stack([qpos[0], away]), width=W, height=H, camera="fixed", fps=500)
    diff = np.abs(f[0].astype(int) - f[1].astype(int)).max(axis=-1) > 30
    assert diff.mean() > 0.05  # the robot covers > 5 % of the image
    rows, cols = np.nonzero(diff)
    assert abs(rows.mean() - H / 2) < H / 4 and abs(cols.mean() - W / 2) < W / 4  # and is near the centre


def test_markers_change_pixels(standing):
    mj_model, qpos = standing
    plain = render.render_frames(mj_model, qpos[:1], width=W, height=H)
    marked = render.render_frames(mj_model, qpos[:1], width=W, height=H, target=[[0.35, 0.0, 0.0], [0.0, 0.3, 0.0]])
    assert (np.abs(plain.astype(int) - marked.astype(int)).max(axis=-1) > 30).sum() > 20
    with pytest.raises(ValueError):
        render.render_frames(mj_model, qpos[:, :7], width=W, height=H)


def _durations(im):
    out = []
    for k in range(im.n_frames):
        im.seek(k)
        out.append(im.info["duration"])
    return out


def test_gif_and_mp4_round_trip(standing, tmp_path):
    from PIL import Image

    mj_model, qpos = standing
    qpos = qpos.copy()
    qpos[:, 0] += np.linspace(0.0, 0.3, len(qpos))  # walks across the fixed camera: every frame differs
    frames = render.render_frames(mj_model, qpos, width=W, height=H, fps=100, camera="fixed")
    path = render.save_video(frames, str(tmp_path / "sub" / "a.gif"), fps=25)
    with Image.open(path) as im:
        assert (im.n_frames, im.size) == (len(frames), (W, H))
        im.seek(3)
        assert np.abs(np.asarray(im.convert("RGB")).astype(int) - frames[3]).mean() < 8.0  # palette error only
    with Image.open(render.save_video(frames, str(tmp_path / "b.gif"), fps=100)) as im:
        assert _durations(im) == [40, 40, 40]  # 100 fps -> every 4th frame, at 25 fps
    still = np.repeat(frames[:1], 5, axis=0)
    with Image.open(render.save_video(still, str(tmp_path / "s.gif"), fps=25)) as im:
        assert sum(_durations(im)) == 200  # identical frames merge; the playing time is kept
    with pytest.raises(ValueError):
        render.save_video(frames, str(tmp_path / "c.avi"), fps=25)
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    mp4 = render.save_video(frames[:, :71, :95], str(tmp_path / "d.mp4"), fps=25)  # odd size: cropped to even
    reader = imageio_ffmpeg.read_frames(mp4)
    meta = next(reader)
    assert tuple(meta["size"]) == (94, 70) and sum(1 for _ in reader) == len(frames)


def test_cli_writes_gif(backend, tmp_path, capsys):
    out = str(tmp_path / "cli.gif")
    render.main(["--out", out, "--steps", str(STEPS), "--fps", "100", "--width", str(W), "--height", str(H)])
    assert os.path.getsize(out) > 0 and "10 frames" in capsys.readouterr().out
