"""The whole robot's centroidal angular momentum (about its centre of mass) and its feedback into the stance command."""
from __future__ import annotations

import jax.numpy as jnp

from mjx_jump.robot import quat_to_rot, rot_z, skew

# All from the floating-base mass matrix the whole-body controller already reads (RobotView.mass_matrix, MuJoCo's
# qvel coordinates: the trunk origin's world-frame linear velocity, the trunk-frame angular velocity, the 12 joint
# rates). Its first six rows times the velocity are the momentum conjugate to the base's six DoFs: the robot's
# linear momentum (world frame) and its angular momentum about the trunk origin, expressed in the trunk frame. Its
# coupling block M[0:3, 3:6] = -m R [c_b]x gives the centre of mass relative to the trunk origin, and its base block
# the inertia of the robot locked at this pose. No other model data is needed, so the controller's model (the one the
# WBC uses) is the only source, and the velocity is the estimator's.


def com_offset(mass_matrix, R):
    """World-frame offset (3,) of the whole robot's centre of mass from the trunk origin: from the mass matrix's
    linear-angular coupling block, M[0:3, 3:6] = -m R [c_b]x (c_b: the offset in the trunk frame)."""
    m = mass_matrix[0, 0]
    S = -(R.T @ mass_matrix[0:3, 3:6]) / m
    # [c]x is antisymmetric; average its two halves so rounding in either does not bias the vector
    c_b = 0.5 * jnp.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])
    return R @ c_b


def angular_momentum(mass_matrix, base_quat, qvel):
    """The whole robot's angular momentum about its centre of mass, world frame (3,), N m s (MuJoCo's subtree_angmom
    of the trunk, the tree's root). qvel (18,): [trunk origin velocity (world), trunk angular velocity (trunk
    frame), joint rates]."""
    R = quat_to_rot(base_quat)
    h = mass_matrix[0:6] @ qvel
    c = com_offset(mass_matrix, R)
    return R @ h[3:6] - jnp.cross(c, h[0:3])  # about the origin, moved to the centre of mass


def momentum_matrix(mass_matrix, base_quat):
    """The (3, 18) map from qvel to the whole robot's angular momentum about its centre of mass, world frame (the
    rows of `angular_momentum`): its first three columns are zero but for rounding (the momentum about the centre
    of mass does not depend on the robot's translation), the next three take the trunk-frame angular velocity, the
    last twelve the joint rates."""
    R = quat_to_rot(base_quat)
    c = com_offset(mass_matrix, R)
    return R @ mass_matrix[3:6] - skew(c) @ mass_matrix[0:3]


def composite_inertia(mass_matrix, base_quat):
    """World-frame inertia (3, 3) about the centre of mass of the robot locked at its current pose (composite rigid
    body): the mass matrix's angular base block (about the trunk origin, trunk frame) moved to the centre of mass."""
    R = quat_to_rot(base_quat)
    m = mass_matrix[0, 0]
    c_b = R.T @ com_offset(mass_matrix, R)
    I_b = mass_matrix[3:6, 3:6] - m * (jnp.dot(c_b, c_b) * jnp.eye(3) - jnp.outer(c_b, c_b))
    return R @ I_b @ R.T


def locked_rate(mass_matrix, base_quat, qvel):
    """World-frame angular velocity (3,) a rigid robot with this pose's composite inertia and this angular momentum
    would have: I_G^-1 L_G, the rate the trunk takes in flight once the legs stop moving relative to it."""
    return jnp.linalg.solve(composite_inertia(mass_matrix, base_quat), angular_momentum(mass_matrix, base_quat, qvel))


def momentum_feedback(gain, rate, target_rate):
    """World angular acceleration (3,) gain * (target_rate - rate), gain (3,) per world axis, 1/s: the trunk's
    commanded angular acceleration that drives the whole robot's locked rate (`locked_rate`) toward target_rate,
    since with the feet planted the ground's moment about the centre of mass, which alone changes the robot's
    angular momentum, is what turns the trunk."""
    return jnp.asarray(gain) * (target_rate - rate)


def liftoff_target(lateral: float, forward: float, v_xy, yaw):
    """World-frame roll/pitch rate target (2,) for the locked rate at lift-off: the rotation that carries the feet,
    below the centre of mass, along the planar velocity v_xy (world). In the heading frame of `yaw` the roll
    target is lateral x v_xy's leftward part (a left jump: left side up, the feet swinging left) and the pitch target
    -forward x its forward part (a forward jump: nose-up, the feet swinging forward); rotated back to the world."""
    heading = _heading(yaw)
    fwd, left = heading.T @ v_xy
    return heading @ jnp.stack([lateral * left, -forward * fwd])


def pitch_forward_share(share: float, acc_xy, v_xy, yaw):
    """The horizontal feedback acc_xy (world, (2,)) with its part about the heading's pitch (left) axis scaled by
    1 - (1 - share) x c, c = fwd^2 / |v_xy|^2 for the heading-frame forward part fwd > 0 of the desired lift-off
    velocity (0 for backward, sideways and in-place jumps): a straight forward jump keeps `share` of the pitch
    feedback, a sideways or backward one all of it; the roll part is unchanged.

    Why: a forward push builds the nose-up momentum that forward jumps land with, and feedback against it costs the
    push (the longest forward jumps); the sideways and backward jumps are the ones whose nose-up touch-down puts a
    rear foot on the floor first."""
    heading = _heading(yaw)
    fwd, left = heading.T @ v_xy
    c = jnp.maximum(fwd, 0.0) ** 2 / jnp.maximum(fwd**2 + left**2, 1e-9)
    roll, pitch = heading.T @ acc_xy
    return heading @ jnp.stack([roll, (1.0 - (1.0 - share) * c) * pitch])


def _heading(yaw):
    """The heading frame's planar axes (2, 2): columns forward and left, world frame."""
    return rot_z(yaw)[0:2, 0:2]
