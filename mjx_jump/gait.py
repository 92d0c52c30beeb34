"""Open-loop, time-based pronking contact scheduler: desired contact per leg and time left in the phase."""
from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from mjx_jump.config import GaitConfig


@struct.dataclass
class GaitPhase:
    step: jnp.ndarray  # () int32 control step this phase is of
    cycle: jnp.ndarray  # () int32 index of the current jump cycle (0 = first jump)
    stance: jnp.ndarray  # () bool: all legs should be on the ground
    contact: jnp.ndarray  # (4,) float 1.0 = stance, 0.0 = swing (pronking: all legs together)
    phase_time: jnp.ndarray  # () s since the start of the current phase (stance or swing)
    time_left: jnp.ndarray  # () s until the current phase ends
    cycle_time_left: jnp.ndarray  # () s until the current cycle (stance + swing) ends
    cycle_start: jnp.ndarray  # () bool: this step is the first of a cycle


def phase(step, dt: float, cfg: GaitConfig) -> GaitPhase:
    """Schedule at control step `step` (int): each cycle starts with stance, then swing.

    Computed on integer step counts so phase boundaries are exact (no float drift over long episodes).
    """
    n_stance = int(round(cfg.stance / dt))
    n_cycle = n_stance + int(round(cfg.swing / dt))
    step = jnp.asarray(step, jnp.int32)
    cycle = step // n_cycle
    k = step % n_cycle
    stance = k < n_stance
    phase_steps = jnp.where(stance, k, k - n_stance)
    phase_len = jnp.where(stance, n_stance, n_cycle - n_stance)
    contact = jnp.full(4, stance.astype(jnp.float32))
    return GaitPhase(step=step, cycle=cycle, stance=stance, contact=contact, phase_time=phase_steps * dt,
                     time_left=(phase_len - phase_steps) * dt, cycle_time_left=(n_cycle - k) * dt,
                     cycle_start=k == 0)
