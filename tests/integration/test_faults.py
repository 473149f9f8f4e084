"""Faults through the real supervised stack (``python -m s3d_shared.stack``: router, planner over HTTP, sim):
a killed sim ends its execution as robot_lost, a forged event is ignored, a killed router is restarted and a new
execution succeeds, a depth bomb gets 422, and with S3D_API_TOKEN set a call without the token gets 401."""

from __future__ import annotations

import os
import signal
import time

import httpx
import pytest

from s3d_shared.messages import EdgeRecord, RobotEvent, Totals
from s3d_shared.zenoh_io import ZenohSettings, events_key, open_session, put_json
from tests.helpers import StackProcess, free_port
from tests.helpers import wait_for as _wait

TOKEN = "test-token-123"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def stack():
    port, zport = free_port(), free_port()
    router = f"tcp/127.0.0.1:{zport}"
    proc = StackProcess({"S3D_PLANNER_PORT": str(port), "S3D_PLANNER_HOST": "127.0.0.1",
                         "S3D_ZENOH_ROUTER_LISTEN": router, "S3D_SIM_POLICY": "trot", "S3D_SIM_REALTIME": "1",
                         "S3D_API_TOKEN": TOKEN})
    url = f"http://127.0.0.1:{port}"

    def ready() -> bool:
        try:
            return (httpx.get(f"{url}/health", timeout=1.0).json()["zenoh"]["connected"]
                    and httpx.post(f"{url}/v1/plans", headers=AUTH, timeout=30.0, json=_plan_body()).status_code == 201
                    and _robot_up(url))
        except (httpx.HTTPError, KeyError, ValueError):
            return False

    try:
        assert _wait(ready, 90, 0.5), proc.output()
        yield url, router, proc.pids, proc.lines, proc.zenoh_login
    finally:
        proc.stop()


def _plan_body(goal_x: float = 3.0) -> dict:
    return {"map_id": "flat", "start": {"x": 1.0, "y": 1.0, "heading": 0.0}, "goal": {"x": goal_x, "y": 1.0},
            "samples": 60, "cost_model": "analytical", "planner": "obstacle_avoidance"}


def _robot_up(url: str) -> bool:
    pid = httpx.post(f"{url}/v1/plans", headers=AUTH, timeout=30.0, json=_plan_body(1.6)).json()["plan_id"]
    r = httpx.post(f"{url}/v1/plans/{pid}/executions", headers=AUTH, timeout=30.0, json={"robot_id": "go1-0"})
    if r.status_code != 202:
        return False
    eid = r.json()["execution_id"]
    return _wait(lambda: _get(url, eid)["status"] in ("succeeded", "failed", "error"), 30)


def _get(url: str, eid: str) -> dict:
    return httpx.get(f"{url}/v1/executions/{eid}", headers=AUTH, timeout=10.0).json()


def _execute(url: str, goal_x: float = 3.0) -> str:
    pid = httpx.post(f"{url}/v1/plans", headers=AUTH, timeout=30.0, json=_plan_body(goal_x)).json()["plan_id"]
    r = httpx.post(f"{url}/v1/plans/{pid}/executions", headers=AUTH, timeout=30.0, json={"robot_id": "go1-0"})
    assert r.status_code == 202, r.text
    return r.json()["execution_id"]


def test_a_token_is_required_on_every_route_but_health(stack):
    url, *_ = stack
    assert httpx.get(f"{url}/health").status_code == 200
    for method, path in (("GET", "/v1/maps"), ("GET", "/v1/models"), ("POST", "/v1/plans"),
                         ("GET", "/v1/executions/x")):
        r = httpx.request(method, f"{url}{path}", json={} if method == "POST" else None)
        assert r.status_code == 401 and r.json()["code"] == "unauthorized", (path, r.text)
        assert r.headers["www-authenticate"] == "Bearer"
    r = httpx.get(f"{url}/v1/maps", headers={"Authorization": "Bearer wrong"})
    assert r.status_code == 401
    assert httpx.get(f"{url}/v1/maps", headers=AUTH).status_code == 200


def test_a_depth_bomb_and_a_wrong_content_type_are_4xx(stack):
    url, *_ = stack
    bomb = b"[" * 5000 + b"]" * 5000
    for path in ("/v1/maps", "/v1/plans"):
        r = httpx.post(f"{url}{path}", content=bomb, headers={**AUTH, "content-type": "application/json"})
        assert r.status_code == 422 and "deeper" in r.json()["detail"], r.text
    r = httpx.post(f"{url}/v1/maps", content=b'{"resolution": 0.1}', headers={**AUTH, "content-type": "text/plain"})
    assert r.status_code == 415 and r.json()["code"] == "unsupported_media_type"
    r = httpx.post(f"{url}/v1/plans", headers=AUTH, json={**_plan_body(), "samples": "60"})
    assert r.status_code == 422  # strict: a string is not a number
    r = httpx.get(f"{url}/v1/maps/{'x' * 5000}", headers=AUTH)
    assert r.status_code == 404 and len(r.json()["detail"]) < 200  # a long id is not echoed back


def test_killed_sim_ends_the_execution_as_robot_lost(stack):
    url, _, pids, lines, _ = stack
    eid = _execute(url, goal_x=6.0)  # ~10 s of walking in real time
    assert _wait(lambda: _get(url, eid)["status"] == "running", 20)
    n = len(pids("sim"))
    os.kill(pids("sim")[-1], signal.SIGKILL)
    t0 = time.monotonic()
    assert _wait(lambda: _get(url, eid)["status"] == "error", 15), _get(url, eid)
    rec = _get(url, eid)
    assert rec["outcome"] == "robot_lost" and time.monotonic() - t0 < rec["deadline_s"]
    assert _wait(lambda: len(pids("sim")) > n, 30), "".join(lines)  # the supervisor restarts the sim
    assert _wait(lambda: _robot_up(url), 60)


def test_a_forged_event_after_the_end_is_ignored(stack):
    url, router, *_, login = stack
    eid = _execute(url, goal_x=1.8)
    assert _wait(lambda: _get(url, eid)["status"] in ("succeeded", "failed"), 40)
    before = _get(url, eid)
    s = open_session(ZenohSettings(mode="client", connect=[router], **login("sim")))  # the ACL lets the sim put events
    try:
        forged = RobotEvent(robot_id="go1-0", execution_id=eid, kind="fell", final=True, success=False,
                            edges=[EdgeRecord(edge=0, success=False, status="fell", energy_j=1e9)],
                            totals=Totals(energy_j=1e9), reason="forged")
        put_json(s, forged, events_key("go1-0"))
        time.sleep(1.0)
    finally:
        s.close()
    after = _get(url, eid)
    assert after["status"] == before["status"] and after["totals"] == before["totals"]
    assert after["edges"] == before["edges"] and after["events"] == before["events"]


def test_killed_router_is_restarted_and_a_new_execution_succeeds(stack):
    url, _, pids, lines, _ = stack
    n = len(pids("router"))
    os.kill(pids("router")[-1], signal.SIGKILL)
    assert _wait(lambda: len(pids("router")) > n, 30), "".join(lines)

    def works() -> bool:
        if not _robot_up(url):
            return False  # the sim's token comes back through the new router a little after the router itself
        eid = _execute(url, goal_x=2.2)
        return _wait(lambda: _get(url, eid)["status"] in ("succeeded", "failed", "error"), 40) and \
            _get(url, eid)["status"] == "succeeded"

    assert _wait(lambda: _health_connected(url), 30)
    assert _wait(works, 60, 1.0), "".join(lines[-30:])


def _health_connected(url: str) -> bool:
    try:
        return bool(httpx.get(f"{url}/health", timeout=2.0).json()["zenoh"]["connected"])
    except (httpx.HTTPError, KeyError, ValueError):
        return False


def test_an_execution_with_record_true_writes_a_recording(stack):
    from s3d_sim.record import entity_summary

    url, *_ = stack
    # the stack may come from the killed-router test: the sim's token can take a moment more to be found again
    assert _wait(lambda: _robot_up(url), 60)
    pid = httpx.post(f"{url}/v1/plans", headers=AUTH, timeout=30.0, json=_plan_body(1.8)).json()["plan_id"]
    r = httpx.post(f"{url}/v1/plans/{pid}/executions", headers=AUTH, timeout=30.0,
                   json={"robot_id": "go1-0", "record": True})
    assert r.status_code == 202, r.text
    eid = r.json()["execution_id"]
    assert _wait(lambda: _get(url, eid)["status"] in ("succeeded", "failed", "error"), 40)
    rec = _get(url, eid)
    path = rec["summary"]["recording"]
    try:
        assert path.endswith(f"{eid}.rrd")
        assert {"/world/terrain", "/world/plan", "/world/robot/trunk", "/events"} <= set(entity_summary(path))
    finally:
        os.remove(path)
