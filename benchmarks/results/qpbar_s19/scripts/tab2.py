"""tab2.py rec.npz osqpst.npy floor.npy sol.npz out.json: per phase over feasible non-flight QPs: worst/p99 error, violations, and the counts violating / above the floor / breaking the strict bar."""
import sys, json, numpy as np
sys.path.insert(0, 'benchmarks')
from qp_inloop import PHASES, PYRAMID, NORMAL, TORQUE
r = dict(np.load(sys.argv[1])); ost = np.load(sys.argv[2]); fl = np.load(sys.argv[3]); d = np.load(sys.argv[4])
feas = (ost == 'solved') & (r['phase'] != 2)
A, l, u, xr = r['A'].astype(np.float64), r['l'], r['u'], r['x_ref']
sols = {'inloop': r['x'].astype(np.float64), **{k[:-2]: d[k] for k in d.files if k.endswith('|x')}}
out = {'feasible_nonflight': int(feas.sum()), 'osqp_primal_infeasible': int((ost == 'primal infeasible').sum()),
       'osqp_max_iter': int((ost == 'maximum iterations reached').sum()),
       'floor_N': {'median': float(np.median(fl[feas])), 'p99': float(np.quantile(fl[feas], .99)), 'max': float(fl[feas].max()), 'n_over_1N': int((fl[feas] > 1).sum())}, 'configs': {}}
for name, x in sols.items():
    Ax = np.einsum('bij,bj->bi', A, x)
    with np.errstate(invalid='ignore'):
        v = np.nan_to_num(np.maximum(np.maximum(Ax - u, l - Ax), 0))
    err = np.abs(x - xr).max(1)
    res = {}
    for p in [None, 0, 1, 3, 4, 5]:
        s = feas & (True if p is None else r['phase'] == p)
        res['all' if p is None else PHASES[p]] = {'n': int(s.sum()), 'err_max': float(err[s].max()), 'err_p99': float(np.quantile(err[s], .99)),
            'viol_pyr': float(v[s][:, PYRAMID].max()), 'viol_nrm': float(v[s][:, NORMAL].max()), 'viol_trq': float(v[s][:, TORQUE].max()),
            'n_strict_break': int((s & ((err > 1) | (v.max(1) > 0.01))).sum()), 'n_viol_break': int((s & (v.max(1) > 0.01)).sum()),
            'n_above_floor': int((s & (err > np.maximum(1, 3 * fl))).sum())}
    out['configs'][name] = res
    a = res['all']; print(f"{name:>44}: err {a['err_max']:.3g}/{a['err_p99']:.3g} viol {a['viol_pyr']:.2g}/{a['viol_nrm']:.2g}/{a['viol_trq']:.2g} strict {a['n_strict_break']} viol {a['n_viol_break']} abovefloor {a['n_above_floor']}")
json.dump(out, open(sys.argv[5], 'w'), indent=1)
