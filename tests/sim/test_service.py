"""The sim service on real zenoh (127.0.0.1, multicast scouting off): plan in -> state and events out, liveliness,
malformed plans -> error events, preemption, SIGTERM shutdown of the real process."""

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from s3d_shared import maps
from s3d_shared.messages import PlanMessage, RobotEvent, RobotState
from s3d_shared.zenoh_io import (
    ALL_ALIVE,
    ALL_EVENTS,
    ALL_STATES,
    ZenohSettings,
    decode,
    event_tag,
    open_session,
    plan_key,
    put_json,
)
from s3d_sim.service import SimService
from s3d_sim.settings import SimSettings

from .zhelpers import wait_for

FLAT = maps.flat(4, 4, 0.1).to_json()


def _kind(sample: zenoh.Sample) -> str:
    return "PUT" if sample.kind == zenoh.SampleKind.PUT else "DELETE"


class Collector:
    def __init__(self, session: zenoh.Session) -> None:
        self.events: list[RobotEvent] = []
        self.states: list[RobotState] = []
        self.alive: list[tuple[str, str]] = []
        self.lock = threading.Lock()
        self._subs = [
            session.declare_subscriber(ALL_EVENTS, lambda s: self._add(self.events, decode(s, RobotEvent))),
            session.declare_subscriber(ALL_STATES, lambda s: self._add(self.states, decode(s, RobotState))),
            session.liveliness().declare_subscriber(
                ALL_ALIVE, lambda s: self._add(self.alive, (str(s.key_expr), _kind(s))), history=True),
        ]

    def _add(self, lst, item) -> None:
        with self.lock:
            lst.append(item)

    def final(self, execution_id: str) -> RobotEvent | None:
        with self.lock:
            return next((e for e in self.events if e.execution_id == execution_id and e.final), None)

    def of(self, execution_id: str) -> list[RobotEvent]:
        with self.lock:
            return [e for e in self.events if e.execution_id == execution_id]


def plan(execution_id: str, robot: str = "go1-0", **kw) -> PlanMessage:
    base = {"execution_id": execution_id, "plan_id": "p1", "robot_id": robot, "map": FLAT, "policy": "stand",
            "waypoints": [{"x": 1.0, "y": 2.0, "heading": 0.0}, {"x": 1.1, "y": 2.0, "heading": 0.0},
                          {"x": 2.6, "y": 2.0, "heading": 0.0}],
            "edge_timeout_base_s": 1.0, "edge_timeout_per_m_s": 0.0}
    base.update(kw)
    return PlanMessage.model_validate(base)


def test_plan_in_state_and_events_out(client, service):
    col = Collector(client)
    assert wait_for(lambda: len({k for k, _ in col.alive}) == 2)
    put_json(client, plan("e1"), plan_key("go1-0"))
    assert wait_for(lambda: col.final("e1") is not None)
    evs = col.of("e1")
    kinds = [e.kind for e in evs]
    assert kinds == ["started", "waypoint_reached", "waypoint_reached", "timeout"]
    fin = evs[-1]
    assert fin.final and fin.success is False and fin.robot_id == "go1-0" and fin.plan_id == "p1"
    assert [e.status for e in fin.edges] == ["reached", "timeout"]
    assert fin.edges[1].time_s == pytest.approx(1.0, abs=0.03)
    assert fin.summary["n_trials"] == 1 and fin.summary["success_rate"] == 0.0
    assert [e.seq for e in evs] == list(range(evs[0].seq, evs[0].seq + 4))
    assert wait_for(lambda: any(abs(s.sim_time_s - fin.time_s) < 1e-9 for s in col.states))  # the last state
    states = [s for s in col.states if s.execution_id == "e1"]
    assert len(states) >= 50  # 50 Hz over >= 1 s of sim time
    assert all(b.seq == a.seq + 1 for a, b in itertools.pairwise(states))
    assert states[-1].sim_time_s == pytest.approx(fin.time_s, abs=0.03)
    assert abs(states[-1].x - 1.0) < 0.1 and 0.2 < states[-1].z < 0.3 and len(states[-1].joint_tau) == 12
    # cumulative since the policy started = the edges + the (one-step) approach to waypoint 0
    assert fin.totals.energy_j <= states[-1].energy_j < fin.totals.energy_j + 0.1
    # each edge is charged the robot's cumulative energy (the 50 Hz state stream) between its waypoint events
    at = {round(s.sim_time_s, 6): s.energy_j for s in states}
    e_wp0, e_wp1 = at[round(evs[1].time_s, 6)], at[round(evs[2].time_s, 6)]
    assert fin.edges[0].energy_j == pytest.approx(e_wp1 - e_wp0, rel=1e-6)
    assert fin.edges[1].energy_j == pytest.approx(states[-1].energy_j - e_wp1, rel=1e-6)
    assert fin.totals.energy_j == pytest.approx(states[-1].energy_j - e_wp0, rel=1e-6) and e_wp0 > 0.0


def test_malformed_plans_give_error_events_and_the_robot_keeps_working(client, service):
    col = Collector(client)
    assert wait_for(lambda: len(col.alive) >= 2)
    client.put(plan_key("go1-1"), b"this is not json")
    client.put(plan_key("go1-1"), json.dumps({"execution_id": "bad1", "robot_id": "go1-1"}).encode())
    put_json(client, plan("bad2", robot="go1-1", map={"resolution": 0.1, "heights": [[0, 1], [2]]}),
             plan_key("go1-1"))
    put_json(client, plan("bad3", robot="go1-1", policy="/nonexistent/policy.npz"), plan_key("go1-1"))
    put_json(client, plan("bad4", robot="go1-1", waypoints=[{"x": 99.0, "y": 2.0}, {"x": 1.0, "y": 1.0}]),
             plan_key("go1-1"))
    put_json(client, plan("good", robot="go1-1"), plan_key("go1-1"))
    assert wait_for(lambda: col.final("good") is not None)
    errors = [e for e in col.events if e.kind == "error"]
    assert [e.execution_id for e in errors] == ["", "bad1", "bad2", "bad3", "bad4"]
    assert all(e.final and e.success is False and e.message for e in errors)
    assert "waypoints" in errors[1].message and "map" in errors[2].message
    assert "policy" in errors[3].message and "outside" in errors[4].message
    assert col.final("good").kind == "timeout"


def test_new_plan_preempts_running_one(client, service):
    col = Collector(client)
    assert wait_for(lambda: len(col.alive) >= 2)
    put_json(client, plan("long", edge_timeout_base_s=500.0), plan_key("go1-0"))
    assert wait_for(lambda: any(s.execution_id == "long" for s in col.states))
    put_json(client, plan("next"), plan_key("go1-0"))
    assert wait_for(lambda: col.final("next") is not None)
    assert col.final("long").kind == "cancelled" and col.final("long").success is False


def test_several_trials_end_with_one_summary_event(client, service):
    col = Collector(client)
    assert wait_for(lambda: len(col.alive) >= 2)
    put_json(client, plan("k3", trials=3, start_offset_m=0.3), plan_key("go1-0"))
    assert wait_for(lambda: col.final("k3") is not None)
    evs = col.of("k3")
    assert sorted(e.trial for e in evs if e.kind == "started") == [0, 1, 2]
    fin = col.final("k3")
    assert fin.trial is None and fin.kind == "finished" and fin.success is False
    assert fin.summary["n_trials"] == 3 and len(fin.summary["trials"]) == 3
    assert sum(1 for e in evs if e.final) == 1


def test_process_serves_and_shuts_down_on_sigterm(client, endpoint):
    col = Collector(client)
    env = dict(os.environ, S3D_ZENOH_MODE="peer", S3D_ZENOH_CONNECT=endpoint, S3D_SIM_POLICY="stand")
    proc = subprocess.Popen([sys.executable, "-m", "s3d_sim", "serve", "--robots", "1"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_for(lambda: ("s3d/robots/go1-0/alive", "PUT") in col.alive, timeout_s=30)
        put_json(client, plan("proc"), plan_key("go1-0"))
        assert wait_for(lambda: col.final("proc") is not None, timeout_s=30)
        assert wait_for(lambda: any(s.status == "idle" and s.robot_id == "go1-0" for s in col.states[-5:]))
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
        assert wait_for(lambda: ("s3d/robots/go1-0/alive", "DELETE") in col.alive)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "sim ready" in proc.stdout.read()


def test_liveliness_disappears_on_stop(client, endpoint):
    col = Collector(client)
    svc = SimService(SimSettings(sim_robots=2, sim_robot_prefix="dog", zenoh_connect=endpoint, sim_policy="stand"))
    svc.start()
    assert wait_for(lambda: {k for k, v in col.alive if v == "PUT"} == {"s3d/robots/dog-0/alive",
                                                                         "s3d/robots/dog-1/alive"})
    svc.stop()
    assert wait_for(lambda: {k for k, v in col.alive if v == "DELETE"} == {"s3d/robots/dog-0/alive",
                                                                            "s3d/robots/dog-1/alive"})


def test_process_waits_for_a_late_endpoint(endpoint):
    """The sim starts before the zenoh endpoint it connects to (a router still starting) and joins once it is up."""
    env = dict(os.environ, S3D_ZENOH_MODE="peer", S3D_ZENOH_CONNECT=endpoint, S3D_SIM_POLICY="stand",
               S3D_ZENOH_OPEN_WAIT_S="30")
    proc = subprocess.Popen([sys.executable, "-m", "s3d_sim", "serve"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(2.0)
        assert proc.poll() is None
        late = open_session(ZenohSettings(mode="peer", listen=[endpoint]))
        try:
            col = Collector(late)
            assert wait_for(lambda: ("s3d/robots/go1-0/alive", "PUT") in col.alive, timeout_s=30)
        finally:
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=20) == 0
            late.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_events_are_signed_with_the_plans_event_key(client, service):
    """Every event of a plan that carries an ``event_key`` has ``event_tag(key, payload)`` as its attachment (its
    final event, and the error event of a plan refused after parsing); a plan without one gets unsigned events."""
    seen: list[tuple[RobotEvent, bytes, bytes | None]] = []
    lock = threading.Lock()

    def on(s: zenoh.Sample) -> None:
        with lock:
            seen.append((decode(s, RobotEvent), s.payload.to_bytes(),
                         s.attachment.to_bytes() if s.attachment is not None else None))

    sub = client.declare_subscriber(ALL_EVENTS, on)
    try:
        assert wait_for(lambda: len(list(client.liveliness().get(ALL_ALIVE, timeout=1.0))) == 2, 30)
        key = "ab" * 16
        put_json(client, plan("signed", event_key=key), plan_key("go1-0"))
        put_json(client, plan("signed-bad", robot="go1-1", event_key=key, policy="nope"), plan_key("go1-1"))
        put_json(client, plan("plain", robot="go1-1"), plan_key("go1-1"))
        done = lambda eid: any(e.execution_id == eid and e.final for e, _, _ in list(seen))  # noqa: E731
        assert wait_for(lambda: all(done(x) for x in ("signed", "signed-bad", "plain")), 60)
    finally:
        sub.undeclare()
    with lock:
        mine = [(e, p, a) for e, p, a in seen if e.execution_id in ("signed", "signed-bad")]
        plain = [a for e, _, a in seen if e.execution_id == "plain"]
    assert len(mine) >= 3 and any(e.kind == "error" for e, _, _ in mine)
    assert all(a == event_tag(key, p) for _, p, a in mine)
    assert plain and all(a is None for a in plain)
