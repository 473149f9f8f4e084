"""Climb success by the context a plan puts a climb in: the angle off square, a running start, the run-out.

eval-policy measures each climb limit in one geometry (square on, standing 2 m before the riser, the next waypoint
1.2 m past it). A plan's climbs differ: the robot arrives walking through a waypoint before the riser, crosses the
face off square (or steps down off square), or must stop on the block just past it. This bench measures a policy
across those contexts (CAPABILITY rules, fixed seeds), the evidence for the planner's plan-like climb limits
(``traversal``: ``OBLIQUE_TOL_DEG``; ``capability``: ``max_climb_running_m``, ``max_climb_short_m``,
``max_climb_oblique_m``, ``max_climb_down_oblique_m``).

Far off square (``traversal.STEEP_OBLIQUE_DEG``; ``max_climb_steep_m``): single risers crossed 40–75° off square,
and flights of 5 risers with several treads crossed 0–55° off square, as a plan crosses a DEM's terraces; trenches
crossed 0–50° off square (``traversal.GAP_OBLIQUE_TOL_DEG``; ``max_gap_oblique_m``).

    .venv/bin/python bench/climb_contexts.py [--policy models/policy/policy.npz] [--trials 60] [--out FILE.md]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from s3d_trainer.evaluate import crossing_line as line  # points along a line crossing the face at x = 3 m

ANGLES_DEG = (0.0, 10.0, 15.0, 20.0, 25.0, 30.0)
ANGLE_HEIGHTS_M = (0.3, 0.4, 0.5)
#: (label, last waypoint before the riser (m; None = standing start 2 m before it), run-out past the riser (m))
RUN_UPS: tuple[tuple[str, float | None, float], ...] = (
    ("standing 2 m before, out 1.2 m (the block_up cell)", None, 1.2),
    ("walking through 0.4 m before, out 1.2 m", 0.4, 1.2),
    ("walking through 1.0 m before, out 1.2 m (the climb_running cell)", 1.0, 1.2),
    ("walking through 1.5 m before, out 1.2 m", 1.5, 1.2),
    ("walking through 1.5 m before, out 2.0 m", 1.5, 2.0),
    ("standing 2 m before, out 0.4 m (the climb_short cell)", None, 0.4),
)
RUN_UP_HEIGHTS_M = (0.4, 0.5, 0.6)
DOWN_ANGLES_DEG = (0.0, 20.0, 30.0, 40.0, 50.0)
DOWN_HEIGHTS_M = (0.2, 0.3, 0.45)
#: (label, waypoints): a straight run-up from standing 2.5 m before a 0.6 m riser, with and without a waypoint on
#: the line before it (only the waypoint switch differs)
SWITCHES = (("standing 2.5 m before, no waypoint before the riser", [(0.5, 2.0), (4.2, 2.0), (5.4, 2.0)]),
            ("standing 2.5 m before, a waypoint on the line 1.0 m before", [(0.5, 2.0), (2.0, 2.0), (4.2, 2.0),
                                                                          (5.4, 2.0)]),
            ("standing 2.5 m before, a waypoint on the line 0.5 m before", [(0.5, 2.0), (2.5, 2.0), (4.2, 2.0),
                                                                          (5.4, 2.0)]))
STEEP_ANGLES_DEG = (40.0, 45.0, 55.0, 65.0, 75.0)
STEEP_HEIGHTS_M = (0.1, 0.12, 0.15, 0.2, 0.3)
FLIGHT_ANGLES_DEG = (0.0, 25.0, 40.0, 55.0)
#: (riser m, tread m) of the flights of FLIGHT_RISERS risers
FLIGHTS = ((0.12, 0.3), (0.15, 0.3), (0.12, 0.5), (0.15, 0.5), (0.15, 0.7))
FLIGHT_RISERS = 5
#: trenches (1 m deep) crossed off square: widths (m) and angles (deg)
TRENCH_WIDTHS_M = (0.2, 0.4, 0.6)
TRENCH_ANGLES_DEG = (0.0, 20.0, 35.0, 50.0)
#: (eval cell, size, the obstacle's near face x (m)): the largest sizes of the limits with no plan-like variant
OTHERS = (("gap", 0.9, 2.8), ("hurdle", 0.4, 3.0), ("block_down", 0.6, 2.6))


def run(policy: Any, heights: float, pts: list[tuple[float, float]], trials: int, seed: int,
        width_m: float = 4.0, down: bool = False) -> float:
    """Success rate of ``trials`` robots on a step up (``down``: a step down) of ``heights`` m at x = 3 m following
    waypoints ``pts``."""
    from s3d_shared.executor import ExecConfig, execute_plan
    from s3d_shared.maps import MapCanvas
    from s3d_shared.rules import CAPABILITY
    from s3d_shared.scene import build_scene
    from s3d_trainer.evaluate import _plan

    t = MapCanvas(8.0, width_m).rect(0.0, 3.0, 0.0, width_m, heights) if down else \
        MapCanvas(8.0, width_m).rect(3.0, 8.0, 0.0, width_m, heights)
    t = t.build("climb")
    cfg = ExecConfig.of(CAPABILITY, trials=trials, seed=seed)
    res = execute_plan(build_scene(t, trials, mode=cfg.terrain_mode), _plan(pts), policy, cfg)
    return res.n_success / max(res.n_trials, 1)


def flight(policy: Any, riser: float, tread: float, deg: float, trials: int, seed: int) -> float:
    """Success rate on ``FLIGHT_RISERS`` risers up from x = 3 m, ``tread`` apart, crossed ``deg`` off square from
    standing 2 m before the first to 1.2 m past the last (along the line)."""
    from s3d_shared.executor import ExecConfig, execute_plan
    from s3d_shared.maps import MapCanvas
    from s3d_shared.rules import CAPABILITY
    from s3d_shared.scene import build_scene
    from s3d_trainer.evaluate import _plan

    length = 3.0 + FLIGHT_RISERS * tread + 4.0
    can = MapCanvas(length, 12.0)
    for k in range(FLIGHT_RISERS):
        can.rect(3.0 + k * tread, length, 0.0, 12.0, riser * (k + 1))
    end = (FLIGHT_RISERS - 1) * tread / np.cos(np.radians(deg)) + 2.4  # 2.4 m past the last riser
    pts = line(deg, 2.0, np.linspace(-2.0, end, int(np.ceil((end + 2.0) / 2.0)) + 1))  # edges of at most 2 m
    cfg = ExecConfig.of(CAPABILITY, trials=trials, seed=seed)
    res = execute_plan(build_scene(can.build("flight"), trials, mode=cfg.terrain_mode), _plan(pts), policy, cfg)
    return res.n_success / max(res.n_trials, 1)


def trench(policy: Any, width: float, deg: float, trials: int, seed: int) -> float:
    """Success rate across a 1 m deep trench from x = 3 m, ``width`` wide, crossed ``deg`` off square from standing
    2 m before it to 1.2 and 2.4 m past it (along the line)."""
    from s3d_shared.executor import ExecConfig, execute_plan
    from s3d_shared.maps import MapCanvas
    from s3d_shared.rules import CAPABILITY
    from s3d_shared.scene import build_scene
    from s3d_trainer.evaluate import _plan

    can = MapCanvas(9.0, 9.0).rect(3.0, 3.0 + width, 0.0, 9.0, -1.0)
    across = width / np.cos(np.radians(deg))
    pts = line(deg, 2.0, (-2.0, across + 1.2, across + 2.4))
    cfg = ExecConfig.of(CAPABILITY, trials=trials, seed=seed)
    res = execute_plan(build_scene(can.build("trench"), trials, mode=cfg.terrain_mode), _plan(pts), policy, cfg)
    return res.n_success / max(res.n_trials, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="models/policy/policy.npz")
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--out", default=None, help="write the tables as markdown here")
    a = ap.parse_args()
    from s3d_shared.executor import ExecConfig, execute_plan
    from s3d_shared.policy import MLPPolicy
    from s3d_shared.rules import CAPABILITY
    from s3d_shared.scene import build_scene
    from s3d_trainer.evaluate import cell_map_and_plan

    pol = MLPPolicy.load(a.policy)
    t0 = time.time()

    def emit(label: str, rates: list[float]) -> None:
        """Append the table row ``| label | rate | … |`` and print it with the elapsed time."""
        lines.append(f"| {label} | " + " | ".join(f"{v:.2f}" for v in rates) + " |")
        print(lines[-1], f"[{time.time() - t0:.0f} s]", flush=True)

    lines = [f"# Climbs by context ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})", "",
             f"`python bench/climb_contexts.py --policy {a.policy} --trials {a.trials}`; policy stage "
             f"{pol.meta.get('stage')}, {pol.meta.get('total_steps')} steps; CAPABILITY rules; a step up at x = 3 m.",
             "", "## Off square (standing 2 m before the riser along the line, the next waypoint 1.2 m past it)", "",
             "| height (m) | " + " | ".join(f"{d:g}°" for d in ANGLES_DEG) + " |",
             "|---|" + "---|" * len(ANGLES_DEG)]
    seed = 0
    for h in ANGLE_HEIGHTS_M:
        row = []
        for deg in ANGLES_DEG:
            tn = np.tan(np.radians(deg))
            seed += 1
            row.append(run(pol, h, [(1.0, 1.0), (4.2, 1.0 + 3.2 * tn), (5.4, 1.0 + 4.4 * tn)], a.trials, seed))
        emit(f"{h:g}", row)
    lines += ["", "## Steps down off square (standing on the step 2 m before its edge)", "",
              "| height (m) | " + " | ".join(f"{d:g}°" for d in DOWN_ANGLES_DEG) + " |",
              "|---|" + "---|" * len(DOWN_ANGLES_DEG)]
    for h in DOWN_HEIGHTS_M:
        row = []
        for deg in DOWN_ANGLES_DEG:
            tn = np.tan(np.radians(deg))
            seed += 1
            row.append(run(pol, h, [(1.0, 1.0), (4.2, 1.0 + 3.2 * tn), (5.4, 1.0 + 4.4 * tn)], a.trials, seed,
                           width_m=5.5, down=True))
        emit(f"{h:g}", row)
    lines += ["", "## Run-up and run-out (square on)", "",
              "| context | " + " | ".join(f"{h:g} m" for h in RUN_UP_HEIGHTS_M) + " |",
              "|---|" + "---|" * len(RUN_UP_HEIGHTS_M)]
    y = 2.0
    for label, before, out in RUN_UPS:
        row = []
        for h in RUN_UP_HEIGHTS_M:
            seed += 1
            w1 = 3.0 - (before if before is not None else 2.0)
            pts = ([(w1 - 1.5, y)] if before is not None else []) + [(w1, y), (3.0 + out, y), (3.0 + out + 1.2, y)]
            row.append(run(pol, h, pts, a.trials, seed))
        emit(label, row)
    lines += ["", "## The other obstacles, standing (the eval cell) and walking through a waypoint 1.0 m before", "",
              "| cell | standing | walking |", "|---|---|---|"]
    for kind, size, face in OTHERS:
        tmap, plan = cell_map_and_plan(kind, size)
        seed += 1
        walk = np.vstack([plan[:1], [face - 1.0, plan[0, 1], plan[0, 2]], plan[1:]])
        rates = []
        for pl in (plan, walk):
            cfg = ExecConfig.of(CAPABILITY, trials=a.trials, seed=seed)
            res = execute_plan(build_scene(tmap, a.trials, mode=cfg.terrain_mode), pl, pol, cfg)
            rates.append(res.n_success / max(res.n_trials, 1))
        emit(f"{kind} {size:g} m", rates)
    lines += ["", "## Passing a waypoint before the riser (0.6 m, square on, the same 2.5 m straight run-up)", "",
              "| context | 0.6 m |", "|---|---|"]
    for label, pts in SWITCHES:
        seed += 1
        emit(label, [run(pol, 0.6, pts, a.trials, seed)])
    lines += ["", "## Far off square (standing 2 m before the riser along the line, waypoints 1.2 and 2.4 m past it)",
              "", "| height (m) | " + " | ".join(f"{d:g}°" for d in STEEP_ANGLES_DEG) + " |",
              "|---|" + "---|" * len(STEEP_ANGLES_DEG)]
    for h in STEEP_HEIGHTS_M:
        row = []
        for deg in STEEP_ANGLES_DEG:
            seed += 1
            pts = line(deg, 2.0, (-2.0, 1.2, 2.4))  # the start, 1.2 m and 2.4 m past the riser
            row.append(run(pol, h, pts, a.trials, seed, width_m=7.0))
        emit(f"{h:g}", row)
    lines += ["", f"## Flights of {FLIGHT_RISERS} risers up off square (standing 2 m before the first, waypoints at "
              "most 2 m apart along the line)", "",
              "| riser (m), tread (m) | " + " | ".join(f"{d:g}°" for d in FLIGHT_ANGLES_DEG) + " |",
              "|---|" + "---|" * len(FLIGHT_ANGLES_DEG)]
    for riser, tread in FLIGHTS:
        row = []
        for deg in FLIGHT_ANGLES_DEG:
            seed += 1
            row.append(flight(pol, riser, tread, deg, a.trials, seed))
        emit(f"{riser:g}, {tread:g}", row)
    lines += ["", "## Trenches (1 m deep) off square (standing 2 m before, waypoints 1.2 and 2.4 m past it)", "",
              "| width (m) | " + " | ".join(f"{d:g}°" for d in TRENCH_ANGLES_DEG) + " |",
              "|---|" + "---|" * len(TRENCH_ANGLES_DEG)]
    for w in TRENCH_WIDTHS_M:
        row = []
        for deg in TRENCH_ANGLES_DEG:
            seed += 1
            row.append(trench(pol, w, deg, a.trials, seed))
        emit(f"{w:g}", row)
    lines += ["", f"{time.time() - t0:.0f} s."]
    text = "\n".join(lines) + "\n"
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
