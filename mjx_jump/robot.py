"""Go1 robot model: constants, MJCF loading for MuJoCo/MJX, the motor (impedance) model and body-ground checks."""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjx_jump.config import ConfigError, MotorConfig, SimConfig

LEGS = ("FR", "FL", "RR", "RL")
JOINTS_PER_LEG = ("hip", "thigh", "calf")  # abduction (x), hip (y), knee (y)
N_LEGS, N_JOINTS = 4, 12

# Geometry (go1_facts.md). Hip (abduction joint) origins in the trunk frame, and the lateral thigh offset.
HIP_OFFSETS = np.array([[0.1881, -0.04675, 0.0], [0.1881, 0.04675, 0.0],
                        [-0.1881, -0.04675, 0.0], [-0.1881, 0.04675, 0.0]])
THIGH_OFFSET_Y = np.array([-0.08, 0.08, -0.08, 0.08])  # right legs negative
THIGH_LENGTH = 0.213
CALF_LENGTH = 0.213
FOOT_RADIUS = 0.023
CONTACT_DISTANCE = 2e-3  # a foot sphere this close to the floor counts as touching it (the contact sensor)
TOTAL_MASS = 12.743448  # kg (sum of the bodies of assets/go1/go1.xml; checked in tests)
GRAVITY = 9.81

TORQUE_LIMIT = np.tile(np.array([23.7, 23.7, 35.55]), N_LEGS)
SPEED_LIMIT = np.tile(np.array([30.1, 30.1, 20.06]), N_LEGS)
JOINT_LOWER = np.tile(np.array([-0.863, -0.686, -2.818]), N_LEGS)
JOINT_UPPER = np.tile(np.array([0.863, 4.501, -0.888]), N_LEGS)
STAND_JOINTS = np.tile(np.array([0.0, 0.9, -1.8]), N_LEGS)
STAND_HEIGHT = 0.27


def load_mj_model(cfg: SimConfig = SimConfig()) -> mujoco.MjModel:
    """MuJoCo model of the scene with the solver settings of `cfg` applied (validated first)."""
    cfg.validate()
    m = mujoco.MjModel.from_xml_path(cfg.scene)
    m.opt.timestep = cfg.timestep
    m.opt.iterations = cfg.solver_iterations
    m.opt.ls_iterations = cfg.ls_iterations
    m.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL if cfg.cone == "pyramidal" else mujoco.mjtCone.mjCONE_ELLIPTIC
    m.pair_friction[:, :2] = cfg.floor_friction
    if m.nu != N_JOINTS or m.nv != 6 + N_JOINTS:
        raise ConfigError(f"SimConfig.scene = {cfg.scene!r}: expected a Go1 with 12 actuated joints")
    return m


def load_models(cfg: SimConfig = SimConfig()) -> tuple[mujoco.MjModel, mjx.Model]:
    """(MuJoCo model, MJX model) of the scene."""
    m = load_mj_model(cfg)
    return m, mjx.put_model(m)


def motor_torque(cfg: MotorConfig, q, qd, q_des, qd_des, tau_ff, strength=1.0, kp_scale=1.0, kd_scale=1.0,
                 kp=None, kd=None):
    """Impedance law tau = kp (q_des - q) + kd (qd_des - qd) + tau_ff, within torque and speed limits.

    Torque limits: clipped to +-TORQUE_LIMIT. Speed limits: torque that would accelerate a joint further in its
    direction of motion fades linearly from full at `speed_fade_start` x SPEED_LIMIT to zero at SPEED_LIMIT (a
    linear torque-speed envelope, as in the motors' data sheets); braking torque is always available.
    Non-finite inputs give zero torque for that joint (documented safe output: the motor goes limp).
    Domain randomisation: gains scaled by kp_scale / kd_scale; `strength` (scalar or (12,)) scales the motor's
    whole torque-speed envelope (a weaker motor reaches less torque everywhere). kp_scale / kd_scale may be (12,)
    (per-joint factors, e.g. WBCConfig.stance_kp_scale's). kp / kd: per-joint gains (12,) instead of the config's
    (a motor command that carries its own, as the deployed one does).
    """
    kp = (jnp.tile(jnp.asarray(cfg.kp), N_LEGS) if kp is None else jnp.asarray(kp)) * kp_scale
    kd = (jnp.tile(jnp.asarray(cfg.kd), N_LEGS) if kd is None else jnp.asarray(kd)) * kd_scale
    tau = kp * (q_des - q) + kd * (qd_des - qd) + tau_ff
    lim = jnp.asarray(TORQUE_LIMIT)
    tau = jnp.clip(tau, -lim, lim)
    vmax = jnp.asarray(SPEED_LIMIT)
    fade = jnp.clip((vmax - jnp.abs(qd)) / (vmax * (1.0 - cfg.speed_fade_start)), 0.0, 1.0)
    same_dir = tau * qd > 0.0
    tau = jnp.where(same_dir, tau * fade, tau) * strength
    return jnp.where(jnp.isfinite(tau), tau, 0.0)


_BOX, _CAPSULE, _CYLINDER, _SPHERE = (int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_CAPSULE),
                                      int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_SPHERE))
_PRIMITIVES = (_BOX, _CAPSULE, _CYLINDER, _SPHERE)


@dataclasses.dataclass(frozen=True)
class GroundCheck:
    """Static description of the non-foot collision primitives, for geometric body-ground contact."""

    geom_ids: np.ndarray  # (G,)
    types: np.ndarray  # (G,) mjtGeom
    sizes: np.ndarray  # (G, 3)

    @staticmethod
    def from_model(m: mujoco.MjModel) -> "GroundCheck":
        ids = []
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            body = m.geom_bodyid[g]
            if body == 0 or name.endswith("_foot"):
                continue  # world geoms (floor) and feet are not "body parts touching the ground"
            if int(m.geom_type[g]) not in _PRIMITIVES:
                raise ConfigError(f"geom {name!r}: only primitive geoms are supported for ground checks")
            ids.append(g)
        ids = np.array(ids)
        return GroundCheck(ids, m.geom_type[ids].copy(), m.geom_size[ids].copy())

    def clearance(self, geom_xpos, geom_xmat):
        """Lowest height above the floor (z=0) of every non-foot primitive, (G,); < 0 means touching."""
        pos = geom_xpos[self.geom_ids]
        mat = geom_xmat[self.geom_ids].reshape(-1, 3, 3)
        size = jnp.asarray(self.sizes)
        t = self.types
        rz = mat[:, 2, :]  # z components of the geom axes, (G, 3)
        box = pos[:, 2] - jnp.sum(jnp.abs(rz) * size, axis=-1)
        # capsule/cylinder: axis is the local z; half-length size[1], radius size[0]
        axial = jnp.abs(rz[:, 2]) * size[:, 1]
        capsule = pos[:, 2] - axial - size[:, 0]
        cylinder = pos[:, 2] - axial - size[:, 0] * jnp.sqrt(jnp.clip(1.0 - rz[:, 2] ** 2, 0.0, 1.0))
        sphere = pos[:, 2] - size[:, 0]
        return jnp.select([t == _BOX, t == _CAPSULE, t == _CYLINDER], [box, capsule, cylinder], sphere)


def foot_geom_ids(m: mujoco.MjModel) -> np.ndarray:
    return np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot") for leg in LEGS])


def foot_touching(foot_z):
    """Foot contact sensor from the foot spheres' centre heights (4,): within CONTACT_DISTANCE of the floor."""
    return foot_z < FOOT_RADIUS + CONTACT_DISTANCE


def stand_qpos(height: float = STAND_HEIGHT, joints=STAND_JOINTS) -> np.ndarray:
    return np.concatenate([[0.0, 0.0, height, 1.0, 0.0, 0.0, 0.0], np.asarray(joints, dtype=float)])


def quat_to_rot(q):
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    q = q / jnp.linalg.norm(q)
    w, x, y, z = q
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rot_to_rpy(R):
    """Roll, pitch, yaw (ZYX Euler) of a rotation matrix."""
    roll = jnp.arctan2(R[2, 1], R[2, 2])
    pitch = jnp.arcsin(jnp.clip(-R[2, 0], -1.0, 1.0))
    yaw = jnp.arctan2(R[1, 0], R[0, 0])
    return jnp.array([roll, pitch, yaw])


def rpy_to_rot(rpy):
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = jnp.cos(r), jnp.sin(r), jnp.cos(p), jnp.sin(p), jnp.cos(y), jnp.sin(y)
    return jnp.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rot_z(yaw):
    """Rotation about the world z axis by `yaw` (the heading frame)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_angle(a):
    """Angle wrapped to (-pi, pi]."""
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def skew(v):
    return jnp.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rot_exp(phi):
    """Rotation matrix of a rotation vector (axis * angle), Rodrigues' formula; exact to first order at 0."""
    t2 = jnp.dot(phi, phi)
    small = t2 < 1e-8
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    a = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / jnp.where(small, 1.0, t2))
    K = skew(phi)
    return jnp.eye(3) + a * K + b * (K @ K)


def rot_log(R):
    """Rotation vector (axis * angle) of a rotation matrix; accurate for small angles, finite everywhere."""
    cos = jnp.clip((jnp.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = jnp.arccos(cos)
    vee = jnp.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    sin = jnp.sin(angle)
    scale = jnp.where(sin > 1e-4, angle / (2.0 * jnp.where(sin > 1e-4, sin, 1.0)), 0.5 + angle**2 / 12.0)
    return scale * vee
