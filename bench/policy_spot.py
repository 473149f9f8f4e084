"""Spot check of policies on the capability cells that decide a promotion (CAPABILITY rules, fixed seeds).

Four cell sets:
- ``spot`` (default, 50 trials): the real-ground gains and the old cells stage V once lost;
- ``targets`` (issue 11's table, 200 trials): each target cell with its goal, so the verdict is measured;
- ``top`` (100 trials): the largest old sizes the committed capability limits rest on (0.6 m up and down, a 0.9 m
  gap, a 0.4 m hurdle), the oblique climb and the climb with a plan's short run-out (``climb_short_m``), where a
  new policy must keep stage IV's skills (issue 11: a drop of more than 3 points is a regression);
- ``decide``: the four cells that move most between stage-V checkpoints, to pick a candidate before the full sets:
  the rough target cell (200 trials) and the 0.6 m climb square on, at 25° and with a short run-out (100 trials),
  each on the seed it has in ``targets`` / ``top``, so its numbers are those sets' numbers;
- ``edges`` (100 trials): the measured edges that fell more than 3 points at the 363.6 M promotion (the 35° trench
  at 0.15 and 0.2 m, the 0.18 m riser up, the 2.5 m/s push, the 0.5 m climb reached walking) and the built-in
  min_energy map's first climb (``climb_by_wall_m``: a 0.48 m block in a wall's opening, climbed 0.375 m from the
  wall after a 22° turn 1.9 m before the riser, the waypoint 0.425 m past it), each on seed 120 + its index.

``--seed-offset K`` moves every cell's seed by K: the same cells on other worlds. A candidate picked on the
default seeds is confirmed on an offset (held out), since the best of several on one set of worlds reads high there.

    .venv/bin/python bench/policy_spot.py [--policy models/policy-next/policy.npz ...]
        [--set spot|targets|top|decide|edges]
        [--trials N] [--seed-offset K] [--out FILE.json] [--md FILE.md]

Several ``--policy`` files run on the same cells and seeds, side by side (the first is the reference).
"""

from __future__ import annotations

import argparse
import json
import time

#: (eval cell, size): the real-ground gains and the old cells stage V once lost
SPOT = [("slope_down_deg", 25.0), ("slope_down_deg", 30.0), ("stairs_down_m", 0.18), ("stairs_up_m", 0.15),
        ("hurdle_t0.1_m", 0.3), ("friction", 0.15), ("gap", 0.9), ("rough_m", 0.04), ("slope_up_deg", 25.0),
        ("gap", 0.8), ("friction", 0.3)]

#: issue 11's target table: (eval cell, size, goal success). Rough: 8 m of waypoints with ±45° turns; slopes and
#: stairs: a 5-riser flight of 0.30 m treads (stairs) or a 2 m ramp (slopes) up, then down; friction: flat with a
#: 90° turn; push: a 5 m walk with two sideways kicks; blocks 0.5 m up and down; gap 0.8 m.
#: the old skills at the sizes the committed capability spec's limits rest on, and the 25° oblique climb
TOP = [("block_up", 0.5), ("block_up", 0.6), ("block_down", 0.6), ("gap", 0.9), ("hurdle", 0.4),
       ("climb_oblique_m", 0.5), ("climb_oblique_m", 0.6), ("climb_short_m", 0.5), ("climb_short_m", 0.6)]

TARGETS = [("rough_m", 0.05, 0.95), ("slope_up_deg", 20.0, 0.95), ("slope_down_deg", 20.0, 0.95),
           ("stairs_up_m", 0.15, 0.90), ("stairs_down_m", 0.15, 0.90), ("hurdle_t0.1_m", 0.3, 0.90),
           ("friction", 0.4, 0.95), ("push_mps", 0.5, 0.95), ("block_up", 0.5, 0.90), ("block_down", 0.5, 0.90),
           ("gap", 0.8, 0.90)]

#: the edges the 363.6 M promotion lost more than 3 points on, and the min_energy climb (100 trials, seed 120 + i)
EDGES = [("gap_oblique_m", 0.15), ("gap_oblique_m", 0.2), ("stairs_up_m", 0.18), ("push_mps", 2.5),
         ("climb_running_m", 0.5), ("climb_by_wall_m", 0.48)]

#: (eval cell, size, goal, trials, seed): rough from TARGETS (index 0), the 0.6 m climbs from TOP (indices 1, 6, 8)
DECIDE = [("rough_m", 0.05, 0.95, 200, 100), ("block_up", 0.6, None, 100, 101),
          ("climb_oblique_m", 0.6, None, 100, 106), ("climb_short_m", 0.6, None, 100, 108)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", nargs="+", default=["models/policy-next/policy.npz"])
    ap.add_argument("--set", choices=["spot", "targets", "top", "decide", "edges"], default="spot")
    ap.add_argument("--trials", type=int, default=None,
                    help="trials per cell (default 50 spot, 200 targets, 100 top and edges; decide: 200 rough, 100 "
                         "climbs)")
    ap.add_argument("--seed-offset", type=int, default=0,
                    help="add K to every cell's seed (held-out worlds for confirming a pick; default 0)")
    ap.add_argument("--out", default=None, help="write the cells as JSON here")
    ap.add_argument("--md", default=None, help="write the table as markdown here")
    a = ap.parse_args()
    from s3d_shared.policy import MLPPolicy
    from s3d_trainer.evaluate import run_cell

    cells = cell_set(a.set, a.trials, a.seed_offset)
    counts = {n for *_, n, _ in cells}
    trials = counts.pop() if len(counts) == 1 else None  # one count for every cell, else per row (decide)
    pols = [MLPPolicy.load(p) for p in a.policy]
    t0 = time.time()
    rows = []
    for i, (kind, size, goal, n, seed) in enumerate(cells):
        row = {"kind": kind, "size": size, "goal": goal, "trials": n, "seed": seed, "by_policy": []}
        for p in pols:
            c = run_cell(p, kind, size, n, seed, False)  # same seed for every policy: the same worlds
            row["by_policy"].append({"success_rate": c["success_rate"], "failures": c["failures"]})
        rows.append(row)
        done = i + 1
        eta = (time.time() - t0) / done * (len(cells) - done)
        rates = " | ".join(f"{r['success_rate']:.3f}" for r in row["by_policy"])
        print(f"| {kind} | {size:g} | {rates} | {'' if goal is None else goal} |  [{done}/{len(cells)}, "
              f"ETA {eta:.0f} s]", flush=True)
    meta = [{"file": f, **p.meta} for f, p in zip(a.policy, pols, strict=True)]
    if a.out:
        with open(a.out, "w") as f:
            json.dump({"set": a.set, "trials": trials, "seed_offset": a.seed_offset, "seconds": time.time() - t0,
                       "policies": meta, "cells": rows}, f, indent=2)
    if a.md:
        with open(a.md, "w") as f:
            f.write(markdown(a, meta, rows, trials, time.time() - t0))


def cell_set(name: str, trials: int | None,
             seed_offset: int = 0) -> list[tuple[str, float, float | None, int, int]]:
    """The cells of set ``name`` as (cell, size, goal or None, trials, seed); ``trials`` overrides the default,
    ``seed_offset`` is added to every seed."""
    if name == "decide":
        return [(k, s, g, trials or n, seed + seed_offset) for k, s, g, n, seed in DECIDE]
    if name == "edges":
        return [(k, s, None, trials or 100, 120 + i + seed_offset) for i, (k, s) in enumerate(EDGES)]
    base = TARGETS if name == "targets" else [(k, s, None) for k, s in (TOP if name == "top" else SPOT)]
    n = trials or {"targets": 200, "top": 100}.get(name, 50)
    return [(k, s, g, n, 100 + i + seed_offset) for i, (k, s, g) in enumerate(base)]


def markdown(a: argparse.Namespace, meta: list[dict], rows: list[dict], trials: int, seconds: float) -> str:
    """The cells as a table: one success column per policy, the goal and whether the last policy meets it."""
    names = [f"{m['file']} (stage {m.get('stage', '?')}, {m.get('total_steps', '?')} steps)" for m in meta]
    off = getattr(a, "seed_offset", 0)
    opt = (f" --trials {trials}" if trials else "") + (f" --seed-offset {off}" if off else "")
    lines = [f"# Policy {a.set} cells ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})", "",
             f"`python bench/policy_spot.py --set {a.set}{opt} --policy {' '.join(a.policy)}`; "
             + (f"{trials} trials per cell, seed {100 + off} + cell index" if trials
                else "trials and seed per cell as listed")
             + f", CAPABILITY rules; {seconds:.0f} s.", "",
             *[f"- policy {i + 1}: {n}" for i, n in enumerate(names)], "",
             "| cell | size | trials | seed | " + " | ".join(f"policy {i + 1}" for i in range(len(meta)))
             + " | goal | met (last) |",
             "|---|---|---|---|" + "---|" * len(meta) + "---|---|"]
    for r in rows:
        rates = [b["success_rate"] for b in r["by_policy"]]
        goal = r["goal"]
        met = "" if goal is None else ("yes" if rates[-1] >= goal else "**no**")
        lines.append(f"| {r['kind']} | {r['size']:g} | {r['trials']} | {r['seed']} | "
                     + " | ".join(f"{x:.3f}" for x in rates) +
                     f" | {'' if goal is None else f'≥ {goal:.2f}'} | {met} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
