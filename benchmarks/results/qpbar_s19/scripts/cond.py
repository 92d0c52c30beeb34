"""cond.py rec.npz sol.npz osqpst.npy: conditioning of the stance QPs and the objective gap of the misses."""
import sys, numpy as np
r = dict(np.load(sys.argv[1])); d = np.load(sys.argv[2]); ost = np.load(sys.argv[3])
P, q = r['P'].astype(np.float64), r['q'].astype(np.float64); xr = r['x_ref']
f = lambda x: 0.5 * np.einsum('bi,bij,bj->b', x, P, x) + np.einsum('bi,bi->b', q, x)
fr = f(xr)
ev = np.linalg.eigvalsh(0.5 * (P + P.transpose(0, 2, 1)))
st = r['phase'] == 0
print('stance P eig min/max (median over QPs):', np.median(ev[st, 0]), np.median(ev[st, -1]), 'cond median', np.median(ev[st, -1] / ev[st, 0]))
for name in ['library20', 'active_set']:
    x = d[name + '|x']; err = np.abs(x - xr).max(1)
    gap = f(x) - fr
    sel = st & (ost == 'solved') & (err > 1)
    print(name, 'stance err>1:', sel.sum(), 'objective gap median', np.median(gap[sel]), 'p90', np.quantile(gap[sel], .9), '|fr| median', np.median(np.abs(fr[sel])))
    # error along small eigvec direction
    i = np.flatnonzero(sel)[:5]
    for j in i:
        w, V = np.linalg.eigh(0.5 * (P[j] + P[j].T)); dx = x[j] - xr[j]
        c = V.T @ dx
        print('  step', r['step'][j], 'err', err[j].round(2), 'eig', w[:3].round(5), 'dx in eigbasis |c| first 3', np.abs(c[:3]).round(2), 'rest max', np.abs(c[3:]).max().round(3), 'gap', gap[j])
