"""The ADMM QP (qp.admm.solve with its polish) as ONE Pallas kernel per block of problems: impl="admm_kernel".

Meant for GPUs. Under vmap every step of the XLA solver is its own kernel launch or fusion (many per solve, most
with the active-set polish), so a batch of tiny QPs is bound by launches, not arithmetic. Here the whole solve of
`options.kernel_block` problems (set-up, iterations, polish, residuals, status) runs in one Triton program, and
the batch is one `pallas_call` (one launch). On a CPU the kernel runs in Pallas's interpreter (interpret=None picks
it where the default backend is the CPU): the same computation, for tests and CPU users, not fast.

The kernel runs `admm.solve` itself, with `admm.Prims` replaced by `KERNEL`: the Triton lowering takes only
power-of-two arrays and has no value slicing, gathers or boolean reductions, so these forms extract entries,
rows, columns and diagonals by iota masks and sums (exact: one term and zeros), reduce booleans as int32 min/max,
and keep the iteration matrix as its four blocks ([x; z] has n + m entries, not a power of two). Problems are
padded to power-of-two sizes first: extra variables with no rows and curvature max |diag P| (which leaves the
preconditioner's shift, and so the real variables' iteration, unchanged; they stay exactly 0), extra rows free
(dropped by the solver). Results match the XLA path to float32 round-off (the blocks sum in another order).

Batching: `qp.solve` solves one problem and callers vmap it; a pallas_call wants the batch. `solve` is a
jax.custom_batching.custom_vmap whose batching rule calls the batched kernel on the whole vmapped batch (unbatched
arguments broadcast), and the batched entry is itself a custom_vmap that flattens an outer vmap into its batch,
so nested vmaps still make one launch. Without vmap the one problem is a batch of one. custom_vmap has no
differentiation rule: the QP is not differentiated through (the controller's training is derivative-free).

Not supported in the kernel (ValueError): polish_update="rank1" (its stacked [P; A] matrix has n + m rows),
linsolve other than "inv" with a polish, matvec="unroll" (column slices), and matmul="dot" with kernel_block > 1
(Triton dots are 2-D: with one problem per program the kernel runs without a batch axis, so XLA dots lower).

What the CPU cannot check: that Triton compiles the lowered IR to PTX, its registers and spills (the set-up's
broadcast products are the largest temporaries, which grow with kernel_block), compile time and speed.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from mjx_jump.linalg import _pivot
from mjx_jump.qp import admm, ops
from mjx_jump.qp.core import QPOptions, QPSolution, resolve_unroll

# ---- index-free forms of the few operations admm.Prims abstracts (one matrix / vector; vmapped by the caller).


def _idx(n):
    return jnp.arange(n)


def diag(M):
    """The diagonal of a square M, by an iota mask and a row sum."""
    i = _idx(M.shape[0])
    return jnp.sum(jnp.where(i[:, None] == i[None, :], M, 0.0), 1)


def entry(M, i, j):
    """M[i, j] (i, j static or traced ints) without slicing."""
    r, c = _idx(M.shape[0]), _idx(M.shape[1])
    return jnp.sum(jnp.where((r == i)[:, None] & (c == j)[None, :], M, 0.0))


def col(M, k):
    return jnp.sum(jnp.where((_idx(M.shape[1]) == k)[None, :], M, 0.0), 1)


def row(M, k):
    return jnp.sum(jnp.where((_idx(M.shape[0]) == k)[:, None], M, 0.0), 0)


def at(v, k):
    return jnp.sum(jnp.where(_idx(v.shape[0]) == k, v, 0.0))


def all_(b):
    return jnp.min(b.astype(jnp.int32)) > 0


def any_(b):
    return jnp.max(b.astype(jnp.int32)) > 0


def _tril(M, k=0):
    i = _idx(M.shape[0])
    return jnp.where(i[:, None] + k >= i[None, :], M, 0.0)


def _triu(M, k=0):
    i = _idx(M.shape[0])
    return jnp.where(i[:, None] + k <= i[None, :], M, 0.0)


def _symmetric_from_lower(K):
    return _tril(K) + _tril(K, -1).T


def _loop(n, body, carry, unroll):
    if unroll:
        for k in range(n):
            carry = body(k, carry)
        return carry
    return jax.lax.fori_loop(0, n, body, carry)


def spd_inverse(K, unroll, tol: float = 1e-12):
    """linalg.spd_inverse (the same sweeps and pivots) without slicing."""
    A = _symmetric_from_lower(K)
    idx = _idx(A.shape[0])
    kdiag = diag(K)

    def sweep(k, A):
        d = _pivot(entry(A, k, k), at(kdiag, k), tol)
        c = col(A, k) / d
        on_row, on_col = (idx == k)[:, None], (idx == k)[None, :]
        return jnp.where(on_row | on_col, jnp.where(on_row & on_col, -1.0 / d, A / d),
                         A - c[:, None] * row(A, k)[None, :])
    return -_loop(A.shape[0], sweep, A, unroll)


def chol_inv(K, unroll, tol: float = 1e-12):
    """linalg.cholesky_and_inverse (the same elimination of [K | I]) without slicing: the two halves are kept as
    two n x n matrices, and the pivots gathered by masks."""
    A = _symmetric_from_lower(K)
    n = A.shape[0]
    idx = _idx(n)
    eye = (idx[:, None] == idx[None, :]).astype(A.dtype)
    kdiag = diag(K)

    def eliminate(k, carry):
        Ml, Mr, piv = carry
        d = _pivot(entry(Ml, k, k), at(kdiag, k), tol)
        f = jnp.where(idx > k, col(Ml, k) / d, 0.0)
        return (Ml - f[:, None] * row(Ml, k)[None, :], Mr - f[:, None] * row(Mr, k)[None, :],
                jnp.where(idx == k, d, piv))
    Ml, Mr, piv = _loop(n, eliminate, (A, eye, jnp.ones((n,), A.dtype)), unroll)
    s = 1.0 / jnp.sqrt(piv)
    L = (_triu(Ml, 1) * s[:, None]).T + eye * jnp.sqrt(piv)[None, :]
    return L, _tril(Mr) * s[:, None]


def sweep_inverse(H, tol):
    """ops.sweep_inverse (the same scaled sweeps) without slicing."""
    n = H.shape[0]
    k_ = _idx(n)
    h = diag(H)
    sc = jnp.where(h > 0, 1.0 / jnp.sqrt(jnp.where(h > 0, h, 1.0)), 1.0)
    S = sc[:, None] * H * sc[None, :]
    for k in range(n):
        d = entry(S, k, k)
        dinv = jnp.where(d > tol * jnp.abs(at(h, k) * at(sc, k) ** 2), 1.0 / jnp.where(d > 0, d, 1.0), 0.0)
        c = jnp.where(k_ == k, -1.0, col(S, k))
        S = jnp.where((k_[:, None] == k) | (k_[None, :] == k), 0.0, S) - (c[:, None] * c[None, :]) * dinv
    return -(sc[:, None] * S * sc[None, :])


def _iteration_blocks(Kinv, As, qs, sigma, mm):
    """admm's iteration matrix W = [[Mx], [A Mx]], Mx = [sigma K^-1, K^-1 A^T], as its four blocks."""
    Wxx, Wxv = sigma * Kinv, mm(Kinv, As.T)
    x0 = -ops.mv(Kinv, qs)
    return (Wxx, Wxv, mm(As, Wxx), mm(As, Wxv)), (x0, ops.mv(As, x0))


def _apply_blocks(W, w0, x, v):
    Wxx, Wxv, Wzx, Wzv = W
    return ops.mv(Wxx, x) + ops.mv(Wxv, v) + w0[0], ops.mv(Wzx, x) + ops.mv(Wzv, v) + w0[1]


def _polish_ops(matvec, linsolve):
    if matvec != "reduce" or linsolve != "inv":
        raise ValueError(f"impl='admm_kernel': the polish needs matvec='reduce' and linsolve='inv', got "
                         f"{matvec!r}, {linsolve!r}")
    return dataclasses.replace(ops.fused("reduce", "inv"), factor=sweep_inverse)


KERNEL = admm.Prims(diag=diag, all=all_, any=any_, chol_inv=chol_inv, spd_inverse=spd_inverse,
                    iteration=_iteration_blocks, apply=_apply_blocks, res_mv=ops.mv, res_tmv=ops.tmv,
                    polish_ops=_polish_ops, row=row, col=col, at=at)

# ---- the kernel and its batched entry.

_FIELDS = ("x", "y", "prim_res", "dual_res", "status", "rho")


def _pow2(k):
    return 1 << max(0, (k - 1).bit_length())


def check_options(o: QPOptions):
    """The options the kernel can run (ValueError otherwise)."""
    if o.matvec != "reduce" or (o.matmul != "reduce" and o.kernel_block != 1):
        raise ValueError(f"impl='admm_kernel' needs matvec='reduce', and matmul='reduce' unless kernel_block=1, got "
                         f"{o.matvec!r}, {o.matmul!r}, kernel_block={o.kernel_block}")
    if (o.polish_passes or o.polish_swaps) and (o.polish_update != "refactor" or o.linsolve != "inv"):
        raise ValueError("impl='admm_kernel': the polish runs only with polish_update='refactor' and "
                         f"linsolve='inv', got {o.polish_update!r}, {o.linsolve!r}")


def _pad_problems(P, q, A, l, u, wx, wy, wr, n_p, m_p, N_p):
    """The batch padded to power-of-two sizes (see the module docstring) and to N_p problems (extra problems:
    P = I, no rows)."""
    N, n = q.shape
    m = l.shape[1]
    dt = P.dtype
    d = jnp.max(jnp.abs(jnp.diagonal(P, axis1=1, axis2=2)), 1)
    d = jnp.where(jnp.isfinite(d) & (d > 0), d, 1.0)
    pad_eye = jnp.diag((jnp.arange(n_p) >= n).astype(dt))
    P = jnp.pad(P, ((0, 0), (0, n_p - n), (0, n_p - n))) + d[:, None, None] * pad_eye
    q, A = jnp.pad(q, ((0, 0), (0, n_p - n))), jnp.pad(A, ((0, 0), (0, m_p - m), (0, n_p - n)))
    l = jnp.pad(l, ((0, 0), (0, m_p - m)), constant_values=-jnp.inf)
    u = jnp.pad(u, ((0, 0), (0, m_p - m)), constant_values=jnp.inf)
    wx, wy = jnp.pad(wx, ((0, 0), (0, n_p - n))), jnp.pad(wy, ((0, 0), (0, m_p - m)))
    if N_p > N:
        e = N_p - N
        P = jnp.concatenate([P, jnp.broadcast_to(jnp.eye(n_p, dtype=dt), (e, n_p, n_p))])
        q, A, wx, wy, wr = (jnp.pad(v, ((0, e),) + ((0, 0),) * (v.ndim - 1)) for v in (q, A, wx, wy, wr))
        l = jnp.pad(l, ((0, e), (0, 0)), constant_values=-jnp.inf)
        u = jnp.pad(u, ((0, e), (0, 0)), constant_values=jnp.inf)
    return P, q, A, l, u, wx, wy, wr


def solve_batch(P, q, A, l, u, warm_x=None, warm_y=None, warm_rho=None, *, iters: int = 20, eps_abs: float = 1e-4,
                eps_rel: float = 1e-4, options: QPOptions = QPOptions(), interpret: bool | None = None):
    """admm.solve for a batch of problems (leading axis) in one pallas_call: (x, y, prim_res, dual_res, status,
    rho), each with the batch axis. warm_x / warm_y: the warm start (None: cold); warm_rho: a carried penalty
    (None: not carried; as admm.solve's warm_start.rho). Blocks of options.kernel_block problems per program,
    options.kernel_warps warps (Triton). interpret: Pallas's interpreter (None: where the default backend is the
    CPU)."""
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as plt

    o = resolve_unroll(options)
    check_options(o)
    if interpret is None:
        interpret = jax.default_backend() == "cpu"
    dt = jnp.result_type(P, q, A, l, u, jnp.float32)
    P, q, A, l, u = (jnp.asarray(v, dt) for v in (P, q, A, l, u))
    N, n = q.shape
    m = l.shape[1]
    warm, carry = warm_x is not None, warm_rho is not None
    wx = jnp.zeros((N, n), dt) if warm_x is None else jnp.asarray(warm_x, dt)
    wy = jnp.zeros((N, m), dt) if warm_y is None else jnp.asarray(warm_y, dt)
    wr = jnp.zeros((N,), dt) if warm_rho is None else jnp.asarray(warm_rho, dt)
    B = o.kernel_block
    n_p, m_p, N_p = _pow2(n), _pow2(m), -(-N // B) * B
    args = _pad_problems(P, q, A, l, u, wx, wy, wr, n_p, m_p, N_p)

    def one(P, q, A, l, u, wx, wy, wr):
        z = jnp.zeros((), dt)
        ws = None if not warm else QPSolution(x=wx, y=wy, prim_res=z, dual_res=z, status=jnp.zeros((), jnp.int32),
                                              iterations=jnp.zeros((), jnp.int32), rho=wr if carry else None)
        s = admm.solve(P, q, A, l, u, iters=iters, warm_start=ws, eps_abs=eps_abs, eps_rel=eps_rel, options=o,
                       prims=KERNEL)
        return tuple(getattr(s, f) for f in _FIELDS)

    def kernel(*refs):
        ins, outs = refs[:8], refs[8:]
        if o.matmul == "dot":  # one problem per program, no batch axis: XLA dots lower to 2-D Triton dots
            res = one(*(r[0] for r in ins))
            for ref, v in zip(outs, res):
                ref[0] = v.astype(ref.dtype)
            return
        res = jax.vmap(one)(*(r[...] for r in ins))
        for ref, v in zip(outs, res):
            ref[...] = v.astype(ref.dtype)

    def spec(*shape):
        return pl.BlockSpec((B,) + shape, lambda i, k=len(shape): (i,) + (0,) * k)

    in_specs = [spec(n_p, n_p), spec(n_p), spec(m_p, n_p), spec(m_p), spec(m_p), spec(n_p), spec(m_p), spec()]
    out_shapes = [jax.ShapeDtypeStruct((N_p, n_p), dt), jax.ShapeDtypeStruct((N_p, m_p), dt),
                  jax.ShapeDtypeStruct((N_p,), dt), jax.ShapeDtypeStruct((N_p,), dt),
                  jax.ShapeDtypeStruct((N_p,), jnp.int32), jax.ShapeDtypeStruct((N_p,), dt)]
    out_specs = [spec(n_p), spec(m_p), spec(), spec(), spec(), spec()]
    with jax.default_matmul_precision("highest"):
        res = pl.pallas_call(kernel, out_shape=out_shapes, grid=(N_p // B,), in_specs=in_specs, out_specs=out_specs,
                             compiler_params=plt.CompilerParams(num_warps=o.kernel_warps), interpret=interpret,
                             name="admm_qp")(*args)
    x, y, pr, dr, st, rho = res
    return x[:N, :n], y[:N, :m], pr[:N], dr[:N], st[:N], rho[:N]


@functools.lru_cache(maxsize=None)
def _entries(n_args: int, statics):
    """(one, batched): custom_vmap'd functions of the flat arguments (P, q, A, l, u[, warm_x, warm_y[, warm_rho]])
    for one problem and for a batch, both batched by one pallas_call over the whole (flattened) vmapped batch."""
    iters, eps_abs, eps_rel, options, interpret = statics
    kw = dict(iters=iters, eps_abs=eps_abs, eps_rel=eps_rel, options=options, interpret=interpret)

    def call(args):
        return solve_batch(*args, *([None] * (8 - n_args)), **kw)

    def broadcast(axis_size, in_batched, args):
        return [a if b else jnp.broadcast_to(a, (axis_size,) + jnp.shape(a)) for a, b in zip(args, in_batched)]

    @jax.custom_batching.custom_vmap
    def batched(*args):
        return call(args)

    @batched.def_vmap
    def _batched_rule(axis_size, in_batched, *args):
        args = broadcast(axis_size, in_batched, args)
        N = args[0].shape[1]
        out = batched(*(a.reshape((axis_size * N,) + a.shape[2:]) for a in args))
        return tuple(v.reshape((axis_size, N) + v.shape[1:]) for v in out), (True,) * len(_FIELDS)

    @jax.custom_batching.custom_vmap
    def one(*args):
        return tuple(v[0] for v in batched(*(a[None] for a in args)))

    @one.def_vmap
    def _one_rule(axis_size, in_batched, *args):
        return batched(*broadcast(axis_size, in_batched, args)), (True,) * len(_FIELDS)

    return one, batched


def solve(P, q, A, l, u, *, iters: int = 20, warm_start: QPSolution | None = None, eps_abs: float = 1e-4,
          eps_rel: float = 1e-4, options: QPOptions = QPOptions(), interpret: bool | None = None) -> QPSolution:
    """admm.solve for ONE problem (batch with jax.vmap: the vmapped batch is one pallas_call; see the module
    docstring), the same arguments and QPSolution; for GPUs (interpret=None: Pallas's interpreter on a CPU)."""
    check_options(options)
    args = [P, q, A, l, u]
    if warm_start is not None:
        args += [warm_start.x, warm_start.y] + ([] if warm_start.rho is None else [warm_start.rho])
    statics = (iters, eps_abs, eps_rel, options, interpret)
    one, _ = _entries(len(args), statics)
    x, y, pr, dr, st, rho = one(*args)
    return QPSolution(x=x, y=y, prim_res=pr, dual_res=dr, status=st, iterations=jnp.asarray(iters, jnp.int32),
                      rho=rho)
