"""Unrolled SPD factorisations (mjx_jump.linalg): same answers as LAPACK, finite on degenerate input, no loops."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import linalg

FAST_COMPILE = True  # short runs: compile time dominates (conftest._fast_compile)


def _spd(rng, n, cond):
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (q * np.geomspace(1.0, 1.0 / cond, n)) @ q.T


@pytest.mark.parametrize("n", [3, 6, 12])
def test_inverse_and_solve_match_lapack(n):
    rng = np.random.default_rng(n)
    for cond in (1.0, 1e2, 1e4):
        K = _spd(rng, n, cond)
        b = rng.standard_normal((n, 4))
        L = np.asarray(linalg.cholesky(jnp.asarray(K, jnp.float32)))
        np.testing.assert_allclose(L, np.linalg.cholesky(K), atol=2e-5 * np.sqrt(cond))
        inv = np.asarray(linalg.spd_inverse(jnp.asarray(K, jnp.float32)))
        np.testing.assert_allclose(inv @ K, np.eye(n), atol=1e-5 * cond)
        L2, Li = map(np.asarray, linalg.cholesky_and_inverse(jnp.asarray(K, jnp.float32)))
        np.testing.assert_allclose(L2, np.linalg.cholesky(K), atol=2e-5 * np.sqrt(cond))
        np.testing.assert_allclose(Li @ L2, np.eye(n), atol=1e-5 * np.sqrt(cond))
        np.testing.assert_array_equal(np.triu(L2, 1), 0.0)
        np.testing.assert_array_equal(np.triu(Li, 1), 0.0)
        x = np.asarray(linalg.spd_solve(jnp.asarray(K, jnp.float32), jnp.asarray(b, jnp.float32)))
        np.testing.assert_allclose(x, np.linalg.solve(K, b), rtol=1e-4 * cond, atol=1e-5 * cond)
        # a vector right-hand side, and only the lower half of K is read
        Klow = np.tril(K) + np.triu(np.full_like(K, 7.0), 1)
        x1 = np.asarray(linalg.spd_solve(jnp.asarray(Klow, jnp.float32), jnp.asarray(b[:, 0], jnp.float32)))
        np.testing.assert_allclose(x1, np.linalg.solve(K, b[:, 0]), rtol=1e-4 * cond, atol=1e-5 * cond)
        Llow, _ = linalg.cholesky_and_inverse(jnp.asarray(Klow, jnp.float32))
        np.testing.assert_allclose(np.asarray(Llow), L2, rtol=1e-6, atol=1e-7)


def test_closed_form_3x3_inverse_matches_lapack():
    rng = np.random.default_rng(3)
    for cond in (1.0, 1e2, 1e4):
        for _ in range(5):
            K = _spd(rng, 3, cond) * rng.uniform(0.01, 10.0)
            inv = np.asarray(linalg.sym3_inverse(jnp.asarray(K, jnp.float32)))
            np.testing.assert_allclose(inv @ K, np.eye(3), atol=2e-5 * cond)
            Klow = np.tril(K) + np.triu(np.full_like(K, 7.0), 1)  # only the lower half is read
            np.testing.assert_array_equal(np.asarray(linalg.sym3_inverse(jnp.asarray(Klow, jnp.float32))), inv)
    assert np.isfinite(np.asarray(linalg.sym3_inverse(jnp.ones((3, 3))))).all()  # singular: finite
    assert np.isfinite(np.asarray(linalg.sym3_inverse(jnp.zeros((3, 3))))).all()


def test_degenerate_pivots_stay_finite():
    K = np.diag([1.0, 0.0, -1.0, 2.0])  # a zero and a negative pivot: those directions are frozen, not NaN
    inv = np.asarray(linalg.spd_inverse(jnp.asarray(K, jnp.float32)))
    assert np.isfinite(inv).all()
    np.testing.assert_allclose(np.diag(inv), [1.0, 0.0, 0.0, 0.5], atol=1e-6)
    L, Li = map(np.asarray, linalg.cholesky_and_inverse(jnp.asarray(K, jnp.float32)))
    assert np.isfinite(L).all() and np.isfinite(Li).all()
    np.testing.assert_allclose(np.diag(L), np.diag(np.asarray(linalg.cholesky(jnp.asarray(K, jnp.float32)))))
    np.testing.assert_allclose(np.diag(Li), [1.0, 0.0, 0.0, 0.5**0.5], atol=1e-6)


def test_compiles_without_while_loops():
    """The point of the module: no pivot loops (jnp.linalg.solve has one per column)."""
    K = jnp.asarray(_spd(np.random.default_rng(0), 12, 10.0), jnp.float32)
    ours = jax.jit(jax.vmap(lambda k: (linalg.spd_inverse(k), linalg.cholesky_and_inverse(k),
                                       linalg.sym3_inverse(k[:3, :3])))).lower(
        jnp.stack([K, K])).compile().as_text()
    ref = jax.jit(jax.vmap(lambda k: jnp.linalg.solve(k, jnp.eye(12)))).lower(jnp.stack([K, K])).compile().as_text()
    assert " while(" not in ours and "custom-call" not in ours
    assert " while(" in ref or "custom-call" in ref  # the library form loops (CPU: LAPACK custom call or a loop)
