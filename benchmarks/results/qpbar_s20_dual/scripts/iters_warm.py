"""iters_warm.py rec.npz ost.npy K THRESH...: the dual finish with ADMM 20's guess (from the recorded warm start, as
the WBC runs it) as the preferred order of adds: rows with |y| > THRESH x max|y| at their side; iterations used on
the feasible non-flight QPs, and whether it converged (against the cold order). Needs qp.dual.finish's
prefer_u / prefer_l arguments, which were removed after this measurement: run it at commit dda14f5."""
import sys, functools, numpy as np, jax, jax.numpy as jnp
sys.path.insert(0, 'benchmarks')
import qp_inloop as Q
from mjx_jump import qp
from mjx_jump.qp import core, dual
from mjx_jump.qp.ops import mm
from mjx_jump.linalg import cholesky_and_inverse
r = dict(np.load(sys.argv[1])); ost = np.load(sys.argv[2]); K = int(sys.argv[3])
sel = (r['phase'] != 2) & (ost == 'solved')
rec = {k: v[sel] for k, v in r.items()}
_, _, _ = None, None, None
kw = Q.config_kwargs('admm20'); kw.pop('warm')


def one(P, q, A, l, u, wx, wy, wr, th):
    z = jnp.zeros((), P.dtype)
    ws = qp.QPSolution(x=wx, y=wy, prim_res=z, dual_res=z, status=jnp.zeros((), jnp.int32),
                       iterations=jnp.zeros((), jnp.int32), rho=wr)
    y0 = qp.solve(P, q, A, l, u, warm_start=ws, **kw).y
    P, q, A, l, u, bad, fl, fu, eq = core.standardize(P, q, A, l, u)
    A = jnp.where((~(fl | fu))[:, None], 0.0, A)
    big = th * jnp.max(jnp.abs(y0))
    pu, pl = (fu & (y0 > big), fl & (y0 < -big)) if th >= 0 else (None, None)
    return dual.finish(P, q, A, l, u, eq, fl, fu, iters=K, unroll=False, mm=mm,
                       chol_inv=lambda K, u: cholesky_and_inverse(K, unroll=u), prefer_u=pu, prefer_l=pl)


args = [jnp.asarray(rec[k], jnp.float32) for k in ('P', 'q', 'A', 'l', 'u', 'warm_x', 'warm_y', 'warm_rho')]
for th in map(float, sys.argv[4:]):
    x, y, conv, inf, used = (np.asarray(v) for v in jax.jit(jax.vmap(functools.partial(one, th=th)))(*args))
    x = x.astype(np.float64)
    v = np.nan_to_num(np.maximum(np.maximum(np.einsum('bij,bj->bi', rec['A'].astype(np.float64), x) - rec['u'],
                                                      rec['l'] - np.einsum('bij,bj->bi', rec['A'].astype(np.float64), x)), 0)).max(1)
    print(f'thresh {th} (<0: cold order): converged {conv.sum()}/{len(conv)}, viol>0.01 {(v > 0.01).sum()}, worst err '
          f'{np.abs(x - rec["x_ref"]).max():.3g}; used median {np.median(used):.0f} p99 {np.quantile(used, .99):.0f} '
          f'max {used.max()} mean {used.mean():.2f}; hist {np.bincount(used).tolist()}', flush=True)
