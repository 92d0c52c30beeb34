"""trace.py rec.npz idx.npy N SWAPS sol.npz [--verbose]: numpy float64 emulation of the polish (2 primal-dual passes, then SWAPS single changes, exact KKT by lstsq) on the first N violating QPs; prints a summary (rank-deficient working sets, repeated working sets, final violation) and, with --verbose, each QP's working sets."""
import sys, numpy as np, jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
from mjx_jump import qp
verbose = '--verbose' in sys.argv
r = dict(np.load(sys.argv[1])); idx = np.load(sys.argv[2])
d = np.load(sys.argv[5])  # solve_save.py output holding 'active_set|x'
A_all, l_all, u_all, xr_all = r['A'].astype(np.float64), r['l'].astype(np.float64), r['u'].astype(np.float64), r['x_ref']
x_as = d['active_set|x']
def viol(A, l, u, x):
    Ax = A @ x
    with np.errstate(invalid='ignore'):
        return np.nan_to_num(np.maximum(np.maximum(Ax - u, l - Ax), 0))
# pick violating ones
cands = [i for i in idx if viol(A_all[i], l_all[i], u_all[i], x_as[i]).max() > 0.01][:int(sys.argv[3])]
res = []
for i in cands:
    P, q, A, l, u = (r[k][i].astype(np.float64) for k in ("P", "q", "A", "l", "u"))
    P = 0.5 * (P + P.T)
    fu, fl = u < 1e20, l > -1e20
    z = jnp.zeros(())
    ws = qp.QPSolution(x=jnp.asarray(r['warm_x'][i], jnp.float64), y=jnp.asarray(r['warm_y'][i], jnp.float64), prim_res=z, dual_res=z, status=jnp.zeros((), jnp.int32), iterations=jnp.zeros((), jnp.int32), rho=jnp.asarray(r['warm_rho'][i], jnp.float64))
    s = qp.solve(*(jnp.asarray(v) for v in (P, q, A, l, u)), iters=20, impl='admm', warm_start=ws)
    x, y = np.asarray(s.x), np.asarray(s.y)
    def eqqp(W_u, W_l):
        rows = np.flatnonzero(W_u | W_l); b = np.where(W_u, u, l)[rows]
        Aw = A[rows]; n = len(q); k = len(rows)
        K = np.block([[P, Aw.T], [Aw, np.zeros((k, k))]])
        sol = np.linalg.lstsq(K, np.concatenate([-q, b]), rcond=None)[0]
        yy = np.zeros(len(l)); yy[rows] = sol[n:]
        return sol[:n], yy, np.linalg.matrix_rank(Aw) if k else 0, k
    xr = xr_all[i]
    Axr = A @ xr
    act_ref = (np.abs(Axr - u) < 1e-4 * (1 + np.abs(u))) | (np.abs(Axr - l) < 1e-4 * (1 + np.abs(l)))
    seen = []; over = False; cyc = False
    if verbose: print(f"QP {i} env {r['env'][i]} step {r['step'][i]} ({r['step'][i] % 500} in cycle) phase {r['phase'][i]}: ref active {np.flatnonzero(act_ref).tolist()} rank {np.linalg.matrix_rank(A[act_ref])}")
    if verbose: print('   admm20 viol', viol(A, l, u, x).max().round(3), 'err', np.abs(x - xr).max().round(2), 'y>0 rows', np.flatnonzero(y > 1e-6).tolist(), 'y<0', np.flatnonzero(y < -1e-6).tolist())
    Wu, Wl = fu & (y > 0), fl & (y < 0)
    for p in range(2):
        Ax = A @ x
        Wu = fu & (y + (Ax - np.where(fu, u, 0)) > 0); Wl = fl & ~Wu & (y + (Ax - np.where(fl, l, 0)) < 0)
        x, y, rk, k = eqqp(Wu, Wl)
        p1v = viol(A, l, u, x).max()
        if verbose: print(f'   pass {p}: W {np.flatnonzero(Wu | Wl).tolist()} (k {k} rank {rk}) viol {viol(A, l, u, x).max():.3g} err {np.abs(x - xr).max():.3g}')
    for sw in range(int(sys.argv[4])):
        Ax = A @ x
        free_u, free_l = fu & ~Wu & ~Wl, fl & ~Wu & ~Wl
        vu = np.where(free_u, Ax - u, -np.inf); vl = np.where(free_l, l - Ax, -np.inf); v = np.maximum(vu, vl)
        wrong = np.where(Wu, -y, np.where(Wl, y, -np.inf))
        iv, iw = np.argmax(v), np.argmax(wrong)
        if v[iv] > 1e-6:
            op = f'+{iv}'; (Wu if vu[iv] >= vl[iv] else Wl)[iv] = True
        elif wrong[iw] > 1e-6:
            op = f'-{iw}'; Wu[iw] = False; Wl[iw] = False
        else:
            if verbose: print(f'   swap {sw}: converged')
            break
        x, y, rk, k = eqqp(Wu, Wl)
        key = tuple(np.flatnonzero(Wu | Wl)) + tuple(np.flatnonzero(Wl)); cyc |= key in seen; seen.append(key); over |= k > rk
        if verbose: print(f'   swap {sw}: {op:>4} W {np.flatnonzero(Wu | Wl).tolist()} (k {k} rank {rk}) viol {viol(A, l, u, x).max():.3g} err {np.abs(x - xr).max():.3g}')

    res.append((r['step'][i] % 500, r['phase'][i], act_ref[20:].any(), p1v, over, cyc, viol(A, l, u, x).max(), np.abs(x - xr).max()))
R = np.array(res, dtype=float)
print('n', len(R), 'ref torque row active', int(R[:, 2].sum()), '| PDAS pass-2 result viol > 1 N:', int((R[:, 3] > 1).sum()),
      '| working set with more rows than its rank:', int(R[:, 4].sum()), '| a working set repeated (cycling):', int(R[:, 5].sum()),
      '| final viol > 0.01:', int((R[:, 6] > 0.01).sum()), '| cycling among those', int(((R[:, 6] > 0.01) & (R[:, 5] > 0)).sum()),
      '| rank-deficient among those', int(((R[:, 6] > 0.01) & (R[:, 4] > 0)).sum()))
