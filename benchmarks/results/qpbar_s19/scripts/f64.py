"""f64.py rec.npz idx.npy floor.npy 64|32 CONFIG...: the subset idx solved by qp.solve in float64 (jax_enable_x64) or float32, from the recorded warm starts."""
import sys, numpy as np, jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
sys.path.insert(0, 'benchmarks')
import qp_inloop as Q
from mjx_jump import qp
r = dict(np.load(sys.argv[1])); idx = np.load(sys.argv[2]); fl = np.load(sys.argv[3])[idx]
rec = {k: v[idx] for k, v in r.items()}
A, l, u, xr = rec['A'].astype(np.float64), rec['l'], rec['u'], rec['x_ref']
dt = jnp.float64 if sys.argv[4] == '64' else jnp.float32
for name in sys.argv[5:]:
    kw = Q.config_kwargs(name); kw.pop('warm')
    def one(P, q, A_, l_, u_, wx, wy, wr):
        z = jnp.zeros((), P.dtype)
        ws = qp.QPSolution(x=wx, y=wy, prim_res=z, dual_res=z, status=jnp.zeros((), jnp.int32), iterations=jnp.zeros((), jnp.int32), rho=wr)
        return qp.solve(P, q, A_, l_, u_, warm_start=ws, **kw)
    sol = jax.jit(jax.vmap(one))(*(jnp.asarray(rec[k], dt) for k in ("P", "q", "A", "l", "u", "warm_x", "warm_y", "warm_rho")))
    x = np.asarray(sol.x, np.float64); st = np.asarray(sol.status)
    Ax = np.einsum('bij,bj->bi', A, x)
    with np.errstate(invalid='ignore'):
        v = np.nan_to_num(np.maximum(np.maximum(Ax - u, l - Ax), 0)).max(1)
    err = np.abs(x - xr).max(1)
    print(f"f{sys.argv[4]} {name:>50}: viol>0.01 {int((v > 0.01).sum()):4d} err>max(1,3fl) {int((err > np.maximum(1, 3 * fl)).sum()):4d} err>1 {int((err > 1).sum()):4d} worst err {err.max():7.3g} viol {v.max():8.3g} MAX_ITER {int((st == 1).sum())}", flush=True)
