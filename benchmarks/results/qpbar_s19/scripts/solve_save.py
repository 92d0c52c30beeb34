"""Solve a recording under configs and save x, status per config: solve_save.py rec.npz out.npz cfg..."""
import sys, numpy as np
sys.path.insert(0, 'benchmarks')
import qp_inloop as Q
rec = dict(np.load(sys.argv[1]))
out = {}
for name in sys.argv[3:]:
    x, st, b = Q.solve_config(rec, name)
    out[name + '|x'] = x; out[name + '|st'] = st
    print(name, 'batch ms', b * 1e3, flush=True)
np.savez(sys.argv[2], **out)
