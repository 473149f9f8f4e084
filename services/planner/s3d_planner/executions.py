"""Plan executions: publish a plan to a robot over zenoh and follow its events (DESIGN.md "Zenoh").

One ``ExecutionManager`` per service holds the zenoh session, one events subscriber per robot (created on first
use) and the execution records, updated from zenoh's callback threads under a lock.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections import OrderedDict
from typing import Any

import zenoh

from s3d_planner.api.schemas import ExecutionOut, ExecutionRequest, PlanOut
from s3d_shared.messages import PlanMessage, RobotEvent, Waypoint
from s3d_shared.terrain import TerrainMap
from s3d_shared.zenoh_io import ZenohSettings, alive_key, decode, events_key, open_session, plan_key, put_json

log = logging.getLogger("s3d.planner.executions")


class ExecutionError(Exception):
    def __init__(self, status: int, code: str, detail: str) -> None:
        super().__init__(detail)
        self.status, self.code, self.detail = status, code, detail


class ExecutionManager:
    def __init__(self, settings: ZenohSettings | None, alive_timeout_s: float, max_records: int = 1000,
                 open_wait_s: float = 30.0) -> None:
        self.alive_timeout_s = alive_timeout_s
        # a router starting beside us (compose, make serve) may not listen yet: retry for a while
        self.session: zenoh.Session | None = (open_session(settings, wait_s=open_wait_s)
                                              if settings is not None else None)
        self._lock = threading.Lock()
        self._records: OrderedDict[str, ExecutionOut] = OrderedDict()
        self._subs: dict[str, Any] = {}
        self.max_records = max_records

    def close(self) -> None:
        if self.session is not None:
            for sub in self._subs.values():
                sub.undeclare()
            self.session.close()
            self.session = None

    def robot_alive(self, robot_id: str) -> bool:
        assert self.session is not None
        replies = self.session.liveliness().get(alive_key(robot_id), timeout=self.alive_timeout_s)
        return any(r.ok is not None for r in replies)

    def start(self, plan: PlanOut, terrain: TerrainMap, req: ExecutionRequest) -> ExecutionOut:
        """Publish ``plan`` to ``req.robot_id``; raises ``ExecutionError`` when zenoh or the robot is unavailable."""
        if self.session is None:
            raise ExecutionError(503, "execution_unavailable", "this planner runs without zenoh (S3D_ZENOH_ENABLED=0)")
        if not self.robot_alive(req.robot_id):
            raise ExecutionError(409, "robot_unavailable",
                                 f"robot {req.robot_id!r} has no liveliness token on {alive_key(req.robot_id)}")
        self._ensure_subscriber(req.robot_id)
        now = time.time()
        rec = ExecutionOut(execution_id=f"exec-{uuid.uuid4().hex[:12]}", plan_id=plan.plan_id,
                           robot_id=req.robot_id, status="pending", created_at=now, updated_at=now,
                           predicted_totals=plan.totals)
        accepted = rec.model_copy(deep=True)  # the 202 answer: events may update the live record at once
        with self._lock:
            self._records[rec.execution_id] = rec
            while len(self._records) > self.max_records:
                self._records.popitem(last=False)
        msg = PlanMessage(execution_id=rec.execution_id, plan_id=plan.plan_id, robot_id=req.robot_id,
                          map_id=plan.map_id, map=terrain.to_json(),
                          waypoints=[Waypoint(**w.model_dump()) for w in plan.waypoints], policy=req.policy,
                          trials=req.trials, start_offset_m=req.start_offset_m, seed=req.seed)
        put_json(self.session, msg, plan_key(req.robot_id))
        return accepted

    def get(self, execution_id: str) -> ExecutionOut | None:
        with self._lock:
            rec = self._records.get(execution_id)
            return rec.model_copy(deep=True) if rec is not None else None

    def _ensure_subscriber(self, robot_id: str) -> None:
        with self._lock:
            if robot_id in self._subs:
                return
            assert self.session is not None
            self._subs[robot_id] = self.session.declare_subscriber(events_key(robot_id), self._on_event)

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            ev = decode(sample, RobotEvent)
        except Exception as exc:  # a malformed event must not kill the callback thread
            log.warning("ignoring malformed event on %s: %s", sample.key_expr, exc)
            return
        with self._lock:
            rec = self._records.get(ev.execution_id)
            if rec is None:
                return
            rec.events += 1
            rec.updated_at = time.time()
            if rec.status == "pending":
                rec.status = "running"
            if ev.kind == "waypoint_reached" and ev.edge is not None and (ev.trial or 0) == 0:
                rec.waypoints_reached = max(rec.waypoints_reached, (ev.waypoint or 0))
                rec.edges.append(ev.edge.model_dump())
            if ev.final:
                if ev.kind == "error":
                    rec.status = "error"
                    rec.message = ev.message
                else:
                    rec.status = "succeeded" if ev.success else "failed"
                rec.outcome = ev.kind if ev.kind != "finished" or ev.success else (ev.reason or ev.kind)
                if ev.edges:
                    rec.edges = [e.model_dump() for e in ev.edges]
                rec.totals = ev.totals.model_dump() if ev.totals is not None else None
                rec.summary = ev.summary
                rec.message = rec.message or ev.reason
