"""Shared test set-up: JAX's persistent compilation cache and compiled stacks shared per test session."""
import os

import jax
import pytest

_CACHE = os.environ.get("MJX_JUMP_JAX_CACHE", os.path.join(os.path.dirname(os.path.dirname(__file__)), ".jax_cache"))
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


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
