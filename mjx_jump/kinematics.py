"""Analytic Go1 leg kinematics in JAX: forward kinematics, foot Jacobians and closed-form inverse kinematics."""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from mjx_jump import linalg
from mjx_jump.robot import (CALF_LENGTH, FOOT_RADIUS, HIP_OFFSETS, JOINT_LOWER, JOINT_UPPER, THIGH_LENGTH,
                            THIGH_OFFSET_Y)

# Conventions: a leg's joints are (abduction about x, hip about y, knee about y). "Hip frame" = the trunk frame
# translated to the leg's abduction joint. The foot point is the centre of the foot sphere (MJCF site *_foot).


def hip_points():
    """Hip pitch joints (abduction joint + lateral thigh offset) in the trunk frame at zero abduction, (4, 3)."""
    return jnp.asarray(HIP_OFFSETS) + jnp.stack([jnp.zeros(4), jnp.asarray(THIGH_OFFSET_Y), jnp.zeros(4)], 1)


def feet_under_hips(height):
    """Foot-sphere centres straight under the hip points, touching a floor `height` below the trunk origin."""
    return hip_points().at[:, 2].set(-height + FOOT_RADIUS)


def _abducted(q0, x, y, z):
    """A point (x, y, z) of the leg's sagittal plane (at the thigh offset y) rotated by the abduction angle q0 about
    the hip frame's x axis."""
    c, s = jnp.cos(q0), jnp.sin(q0)
    return jnp.array([x, c * y - s * z, s * y + c * z])


def leg_fk_hip(q, offset_y):
    """Foot position in the hip frame for one leg's joint angles q (3,)."""
    q0, q1, q2 = q[0], q[1], q[2]
    l1, l2 = THIGH_LENGTH, CALF_LENGTH
    x = -l1 * jnp.sin(q1) - l2 * jnp.sin(q1 + q2)
    z = -l1 * jnp.cos(q1) - l2 * jnp.cos(q1 + q2)
    return _abducted(q0, x, offset_y, z)


def leg_knee_hip(q, offset_y):
    """Knee position (the calf body's origin) in the hip frame for one leg's joint angles q (3,)."""
    q0, q1 = q[0], q[1]
    return _abducted(q0, -THIGH_LENGTH * jnp.sin(q1), offset_y, -THIGH_LENGTH * jnp.cos(q1))


def knee_positions(q):
    """Knee positions in the trunk frame, (4, 3), for the 12 joint angles."""
    q = q.reshape(4, 3)
    return jax.vmap(leg_knee_hip)(q, jnp.asarray(THIGH_OFFSET_Y)) + jnp.asarray(HIP_OFFSETS)


def foot_positions(q):
    """Foot positions in the trunk frame, (4, 3), for the 12 joint angles."""
    q = q.reshape(4, 3)
    hip = jax.vmap(leg_fk_hip)(q, jnp.asarray(THIGH_OFFSET_Y))
    return hip + jnp.asarray(HIP_OFFSETS)


def leg_jacobians(q):
    """d(foot position in trunk frame)/d(leg joints), (4, 3, 3)."""
    return jax.vmap(jax.jacfwd(leg_fk_hip))(q.reshape(4, 3), jnp.asarray(THIGH_OFFSET_Y))


def foot_velocities(q, qd):
    """Foot velocities relative to the trunk, in the trunk frame, (4, 3)."""
    return jnp.einsum("lij,lj->li", leg_jacobians(q), qd.reshape(4, 3))


def foot_bias_accelerations(q, qd):
    """Jdot * qd per leg in the trunk frame, (4, 3): the foot acceleration at zero joint acceleration."""
    f = lambda qq: foot_velocities(qq, qd)
    return jax.jvp(f, (q,), (qd,))[1]


KNEE_RANGE = (float(JOINT_LOWER[2]), float(JOINT_UPPER[2]))


def _reach(knee: float) -> float:
    """Hip-pitch-joint-to-foot distance at a knee angle (law of cosines)."""
    return math.sqrt(THIGH_LENGTH**2 + CALF_LENGTH**2 + 2 * THIGH_LENGTH * CALF_LENGTH * math.cos(knee))


def leg_ik_hip(p, offset_y):
    """Joint angles (3,) that put the foot at p (hip frame); closest reachable point if out of reach.

    Knee-backward branch (knee angle < 0), as the Go1 stands. Unreachable targets are projected onto the
    workspace along the hip-foot line: the hip-foot distance is clipped to what the knee's range allows, so the
    output is finite and the foot ends as close to the target as the knee permits.
    """
    l1, l2 = THIGH_LENGTH, CALF_LENGTH
    py, pz = p[1], p[2]
    # abduction: (py, pz) = Rx(q0) (offset_y, -L), L = sqrt(py^2 + pz^2 - offset_y^2)
    r2 = py * py + pz * pz
    L = jnp.sqrt(jnp.clip(r2 - offset_y**2, 1e-6, None))
    q0 = jnp.arctan2(pz, py) - jnp.arctan2(-L, offset_y)
    q0 = jnp.arctan2(jnp.sin(q0), jnp.cos(q0))
    # sagittal plane: foot at (x, -L) from the hip pitch joint
    x = p[0]
    d2 = x * x + L * L
    dmin, dmax = _reach(KNEE_RANGE[0]), _reach(KNEE_RANGE[1])  # most bent, most extended
    d = jnp.clip(jnp.sqrt(d2), dmin, dmax)
    scale = d / jnp.sqrt(jnp.clip(d2, 1e-12, None))
    x, zz = x * scale, -L * scale
    cos_knee = jnp.clip((d * d - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1.0, 1.0)
    q2 = -jnp.arccos(cos_knee)
    a = l1 + l2 * jnp.cos(q2)
    b = l2 * jnp.sin(q2)
    q1 = jnp.arctan2(-x, -zz) - jnp.arctan2(b, a)
    return jnp.array([q0, q1, q2])


def inverse_kinematics(foot_pos, clip_to_limits: bool = True):
    """Joint angles (12,) for foot positions (4, 3) in the trunk frame; optionally clipped to joint ranges."""
    hip = foot_pos - jnp.asarray(HIP_OFFSETS)
    q = jax.vmap(leg_ik_hip)(hip, jnp.asarray(THIGH_OFFSET_Y)).reshape(12)
    if clip_to_limits:
        q = jnp.clip(q, jnp.asarray(JOINT_LOWER), jnp.asarray(JOINT_UPPER))
    return q


def solve_legs(jac, rhs, damping: float = 1e-6):
    """Damped least-squares solve J x = rhs per leg: (4,3,3), (4,3) -> (4,3); finite at singularities."""
    jt = jnp.swapaxes(jac, -1, -2)
    a = jt @ jac + damping * jnp.eye(3)
    # J^T J + damping I is SPD 3x3: closed-form inverse per leg (mjx_jump.linalg), one fused step, no pivot loops
    return jnp.einsum("lij,lj->li", jax.vmap(linalg.sym3_inverse)(a), jnp.einsum("lji,lj->li", jac, rhs))
