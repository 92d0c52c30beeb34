"""How far the trunk rolls per radian of the legs' sideways sweep when the whole robot's angular momentum is zero
(RESULTS.md, "the sideways sweep's roll"), at a few leg poses.

    python experiments/roll_inertia.py

In flight the angular momentum about the centre of mass is conserved. For a pose, MuJoCo's subtree angular
momentum of the robot (about its centre of mass) is taken once with the trunk rolling at 1 rad/s (the robot turning
rigidly: its locked roll inertia) and once with all four abduction joints turning at 1 rad/s (the sweep, which
moves every foot to the same side). With zero momentum, the trunk then turns by -(sweep momentum) / (locked
inertia) radians per radian of abduction.
"""
from __future__ import annotations

import os
import sys

import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from mjx_jump.config import ASSET_DIR  # noqa: E402

POSES = ((0.9, -1.8), (0.9, -1.2), (0.9, -0.9), (1.2, -2.4), (1.4, -2.8))  # (hip, knee) rad, every leg


def roll_per_abduction(model, data, hip: float, knee: float) -> tuple[float, float, float]:
    """(locked roll inertia, sweep momentum, trunk roll per rad of abduction) at the pose (hip, knee), level trunk."""
    q = np.zeros(model.nq)
    q[2], q[3] = 0.5, 1.0
    q[7:] = np.tile([0.0, hip, knee], 4)
    out = []
    for which in ("trunk", "abduction"):
        data.qpos[:], data.qvel[:] = q, 0.0
        if which == "trunk":
            data.qvel[3] = 1.0  # roll rate, trunk frame (level: the world's x)
        else:
            data.qvel[6::3] = 1.0  # every abduction joint (axis x)
        mujoco.mj_forward(model, data)
        mujoco.mj_subtreeVel(model, data)
        out.append(float(data.subtree_angmom[1][0]))  # body 1: the trunk, root of the robot's subtree
    return out[0], out[1], -out[1] / out[0]


def main() -> None:
    model = mujoco.MjModel.from_xml_path(os.path.join(ASSET_DIR, "go1.xml"))
    data = mujoco.MjData(model)
    for hip, knee in POSES:
        inertia, sweep, ratio = roll_per_abduction(model, data, hip, knee)
        print(f"hip {hip:+.1f} knee {knee:+.1f} rad: locked roll inertia {inertia:.4f} kg m^2, sweep momentum "
              f"{sweep:.4f} N m s per rad/s, trunk roll per rad of abduction {ratio:+.3f}")


if __name__ == "__main__":
    main()
