"""ARS V2-t on toy objectives (no env): update vs a NumPy reference, sharding, non-finite returns, normaliser."""
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import ars, policy
from mjx_jump.config import ConfigError

D, T, P = 3, 4, 16  # toy obs size, obs per rollout, parameter count
TARGET = np.linspace(-1.0, 1.0, P).astype(np.float32)


def toy_evaluate(noise=0.0, nan_if_first_above=None):
    """Quadratic return -|theta - target|^2 (+ key noise); obs = first D*T params (+ key noise)."""
    def evaluate(pb, norm, keys):
        z = jax.vmap(lambda k: jax.random.normal(k, (T, D)))(keys)
        r = -jnp.sum((pb - TARGET) ** 2, -1) + noise * z[:, 0, 0]
        if nan_if_first_above is not None:
            r = jnp.where(pb[:, 0] > nan_if_first_above, jnp.nan, r)
        obs = pb[:, :D * T].reshape(-1, T, D) + noise * z
        return r, jax.vmap(policy.batch_stats)(obs)
    return evaluate


def ref_v2t(theta, deltas, rp, rm, alpha, b):
    """NumPy ARS V2-t update (float64)."""
    idx = np.argsort(-np.maximum(rp, rm), kind="stable")[:b]
    sigma = np.concatenate([rp[idx], rm[idx]]).std()
    return theta + alpha / (b * sigma) * ((rp[idx] - rm[idx]) @ deltas[idx])


def ref_returns(theta, deltas, nu):
    f = lambda x: -np.sum((x - TARGET.astype(np.float64)) ** 2, -1)
    return f(theta + nu * deltas), f(theta - nu * deltas)


def run_toy(n_iter, devices=None, noise=1.0):
    """A few iterations with N=3, E=1 + centre (7 rollouts: padded on 2/4 devices); returns numpy state."""
    cfg = ars.ARSConfig(num_directions=3, top_directions=2, step_size=0.05, noise_std=0.1, seed=3)
    it = ars.make_iteration(cfg, toy_evaluate(noise), ars.make_mesh(devices))
    s = ars.init_state(cfg, jnp.zeros(P), D)
    for _ in range(n_iter):
        s, _ = it(s)
    return {"params": np.asarray(s.params), "mean": np.asarray(s.normalizer.mean),
            "m2": np.asarray(s.normalizer.m2), "count": np.asarray(s.normalizer.count), "key": np.asarray(s.key)}


def test_config_validation():
    assert ars.ARSConfig().validate() is not None and ars.ARS_PRESETS["cpu"].validate()
    with pytest.raises(ConfigError, match="top_directions"):
        ars.ARSConfig(num_directions=4, top_directions=5).validate()
    with pytest.raises(ConfigError, match="noise_std"):
        ars.ARSConfig(noise_std=0.0).validate()
    with pytest.raises(ConfigError, match="episodes_per_direction"):
        ars.ARSConfig(episodes_per_direction=1.5).validate()


def test_one_iteration_moves_toward_optimum():
    cfg = ars.ARSConfig(num_directions=16, top_directions=8, step_size=0.05, noise_std=0.05)
    s = ars.init_state(cfg, jnp.zeros(P), D)
    s1, m = ars.make_iteration(cfg, toy_evaluate())(s)
    d0, d1 = np.linalg.norm(TARGET), np.linalg.norm(np.asarray(s1.params) - TARGET)
    assert d1 < d0 - 0.01
    assert int(s1.iteration) == 1 and not np.array_equal(np.asarray(s1.key), np.asarray(s.key))
    assert float(m["return_center"]) == pytest.approx(-d0 ** 2, rel=1e-5)
    assert int(m["episodes"]) == 2 * 16 + 1 and int(m["nonfinite_returns"]) == 0


def test_update_matches_numpy_reference_and_normaliser():
    cfg = ars.ARSConfig(num_directions=6, top_directions=3, step_size=0.03, noise_std=0.07,
                        episodes_per_direction=2, seed=5)
    theta = np.random.default_rng(0).normal(size=P).astype(np.float32)
    s = ars.init_state(cfg, theta, D)
    # non-empty running normaliser, to check the merge too
    prior = np.random.default_rng(1).normal(2.0, 3.0, size=(50, D))
    s = s.replace(normalizer=policy.update(s.normalizer, policy.batch_stats(prior)))
    s1, m = ars.make_iteration(cfg, toy_evaluate())(s)

    deltas = np.asarray(ars.directions(cfg, s), np.float64)
    rp, rm = ref_returns(theta.astype(np.float64), deltas, cfg.noise_std)
    want = ref_v2t(theta.astype(np.float64), deltas, rp, rm, cfg.step_size, cfg.top_directions)
    np.testing.assert_allclose(np.asarray(s1.params), want, rtol=1e-5, atol=1e-6)
    idx = np.argsort(-np.maximum(rp, rm), kind="stable")[:3]
    assert float(m["sigma_r"]) == pytest.approx(np.concatenate([rp[idx], rm[idx]]).std(), rel=1e-4)
    # normaliser: prior + every perturbed rollout's obs (E copies each), not the centre rollouts
    th = theta.astype(np.float64)
    obs = [(th + sgn * cfg.noise_std * d)[:D * T].reshape(T, D) for sgn in (1, -1) for d in deltas for _ in range(2)]
    allobs = np.concatenate([prior] + obs)
    n = s1.normalizer
    assert float(n.count) == len(allobs)
    np.testing.assert_allclose(np.asarray(n.mean), allobs.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(n.var), allobs.var(0), rtol=1e-4, atol=1e-6)


def test_plus_minus_share_env_seeds():
    """Returns that depend only on the env seed: r+ == r- for every direction, so the update is exactly 0."""
    def evaluate(pb, norm, keys):
        r = jax.vmap(lambda k: jax.random.normal(k, ()))(keys)
        return r, jax.vmap(policy.batch_stats)(pb[:, None, :D])
    cfg = ars.ARSConfig(num_directions=5, top_directions=2, episodes_per_direction=3)
    s = ars.init_state(cfg, jnp.ones(P), D)
    s1, m = ars.make_iteration(cfg, evaluate)(s)
    assert float(m["sigma_r"]) > 0 and float(m["update_norm"]) == 0.0
    np.testing.assert_array_equal(np.asarray(s1.params), np.ones(P, np.float32))


@pytest.mark.parametrize("common", [False, True])
def test_common_tasks_give_every_direction_the_centre_seeds(common):
    """Returns that depend only on the env seed: with common_tasks every direction's E episodes are the centre's E, so
    the mean over all rollouts is the centre's mean; without, the directions draw their own seeds."""
    def evaluate(pb, norm, keys):
        r = jax.vmap(lambda k: jax.random.uniform(k, ()))(keys)
        return r, jax.vmap(policy.batch_stats)(pb[:, None, :D])
    cfg = ars.ARSConfig(num_directions=6, top_directions=3, episodes_per_direction=2, common_tasks=common)
    _, m = ars.make_iteration(cfg, evaluate)(ars.init_state(cfg, jnp.ones(P), D))
    same = np.isclose(float(m["return_mean"]), float(m["return_center"]), rtol=0, atol=1e-6)
    assert same == common


def test_nonfinite_returns_do_not_poison_the_update():
    cfg = ars.ARSConfig(num_directions=8, top_directions=4, step_size=0.05, noise_std=0.1, seed=1)
    theta = np.zeros(P, np.float32)
    s = ars.init_state(cfg, theta, D)
    s1, m = ars.make_iteration(cfg, toy_evaluate(nan_if_first_above=0.0))(s)  # NaN where delta_i[0] > 0
    deltas = np.asarray(ars.directions(cfg, s), np.float64)
    rp, rm = ref_returns(theta.astype(np.float64), deltas, cfg.noise_std)
    rp[deltas[:, 0] > 0] = np.nan
    rm[deltas[:, 0] < 0] = np.nan
    bad = int(np.sum(np.isnan(rp)) + np.sum(np.isnan(rm)))
    assert 0 < bad < 16 and int(m["nonfinite_returns"]) == bad and int(m["update_skipped"]) == 0
    worst = np.nanmin(np.concatenate([rp, rm]))
    rp, rm = np.where(np.isnan(rp), worst, rp), np.where(np.isnan(rm), worst, rm)
    want = ref_v2t(theta.astype(np.float64), deltas, rp, rm, cfg.step_size, cfg.top_directions)
    np.testing.assert_allclose(np.asarray(s1.params), want, rtol=1e-5, atol=1e-6)
    assert np.isfinite(float(m["return_mean"])) and np.isfinite(float(m["return_min"]))

    # every return non-finite: no update at all; non-finite obs statistics are ignored by the normaliser
    def all_bad(pb, norm, keys):
        st = jax.vmap(policy.batch_stats)(pb[:, None, :D])
        st = st.replace(mean=st.mean.at[0].set(jnp.inf))
        return jnp.full(pb.shape[0], jnp.inf), st
    s2, m2 = ars.make_iteration(cfg, all_bad)(s)
    np.testing.assert_array_equal(np.asarray(s2.params), theta)
    assert int(m2["update_skipped"]) == 1 and int(m2["nonfinite_returns"]) == 16
    assert float(s2.normalizer.count) == 15 and np.all(np.isfinite(np.asarray(s2.normalizer.mean)))


def test_normaliser_merge_equals_batch_mean_var():
    rng = np.random.default_rng(0)
    x = rng.normal(1e3, 1e-1, size=(1000, 5)).astype(np.float32)  # big offset, small spread: stability
    x64 = x.astype(np.float64)
    cuts = [0, 1, 7, 100, 101, 640, 1000]
    n = policy.init_normalizer(5)
    for a, b in zip(cuts[:-1], cuts[1:]):
        n = policy.update(n, policy.batch_stats(x[a:b]))
    parts = [policy.batch_stats(x[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]
    n_batched = policy.update(policy.init_normalizer(5), jax.tree.map(lambda *v: jnp.stack(v), *parts))
    w = policy.init_normalizer(5)
    for row in x[:200]:
        w = policy.add_sample(w, row)
    w = policy.add_sample(w, jnp.full(5, 1e9), live=False)  # masked sample: ignored
    for got, data in ((n, x64), (n_batched, x64), (w, x64[:200])):
        assert float(got.count) == len(data)
        np.testing.assert_allclose(np.asarray(got.mean), data.mean(0), rtol=1e-6)
        np.testing.assert_allclose(np.asarray(got.var), data.var(0), rtol=2e-3)
    # masked batch statistics
    mask = rng.random(1000) < 0.3
    bm = policy.batch_stats(x, mask)
    np.testing.assert_allclose(np.asarray(bm.mean), x64[mask].mean(0), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(bm.var), x64[mask].var(0), rtol=2e-3)


def test_policy_starts_at_zero_and_normalises():
    flat = policy.init_params(jax.random.PRNGKey(0), 29, 6)
    assert flat.shape == (policy.param_count(29, 6),) == (9222,) and flat.dtype == jnp.float32
    empty = policy.init_normalizer(29)
    obs = jax.random.normal(jax.random.PRNGKey(1), (7, 29)) * 10
    np.testing.assert_array_equal(np.asarray(policy.apply(flat, empty, obs)), np.zeros((7, 6)))
    np.testing.assert_array_equal(np.asarray(policy.normalize(empty, obs)), np.asarray(obs))  # identity when empty
    n = policy.update(empty, policy.batch_stats(jnp.ones((4, 29))))  # zero variance: std floor, no inf
    z = np.asarray(policy.normalize(n, obs))
    assert np.all(np.isfinite(z)) and np.max(np.abs(z)) == policy.CLIP
    tree = policy.unflatten(flat, 29, 6)
    assert tree["params"]["Dense_0"]["kernel"].shape == (29, 256)
    assert np.all(np.asarray(tree["params"]["Dense_1"]["kernel"]) == 0) and np.any(np.asarray(flat) != 0)
    with pytest.raises(ValueError, match="MLP"):
        policy.apply(flat[:-1], empty, obs)


def test_sharded_equals_unsharded():
    """In a process with 4 (forced) CPU devices: the 4- and 2-device meshes (7 rollouts, padded to 8) give the
    1-device result."""
    code = ("import sys, numpy as np, jax; sys.path.insert(0, sys.argv[1]); import test_ars; "
            "assert len(jax.devices()) == 4, jax.devices(); "
            "np.savez(sys.argv[2], **{f'{n}_{k}': v for n in (1, 2, 4) "
            "for k, v in test_ars.run_toy(3, jax.devices()[:n]).items()}, "
            "batched_4=np.asarray(test_ars.run_toy_seeds(2, devices=jax.devices())[1].params), "
            "batched_1=np.asarray(test_ars.run_toy_seeds(2, devices=jax.devices()[:1])[1].params))")
    out = os.path.join(os.environ.get("PYTEST_TMPDIR", "/tmp"), f"ars_sharded_{os.getpid()}.npz")
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4", "JAX_PLATFORMS": "cpu"}
    r = subprocess.run([sys.executable, "-c", code, os.path.dirname(__file__), out], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    res = dict(np.load(out))
    os.remove(out)
    assert float(res["1_count"]) == 3 * 6 * T
    for n in (2, 4):
        np.testing.assert_array_equal(res[f"{n}_key"], res["1_key"])
        assert float(res[f"{n}_count"]) == float(res["1_count"])
        for k in ("params", "mean", "m2"):
            np.testing.assert_allclose(res[f"{n}_{k}"], res[f"1_{k}"], rtol=1e-6, atol=1e-7, err_msg=f"{n}: {k}")
    # seeds batched in one program, directions sharded over 4 devices == the same on one device
    np.testing.assert_allclose(res["batched_4"], res["batched_1"], rtol=1e-6, atol=1e-7)


def run_toy_seeds(n_iter, seeds=(3, 7, 11), devices=None, noise=1.0):
    """Independent runs of the toy problem: one per seed, and all seeds in one batched program."""
    cfgs = [ars.ARSConfig(num_directions=3, top_directions=2, step_size=0.05, noise_std=0.1, seed=s) for s in seeds]
    mesh = ars.make_mesh(devices)
    one = ars.make_iteration(cfgs[0], toy_evaluate(noise), mesh)
    many = ars.make_iteration(cfgs[0], toy_evaluate(noise), mesh, batched=True)
    singles = [ars.init_state(c, jnp.zeros(P), D) for c in cfgs]
    stacked = ars.stack_states(singles)
    metrics = []
    for _ in range(n_iter):
        singles = [one(s)[0] for s in singles]
        stacked, m = many(stacked)
        metrics.append(m)
    return singles, stacked, metrics


def test_batched_seeds_equal_separate_runs():
    singles, stacked, metrics = run_toy_seeds(4)
    assert stacked.params.shape == (3, P) and metrics[-1]["return_mean"].shape == (3,)
    assert len({float(m) for m in metrics[-1]["return_mean"]}) == 3  # the seeds really differ
    for i, s in enumerate(singles):
        b = ars.unstack_state(stacked, i)
        np.testing.assert_array_equal(np.asarray(b.key), np.asarray(s.key))
        assert int(b.iteration) == int(s.iteration) == 4
        np.testing.assert_allclose(np.asarray(b.params), np.asarray(s.params), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(np.asarray(b.normalizer.m2), np.asarray(s.normalizer.m2), rtol=1e-6, atol=1e-7)
    # and the runs learn: every seed moved toward the optimum
    assert all(np.sum((np.asarray(stacked.params[i]) - TARGET) ** 2) < np.sum(TARGET ** 2) for i in range(3))
