"""fixture.py A.npz ost.npy floor.npy sol.npz out.npz: tests/data/qp_dual_hard.npz: recorded QPs where active_set
violates a bound by > 0.01 (the worst per phase: 3 stance, 2 lift-off, 2 touch-down with some feet, 1 partial) and
two that float64 OSQP certifies infeasible."""
import sys, numpy as np
sys.path.insert(0, 'benchmarks')
from qp_inloop import PHASES
r = dict(np.load(sys.argv[1])); ost = np.load(sys.argv[2]); fl = np.load(sys.argv[3]); d = np.load(sys.argv[4])
x = d['active_set|x']
A = r['A'].astype(np.float64)
Ax = np.einsum('bij,bj->bi', A, x)
with np.errstate(invalid='ignore'):
    v = np.nan_to_num(np.maximum(np.maximum(Ax - r['u'], r['l'] - Ax), 0)).max(1)
feas = (ost == 'solved') & (r['phase'] != 2)
pick = []
for ph, k in ((0, 3), (1, 2), (4, 2), (5, 1)):
    c = np.flatnonzero(feas & (r['phase'] == ph) & (v > 0.01))
    pick += list(c[np.argsort(-v[c])][:k])
inf = np.flatnonzero(ost == 'primal infeasible')
pick += [inf[0], inf[len(inf) // 2]]
pick = np.array(pick)
out = {k: r[k][pick] for k in ('P', 'q', 'A', 'l', 'u', 'warm_x', 'warm_y', 'warm_rho', 'x_ref', 'phase', 'step')}
out.update(floor=fl[pick], feasible=feas[pick], viol_active_set=v[pick])
print('picked', pick, [PHASES[p] for p in r['phase'][pick]], 'active_set viol', v[pick].round(3), 'floor', fl[pick].round(2))
np.savez_compressed(sys.argv[5], **out)
