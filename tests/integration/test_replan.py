"""Integration: closed-loop executions over real HTTP (uvicorn), real zenoh (127.0.0.1) and a real sim (MuJoCo).

A robot that cannot reach its waypoint (the ``stand`` policy) times out, is held where it stands, and is replanned
from its pose up to ``max_replans`` times: the execution lists every plan it used and each replan with its cause,
and its edges run over the whole run. The committed policy on an easy plan needs no replan. Without ``replan`` the
execution is open loop as before. A request asking to replan K > 1 trials is refused.
"""

from __future__ import annotations

import time

import httpx
import pytest

from tests.helpers import free_port, peer_env, planner_server, sim_process

TERMINAL = ("succeeded", "failed", "error")


@pytest.fixture(scope="module")
def stack():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = peer_env(endpoint)
    with planner_server(env) as url, sim_process(endpoint, "default", robots=2,
                                                 extra_env={"S3D_SIM_REPLAN_WAIT_S": "20"}) as sim:
        yield url, sim


def plan(c: httpx.Client, length: float = 2.0) -> dict:
    r = c.post("/v1/plans", json={"map_id": "flat", "start": {"x": 1.0, "y": 2.0, "heading": 0.0},
                                  "goal": {"x": 1.0 + length, "y": 2.0}, "samples": 100, "cost_model": "analytical"})
    assert r.status_code == 201, r.text
    return r.json()


def execute(c: httpx.Client, pid: str, sim, body: dict) -> dict:
    deadline = time.monotonic() + 120  # the sim's liveliness token can take long on a loaded machine
    while True:
        r = c.post(f"/v1/plans/{pid}/executions", json=body)
        if r.status_code == 202:
            break
        assert r.json()["code"] == "robot_unavailable" and time.monotonic() < deadline, r.text
        assert sim.poll() is None
        time.sleep(0.3)
    eid = r.json()["execution_id"]
    deadline = time.monotonic() + 120
    while True:
        got = c.get(f"/v1/executions/{eid}").json()
        if got["status"] in TERMINAL or time.monotonic() > deadline:
            return got
        time.sleep(0.2)


def test_a_stuck_robot_is_replanned_from_where_it_stands(stack):
    url, sim = stack
    with httpx.Client(base_url=url, timeout=60.0) as c:
        p = plan(c)
        got = execute(c, p["plan_id"], sim, {"robot_id": "go1-0", "policy": "stand",
                                             "replan": {"max_replans": 2, "on": ["timeout"]}})
        assert got["status"] == "failed" and got["outcome"] == "timeout", got
        assert len(got["plans"]) == 3 and got["plans"][0] == p["plan_id"] and len(set(got["plans"])) == 3
        assert [r["cause"] for r in got["replans"]] == ["timeout", "timeout"]
        for r, new in zip(got["replans"], got["plans"][1:]):
            assert r["plan_id"] == new and r["edge"] == 0 and r["planning_s"] > 0
            x, y, _ = r["pose"]
            assert abs(x - 1.0) < 0.3 and abs(y - 2.0) < 0.3  # it stood where it was: no reset elsewhere
            q = c.get(f"/v1/plans/{new}").json()  # the new plan starts at the robot's pose
            assert (q["waypoints"][0]["x"], q["waypoints"][0]["y"]) == pytest.approx((x, y))
        assert [r["failed_plan_id"] for r in got["replans"]] == got["plans"][:2]
        # one timed-out edge per plan, over the whole run
        assert [e["status"] for e in got["edges"]] == ["timeout"] * 3
        assert got["totals"]["time_s"] == pytest.approx(sum(e["time_s"] for e in got["edges"]))


def test_replan_enabled_on_an_easy_plan_needs_no_replan_and_off_is_open_loop(stack):
    url, sim = stack
    with httpx.Client(base_url=url, timeout=60.0) as c:
        p = plan(c)
        closed = execute(c, p["plan_id"], sim, {"robot_id": "go1-1", "replan": {"max_replans": 2}})
        assert closed["status"] == "succeeded" and closed["replans"] == [] and closed["plans"] == [p["plan_id"]]
        opened = execute(c, p["plan_id"], sim, {"robot_id": "go1-1", "policy": "stand"})
        assert opened["status"] == "failed" and opened["outcome"] == "timeout" and opened["replans"] == []
        r = c.post(f"/v1/plans/{p['plan_id']}/executions", json={"robot_id": "go1-1", "trials": 3,
                                                                 "replan": {"max_replans": 1}})
        assert r.status_code == 422 and r.json()["code"] == "validation_error"
