"""Nothing lost on restart, and only the robot's own sim moves an execution: a real planner process (uvicorn,
SQLite under ``S3D_DATA_DIR``) with a real sim (MuJoCo, the scripted ``trot`` walker in real time) over a zenoh
router in this process.

1. A map, a plan and a finished execution that answered 200 answer 200 with the same content after the planner
   is killed (SIGKILL) and started again on the same data directory; the execution that was running is
   ``error`` / ``interrupted``; the restored plan executes, and the sim's late final event of the interrupted run
   is ignored.
2. Forged events on the events key (unsigned, wrongly signed, a captured signed event put again) change neither a
   running nor a finished execution; ``/health`` counts them.
"""

from __future__ import annotations

import os
import threading
import time

import httpx
import pytest
import zenoh

from s3d_shared.messages import EdgeRecord, RobotEvent, Totals
from s3d_shared.zenoh_io import ALL_EVENTS, ZenohSettings, event_tag, events_key, open_session, put_json
from tests.helpers import PlannerProcess, free_port, sim_process, wait_for

TERMINAL = ("succeeded", "failed", "error")


@pytest.fixture(scope="module")
def zenoh_router():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(ZenohSettings(mode="router", listen=[endpoint]))
    old = os.environ.get("S3D_SIM_REALTIME")
    os.environ["S3D_SIM_REALTIME"] = "1"  # the long execution lasts ~10 s of wall clock
    try:
        with sim_process(endpoint, "trot") as sim:
            yield endpoint, sim
    finally:
        if old is None:
            os.environ.pop("S3D_SIM_REALTIME")
        else:
            os.environ["S3D_SIM_REALTIME"] = old
        router.close()


def _env(endpoint: str, data_dir: str = "off") -> dict[str, str]:
    return {"S3D_ZENOH_MODE": "client", "S3D_ZENOH_CONNECT": endpoint, "S3D_ZENOH_LISTEN": "",
            "S3D_ZENOH_MULTICAST": "0", "S3D_DATA_DIR": data_dir}


def _plan(c: httpx.Client, map_id: str = "flat", goal_x: float = 1.8) -> dict:
    r = c.post("/v1/plans", json={"map_id": map_id, "start": {"x": 1.0, "y": 1.0, "heading": 0.0},
                                  "goal": {"x": goal_x, "y": 1.0}, "samples": 60, "cost_model": "analytical",
                                  "planner": "obstacle_avoidance"})
    assert r.status_code == 201, r.text
    return r.json()


def _execute(c: httpx.Client, plan_id: str, wait_s: float = 60.0) -> str:
    """POST an execution, retrying while the robot's liveliness token propagates; its id."""
    end = time.monotonic() + wait_s
    while True:
        r = c.post(f"/v1/plans/{plan_id}/executions", json={"robot_id": "go1-0"})
        if r.status_code == 202:
            return r.json()["execution_id"]
        assert r.json()["code"] == "robot_unavailable" and time.monotonic() < end, r.text
        time.sleep(0.3)


def _status(c: httpx.Client, eid: str) -> str:
    return c.get(f"/v1/executions/{eid}").json()["status"]


def _content(resource: dict) -> dict:
    """A resource without what describes the running process rather than the resource (a map's roadmap cache)."""
    return {k: v for k, v in resource.items() if k != "cache"}


def _map_body() -> dict:
    heights = [[0.0] * 60 for _ in range(60)]
    for r in range(20, 30):
        heights[r][40:50] = [0.08] * 10  # a block
    heights[0][0] = None  # an unknown cell
    return {"name": "yard", "resolution": 0.05, "origin": [0.0, 0.0], "heights": heights}


def test_map_plan_and_execution_survive_a_killed_planner(zenoh_router, tmp_path):
    endpoint, _ = zenoh_router
    env = _env(endpoint, str(tmp_path / "data"))
    first = PlannerProcess(env).start()
    try:
        with httpx.Client(base_url=first.url, timeout=60.0) as c:
            r = c.post("/v1/maps", json=_map_body())
            assert r.status_code == 201, r.text
            map_id = r.json()["map_id"]
            plan = _plan(c, map_id)
            done = _execute(c, plan["plan_id"])
            assert wait_for(lambda: _status(c, done) in TERMINAL, 60), c.get(f"/v1/executions/{done}").text
            long_plan = _plan(c, "flat", 7.0)
            running = _execute(c, long_plan["plan_id"])
            assert wait_for(lambda: _status(c, running) == "running", 30)
            before = {path: c.get(path).json() for path in
                      (f"/v1/maps/{map_id}", f"/v1/plans/{plan['plan_id']}", f"/v1/plans/{long_plan['plan_id']}",
                       f"/v1/executions/{done}")}
        assert before[f"/v1/executions/{done}"]["status"] == "succeeded"
    finally:
        first.kill()  # a crash: nothing is flushed on the way out
    assert (tmp_path / "data" / "planner.sqlite3").is_file()

    second = PlannerProcess(env).start()
    try:
        with httpx.Client(base_url=second.url, timeout=60.0) as c:
            for path, body in before.items():
                r = c.get(path)
                assert r.status_code == 200 and _content(r.json()) == _content(body), path
            assert c.get("/health").json()["persistence"] == {"durable": True}
            assert any(m["map_id"] == map_id for m in c.get("/v1/maps").json())
            rec = c.get(f"/v1/executions/{running}").json()
            assert (rec["status"], rec["outcome"]) == ("error", "interrupted"), rec
            # the restored map and plan are usable: a new execution of the restored plan succeeds; on the sim it
            # preempts the interrupted run, whose final event (cancelled) reaches this planner and is ignored
            again = _execute(c, plan["plan_id"])
            assert wait_for(lambda: _status(c, again) in TERMINAL, 60)
            assert _status(c, again) == "succeeded", c.get(f"/v1/executions/{again}").text
            assert wait_for(lambda: c.get("/health").json()["events"]["late"] >= 1, 20), c.get("/health").text
            assert c.get(f"/v1/executions/{running}").json() == rec
    finally:
        second.stop()


class Sniffer:
    """What anyone on the network sees on the events key: each sample's payload and attachment."""

    def __init__(self, session: zenoh.Session) -> None:
        self.samples: list[tuple[bytes, bytes | None]] = []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(ALL_EVENTS, self._on)

    def _on(self, s: zenoh.Sample) -> None:
        with self.lock:
            self.samples.append((s.payload.to_bytes(), s.attachment.to_bytes() if s.attachment is not None else None))

    def of(self, eid: str) -> list[tuple[bytes, bytes | None]]:
        with self.lock:
            return [x for x in self.samples if eid.encode() in x[0]]


def test_forged_events_change_neither_a_running_nor_a_finished_execution(zenoh_router):
    endpoint, _ = zenoh_router
    planner = PlannerProcess(_env(endpoint)).start()
    forger = open_session(ZenohSettings(mode="client", connect=[endpoint]))
    sniff = Sniffer(forger)
    try:
        with httpx.Client(base_url=planner.url, timeout=60.0) as c:
            eid = _execute(c, _plan(c, "flat", 5.0)["plan_id"])
            assert wait_for(lambda: _status(c, eid) == "running" and sniff.of(eid), 30)
            fell = RobotEvent(robot_id="go1-0", execution_id=eid, kind="fell", final=True, success=False,
                              seq=10**6, edges=[EdgeRecord(edge=0, success=False, status="fell", energy_j=1e9)],
                              totals=Totals(energy_j=1e9), reason="forged")
            put_json(forger, fell, events_key("go1-0"))  # unsigned
            put_json(forger, fell, events_key("go1-0"), sign_with="0" * 32)  # signed with a guessed key
            forger.put(events_key("go1-0"), fell.model_dump_json(by_alias=True).encode(),
                       attachment=sniff.of(eid)[0][1])  # a real signature on another payload
            payload, tag = sniff.of(eid)[0]
            assert tag is not None and len(tag) == 64
            forger.put(events_key("go1-0"), payload, attachment=tag)  # a captured signed event, put again
            time.sleep(1.0)
            mid = c.get(f"/v1/executions/{eid}").json()
            assert mid["status"] == "running" and mid["totals"] is None, mid
            counts = c.get("/health").json()["events"]
            assert counts["unsigned"] >= 3 and counts["replayed"] >= 1, counts
            assert wait_for(lambda: _status(c, eid) in TERMINAL, 60)
            before = c.get(f"/v1/executions/{eid}").json()
            assert before["status"] == "succeeded" and before["totals"]["energy_j"] < 1e6, before
            # after the end: forged, and the real final event put again
            final_payload, final_tag = sniff.of(eid)[-1]
            put_json(forger, fell, events_key("go1-0"), sign_with="0" * 32)
            forger.put(events_key("go1-0"), final_payload, attachment=final_tag)
            time.sleep(1.0)
            assert c.get(f"/v1/executions/{eid}").json() == before
            assert c.get("/health").json()["events"]["late"] >= 2
            assert event_tag("0" * 32, final_payload) != final_tag
    finally:
        sniff.sub.undeclare()
        forger.close()
        planner.stop()
