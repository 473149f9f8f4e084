"""The plan-like climb limits, A/B on the same requests: the course suite planned by S3D (learned costs, objective
energy) with the committed capability spec and with its plan-like climb limits removed (``max_climb_running_m``,
``max_climb_short_m``, ``max_climb_oblique_m``: every climb held to ``max_climb_up_m`` only, as before them), each
plan executed K times.

    .venv/bin/python bench/climb_limits_ab.py [--families clutter blocks multilevel dem mixed] [--seeds 0 1 3 4]
        [--levels 0 1 2] [--pairs 2] [--k 10] [--policy default] [--out bench/results/climb_limits_ab.md]
        [--json out/climb_limits_ab.json] [--unset max_climb_steep_m]

``--unset`` names the limits the second arm drops (default: every plan-like limit, ``PLAN_LIMIT_FIELDS``), so one
rule can be judged alone on the same requests.

A plan both arms make alike is executed once and counts for both (the executor's trials depend on the plan and the
seed only), so the runs go where the rule changed a plan. Per family: requests, plans that changed, plans made
(refusals), runs that reached the goal, and the failures on climbs up.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime as dt
import json
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from courses.families import make_course  # noqa: E402
from courses_run import _policies, failures, samples_for  # noqa: E402

ARMS = ("limits", "no_limits")


def run_request(course: Any, pair: int, caps: dict[str, Any], model: Any, policy: Any, k: int,
                seed: int) -> dict[str, Any]:
    """Plan one start/goal pair with each arm's spec; execute each distinct plan ``k`` times (SERVICE rules)."""
    from s3d_planner.core.planner import PlanError, PlanQuery, plan
    from s3d_shared.executor import ExecConfig, execute_plan
    from s3d_shared.rules import SERVICE

    start, goal = course.pairs[pair]
    rec: dict[str, Any] = {"course": course.name, "family": course.family, "level": course.level, "pair": pair}
    done: dict[tuple, dict[str, Any]] = {}
    for arm, cap in caps.items():
        q = PlanQuery(start=start, goal=goal, objective="energy", samples=samples_for(course), seed=seed,
                      time_budget_s=120.0)
        try:
            r = plan(course.terrain, cap, model, q)
        except PlanError as exc:
            rec[arm] = {"planned": False, "code": exc.code}
            continue
        key = tuple(tuple(round(v, 6) for v in w) for w in r.waypoints)
        if key not in done:
            res = execute_plan(course.terrain, r.waypoints, policy, ExecConfig.of(SERVICE, trials=k, seed=seed))
            done[key] = {"success": res.n_success, "runs": res.n_trials,
                         "failures": failures(course.terrain, r.waypoints, res, caps["no_limits"])}
        rec[arm] = {"planned": True, "waypoints": [list(w) for w in r.waypoints], "energy_j": r.totals["energy_j"],
                    **done[key]}
    a, b = rec[ARMS[0]], rec[ARMS[1]]
    rec["changed"] = a.get("waypoints") != b.get("waypoints")
    return rec


def table(recs: list[dict[str, Any]]) -> list[str]:
    rows = ["| family | requests | plans changed | planned (limits / none) | reached the goal (limits / none) | "
            "falls on climbs up (limits / none) |", "|---|---|---|---|---|---|"]
    fams = list(dict.fromkeys(r["family"] for r in recs))
    for fam in [*fams, "all"]:
        rs = [r for r in recs if fam in ("all", r["family"])]
        cells = []
        for key in ("planned", "success", "climb"):
            vals = []
            for arm in ARMS:
                ex = [r[arm] for r in rs if r[arm]["planned"]]
                if key == "planned":
                    vals.append(f"{len(ex)}")
                elif key == "success":
                    vals.append(f"{sum(e['success'] for e in ex)}/{sum(e['runs'] for e in ex)}")
                else:
                    vals.append(str(sum(v for e in ex for f, v in e["failures"].items() if f.endswith("@climb_up"))))
            cells.append(" / ".join(vals))
        name = f"**{fam}**" if fam == "all" else fam
        rows.append(f"| {name} | {len(rs)} | {sum(r['changed'] for r in rs)} | " + " | ".join(cells) + " |")
    rows += ["", "| course seed | requests | plans changed | reached the goal (limits / none) |", "|---|---|---|---|"]
    for sd in sorted({r["seed"] for r in recs}):
        rs = [r for r in recs if r["seed"] == sd]
        got = [f"{sum(r[arm]['success'] for r in rs if r[arm]['planned'])}/"
               f"{sum(r[arm]['runs'] for r in rs if r[arm]['planned'])}" for arm in ARMS]
        rows.append(f"| {sd} | {len(rs)} | {sum(r['changed'] for r in rs)} | {' / '.join(got)} |")
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--families", nargs="+", default=["clutter", "blocks", "multilevel", "dem", "mixed"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 3, 4])
    ap.add_argument("--levels", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--sizes", nargs="+", type=float, default=[10.0])
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--policy", default="default")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=Path("out/climb_limits_ab.json"))
    ap.add_argument("--unset", nargs="+", default=None,
                    help="the limits the second arm drops (default: every plan-like limit)")
    ap.add_argument("--from-json", nargs="+", type=Path, default=None,
                    help="tabulate these runs' records together (e.g. seeds run in two processes); no planning")
    a = ap.parse_args(argv)
    if a.from_json:
        recs = [r for p in a.from_json for r in json.loads(p.read_text())]
        text = "\n".join([f"# Plan-like climb limits, A/B ({dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC)", "",
                          "`python bench/climb_limits_ab.py --from-json " + " ".join(map(str, a.from_json))
                          + f"`; course seeds {sorted({r['seed'] for r in recs})}.", "", *table(recs)]) + "\n"
        print(text)
        if a.out:
            a.out.parent.mkdir(parents=True, exist_ok=True)
            a.out.write_text(text)
        return

    import torch

    from s3d_shared.capability import PLAN_LIMIT_FIELDS, load_capability
    from s3d_shared.costs.predicted import PredictedCostModel

    torch.set_num_threads(1)
    cap = load_capability()
    unset = tuple(a.unset or PLAN_LIMIT_FIELDS)
    if set(unset) - set(PLAN_LIMIT_FIELDS):
        ap.error(f"--unset takes plan-like limits only: {', '.join(PLAN_LIMIT_FIELDS)}")
    caps = {"limits": cap, "no_limits": cap.model_copy(update=dict.fromkeys(unset))}
    model = PredictedCostModel.load()
    (_, policy), = _policies([a.policy])
    jobs = [(f, lv, s, sd, p) for sd in a.seeds for f in a.families for lv in a.levels for s in a.sizes
            for p in range(a.pairs)]
    recs: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    course = None
    for i, (fam, lv, size, sd, p) in enumerate(jobs):
        if course is None or (course.family, course.level, course.size_m, course.seed) != (fam, lv, size, sd):
            course = make_course(fam, lv, size, sd, a.pairs)
        rec = run_request(course, p, caps, model, policy, a.k, sd)
        rec["seed"] = sd
        recs.append(rec)
        el = time.perf_counter() - t0
        print(f"[{i + 1}/{len(jobs)}] {course.name} pair {p}: changed {rec['changed']}, "
              + ", ".join(f"{arm} {rec[arm].get('success', rec[arm].get('code'))}" for arm in ARMS)
              + f"; ETA {el / (i + 1) * (len(jobs) - i - 1):.0f} s", flush=True)
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(recs, indent=1, default=float))
    cmd = " ".join(["python bench/climb_limits_ab.py", *(argv if argv is not None else sys.argv[1:])])
    text = "\n".join([f"# Plan-like climb limits, A/B ({dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC)", "",
                      f"`{cmd}`; S3D, learned costs, objective energy; course seeds {a.seeds}, levels {a.levels}, "
                      f"{a.pairs} pairs, K = {a.k} (SERVICE rules), policy {a.policy}; limits: climb "
                      f"{cap.max_climb_up_m} m, reached walking {cap.max_climb_running_m} m, ending near the riser "
                      f"{cap.max_climb_short_m} m, off square {cap.max_climb_oblique_m} m, far off square "
                      f"{cap.max_climb_steep_m} m; none: without {', '.join(unset)}; "
                      f"{time.perf_counter() - t0:.0f} s.", "", *table(recs)]) + "\n"
    print(text)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)


if __name__ == "__main__":
    main()
