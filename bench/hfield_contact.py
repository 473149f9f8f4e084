"""Does a policy walk the same on a MuJoCo height field as on boxes? A flat (or raised) map, one plan, K trials each.

The sim builds maps that need more than ``scene.MAX_BOXES`` boxes (every rough map) as a height field, whose prism
contacts differ from boxes'. A policy never trained on height fields can fail there on flat ground.

    .venv/bin/python bench/hfield_contact.py [--policies models/policy/policy.npz models/policy-next/policy.npz]
                                             [--trials 5] [--raise-m 0.0]
"""

from __future__ import annotations

import argparse

import numpy as np

from s3d_shared import rules
from s3d_shared.executor import ExecConfig, execute_plan
from s3d_shared.policy import load_policy
from s3d_shared.terrain import TerrainMap

#: a 6-waypoint plan with two gentle turns across a 10 x 10 m map
WAYPOINTS = np.array([[1.5, 5, 0], [3, 5, 0], [4.5, 5.5, 0.3], [6, 5.5, 0], [7.5, 5, -0.3], [9, 5, 0]])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policies", nargs="+", default=["models/policy/policy.npz", "models/policy-next/policy.npz"])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--raise-m", type=float, default=0.0, help="map height (m): > 0 lifts it off the ground plane")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    t = TerrainMap(heights=np.full((200, 200), a.raise_m, np.float32), resolution=0.05, origin=(0.0, 0.0))
    print("| policy | terrain | reached the goal | outcomes |\n|---|---|---|---|")
    for path in a.policies:
        pol = load_policy(path)
        for mode in ("boxes", "hfield"):
            cfg = ExecConfig.of(rules.SERVICE, trials=a.trials, seed=a.seed, terrain_mode=mode)
            r = execute_plan(t, WAYPOINTS, pol, cfg)
            ok = sum(tr.success for tr in r.trials)
            outs = ", ".join(tr.status + (f" ({tr.fall_reason})" if tr.fall_reason else "") for tr in r.trials)
            print(f"| {path} | {mode} | {ok}/{a.trials} | {outs} |", flush=True)


if __name__ == "__main__":
    main()
