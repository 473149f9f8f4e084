"""Integration over real HTTP (uvicorn) and real zenoh (127.0.0.1, multicast scouting off).

1. A SUCCESSFUL execution: a short flat plan from ``POST /v1/plans`` executed by the sim (real MuJoCo) with the
   committed policy (``models/policy/policy.npz``); the planner follows the sim's events to ``succeeded``.
2. The planner's zenoh side against a scripted robot (a zenoh peer in this process with its own liveliness token
   and plan subscriber): the plan message it receives, malformed and unknown events ignored, per-waypoint
   progress streamed into ``GET /v1/executions/{id}`` before the end, and the final ``error`` / ``fell`` /
   ``finished`` events mapped to the execution's status.
"""

import json
import math
import queue
import time

import httpx
import pytest

from s3d_shared.messages import EdgeRecord, PlanMessage, RobotEvent, Totals
from s3d_shared.zenoh_io import ZenohSettings, alive_key, events_key, open_session, plan_key, put_json
from tests.helpers import free_port, peer_env, planner_server, sim_process, wait_for
from tests.integration.test_state_relay import Reader

FAKE = "fake-0"


@pytest.fixture(scope="module")
def stack():
    zport = free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    env = peer_env(endpoint)
    with planner_server(env) as url:
        with sim_process(endpoint, "default") as sim:
            yield url, endpoint, sim


def flat_plan(c: httpx.Client, **kw) -> dict:
    body = {"map_id": "flat", "start": {"x": 1.0, "y": 1.0, "heading": 0.0}, "goal": {"x": 3.0, "y": 1.0},
            "samples": 100, "cost_model": "analytical", **kw}
    r = c.post("/v1/plans", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def start_execution(c: httpx.Client, pid: str, body: dict, sim=None, wait_s: float = 60.0) -> httpx.Response:
    """POST the execution, retrying robot_unavailable while the robot's liveliness token propagates."""
    deadline = time.monotonic() + wait_s
    while True:
        r = c.post(f"/v1/plans/{pid}/executions", json=body)
        if r.status_code == 202 or time.monotonic() > deadline:
            return r
        assert r.json()["code"] == "robot_unavailable", r.text
        if sim is not None:
            assert sim.poll() is None, sim.stdout.read()
        time.sleep(0.3)


def wait_status(c: httpx.Client, eid: str, pred, timeout_s: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        got = c.get(f"/v1/executions/{eid}").json()
        if pred(got) or time.monotonic() > deadline:
            return got
        time.sleep(0.1)


def test_committed_policy_execution_succeeds(stack):
    url, _, sim = stack
    with httpx.Client(base_url=url, timeout=60.0) as c:
        p = flat_plan(c)
        n_edges = len(p["waypoints"]) - 1
        r = start_execution(c, p["plan_id"], {"robot_id": "go1-0", "policy": "default"}, sim)
        assert r.status_code == 202, r.text
        got = wait_status(c, r.json()["execution_id"], lambda g: g["status"] not in ("pending", "running"), 120.0)
    assert got["status"] == "succeeded", got
    assert got["outcome"] == "finished" and got["message"] == ""
    assert [e["status"] for e in got["edges"]] == ["reached"] * n_edges
    assert all(e["success"] and e["energy_j"] > 0.0 and e["time_s"] > 0.0 for e in got["edges"])
    assert got["waypoints_reached"] == n_edges
    wps = p["waypoints"]
    length = sum(math.hypot(b["x"] - a["x"], b["y"] - a["y"]) for a, b in zip(wps, wps[1:]))
    # 2 m at the policy's walking pace (well under its 1.5 m/s over-speed limit, within the 3 s + 2 s/m timeout)
    assert length / 2.5 < got["totals"]["time_s"] < 3.0 + 2.0 * length
    assert got["totals"]["energy_j"] > 10.0
    assert got["summary"]["n_trials"] == 1 and got["summary"]["success_rate"] == 1.0
    assert got["events"] >= 2 + n_edges  # started, waypoint 0 and every waypoint, finished


# ---- the planner's zenoh side against a scripted robot -----------------------------------------------------------
class FakeRobot:
    """A robot without a sim: a liveliness token, the plans it receives, and events it is told to publish."""

    def __init__(self, endpoint: str, robot_id: str = FAKE) -> None:
        self.robot_id = robot_id
        self.session = open_session(ZenohSettings(mode="peer", connect=[endpoint]), wait_s=10.0)
        self.plans: queue.Queue[bytes] = queue.Queue()
        self.sub = self.session.declare_subscriber(plan_key(robot_id),
                                                   lambda s: self.plans.put(s.payload.to_bytes()))
        self.token = self.session.liveliness().declare_token(alive_key(robot_id))
        self.seq = 0
        self.keys: dict[str, str | None] = {}  # execution id -> the event_key its plan message carried

    def event(self, execution_id: str, kind: str, sign: bool = True, **kw) -> None:
        """Publish an event, signed like the sim signs it with the plan's ``event_key`` (``sign=False``: forged)."""
        ev = RobotEvent(robot_id=self.robot_id, execution_id=execution_id, kind=kind, seq=self.seq, **kw)
        self.seq += 1
        put_json(self.session, ev, events_key(self.robot_id), sign_with=self.keys.get(execution_id) if sign else None)

    def raw(self, payload: bytes) -> None:
        self.session.put(events_key(self.robot_id), payload)

    def close(self) -> None:
        self.token.undeclare()
        self.sub.undeclare()
        self.session.close()


@pytest.fixture(scope="module")
def fake(stack):
    _, endpoint, _ = stack
    robot = FakeRobot(endpoint)
    yield robot
    robot.close()


def _edge(i: int, ok: bool = True, status: str = "reached") -> EdgeRecord:
    return EdgeRecord(edge=i, success=ok, status=status, energy_j=40.0 + i, energy_signed_j=10.0, time_s=1.5)


def _accept(c: httpx.Client, fake: FakeRobot, **req) -> tuple[dict, dict, PlanMessage]:
    p = flat_plan(c, goal={"x": 4.5, "y": 1.0})
    # the scripted robot leaves some executions running: each test's plan preempts the one before
    r = start_execution(c, p["plan_id"], {"robot_id": FAKE, "preempt": True, **req})
    assert r.status_code == 202, r.text
    msg = PlanMessage.model_validate_json(fake.plans.get(timeout=10))
    fake.keys[msg.execution_id] = msg.event_key
    return p, r.json(), msg


def test_the_robot_receives_the_plan_it_was_sent(stack, fake):
    url, _, _ = stack
    with httpx.Client(base_url=url, timeout=60.0) as c:
        p, ex, msg = _accept(c, fake, policy="stand", trials=3, start_offset_m=0.2, seed=7)
        flat_map = c.get("/v1/maps/flat").json()
    assert ex["status"] == "pending" and ex["robot_id"] == FAKE and ex["plan_id"] == p["plan_id"]
    assert ex["predicted_totals"] == pytest.approx(p["totals"])
    assert msg.execution_id == ex["execution_id"] and msg.plan_id == p["plan_id"] and msg.robot_id == FAKE
    assert [(w.x, w.y, w.heading) for w in msg.waypoints] == [(w["x"], w["y"], w["heading"]) for w in p["waypoints"]]
    assert (msg.policy, msg.trials, msg.start_offset_m, msg.seed) == ("stand", 3, 0.2, 7)
    assert msg.map["heights"] == flat_map["heights"] and msg.map["resolution"] == flat_map["resolution"]
    assert msg.event_key is not None and len(msg.event_key) == 32  # a fresh secret per execution, never served
    assert msg.event_key not in json.dumps(ex)


def test_progress_is_streamed_and_bad_events_are_ignored(stack, fake):
    url, _, _ = stack
    with httpx.Client(base_url=url, timeout=60.0) as c:
        p, ex, _ = _accept(c, fake)
        eid = ex["execution_id"]
        n_edges = len(p["waypoints"]) - 1
        assert n_edges >= 2
        # noise the planner must survive without changing the record
        fake.raw(b"not json at all")
        fake.raw(json.dumps({"schema": "s3d.event/1", "robot_id": FAKE, "execution_id": eid,
                             "kind": "exploded"}).encode())  # unknown kind
        fake.event("exec-unknown", "finished", final=True, success=True)  # someone else's execution
        fake.event(eid, "fell", final=True, success=False, sign=False)  # forged: no signature
        fake.keys[eid], key = "0" * 32, fake.keys[eid]
        fake.event(eid, "fell", final=True, success=False)  # forged: signed with the wrong key
        fake.keys[eid] = key
        time.sleep(0.5)
        got = c.get(f"/v1/executions/{eid}").json()
        assert got["status"] == "pending" and got["events"] == 0 and got["edges"] == []
        # the planner still listens: a real event after the noise is counted
        fake.event(eid, "started", trial=0, waypoint=0)
        got = wait_status(c, eid, lambda g: g["events"] == 1)
        assert got["status"] == "running" and got["waypoints_reached"] == 0
        fake.event(eid, "waypoint_reached", trial=0, waypoint=0)  # the start: no edge yet
        fake.event(eid, "waypoint_reached", trial=0, waypoint=1, edge=_edge(0))
        fake.event(eid, "waypoint_reached", trial=1, waypoint=1, edge=_edge(0))  # another trial: no progress
        got = wait_status(c, eid, lambda g: g["events"] == 4)
        assert got["status"] == "running" and got["waypoints_reached"] == 1
        assert [e["edge"] for e in got["edges"]] == [0] and got["edges"][0]["energy_j"] == 40.0
        fake.event(eid, "waypoint_reached", trial=0, waypoint=2, edge=_edge(1))
        got = wait_status(c, eid, lambda g: g["waypoints_reached"] == 2)
        assert got["status"] == "running" and [e["edge"] for e in got["edges"]] == [0, 1]
        edges = [_edge(i) for i in range(n_edges)]
        fake.event(eid, "finished", trial=0, final=True, success=True, edges=edges,
                   totals=Totals(energy_j=sum(e.energy_j for e in edges), energy_signed_j=10.0 * n_edges,
                                 time_s=1.5 * n_edges), summary={"n_trials": 1, "success_rate": 1.0})
        got = wait_status(c, eid, lambda g: g["status"] not in ("pending", "running"))
    assert got["status"] == "succeeded" and got["outcome"] == "finished"
    assert [e["edge"] for e in got["edges"]] == list(range(n_edges))  # the final event's edges replace the stream
    assert got["totals"]["time_s"] == pytest.approx(1.5 * n_edges)
    assert got["summary"] == {"n_trials": 1, "success_rate": 1.0}


def test_a_final_error_event_ends_the_execution_as_error(stack, fake):
    url, _, _ = stack
    with httpx.Client(base_url=url, timeout=60.0) as c:
        _, ex, _ = _accept(c, fake)
        eid = ex["execution_id"]
        fake.event(eid, "error", trial=None, final=True, success=False, message="invalid map: ragged rows")
        got = wait_status(c, eid, lambda g: g["status"] not in ("pending", "running"))
        assert got["status"] == "error" and got["outcome"] == "error"
        assert got["message"] == "invalid map: ragged rows" and got["totals"] is None


def test_a_fall_ends_the_execution_as_failed(stack, fake):
    url, _, _ = stack
    with httpx.Client(base_url=url, timeout=60.0) as c:
        _, ex, _ = _accept(c, fake)
        eid = ex["execution_id"]
        fake.event(eid, "started", trial=0)
        fake.event(eid, "fell", trial=0, final=True, success=False, reason="roll", waypoint=1,
                   edges=[_edge(0, False, "fell")], totals=Totals(energy_j=40.0, time_s=1.5))
        got = wait_status(c, eid, lambda g: g["status"] not in ("pending", "running"))
    assert got["status"] == "failed" and got["outcome"] == "fell" and got["message"] == "roll"
    assert got["edges"] == [{**_edge(0, False, "fell").model_dump()}]
    assert got["totals"]["energy_j"] == 40.0 and got["waypoints_reached"] == 0


def test_the_live_view_relays_only_signed_events(stack, fake):
    """The relay (``GET /v1/robots/stream``) forwards an execution's events signed with its key, including the
    final one after the record ended, and drops unsigned and wrongly signed ones."""
    url, _, _ = stack
    reader = Reader(url)
    try:
        assert wait_for(lambda: reader.of("hello"), 10), reader.messages
        with httpx.Client(base_url=url, timeout=60.0) as c:
            _, ex, _ = _accept(c, fake)
            eid = ex["execution_id"]
            fake.event(eid, "waypoint_reached", trial=0, waypoint=7, sign=False)  # forged: no signature
            fake.keys[eid], key = "0" * 32, fake.keys[eid]
            fake.event(eid, "waypoint_reached", trial=0, waypoint=8)  # forged: the wrong key
            fake.keys[eid] = key
            fake.event(eid, "started", trial=0, waypoint=0)
            fake.event(eid, "finished", trial=0, final=True, success=True, edges=[], summary={"big": "x" * 5000},
                       totals=Totals(energy_j=0.0, energy_signed_j=0.0, time_s=0.0))
            wait_status(c, eid, lambda g: g["status"] not in ("pending", "running"))
        assert wait_for(lambda: any(e["kind"] == "finished" and e["execution_id"] == eid
                                    for e in reader.of("event")), 10), reader.of("event")
        mine = [(e["kind"], e.get("waypoint")) for e in reader.of("event") if e["execution_id"] == eid]
        assert mine == [("started", 0), ("finished", None)]
        assert all("summary" not in e and "edges" not in e for e in reader.of("event"))  # compact for a view
    finally:
        reader.close()
