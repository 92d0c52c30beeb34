"""The command-line tools reject bad input with one line, before anything compiles or simulates (mjx_jump.cli)."""
import importlib
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from mjx_jump import cli, evaluate, export, policy, render, sim2sim, train
from mjx_jump.config import ConfigError, to_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
rollout_cli = importlib.import_module("mjx_jump.rollout")  # the package exports the function under that name


class Reached(Exception):
    """Raised by a stand-in for the first expensive step (compile, simulate): the checks let the call through."""


def _reached(*a, **k):
    raise Reached


def _usage_error(main, argv, capsys, *needles):
    """main(argv) exits with argparse's usage error (code 2) whose last line holds every needle."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    last = err.strip().splitlines()[-1]
    for n in needles:
        assert n in last, last
    return last


@pytest.fixture
def read_only_dir(tmp_path):
    """A directory this process cannot create files in (root writes through permission bits: sysfs then)."""
    if os.geteuid() == 0:
        if not os.path.isdir("/sys/kernel"):
            pytest.skip("running as root without sysfs: no read-only directory to test with")
        yield "/sys/kernel"
        return
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    yield str(d)
    d.chmod(0o755)


# ------------------------------------------------------------------------------------------ shared checks
def test_writable_dir_and_file(tmp_path, read_only_dir):
    f = tmp_path / "a_file"
    f.write_text("x")
    assert cli.writable_dir(str(tmp_path / "new" / "deeper")) == str(tmp_path / "new" / "deeper")
    assert not (tmp_path / "new").exists()  # checks create nothing
    with pytest.raises(ConfigError, match="is a file, not a directory"):
        cli.writable_dir(str(f))
    with pytest.raises(ConfigError, match="a_file' is a file"):
        cli.writable_dir(str(f / "sub"))
    with pytest.raises(ConfigError, match="cannot write in"):
        cli.writable_dir(os.path.join(read_only_dir, "run"), "--out")
    with pytest.raises(ConfigError, match="is a directory"):
        cli.writable_file(str(tmp_path))
    with pytest.raises(ConfigError, match=r"unsupported extension '\.txt' \(use \.gif or \.mp4\)"):
        cli.writable_file(str(tmp_path / "v.txt"), "--out", (".gif", ".mp4"))
    assert cli.writable_file(str(tmp_path / "v.GIF"), "--out", (".gif",)).endswith("v.GIF")
    assert sorted(os.listdir(tmp_path)) == ["a_file"]  # the write probe leaves nothing


def test_finite_float():
    assert cli.finite_float("1e-3") == 1e-3
    for bad in ("nan", "inf", "-inf", "abc"):
        with pytest.raises(Exception, match="finite|not a number"):
            cli.finite_float(bad)


@pytest.fixture
def interactive_sigint():
    """SIGINT as an interactive shell leaves it: a test worker process (pytest-xdist) may run with it ignored,
    which SignalStop rightly keeps."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def test_signal_stop_raises_then_defers_and_restores_handlers(interactive_sigint):
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(cli.Interrupted) as e:
        with cli.SignalStop():
            signal.raise_signal(signal.SIGTERM)
    assert e.value.name == "SIGTERM" and e.value.exit_code == 128 + signal.SIGTERM
    with cli.SignalStop() as stop:
        stop.defer()
        signal.raise_signal(signal.SIGINT)  # recorded, not raised: the caller finishes and saves first
        signal.raise_signal(signal.SIGTERM)  # a later signal is ignored while stopping
        assert stop.requested and stop.signum == signal.SIGINT
    assert signal.getsignal(signal.SIGTERM) is before


def test_a_dropped_signal_exception_is_raised_again(monkeypatch):
    """Python drops an exception raised in a garbage-collection callback or a __del__; a stop that landed there is
    raised again until the caller catches it, and not after `caught()` or once the block is left. The drop prints
    nothing, while any other dropped exception is still printed."""
    import time
    printed = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: printed.append(u.exc_value))
    before, hook = signal.getsignal(signal.SIGALRM), sys.unraisablehook

    class Drops:
        def __init__(self, exc):
            self.exc = exc

        def __del__(self):
            raise self.exc

    with cli.SignalStop() as stop:
        try:
            signal.raise_signal(signal.SIGTERM)
        except cli.Interrupted as e:
            Drops(e)  # dropped in a __del__, as in a garbage-collection callback
        other = ValueError("not ours")
        Drops(other)
        assert printed == [other]
        with pytest.raises(cli.Interrupted) as e:
            time.sleep(5 * cli.SignalStop.RETRY_S)
        assert e.value.name == "SIGTERM"
        stop.caught()
        time.sleep(2 * cli.SignalStop.RETRY_S)  # nothing raised once caught
    assert signal.getsignal(signal.SIGALRM) is before and signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert sys.unraisablehook is hook


def test_import_prints_no_missing_warp_notice():
    r = subprocess.run([sys.executable, "-c", "import mjx_jump, mujoco.mjx; print('imported')"], cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": ROOT, "JAX_PLATFORMS": "cpu"}, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout == "imported\n" and "Failed to import" not in r.stderr, (r.stdout, r.stderr)


def test_only_the_missing_warp_notice_is_dropped():
    import mjx_jump
    assert mjx_jump._is_missing_warp_notice("Failed to import warp: No module named 'warp'\n")
    assert mjx_jump._is_missing_warp_notice("Failed to import mujoco_warp: No module named 'warp'\n")
    assert not mjx_jump._is_missing_warp_notice("Failed to import warp: CUDA driver version is insufficient\n")
    assert not mjx_jump._is_missing_warp_notice("something else\n")


# ------------------------------------------------------------------------------------------ train
TINY = ["--size", "cpu", "--no-progress", "--set", "ars.num_directions=2", "ars.top_directions=1"]


def test_train_out_a_file_or_read_only(tmp_path, capsys, read_only_dir, monkeypatch):
    monkeypatch.setattr(train, "make_env", _reached)
    f = tmp_path / "file"
    f.write_text("")
    _usage_error(train.main, TINY + ["--out", str(f)], capsys, "--out", "is a file, not a directory")
    _usage_error(train.main, TINY + ["--out", os.path.join(read_only_dir, "run")], capsys, "cannot write in")


def test_train_refuses_a_folder_holding_another_run(tmp_path, capsys, monkeypatch):
    d = tmp_path / "other"
    d.mkdir()
    (d / "config.json").write_text('{"preset": "e2e"}')
    last = _usage_error(train.main, TINY + ["--out", str(d)], capsys, str(d), "already holds a training run",
                        "config.json", "--resume")
    assert "new or empty --out" in last
    assert (d / "config.json").read_text() == '{"preset": "e2e"}' and os.listdir(d) == ["config.json"]
    # an existing empty folder, or a new one, is accepted: training gets as far as building its iteration
    monkeypatch.setattr(train.ars, "make_iteration", _reached)
    for out in (tmp_path / "empty", tmp_path / "new"):
        if out.name == "empty":
            out.mkdir()
        with pytest.raises(Reached):
            train.main(TINY + ["--out", str(out)])


# ------------------------------------------------------------------------------------------ evaluate, sim2sim
def test_evaluate_checks_out_before_evaluating(tmp_path, capsys, read_only_dir, monkeypatch):
    monkeypatch.setattr(evaluate, "success_table", _reached)
    f = tmp_path / "results.json"
    f.write_text("{}")
    base = ["--tasks", "in_place", "--trials", "1", "--jumps-per-trial", "1", "--quiet", "--out"]
    _usage_error(evaluate.main, base + [str(f)], capsys, "--out", "is a file, not a directory")
    _usage_error(evaluate.main, base + [os.path.join(read_only_dir, "eval")], capsys, "cannot write in")
    with pytest.raises(Reached):
        evaluate.main(base + [str(tmp_path / "eval")])


def test_sim2sim_checks_out_and_merge_files(tmp_path, capsys, read_only_dir, monkeypatch):
    monkeypatch.setattr(sim2sim, "success_table", _reached)
    f = tmp_path / "file"
    f.write_text("{}")
    base = ["--tasks", "in_place", "--trials", "1", "--jumps-per-trial", "1", "--physics", "native", "--quiet"]
    _usage_error(sim2sim.main, base + ["--out", str(f)], capsys, "--out", "is a file, not a directory")
    _usage_error(sim2sim.main, base + ["--out", os.path.join(read_only_dir, "s")], capsys, "cannot write in")
    with pytest.raises(Reached):
        sim2sim.main(base + ["--out", str(tmp_path / "s2s")])
    missing = str(tmp_path / "missing.json")
    _usage_error(sim2sim.main, ["--merge", missing, "--out", str(tmp_path / "m")], capsys, "--merge", missing,
                 "No such file")
    (tmp_path / "junk.json").write_text("{not json")
    _usage_error(sim2sim.main, ["--merge", str(tmp_path / "junk.json"), "--out", str(tmp_path / "m")], capsys,
                 "--merge", "cannot read it as a JSON report")
    assert not (tmp_path / "m").exists()


# ------------------------------------------------------------------------------------------ render
@pytest.fixture
def no_render(monkeypatch):
    for name in ("gl_backend", "stack_rollout", "env_rollout", "render_rollout"):
        monkeypatch.setattr(render, name, _reached)


@pytest.mark.parametrize("argv, needles", [
    (["--out", "{d}/v.avi"], ["--out", "unsupported extension '.avi'"]),
    (["--out", "{d}"], ["--out", "is a directory"]),
    (["--out", "{d}/v.gif", "--camera", "nope"], ["--camera 'nope'", "'track', 'fixed'"]),
    (["--out", "{d}/v.gif", "--fps", "0"], ["--fps 0", "(0, 500]"]),
    (["--out", "{d}/v.gif", "--fps", "1000"], ["--fps 1000", "(0, 500]"]),
    (["--out", "{d}/v.gif", "--fps", "nan"], ["--fps", "finite"]),
    (["--out", "{d}/v.gif", "--preset", "controler_only"], ["--preset 'controler_only'", "controller_only"]),
    (["--out", "{d}/v.gif", "--steps", "0"], ["--steps 0"]),
    (["--out", "{d}/v.gif", "--width", "4000"], ["--width 4000", "[1, 640]"]),
])
def test_render_checks_args_before_simulating(tmp_path, capsys, no_render, argv, needles):
    _usage_error(render.main, [a.format(d=tmp_path) for a in argv], capsys, *needles)


def test_render_steps_equals_form_is_read(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(render, "gl_backend", lambda: "egl")
    monkeypatch.setattr(render, "env_rollout", lambda preset, seed, steps: seen.append(steps) or _reached())
    monkeypatch.setattr(render, "stack_rollout", lambda mode, steps: seen.append(steps) or _reached())
    out = str(tmp_path / "v.gif")
    for argv in (["--preset", "controller_only", "--steps=300"], ["--preset", "controller_only", "--steps", "30"],
                 ["--preset", "controller_only"], ["--steps=40"], []):
        with pytest.raises(Reached):
            render.main(["--out", out] + argv)
    assert seen == [300, 30, None, 40, 1000]  # None: the whole episode


# ------------------------------------------------------------------------------------------ export, rollout
def test_export_out_a_folder(tmp_path, capsys):
    folder = tmp_path / "policies"
    folder.mkdir()
    _usage_error(export.main, ["--checkpoint", str(tmp_path / "run"), "--out", str(folder)], capsys, "--out",
                 "is a directory")
    from mjx_jump.config import env_preset
    env_cfg = json.loads(json.dumps(to_json(env_preset("residual"))))
    import jax
    flat, norm = policy.init_params(jax.random.PRNGKey(0), 29, 6), policy.init_normalizer(29)
    with pytest.raises(IsADirectoryError, match="is a directory"):
        export.export_policy(str(folder), flat, norm, env_cfg, {})
    with pytest.raises(OSError):  # the write itself fails: nothing is left behind either
        export.export_policy(str(tmp_path / "missing_dir" / "p.npz"), flat, norm, env_cfg, {})
    assert sorted(os.listdir(tmp_path)) == ["policies"] and os.listdir(folder) == []
    path = export.export_policy(str(tmp_path / "p.npz"), flat, norm, env_cfg, {})
    assert sorted(os.listdir(tmp_path)) == ["p.npz", "policies"] and np.load(path)["w1"].shape == (29, policy.HIDDEN)


@pytest.mark.parametrize("argv, needles", [
    (["--envs", "0"], ["--envs 0", ">= 1"]),
    (["--steps", "50"], ["--steps 50", "> 50"]),
    (["--freq", "nan"], ["--freq", "finite"]),
    (["--z-amp", "nan"], ["--z-amp", "finite"]),
    (["--pitch-amp", "inf"], ["--pitch-amp", "finite"]),
    (["--height", "nan"], ["--height"]),
])
def test_rollout_cli_rejects_bad_numbers(capsys, monkeypatch, argv, needles):
    monkeypatch.setattr(rollout_cli, "Stack", _reached)
    _usage_error(rollout_cli.main, argv, capsys, *needles)


def _catches(pid: int, sig: int) -> bool:
    """Whether process `pid` has a handler installed for `sig` (Linux: the SigCgt mask of /proc/PID/status)."""
    with open(f"/proc/{pid}/status") as f:
        mask = next(int(line.split()[1], 16) for line in f if line.startswith("SigCgt:"))
    return bool(mask >> (sig - 1) & 1)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the signal mask from /proc")
@pytest.mark.parametrize("prog,sig", [("evaluate", signal.SIGINT), ("sim2sim", signal.SIGTERM)])
def test_ctrl_c_and_sigterm_stop_a_cli_with_one_line(prog, sig, tmp_path):
    """A signal while the CLI works (here: as soon as its handler is in place, while it builds and compiles) ends
    it with one line and 128 + the signal, not a traceback."""
    import time

    argv = [sys.executable, "-m", f"mjx_jump.{prog}", "--tasks", "in_place", "--trials", "1", "--jumps-per-trial",
            "1", "--batch", "1", "--quiet", "--out", str(tmp_path / "out")]
    # preexec: SIGINT as an interactive shell leaves it (a test worker may run with it ignored, which the child
    # would inherit and the CLI rightly keeps)
    p = subprocess.Popen(argv, cwd=ROOT, env={**os.environ, "PYTHONPATH": ROOT, "JAX_PLATFORMS": "cpu"},
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        t0 = time.monotonic()
        while p.poll() is None and not _catches(p.pid, signal.SIGTERM) and time.monotonic() - t0 < 300:
            time.sleep(0.05)
        assert p.poll() is None, p.communicate()
        p.send_signal(sig)
        out, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + sig, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"[{prog}] stopped by {signal.Signals(sig).name}; outputs are written when a run finishes")
