"""Closed-loop executions (issue 16): the planner's side of a robot the sim holds after a timeout or a deviation.

Protocol (``s3d_shared.messages``): the execution's plan message carries ``replan_on`` (and ``deviation_m``); when
trial 0's edge ends with one of those kinds, the sim holds the robot where it stands and sends that terminal event
with ``held: true`` and its ``pose``. ``ExecutionManager`` then replans here, in a thread of its own, and sends the
continuation (same ``execution_id`` and event key, ``continues: true``, the new waypoints from the pose). The last
allowed continuation carries no ``replan_on``, so the sim ends the execution at the next failure.

Replanning uses the failed plan's own request (same map, objective, cost model and options) with the start at the
robot's pose. The failed transition is avoided: a new plan whose first edge goes to within ``AVOID_M`` of the
waypoint the robot did not reach is planned again with the next seed (a different roadmap), up to ``TRIES`` seeds;
if every try repeats it, the last is used (``ReplanRecord.error`` says so). A pose where the robot cannot stand
(``start_occupied``: it strayed onto an obstacle's edge) is replanned from the nearest free cell within ``SNAP_M``
(the robot first walks there: the continuation's waypoint 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from s3d_planner.api.schemas import ExecutionRequest, PlanOut, PlanRequest, ReplanOptions
from s3d_planner.core.planner import PlanError, planning_terrain
from s3d_planner.core.sampling import free_mask
from s3d_planner.plans import make_plan, member_plans
from s3d_shared.capability import CapabilitySpec
from s3d_shared.messages import EdgeRecord, PlanMessage, Waypoint
from s3d_shared.terrain import TerrainMap

#: A new plan's first waypoint this close (m) to the waypoint that was not reached repeats the failed transition.
AVOID_M = 0.3
#: Seeds tried per replan (the request's seed, then +1, +2, ...).
TRIES = 3
#: A pose the robot cannot stand on is replanned from the nearest free cell at most this far (m).
SNAP_M = 0.75

#: ``replanner(failed plan, pose (x, y, yaw), avoid (x, y) or None) -> (new plan, note)``; raises ``PlanError``.
Replanner = Callable[[PlanOut, tuple[float, float, float], tuple[float, float] | None], tuple[PlanOut, str]]


@dataclass
class Loop:
    """The closed loop of one execution: what is left, the message continuations copy, the plan executing now, and
    the edges and totals of the segments that ended held."""

    options: ReplanOptions
    left: int
    request: ExecutionRequest
    message: PlanMessage
    plan: PlanOut
    edges: list[EdgeRecord] = field(default_factory=list)
    totals: dict[str, float] = field(default_factory=lambda: {"energy_j": 0.0, "energy_signed_j": 0.0,
                                                               "time_s": 0.0})

    def add_segment(self, edges: list[EdgeRecord], totals: dict[str, float] | None) -> None:
        self.edges += edges
        for k, v in (totals or {}).items():
            self.totals[k] = self.totals.get(k, 0.0) + v

    def continuation(self, plan: PlanOut) -> PlanMessage:
        """The plan message that continues the held execution along ``plan`` (replanning again while any is left)."""
        on = list(self.options.on) if self.left > 0 else []
        return self.message.model_copy(update={
            "plan_id": plan.plan_id, "continues": True, "replan_on": on,
            "deviation_m": self.options.deviation_m if "deviation" in on else None,
            "waypoints": [Waypoint(**w.model_dump()) for w in plan.waypoints]})


def replan_fields(options: ReplanOptions | None) -> dict[str, Any]:
    """The ``PlanMessage`` fields of an execution's first message: ``replan_on`` and ``deviation_m``."""
    if options is None or options.max_replans <= 0:
        return {}
    return {"replan_on": list(options.on),
            "deviation_m": options.deviation_m if "deviation" in options.on else None}


def repeats(plan: PlanOut, avoid: tuple[float, float] | None) -> bool:
    """Whether ``plan``'s first edge goes (within ``AVOID_M``) to ``avoid``, the waypoint that was not reached."""
    if avoid is None or len(plan.waypoints) < 2:
        return False
    w = plan.waypoints[1]
    return math.hypot(w.x - avoid[0], w.y - avoid[1]) < AVOID_M


def nearest_free(terrain: TerrainMap, cap: CapabilitySpec, x: float, y: float,
                 radius_m: float = SNAP_M) -> tuple[float, float] | None:
    """The centre (x, y) of the free cell (``sampling.free_mask``: standable, clear of obstacle edges) nearest to
    (x, y) within ``radius_m``, or None."""
    mask = free_mask(terrain, cap)
    n = int(math.ceil(radius_m / terrain.resolution))
    r0, c0 = (int(v) for v in terrain.world_to_cell(x, y))
    rs, cs = max(0, r0 - n), max(0, c0 - n)
    rr, cc = np.nonzero(mask[rs:r0 + n + 1, cs:c0 + n + 1])
    if len(rr) == 0:
        return None
    px, py = terrain.cell_centre(rr + rs, cc + cs)
    d = np.hypot(px - x, py - y)
    i = int(np.argmin(d))
    return (float(px[i]), float(py[i])) if d[i] <= radius_m else None


def make_replanner(state: Any) -> Replanner:
    """The service's ``Replanner`` over a ``PlannerState`` (its maps, plans, capability, models and budget). New
    plans are stored like any plan (so ``GET /v1/plans/{id}`` serves them); they do not queue for a plan slot."""

    def replan(plan: PlanOut, pose: tuple[float, float, float],
               avoid: tuple[float, float] | None) -> tuple[PlanOut, str]:
        entry = state.maps.get(plan.map_id)
        if entry is None:
            raise PlanError("map_gone", f"the plan's map {plan.map_id!r} was evicted from the store", 410)
        req = PlanRequest.model_validate(plan.request | {"start": {"x": pose[0], "y": pose[1], "heading": pose[2]}})
        out, moved = None, ""
        for k in range(TRIES):
            r = req.model_copy(update={"seed": (req.seed + k) % 2**31})
            try:
                out = make_plan(entry.terrain, entry.map_id, state.capability, state.models[r.cost_model], r,
                                state.settings.plan_time_budget_s, cache=getattr(entry, "cache", None))
            except PlanError as exc:
                snap = (nearest_free(planning_terrain(entry.terrain, req.unknown), state.capability, pose[0], pose[1])
                        if exc.code == "start_occupied" and not moved else None)
                if snap is None:
                    raise
                moved = f"start moved {math.hypot(snap[0] - pose[0], snap[1] - pose[1]):.2f} m to a free cell"
                req = req.model_copy(update={"start": req.start.model_copy(update={"x": snap[0], "y": snap[1]})})
                out = make_plan(entry.terrain, entry.map_id, state.capability, state.models[req.cost_model],
                                req.model_copy(update={"seed": (req.seed + k) % 2**31}),
                                state.settings.plan_time_budget_s, cache=getattr(entry, "cache", None))
            if not repeats(out, avoid):
                break
        assert out is not None
        for p in member_plans(out):
            state.plans.add(p)
        note = f"every one of {TRIES} seeds repeats the failed transition" if repeats(out, avoid) else ""
        return out, "; ".join(x for x in (moved, note) if x)

    return replan
