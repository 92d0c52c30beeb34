"""Every notebook in notebooks/ executes end to end on tiny settings (MJX_JUMP_NB_TINY=1), with nbclient."""
import glob
import os

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOKS = sorted(glob.glob(os.path.join(ROOT, "notebooks", "*.ipynb")))


def test_there_are_notebooks():
    assert NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_runs(path, monkeypatch):
    monkeypatch.setenv("MJX_JUMP_NB_TINY", "1")
    # the kernel is another process: hand it the suite's persistent compilation cache (tests/conftest.py)
    import jax
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", jax.config.jax_compilation_cache_dir)
    monkeypatch.setenv("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=1200, kernel_name="python3", resources={"metadata": {"path": ROOT}})
    client.execute()  # raises CellExecutionError on any failing cell
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    # tiny surveys the residual preset alone (one compile)
    assert "tiny" in text and "residual: r(0) = " in text
    assert "flattest first (inner 1-D Lipschitz / |r(0)|): residual\n" in text


def test_landscape_notebook_shows_a_saved_survey(monkeypatch, tmp_path):
    """MJX_JUMP_NB_LOAD: the notebook shows a survey saved by experiments/landscape_survey.py instead of computing
    one (toy arrays: nothing compiles), and labels it with the saved run's device and command."""
    import numpy as np
    from mjx_jump import landscape

    a = np.linspace(-1.0, 1.0, 5)
    res = {p: {"alphas": a, "lines": np.stack([np.cos(a) * (i + 1)]), "plane_axis": np.linspace(-1, 1, 3),
               "plane": np.arange(9.0).reshape(3, 3) * (i + 1)} for i, p in enumerate(("residual", "policy_only", "e2e"))}
    path = str(tmp_path / "toy.npz")
    landscape.save_study(path, res, {"size": "tiny", "device": "TOY-DEVICE", "command": "toy-command", "date": "d",
                                     "git_revision": "r", "wall_s_including_compile": 0.0})
    monkeypatch.setenv("MJX_JUMP_NB_TINY", "1")
    monkeypatch.setenv("MJX_JUMP_NB_LOAD", path)
    path_nb = [p for p in NOTEBOOKS if p.endswith("reward_landscape.ipynb")][0]
    nb = nbformat.read(path_nb, as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": ROOT}}).execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "TOY-DEVICE" in text and "toy-command" in text and "e2e" in text
    monkeypatch.setenv("MJX_JUMP_NB_TINY", "0")
    monkeypatch.setenv("MJX_JUMP_NB_SIZE", "cpu")  # a survey of another size is refused
    nb = nbformat.read(path_nb, as_version=4)
    with pytest.raises(nbclient.exceptions.CellExecutionError, match="tiny"):
        nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                resources={"metadata": {"path": ROOT}}).execute()
