"""brk.py rec.npz sol.npz osqpst.npy floor.npy CONFIG out_idx.npy: the QPs where CONFIG violates a bound by > 0.01 or misses by more than max(1 N, 3 x floor); their phase, cycle step, kind and active rows."""
import sys, numpy as np
sys.path.insert(0, 'benchmarks')
from qp_inloop import PHASES, PYRAMID, NORMAL, TORQUE
r = dict(np.load(sys.argv[1])); d = np.load(sys.argv[2]); ost = np.load(sys.argv[3]); fl = np.load(sys.argv[4]); name = sys.argv[5]
feas = (ost == 'solved') & (r['phase'] != 2)
A, l, u, xr = r['A'].astype(np.float64), r['l'], r['u'], r['x_ref']
def viol(x):
    Ax = np.einsum('bij,bj->bi', A, x)
    with np.errstate(invalid='ignore'):
        return np.nan_to_num(np.maximum(np.maximum(Ax - u, l - Ax), 0))
Axr = np.einsum('bij,bj->bi', A, xr)
with np.errstate(invalid='ignore'):
    act = (np.abs(Axr - u) < 1e-4 * (1 + np.abs(u))) | (np.abs(Axr - l) < 1e-4 * (1 + np.abs(l)))
x = d[name + '|x']; v = viol(x); err = np.abs(x - xr).max(1)
lib = np.abs(d['library20|x'] - xr).max(1)
print('library20 err/floor ratio over feasible QPs with floor>0: p99', np.quantile((lib / np.maximum(fl, 1e-9))[feas], .99), 'max', (lib / np.maximum(fl, 1e-9))[feas].max(),
      '; err > max(1, 3 floor):', (feas & (lib > np.maximum(1, 3 * fl))).sum())
above = feas & (err > np.maximum(1.0, 3 * fl))
vb = feas & (v.max(1) > 0.01)
print(name, 'viol>0.01:', vb.sum(), ' err > max(1 N, 3 floor):', above.sum(), ' union', (vb | above).sum(), ' strict bar breaks', (feas & ((err > 1) | (v.max(1) > 0.01))).sum())
b = vb | above
kind = np.where(v[:, TORQUE].max(1) > 0.01, 'torque', np.where(v[:, PYRAMID].max(1) > 0.01, 'pyramid', np.where(v[:, NORMAL].max(1) > 0.01, 'normal', 'err-only')))
nact = act.sum(1); ntq = act[:, TORQUE].sum(1)
print('by phase:', {PHASES[p]: int((b & (r['phase'] == p)).sum()) for p in range(6)})
print('by kind of worst violation:', {k: int((b & (kind == k)).sum()) for k in ('torque', 'pyramid', 'normal', 'err-only')})
print('ref active rows among breaks: median', np.median(nact[b]), 'max', nact[b].max(), '; with torque rows active:', int((b & (ntq > 0)).sum()), '; among all feasible: median', np.median(nact[feas]))
cyc = r['step'] % 500
print('time in cycle (steps of 2 ms) hist of breaks:', np.histogram(cyc[b], bins=[0, 50, 100, 150, 200, 225, 240, 250, 400, 450, 475, 500])[0].tolist(), ' bins [0,50,100,150,200,225,240,250,400,450,475,500]')
print('env of breaks', np.bincount(r['env'][b]))
np.save(sys.argv[6], np.flatnonzero(b))
