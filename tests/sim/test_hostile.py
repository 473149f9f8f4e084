"""Hostile plan messages on real zenoh (127.0.0.1, multicast off): every one gets an error event, none stops the
robot, and a normal execution succeeds afterwards. A worker that ends anyway withdraws its liveliness token."""

from __future__ import annotations

import json
import random
import threading

import pytest
import zenoh

from s3d_shared import maps
from s3d_shared.jsonguard import JsonGuardError, check_json, json_depth
from s3d_shared.messages import RobotEvent
from s3d_shared.zenoh_io import ALL_ALIVE, ALL_EVENTS, decode, plan_key
from s3d_sim.service import SimService
from s3d_sim.settings import SimSettings

from .zhelpers import wait_for

FLAT = maps.flat(4, 4, 0.1).to_json()
GOOD = {"schema": "s3d.plan/1", "execution_id": "good", "plan_id": "p", "robot_id": "go1-0", "map": FLAT,
        "policy": "stand", "waypoints": [{"x": 1.0, "y": 2.0, "heading": 0.0}, {"x": 1.1, "y": 2.0, "heading": 0.0}],
        "edge_timeout_base_s": 1.0, "edge_timeout_per_m_s": 0.0}


def _with(**kw) -> bytes:
    return json.dumps({**GOOD, **kw}, allow_nan=True).encode()


def hostile_payloads() -> list[tuple[str, bytes]]:
    rng = random.Random(0)
    return [
        ("random bytes", bytes(rng.randrange(256) for _ in range(2048))),
        ("depth bomb (2 KB, 1000 deep)", b"[" * 1000 + b"]" * 1000),
        ("depth bomb object", b'{"execution_id": "x", "a": ' + b'{"a": ' * 900 + b"1" + b"}" * 901),
        ("huge array over the size cap", b"[" + b"0," * 40_000 + b"0]"),
        ("NaN heading", _with(execution_id="nan", waypoints=[{"x": 1.0, "y": 2.0, "heading": float("nan")},
                                                              {"x": 1.1, "y": 2.0}])),
        ("Infinity coordinate", _with(execution_id="inf", waypoints=[{"x": 1e999, "y": 2.0}, {"x": 1.1, "y": 2.0}])),
        ("string for a number", _with(execution_id="str", trials="1")),
        ("bool for a number", _with(execution_id="bool", seed=False)),
        ("negative seed", _with(execution_id="seed", seed=-1)),
        ("wrong schema", json.dumps({"hello": "world"}).encode()),
        ("a JSON list", b"[1, 2, 3]"),
        ("host path as policy", _with(execution_id="path", policy="/etc/passwd")),
        ("empty", b""),
    ]


@pytest.fixture
def service(client, endpoint):
    settings = SimSettings(sim_robots=1, zenoh_mode="peer", zenoh_connect=endpoint, sim_policy="stand",
                           sim_max_payload_bytes=64 * 1024)
    svc = SimService(settings)
    svc.start()
    yield svc
    svc.stop()


def test_guard_on_raw_bytes():
    assert json_depth(b'{"a": [[1, 2], {"b": "[[[["}]}') == 3
    assert json_depth(b'"\\"[[["') == 0
    with pytest.raises(JsonGuardError) as e:
        check_json(b"[" * 40 + b"]" * 40, 10_000, 32)
    assert e.value.code == "too_deep"
    with pytest.raises(JsonGuardError) as e:
        check_json(b"0" * 101, 100)
    assert e.value.code == "too_large"
    check_json(json.dumps(GOOD).encode(), 1_000_000)  # a real plan passes


def test_hostile_messages_then_a_normal_execution(client, service):
    events: list[RobotEvent] = []
    lock = threading.Lock()

    def add(s):
        with lock:
            events.append(decode(s, RobotEvent))

    sub = client.declare_subscriber(ALL_EVENTS, add)
    alive: list[str] = []
    asub = client.liveliness().declare_subscriber(ALL_ALIVE, lambda s: alive.append(str(s.kind)), history=True)
    assert wait_for(lambda: alive)
    # a fresh session can see the robot's liveliness before it knows the robot's plan subscriber, and zenoh drops
    # puts that match no known subscriber: wait for the match. BLOCK as the planner's plan puts: with zenoh's DROP
    # default the messages queued behind the 80 KB one were dropped (1 run in 3)
    pub = client.declare_publisher(plan_key("go1-0"), congestion_control=zenoh.CongestionControl.BLOCK)
    assert wait_for(lambda: pub.matching_status.matching)
    cases = hostile_payloads()
    for _name, payload in cases:
        pub.put(payload)
    assert wait_for(lambda: len([e for e in events if e.kind == "error"]) >= len(cases), timeout_s=20)
    errors = [e for e in events if e.kind == "error"]
    assert len(errors) == len(cases), [e.message for e in errors]
    assert all(e.final and e.success is False and e.message for e in errors)
    msgs = " | ".join(e.message for e in errors)
    assert "deeper than" in msgs and "over the limit" in msgs
    assert all("Traceback" not in e.message and "object at 0x" not in e.message for e in errors)
    assert not any("/etc/passwd" in e.message for e in errors)
    # the robot still works
    client.put(plan_key("go1-0"), _with())
    assert wait_for(lambda: any(e.execution_id == "good" and e.final for e in events), timeout_s=20)
    fin = next(e for e in events if e.execution_id == "good" and e.final)
    assert fin.kind == "finished" and fin.success is True and [x.status for x in fin.edges] == ["reached"]
    assert all(w.is_alive() for w in service.workers)
    sub.undeclare()
    asub.undeclare()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_dead_worker_withdraws_its_token(client, endpoint):
    """Fault injection: the worker's serve loop raises a BaseException (what no handler catches); the token goes."""
    svc = SimService(SimSettings(sim_robots=1, zenoh_mode="peer", zenoh_connect=endpoint, sim_policy="stand"))
    kinds: list[str] = []
    asub = client.liveliness().declare_subscriber(ALL_ALIVE, lambda s: kinds.append(str(s.kind)), history=True)

    class Boom(BaseException):
        pass

    w = svc.workers[0]

    def serve():
        raise Boom

    w._serve = serve  # the fault: the loop itself dies
    w.start()
    w.join(5)
    try:
        assert not w.is_alive()
        assert wait_for(lambda: any("DELETE" in k for k in kinds), timeout_s=5), kinds
    finally:
        asub.undeclare()
        svc.stop()
