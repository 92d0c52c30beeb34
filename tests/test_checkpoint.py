"""Orbax checkpoints of the ARS state: bit-identical round trip, config mismatch refused, last M kept."""
import dataclasses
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


@pytest.mark.parametrize("change, field", [
    (lambda c: {**c, "preset": "e2e"}, "preset: checkpoint has 'residual', now 'e2e'"),
    (lambda c: {**c, "obs_size": 4}, "obs_size: checkpoint has 3, now 4"),
    (lambda c: {**c, "param_count": 51}, "param_count: checkpoint has 50, now 51"),
    (lambda c: {**c, "ars": {**c["ars"], "top_directions": 1}}, "ars.top_directions"),
    (lambda c: {**c, "tasks": [[0.3, 0.0, 0.0]]}, "tasks: checkpoint has"),
    (lambda c: {**c, "hidden": 256}, "hidden: not in the checkpoint, now 256"),
    (lambda c: {k: v for k, v in c.items() if k != "tasks"}, "tasks: checkpoint has [[0.0, 0.0, 0.0]], now absent"),
])
def test_every_mismatch_names_its_field(tmp_path, change, field):
    m = checkpoint.make_manager(str(tmp_path), every=1, keep=3)
    checkpoint.save(m, make_state(1), CONFIG)
    before = _tree_files(str(tmp_path))
    with pytest.raises(checkpoint.CheckpointMismatch) as e:
        checkpoint.restore(m, make_state(0), change(CONFIG))
    assert field in str(e.value) and f"{tmp_path}/1" in str(e.value) and "nothing restored" in str(e.value)
    assert _tree_files(str(tmp_path)) == before


def test_other_obs_size_state_is_refused(tmp_path):
    m = checkpoint.make_manager(str(tmp_path), every=1, keep=3)
    checkpoint.save(m, make_state(1), CONFIG)
    other = ars.init_state(ars.ARSConfig(num_directions=4, top_directions=2), jnp.zeros(50), 4)
    with pytest.raises(checkpoint.CheckpointMismatch, match=r"state_shapes\.\['normalizer'\]\['mean'\]: "
                                                            r"checkpoint has \[\[3\], 'float32'\], now \[\[4\]"):
        checkpoint.restore(m, other, CONFIG)


def _corrupt_files(d, pattern, mode):
    import glob
    files = glob.glob(os.path.join(d, pattern))
    assert files, pattern
    for f in files:
        if mode == "truncate":
            os.truncate(f, os.path.getsize(f) // 2)
        elif mode == "garble":
            b = bytearray(open(f, "rb").read())
            for j in range(len(b) // 3, min(len(b), len(b) // 3 + 8)):
                b[j] ^= 0x5A
            open(f, "wb").write(bytes(b))
        else:
            os.remove(f)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # orbax's loop, after the error
@pytest.mark.parametrize("pattern, mode", [("state/d/*", "truncate"), ("state/d/*", "garble"),
                                           ("state/d/*", "delete"), ("state/manifest.ocdbt", "truncate"),
                                           ("state/_METADATA", "garble"), ("config/metadata", "truncate"),
                                           ("config/metadata", "delete")])
def test_corrupt_checkpoint_is_refused_and_overwrites_nothing(tmp_path, pattern, mode):
    """Refuse, never fall back silently: the error names the directory and how to resume from the previous
    checkpoint; after moving the broken one aside (as the message says) the previous one restores."""
    m = checkpoint.make_manager(str(tmp_path), every=1, keep=3)
    for i in (1, 2):
        checkpoint.save(m, make_state(i), CONFIG)
    _corrupt_files(str(tmp_path / "2"), pattern, mode)
    before = _tree_files(str(tmp_path))
    m = checkpoint.make_manager(str(tmp_path), every=1, keep=3)
    with pytest.raises(checkpoint.CheckpointCorrupt) as e:
        checkpoint.restore(m, make_state(0), CONFIG)
    msg = str(e.value)
    assert f"checkpoint {tmp_path}/2 is corrupt" in msg and "nothing was restored or overwritten" in msg
    assert f"mv {tmp_path}/2 {tmp_path}/2.corrupt" in msg and "iteration 1" in msg
    assert _tree_files(str(tmp_path)) == before
    os.rename(tmp_path / "2", tmp_path / "2.corrupt")
    r = checkpoint.restore(checkpoint.make_manager(str(tmp_path), every=1, keep=3), make_state(0), CONFIG)
    np.testing.assert_array_equal(np.asarray(r.params), np.asarray(make_state(1).params))


def test_checksum_catches_readable_but_wrong_arrays(tmp_path):
    """Arrays that orbax reads without error but that are not the ones saved (here: another run's state files
    under this checkpoint's config) fail the SHA-256 stored with the checkpoint."""
    a, b = tmp_path / "a", tmp_path / "b"
    checkpoint.save(checkpoint.make_manager(str(a), every=1), make_state(1), CONFIG)
    other = make_state(1).replace(params=make_state(1).params + 1.0)
    checkpoint.save(checkpoint.make_manager(str(b), every=1), other, CONFIG)
    import shutil
    shutil.rmtree(a / "1" / "state")
    shutil.copytree(b / "1" / "state", a / "1" / "state")
    with pytest.raises(checkpoint.CheckpointCorrupt, match="SHA-256.*no earlier checkpoint: start a new --out"):
        checkpoint.restore(checkpoint.make_manager(str(a), every=1), make_state(0), CONFIG)


def test_incomplete_save_is_ignored(tmp_path):
    """A kill mid-save leaves <step>.orbax-checkpoint-tmp: not a checkpoint; saving that step again replaces it."""
    m = checkpoint.make_manager(str(tmp_path), every=1, keep=3)
    checkpoint.save(m, make_state(1), CONFIG)
    import shutil
    shutil.copytree(tmp_path / "1", tmp_path / "2.orbax-checkpoint-tmp")
    os.remove(tmp_path / "2.orbax-checkpoint-tmp" / "commit_success.txt")
    m = checkpoint.make_manager(str(tmp_path), every=1, keep=3)
    assert m.all_steps() == [1] and checkpoint.latest_step(m) == 1
    assert int(checkpoint.restore(m, make_state(0), CONFIG).iteration) == 1
    with pytest.raises(FileNotFoundError, match=r"no checkpoint 2 .*\[1\]"):
        checkpoint.restore(m, make_state(0), CONFIG, step=2)
    assert checkpoint.save(m, make_state(2), CONFIG)
    assert sorted(os.listdir(tmp_path)) == ["1", "2"]
    assert int(checkpoint.restore(m, make_state(0), CONFIG).iteration) == 2


def test_resume_reads_an_older_record_through_the_config_round_trip(tmp_path):
    """A run saved before a config field existed resumes (the field's default keeps the old behaviour), while a
    field whose stored value differs still refuses; without the round-trip the old record would be refused."""
    from mjx_jump import train
    from mjx_jump.config import ENV_PRESETS, to_json
    now = {**CONFIG, "env": to_json(ENV_PRESETS["versatile"]), "ars": to_json(ars.ARSConfig(seed=7))}
    old = {**now, "env": {**now["env"], "accel": dict(now["env"]["accel"])}}
    assert old["env"]["accel"].pop("push_acc_z") == 12.0  # the preset's value ...
    old["env"]["accel"]["push_acc_z"] = 0.0  # ... stored as another value: refused
    m = checkpoint.make_manager(str(tmp_path / "a"), every=1, keep=3)
    checkpoint.save(m, make_state(1), old)
    with pytest.raises(checkpoint.CheckpointMismatch, match=r"env\.accel\.push_acc_z"):
        checkpoint.restore(m, make_state(0), now, normalize=train.current_record)
    del old["env"]["accel"]["push_acc_z"], old["env"]["desired_yaw_rate"]  # fields an older version did not write
    now = {**now, "env": to_json(dataclasses.replace(ENV_PRESETS["versatile"], desired_yaw_rate="zero",
                                                     accel=dataclasses.replace(ENV_PRESETS["versatile"].accel,
                                                                               push_acc_z=0.0)))}
    m = checkpoint.make_manager(str(tmp_path / "b"), every=1, keep=3)
    checkpoint.save(m, make_state(1), old)
    with pytest.raises(checkpoint.CheckpointMismatch, match=r"env\.accel\.push_acc_z: not in the checkpoint"):
        checkpoint.restore(m, make_state(0), now)
    r = checkpoint.restore(m, make_state(0), now, normalize=train.current_record)
    assert int(r.iteration) == 1
