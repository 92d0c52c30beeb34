"""Point-mass acceleration controller of the paper: lift-off velocity tracking with a preparation-pose fallback."""
from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from mjx_jump.config import AccelConfig
from mjx_jump.kinematics import hip_points, inverse_kinematics, knee_positions
from mjx_jump.robot import CALF_LENGTH, GRAVITY, THIGH_LENGTH, rot_z

# The paper's 6-D stance action: linear acceleration (3, world frame), yaw acceleration (1), roll, pitch (2).
ACTION_SIZE = 6


@struct.dataclass
class AccelOutput:
    action: jnp.ndarray  # (6,) [ax, ay, az, yaw_acc, roll, pitch]
    v_liftoff: jnp.ndarray  # (4,) desired lift-off velocity (vx, vy, vz, v_yaw)
    liftoff_pos: jnp.ndarray  # (3,) predicted lift-off position under a_des
    use_prep: jnp.ndarray  # () bool: the prediction was judged infeasible (box or reach), preparation pose used
    # () bool: the stance's yaw spin-up is held back (AccelConfig.yaw_spin_time); None with the option off
    yaw_held: jnp.ndarray | None = None


def liftoff_velocity(displacement, t_swing: float):
    """(vx, vy, vz, v_yaw) for a landing displacement (px, py, p_yaw) after a flight of t_swing seconds.

    Planar and yaw: the average flight speed p / t_swing. Vertical: v_z = g t_swing / 2, the minimum take-off
    speed for a ballistic flight of t_swing (paper, Computing the Lift-off Velocity).
    """
    px, py, pyaw = displacement[0], displacement[1], displacement[2]
    return jnp.array([px / t_swing, py / t_swing, 0.5 * GRAVITY * t_swing, pyaw / t_swing])


def predict_liftoff(pos, vel, acc, t_left):
    """Point-mass position after t_left seconds at constant acceleration.

    The paper integrates the point mass numerically under its own control law; with a_des = (v_lo - v) / t
    recomputed along the way the acceleration stays constant, so this closed form is that integral, exactly.
    """
    return pos + vel * t_left + 0.5 * acc * t_left**2


def predict_tapered_height(z, vz, acc0: float, slope: float, t_left):
    """Height after t_left seconds of a vertical push whose acceleration falls with the speed, dv/dt = acc0 -
    slope v (slope > 0): v approaches acc0 / slope exponentially, z(t) = z + v_inf t + (vz - v_inf)(1 - e^(-slope
    t)) / slope."""
    v_inf = acc0 / slope
    return z + v_inf * t_left + (vz - v_inf) * (1.0 - jnp.exp(-slope * t_left)) / slope


def friction_limited(acc, mu: float):
    """acc (3,) with its planar part scaled down (direction kept) to at most mu (g + a_z): the largest sideways
    acceleration a point mass standing on feet with friction ratio mu can get from the ground. With g + a_z <= 0
    (the feet cannot push down) no planar acceleration is left."""
    cap = mu * jnp.maximum(GRAVITY + acc[2], 0.0)
    n = jnp.linalg.norm(acc[0:2])
    scale = jnp.minimum(1.0, cap / jnp.maximum(n, 1e-9))
    return acc.at[0:2].multiply(scale)


def reachable(reach: float, trunk_pos, yaw, feet):
    """Whether every foot (world, (4, 3) foot-sphere centres) is within reach of its hip pitch joint when the trunk
    origin is at trunk_pos with heading yaw and no roll or pitch (the stance command's attitude): hip-foot distance
    at most `reach` times the thigh + calf length."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    rz = jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    hips = trunk_pos + hip_points() @ rz.T
    return jnp.all(jnp.linalg.norm(hips - feet, axis=1) <= reach * (THIGH_LENGTH + CALF_LENGTH))


def lowest_knee(trunk_pos, yaw, feet):
    """Height of the lowest knee joint (world z) with the trunk origin at trunk_pos, heading yaw, no roll or pitch,
    and the feet (world, (4, 3) foot-sphere centres) where they are, by the legs' inverse kinematics."""
    rz = rot_z(yaw)
    q = inverse_kinematics((feet - trunk_pos) @ rz)
    return trunk_pos[2] + jnp.min(knee_positions(q)[:, 2])


def knee_safe_height(clearance: float, xy, yaw, feet, lo, hi, iters: int = 10):
    """The lowest trunk height in [lo, hi] (world z) at which `lowest_knee` is at least `clearance`, with the trunk
    at xy (2,): lo itself where it already clears; hi where nothing in the range does; otherwise bisection to
    (hi - lo) / 2^iters. The lowest knee rises with the trunk over planted feet, so the set that clears is an
    interval that ends at hi."""
    def clears(z):
        return lowest_knee(jnp.array([xy[0], xy[1], z]), yaw, feet) >= clearance

    a, b = lo, hi
    for _ in range(iters):  # fixed iterations: the same program for every robot of the batch
        m = 0.5 * (a + b)
        ok = clears(m)
        a, b = jnp.where(ok, a, m), jnp.where(ok, m, b)
    return jnp.where(clears(lo), lo, b)


def heading_parts(v_xy, yaw):
    """(forward, left) components of a world planar vector in the heading frame of `yaw`."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return c * v_xy[0] + s * v_xy[1], -s * v_xy[0] + c * v_xy[1]


def lateral_lean(lean: float, v_xy, yaw):
    """World planar offset (2,) of the preparation pose for AccelConfig.prep_lean_lateral: -lean x the heading-frame
    lateral part of v_xy, along the heading's left axis."""
    _, left = heading_parts(v_xy, yaw)
    return -lean * left * jnp.array([-jnp.sin(yaw), jnp.cos(yaw)])


def crouch_speed_of(backward: float, v_xy, yaw, lateral: float = 1.0):
    """The planar speed the crouch depth follows (AccelConfig.crouch_backward, crouch_lateral): the norm of v_xy
    with its heading-frame backward part scaled by `backward` and its sideways part by `lateral`."""
    fwd, left = heading_parts(v_xy, yaw)
    fwd = jnp.where(fwd < 0.0, backward * fwd, fwd)
    return jnp.sqrt(fwd**2 + (lateral * left) ** 2)


def turn_crouch_scale(crouch_yaw: float, crouch_yaw_from: float, v_yaw):
    """The share of the push crouch's depth a jump keeps at lift-off yaw rate v_yaw (AccelConfig.crouch_yaw): 1 up
    to |v_yaw| = crouch_yaw_from (a straight jump's heading drift leaves its crouch exactly as it was), falling
    linearly to 0 at |v_yaw| = crouch_yaw."""
    excess = jnp.maximum(jnp.abs(v_yaw) - crouch_yaw_from, 0.0)
    return jnp.where(excess > 0.0, jnp.clip(1.0 - excess / (crouch_yaw - crouch_yaw_from), 0.0, 1.0), 1.0)


def liftoff_lean(roll_gain: float, pitch_gain: float, lean_time: float, v_xy, yaw, t_left):
    """The stance command's (roll, pitch) for AccelConfig.lean_roll / lean_pitch_backward: roll_gain x the
    heading-frame leftward part of the lift-off velocity v_xy and pitch_gain x its backward part (0 for a forward
    one), ramped linearly from 0 at lean_time before lift-off (t_left) to the full lean at lift-off."""
    fwd, left = heading_parts(v_xy, yaw)
    ramp = jnp.clip(1.0 - t_left / lean_time, 0.0, 1.0)
    return ramp * jnp.stack([roll_gain * left, pitch_gain * jnp.maximum(-fwd, 0.0)])


def governed_liftoff(v_lo, cap: float, yaw_from: float, yaw_full: float):
    """v_lo (vx, vy, vz, v_yaw) with the planar speed above `cap` removed in the share w = clip((|v_yaw| -
    yaw_from) / (yaw_full - yaw_from), 0, 1) of a turning jump (AccelConfig.govern_speed); direction, vertical and
    yaw parts kept. A jump at most `cap` fast or turning at most yaw_from is returned as it was, to the bit."""
    speed = jnp.linalg.norm(v_lo[0:2])
    w = jnp.clip((jnp.abs(v_lo[3]) - yaw_from) / (yaw_full - yaw_from), 0.0, 1.0)
    target = speed - w * jnp.maximum(speed - cap, 0.0)
    governed = v_lo.at[0:2].multiply(target / jnp.maximum(speed, 1e-9))
    return jnp.where((w > 0.0) & (speed > cap), governed, v_lo)


def yaw_spin_held(spin_time: float, spin_from: float, v_yaw, t_left):
    """Whether the stance's yaw spin-up is still held back (AccelConfig.yaw_spin_time): more than spin_time left to
    lift-off and a lift-off yaw rate v_yaw beyond spin_from."""
    return (t_left > spin_time) & (jnp.abs(v_yaw) > spin_from)


def zmp_limited(acc_xy, pos, feet, yaw):
    """acc_xy (2, world) clipped on each heading-frame axis to the range whose zero-moment point stays within the
    feet's extent on that axis: a point mass at pos, h above the feet's mean height, accelerated by a has its ZMP at
    pos - h a / g, so with the feet from lo to hi (offsets from pos) a lies in [-g max(hi, 0) / h, -g min(lo, 0) / h].
    A brake toward feet that are all behind the body is then 0: the support cannot give it without tipping."""
    h = jnp.maximum(pos[2] - jnp.mean(feet[:, 2]), 0.05)
    fwd, left = heading_parts((feet[:, 0:2] - pos[0:2]).T, yaw)
    a_f, a_l = heading_parts(acc_xy, yaw)
    k = GRAVITY / h
    a_f = jnp.clip(a_f, -k * jnp.maximum(jnp.max(fwd), 0.0), -k * jnp.minimum(jnp.min(fwd), 0.0))
    a_l = jnp.clip(a_l, -k * jnp.maximum(jnp.max(left), 0.0), -k * jnp.minimum(jnp.min(left), 0.0))
    return rot_z(yaw)[0:2, 0:2] @ jnp.stack([a_f, a_l])


def _heading(yaw, option: str):
    if yaw is None:
        raise ValueError(f"AccelConfig.{option} needs the trunk heading (yaw)")
    return yaw


def accel_controller(cfg: AccelConfig, pos, vel, yaw_rate, feet_center, displacement, t_left, t_swing: float,
                     stance, feet=None, yaw=None) -> AccelOutput:
    """6-D stance action from the estimated base state (world frame) and the remaining landing displacement.

    pos, vel: base position and velocity; yaw_rate: world z angular velocity; feet_center: mean stance-foot
    position (world); displacement: (dx, dy, dyaw) from the current pose to the landing target, world frame;
    t_left: time left in stance; stance: whether the schedule is in stance (in flight the output is zero, since
    the whole-body controller has no contact to act through). feet (4, 3, world) and yaw (trunk heading): needed
    with cfg.feasibility = "reach" (both), zmp_limit or knee_clearance (both), prep_lean_lateral, crouch_backward
    or crouch_lateral != 1 or a lift-off lean (yaw).
    """
    v_lo = liftoff_velocity(displacement, t_swing)
    if cfg.plan_flight > 0.0:  # static config (off: the paper's p / t_swing)
        v_xy = displacement[0:2] / cfg.plan_flight
        if cfg.plan_speed_max > 0.0:  # static config
            v_xy = v_xy * jnp.minimum(1.0, cfg.plan_speed_max / jnp.maximum(jnp.linalg.norm(v_xy), 1e-9))
        v_lo = v_lo.at[0:2].set(v_xy)
    if cfg.govern_speed > 0.0:  # static config (off: every jump planned at p / t_swing)
        v_lo = governed_liftoff(v_lo, cfg.govern_speed, cfg.govern_yaw_from, cfg.govern_yaw_full)
    t = jnp.maximum(t_left, cfg.min_time_left)
    a_lin = (v_lo[0:3] - vel) / t
    a_yaw = (v_lo[3] - yaw_rate) / t
    lim = jnp.asarray(cfg.max_lin_acc)
    a_lin = jnp.clip(a_lin, -lim, lim)
    z_cap = None
    if cfg.push_acc_z > 0.0:  # static config (off: the paper's clip alone)
        z_cap = cfg.push_acc_z
        if cfg.push_acc_z_slope > 0.0:  # static config: the clip falls with the upward speed
            z_cap = jnp.maximum(cfg.push_acc_z - cfg.push_acc_z_slope * jnp.maximum(vel[2], 0.0), 0.0)
        a_lin = a_lin.at[2].min(z_cap)
    if cfg.friction_clip > 0.0:  # static config (off: the paper's clip alone)
        a_lin = friction_limited(a_lin, cfg.friction_clip)
    a_yaw = jnp.clip(a_yaw, -cfg.max_yaw_acc, cfg.max_yaw_acc)

    p_lo = predict_liftoff(pos, vel, a_lin, t_left)
    if cfg.push_acc_z > 0.0 and cfg.push_acc_z_slope > 0.0:  # static config
        # Where the falling clip binds, the vertical push follows dv/dt = A - k v (A = push_acc_z, k = slope) from
        # this speed: that is the height the feasibility test must judge, not a constant-acceleration one.
        z_exp = predict_tapered_height(pos[2], vel[2], cfg.push_acc_z, cfg.push_acc_z_slope, t_left)
        p_lo = p_lo.at[2].set(jnp.where((a_lin[2] >= z_cap) & (vel[2] >= 0.0), z_exp, p_lo[2]))
    rel = p_lo - feet_center
    if cfg.feasibility == "box":  # the paper: a kinematic box around the stance feet's centre
        bxy = jnp.asarray(cfg.box_xy)
        in_xy = jnp.all(jnp.abs(rel[0:2]) <= bxy)
        in_z = (rel[2] >= cfg.box_z[0]) & (rel[2] <= cfg.box_z[1])
    else:  # "reach": fall back only where the legs cannot reach the predicted point (or it is below the crouch)
        if feet is None or yaw is None:
            raise ValueError('AccelConfig.feasibility = "reach" needs the stance feet and the trunk heading')
        in_xy = reachable(cfg.reach, p_lo, yaw, feet)
        in_z = in_xy & (rel[2] >= cfg.box_z[0])
    inside = in_xy & in_z
    # Otherwise: PD toward a low-standing preparation pose above the feet, no yaw acceleration.
    # (prep_lean > 0: the crouch leans back against the coming push, so the push's horizontal travel starts behind
    # the feet and the reachable push is longer. prep_lean < 0: it leans into the push, so the feet start behind the
    # centre of mass, along the push's ground force, and the force's pitch moment no longer loads the rear legs
    # twice as much as the front ones, the rear knees being what saturates first.)
    prep_h = cfg.prep_height
    if cfg.crouch_height > 0.0:  # static config: sink for the push only, late in stance (the landing comes first)
        crouch = cfg.crouch_height
        if cfg.crouch_speed > 0.0:  # static config: the depth follows the planar speed the jump asks for
            speed = jnp.linalg.norm(v_lo[0:2])
            if cfg.crouch_backward != 1.0 or cfg.crouch_lateral != 1.0:  # static config: those parts count less
                heading = _heading(yaw, "crouch_backward or crouch_lateral")
                speed = crouch_speed_of(cfg.crouch_backward, v_lo[0:2], heading, cfg.crouch_lateral)
            depth = jnp.minimum(speed / cfg.crouch_speed, 1.0)
            if cfg.crouch_yaw > 0.0:  # static config: a turning jump crouches less
                depth = depth * turn_crouch_scale(cfg.crouch_yaw, cfg.crouch_yaw_from, v_lo[3])
            crouch = cfg.prep_height - depth * (cfg.prep_height - cfg.crouch_height)
        prep_h = jnp.where(t_left <= cfg.crouch_time, crouch, cfg.prep_height)
    if cfg.knee_clearance > 0.0:  # static config: keep the knees off the floor (off: the heights as configured)
        if feet is None or yaw is None:
            raise ValueError("AccelConfig.knee_clearance needs the stance feet and the trunk heading")
        safe = knee_safe_height(cfg.knee_clearance, pos[0:2], yaw, feet, feet_center[2] + prep_h,
                                feet_center[2] + cfg.box_z[1])
        prep_h = safe - feet_center[2]
    prep = jnp.array([feet_center[0], feet_center[1], feet_center[2] + prep_h])
    if cfg.prep_lean != 0.0:  # static config (the paper's pose is left exactly as it was)
        prep = prep.at[0:2].add(-cfg.prep_lean * v_lo[0:2])
    if cfg.prep_lean_lateral != 0.0:  # static config
        prep = prep.at[0:2].add(lateral_lean(cfg.prep_lean_lateral, v_lo[0:2], _heading(yaw, "prep_lean_lateral")))
    a_prep = jnp.clip(cfg.prep_kp * (prep - pos) - cfg.prep_kd * vel, -lim, lim)
    if cfg.zmp_limit != "off":  # static config (off: the paper's fallback and push)
        if feet is None:
            raise ValueError("AccelConfig.zmp_limit needs the stance feet")
        yaw_z = _heading(yaw, "zmp_limit")
        a_prep = a_prep.at[0:2].set(zmp_limited(a_prep[0:2], pos, feet, yaw_z))
        if cfg.zmp_limit == "all":
            a_lin = a_lin.at[0:2].set(zmp_limited(a_lin[0:2], pos, feet, yaw_z))
    if cfg.per_axis_fallback:  # static config: horizontal and vertical fall back on their own box test
        ok = jnp.array([in_xy, in_xy, in_z])
        a = jnp.where(ok, a_lin, a_prep)
        ay = jnp.where(in_xy, a_yaw, 0.0)
    else:
        a = jnp.where(inside, a_lin, a_prep)
        ay = jnp.where(inside, a_yaw, 0.0)
    if cfg.descent_max > 0.0:  # static config (off: the command as it is); outside stance the action is zeroed below
        where = (t_left <= cfg.crouch_time) if cfg.descent_where == "crouch" else True
        a = a.at[2].set(jnp.where(where, jnp.maximum(a[2], -cfg.descent_max), a[2]))
    lean = jnp.zeros(2)
    if cfg.lean_roll != 0.0 or cfg.lean_pitch_backward != 0.0:  # static config (off: the paper's level command)
        lean = liftoff_lean(cfg.lean_roll, cfg.lean_pitch_backward, cfg.lean_time, v_lo[0:2], _heading(yaw, "lean_roll"),
                            t_left)
    yaw_held = None
    if cfg.yaw_spin_time > 0.0:  # static config (off: the yaw spin-up acts over the whole stance)
        yaw_held = stance & yaw_spin_held(cfg.yaw_spin_time, cfg.yaw_spin_from, v_lo[3], t_left)
        ay = jnp.where(yaw_held, 0.0, ay)
    action = jnp.concatenate([a, ay[None], lean])
    action = jnp.where(stance, action, 0.0)
    return AccelOutput(action=action, v_liftoff=v_lo, liftoff_pos=p_lo, use_prep=~inside & stance, yaw_held=yaw_held)
