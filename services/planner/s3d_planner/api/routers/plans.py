"""``/v1/plans``: plan on a stored or inline map; fetch a plan. The work is ``s3d_planner.plans``'s."""

from __future__ import annotations

import asyncio
import threading
import time

import anyio
from fastapi import APIRouter, Request

from s3d_planner.admission import QueueFull, watch_disconnect
from s3d_planner.api.deps import StateDep
from s3d_planner.api.problems import Problem, shown_id
from s3d_planner.api.schemas import PlanOut, PlanRequest
from s3d_planner.core.planner import PlanError
from s3d_planner.maps import terrain_from
from s3d_planner.plans import make_plan, member_plans

router = APIRouter(prefix="/v1/plans", tags=["plans"])


@router.post("", status_code=201, response_model=PlanOut)
async def create_plan(req: PlanRequest, request: Request, state: StateDep) -> PlanOut:
    """Admission (``s3d_planner.admission``): the time budget runs from arrival, so queue wait counts; a full
    queue is 503 ``overloaded`` with ``Retry-After``; a client that goes away cancels its plan."""
    budget = min(req.time_budget_s or state.settings.plan_time_budget_s, state.settings.plan_time_budget_s)
    deadline = time.perf_counter() + budget
    if req.map is not None:
        entry = state.maps.add(terrain_from(req.map), inline=True)  # the inline pool: evicts no registered map
    else:
        entry = state.maps.get(req.map_id or "")
        if entry is None:
            raise Problem(404, "map_not_found", f"no map with id {shown_id(req.map_id)}")
    cancel = threading.Event()
    watcher = asyncio.create_task(watch_disconnect(request.is_disconnected, cancel))
    try:
        async with state.plan_slots:
            if cancel.is_set():
                raise PlanError("cancelled", "the client went away while the plan was queued", status=499)
            out = await anyio.to_thread.run_sync(
                lambda: make_plan(entry.terrain, entry.map_id, state.capability, state.models[req.cost_model], req,
                                  state.settings.plan_time_budget_s, cache=entry.cache, deadline=deadline,
                                  cancel=cancel))
    except QueueFull as exc:
        raise Problem(503, "overloaded", f"the plan queue is full ({exc}); retry in {exc.retry_after_s} s",
                      headers={"Retry-After": str(exc.retry_after_s)}) from None
    finally:
        cancel.set()  # stops the watcher (and nothing else: the plan has ended)
        watcher.cancel()
    state.maps.planned_on(entry)
    for p in member_plans(out):  # a Pareto front: every member is a plan of its own
        state.plans.add(p)
    return out


@router.get("/{plan_id}", response_model=PlanOut)
def get_plan(plan_id: str, state: StateDep) -> PlanOut:
    p = state.plans.get(plan_id)
    if p is None:
        raise Problem(404, "plan_not_found", f"no plan with id {shown_id(plan_id)}")
    return p
