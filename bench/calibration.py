"""Plan-level calibration (issue 15): plan on course-suite maps and the built-in maps, execute every plan K times
in the sim, and compare predicted plan success, energy and time with what the executions measured.

    .venv/bin/python bench/calibration.py [--sizes 10] [--levels 0 1 2] [--families ...] [--pairs 2]
        [--course-seeds 0] [--builtin] [--planners energy success baseline] [--k 10] [--seed 0]
        [--log-edges DIR] [--write-plan-model] [--out-dir bench/results] [--json out/calibration/plans.json]
        [--workers 1]
    .venv/bin/python bench/calibration.py --from-json out/calibration/plans.json   # re-analyse, no sim

Each plan is made with the loaded (calibrated) predictors, like the service does (``energy``: S3D minimum energy;
``success``: S3D maximum Π p; ``baseline``: obstacle avoidance, minimum energy). Its edges' raw and calibrated
success p are re-evaluated on the plan's own waypoints (``s3d_shared.edgelog.path_inputs``, exact headings) and
every plan is executed K times under the rulebook's ``SERVICE`` preset. Written to ``--out-dir``:

- ``calibration.md``: N plans × K executions; plan-level ECE / Brier of Π p (raw), Π p (calibrated), min p and
  the learned aggregation (``s3d_shared.costs.calibration.PlanCalibration``), the last by 2-fold cross-fitting
  over courses (each plan predicted by the model fitted on the other half of the courses); the edge-level ECE on
  the executed plans' edges (each edge's attempts and successes); energy and time bias (mean relative error of the
  predicted plan total against the mean measured over successful executions) and spread (its standard
  deviation), overall and per family;
- ``calibration_plans.png`` (plan reliability diagram), ``calibration_costs.png`` (predicted vs measured totals).

``--write-plan-model`` also fits, on all plans, the relief calibration (``models/predictors/relief_calibration.json``:
the executed plans' edges that cross relief, their edge-calibrated p against what they measured) and then the
aggregation over the edges so served (``models/predictors/plan_calibration.json``).
``--log-edges DIR`` logs every execution's edges as cost data (``s3d_shared.edgelog``; world ``plans``).
Executed plans are cached in ``--json`` and reused when the same plan comes up again (``--fresh`` ignores them).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import collections
import dataclasses
import datetime as dt
import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from courses.families import FAMILIES, LEVELS, make_course  # noqa: E402

PLANNERS = {"energy": ("s3d", "energy"), "success": ("s3d", "success"), "baseline": ("obstacle_avoidance", "energy")}
BUILTIN = {"min_energy": ("energy", 1000), "min_time": ("time", 1000), "long_horizon": ("time", 1400)}
SAMPLES_PER_M2, MAX_SAMPLES = 10.0, 5000


# ---- running -----------------------------------------------------------------------------------------------------
def tasks(a: argparse.Namespace) -> list[dict[str, Any]]:
    """(name, family, terrain, start, goal, samples, planner label, objective) of every plan to make."""
    out = []
    for cs in a.course_seeds:
        for fam in a.families:
            for size in a.sizes:
                for lv in a.levels:
                    c = make_course(fam, lv, size, cs, a.pairs)
                    n = int(min(MAX_SAMPLES, max(1000, SAMPLES_PER_M2 * size ** 2)))
                    for i, (s, g) in enumerate(c.pairs):
                        for p in a.planners:
                            out.append({"course": c.name, "family": fam, "level": lv, "pair": i, "planner": p,
                                        "terrain": c.terrain, "start": s, "goal": g, "samples": n,
                                        "objective": PLANNERS[p][1]})
    if a.builtin:
        from s3d_shared.capability import load_capability
        from s3d_shared.maps import BUILTIN_TASKS, builtin_maps

        maps = builtin_maps(load_capability())
        for name, (obj, n) in BUILTIN.items():
            s, g = BUILTIN_TASKS[name]
            for p in a.planners:
                out.append({"course": name, "family": "builtin", "level": -1, "pair": 0, "planner": p,
                            "terrain": maps[name], "start": s, "goal": g, "samples": n,
                            "objective": obj if p != "success" else "success"})
    return out


def _key(t: dict[str, Any], k: int, seed: int) -> str:
    h = hashlib.sha1(np.ascontiguousarray(t["terrain"].heights).tobytes())
    h.update(repr((t["start"], t["goal"], t["samples"], t["planner"], t["objective"], k, seed)).encode())
    return h.hexdigest()[:16]


def edge_ps(terrain: Any, waypoints: np.ndarray, model: Any, gap_depth_m: float) -> dict[str, np.ndarray]:
    """A plan's edges evaluated on its waypoints: success p ``raw``, ``base`` (the edge calibration), ``served``
    (with the relief calibration too, as the planner uses it) and ``relief_m`` (the largest obstacle feature)."""
    from s3d_shared.costs.calibration import edge_relief_m
    from s3d_shared.edgelog import path_inputs

    inp = path_inputs(terrain, waypoints, gap_depth_m)
    cal = model.calibration
    model.calibration = None
    try:
        raw = model.costs(inp["patch"], inp["features"], inp["obstacles"]).success_p
    finally:
        model.calibration = cal
    relief = edge_relief_m(inp["obstacles"])
    base = cal.apply(raw) if cal is not None else raw
    rc = getattr(model, "relief_calibration", None)
    served = rc.apply(base, relief) if (rc is not None and cal is not None) else base
    return {"raw": raw, "base": base, "served": served, "relief_m": relief}


def _success_map(model: Any) -> tuple[float, float] | None:
    """The served plan calibration's ``product_map``, as the service applies it to ``min_success`` (calibrated
    predictors only; ``s3d_planner.plans.make_plan``)."""
    from s3d_planner.plans import plan_model_for

    pm = plan_model_for(model)
    return None if pm is None else pm.product_map


def run_one(t: dict[str, Any], model: Any, cap: Any, policy: Any, k: int, seed: int,
            log_edges: Path | None, min_success: float | None = None) -> dict[str, Any]:
    """Plan ``t`` (with ``min_success`` when given: ``core/chance.py``), execute it K times, record both."""
    from s3d_planner.core.planner import PlanError, PlanQuery, plan
    from s3d_shared.executor import ExecConfig, execute_plan
    from s3d_shared.rules import SERVICE

    rec = {x: t[x] for x in ("course", "family", "level", "pair", "planner", "objective", "samples")}
    planner = PLANNERS[t["planner"]][0]
    q = PlanQuery(start=t["start"], goal=t["goal"], objective=t["objective"], planner=planner, samples=t["samples"],
                  seed=seed, time_budget_s=120.0, min_success=min_success,
                  success_map=_success_map(model) if min_success is not None else None)
    t0 = time.perf_counter()
    try:
        r = plan(t["terrain"], cap, model, q)
    except PlanError as exc:
        return {**rec, "planned": False, "code": exc.code, "detail": exc.detail, **getattr(exc, "extra", {}),
                "plan_s": time.perf_counter() - t0}
    wp = np.asarray(r.waypoints, np.float64)
    ps = edge_ps(t["terrain"], wp, model, cap.gap_depth_m)
    rec.update(planned=True, plan_s=time.perf_counter() - t0, waypoints=wp.tolist(), predicted=r.totals,
               edge_p_raw=ps["raw"].tolist(), edge_p_base=ps["base"].tolist(), edge_p_cal=ps["served"].tolist(),
               edge_relief_m=ps["relief_m"].tolist(), edge_p_planner=list(r.success_p))
    if "chance" in r.stats:
        rec["chance"] = r.stats["chance"]
    cfg = ExecConfig.of(SERVICE, trials=k, seed=seed)
    logger = None
    if log_edges is not None:
        from s3d_shared.edgelog import EdgeLogger

        logger = EdgeLogger(log_edges, t["terrain"], wp, cfg, world="plans", policy="default",
                            source="bench/calibration.py", gap_depth_m=cap.gap_depth_m, name=_key(t, k, seed))
    res = execute_plan(t["terrain"], wp, policy, cfg, on_step=logger.on_step if logger else None,
                       on_event=logger.on_event if logger else None)
    if logger is not None:
        logger.finish(res)
    rec.update(k=res.n_trials, success=res.n_success, energy_j_mean=res.energy_j_mean, time_s_mean=res.time_s_mean,
               failed_edges=[tr.failed_edge for tr in res.trials if not tr.success],
               edge_attempts=[e.attempts for e in res.edges], edge_successes=[e.successes for e in res.edges])
    return rec


#: a worker process's loaded state (``_worker_init``): the args, the tasks, the spec, the model and the policy
_WORKER: dict[str, Any] = {}


def _worker_init(a: argparse.Namespace) -> None:
    """Load what ``run_one`` needs once per process (each process uses one thread)."""
    import torch

    from s3d_shared.capability import load_capability
    from s3d_shared.costs.predicted import PredictedCostModel
    from s3d_sim.policies import resolve_policy

    torch.set_num_threads(1)
    _WORKER.update(a=a, todo=tasks(a), cap=load_capability(), model=PredictedCostModel.load(),
                   policy=resolve_policy(None, default=a.policy))


def _worker_run(i: int) -> dict[str, Any]:
    """Plan and execute task ``i`` of ``tasks(a)``: its record with its cache key. The record depends on the task
    and the seed only, so any split over processes gives the same records."""
    w, t = _WORKER, _WORKER["todo"][i]
    a = w["a"]
    return {**run_one(t, w["model"], w["cap"], w["policy"], a.k, a.seed, a.log_edges), "key": _key(t, a.k, a.seed)}


def _records(a: argparse.Namespace, idx: list[int]) -> Any:
    """Yield ``(i, record)`` for the task indices ``idx``, in order: here, or over ``a.workers`` processes."""
    if a.workers <= 1 or len(idx) <= 1:
        if idx:
            _worker_init(a)
        for i in idx:
            yield i, _worker_run(i)
        return
    import multiprocessing as mp

    pool = mp.get_context("spawn").Pool(min(a.workers, len(idx)), initializer=_worker_init, initargs=(a,))
    try:
        yield from zip(idx, pool.imap(_worker_run, idx))
    finally:  # also when the caller stops early (--max-minutes) and closes this generator
        pool.terminate()


def run_all(a: argparse.Namespace) -> list[dict[str, Any]]:
    cache: dict[str, dict[str, Any]] = {}
    if a.json.is_file() and not a.fresh:
        cache = {r["key"]: r for r in json.loads(a.json.read_text()) if "key" in r}
    todo = tasks(a)
    keys = [_key(t, a.k, a.seed) for t in todo]
    recs, t_start = [cache[k] for k in keys if k in cache], time.perf_counter()
    n_cached = len(recs)
    a.json.parent.mkdir(parents=True, exist_ok=True)
    if recs:
        print(f"{len(recs)} of {len(todo)} plans from the cache {a.json}", flush=True)
    records = _records(a, [i for i, k in enumerate(keys) if k not in cache])
    for i, rec in records:
        t = todo[i]
        recs.append(rec)
        n = len(recs)
        if n % 5 == 0 or n == len(todo):
            el = time.perf_counter() - t_start
            a.json.write_text(json.dumps(list({r["key"]: r for r in [*cache.values(), *recs]}.values()),
                                         default=float))
            print(f"[{n}/{len(todo)}] {el:.0f} s, ETA {el / max(n - n_cached, 1) * (len(todo) - n):.0f} s "
                  f"(last: {t['course']} {t['planner']}: "
                  f"{rec.get('success', '-')}/{rec.get('k', '-')})", flush=True)
        if a.max_minutes and time.perf_counter() - t_start > 60 * a.max_minutes:
            a.json.write_text(json.dumps(list({r["key"]: r for r in [*cache.values(), *recs]}.values()),
                                         default=float))
            print(f"stopping after {a.max_minutes} min: {n}/{len(todo)} plans (rerun resumes)", flush=True)
            break
    records.close()  # stops the worker pool now, not when the generator is collected
    order = {k: j for j, k in enumerate(keys)}
    return sorted(recs, key=lambda r: order[r["key"]])


# ---- analysis ----------------------------------------------------------------------------------------------------
def executed(recs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in recs if r.get("planned") and r.get("k", 0) > 0]


def course_fold(name: str) -> int:
    """0 or 1: the 2-fold split unit is the course (a map's plans stay on one side)."""
    return int(hashlib.sha1(name.encode()).hexdigest(), 16) % 2


def base_p(r: dict[str, Any]) -> np.ndarray:
    """A record's edge p under the edge calibration alone (records made before the relief calibration carry only
    ``edge_p_cal``, which was that)."""
    return np.asarray(r.get("edge_p_base", r["edge_p_cal"]), np.float64)


def relief_edges(recs: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """The executed plans' attempted edges that cross relief: base p, measured rate, attempts, the record index."""
    from s3d_shared.costs.calibration import RELIEF_MIN_M

    p, rate, w, idx = [], [], [], []
    for i, r in enumerate(executed(recs)):
        for pb, h, n, s in zip(base_p(r), r.get("edge_relief_m", [0.0] * len(r["edge_p_cal"])), r["edge_attempts"],
                               r["edge_successes"], strict=True):
            if n > 0 and h >= RELIEF_MIN_M:
                p.append(pb), rate.append(s / n), w.append(float(n)), idx.append(i)
    return {"p": np.array(p), "rate": np.array(rate), "w": np.array(w), "plan": np.array(idx, np.int64)}


#: fewest relief edges a relief calibration is fitted on
RELIEF_MIN_EDGES = 30


def fit_relief(recs: list[dict[str, Any]], plans: np.ndarray | None = None, source: str = "") -> Any:
    """A ``ReliefCalibration`` fitted on the relief edges of the executed plans (only those indexed by ``plans``),
    or None with fewer than ``RELIEF_MIN_EDGES``."""
    from s3d_shared.costs.calibration import ReliefCalibration

    e = relief_edges(recs)
    m = np.ones(len(e["p"]), bool) if plans is None else np.isin(e["plan"], plans)
    if m.sum() < RELIEF_MIN_EDGES:
        return None
    return ReliefCalibration.fit(e["p"][m], e["rate"][m], e["w"][m], source=source)


def served_p(r: dict[str, Any], relief: Any) -> np.ndarray:
    """A record's edge p with ``relief`` (a ``ReliefCalibration`` or None) applied to its base p."""
    pb = base_p(r)
    return pb if relief is None else relief.apply(pb, np.asarray(r.get("edge_relief_m", np.zeros(len(pb)))))


def fold_reliefs(recs: list[dict[str, Any]]) -> dict[int, Any]:
    """Per course fold f: the relief calibration fitted on the other fold's executed plans (None: too few edges)."""
    fold = np.array([course_fold(r["course"]) for r in executed(recs)])
    return {f: fit_relief(recs, np.flatnonzero(fold != f)) for f in (0, 1)}


def plan_predictions(recs: list[dict[str, Any]], reliefs: dict[int, Any] | None = None) -> dict[str, np.ndarray]:
    """Per executed plan: Π p raw, Π p calibrated, min p calibrated, and cross-fitted over courses (each fold
    predicted by what the other fitted): Π p with the relief calibration, the learned aggregation and the product
    map (both over relief-calibrated edges, as served)."""
    from s3d_shared.costs.calibration import PlanCalibration

    ex = executed(recs)
    rate = np.array([r["success"] / r["k"] for r in ex])
    w = np.array([float(r["k"]) for r in ex])
    fold = np.array([course_fold(r["course"]) for r in ex])
    reliefs = fold_reliefs(recs) if reliefs is None else reliefs
    out = {"prod_raw": np.array([float(np.prod(r["edge_p_raw"])) for r in ex]),
           "prod_cal": np.array([float(np.prod(base_p(r))) for r in ex]),
           "min_cal": np.array([float(np.min(base_p(r))) for r in ex]),
           "prod_relief": np.full(len(ex), np.nan),
           "learned": np.full(len(ex), np.nan), "product_map": np.full(len(ex), np.nan),
           "base_rate": np.full(len(ex), np.nan), "rate": rate, "w": w, "fold": fold}
    for f in (0, 1):
        fit = fold != f
        if fit.any():  # the other fold's success rate for every plan: calibrated, with no resolution at all
            out["base_rate"][fold == f] = float(np.sum(w[fit] * rate[fit]) / np.sum(w[fit]))
        if fit.sum() >= 4 and (fold == f).any():
            sp = [served_p(r, reliefs[f]) for r in ex]
            for i in np.flatnonzero(fold == f):
                out["prod_relief"][i] = float(np.prod(sp[i]))
            pc = PlanCalibration.fit([sp[i] for i in np.flatnonzero(fit)], rate[fit], w[fit])
            for i in np.flatnonzero(fold == f):
                out["learned"][i] = pc.predict(sp[i])
            prod = np.array([float(np.prod(v)) for v in sp])
            pm = PlanCalibration(pc.coef, product_map=PlanCalibration.fit_product_map(prod[fit], rate[fit], w[fit]))
            for i in np.flatnonzero(fold == f):
                out["product_map"][i] = pm.success_of_product(prod[i])
    return out


def cost_bias(recs: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Relative error (predicted − measured) / measured of plan energy and time (plans with a success)."""
    ex = [r for r in executed(recs) if r["success"] > 0 and r.get("energy_j_mean")]
    out: dict[str, dict[str, Any]] = {}
    groups = collections.defaultdict(list)
    for r in ex:
        groups["all"].append(r)
        groups[r["family"]].append(r)
    for g, rs in groups.items():
        e = np.array([(r["predicted"]["energy_j"] - r["energy_j_mean"]) / r["energy_j_mean"] for r in rs])
        t = np.array([(r["predicted"]["time_s"] - r["time_s_mean"]) / r["time_s_mean"] for r in rs])
        out[g] = {"plans": len(rs), "energy_bias": float(e.mean()), "energy_spread": float(e.std()),
                  "energy_median": float(np.median(e)), "time_bias": float(t.mean()), "time_spread": float(t.std()),
                  "time_median": float(np.median(t))}
    return out


def edge_level(recs: list[dict[str, Any]], reliefs: dict[int, Any] | None = None) -> dict[str, dict[str, Any]]:
    """Edge-level calibration on the executed plans' edges (attempts, successes per edge), raw and calibrated."""
    from s3d_shared.costs.calibration import RELIEF_MIN_M, calibration_metrics

    ex = executed(recs)
    fold = np.array([course_fold(r["course"]) for r in ex])
    reliefs = fold_reliefs(recs) if reliefs is None else reliefs
    cross = {}  # each plan's edges with the relief calibration fitted on the other fold
    for f in (0, 1):
        for i in np.flatnonzero(fold == f):
            cross[i] = served_p(ex[i], reliefs[f])
    p_raw, p_cal, p_rel, relief, rate, w = [], [], [], [], [], []
    for i, r in enumerate(ex):
        hs = r.get("edge_relief_m", [0.0] * len(r["edge_p_cal"]))
        for pr, pc, pq, h, n, s in zip(r["edge_p_raw"], base_p(r), cross[i], hs, r["edge_attempts"],
                                       r["edge_successes"], strict=True):
            if n > 0:
                p_raw.append(pr), p_cal.append(pc), p_rel.append(pq), relief.append(h >= RELIEF_MIN_M)
                rate.append(s / n), w.append(n)
    if not w:
        return {}
    rate_a, w_a, hit = np.array(rate), np.array(w, float), np.array(relief)
    out = {"raw": calibration_metrics(np.array(p_raw), rate_a, w_a),
           "calibrated": calibration_metrics(np.array(p_cal), rate_a, w_a),
           "relief-calibrated (cross-fitted)": calibration_metrics(np.array(p_rel), rate_a, w_a)}
    for name, m in (("relief", hit), ("flat", ~hit)):
        if m.any():
            out[f"calibrated, {name} edges"] = calibration_metrics(np.array(p_cal)[m], rate_a[m], w_a[m])
            out[f"relief-calibrated (cross-fitted), {name} edges"] = calibration_metrics(np.array(p_rel)[m],
                                                                                       rate_a[m], w_a[m])
    return out


PRED_LABELS = {"prod_raw": "Π p, raw edges", "prod_cal": "Π p, calibrated edges", "min_cal": "min p, calibrated",
               "prod_relief": "Π p, relief-calibrated edges (cross-fitted)",
               "learned": "learned aggregation over relief-calibrated edges (cross-fitted)",
               "product_map": "σ(a + b·logit Π p), relief-calibrated edges (cross-fitted; min_success uses it)",
               "base_rate": "base rate of the other fold (reference)"}


def _auc(y: np.ndarray, score: np.ndarray) -> float | None:
    """ROC-AUC by pair counting (ties count half); None with one class."""
    pos, neg = score[y], score[~y]
    if len(pos) == 0 or len(neg) == 0:
        return None
    return float(((pos[:, None] > neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum())
                 / (len(pos) * len(neg)))


def analyse(recs: list[dict[str, Any]]) -> dict[str, Any]:
    from s3d_shared.costs.calibration import calibration_metrics

    ex = executed(recs)
    res: dict[str, Any] = {"plans_made": len(recs), "plans_refused": sum(not r.get("planned") for r in recs),
                           "plans_executed": len(ex), "executions": int(sum(r["k"] for r in ex)),
                           "successes": int(sum(r["success"] for r in ex))}
    if not ex:
        return res
    res["k"] = "/".join(str(k) for k in sorted({r["k"] for r in ex}))
    reliefs = fold_reliefs(recs)  # fitted once, read by both analyses
    pp = plan_predictions(recs, reliefs)
    res["plan_level"] = {}
    for key in PRED_LABELS:
        m = np.isfinite(pp[key])
        if m.any():
            res["plan_level"][key] = calibration_metrics(pp[key][m], pp["rate"][m], pp["w"][m])
            res["plan_level"][key]["roc_auc"] = _auc(pp["rate"][m] >= 0.5, pp[key][m])
    res["edge_level_on_plans"] = edge_level(recs, reliefs)
    res["cost_bias"] = cost_bias(recs)
    res["_pp"] = pp
    return res


def plot(recs: list[dict[str, Any]], res: dict[str, Any], out_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.6, 5.2))
    for key, col in zip(PRED_LABELS, ("tab:red", "tab:orange", "tab:green", "tab:brown", "tab:blue", "tab:purple",
                                      "0.5"), strict=True):
        if key not in res["plan_level"]:
            continue
        m = res["plan_level"][key]
        xs, ys = [b["p_mean"] for b in m["bins"]], [b["rate"] for b in m["bins"]]
        sz = [12 + 3 * b["n"] for b in m["bins"]]
        ax.plot(xs, ys, "-", color=col, lw=1, label=f"{PRED_LABELS[key]} (ECE {m['ece']:.3f})")
        ax.scatter(xs, ys, s=sz, color=col, alpha=0.7)
    ax.plot([0, 1], [0, 1], "k--", lw=0.8)
    ax.set_xlabel("predicted plan success")
    ax.set_ylabel("measured success rate of the plan's executions")
    ax.set_title(f"{res['plans_executed']} plans × K executions ({res['executions']} runs)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    fig.tight_layout()
    fig.savefig(out_dir / "calibration_plans.png", dpi=90)
    plt.close(fig)
    ex = [r for r in executed(recs) if r["success"] > 0 and r.get("energy_j_mean")]
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.6))
    fams = sorted({r["family"] for r in ex})
    cmap = plt.get_cmap("tab20")
    for ax, (k, mk, unit) in zip(axs, (("energy_j", "energy_j_mean", "J"), ("time_s", "time_s_mean", "s")),
                                 strict=True):
        for i, f in enumerate(fams):
            rs = [r for r in ex if r["family"] == f]
            ax.scatter([r[mk] for r in rs], [r["predicted"][k] for r in rs], s=14, color=cmap(i % 20), label=f)
        if ex:
            hi = max(max(r[mk] for r in ex), max(r["predicted"][k] for r in ex))
            ax.plot([0, hi], [0, hi], "k--", lw=0.8)
        b = res["cost_bias"].get("all", {})
        pre = "energy" if k == "energy_j" else "time"
        ax.set_title(f"{k}: bias {b.get(pre + '_bias', float('nan')):+.1%}, spread "
                     f"{b.get(pre + '_spread', float('nan')):.1%}", fontsize=9)
        ax.set_xlabel(f"measured plan {k} ({unit}, mean of successful runs)")
        ax.set_ylabel(f"predicted plan {k} ({unit})")
    axs[0].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out_dir / "calibration_costs.png", dpi=90)
    plt.close(fig)


def markdown(res: dict[str, Any], command: str, a: argparse.Namespace, wall_s: float) -> str:
    def f(v: Any, spec: str = ".3f") -> str:
        return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)

    run = (f"planners {', '.join(a.planners)}; course seeds {a.course_seeds}, sizes {a.sizes} m, levels {a.levels}, "
           f"{a.pairs} pairs per course{', plus the built-in maps' if a.builtin else ''}; {wall_s:.0f} s"
           if a.from_json is None else f"re-analysed from {a.from_json}, made by `{_run_command(a.from_json)}`")
    lines = [f"# Plan-level calibration ({dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC)", "", f"`{command}`", "",
             f"{res['plans_made']} plans asked, {res['plans_refused']} refused, **{res['plans_executed']} executed "
             f"× K = {res.get('k', a.k)}** ({res['executions']} runs, {res['successes']} reached the goal); "
             f"{run}.", "",
             "## Plan success", "",
             "| predictor | plans | ECE | Brier | ROC-AUC (plan rate >= 0.5) | mean predicted | measured rate |",
             "|---|---|---|---|---|---|---|"]
    for key, m in res.get("plan_level", {}).items():
        lines.append(f"| {PRED_LABELS[key]} | {m['n']} | {f(m['ece'])} | {f(m['brier'])} | {f(m.get('roc_auc'))} | "
                     f"{f(m['p_mean'])} | {f(m['rate'])} |")
    lines += ["", "ECE over 10 equal-width bins of predicted plan success, weighted by executions; Brier per "
              "execution. \"Calibrated\" edges carry the edge calibration alone; the relief calibration (edges "
              "crossing relief, `s3d_shared.costs.calibration.ReliefCalibration`), the learned aggregation and the "
              "product map are cross-fitted: plans of half the courses (by a hash of the course name) fit them, the "
              "other half are predicted, and back.", "",
              "![plan reliability](calibration_plans.png)", "", "## Edge success on the executed plans", "",
              "| edges' p | edges | attempts | ECE | Brier |", "|---|---|---|---|---|"]
    for key, m in res.get("edge_level_on_plans", {}).items():
        lines.append(f"| {key} | {m['n']} | {m['trials']:.0f} | {f(m['ece'])} | {f(m['brier'])} |")
    lines += ["", "## Energy and time of plan totals", "",
              "Relative error (predicted − measured) / measured, measured = mean over the plan's successful runs.",
              "", "| family | plans | energy bias | energy spread | energy median | time bias | time spread | "
              "time median |", "|---|---|---|---|---|---|---|---|"]
    for g, b in sorted(res.get("cost_bias", {}).items(), key=lambda kv: (kv[0] != "all", kv[0])):
        lines.append(f"| {g} | {b['plans']} | {b['energy_bias']:+.1%} | {b['energy_spread']:.1%} | "
                     f"{b['energy_median']:+.1%} | {b['time_bias']:+.1%} | {b['time_spread']:.1%} | "
                     f"{b['time_median']:+.1%} |")
    lines += ["", "![costs](calibration_costs.png)", ""]
    return "\n".join(lines)


def write_plan_model(recs: list[dict[str, Any]], res: dict[str, Any], command: str) -> Path:
    from s3d_shared.capability import models_dir
    from s3d_shared.costs.calibration import PLAN_FILE, RELIEF_FILE, PlanCalibration, plan_reliability

    ex = executed(recs)
    pdir = models_dir() / "predictors"
    rel = fit_relief(recs, source=command)
    if rel is not None:  # the relief calibration first: the plan model is fitted on the edges as they are served
        e = relief_edges(recs)
        el = res.get("edge_level_on_plans", {})
        rel = dataclasses.replace(rel, metrics={
            "edges": int(len(e["p"])), "attempts": int(e["w"].sum()),
            "cross_fitted": {k: {m: el[k][m] for m in ("n", "trials", "ece", "brier")} for k in el
                             if "relief edges" in k}})
        (pdir / RELIEF_FILE).write_text(json.dumps(rel.to_json(), indent=1) + "\n")
    else:  # too few relief edges: no relief map (an old one would not match the plan model fitted below)
        (pdir / RELIEF_FILE).unlink(missing_ok=True)
    sp = [served_p(r, rel) for r in ex]
    pc = PlanCalibration.fit(sp, np.array([r["success"] / r["k"] for r in ex]),
                             np.array([float(r["k"]) for r in ex]), source=command)
    slim = {k: {m: v[m] for m in ("n", "trials", "ece", "brier")} for k, v in res["plan_level"].items()}
    pp = res["_pp"]  # the served interval: per bin of the cross-fitted prediction, the plans' measured rate
    ok = np.isfinite(pp["learned"])
    rel = plan_reliability(pp["learned"][ok], pp["rate"][ok], pp["w"][ok])
    prod = np.array([float(np.prod(v)) for v in sp])
    pmap = PlanCalibration.fit_product_map(prod, np.array([r["success"] / r["k"] for r in ex]),
                                           np.array([float(r["k"]) for r in ex]))
    pc = PlanCalibration(pc.coef, pc.features, {"plans": len(ex), "cross_fitted": slim, "reliability": rel}, command,
                         pmap)
    path = pdir / PLAN_FILE
    path.write_text(json.dumps(pc.to_json(), indent=1) + "\n")
    return path


def recalibrate(recs: list[dict[str, Any]]) -> None:
    """Replace each record's calibrated edge p by the loaded calibrations applied to its raw edge p (base: the edge
    calibration; served: the relief calibration on top, where the record knows its edges' relief)."""
    from s3d_shared.capability import models_dir
    from s3d_shared.costs.calibration import load_edge_calibration, load_relief_calibration

    cal = load_edge_calibration(models_dir() / "predictors")
    rel = load_relief_calibration(models_dir() / "predictors") if cal is not None else None
    for r in recs:
        if r.get("planned"):
            raw = np.asarray(r["edge_p_raw"], np.float64)
            base = cal.apply(raw) if cal is not None else raw
            r["edge_p_base"] = base.tolist()
            r["edge_p_cal"] = served_p(r, rel).tolist()


def _run_command(json_path: Path) -> str:
    side = json_path.with_suffix(".run.json")
    return json.loads(side.read_text())["command"] if side.is_file() else "(unknown)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Plan-level calibration: plan, execute K times, compare.")
    ap.add_argument("--sizes", type=float, nargs="+", default=[10.0])
    ap.add_argument("--levels", type=int, nargs="+", default=list(LEVELS))
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=list(FAMILIES))
    ap.add_argument("--pairs", type=int, default=2, help="start/goal pairs per course")
    ap.add_argument("--course-seeds", type=int, nargs="+", default=[0], help="course generator seeds")
    ap.add_argument("--builtin", action="store_true", help="also the built-in maps min_energy, min_time, long_horizon")
    ap.add_argument("--planners", nargs="+", default=["energy", "success", "baseline"], choices=list(PLANNERS))
    ap.add_argument("--k", type=int, default=10, help="executions per plan")
    ap.add_argument("--seed", type=int, default=0, help="planner sampling and start-offset seed")
    ap.add_argument("--policy", default="default", help="default, a folder name under models/, or a .npz path")
    ap.add_argument("--log-edges", type=Path, default=None, help="log every execution's edges as cost data here")
    ap.add_argument("--write-plan-model", action="store_true", help="fit models/predictors/plan_calibration.json")
    ap.add_argument("--out-dir", type=Path, default=Path("bench/results"))
    ap.add_argument("--json", type=Path, default=Path("out/calibration/plans.json"), help="executed-plan cache")
    ap.add_argument("--from-json", type=Path, default=None, help="only re-analyse these records (no sim)")
    ap.add_argument("--fresh", action="store_true", help="ignore the cache")
    ap.add_argument("--recalibrate", action="store_true", help="with --from-json: recompute the calibrated edge p "
                    "from the records' raw p with the calibration loaded now (plans made with another one stay)")
    ap.add_argument("--max-minutes", type=float, default=None, help="stop early (a rerun resumes from the cache)")
    ap.add_argument("--workers", type=int, default=1, help="processes that plan and execute (one thread each); "
                    "the records do not depend on it")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    cmd = " ".join(["python bench/calibration.py", *(argv if argv is not None else sys.argv[1:])])
    if a.from_json is None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.with_suffix(".run.json").write_text(json.dumps({"command": cmd}) + "\n")
    recs = json.loads(a.from_json.read_text()) if a.from_json else run_all(a)
    if a.recalibrate:
        recalibrate(recs)
    res = analyse(recs)
    a.out_dir.mkdir(parents=True, exist_ok=True)
    if "plan_level" in res:
        plot(recs, res, a.out_dir)
    text = markdown(res, cmd, a, time.perf_counter() - t0)
    (a.out_dir / "calibration.md").write_text(text)
    print(text)
    if a.write_plan_model and res.get("plans_executed", 0) >= 4:
        print(f"plan model: {write_plan_model(recs, res, cmd)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
