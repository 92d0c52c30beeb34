"""Shared test set-up: JAX's persistent compilation cache and compiled stacks shared per test session."""
import os

import jax
import pytest

_CACHE = os.environ.get("MJX_JUMP_JAX_CACHE", os.path.join(os.path.dirname(os.path.dirname(__file__)), ".jax_cache"))
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

# MJX_JUMP_COMPILE_LOG=DIR: each worker appends one JSON line per trace, lowering and XLA compile (event, function,
# seconds, the test running) to DIR/<worker>.jsonl, to find what the suite's time goes to (CPU compiles dominate).
_COMPILE_LOG = os.environ.get("MJX_JUMP_COMPILE_LOG")
_CURRENT = {"test": None}
if _COMPILE_LOG:
    import json

    import jax.monitoring

    os.makedirs(_COMPILE_LOG, exist_ok=True)
    _log_path = os.path.join(_COMPILE_LOG, os.environ.get("PYTEST_XDIST_WORKER", "main") + ".jsonl")

    def _record(event, seconds, fun_name=None, **_):
        if event.startswith("/jax/core/compile/"):
            with open(_log_path, "a") as f:
                f.write(json.dumps({"event": event.rsplit("/", 1)[-1], "fun": fun_name, "s": round(seconds, 3),
                                    "test": _CURRENT["test"]}) + "\n")

    jax.monitoring.register_event_duration_secs_listener(_record)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _CURRENT["test"] = item.nodeid
    try:
        return (yield)
    finally:
        _CURRENT["test"] = None


@pytest.fixture(scope="module", autouse=True)
def _fast_compile(request):
    """A module with `FAST_COMPILE = True` compiles without XLA's LLVM optimisations (jax_disable_most_optimizations),
    for itself and for the processes it starts. Most test programs are compiled once and then run for a few hundred
    steps on a few envs, where those passes cost more compile time than they save in run time; modules whose runs
    are long keep them."""
    if not getattr(request.module, "FAST_COMPILE", False):
        yield
        return
    before = jax.config.values["jax_disable_most_optimizations"]
    env_before = os.environ.get("JAX_DISABLE_MOST_OPTIMIZATIONS")
    jax.config.update("jax_disable_most_optimizations", True)
    os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "1"
    try:
        yield
    finally:
        jax.config.update("jax_disable_most_optimizations", before)
        if env_before is None:
            os.environ.pop("JAX_DISABLE_MOST_OPTIMIZATIONS", None)
        else:
            os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = env_before


@pytest.fixture(scope="session")
def mj_model():
    """The Go1's MuJoCo model (the env's default scene)."""
    from mjx_jump.robot import load_mj_model
    return load_mj_model()


@pytest.fixture(scope="session")
def stack():
    from mjx_jump.stack import Stack
    return Stack()


@pytest.fixture(scope="module")
def shared_train_iteration():
    """Within one module, train.main calls with the same env and ARS settings share one jitted ARS iteration (the
    program train.main would build afresh on each call). The persistent cache spares each new build its compile,
    not its trace, which for the full env step is most of a tiny run's cost."""
    from mjx_jump import train

    real_evaluate, real_iteration = train.make_evaluate, train.ars.make_iteration
    evaluates, iterations = {}, {}

    def make_evaluate(env, *args, **kw):
        key = (env.cfg, args, tuple(sorted(kw.items())))
        if key not in evaluates:
            evaluates[key] = real_evaluate(env, *args, **kw)
        return evaluates[key]

    def make_iteration(cfg, evaluate, *args, **kw):
        key = (cfg, evaluate, args, tuple(sorted(kw.items())))
        if key not in iterations:
            iterations[key] = real_iteration(cfg, evaluate, *args, **kw)
        return iterations[key]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(train, "make_evaluate", make_evaluate)
        mp.setattr(train.ars, "make_iteration", make_iteration)
        yield


@pytest.fixture(scope="session")
def solve_recorded():
    """solve(rec, options, impl, iters, sel=None) -> QPSolution: recorded in-loop QPs (tests/data/qp_*.npz: P, q, A,
    l, u and the loop's warm start warm_x, warm_y, warm_rho) solved as the WBC solves them, from that warm start."""
    import jax.numpy as jnp
    from mjx_jump import qp

    def solve(rec, options, impl, iters, sel=None):
        def one(P, q, A, l, u, wx, wy, wr):
            z = jnp.zeros((), P.dtype)
            ws = qp.QPSolution(x=wx, y=wy, prim_res=z, dual_res=z, status=jnp.zeros((), jnp.int32),
                               iterations=jnp.zeros((), jnp.int32), rho=wr)
            return qp.solve(P, q, A, l, u, iters=iters, impl=impl, warm_start=ws, options=options)
        keys = ("P", "q", "A", "l", "u", "warm_x", "warm_y", "warm_rho")
        return jax.jit(jax.vmap(one))(*(jnp.asarray(rec[k] if sel is None else rec[k][sel]) for k in keys))
    return solve
