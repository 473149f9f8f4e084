"""``/v1/plans``: plan on a stored or inline map; fetch a plan."""

from __future__ import annotations

import time
import uuid
from typing import Any

import anyio
import numpy as np
from fastapi import APIRouter

from s3d_planner.api.deps import StateDep
from s3d_planner.api.problems import Problem
from s3d_planner.api.routers.maps import terrain_from
from s3d_planner.api.schemas import PlanOut, PlanRequest
from s3d_planner.core.planner import PlanQuery, plan
from s3d_shared.geometry import wrap_angle

router = APIRouter(prefix="/v1/plans", tags=["plans"])


@router.post("", status_code=201, response_model=PlanOut)
async def create_plan(req: PlanRequest, state: StateDep) -> dict[str, Any]:
    if req.map is not None:
        entry = state.maps.add(terrain_from(req.map))
    else:
        entry = state.maps.get(req.map_id or "")
        if entry is None:
            raise Problem(404, "map_not_found", f"no map with id {req.map_id!r}")
    budget = min(req.time_budget_s or state.settings.plan_time_budget_s, state.settings.plan_time_budget_s)
    q = PlanQuery(start=(req.start.x, req.start.y, req.start.heading), goal=(req.goal.x, req.goal.y),
                  goal_heading=req.goal.heading, objective=req.objective, success_threshold=req.success_threshold,
                  planner=req.planner, heuristic_weight=req.heuristic_weight, samples=req.samples, seed=req.seed,
                  heading_bins=req.heading_bins, time_budget_s=budget)
    model = state.models[req.cost_model]
    async with state.plan_slots:
        res = await anyio.to_thread.run_sync(plan, entry.terrain, state.capability, model, q)
    wps = res.waypoints
    edges = []
    for i in range(len(wps) - 1):
        x0, y0, h0 = wps[i]
        x1, y1, h1 = wps[i + 1]
        edges.append({"index": i, "length_m": float(np.hypot(x1 - x0, y1 - y0)),
                      "turn_rad": float(wrap_angle(h1 - h0)), "energy_j": res.energy_j[i], "time_s": res.time_s[i],
                      "success_p": res.success_p[i]})
    out = {
        "plan_id": f"plan-{uuid.uuid4().hex[:12]}", "map_id": entry.map_id, "created_at": time.time(),
        "request": req.model_dump(exclude={"map"}) | {"map_id": entry.map_id},
        "waypoints": [{"x": x, "y": y, "heading": h} for x, y, h in wps], "edges": edges,
        "energy_j": res.energy_j, "time_s": res.time_s, "success_p": res.success_p, "totals": res.totals,
        "objective_cost": res.objective_cost, "stats": res.stats, "cost_model": model.info(),
        "capability": state.capability.model_dump(),
    }
    state.plans.add(out)
    return out


@router.get("/{plan_id}", response_model=PlanOut)
def get_plan(plan_id: str, state: StateDep) -> dict[str, Any]:
    p = state.plans.get(plan_id)
    if p is None:
        raise Problem(404, "plan_not_found", f"no plan with id {plan_id!r}")
    return p
