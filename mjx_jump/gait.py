"""Pronking contact scheduler: desired contact per leg and time left in the phase, on a step clock that is
open-loop (the step count) or moved to the next cycle at a flight's touch-down (`touchdown_clock`)."""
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


def late_swing(ph: GaitPhase, cfg: GaitConfig):
    """() bool: the flight has run `cfg.early_touchdown_from` of its scheduled length, so a foot touching the ground
    counts as an early touch-down (Controller.contact, touchdown_clock)."""
    return (~ph.stance) & (ph.phase_time >= cfg.early_touchdown_from * cfg.swing)


def touchdown_clock(clock, touching, dt: float, cfg: GaitConfig):
    """The gait clock (int32 steps) of this step, given the feet `touching` the ground (4,) bool.

    With `cfg.touchdown_reset` off: `clock` unchanged (the env advances it by one step after each step, so it is
    the step count). On: a touch-down (at least `cfg.touchdown_feet` feet touching in the late flight,
    `late_swing`) moves it to the first step of the next cycle, so this step starts the next jump's stance; with
    `cfg.touchdown_hold` to that many seconds before it, unless the clock is already past that point.
    """
    clock = jnp.asarray(clock, jnp.int32)
    if not cfg.touchdown_reset:  # static config
        return clock
    ph = phase(clock, dt, cfg)
    n_cycle = int(round(cfg.stance / dt)) + int(round(cfg.swing / dt))
    down = jnp.sum(jnp.asarray(touching, jnp.int32)) >= cfg.touchdown_feet
    moved = jnp.maximum(clock, (ph.cycle + 1) * n_cycle - int(round(cfg.touchdown_hold / dt)))
    return jnp.where(late_swing(ph, cfg) & down, moved, clock).astype(jnp.int32)
