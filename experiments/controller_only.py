"""Controller-only evaluation (zero residual) of the paper's 5-jump episode over many randomised initial states.

    python experiments/controller_only.py --episodes 256 --out experiments/results/controller_only.json

Initial states: joint angles perturbed uniformly by +-0.05 rad and heading uniform in [-pi, pi] (EnvConfig
defaults). Writes per-jump success rates, flight times, apex heights, landing errors and yaw changes.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from mjx_jump.config import ENV_PRESETS, ConfigError  # noqa: E402
from mjx_jump.env import make_env  # noqa: E402
from mjx_jump.evaluate import make_episode_fn, summarize  # noqa: E402
from experiments.trajectories import parse_sets  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    p.add_argument("--tasks", default=None,
                   help='jump sequence as JSON, e.g. "[[0,0,0.5],[0,0,0.5]]" (dx, dy, dyaw per jump); default: the paper\'s')
    p.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="EnvConfig overrides, dotted, Python literals, validated (the env. prefix is optional), e.g. "
                        "swing.attitude_compensation=1.0")
    a = p.parse_args(argv)
    try:
        overrides = parse_sets(a.overrides, ENV_PRESETS["controller_only"])
        if a.tasks is not None:
            overrides["tasks"] = tuple(tuple(float(v) for v in t) for t in json.loads(a.tasks))
        env = make_env("controller_only", **overrides)
    except ConfigError as e:
        p.error(str(e))
    t0 = time.perf_counter()
    out = jax.block_until_ready(make_episode_fn(env)(jax.random.split(jax.random.PRNGKey(a.seed), a.episodes)))
    wall = time.perf_counter() - t0
    s = summarize(env, out)
    s.update({"command": "python experiments/controller_only.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              "device": jax.devices()[0].device_kind, "date": time.strftime("%Y-%m-%d"),
              "wall_s_including_compile": wall, "episode_steps": env.episode_steps})
    print(f"episode success {s['episode_success_rate']:.3f} over {s['episodes']} episodes, "
          f"terminations {s['terminations']}, wall {wall:.1f} s")
    for j in s["jumps"]:
        print(f"  task {j['task']}: success {j['success_rate']:.3f}, real flight {j['real_flight_rate']:.3f}, "
              f"flight {j['flight_time_s']['mean']}, apex {j['apex_height_m']['mean']}, "
              f"landing error {j['landing_error_m']['mean']}")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(s, f, indent=1)


if __name__ == "__main__":
    main()
