"""Which body part touches the floor when a jump of the controller alone ends in a body contact (RESULTS.md, "the
controller's caps"): the capability grid's forward rows (or other directions, --angles-deg) with a per-geom clearance trace.

    python experiments/body_contact.py [--preset versatile] [--distances 0.8 1.0] [--angles-deg 0] [--trials 8]
        [--jumps 3] [--set FIELD=VALUE ...]

--trials episodes per distance (keys rollout.trial_keys(0), the evaluation's), --jumps identical forward jumps
each, all rows in one vmapped batch. Per row: the termination reason and step and the landing errors; for a row that
ends, every 4th step of the last 40: trunk height, roll/pitch/yaw, velocity, feet in contact and the lowest non-foot
geom with its clearance above the floor (< 0: touching). Marginal contacts depend on the batch width (float
rounding, see protocol.run_trials), so the rows that fail here need not be those of another command.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments import trajectories as T  # noqa: E402
from mjx_jump import evaluate  # noqa: E402
from mjx_jump.config import TaskSpaceConfig, env_preset, replace  # noqa: E402
from mjx_jump.env import JumpEnv  # noqa: E402


def main(argv=None) -> None:
    import jax
    import jax.numpy as jnp
    import mujoco

    from mjx_jump.robot import quat_to_rot, rot_to_rpy
    from mjx_jump.rollout import trial_keys

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="versatile")
    p.add_argument("--distances", type=float, nargs="+", default=[0.8, 1.0])
    p.add_argument("--angles-deg", type=float, nargs="+", default=[0.0],
                   help="jump directions in degrees (0 forward, 90 left), each at every --distances")
    p.add_argument("--trials", type=int, default=8)
    p.add_argument("--jumps", type=int, default=3)
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE")
    a = p.parse_args(argv)
    base = env_preset(a.preset, task_space=TaskSpaceConfig())
    if a.set:
        base = replace(base, **T.parse_sets(a.set, base)).validate()
    env = JumpEnv(evaluate.trial_env_config(base, a.jumps))
    tasks = np.asarray([(d * np.cos(np.radians(g)), d * np.sin(np.radians(g)), 0.0)
                        for g in a.angles_deg for d in a.distances], np.float32)
    keys = np.tile(np.asarray(trial_keys(0, a.trials)), (len(tasks), 1))
    rows = np.repeat(np.repeat(tasks[:, None], a.jumps, axis=1), a.trials, axis=0)
    ground = env.stack.ground

    def one(key, task_rows):
        def body(s, _):
            s = env.step(s, jnp.zeros(env.action_size))
            d = s.stack.data
            return s, (ground.clearance(d.geom_xpos, d.geom_xmat), d.qpos[2],
                       rot_to_rpy(quat_to_rot(d.qpos[3:7])), env.stack.foot_contact(s.stack), d.qvel[0:3])
        return jax.lax.scan(body, env.reset(key, task_rows), None, length=env.episode_steps)

    fin, (cl, z, rpy, feet, vel) = jax.device_get(jax.jit(jax.vmap(one))(jnp.asarray(keys), jnp.asarray(rows)))
    m = env.stack.mj_model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in ground.geom_ids]
    for r in range(len(rows)):
        ts = int(fin.info.term_step[r])
        print(f"row {r} task {np.round(rows[r, 0, :2], 3).tolist()} term_reason {int(fin.info.term_reason[r])} step {ts} landing error "
              f"{np.round(fin.info.landing_error[r], 3).tolist()}", flush=True)
        for k in range(max(0, ts - 40), ts + 1, 4) if ts >= 0 else ():
            g = int(np.argmin(cl[r, k]))
            print(f"   step {k} z {z[r, k]:.3f} rpy {np.round(rpy[r, k], 3)} v {np.round(vel[r, k], 2)} feet "
                  f"{feet[r, k].astype(int)} lowest {names[g]} {cl[r, k, g]:.4f}", flush=True)


if __name__ == "__main__":
    main()
