"""stationarity.py rec.npz sol.npz ost.npy: the QPs that OSQP solves but on which qp_polish=dual (sol.npz from solve_save.py) reports
MAX_ITER: their primal residual and |P x + q + A^T y| against OSQP's eps_d (eps 1e-4)."""
import numpy as np, sys, jax, jax.numpy as jnp
sys.path.insert(0,'benchmarks')
from mjx_jump import qp, wbc
r=dict(np.load(sys.argv[1])); d=np.load(sys.argv[2]); ost=np.load(sys.argv[3])
idx=np.flatnonzero((d['dual|st']==1)&(ost=='solved'))
rec={k:v[idx] for k,v in r.items()}
def one(P,q,A,l,u,wx,wy,wr):
    z=jnp.zeros((),P.dtype)
    ws=qp.QPSolution(x=wx,y=wy,prim_res=z,dual_res=z,status=jnp.zeros((),jnp.int32),iterations=jnp.zeros((),jnp.int32),rho=wr)
    return qp.solve(P,q,A,l,u,iters=20,impl='admm',warm_start=ws,options=wbc.QP_POLISH['dual'])
s=jax.jit(jax.vmap(one))(*(jnp.asarray(rec[k],jnp.float32) for k in ('P','q','A','l','u','warm_x','warm_y','warm_rho')))
x=np.asarray(s.x,np.float64); y=np.asarray(s.y,np.float64)
P,q,A=(rec[k].astype(np.float64) for k in ('P','q','A'))
Px=np.einsum('bij,bj->bi',P,x); Aty=np.einsum('bji,bj->bi',A,y)
dr=np.abs(Px+q+Aty).max(1); epsd=1e-4+1e-4*np.maximum(np.maximum(np.abs(Px).max(1),np.abs(Aty).max(1)),np.abs(q).max(1))
print(len(idx),'prim_res max',float(np.asarray(s.prim_res).max()),'dual_res/eps_d: median',np.median(dr/epsd),'max',(dr/epsd).max(), 'rel stationarity median', np.median(dr/np.abs(Px).max(1)))
