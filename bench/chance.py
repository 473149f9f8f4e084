"""Chance-constrained plans, executed (issue 15 target: "executed plans with a measured success >= 0.9 when
min_success = 0.9: >= 90 %").

    .venv/bin/python bench/chance.py [--min-success 0.9] [--families ...] [--levels 0 1 2] [--course-seeds 0 1]
        [--pairs 1] [--objective energy] [--builtin] [--k 10] [--json out/chance/plans.json] [--out-dir bench/results]
        [--workers 1]
    .venv/bin/python bench/chance.py --from-json bench/results/chance_plans.json   # re-analyse, no sim

Plans every course-suite task (``bench/courses``, 10 m) with S3D and ``min_success`` (``core/chance.py``, the
loaded calibrated predictors, like the service), then executes each plan that is made K times under the
rulebook's ``SERVICE`` preset. Planning, execution and the record are ``bench/calibration.py``'s ``tasks`` and
``run_one``. Written: ``chance.md`` (the fraction of executed plans whose measured success rate is at least
min_success, with its Wilson interval; per family; the refused requests with the best achievable success they
state; each plan's served success, ``s3d_shared.costs.calibration.plan_success``) and ``chance_plans.json`` (the
records; a rerun resumes from ``--json``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import collections
import datetime as dt
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import calibration as cal  # noqa: E402  (bench/calibration.py: tasks, run_one, _key)
from courses.families import FAMILIES, LEVELS  # noqa: E402

DEFAULT_FAMILIES = ["clutter", "rough", "hurdles", "gaps", "blocks", "dem"]


#: a worker process's loaded state (``_worker_init``)
_WORKER: dict[str, Any] = {}


def _todo(a: argparse.Namespace) -> list[tuple[dict[str, Any], float]]:
    """Every (task, min_success) request, in order."""
    a.planners = [a.objective_planner]
    todo = [(t, ms) for ms in a.min_success for t in cal.tasks(a)]
    for t, _ in todo:
        t["objective"] = a.objective
    return todo


def _key(t: dict[str, Any], ms: float, a: argparse.Namespace) -> str:
    return f"{cal._key(t, a.k, a.seed)}-ms{ms:g}"


def _worker_init(a: argparse.Namespace) -> None:
    import torch

    from s3d_shared.capability import load_capability
    from s3d_shared.costs.predicted import PredictedCostModel
    from s3d_sim.policies import resolve_policy

    torch.set_num_threads(1)
    _WORKER.update(a=a, todo=_todo(a), cap=load_capability(), model=PredictedCostModel.load(),
                   policy=resolve_policy(None, default=a.policy))


def _worker_run(i: int) -> dict[str, Any]:
    """Request ``i``: planned (with its min_success) and executed K times; depends on the request and seed only."""
    w = _WORKER
    a, (t, ms) = w["a"], w["todo"][i]
    return {**cal.run_one(t, w["model"], w["cap"], w["policy"], a.k, a.seed, None, ms), "key": _key(t, ms, a),
            "min_success": ms}


def run_all(a: argparse.Namespace) -> list[dict[str, Any]]:
    todo = _todo(a)
    keys = [_key(t, ms, a) for t, ms in todo]
    done: dict[str, dict[str, Any]] = {}
    if a.json.is_file() and not a.fresh:
        done = {r["key"]: r for r in json.loads(a.json.read_text()) if "key" in r}
    recs, t0 = [done[k] for k in keys if k in done], time.perf_counter()
    a.json.parent.mkdir(parents=True, exist_ok=True)
    idx = [i for i, k in enumerate(keys) if k not in done]
    if a.workers <= 1 or len(idx) <= 1:
        if idx:
            _worker_init(a)
        results: Any = ((i, _worker_run(i)) for i in idx)
        pool = None
    else:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(min(a.workers, len(idx)), initializer=_worker_init, initargs=(a,))
        results = zip(idx, pool.imap(_worker_run, idx))
    try:
        for i, rec in results:
            t, ms = todo[i]
            recs.append(rec)
            a.json.write_text(json.dumps(list({r["key"]: r for r in [*done.values(), *recs]}.values()),
                                         default=float))
            el = time.perf_counter() - t0
            what = (f"planned in {rec['plan_s']:.1f} s, {rec['success']}/{rec['k']}" if rec.get("planned")
                    else f"{rec.get('code')} (best {rec.get('best_success')})")
            print(f"[{len(recs)}/{len(todo)}] {el:.0f} s: min_success {ms:g} {t['course']} pair {t['pair']}: {what}",
                  flush=True)
            if a.max_minutes and el > 60 * a.max_minutes:
                print(f"stopping after {a.max_minutes} min (a rerun resumes)", flush=True)
                break
    finally:
        if pool is not None:
            pool.terminate()
    order = {k: j for j, k in enumerate(keys)}
    return sorted(recs, key=lambda r: order[r["key"]])


def timing(a: argparse.Namespace, command: str) -> str:
    """Plan time with ``min_success`` on the built-in 10 × 10 m maps (1000 samples): each query cold (a fresh
    map cache) and again warm (the same cache), against the plain plan."""
    import torch

    from s3d_planner.core.cache import MapCache
    from s3d_planner.core.planner import PlanError, PlanQuery, plan
    from s3d_shared.capability import load_capability
    from s3d_shared.costs.predicted import PredictedCostModel
    from s3d_shared.maps import BUILTIN_TASKS, builtin_maps

    torch.set_num_threads(1)
    cap = load_capability()
    model = PredictedCostModel.load()
    maps = builtin_maps(cap)
    load0 = os.getloadavg()[0]
    import subprocess

    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    lines = [f"# min_success plan time ({dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC)", "", f"`{command}`", "",
             f"Commit {head or '?'}. Built-in maps, 1000 samples, committed calibrated predictors, one process, "
             "`torch` 1 thread. *cold*: "
             "a fresh map cache; *warm*: the same query again on its caches. Load average "
             f"{load0:.1f} at the start (2 cores shared with a training run and other sessions): every time here is "
             "inflated.", "",
             "| map | objective | w | min_success | outcome | predicted Π p | cold (s) | warm (s) | labels | "
             "expansions |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name in a.timing_maps:
        s, g = BUILTIN_TASKS[name]
        for obj in ("energy", "time"):
            for w in a.timing_weights:
                for ms in [None, *a.min_success]:
                    cache = MapCache()
                    q = PlanQuery(start=s, goal=g, objective=obj, heuristic_weight=w, samples=1000, min_success=ms,
                                  time_budget_s=300.0)
                    times, out = [], ""
                    for _ in range(2):
                        t0 = time.perf_counter()
                        try:
                            r = plan(maps[name], cap, model, q, cache=cache)
                            ch = r.stats.get("chance") or {}
                            out = ("plan" if not ch else "binding" if ch["binding"] else "not binding",
                                   f"{np.prod(r.success_p):.3f}", ch.get("labels"), ch.get("expansions"))
                        except PlanError as exc:
                            b = getattr(exc, "extra", {}).get("best_success")
                            out = (f"{exc.code} (best {b:.3f})" if b is not None else exc.code, "-", None, None)
                        times.append(time.perf_counter() - t0)
                    lines.append(f"| {name} | {obj} | {w:g} | {'-' if ms is None else f'{ms:g}'} | {out[0]} | "
                                 f"{out[1]} | {times[0]:.2f} | {times[1]:.2f} | {out[2] or '-'} | {out[3] or '-'} |")
                    print(lines[-1], flush=True)
    lines += ["", f"Load average at the end {os.getloadavg()[0]:.1f}.", ""]
    return "\n".join(lines)


def served(rec: dict[str, Any]) -> dict[str, Any]:
    from s3d_shared.capability import models_dir
    from s3d_shared.costs.calibration import load_plan_calibration, plan_success

    return plan_success(rec["edge_p_planner"], load_plan_calibration(models_dir() / "predictors"))


def analyse(recs: list[dict[str, Any]], ms: float) -> dict[str, Any]:
    from s3d_shared.costs.calibration import wilson

    ex = [r for r in recs if r.get("planned") and r.get("k", 0) > 0]
    ok = [r["success"] / r["k"] >= ms - 1e-12 for r in ex]
    frac = float(np.mean(ok)) if ex else float("nan")
    fam: dict[str, list] = collections.defaultdict(list)
    for r, o in zip(ex, ok, strict=True):
        fam[r["family"]].append((r, o))
    refused = [r for r in recs if not r.get("planned")]
    return {"asked": len(recs), "executed": len(ex), "refused": len(refused), "ok": int(sum(ok)), "fraction": frac,
            "interval": wilson(frac, len(ex)) if ex else (0.0, 1.0), "families": fam, "refused_recs": refused,
            "runs": int(sum(r["k"] for r in ex)), "successes": int(sum(r["success"] for r in ex)),
            "plan_s": [r["plan_s"] for r in ex]}


def markdown(recs_all: list[dict[str, Any]], a: argparse.Namespace, command: str) -> str:
    lines = [f"# Chance-constrained plans, executed ({dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC)", "",
             f"`{command}`", ""]
    for ms in sorted({r["min_success"] for r in recs_all}, reverse=True):
        recs = [r for r in recs_all if r["min_success"] == ms]
        lines += section(recs, analyse(recs, ms), ms, a)
    return "\n".join(lines)


def section(recs: list[dict[str, Any]], res: dict[str, Any], ms: float, a: argparse.Namespace) -> list[str]:
    lo, hi = res["interval"]
    lines = [f"## min_success = {ms:g}", "",
             f"{res['asked']} requests with `min_success` = {ms:g} (objective {a.objective}); {res['refused']} "
             f"refused (`no_valid_path`: no plan predicted ≥ {ms:g}, or another code), **{res['executed']} planned and "
             f"executed × K = {a.k}** ({res['runs']} runs, {res['successes']} reached the goal).", "",
             f"**Executed plans with a measured success ≥ {ms:g}: {res['ok']} / {res['executed']} = "
             f"{res['fraction']:.0%}** (95 % Wilson interval {lo:.0%}–{hi:.0%}; target ≥ 90 %).", "",
             "| family | plans | measured ≥ min_success | mean predicted Π p | mean served p (interval) | "
             "measured rate |", "|---|---|---|---|---|---|"]
    for f, rows in sorted(res["families"].items()):
        rs = [r for r, _ in rows]
        sv = [served(r) for r in rs]
        lines.append(f"| {f} | {len(rs)} | {sum(o for _, o in rows)} | "
                     f"{np.mean([np.prod(r['edge_p_planner']) for r in rs]):.3f} | "
                     f"{np.mean([s['p'] for s in sv]):.2f} ({np.mean([s['low'] for s in sv]):.2f}–"
                     f"{np.mean([s['high'] for s in sv]):.2f}) | "
                     f"{np.mean([r['success'] / r['k'] for r in rs]):.2f} |")
    ps = res["plan_s"]
    if ps:
        lines += ["", "Planning time per executed plan (CPU, this loaded 2-core machine): "
                  f"median {np.median(ps):.1f} s, max {np.max(ps):.1f} s."]
    lines += ["", "### Every plan", "", "| course | pair | predicted Π p | served p [low, high] (method) | binding | "
              "measured | plan s |", "|---|---|---|---|---|---|---|"]
    for r in recs:
        if not r.get("planned"):
            continue
        s = served(r)
        ch = r.get("chance", {})
        lines.append(f"| {r['course']} | {r['pair']} | {np.prod(r['edge_p_planner']):.3f} | {s['p']:.2f} "
                     f"[{s['low']:.2f}, {s['high']:.2f}] ({s['method']}) | {ch.get('binding')} | "
                     f"{r['success']}/{r['k']} | {r['plan_s']:.1f} |")
    lines += ["", "### Refused", "", "| course | pair | code | best achievable success |", "|---|---|---|---|"]
    for r in res["refused_recs"]:
        b = r.get("best_success")
        lines.append(f"| {r['course']} | {r['pair']} | {r.get('code')} | {'-' if b is None else f'{b:.3f}'} |")
    lines.append("")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Plan with min_success on the course suite, execute K times, report "
                                 "the fraction of plans that meet it.")
    ap.add_argument("--min-success", type=float, nargs="+", default=[0.9])
    ap.add_argument("--objective", default="energy", choices=["energy", "time"])
    ap.add_argument("--sizes", type=float, nargs="+", default=[10.0])
    ap.add_argument("--levels", type=int, nargs="+", default=list(LEVELS))
    ap.add_argument("--families", nargs="+", default=DEFAULT_FAMILIES, choices=list(FAMILIES))
    ap.add_argument("--pairs", type=int, default=1, help="start/goal pairs per course")
    ap.add_argument("--course-seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--builtin", action="store_true", help="also the built-in maps")
    ap.add_argument("--k", type=int, default=10, help="executions per plan")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--policy", default="default")
    ap.add_argument("--out-dir", type=Path, default=Path("bench/results"))
    ap.add_argument("--json", type=Path, default=Path("out/chance/plans.json"), help="record cache (resumes)")
    ap.add_argument("--from-json", type=Path, default=None, help="only re-analyse these records (no sim)")
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--max-minutes", type=float, default=None)
    ap.add_argument("--workers", type=int, default=1, help="processes that plan and execute (one thread each)")
    ap.add_argument("--timing", action="store_true", help="only time min_success plans on the built-in maps "
                    "(writes chance_timing.md)")
    ap.add_argument("--timing-maps", nargs="+", default=["min_energy", "min_time"])
    ap.add_argument("--timing-weights", type=float, nargs="+", default=[1.0])
    a = ap.parse_args(argv)
    a.objective_planner = "energy"  # calibration.PLANNERS: S3D (the objective is set per task from --objective)
    cmd = " ".join(["python bench/chance.py", *(argv if argv is not None else sys.argv[1:])])
    if a.timing:
        a.out_dir.mkdir(parents=True, exist_ok=True)
        text = timing(a, cmd)
        (a.out_dir / "chance_timing.md").write_text(text)
        print(text)
        return 0
    recs = json.loads(a.from_json.read_text()) if a.from_json else run_all(a)
    a.out_dir.mkdir(parents=True, exist_ok=True)
    text = markdown(recs, a, cmd)
    (a.out_dir / "chance.md").write_text(text)
    if a.from_json is None:
        (a.out_dir / "chance_plans.json").write_text(json.dumps(recs, default=float) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
