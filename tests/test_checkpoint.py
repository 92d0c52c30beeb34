"""Orbax checkpoints of the ARS state: bit-identical round trip, config mismatch refused, last M kept."""
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import ars, checkpoint, policy

CONFIG = {"preset": "residual", "ars": {"num_directions": 4, "top_directions": 2}, "obs_size": 3,
          "param_count": 50, "tasks": [[0.0, 0.0, 0.0]]}


def make_state(i=0, n_params=50):
    cfg = ars.ARSConfig(num_directions=4, top_directions=2, seed=7)
    s = ars.init_state(cfg, jax.random.normal(jax.random.PRNGKey(1), (n_params,)), 3)
    obs = jax.random.normal(jax.random.PRNGKey(2), (33, 3)) * 3.0 + 1.0
    s = s.replace(normalizer=policy.update(s.normalizer, policy.batch_stats(obs)))
    for _ in range(i):
        s = s.replace(key=jax.random.split(s.key)[0], iteration=s.iteration + 1, params=s.params * 1.0001 + 1e-7)
    return s


def _tree_files(d):
    return sorted((os.path.relpath(os.path.join(r, f), d), os.path.getmtime(os.path.join(r, f)))
                  for r, _, fs in os.walk(d) for f in fs)


def test_save_restore_bit_identical(tmp_path):
    s = make_state(4)
    m = checkpoint.make_manager(str(tmp_path), every=2, keep=3)
    assert checkpoint.save(m, s, CONFIG)
    assert checkpoint.latest_step(m) == 4
    assert checkpoint.saved_config(m) == CONFIG
    r = checkpoint.restore(checkpoint.make_manager(str(tmp_path), every=2, keep=3), make_state(0), CONFIG)
    for a, b in zip(jax.tree.leaves(r), jax.tree.leaves(s)):
        assert np.asarray(a).dtype == np.asarray(b).dtype and np.asarray(a).shape == np.asarray(b).shape
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(r.iteration) == 4 and r.iteration.dtype == jnp.int32 and r.key.dtype == jnp.uint32


def test_mismatched_config_raises_and_overwrites_nothing(tmp_path):
    m = checkpoint.make_manager(str(tmp_path), every=1, keep=3)
    checkpoint.save(m, make_state(1), CONFIG)
    before = _tree_files(str(tmp_path))
    other = {**CONFIG, "preset": "policy_only", "ars": {"num_directions": 8, "top_directions": 2}}
    with pytest.raises(checkpoint.CheckpointMismatch, match=r"(?s)ars\.num_directions.*preset"):
        checkpoint.restore(m, make_state(0), other)
    with pytest.raises(checkpoint.CheckpointMismatch, match=r"state_shapes"):  # other parameter count
        checkpoint.restore(m, make_state(0, n_params=51), CONFIG)
    assert _tree_files(str(tmp_path)) == before


def test_every_k_and_keep_last_m(tmp_path):
    m = checkpoint.make_manager(str(tmp_path), every=2, keep=2)
    saved = [checkpoint.save(m, make_state(i), CONFIG) for i in range(1, 8)]
    assert saved == [False, True, False, True, False, True, False]
    assert checkpoint.save(m, make_state(7), CONFIG, force=True)  # the final iteration, off the interval
    assert m.all_steps() == [6, 7]
    assert sorted(p for p in os.listdir(tmp_path) if p.isdigit()) == ["6", "7"]
    assert int(checkpoint.restore(m, make_state(0), CONFIG).iteration) == 7
    assert int(checkpoint.restore(m, make_state(0), CONFIG, step=6).iteration) == 6
    with pytest.raises(FileNotFoundError):
        checkpoint.restore(checkpoint.make_manager(str(tmp_path / "empty")), make_state(0), CONFIG)
