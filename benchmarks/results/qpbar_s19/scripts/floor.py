"""Per-QP float32 data floor: float64 OSQP on (P, q, A, l, u) with each entry perturbed by a relative 2^-23 (one
float32 ulp, random sign), 2 draws; floor = max |x_pert - x_ref|."""
import sys, numpy as np, osqp, scipy.sparse as sp
sys.path.insert(0, 'benchmarks')
from qp_bench import _quiet_fd1
r = dict(np.load(sys.argv[1])); ost = np.load(sys.argv[2])
P, q, A, l, u = (r[k].astype(np.float64) for k in ("P", "q", "A", "l", "u"))
rng = np.random.default_rng(0)
fl = np.zeros(len(q)); eps = 2.0 ** -23
for i in range(len(q)):
    if ost[i] != 'solved' or r['phase'][i] == 2:
        continue
    lo, hi = np.where(l[i] <= -1e20, -np.inf, l[i]), np.where(u[i] >= 1e20, np.inf, u[i])
    for _ in range(2):
        pert = lambda M: M * (1 + eps * rng.choice([-1.0, 1.0], M.shape))
        Pp = pert(P[i]); Pp = 0.5 * (Pp + Pp.T)
        s = osqp.OSQP()
        s.setup(P=sp.csc_matrix(np.triu(Pp)), q=pert(q[i]), A=sp.csc_matrix(pert(A[i])), l=pert(lo), u=pert(hi),
                eps_abs=1e-9, eps_rel=1e-9, polishing=True, max_iter=200000, verbose=False)
        with _quiet_fd1():
            res = s.solve(raise_error=False)
        if res.info.status == 'solved':
            fl[i] = max(fl[i], np.abs(res.x - r['x_ref'][i]).max())
np.save(sys.argv[3], fl)
s = fl > 0
print('floor (N) over', s.sum(), 'QPs: median', np.median(fl[s]), 'p99', np.quantile(fl[s], .99), 'max', fl.max(), '>1 N:', (fl > 1).sum())
