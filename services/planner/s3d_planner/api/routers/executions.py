"""``POST /v1/plans/{plan_id}/executions`` (publish to a robot over zenoh) and ``GET /v1/executions/{id}``."""

from __future__ import annotations

import anyio
from fastapi import APIRouter, Body

from s3d_planner.api.deps import StateDep
from s3d_planner.api.problems import Problem, shown_id
from s3d_planner.api.schemas import ExecutionOut, ExecutionRequest
from s3d_planner.executions import ExecutionError

router = APIRouter(tags=["executions"])


@router.post("/v1/plans/{plan_id}/executions", status_code=202, response_model=ExecutionOut)
async def start_execution(plan_id: str, state: StateDep,
                          req: ExecutionRequest = Body(default_factory=ExecutionRequest)) -> ExecutionOut:
    plan = state.plans.get(plan_id)
    if plan is None:
        raise Problem(404, "plan_not_found", f"no plan with id {shown_id(plan_id)}")
    entry = state.maps.get(plan.map_id)
    if entry is None:
        raise Problem(410, "map_gone", f"the plan's map {plan.map_id!r} was evicted from the store")
    try:
        return await anyio.to_thread.run_sync(state.executions.start, plan, entry.terrain, req)
    except ExecutionError as exc:
        raise Problem(exc.status, exc.code, exc.detail) from None


@router.get("/v1/executions/{execution_id}", response_model=ExecutionOut)
def get_execution(execution_id: str, state: StateDep) -> ExecutionOut:
    rec = state.executions.get(execution_id)
    if rec is None:
        raise Problem(404, "execution_not_found", f"no execution with id {shown_id(execution_id)}")
    return rec
