"""Relay the robots' zenoh state and event streams to web clients (the live view, docs/architecture.md §3.3).

``StateRelay`` subscribes once to ``s3d/robots/*/state`` and ``s3d/robots/*/events`` on the planner's zenoh
session. From zenoh's callback threads it keeps each robot's latest pose (a compact ``RobotState``: no joints) and
the last ``MAX_EVENTS`` events (their ``summary`` and per-edge lists left out), and wakes every listening client.
``sse_stream`` turns that into Server-Sent Events for one client: an ``hello`` with every robot's latest pose,
then ``state`` (at most one per robot per ``min_interval_s``: the sim may publish at 50 Hz of sim time, faster
than real time) and ``event`` messages as they come, and a ``: ping`` comment after ``heartbeat_s`` of silence.
Malformed samples (not the schema, a robot id other than the key's, a non-finite number, a string over
``MAX_TEXT``) are dropped: a forged payload cannot break the relay or a client; at most ``MAX_ROBOTS`` robots.
Events are relayed only when ``authentic`` (the execution manager's signature check: the event is signed with the
key of an execution this planner sent) says so, so a forged event never reaches a view either.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from typing import Any

import zenoh

from s3d_shared.messages import RobotEvent, RobotState
from s3d_shared.zenoh_io import ALL_EVENTS, ALL_STATES, decode, robot_id_from_key

log = logging.getLogger("s3d.planner.relay")
MAX_EVENTS = 256
MAX_ROBOTS = 256
MAX_TEXT = 1000
#: The fields of ``RobotState`` a view needs (the joints are 36 numbers it does not draw).
STATE_FIELDS = ("robot_id", "seq", "execution_id", "status", "sim_time_s", "stamp", "x", "y", "z", "roll", "pitch",
                "yaw", "waypoint_index", "energy_j")
EVENT_FIELDS = ("robot_id", "execution_id", "plan_id", "kind", "final", "seq", "trial", "time_s", "stamp",
                "waypoint", "edge", "success", "reason", "message")


class Listener:
    """One client's wake-up flag, set from zenoh's threads onto the client's event loop."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.flag = asyncio.Event()

    def notify(self) -> None:
        try:
            self.loop.call_soon_threadsafe(self.flag.set)
        except RuntimeError:  # the loop is closed: the client is gone
            pass


class StateRelay:
    """See the module docstring. ``session``: an open zenoh session (the planner's, shared with executions)."""

    def __init__(self, session: zenoh.Session,
                 authentic: Callable[[str, bytes, bytes], bool] | None = None) -> None:
        """``authentic(execution_id, payload, tag)``: whether an event is its execution's sim's (None: all are)."""
        self._authentic = authentic
        self._lock = threading.Lock()
        self._latest: dict[str, dict[str, Any]] = {}
        self._version: dict[str, int] = {}
        self._tick = 0
        self._events: deque[tuple[int, dict[str, Any]]] = deque(maxlen=MAX_EVENTS)
        self._event_no = 0
        self._listeners: set[Listener] = set()
        self._subs = [session.declare_subscriber(ALL_STATES, self._on_state),
                      session.declare_subscriber(ALL_EVENTS, self._on_event)]

    def close(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # the session closed first
                pass
        self._subs = []

    # ---- zenoh callback threads ----
    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            st = decode(sample, RobotState)
            if st.robot_id != robot_id_from_key(str(sample.key_expr)):
                return
        except Exception:
            return
        d = st.model_dump(include=set(STATE_FIELDS))
        d["received"] = time.time()
        if not _sendable(d):
            return
        with self._lock:
            if st.robot_id not in self._latest and len(self._latest) >= MAX_ROBOTS:
                return
            self._tick += 1
            self._latest[st.robot_id] = d
            self._version[st.robot_id] = self._tick
            listeners = list(self._listeners)
        for li in listeners:
            li.notify()

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            ev = decode(sample, RobotEvent)
            if ev.robot_id != robot_id_from_key(str(sample.key_expr)):
                return
            tag = sample.attachment.to_bytes() if sample.attachment is not None else b""
            if self._authentic is not None and not self._authentic(ev.execution_id, sample.payload.to_bytes(), tag):
                return
        except Exception:
            return
        d = ev.model_dump(mode="json", include=set(EVENT_FIELDS))
        if not _sendable(d):
            return
        with self._lock:
            self._event_no += 1
            self._events.append((self._event_no, d))
            listeners = list(self._listeners)
        for li in listeners:
            li.notify()

    # ---- clients ----
    def robots(self) -> list[dict[str, Any]]:
        """Every robot's latest pose, by robot id."""
        with self._lock:
            return [dict(self._latest[k]) for k in sorted(self._latest)]

    def listen(self) -> Listener:
        li = Listener(asyncio.get_running_loop())
        with self._lock:
            self._listeners.add(li)
        return li

    def unlisten(self, li: Listener) -> None:
        with self._lock:
            self._listeners.discard(li)

    def cursor(self) -> tuple[dict[str, int], int]:
        """What a new client has already seen: every robot's current version, the last event number."""
        with self._lock:
            return dict(self._version), self._event_no

    def since(self, seen: dict[str, int], last_event: int) -> tuple[list[dict[str, Any]], list[dict[str, Any]], int]:
        """States newer than ``seen`` (updated in place), events after ``last_event``, and the new last event."""
        with self._lock:
            states = [dict(self._latest[r]) for r, v in self._version.items() if v > seen.get(r, 0)]
            seen.update(self._version)
            events = [d for n, d in self._events if n > last_event]
            return states, events, self._event_no

    @property
    def listeners(self) -> int:
        with self._lock:
            return len(self._listeners)


def _sendable(d: dict[str, Any]) -> bool:
    """Finite numbers only (JSON has no NaN), and no string field over ``MAX_TEXT`` characters."""
    if any(isinstance(v, str) and len(v) > MAX_TEXT for v in d.values()):
        return False
    try:
        json.dumps(d, allow_nan=False)
    except ValueError:
        return False
    return True


def sse(event: str, data: Any) -> str:
    """One Server-Sent Events message (JSON on one line)."""
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'), allow_nan=False)}\n\n"


async def sse_stream(relay: StateRelay, min_interval_s: float = 0.05, heartbeat_s: float = 15.0) -> AsyncIterator[str]:
    """The event stream of one client, until it is cancelled (the response ends it when the client goes)."""
    li = relay.listen()
    try:
        seen, last_event = relay.cursor()
        yield "retry: 2000\n\n"
        yield sse("hello", {"robots": relay.robots(), "min_interval_s": min_interval_s})
        while True:
            try:
                await asyncio.wait_for(li.flag.wait(), heartbeat_s)
            except TimeoutError:
                yield ": ping\n\n"
                continue
            li.flag.clear()
            states, events, last_event = relay.since(seen, last_event)
            for e in events:
                yield sse("event", e)
            for s in states:
                yield sse("state", s)
            await asyncio.sleep(min_interval_s)
    finally:
        relay.unlisten(li)
