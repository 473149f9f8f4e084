"""Pareto plan-set benchmark: front size and time of ``objective: "pareto"`` on the built-in 10 × 10 m maps.

    .venv/bin/python bench/pareto.py [--maps min_energy,min_time] [--samples 200,300] [--eps 0,0.05]
                                     [--max-plans 10] [--repeats 3] [--cost-model predicted] [--out FILE]

Per map × samples × ε: the median CPU time (``time.process_time``: this process's, the figure that does not depend
on what else the machine runs) and wall time of ``core.pareto.plan_pareto`` over ``--repeats`` runs (seed 0, so
the same roadmap each time; one untimed warm-up per map fills the map's cached masks as a running service has
them), its phases (node generation, cost evaluation, search), the size of the front found, the plans returned
(≤ ``--max-plans``), labels and expansions, and the least energy, least time and best success on the front.
Single-threaded (torch and BLAS threads 1), as the service plans. Writes a markdown table (stdout, ``--out``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import datetime as dt  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402

from s3d_planner.core.pareto import plan_pareto  # noqa: E402
from s3d_planner.core.planner import PlanQuery  # noqa: E402
from s3d_shared.capability import load_capability  # noqa: E402
from s3d_shared.costs.analytical import AnalyticalCostModel  # noqa: E402
from s3d_shared.costs.predicted import PredictedCostModel  # noqa: E402
from s3d_shared.maps import BUILTIN_TASKS, builtin_maps  # noqa: E402


def run(maps: list[str], samples: list[int], eps: list[float], max_plans: int, repeats: int,
        cost_model: str) -> str:
    """The markdown table of the benchmark (see the module docstring)."""
    torch.set_num_threads(1)
    cap = load_capability()
    model = PredictedCostModel.load() if cost_model == "predicted" else AnalyticalCostModel.load(cap=cap)
    built = builtin_maps(cap)
    rows = [f"Pareto plan sets, {cost_model} costs, max_plans = {max_plans}, median of {repeats} "
            f"({platform.processor() or platform.machine()}, {os.cpu_count()} cores, {dt.date.today()}, "
            f"single-threaded; load average {os.getloadavg()[0]:.1f} at the start)", "",
            "| map | samples | ε | CPU s | wall s | node-gen s | cost-eval s | search s | front | returned | labels | "
            "expansions | least energy J | least time s | best success |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in maps:
        start, goal = BUILTIN_TASKS[name]
        plan_pareto(built[name], cap, model, PlanQuery(start=start, goal=goal, samples=60), 1)  # warm the masks
        for n in samples:
            for e in eps:
                q = PlanQuery(start=start, goal=goal, samples=n, seed=0, time_budget_s=300.0)
                times, cpu, res = [], [], None
                for _ in range(repeats):
                    t0, c0 = time.perf_counter(), time.process_time()
                    res = plan_pareto(built[name], cap, model, q, max_plans, e)
                    times.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)
                assert res is not None
                s = res.stats
                tot = [p.totals for p in res.plans]
                rows.append(
                    f"| {name} | {n} | {e:g} | {statistics.median(cpu):.2f} | {statistics.median(times):.2f} | "
                    f"{s['node_generation_s']:.2f} | "
                    f"{s['cost_evaluation_s']:.2f} | {s['search_s']:.2f} | {res.front_size} | {len(res.plans)} | "
                    f"{s['labels']} | {s['expansions']} | {min(t['energy_j'] for t in tot):.0f} | "
                    f"{min(t['time_s'] for t in tot):.2f} | {max(t['success_p'] for t in tot):.3f} |")
                print(rows[-1], flush=True)
    return "\n".join(rows) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", default="min_energy,min_time")
    ap.add_argument("--samples", default="200,300")
    ap.add_argument("--eps", default="0,0.05")
    ap.add_argument("--max-plans", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cost-model", choices=["predicted", "analytical"], default="predicted")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    table = run(a.maps.split(","), [int(x) for x in a.samples.split(",")], [float(x) for x in a.eps.split(",")],
                a.max_plans, a.repeats, a.cost_model)
    print(table)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(table)


if __name__ == "__main__":
    main()
