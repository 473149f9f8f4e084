"""Plan executions: publish a plan to a robot over zenoh and follow its events (docs/architecture.md §2.3).

One ``ExecutionManager`` per service holds the zenoh session, one events subscriber per robot (created on first
use), a liveliness subscriber over every robot, and the execution records, updated from zenoh's callback threads
under a lock. Every execution ends:
- with its final event (succeeded | failed | error);
- as ``error`` / ``robot_lost`` when the robot's liveliness token goes (sim killed, worker dead, network gone);
- as ``error`` / ``timeout`` past its deadline: the plan's edge timeouts under the service rules, scaled by
  ``DEADLINE_FACTOR``, plus ``DEADLINE_MARGIN_S`` (the final event was lost, or the sim hangs).
Events after an execution's terminal state are ignored (a late or forged event cannot rewrite a result), and so
are events without the execution's signature: each plan message carries a fresh secret ``event_key`` and the sim
signs every event of that execution with it (``zenoh_io.event_tag`` in the sample's attachment), so only the sim
that received the plan can move its record. What was ignored is counted (``event_counts``, in ``/health``).
With a ``Persistence`` every record change is written through and the records it holds are restored at start-up.
"""

from __future__ import annotations

import hmac
import logging
import secrets
import threading
import time
import uuid
from collections import Counter, OrderedDict
from typing import Any

import zenoh

from s3d_planner.api.schemas import ExecutionOut, ExecutionRequest, PlanOut, ReplanRecord
from s3d_planner.persist import Persistence
from s3d_planner.replan import Loop, Replanner, replan_fields
from s3d_shared.messages import PlanMessage, RobotEvent, Waypoint
from s3d_shared.rules import SERVICE
from s3d_shared.terrain import TerrainMap
from s3d_shared.zenoh_io import (
    ALL_ALIVE,
    ZenohSettings,
    alive_key,
    decode,
    event_tag,
    events_key,
    open_session,
    plan_key,
    put_json,
    robot_id_from_key,
)

log = logging.getLogger("s3d.planner.executions")
TERMINAL = frozenset({"succeeded", "failed", "error"})
#: Wall-clock deadline = DEADLINE_FACTOR × the plan's sim-time budget + DEADLINE_MARGIN_S (the sim may run slower
#: than real time with many trials on a loaded machine, so the factor is generous: it is a backstop for a lost
#: final event; a dead robot is caught at once by its liveliness token).
DEADLINE_FACTOR = 3.0
DEADLINE_MARGIN_S = 30.0


def execution_deadline_s(plan: PlanOut, req: ExecutionRequest) -> float:
    """Seconds after publishing by which the execution of ``plan`` must have ended (see ``DEADLINE_FACTOR``)."""
    lengths = [e.length_m for e in plan.edges]
    sim_budget = (SERVICE.settle_s + SERVICE.edge_timeout_s(req.start_offset_m)
                  + sum(SERVICE.edge_timeout_s(x) for x in lengths))
    return DEADLINE_FACTOR * sim_budget + DEADLINE_MARGIN_S


class ExecutionError(Exception):
    def __init__(self, status: int, code: str, detail: str) -> None:
        super().__init__(detail)
        self.status, self.code, self.detail = status, code, detail


class ExecutionManager:
    def __init__(self, settings: ZenohSettings | None, alive_timeout_s: float, max_records: int = 1000,
                 open_wait_s: float = 30.0, persist: Persistence | None = None) -> None:
        self.alive_timeout_s = alive_timeout_s
        self._mode = settings.mode if settings is not None else ""
        # a router starting beside us (compose, make serve) may not listen yet: retry for a while
        self.session: zenoh.Session | None = (open_session(settings, wait_s=open_wait_s)
                                              if settings is not None else None)
        self._lock = threading.Lock()
        self._records: OrderedDict[str, ExecutionOut] = OrderedDict()
        self._deadlines: dict[str, float] = {}  # execution id -> time.time() deadline, while not terminal
        self._keys: dict[str, str] = {}  # execution id -> its event_key, while not terminal
        #: the same for the live view's relay, kept past the end (its final event may come after the record's)
        self._view_keys: OrderedDict[str, str] = OrderedDict()
        self._seqs: dict[str, int] = {}  # execution id -> seq of its last accepted event (replays are older)
        self._counts: Counter[str] = Counter()
        self._loops: dict[str, Loop] = {}  # execution id -> its closed loop (replan requested), while not terminal
        #: plans a held robot's continuation (``replan.make_replanner``; None: held robots are not replanned)
        self.replanner: Replanner | None = None
        self.persist = persist
        for rec in persist.load_models("executions", ExecutionOut, max_records) if persist is not None else ():
            self._records[rec.execution_id] = rec  # terminal: persist.interrupt_running ran before
        self._subs: dict[str, Any] = {}
        self.max_records = max_records
        self._stop = threading.Event()
        self._alive_sub = None
        #: robots whose liveliness token the subscriber has seen declared and not yet undeclared: what
        #: ``robot_alive`` answers from first (a get per request came back empty now and then under load, for a
        #: robot that had just finished an execution)
        self._alive: set[str] = set()
        self._watchdog: threading.Thread | None = None
        if self.session is not None:
            self._alive_sub = self.session.liveliness().declare_subscriber(ALL_ALIVE, self._on_alive, history=True)
            self._watchdog = threading.Thread(target=self._watch, name="execution-watchdog", daemon=True)
            self._watchdog.start()

    def close(self) -> None:
        self._stop.set()
        if self.session is not None:
            for sub in [*self._subs.values(), *([self._alive_sub] if self._alive_sub is not None else [])]:
                sub.undeclare()
            self.session.close()
            self.session = None

    def zenoh_status(self) -> dict[str, Any]:
        """Whether executions can reach robots now: ``enabled``, the session's mode, the routers and peers it is
        connected to, and ``connected`` (a client needs a router; a peer counts as connected while open)."""
        if self.session is None:
            return {"enabled": False, "connected": False}
        try:
            info = self.session.info
            routers, peers = len(list(info.routers_zid())), len(list(info.peers_zid()))
        except Exception:  # a closed or broken session
            return {"enabled": True, "connected": False, "routers": 0, "peers": 0}
        mode = self._mode
        return {"enabled": True, "mode": mode, "routers": routers, "peers": peers,
                "connected": routers > 0 if mode == "client" else True}

    # ---- ending executions that lost their robot or their final event ----
    def _end(self, rec: ExecutionOut, outcome: str, message: str) -> None:
        """Mark a non-terminal record ``error`` with ``outcome`` (caller holds the lock)."""
        rec.status, rec.outcome, rec.message, rec.updated_at = "error", outcome, message, time.time()
        self._deadlines.pop(rec.execution_id, None)
        self._keys.pop(rec.execution_id, None)
        self._seqs.pop(rec.execution_id, None)
        self._loops.pop(rec.execution_id, None)
        self._save(rec)
        log.warning("execution %s on %s ended: %s (%s)", rec.execution_id, rec.robot_id, outcome, message)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            robot = robot_id_from_key(str(sample.key_expr))
        except ValueError:
            return
        if sample.kind != zenoh.SampleKind.DELETE:
            with self._lock:
                self._alive.add(robot)
            return
        with self._lock:
            self._alive.discard(robot)
            for rec in self._records.values():
                if rec.robot_id == robot and rec.status not in TERMINAL:
                    self._end(rec, "robot_lost", f"robot {robot!r} lost its liveliness token during the execution")

    def _watch(self, period_s: float = 0.5) -> None:
        while not self._stop.wait(period_s):
            now = time.time()
            with self._lock:
                late = [eid for eid, t in self._deadlines.items() if now > t]
                for eid in late:
                    rec = self._records.get(eid)
                    if rec is not None and rec.status not in TERMINAL:
                        self._end(rec, "timeout", "no final event from the robot before the execution's deadline")
                    self._deadlines.pop(eid, None)

    def _save(self, rec: ExecutionOut) -> None:
        """Write ``rec`` through to the persistence (caller holds the lock)."""
        if self.persist is not None:
            self.persist.put_execution(rec.execution_id, rec.status, rec.model_dump_json(), rec.created_at)

    def event_counts(self) -> dict[str, int]:
        """Events seen on the robots' event keys: ``accepted``, and those ignored as ``malformed``, ``unknown``
        (no such execution here, or another robot's), ``unsigned`` (no or a wrong signature: forged), ``replayed``
        (a signed event whose ``seq`` is not after the last accepted one) and ``late`` (after the terminal state)."""
        with self._lock:
            return {k: self._counts[k] for k in ("accepted", "malformed", "unknown", "unsigned", "replayed", "late")}

    def robot_alive(self, robot_id: str) -> bool:
        """Whether ``robot_id``'s liveliness token is declared: as the subscriber last saw it, else by a get (a
        token declared before the subscriber's history arrived)."""
        assert self.session is not None
        with self._lock:
            if robot_id in self._alive:
                return True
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
        eid = f"exec-{uuid.uuid4().hex[:12]}"
        # the message first: if it cannot be built, no record is left pending forever
        key = secrets.token_hex(16)
        msg = PlanMessage(execution_id=eid, plan_id=plan.plan_id, robot_id=req.robot_id,
                          map_id=plan.map_id, map=terrain.to_json(),
                          waypoints=[Waypoint(**w.model_dump()) for w in plan.waypoints], policy=req.policy,
                          trials=req.trials, start_offset_m=req.start_offset_m, seed=req.seed, record=req.record,
                          event_key=key, **replan_fields(req.replan))
        rec = ExecutionOut(execution_id=eid, plan_id=plan.plan_id, robot_id=req.robot_id, status="pending",
                           created_at=now, updated_at=now, predicted_totals=plan.totals,
                           deadline_s=execution_deadline_s(plan, req), plans=[plan.plan_id])
        accepted = rec.model_copy(deep=True)  # the 202 answer: events may update the live record at once
        with self._lock:  # the busy test and the new record under one lock: two requests cannot both win
            busy = self._running_on(req.robot_id)
            if busy is not None and not req.preempt:
                raise ExecutionError(409, "robot_busy", f"robot {req.robot_id!r} is executing {busy}; send "
                                     "preempt: true to cancel it and run this plan instead")
            if busy is not None:  # the sim cancels it on this plan's arrival (its final event: cancelled)
                self._records[busy].message = f"preempted by {eid}"
            self._records[eid] = rec
            self._deadlines[eid] = now + rec.deadline_s
            self._keys[eid] = key
            self._view_keys[eid] = key
            while len(self._view_keys) > self.max_records:
                self._view_keys.popitem(last=False)
            if msg.replan_on and req.replan is not None:
                self._loops[eid] = Loop(req.replan, req.replan.max_replans, req, msg, plan)
            self._save(rec)
            while len(self._records) > self.max_records:
                old, _ = self._records.popitem(last=False)
                self._deadlines.pop(old, None)
                self._keys.pop(old, None)
                self._seqs.pop(old, None)
                self._loops.pop(old, None)
                if self.persist is not None:
                    self.persist.delete("executions", old)
        put_json(self.session, msg, plan_key(req.robot_id))
        return accepted

    def _running_on(self, robot_id: str) -> str | None:
        """The execution ``robot_id`` runs now (the latest not terminal), or None (caller holds the lock)."""
        for eid in reversed(self._records):
            rec = self._records[eid]
            if rec.robot_id == robot_id and rec.status not in TERMINAL:
                return eid
        return None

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

    def signed(self, execution_id: str, payload: bytes, tag: bytes) -> bool:
        """Whether ``tag`` is ``payload``'s signature with the event key of ``execution_id``, an execution this
        planner sent (the live view's relay forwards only such events; counts nothing)."""
        with self._lock:
            key = self._view_keys.get(execution_id)
        return key is not None and hmac.compare_digest(tag, event_tag(key, payload))

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            ev = decode(sample, RobotEvent)
            tag = sample.attachment.to_bytes() if sample.attachment is not None else b""
        except Exception as exc:  # a malformed event must not kill the callback thread
            log.warning("ignoring malformed event on %s: %s", sample.key_expr, exc)
            with self._lock:
                self._counts["malformed"] += 1
            return
        with self._lock:
            rec = self._records.get(ev.execution_id)
            if rec is None or rec.robot_id != ev.robot_id:
                self._counts["unknown"] += 1
                return
            if rec.status in TERMINAL:  # a late or forged event cannot rewrite a result
                log.info("ignoring %s event for ended execution %s", ev.kind, ev.execution_id)
                self._counts["late"] += 1
                return
            key = self._keys.get(ev.execution_id)
            if key is None or not hmac.compare_digest(tag, event_tag(key, sample.payload.to_bytes())):
                log.warning("ignoring unsigned or forged %s event for execution %s", ev.kind, ev.execution_id)
                self._counts["unsigned"] += 1
                return
            if ev.seq <= self._seqs.get(ev.execution_id, -1):  # a signed event seen before, put again
                self._counts["replayed"] += 1
                return
            self._seqs[ev.execution_id] = ev.seq
            self._counts["accepted"] += 1
            rec.events += 1
            rec.updated_at = time.time()
            if rec.status == "pending":
                rec.status = "running"
            if ev.held and not ev.final:
                self._on_held(rec, ev)
                self._save(rec)
                return
            if ev.kind == "waypoint_reached" and ev.edge is not None and (ev.trial or 0) == 0:
                rec.waypoints_reached = max(rec.waypoints_reached, (ev.waypoint or 0))
                rec.edges.append(ev.edge)
            if ev.final:
                if ev.kind == "error":
                    rec.status = "error"
                    rec.message = ev.message
                else:
                    rec.status = "succeeded" if ev.success else "failed"
                rec.outcome = ev.kind if ev.kind != "finished" or ev.success else (ev.reason or ev.kind)
                self._deadlines.pop(rec.execution_id, None)
                self._keys.pop(rec.execution_id, None)
                self._seqs.pop(rec.execution_id, None)
                if ev.edges:
                    rec.edges = list(ev.edges)
                rec.totals = ev.totals.model_dump() if ev.totals is not None else None
                rec.summary = ev.summary
                rec.message = rec.message or ev.reason
                loop = self._loops.pop(rec.execution_id, None)
                if loop is not None and loop.edges:  # a closed loop: edges and totals over every segment
                    loop.add_segment(rec.edges, rec.totals)
                    rec.edges, rec.totals = list(loop.edges), dict(loop.totals)
            self._save(rec)

    # ---- closed loop (s3d_planner.replan) ----
    def _on_held(self, rec: ExecutionOut, ev: RobotEvent) -> None:
        """The sim holds ``rec``'s robot after ``ev`` (timeout or deviation at ``ev.pose``): keep the segment's
        edges and totals and replan in a thread of its own (caller holds the lock)."""
        loop = self._loops.get(rec.execution_id)
        if loop is None or loop.left <= 0 or self.replanner is None or ev.pose is None or len(ev.pose) != 3:
            return  # not ours to continue: the sim ends the execution when its wait runs out
        loop.add_segment(list(ev.edges), ev.totals.model_dump() if ev.totals is not None else None)
        rec.edges = list(loop.edges)
        loop.left -= 1
        threading.Thread(target=self._replan, args=(rec.execution_id, loop, ev), name="replan", daemon=True).start()

    def _replan(self, eid: str, loop: Loop, ev: RobotEvent) -> None:
        """Plan the continuation of a held execution and send it; a plan that fails ends the execution."""
        assert self.replanner is not None and ev.pose is not None
        failed = loop.plan
        nxt = ev.waypoint if ev.waypoint is not None and 0 < ev.waypoint < len(failed.waypoints) else None
        avoid = (failed.waypoints[nxt].x, failed.waypoints[nxt].y) if nxt is not None else None
        pose = (float(ev.pose[0]), float(ev.pose[1]), float(ev.pose[2]))
        t0 = time.perf_counter()
        try:
            new, note = self.replanner(failed, pose, avoid)
            error = ""
        except Exception as exc:  # PlanError (no path from the pose, ...) or a bug: the execution ends, told why
            new, note = None, ""
            error = f"{getattr(exc, 'code', type(exc).__name__)}: {getattr(exc, 'detail', str(exc))}"
        entry = ReplanRecord(cause=ev.kind, edge=ev.edge.edge if ev.edge is not None else None,
                             failed_plan_id=failed.plan_id, pose=list(pose), plan_id=new.plan_id if new else None,
                             planning_s=time.perf_counter() - t0, error=error or note)
        with self._lock:
            rec = self._records.get(eid)
            if rec is None or rec.status in TERMINAL:
                return
            rec.replans.append(entry)
            rec.updated_at = time.time()
            if new is None:
                rec.status, rec.outcome, rec.message = "failed", ev.kind, f"replanning failed: {error}"
                rec.totals = dict(loop.totals)
                for d in (self._deadlines, self._keys, self._seqs, self._loops):
                    d.pop(eid, None)
                self._save(rec)
                return
            rec.plans.append(new.plan_id)
            loop.plan = new
            msg = loop.continuation(new)
            self._deadlines[eid] = max(self._deadlines.get(eid, 0.0), time.time()) + \
                execution_deadline_s(new, loop.request)
            self._save(rec)
        assert self.session is not None
        put_json(self.session, msg, plan_key(rec.robot_id))
