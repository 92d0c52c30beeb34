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

