"""Run the course suite: plan every start/goal pair with S3D (learned and analytical costs) and the
obstacle-avoidance baseline, and with ``--execute K`` run every plan K times in the sim.

    .venv/bin/python bench/courses_run.py [--sizes 10] [--levels 0 1 2] [--families stairs ramps ...]
        [--pairs 3] [--seed 0] [--execute 10] [--policy default other-policy-name-or-path ...]
        [--out bench/results/courses.md] [--json-dir out/courses_run] [--quick]

Per family it reports: planned / refused (with the refusal codes), planning time (median s), predicted cost,
and with ``--execute``: execution success (runs that reached the goal / runs), failures by kind (fell, timeout)
and by the obstacle on the failed edge (climb up/down, gap, hurdle, rough/flat), measured energy and time.
Several ``--policy`` values execute the same plans with each policy, side by side. Writes a markdown table
(``--out``), the full JSON and one PNG per family with the maps and their S3D plans (``--json-dir``).
``--quick``: 10 m courses, level 1, 1 pair, no execution (a smoke run of every family).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import collections
import datetime as dt
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from courses.families import FAMILIES, LEVELS, Course, make_course  # noqa: E402

PLANNERS = (("s3d predicted", "s3d", "predicted"), ("s3d analytical", "s3d", "analytical"),
            ("baseline", "obstacle_avoidance", "predicted"))
SAMPLES_PER_M2 = 10.0
MAX_SAMPLES = 5000


def samples_for(course: Course) -> int:
    return int(min(MAX_SAMPLES, max(1000, SAMPLES_PER_M2 * course.size_m**2)))


def obstacle_kind(terrain: Any, a: tuple[float, float], b: tuple[float, float], cap: Any) -> str:
    """What an edge a → b crosses, by its largest feature relative to the capability: stairs, climb_up,
    climb_down, gap, hurdle, slope, rough, or flat."""
    from s3d_shared.traversal import segment_features

    f = segment_features(terrain, np.array([a[0]]), np.array([a[1]]), np.array([b[0]]), np.array([b[1]]),
                         cap.gap_depth_m)
    g = f.ground

    def rel(v: np.ndarray, lim: float) -> float:
        return float(v[0]) / max(lim, 1e-6)

    scores = {"stairs": max(rel(g.stair_up_m, cap.max_stair_riser_up_m),
                            rel(g.stair_down_m, cap.max_stair_riser_down_m)),
              "climb_up": rel(g.riser_up_m, cap.max_climb_up_m),
              "climb_down": rel(g.riser_down_m, cap.max_climb_down_m),
              "gap": rel(f.gap_m, cap.max_gap_m), "hurdle": rel(f.hurdle_m, cap.max_hurdle_m),
              "slope": max(rel(g.slope_up_deg, cap.max_slope_up_deg), rel(g.slope_down_deg, cap.max_slope_down_deg)),
              "rough": rel(g.roughness_m, cap.max_roughness_m)}
    k, v = max(scores.items(), key=lambda kv: kv[1])
    return k if v >= 0.1 else "flat"


def failures(terrain: Any, waypoints: Any, res: Any, cap: Any) -> dict[str, int]:
    """Failed trials of an execution ``res`` by ``status@obstacle`` on the edge they failed on (``approach`` before
    the first waypoint)."""
    fails: collections.Counter[str] = collections.Counter()
    for tr in res.trials:
        if tr.success:
            continue
        e = tr.failed_edge
        where = "approach" if e is None or e < 0 else obstacle_kind(terrain, waypoints[e][:2], waypoints[e + 1][:2],
                                                                    cap)
        fails[f"{tr.status}@{where}"] += 1
    return dict(fails)


def _policies(names: list[str]) -> list[tuple[str, Any]]:
    """(label, policy) per name: ``default``, a folder under ``models/``, or a ``.npz`` path (the sim's resolver)."""
    from s3d_sim.policies import policy_label, resolve_policy

    return [(policy_label(n), resolve_policy(None, default=n)) for n in names]


def run_course(course: Course, models: dict[str, Any], cap: Any, policies: list[tuple[str, Any]], k: int,
               seed: int, execute: tuple[str, ...] = ("s3d predicted", "baseline")) -> list[dict[str, Any]]:
    """Plan (and execute) every pair of ``course`` with every planner; one record per (pair, planner)."""
    from s3d_planner.core.planner import PlanError, PlanQuery, plan
    from s3d_shared.executor import ExecConfig, execute_plan
    from s3d_shared.rules import SERVICE

    terrain = course.terrain
    recs = []
    for i, (start, goal) in enumerate(course.pairs):
        for label, planner, model in PLANNERS:
            rec: dict[str, Any] = {"course": course.name, "family": course.family, "level": course.level,
                                   "size_m": course.size_m, "pair": i, "planner": label}
            q = PlanQuery(start=start, goal=goal, objective="energy", planner=planner, samples=samples_for(course),
                          seed=seed, time_budget_s=120.0)
            t0 = time.perf_counter()
            try:
                r = plan(terrain, cap, models[model], q)
            except PlanError as exc:
                rec.update(planned=False, code=exc.code, detail=exc.detail, plan_s=time.perf_counter() - t0)
                recs.append(rec)
                continue
            rec.update(planned=True, plan_s=time.perf_counter() - t0, waypoints=[list(w) for w in r.waypoints],
                       predicted=r.totals)
            if k > 0 and label in execute:
                rec["executions"] = {}
                for pname, pol in policies:
                    res = execute_plan(terrain, r.waypoints, pol, ExecConfig.of(SERVICE, trials=k, seed=seed))
                    rec["executions"][pname] = {"success": res.n_success, "runs": res.n_trials,
                                                "failures": failures(terrain, r.waypoints, res, cap),
                                                "energy_j_mean": res.energy_j_mean,
                                                "time_s_mean": res.time_s_mean}
            recs.append(rec)
    return recs


def family_rows(recs: list[dict[str, Any]], policies: list[str], k: int) -> list[str]:
    rows = []
    by = collections.defaultdict(list)
    for r in recs:
        by[(r["family"], r["planner"])].append(r)
    for (fam, planner), rs in sorted(by.items(), key=lambda kv: (FAMILIES.index(kv[0][0]), kv[0][1])):
        ok = [r for r in rs if r["planned"]]
        codes = collections.Counter(r["code"] for r in rs if not r["planned"])
        refused = ", ".join(f"{n} {c}" for c, n in codes.most_common()) or "-"
        t = statistics.median(r["plan_s"] for r in ok) if ok else float("nan")
        cost = statistics.median(r["predicted"]["energy_j"] for r in ok) if ok else float("nan")
        row = f"| {fam} | {planner} | {len(ok)}/{len(rs)} | {refused} | {t:.2f} | {cost:.0f} |"
        for p in policies if k > 0 else []:
            ex = [r["executions"][p] for r in ok if "executions" in r]
            if not ex:
                row += " - | - |"
                continue
            n_ok, n = sum(e["success"] for e in ex), sum(e["runs"] for e in ex)
            fails: collections.Counter[str] = collections.Counter()
            for e in ex:
                fails.update(e["failures"])
            top = ", ".join(f"{v} {f}" for f, v in fails.most_common(3)) or "-"
            row += f" {n_ok}/{n} | {top} |"
        rows.append(row)
    return rows


def plot_family(courses: list[Course], recs: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(courses), figsize=(4.2 * len(courses), 4.2), squeeze=False)
    colours = {"s3d predicted": "r", "s3d analytical": "m", "baseline": "b"}
    for ax, c in zip(axes[0], courses, strict=True):
        h = np.ma.masked_invalid(c.heights)
        ax.imshow(h, extent=(0, c.size_m, 0, c.size_m), origin="upper", cmap="terrain",
                  vmin=max(-1.0, float(h.min())), vmax=max(0.2, float(h.max())))
        ax.set_facecolor("0.6")
        for r in recs:
            if r["course"] == c.name and r["planned"]:
                w = np.array(r["waypoints"])
                ax.plot(w[:, 0], w[:, 1], "-", color=colours[r["planner"]], lw=1.0)
        for (sx, sy, _), (gx, gy) in c.pairs:
            ax.plot(sx, sy, "go", ms=4)
            ax.plot(gx, gy, "k*", ms=6)
        ax.set_title(c.name, fontsize=8)
    axes[0][0].plot([], [], "r-", label="S3D predicted")
    axes[0][0].plot([], [], "m-", label="S3D analytical")
    axes[0][0].plot([], [], "b-", label="baseline")
    axes[0][0].legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Plan (and execute) the course suite; a table per family.")
    ap.add_argument("--sizes", type=float, nargs="+", default=[10.0])
    ap.add_argument("--levels", type=int, nargs="+", default=list(LEVELS))
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=list(FAMILIES))
    ap.add_argument("--pairs", type=int, default=3, help="start/goal pairs per course")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--execute", type=int, default=0, metavar="K", help="run every plan K times in the sim")
    ap.add_argument("--execute-planners", nargs="+", default=["s3d predicted", "baseline"],
                    choices=[p[0] for p in PLANNERS], help="whose plans --execute runs")
    ap.add_argument("--policy", nargs="+", default=["default"],
                    help="policies to execute with: default, a folder name under models/, or a .npz path")
    ap.add_argument("--out", type=Path, default=None, help="also write the markdown table here")
    ap.add_argument("--json-dir", type=Path, default=Path("out/courses_run"))
    ap.add_argument("--quick", action="store_true", help="10 m, level 1, 1 pair, no execution")
    ap.add_argument("--no-plan-climb-limits", action="store_true",
                    help="plan without the spec's plan-like climb limits (max_climb_running_m, max_climb_short_m, "
                         "max_climb_oblique_m, max_climb_down_oblique_m): every climb held to max_climb_up_m and "
                         "max_climb_down_m only, as before them; the A/B on the same requests")
    a = ap.parse_args(argv)
    if a.quick:
        a.sizes, a.levels, a.pairs, a.execute = [10.0], [1], 1, 0

    import torch

    from s3d_shared.capability import load_capability
    from s3d_shared.costs.analytical import AnalyticalCostModel
    from s3d_shared.costs.predicted import PredictedCostModel

    torch.set_num_threads(1)
    cap = load_capability()
    if a.no_plan_climb_limits:
        cap = cap.without_plan_limits()
    models = {"predicted": PredictedCostModel.load(), "analytical": AnalyticalCostModel.load(cap=cap)}
    policies = _policies(a.policy) if a.execute > 0 else []
    pnames = [n for n, _ in policies]
    a.json_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    recs: list[dict[str, Any]] = []
    for fam in a.families:
        courses = [make_course(fam, lv, s, a.seed, a.pairs) for s in a.sizes for lv in a.levels]
        t0 = time.perf_counter()
        fam_recs = []
        for c in courses:
            fam_recs += run_course(c, models, cap, policies, a.execute, a.seed, tuple(a.execute_planners))
        recs += fam_recs
        plot_family([c for c in courses if c.size_m == min(a.sizes)], fam_recs, a.json_dir / f"{fam}.png")
        done = a.families.index(fam) + 1
        el = time.perf_counter() - t_start
        print(f"[{done}/{len(a.families)}] {fam}: {len(fam_recs)} plans in {time.perf_counter() - t0:.0f} s; "
              f"ETA {el / done * (len(a.families) - done):.0f} s", flush=True)
    head = ["| family | planner | planned | refused (codes) | plan s (median) | predicted energy J (median) |"]
    sep = ["|---|---|---|---|---|---|"]
    for p in pnames:
        head[0] += f" success ({p}) | failures ({p}) |"
        sep[0] += "---|---|"
    cmd = " ".join(["python bench/courses_run.py", *(argv if argv is not None else sys.argv[1:])])
    text = "\n".join([f"# Course suite ({dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC)", "",
                      f"`{cmd}`; sizes {a.sizes} m, levels {a.levels}, {a.pairs} pairs per course, seed {a.seed}, "
                      f"K = {a.execute}; climb limits {cap.max_climb_up_m} m, reached walking "
                      f"{cap.max_climb_running_m}, ending near the riser {cap.max_climb_short_m}, off square "
                      f"{cap.max_climb_oblique_m}; {time.perf_counter() - t_start:.0f} s.", "",
                      *head, *sep, *family_rows(recs, pnames, a.execute)]) + "\n"
    (a.json_dir / "courses_run.json").write_text(json.dumps(recs, indent=1, default=float))
    print(text)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
