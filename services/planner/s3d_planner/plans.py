"""The plan service behind ``POST /v1/plans``: a validated request → the planner's query → the plan resource.

Pure functions of their arguments (no app state), but for the plan-level success aggregation, read from
``models/predictors/plan_calibration.json`` and cached by modification time (``served_plan_model``); the router
only resolves the map, takes a plan slot and stores the result. Units: m, rad, J, s.
"""

from __future__ import annotations

import json
import logging
import threading
import time
import uuid
from dataclasses import replace

import numpy as np

from s3d_planner.api.schemas import EdgeCostOut, ParetoMember, PlanOut, PlanRequest, PlanSuccess, WaypointOut
from s3d_planner.core.cache import MapCache
from s3d_planner.core.pareto import plan_pareto
from s3d_planner.core.planner import PlanError, PlanQuery, PlanResult, plan
from s3d_shared.capability import CapabilitySpec, models_dir
from s3d_shared.costs.base import EdgeCostModel, neg_log_p
from s3d_shared.costs.calibration import PLAN_FILE, PlanCalibration, load_plan_calibration, plan_success
from s3d_shared.geometry import wrap_angle
from s3d_shared.terrain import TerrainMap

log = logging.getLogger("s3d.planner")
_PLAN_MODEL: dict[str, tuple[float, PlanCalibration | None]] = {}


def served_plan_model() -> PlanCalibration | None:
    """``models/predictors/plan_calibration.json`` (JSON only, validated by ``PlanCalibration.from_json``), read
    again when its modification time changes; None when absent or invalid (logged: the plans then serve the edge
    product)."""
    f = models_dir() / "predictors" / PLAN_FILE
    mtime = f.stat().st_mtime if f.is_file() else -1.0
    hit = _PLAN_MODEL.get(str(f))
    if hit is not None and hit[0] == mtime:
        return hit[1]
    pm = None
    if mtime >= 0:
        try:
            pm = load_plan_calibration(f.parent)
        except (ValueError, KeyError, TypeError, json.JSONDecodeError) as exc:
            log.warning("ignoring %s: %s", f, exc)
    _PLAN_MODEL[str(f)] = (mtime, pm)
    return pm


def plan_model_for(model: EdgeCostModel) -> PlanCalibration | None:
    """The plan-level aggregation for plans of ``model``: only the calibrated predictors it was fitted on."""
    return served_plan_model() if getattr(model, "calibration", None) is not None else None


def plan_query(req: PlanRequest, max_time_budget_s: float) -> PlanQuery:
    """The planner's query for ``req``; its time budget is the request's, capped at (default) ``max_time_budget_s``."""
    budget = min(req.time_budget_s or max_time_budget_s, max_time_budget_s)
    return PlanQuery(start=(req.start.x, req.start.y, req.start.heading), goal=(req.goal.x, req.goal.y),
                     goal_heading=req.goal.heading, objective=req.objective, success_threshold=req.success_threshold,
                     planner=req.planner, heuristic_weight=req.heuristic_weight, samples=req.samples, seed=req.seed,
                     heading_bins=req.heading_bins, time_budget_s=budget, unknown=req.unknown,
                     min_success=req.min_success)


def plan_edges(res: PlanResult) -> list[EdgeCostOut]:
    """One record per edge i → i + 1 of ``res``: length (m), turn from the previous heading (rad), predicted costs."""
    wps = res.waypoints
    edges = []
    for i in range(len(wps) - 1):
        x0, y0, h0 = wps[i]
        x1, y1, h1 = wps[i + 1]
        edges.append(EdgeCostOut(index=i, length_m=float(np.hypot(x1 - x0, y1 - y0)),
                                 turn_rad=float(wrap_angle(h1 - h0)), energy_j=res.energy_j[i],
                                 time_s=res.time_s[i], success_p=res.success_p[i]))
    return edges


def plan_response(req: PlanRequest, map_id: str, res: PlanResult, model: EdgeCostModel, cap: CapabilitySpec,
                  plan_id: str | None = None, created_at: float | None = None) -> PlanOut:
    """The plan resource of ``res``, planned for ``req`` on map ``map_id`` with ``model`` under ``cap``.

    ``plan_id`` (default: a fresh ``plan-<12 hex>``) and ``created_at`` (default: now, Unix s) are the only
    inputs not taken from the plan.
    """
    return PlanOut(
        plan_id=plan_id or f"plan-{uuid.uuid4().hex[:12]}", map_id=map_id,
        created_at=time.time() if created_at is None else created_at,
        request=req.model_dump(exclude={"map"}) | {"map_id": map_id},
        waypoints=[WaypointOut(x=x, y=y, heading=h) for x, y, h in res.waypoints], edges=plan_edges(res),
        energy_j=res.energy_j, time_s=res.time_s, success_p=res.success_p, totals=res.totals,
        objective_cost=res.objective_cost, stats=res.stats, cost_model=model.info(), capability=cap.report(),
        success=PlanSuccess(**plan_success(res.success_p, plan_model_for(model))),
    )


def make_plan(terrain: TerrainMap, map_id: str, cap: CapabilitySpec, model: EdgeCostModel, req: PlanRequest,
              max_time_budget_s: float, cache: MapCache | None = None, deadline: float | None = None,
              cancel: threading.Event | None = None) -> PlanOut:
    """Plan ``req`` on ``terrain`` (stored as ``map_id``); raises ``PlanError`` like ``core.planner.plan``.
    ``objective: "pareto"`` plans the front (``core.pareto.plan_pareto``): see ``pareto_response``.
    ``cache``, ``deadline`` (``time.perf_counter()``: the request's arrival plus its budget, so queue wait counts)
    and ``cancel`` go to ``core.planner.plan``; a front gets the remaining budget as its time budget."""
    q = plan_query(req, max_time_budget_s)
    pm = plan_model_for(model) if q.min_success is not None else None
    if pm is not None and pm.product_map is not None:  # min_success applies to the calibrated plan success
        q = replace(q, success_map=pm.product_map)
    if deadline is not None:
        if time.perf_counter() >= deadline:
            raise PlanError("timeout", f"the plan waited in the queue past its time budget of {q.time_budget_s:.3g} s",
                            status=504)
        q = replace(q, time_budget_s=min(q.time_budget_s, deadline - time.perf_counter()))
    if req.objective == "pareto":
        front = plan_pareto(terrain, cap, model, q, req.max_plans,
                            req.pareto_epsilon)
        return pareto_response(req, map_id, front.plans, model, cap)
    res = plan(terrain, cap, model, q, cache=cache, deadline=deadline, cancel=cancel)
    return plan_response(req, map_id, res, model, cap)


def pareto_response(req: PlanRequest, map_id: str, plans: list[PlanResult], model: EdgeCostModel,
                    cap: CapabilitySpec) -> PlanOut:
    """The resource of a Pareto front (``plans`` sorted by energy): the first member's plan with ``front``, every
    member with its own ``plan_id`` (``member_plans`` makes each a stored plan)."""
    created = time.time()
    outs = [plan_response(req, map_id, r, model, cap, created_at=created) for r in plans]
    front = [ParetoMember(plan_id=o.plan_id, waypoints=o.waypoints, edges=o.edges, totals=o.totals, success=o.success,
                          costs={"energy_j": o.totals["energy_j"], "time_s": o.totals["time_s"],
                                 "neg_log_success": float(neg_log_p(o.totals["success_p"]))})
             for o in outs]
    return outs[0].model_copy(update={"front": front})


def member_plans(out: PlanOut) -> list[PlanOut]:
    """The plans a Pareto resource stands for, one per front member (``out`` itself first); ``[out]`` otherwise.
    Each member is ``out`` with the member's path and costs (and no ``front``), so it can be executed."""
    if not out.front:
        return [out]
    return [out] + [out.model_copy(update={
        "plan_id": m.plan_id, "waypoints": m.waypoints, "edges": m.edges, "totals": m.totals,
        "energy_j": [e.energy_j for e in m.edges], "time_s": [e.time_s for e in m.edges],
        "success_p": [e.success_p for e in m.edges], "objective_cost": m.totals["energy_j"], "front": None,
        "success": m.success})
        for m in out.front[1:]]
