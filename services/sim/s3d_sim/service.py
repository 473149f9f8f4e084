"""The sim service: a zenoh shell around ``s3d_shared.executor`` (one worker thread per robot).

Per robot ``{id}`` (``SimSettings.robot_ids()``): a liveliness token on ``s3d/robots/{id}/alive``, a subscriber on
``s3d/robots/{id}/plan`` (``PlanMessage``), and publishers of ``RobotState`` on ``.../state`` (every control step =
50 Hz of sim time while executing, ``sim_idle_state_hz`` when idle) and ``RobotEvent`` on ``.../events`` (protocol
in ``s3d_shared.messages``). A plan that does not parse, names a bad map or policy, or crashes the executor gives an
``error`` event (``final: true``), never a crash of the service. A new plan for a busy robot preempts the running
one. ``--realtime F`` paces sim time to F × wall time (0 = as fast as possible). SIGTERM/SIGINT: running executions
are cancelled (final ``cancelled`` event), tokens undeclared, the session closed, exit code 0.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import queue
import signal
import threading
import time
from collections import OrderedDict
from typing import Any

import numpy as np
import zenoh
from pydantic import ValidationError

from s3d_shared.executor import (
    ExecConfig,
    ExecEvent,
    ExecutionResult,
    StepInfo,
    execute_plan,
    robot_poses,
    start_data,
)
from s3d_shared.go1.state import roll_pitch
from s3d_shared.jsonguard import JsonGuardError, check_json
from s3d_shared.messages import (
    PlanMessage,
    RobotEvent,
    RobotState,
    Totals,
)
from s3d_shared.observation import quat_yaw
from s3d_shared.rules import SERVICE
from s3d_shared.scene import Scene, build_scene, settled_stand
from s3d_shared.terrain import MapError, TerrainMap
from s3d_shared.zenoh_io import (
    alive_key,
    events_key,
    open_session,
    plan_key,
    put_json,
    state_key,
)

from .callbacks import combine
from .policies import PolicyError, resolve_policy
from .settings import SimSettings

log = logging.getLogger("s3d_sim")


def _state_from(robot_id: str, seq: int, execution_id: str | None, status: str, sim_time_s: float,
                qpos: np.ndarray, qvel: np.ndarray, tau: np.ndarray, wp_index: int | None,
                energy_j: float, energy_signed_j: float) -> RobotState:
    roll, pitch = roll_pitch(qpos[3:7])
    return RobotState(
        robot_id=robot_id, seq=seq, execution_id=execution_id, status=status, sim_time_s=float(sim_time_s),
        x=float(qpos[0]), y=float(qpos[1]), z=float(qpos[2]), roll=float(roll), pitch=float(pitch),
        yaw=float(quat_yaw(qpos[3:7])), quat_wxyz=[float(v) for v in qpos[3:7]],
        twist_linear=[float(v) for v in qvel[:3]], twist_angular=[float(v) for v in qvel[3:6]],
        joint_q=[float(v) for v in qpos[7:19]], joint_dq=[float(v) for v in qvel[6:18]],
        joint_tau=[float(v) for v in tau], waypoint_index=wp_index, energy_j=float(energy_j),
        energy_signed_j=float(energy_signed_j),
    )


class RobotWorker(threading.Thread):
    """Executes the plans of one robot; see the module docstring."""

    def __init__(self, robot_id: str, session: zenoh.Session, settings: SimSettings, shutdown: threading.Event):
        super().__init__(name=f"sim-{robot_id}", daemon=True)
        self.robot_id = robot_id
        self.settings = settings
        self.shutdown = shutdown
        self.session = session
        self.plans: queue.Queue[bytes | int] = queue.Queue()  # a payload, or the size of one refused as too large
        self.preempt = threading.Event()
        self.busy = threading.Event()
        #: a payload that arrived while a robot was held and is not its continuation: served next
        self._requeue: bytes | int | None = None
        self.state_seq = 0
        self.event_seq = 0
        #: (execution id, event key) of the plan being handled: its events are signed (``zenoh_io.event_tag``)
        self._signing: tuple[str, str] | None = None
        self._scenes: OrderedDict[tuple, Scene] = OrderedDict()
        hz, quat, joints = settled_stand()
        self._last_q = np.concatenate([[0.0, 0.0, hz], quat, joints])
        self._last_v = np.zeros(18)
        self._last_tau = np.zeros(12)
        json_enc = zenoh.Encoding.APPLICATION_JSON
        self.pub_state = session.declare_publisher(state_key(robot_id), encoding=json_enc)
        self.pub_events = session.declare_publisher(
            events_key(robot_id), encoding=json_enc, congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self.sub = session.declare_subscriber(plan_key(robot_id), self._on_plan)
        self.token = session.liveliness().declare_token(alive_key(robot_id))

    # ---- zenoh callbacks (zenoh threads: keep short) ----
    def _on_plan(self, sample: zenoh.Sample) -> None:
        n = len(sample.payload)
        # an oversized payload is never copied out of zenoh: the worker only learns its size and reports it
        self.plans.put(n if n > self.settings.sim_max_payload_bytes else sample.payload.to_bytes())
        if self.busy.is_set():
            self.preempt.set()

    # ---- publishing ----
    def publish_event(self, ev: RobotEvent) -> None:
        ev.seq = self.event_seq
        self.event_seq += 1
        sign = self._signing[1] if self._signing is not None and self._signing[0] == ev.execution_id else None
        put_json(self.pub_events, ev, sign_with=sign)

    def publish_state(self, st: RobotState) -> None:
        put_json(self.pub_state, st)
        self.state_seq += 1

    def _idle_state(self) -> None:
        self.publish_state(_state_from(self.robot_id, self.state_seq, None, "idle", 0.0, self._last_q, self._last_v,
                                       self._last_tau, None, 0.0, 0.0))

    def _error(self, execution_id: str, plan_id: str | None, message: str) -> None:
        log.warning("%s: plan rejected: %s", self.robot_id, message)
        self.publish_event(RobotEvent(robot_id=self.robot_id, execution_id=execution_id, plan_id=plan_id,
                                      kind="error", final=True, trial=None, success=False, message=message))

    # ---- main loop ----
    def run(self) -> None:
        """Serve plans until shutdown. No exception ends this loop; if the thread ends any other way, the robot's
        liveliness token is withdrawn, so the planner sees the robot gone instead of a silent one."""
        try:
            self._serve()
        finally:
            if not self.shutdown.is_set():
                log.critical("%s: worker thread ended unexpectedly; withdrawing its liveliness token", self.robot_id)
                with contextlib.suppress(Exception):
                    self.token.undeclare()

    def _serve(self) -> None:
        period = 1.0 / self.settings.sim_idle_state_hz
        next_idle = time.monotonic()
        while not self.shutdown.is_set():
            try:
                payload, self._requeue = self._requeue, None
                if payload is None:
                    payload = self.plans.get(timeout=max(0.0, min(period, next_idle - time.monotonic())))
            except queue.Empty:
                if time.monotonic() >= next_idle:
                    self._guarded(self._idle_state)
                    next_idle = time.monotonic() + period
                continue
            self.preempt.clear()
            self.busy.set()
            try:
                self._guarded(self._handle_payload, payload)
            finally:
                self.busy.clear()
            next_idle = time.monotonic() + period

    def _guarded(self, fn: Any, *args: Any) -> None:
        """Run ``fn``; log any exception, and report a crashed plan as an error event (itself guarded)."""
        try:
            fn(*args)
        except Exception as exc:  # a bug or a hostile message must not kill the robot
            log.exception("%s: %s crashed", self.robot_id, getattr(fn, "__name__", "task"))
            if fn == self._handle_payload:
                with contextlib.suppress(Exception):
                    self._error(self._peek_id(args[0]), None, f"internal error: {type(exc).__name__}")

    def _handle_payload(self, payload: bytes | int) -> None:
        self._signing = None
        if isinstance(payload, int):
            self._error("", None, f"invalid plan message: payload of {payload} bytes is over the limit of "
                                  f"{self.settings.sim_max_payload_bytes} bytes")
            return
        try:
            check_json(payload, self.settings.sim_max_payload_bytes, self.settings.sim_max_json_depth)
        except JsonGuardError as exc:
            self._error("", None, f"invalid plan message: {exc.detail}")
            return
        self.handle(payload)

    def _peek_id(self, payload: bytes | int) -> str:
        """The execution id of a payload if it can be read safely, else ""."""
        if isinstance(payload, int):
            return ""
        try:
            check_json(payload, self.settings.sim_max_payload_bytes, self.settings.sim_max_json_depth)
            obj = json.loads(payload)
            eid = obj.get("execution_id", "") if isinstance(obj, dict) else ""
            return eid[:200] if isinstance(eid, str) else ""
        except Exception:
            return ""

    def _scene(self, tmap: TerrainMap, trials: int) -> Scene:
        key = (hashlib.sha1(tmap.heights.tobytes()).hexdigest(), tmap.shape, tmap.resolution, tmap.origin, trials)
        sc = self._scenes.get(key)
        if sc is None:
            sc = build_scene(tmap, trials)
            self._scenes[key] = sc
            while len(self._scenes) > 4:
                self._scenes.popitem(last=False)
        else:
            self._scenes.move_to_end(key)
        return sc

    def handle(self, payload: bytes) -> None:
        """Parse, validate and execute one plan message, publishing state and events."""
        try:
            msg = PlanMessage.model_validate_json(payload)
        except ValidationError as exc:
            errs = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()[:5])
            self._error(self._peek_id(payload), None, f"invalid plan message: {errs}")
            return
        if msg.event_key is not None:
            self._signing = (msg.execution_id, msg.event_key)
        if msg.robot_id != self.robot_id:
            self._error(msg.execution_id, msg.plan_id, f"plan is for robot {msg.robot_id!r}, not {self.robot_id!r}")
            return
        try:
            tmap = TerrainMap.from_json(msg.map, name=msg.map_id or "")
        except MapError as exc:
            self._error(msg.execution_id, msg.plan_id, f"invalid map: {exc.detail}")
            return
        try:
            policy = resolve_policy(msg.policy, self.settings.sim_policy)
        except PolicyError as exc:
            self._error(msg.execution_id, msg.plan_id, str(exc))
            return
        x0, x1, y0, y1 = tmap.extent
        wps = [(w.x, w.y, w.heading) for w in msg.waypoints]
        if not (x0 <= wps[0][0] < x1 and y0 <= wps[0][1] < y1):
            self._error(msg.execution_id, msg.plan_id, "the start waypoint lies outside the map")
            return
        over = {k: v for k, v in {"require_heading": msg.require_heading,
                                  "edge_timeout_base_s": msg.edge_timeout_base_s,
                                  "edge_timeout_per_m_s": msg.edge_timeout_per_m_s}.items() if v is not None}
        if msg.continues:
            self._error(msg.execution_id, msg.plan_id, "no held execution to continue (it ended or never started)")
            return
        cfg = ExecConfig.of(SERVICE, trials=msg.trials, start_offset_m=msg.start_offset_m, seed=msg.seed,
                            deviation_m=msg.deviation_m, **over)
        scene = self._scene(tmap, msg.trials)
        self._execute(msg, scene, wps, policy, cfg)

    def _execute(self, msg: PlanMessage, scene: Scene, wps: list, policy: Any, cfg: ExecConfig) -> None:
        rt = self.settings.sim_realtime
        every = self.settings.sim_state_every
        wall0 = time.monotonic()
        held: list[RobotEvent] = []
        steps = 0
        plan_id = msg.plan_id  # the plan being executed (a continuation brings its own)
        replan_on = list(msg.replan_on) if cfg.trials == 1 else []

        pace0: tuple[float, float] | None = None

        def on_step(s: StepInfo) -> None:
            nonlocal steps, pace0
            steps += 1
            self._last_q, self._last_v, self._last_tau = s.qpos[0], s.qvel[0], s.tau[0]
            if rt > 0:  # never ahead of wall clock × rt, measured from the first step (catches up after lags)
                if pace0 is None:
                    pace0 = (time.monotonic(), s.time_s)
                delay = pace0[0] + (s.time_s - pace0[1]) / rt - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            if steps % every == 0:
                self.publish_state(_state_from(self.robot_id, self.state_seq, msg.execution_id, "executing",
                                               s.time_s, s.qpos[0], s.qvel[0], s.tau[0], int(s.waypoint_index[0]),
                                               s.energy_j[0], s.energy_signed_j[0]))

        def on_event(e: ExecEvent) -> None:
            ev = RobotEvent(robot_id=self.robot_id, execution_id=msg.execution_id, plan_id=plan_id, kind=e.kind,
                            trial=e.trial, time_s=e.time_s, waypoint=e.waypoint,
                            edge=e.edge, reason=e.reason,
                            totals=Totals(**e.totals) if e.totals else None)
            if e.kind in ("finished", "fell", "timeout", "deviation", "cancelled"):
                ev.success = e.kind == "finished"
                if cfg.trials == 1:
                    held.append(ev)  # becomes the final event once the summary is known
                    return
            self.publish_event(ev)

        # closed loop: the robots start from a state kept across continuations (no recording, no edge log)
        data = start_data(scene, wps, cfg) if replan_on else None
        rrd = None if replan_on else self._recorder(msg, scene, wps)
        elog = None if replan_on else self._edge_logger(msg, scene, wps, cfg)
        while True:
            held.clear()
            pace0 = None
            res: ExecutionResult = execute_plan(
                scene, wps, policy, cfg, on_step=combine(on_step, rrd.on_step if rrd else None,
                                                         elog.on_step if elog else None),
                on_event=combine(rrd.on_event if rrd else None, elog.on_event if elog else None, on_event),
                should_stop=lambda: self.shutdown.is_set() or self.preempt.is_set(), data=data,
            )
            if data is None or not held or res.trials[0].status not in replan_on or res.cancelled:
                break
            nxt = self._hold(msg.execution_id, held[0], res, scene, data)
            if nxt is None:
                break
            plan_id, wps, replan_on = nxt.plan_id, [(w.x, w.y, w.heading) for w in nxt.waypoints], list(nxt.replan_on)
            cfg = dataclasses.replace(cfg, deviation_m=nxt.deviation_m)
        if elog is not None:
            try:  # the data flywheel must never cost an execution its final event
                elog.finish(res)
            except Exception:
                log.exception("%s: edge log of %s failed", self.robot_id, msg.execution_id)
        final = self._final_event(msg, res, held[0] if held else None, time.monotonic() - wall0)
        if rrd is not None:
            final.summary["recording"] = str(rrd.finish(res))
        self.publish_event(final)
        log.info("%s: execution %s %s (%d/%d trials ok, %.1f s sim)", self.robot_id, msg.execution_id,
                 final.kind, res.n_success, res.n_trials, res.sim_time_s)

    def _hold(self, execution_id: str, ev: RobotEvent, res: ExecutionResult, scene: Scene,
              data: Any) -> PlanMessage | None:
        """Publish trial 0's held terminal event ``ev`` (with the robot's pose) and wait, the robot's state kept, up
        to ``sim_replan_wait_s`` for the continuation of ``execution_id``. Returns it, or None (no continuation in
        time, shutdown, or another plan, which is served next)."""
        t0 = res.trials[0]
        ev.final, ev.held, ev.success = False, True, False
        ev.pose = [float(v) for v in robot_poses(scene, data)[0]]
        ev.edges = list(t0.edges)
        ev.totals = Totals(energy_j=t0.energy_j, energy_signed_j=t0.energy_signed_j, time_s=t0.time_s)
        self.publish_event(ev)
        ev.held = False  # if it becomes the final event
        deadline = time.monotonic() + self.settings.sim_replan_wait_s
        while not self.shutdown.is_set() and time.monotonic() < deadline:
            try:
                payload = self.plans.get(timeout=min(0.2, max(0.0, deadline - time.monotonic())))
            except queue.Empty:
                continue
            self.preempt.clear()
            nxt = self._continuation(payload, execution_id)
            if nxt is None:
                self._requeue = payload
                return None
            return nxt
        return None

    def _continuation(self, payload: bytes | int, execution_id: str) -> PlanMessage | None:
        """``payload`` as the continuation of ``execution_id`` (same id, ``continues``, this robot), or None."""
        if isinstance(payload, int):
            return None
        try:
            check_json(payload, self.settings.sim_max_payload_bytes, self.settings.sim_max_json_depth)
            msg = PlanMessage.model_validate_json(payload)
        except (JsonGuardError, ValidationError):
            return None
        ok = msg.continues and msg.execution_id == execution_id and msg.robot_id == self.robot_id
        return msg if ok else None

    def _recorder(self, msg: PlanMessage, scene: Scene, wps: list) -> Any:
        """A Rerun recorder for a ``record: true`` message (``<record dir>/<execution_id>.rrd``), else None."""
        if not msg.record:
            return None
        from .record import RrdRecorder

        return RrdRecorder(self.settings.record_dir() / f"{msg.execution_id or 'execution'}.rrd", scene.terrain,
                           np.asarray(wps, dtype=np.float64), recording_id=msg.execution_id or None)

    def _edge_logger(self, msg: PlanMessage, scene: Scene, wps: list, cfg: ExecConfig) -> Any:
        """With ``S3D_SIM_LOG_EDGES`` set: an ``s3d_shared.edgelog.EdgeLogger`` writing this execution's edges as
        cost data under that folder (world ``executions``), else None."""
        root = self.settings.log_edges_dir()
        if root is None:
            return None
        from s3d_shared.edgelog import EdgeLogger

        return EdgeLogger(root, scene.terrain, wps, cfg,
                          policy=msg.policy or self.settings.sim_policy, source="s3d_sim service",
                          name=msg.execution_id or None)

    def _final_event(self, msg: PlanMessage, res: ExecutionResult, held: RobotEvent | None,
                     wall_s: float) -> RobotEvent:
        """The one ``final: true`` event: trial 0's terminal event (one trial) or a closing ``finished`` /
        ``cancelled`` event, with trial 0's edges and totals and every trial's summary."""
        t0 = res.trials[0]
        final = held or RobotEvent(robot_id=self.robot_id, execution_id=msg.execution_id, plan_id=msg.plan_id,
                                   kind="cancelled" if res.cancelled else "finished", trial=None,
                                   time_s=res.sim_time_s)
        final.final = True
        final.success = res.success
        final.edges = list(t0.edges)
        final.totals = Totals(energy_j=t0.energy_j, energy_signed_j=t0.energy_signed_j, time_s=t0.time_s)
        final.summary = res.to_dict()
        final.summary["trials"] = [{k: v for k, v in vars(tr).items() if k != "edges"} for tr in res.trials]
        final.summary["wall_s"] = wall_s
        return final

    def close(self) -> None:
        """Undeclare the token, subscriber and publishers."""
        for obj in (self.token, self.sub, self.pub_state, self.pub_events):
            with contextlib.suppress(zenoh.ZError):  # already closed with the session
                obj.undeclare()


class SimService:
    """Owns the zenoh session and one ``RobotWorker`` per robot."""

    def __init__(self, settings: SimSettings, session: zenoh.Session | None = None) -> None:
        self.settings = settings
        self.shutdown = threading.Event()
        self._own_session = session is None
        self.session = session or open_session(settings.zenoh(), wait_s=settings.zenoh_open_wait_s)
        settled_stand()  # warm the cache before the workers start
        self.workers = [RobotWorker(rid, self.session, settings, self.shutdown) for rid in settings.robot_ids()]

    def start(self) -> None:
        """Start the worker threads."""
        for w in self.workers:
            w.start()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Cancel running executions, join the workers, undeclare everything, close the session we opened."""
        self.shutdown.set()
        for w in self.workers:
            w.join(timeout_s)
        for w in self.workers:
            w.close()
        if self._own_session:
            self.session.close()

    def serve_forever(self) -> None:
        """Run until SIGTERM / SIGINT, then ``stop()``."""
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.shutdown.set())
        self.start()
        print(f"sim ready: robots {','.join(self.settings.robot_ids())} (zenoh {self.settings.zenoh_mode}, "
              f"realtime {self.settings.sim_realtime or 'max'})", flush=True)
        while not self.shutdown.wait(0.2):
            pass
        self.stop()
        print("sim stopped", flush=True)
