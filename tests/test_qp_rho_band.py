"""QPOptions.rho_carry_band / WBCConfig.qp_rho_band: ADMM's penalty carried across solves kept within a band around
options.rho. Without it, solves whose constrained rows are all inactive (a quiet stance) hand on a rho set by a
rounding-level primal residual, and the next QP with active rows (a contact change) starts from a vanishing
penalty."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import qp
from mjx_jump.config import ConfigError, WBCConfig

B, BAND = 16, 10.0


def _sequence(band, n_quiet):
    """float64: n_quiet solves of WBC stance QPs with every bound widened (no row active), then the QPs themselves,
    each warm-started (x, y, rho) from the one before. Returns (the carried rho after each solve (n_quiet + 1, B),
    the last solve's max |x - x_ref| per problem)."""
    from test_qp import make_wbc_problem
    rng = np.random.default_rng(5)
    P, q, A, l, u = (np.stack(a) for a in zip(*[make_wbc_problem(rng, n_swing=0) for _ in range(B)]))
    lw, uw = np.where(np.isfinite(l), l - 1e3, l), np.where(np.isfinite(u), u + 1e3, u)
    o = qp.QPOptions(rho_carry_band=band)
    solve = jax.jit(jax.vmap(lambda *a: qp.solve(*a[:5], iters=20, impl="admm", warm_start=a[5], options=o)))
    ref = np.asarray(jax.jit(jax.vmap(functools.partial(qp.solve, iters=25, impl="library")))(P, q, A, l, u).x)
    z = lambda *s: jnp.zeros((B,) + s)
    w = qp.QPSolution(x=z(12), y=z(32), prim_res=z(), dual_res=z(), status=z().astype(jnp.int32),
                      iterations=z().astype(jnp.int32), rho=z())  # rho 0 = unset: the first solve uses options.rho
    rhos = []
    for k in range(n_quiet + 1):
        w = solve(P, q, A, *((lw, uw) if k < n_quiet else (l, u)), w)
        rhos.append(np.asarray(w.rho))
    return np.array(rhos), np.abs(np.asarray(w.x) - ref).max(1)


def test_rho_band_keeps_carried_rho_and_the_contact_change_solve():
    with jax.enable_x64(True):
        rho_free, err_free = _sequence(0.0, 3)
        rho_band, err_band = _sequence(BAND, 3)
    print(f"\n[rho band {BAND:g}] carried rho min no band {rho_free.min():.1e}, band {rho_band.min():.1e}; "
          f"active solve's worst |x - x_ref| no band {err_free.max():.1f} N, band {err_band.max():.1f} N")
    # without the band the quiet solves walk rho far below options.rho (the rule reads a rounding-level residual)
    assert rho_free.min() < 1e-3
    assert np.all((rho_band >= 1.0 / BAND * (1 - 1e-9)) & (rho_band <= BAND * (1 + 1e-9)))
    assert err_band.max() < 0.6 * err_free.max()


def test_rho_band_is_validated_and_reaches_the_solver():
    for bad in (0.5, -1.0, float("inf"), True):
        with pytest.raises(ValueError, match="rho_carry_band"):
            qp.QPOptions(rho_carry_band=bad)
    with pytest.raises(ConfigError, match="qp_rho_band"):
        WBCConfig(qp_rho_band=0.5).validate()
    assert WBCConfig().qp_rho_band == 0.0 and qp.QPOptions().rho_carry_band == 0.0  # off by default
    # band 1: a carried rho far from options.rho comes back as options.rho (the rule's step clipped to the band)
    from test_qp import make_wbc_problem
    P, q, A, l, u = make_wbc_problem(np.random.default_rng(0), n_swing=0)
    z = jnp.zeros(())
    w = qp.QPSolution(x=jnp.zeros(12), y=jnp.zeros(32), prim_res=z, dual_res=z, status=jnp.zeros((), jnp.int32),
                      iterations=jnp.zeros((), jnp.int32), rho=jnp.asarray(1e-5))
    args = [jnp.asarray(a, jnp.float32) for a in (P, q, A, l, u)]
    out = qp.solve(*args, iters=10, impl="admm", warm_start=w, options=qp.QPOptions(rho=0.3, rho_carry_band=1.0))
    assert float(out.rho) == pytest.approx(0.3)
    free = qp.solve(*args, iters=10, impl="admm", warm_start=w, options=qp.QPOptions(rho=0.3))
    assert float(free.rho) < 0.03
