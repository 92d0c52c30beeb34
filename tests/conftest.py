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


# pytest-xdist hands whole files to its two workers in collection order: the longest files go first, so that
# the run does not end with one worker alone on a long file. Within a file the order is kept (a stable sort).
_LONG_FIRST = ("test_reliability.py", "test_sim2sim.py", "test_evaluate_cli.py", "test_train_cli.py",
               "test_notebooks.py", "test_qp_admm.py", "test_wbc.py", "test_deploy.py", "test_experiments.py",
               "test_randomize.py", "test_qp_fused.py", "test_jump.py", "test_stack.py", "test_physical_limit.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(_LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
