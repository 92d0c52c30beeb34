"""osqpstat.py rec.npz out.npy: float64 OSQP's status per recorded QP (eps 1e-9): solved / primal infeasible / max iterations."""
import sys, numpy as np, osqp, scipy.sparse as sp
sys.path.insert(0, 'benchmarks')
from qp_bench import _quiet_fd1
r = dict(np.load(sys.argv[1]))
P, q, A, l, u = (r[k].astype(np.float64) for k in ("P", "q", "A", "l", "u"))
st = []
for i in range(len(q)):
    lo, hi = np.where(l[i] <= -1e20, -np.inf, l[i]), np.where(u[i] >= 1e20, np.inf, u[i])
    s = osqp.OSQP(); Pi = 0.5 * (P[i] + P[i].T)
    s.setup(P=sp.csc_matrix(np.triu(Pi)), q=q[i], A=sp.csc_matrix(A[i]), l=lo, u=hi, eps_abs=1e-9, eps_rel=1e-9,
            polishing=True, max_iter=200000, verbose=False)
    with _quiet_fd1():
        res = s.solve(raise_error=False)
    st.append(res.info.status)
st = np.array(st)
vals, cnt = np.unique(st, return_counts=True); print(dict(zip(vals, cnt)))
np.save(sys.argv[2], st)
