"""``/v1/plans``: plan on a stored or inline map; fetch a plan. The work is ``s3d_planner.plans``'s."""

from __future__ import annotations

import anyio
from fastapi import APIRouter

from s3d_planner.api.deps import StateDep
from s3d_planner.api.problems import Problem, shown_id
from s3d_planner.api.schemas import PlanOut, PlanRequest
from s3d_planner.maps import terrain_from
from s3d_planner.plans import make_plan

router = APIRouter(prefix="/v1/plans", tags=["plans"])


@router.post("", status_code=201, response_model=PlanOut)
async def create_plan(req: PlanRequest, state: StateDep) -> PlanOut:
    if req.map is not None:
        entry = state.maps.add(terrain_from(req.map))
    else:
        entry = state.maps.get(req.map_id or "")
        if entry is None:
            raise Problem(404, "map_not_found", f"no map with id {shown_id(req.map_id)}")
    async with state.plan_slots:
        out = await anyio.to_thread.run_sync(make_plan, entry.terrain, entry.map_id, state.capability,
                                             state.models[req.cost_model], req, state.settings.plan_time_budget_s)
    state.plans.add(out)
    return out


@router.get("/{plan_id}", response_model=PlanOut)
def get_plan(plan_id: str, state: StateDep) -> PlanOut:
    p = state.plans.get(plan_id)
    if p is None:
        raise Problem(404, "plan_not_found", f"no plan with id {shown_id(plan_id)}")
    return p
