"""Is a cell's failure the scan's? Two diagnostics behind the pooled scan (``s3d-obs-v2``, issue 11).

    python bench/scan_alias.py --policy models/policy-next/policy.npz [--trials 40 --batches 3] [--out r.json]

1. *widened*: the 0.3 × 0.1 m hurdle cell with the physics unchanged but the map the scan reads (``scene.terrain``)
   showing the bar 0.1 / 0.15 / 0.2 m thick. If success rises with what the scan shows, the scan is the cause.
2. *layouts*: a few target cells (thin hurdle, rough ±5 cm, block 0.5 m, gap 0.8 m, stairs 0.15 m) run with the
   policy reading the v1 and the v2 scan (its own weights either way): what a switch of layout costs before training.

Each row is ``--batches`` batches of ``--trials`` robots (seeds ``--seed`` + b), CAPABILITY rules, heading rule on.
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path
from typing import Any

from s3d_shared.executor import ExecConfig, execute_plan
from s3d_shared.maps import MapCanvas
from s3d_shared.observation import OBS_VERSIONS
from s3d_shared.policy import load_policy
from s3d_shared.rules import CAPABILITY
from s3d_shared.scene import build_scene
from s3d_trainer.evaluate import REAL_SIZES, cell_map_and_plan, real_cell_map_and_plan

BAR_H_M, BAR_T_M, BAR_X_M = 0.3, 0.1, 3.0  # the target cell's bar (evaluate.real_cell_map_and_plan)
SHOWN_M = (0.1, 0.15, 0.2)
CELLS = (("hurdle_t0.1_m", 0.3), ("rough_m", 0.05), ("block_up", 0.5), ("gap", 0.8), ("stairs_up_m", 0.15))


def run(policy: Any, tmap, plan, trials: int, batches: int, seed: int, scan_map=None) -> dict[str, Any]:
    """Successes over ``batches`` × ``trials`` runs of ``plan``; ``scan_map`` (optional): what the scan reads."""
    ok, n, why = 0, 0, collections.Counter()
    for b in range(batches):
        cfg = ExecConfig.of(CAPABILITY, trials=trials, seed=seed + b, require_heading=True)
        scene = build_scene(tmap, trials, mode=cfg.terrain_mode)
        if scan_map is not None:
            scene.terrain = scan_map
        res = execute_plan(scene, plan, policy, cfg)
        ok, n = ok + res.n_success, n + res.n_trials
        why.update(t.fall_reason or t.status for t in res.trials if not t.success)
    return {"success": ok, "runs": n, "failures": dict(why)}


def widened(policy: Any, trials: int, batches: int, seed: int) -> list[dict[str, Any]]:
    tmap, plan = real_cell_map_and_plan(f"hurdle_t{BAR_T_M:g}_m", BAR_H_M, 0)
    rows = []
    for shown in SHOWN_M:
        pad = (shown - BAR_T_M) / 2
        scan = MapCanvas(6.0, 3.0).rect(BAR_X_M - pad, BAR_X_M + BAR_T_M + pad, 0.0, 3.0, BAR_H_M).build("shown")
        rows.append({"scan_shows_m": shown, **run(policy, tmap, plan, trials, batches, seed, scan)})
    return rows


def layouts(path: str, trials: int, batches: int, seed: int) -> list[dict[str, Any]]:
    rows = []
    for version in OBS_VERSIONS:
        policy = load_policy(path)
        policy.meta["obs_version"] = version  # the executor builds the layout the meta names
        for kind, size in CELLS:
            tmap, plan = (real_cell_map_and_plan(kind, size, 100) if kind in REAL_SIZES
                          else cell_map_and_plan(kind, size))
            rows.append({"obs_version": version, "cell": kind, "size": size,
                         **run(policy, tmap, plan, trials, batches, seed)})
    return rows


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", default="models/policy-next/policy.npz")
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--batches", type=int, default=3)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--only", choices=("widened", "layouts"))
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    t0 = time.time()
    out: dict[str, Any] = {"policy": a.policy, "meta": {k: load_policy(a.policy).meta.get(k)
                                                         for k in ("obs_version", "total_steps")}}
    if a.only != "layouts":
        out["widened"] = widened(load_policy(a.policy), a.trials, a.batches, a.seed)
        for r in out["widened"]:
            print(f"thin hurdle, scan shows {r['scan_shows_m']:.2f} m: {r['success']}/{r['runs']} {r['failures']}")
    if a.only != "widened":
        out["layouts"] = layouts(a.policy, a.trials, a.batches, a.seed)
        for r in out["layouts"]:
            print(f"{r['obs_version']} {r['cell']} {r['size']:g}: {r['success']}/{r['runs']} {r['failures']}")
    out["seconds"] = round(time.time() - t0, 1)
    if a.out:
        a.out.write_text(json.dumps(out, indent=2) + "\n")
    return out


if __name__ == "__main__":
    main()
