"""Ground-truth check of plans (thesis 4.2.2): plan the built-in maps, execute the plans in the sim, compare.

    .venv/bin/python bench/execute_plans.py [--maps min_energy] [--trials 20] [--model predicted|analytical]
                                            [--policy default policy-next ...]
                                            [--out bench/results/execution.md] [--json-dir out/execution]

Per map: S3D (the chosen cost model, w = 1, the map's objective), S3D with ``--success-threshold`` (edges predicted
below it pruned; 0 skips the row) and the obstacle-avoidance baseline (same model, w = 1), all with 1000 samples
(1400 on ``long_horizon``), seed 0. Each plan runs ``--trials`` times with the
committed policy in ``s3d_shared.executor`` (trial 0 on the start, the others up to 0.5 m off it, each first
aligning at the start; ±5° heading rule at every waypoint). Reported: success n/K with the failures by kind and
edge, the plan's predicted success probability (product over its edges), and the predicted vs measured energy
(J, Σ|τ·ω|Δt) and time (s) over the successful trials. Several ``--policy`` values (``default``, a folder under
``models/`` such as ``policy-next``, or a ``.npz`` path) execute the same plans with each policy, on the same trial
seeds, one row per policy.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import collections
import datetime as dt
import json
import time
from pathlib import Path

import torch

from s3d_planner.core.planner import PlanError, PlanQuery, plan
from s3d_shared.capability import load_capability
from s3d_shared.costs.analytical import AnalyticalCostModel
from s3d_shared.costs.predicted import PredictedCostModel
from s3d_shared.executor import ExecConfig, execute_plan
from s3d_shared.maps import BUILTIN_TASKS, builtin_maps
from s3d_sim.policies import policy_label, resolve_policy

OBJECTIVE = {"min_energy": ("energy", 1000), "min_time": ("time", 1000), "long_horizon": ("time", 1400)}


def failures(res) -> str:
    """'3 timeout@e1, 1 fell@approach' style summary of the failed trials."""
    c = collections.Counter()
    for tr in res.trials:
        if not tr.success:
            where = "approach" if tr.failed_edge == -1 else f"e{tr.failed_edge}"
            c[f"{tr.status}@{where}"] += 1
    return ", ".join(f"{n} {k}" for k, n in c.most_common()) or "-"


def fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="plan the built-in maps and execute the plans in the sim")
    ap.add_argument("--maps", nargs="+", default=["min_energy"], choices=list(OBJECTIVE))
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--model", choices=["predicted", "analytical"], default="predicted")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--success-threshold", type=float, default=0.5,
                    help="also plan S3D with edges predicted below this success probability pruned (0: skip)")
    ap.add_argument("--policy", nargs="+", default=["default"],
                    help="execute every plan with each of these policies (default, a models/ folder, or a .npz)")
    ap.add_argument("--out", type=Path, default=None, help="also write the table to this markdown file")
    ap.add_argument("--json-dir", type=Path, default=Path("out/execution"), help="plans and full results")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    cap = load_capability()
    maps = builtin_maps(cap)
    model = PredictedCostModel.load() if a.model == "predicted" else AnalyticalCostModel.load(cap=cap)
    policies = [(policy_label(n), resolve_policy(None, default=n)) for n in a.policy]
    a.json_dir.mkdir(parents=True, exist_ok=True)
    rows = ["| map | planner | policy | waypoints | success meas (pred p) | failures | energy J pred / meas | "
            "time s pred / meas |", "|---|---|---|---|---|---|---|---|"]
    thr = a.success_threshold
    variants = [("s3d", "s3d", None)] + ([(f"s3d p>={thr:g}", "s3d", thr)] if thr > 0 else []) + [
        ("obstacle_avoidance", "obstacle_avoidance", None)]
    t_start = time.perf_counter()
    for name in a.maps:
        objective, samples = OBJECTIVE[name]
        start, goal = BUILTIN_TASKS[name]
        for label, planner, threshold in variants:
            q = PlanQuery(start=start, goal=goal, objective=objective, planner=planner, samples=samples,
                          seed=a.seed, time_budget_s=120.0, success_threshold=threshold)
            try:
                r = plan(maps[name], cap, model, q)
            except PlanError as exc:
                rows.append(f"| {name} | {label} | - | - | no plan: {exc.code} | - | - | - |")
                continue
            t = r.totals
            stem = f"{name}.{planner}" + ("" if threshold is None else f".p{threshold:g}")
            (a.json_dir / f"{stem}.plan.json").write_text(json.dumps(
                {"map_id": name, "planner": planner, "success_threshold": threshold, "model": a.model, "totals": t,
                 "waypoints": [{"x": x, "y": y, "heading": h} for x, y, h in r.waypoints]}, indent=1))
            for pol_label, policy in policies:  # the same plan and trial seeds for every policy
                res = execute_plan(maps[name], r.waypoints, policy, ExecConfig(trials=a.trials, seed=a.seed))
                suffix = "" if len(policies) == 1 else f".{pol_label}"
                (a.json_dir / f"{stem}{suffix}.exec.json").write_text(
                    json.dumps(res.to_dict(), indent=1, default=float))
                e_meas = f"{fmt(res.energy_j_mean, '.0f')} ± {fmt(res.energy_j_std, '.0f')}"
                t_meas = f"{fmt(res.time_s_mean, '.1f')} ± {fmt(res.time_s_std, '.1f')}"
                rows.append(f"| {name} | {label} | {pol_label} | {len(r.waypoints)} | {res.n_success}/{res.n_trials} "
                            f"({t['success_p']:.2f}) | "
                            f"{failures(res)} | {t['energy_j']:.0f} / {e_meas} | {t['time_s']:.1f} / {t_meas} |")
                print(rows[-1], flush=True)
    pol = json.loads((Path(os.environ.get("S3D_MODELS_DIR", "models")) / "policy" / "card.json").read_text())
    head = [f"# Plans executed in the sim ({dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC)", "",
            f"`python bench/execute_plans.py --maps {' '.join(a.maps)} --trials {a.trials} --model {a.model} "
            f"--success-threshold {thr:g} --seed {a.seed} --policy {' '.join(a.policy)}`; "
            f"default policy stage {pol.get('latest_stage')}, cost model {a.model} "
            f"({'provisional' if model.info().get('provisional') else 'trained'}), capability "
            f"{'provisional' if cap.provisional else 'measured'}; {time.perf_counter() - t_start:.0f} s.", ""]
    text = "\n".join(head + rows) + "\n"
    print(text)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
