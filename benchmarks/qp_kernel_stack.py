"""The one-kernel QP (wbc.qp_impl="admm_kernel") inside the jumping env, without a GPU: (1) the env's step lowers
for CUDA with the QP as one Triton kernel (the real kernel, not the interpreter; compiling to PTX needs a GPU);
(2) on this CPU (the kernel in Pallas's interpreter), --steps steps of the env under the residual policy (as
benchmarks/throughput.py --only env runs it) with impl="admm" and "admm_kernel" at the same polish, from the same
reset states: the largest differences of the planned forces and of the trunk's position.

Usage:  python benchmarks/qp_kernel_stack.py --envs 4 --steps 300 --polish active_set
"""
from __future__ import annotations

import argparse
import os
import sys
from unittest import mock

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.throughput import env_states, make_env_step  # noqa: E402
from mjx_jump import policy  # noqa: E402
from mjx_jump.env import make_env  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, default=4)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--polish", default="active_set")
    p.add_argument("--lower-envs", type=int, default=4096)
    p.add_argument("--rounding-reference", action="store_true",
                   help="also run impl='admm' with XLA dots (QPOptions.matmul='dot'): how far other float32 rounding "
                        "alone moves the closed loop")
    a = p.parse_args(argv)
    envs = {impl: make_env("residual", **{"stack.wbc.qp_impl": impl, "stack.wbc.qp_polish": a.polish})
            for impl in ("admm", "admm_kernel")}

    # (1) the env step for CUDA, the kernel's own lowering (interpret off: the default backend reads as a GPU).
    env = envs["admm_kernel"]
    shapes = jax.eval_shape(lambda: env_states(env, a.lower_envs))
    with mock.patch.object(jax, "default_backend", lambda: "gpu"):
        txt = make_env_step(env, 1).trace(shapes).lower(lowering_platforms=("cuda",)).as_text()
    print(f"[lower] env step x{a.lower_envs} for cuda: {txt.count('__gpu$xla.gpu.triton')} Triton kernel(s), "
          f"{txt.count('custom_call')} custom calls in all", flush=True)

    if a.rounding_reference:
        envs["admm_dot"] = make_env("residual", **{"stack.wbc.qp_impl": "admm", "stack.wbc.qp_polish": a.polish})
        envs["admm_dot"].stack.qp_matmul = "dot"

    # (2) the same steps on this CPU, both impls: the planned forces and the trunk position of every step.
    params = 0.01 * policy.init_params(jax.random.PRNGKey(1), env.observation_size, env.action_size)
    norm = policy.init_normalizer(env.observation_size)
    out = {}
    for impl, env in envs.items():
        def one(s, env=env):
            def body(s, _):
                s = env.step(s, policy.apply(params, norm, s.obs))
                return s, (s.stack.qp_x, s.stack.data.qpos[:3])
            return jax.lax.scan(body, s, None, length=a.steps)[1]
        out[impl] = [np.asarray(v) for v in jax.jit(jax.vmap(one))(env_states(env, a.envs))]
        print(f"[run] {impl}: {a.steps} steps x {a.envs} envs done", flush=True)
    F = np.abs(out["admm"][0]).max(-1)
    print(f"[forces] |F| median {np.median(F):.3g} N, max {F.max():.3g} N")
    for other in [k for k in out if k != "admm"]:
        dF = np.abs(out["admm"][0] - out[other][0]).max(-1)  # (envs, steps)
        dpos = np.abs(out["admm"][1] - out[other][1]).max()
        print(f"[compare] admm vs {other}, {a.steps} steps x {a.envs} envs: planned forces |dF| median "
              f"{np.median(dF):.3g} N, p99 {np.quantile(dF, 0.99):.3g} N, max {dF.max():.3g} N; trunk position max "
              f"|d| {dpos:.3g} m")


if __name__ == "__main__":
    main()
