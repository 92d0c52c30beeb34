"""sub.py rec.npz idx.npy floor.npy cfg...: on the subset, per config: #viol>0.01, #err>max(1,3 floor), worst err, worst viol, MAX_ITER."""
import sys, numpy as np
sys.path.insert(0, 'benchmarks')
import qp_inloop as Q
r = dict(np.load(sys.argv[1])); idx = np.load(sys.argv[2]); fl = np.load(sys.argv[3])[idx]
rec = {k: v[idx] for k, v in r.items()}
A, l, u, xr = rec['A'].astype(np.float64), rec['l'], rec['u'], rec['x_ref']
for name in sys.argv[4:]:
    x, st, _ = Q.solve_config(rec, name)
    fin = np.all(np.isfinite(x), 1); x = np.where(fin[:, None], x, 0)
    Ax = np.einsum('bij,bj->bi', A, x)
    with np.errstate(invalid='ignore'):
        v = np.nan_to_num(np.maximum(np.maximum(Ax - u, l - Ax), 0)).max(1)
    err = np.abs(x - xr).max(1)
    print(f"{name:>70}: n {len(idx)} viol>0.01 {int((v > 0.01).sum()):4d}  err>max(1,3fl) {int((err > np.maximum(1, 3 * fl)).sum()):4d}  "
          f"err>1 {int((err > 1).sum()):4d}  worst err {err.max():7.3g} viol {v.max():8.3g}  MAX_ITER {int((st == 1).sum())} nonfinite {int((~fin).sum())}", flush=True)
