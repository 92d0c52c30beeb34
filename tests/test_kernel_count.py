"""benchmarks/kernel_count.py: launches and while trips counted from compiled HLO, attributed to named stages."""
import os
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
import kernel_count  # noqa: E402


def test_counts_loops_and_attributes_launches_to_stage_scopes():
    def f(x):
        with jax.named_scope("kalman_filter"):
            a = jnp.sort(x)  # a sort is its own kernel, never fused with its neighbours
        with jax.named_scope("qp_solve"):
            def body(_, v):
                return jnp.sort(v * 1.5)[::-1]
            b = jax.lax.fori_loop(0, 7, body, a)
        return jnp.sort(b + 1.0)

    text = jax.jit(f).lower(jnp.arange(8.0)).compile().as_text()
    c = kernel_count.count_hlo(text)
    assert c["while_trips"] == 7  # the loop's known trip count
    assert sum(c["by_stage"].values()) == c["launches"]
    assert c["by_stage"].get("kalman_filter", 0) >= 1
    assert c["by_stage"].get("qp_solve", 0) >= 7  # its body, counted once per trip
    assert c["by_stage"].get("other", 0) >= 1  # the last sort has no stage scope
    assert kernel_count.stage_of('%f = f32[2] fusion(%a), metadata={op_name="jit(f)/wbc_plan/qp_solve/add"}') \
        == "qp_solve"
    assert kernel_count.stage_of('%f = f32[2] fusion(%a), metadata={op_name="jit(f)/vmap(kalman_filter)/mul"}') \
        == "kalman_filter"
    assert kernel_count.stage_of("%f = f32[2] add(%a, %b)") == "other"
