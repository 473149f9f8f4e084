"""``make demo``: plan the three built-in maps with S3D (predicted and analytical costs) and the baseline.

Prints the thesis-style table (planner, sampling / node-gen / cost-eval / search seconds, total predicted cost)
and writes one PNG per map with the paths, plus the skilled plan as ``{map}.plan.json`` for ``sim run --plan``.
Then the Pareto front over (energy, time, success) on ``min_energy`` (``core/pareto.py``, exact, predicted costs):
a table of its plans and ``min_energy.pareto.png`` (paths; energy against time coloured by success).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from s3d_planner.core.pareto import plan_pareto
from s3d_planner.core.planner import PlanError, PlanQuery, plan
from s3d_planner.plot import plot_front, plot_plans
from s3d_shared.capability import CapabilitySpec, load_capability
from s3d_shared.costs.analytical import AnalyticalCostModel
from s3d_shared.costs.base import EdgeCostModel
from s3d_shared.costs.predicted import PredictedCostModel
from s3d_shared.maps import BUILTIN_TASKS, builtin_maps
from s3d_shared.terrain import TerrainMap

MAPS = {"min_energy": ("energy", 1000), "min_time": ("time", 1000), "long_horizon": ("time", 1400)}
#: The Pareto demo: map, samples (fewer than the single-objective plans: the exact front search keeps every
#: non-dominated cost vector per state), the most plans shown.
PARETO = ("min_energy", 300, 10)
VARIANTS = [("s3d predicted w=1", "s3d", "predicted", 1.0), ("s3d predicted w=2", "s3d", "predicted", 2.0),
            ("s3d analytical w=1", "s3d", "analytical", 1.0),
            ("obstacle_avoidance w=1", "obstacle_avoidance", "analytical", 1.0)]


def run_demo(out_dir: str | Path = "out/demo", samples: int | None = None) -> None:
    torch.set_num_threads(1)
    out = Path(out_dir)
    cap = load_capability()
    models = {"analytical": AnalyticalCostModel.load(cap=cap), "predicted": PredictedCostModel.load()}
    maps = builtin_maps(cap)
    print(f"capability: {'PROVISIONAL' if cap.provisional else 'measured'} ({cap.source})")
    for k, m in models.items():
        i = m.info()
        print(f"cost model {k}: {'PROVISIONAL ' if i['provisional'] else ''}{i['source']}")
    head = (f"{'map':13s} {'planner':24s} {'sampling':>9s} {'node-gen':>9s} {'cost-eval':>9s} {'search':>8s} "
            f"{'total':>7s} {'exp':>6s} {'wps':>4s} {'objective':>10s} {'energy_j':>9s} {'time_s':>7s}")
    print(head)
    print("-" * len(head))
    for name, (objective, n) in MAPS.items():
        start, goal = BUILTIN_TASKS[name]
        paths = {}
        for label, planner, cm, w in VARIANTS:
            q = PlanQuery(start=start, goal=goal, objective=objective, planner=planner, heuristic_weight=w,
                          samples=samples or n, seed=0)
            try:
                r = plan(maps[name], cap, models[cm], q)
            except PlanError as exc:
                print(f"{name:13s} {label:24s} failed: {exc.code}: {exc.detail}")
                continue
            s = r.stats
            t = r.totals
            print(f"{name:13s} {label:24s} {s['sampling_s']:9.3f} {s['node_generation_s']:9.3f} "
                  f"{s['cost_evaluation_s']:9.3f} {s['search_s']:8.3f} {s['total_s']:7.3f} {s['expansions']:6d} "
                  f"{len(r.waypoints):4d} {objective + '=':>5s}{r.objective_cost:5.1f} {t['energy_j']:9.1f} "
                  f"{t['time_s']:7.1f}")
            paths[f"{label} ({objective} {r.objective_cost:.1f})"] = r.waypoints
            if label == VARIANTS[0][0]:  # the skilled plan, for `sim run --plan` (see `make render`)
                out.mkdir(parents=True, exist_ok=True)
                (out / f"{name}.plan.json").write_text(json.dumps(
                    {"map_id": name, "planner": label, "totals": t,
                     "waypoints": [{"x": x, "y": y, "heading": h} for x, y, h in r.waypoints]}, indent=1))
        png = plot_plans(maps[name], paths, out / f"{name}.png", f"{name}: minimise {objective}")
        print(f"  -> {png}")
    run_pareto_demo(out, maps, cap, models["predicted"])


def run_pareto_demo(out: Path, maps: dict[str, TerrainMap], cap: CapabilitySpec, model: EdgeCostModel) -> Path:
    """Plan the ``PARETO`` front, print its plans and plot it; returns the PNG's path."""
    name, n, k = PARETO
    start, goal = BUILTIN_TASKS[name]
    res = plan_pareto(maps[name], cap, model, PlanQuery(start=start, goal=goal, samples=n, seed=0), max_plans=k)
    s = res.stats
    print(f"\npareto front on {name} ({n} samples, predicted, exact): {res.front_size} non-dominated plans, "
          f"{len(res.plans)} shown, {s['total_s']:.2f} s ({s['labels']} labels, {s['expansions']} expansions)")
    print(f"{'#':>3s} {'energy_j':>9s} {'time_s':>7s} {'success':>8s} {'wps':>4s}")
    for i, p in enumerate(res.plans):
        t = p.totals
        print(f"{i:3d} {t['energy_j']:9.1f} {t['time_s']:7.2f} {t['success_p']:8.3f} {len(p.waypoints):4d}")
    png = plot_front(maps[name], [(p.waypoints, p.totals) for p in res.plans], out / f"{name}.pareto.png",
                     f"{name}: Pareto front ({res.front_size} plans, {len(res.plans)} shown)")
    print(f"  -> {png}")
    return png
