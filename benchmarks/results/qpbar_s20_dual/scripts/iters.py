"""iters.py rec.npz ost.npy K [K ...]: the dual finish alone (qp.dual.finish, float32, from the cost's minimiser) on
every non-flight recorded QP: iterations used (changes of the working set) per phase, converged / infeasible
flags against float64 OSQP's status, worst bound violation of the feasible ones."""
import sys, functools, numpy as np, jax, jax.numpy as jnp
sys.path.insert(0, 'benchmarks')
from qp_inloop import PHASES
from mjx_jump.qp import core, dual
from mjx_jump.qp.ops import mm
from mjx_jump.linalg import cholesky_and_inverse
r = dict(np.load(sys.argv[1])); ost = np.load(sys.argv[2])
sel = r['phase'] != 2
feas = (ost == 'solved')[sel]
ph = r['phase'][sel]


def one(P, q, A, l, u, K):
    P, q, A, l, u, bad, fl, fu, eq = core.standardize(P, q, A, l, u)
    A = jnp.where((~(fl | fu))[:, None], 0.0, A)
    return dual.finish(P, q, A, l, u, eq, fl, fu, iters=K, unroll=False, mm=mm,
                       chol_inv=lambda K, u: cholesky_and_inverse(K, unroll=u))


args = [jnp.asarray(r[k][sel], jnp.float32) for k in ('P', 'q', 'A', 'l', 'u')]
for K in map(int, sys.argv[3:]):
    x, y, conv, inf, used = (np.asarray(v) for v in jax.jit(jax.vmap(functools.partial(one, K=K)))(*args))
    x = x.astype(np.float64)
    Ax = np.einsum('bij,bj->bi', r['A'][sel].astype(np.float64), x)
    with np.errstate(invalid='ignore'):
        v = np.nan_to_num(np.maximum(np.maximum(Ax - r['u'][sel], r['l'][sel] - Ax), 0)).max(1)
    err = np.abs(x - r['x_ref'][sel]).max(1)
    print(f'K={K}: {sel.sum()} non-flight QPs ({feas.sum()} feasible): converged {int(conv[feas].sum())}/{feas.sum()}, '
          f'infeasible flagged on feasible {int(inf[feas].sum())}, on QPs OSQP did not solve (infeasible or max-iter) {int(inf[~feas].sum())}/{(~feas).sum()}; '
          f'feasible: viol>0.01 {int((v[feas] > 0.01).sum())}, worst viol {v[feas].max():.3g}, worst err {err[feas].max():.3g}; '
          f'non-finite {int((~np.isfinite(x).all(1)).sum())}; infeasible QPs: worst |x| {np.abs(x[~feas]).max() if (~feas).any() else 0:.3g}')
    q = lambda a: f'median {np.median(a):.0f} p99 {np.quantile(a, .99):.0f} max {a.max()}'
    print('  iterations used, feasible:', q(used[feas]), ' hist', np.bincount(used[feas]).tolist())
    for p in np.unique(ph):
        s = feas & (ph == p)
        print(f'  {PHASES[p]:>18} ({s.sum()}): {q(used[s])}, not converged {int((~conv[s]).sum())}, viol>0.01 {int((v[s] > 0.01).sum())}')
