"""Integration: planner HTTP → zenoh → sim (real MuJoCo) → zenoh → planner → GET /v1/executions/{id}.

The sim runs the ``stand`` policy, which holds the standing pose and never walks: the execution must end and report
failure by timeout on the first edge, honestly, with measured (non-zero) energy spent holding the pose.
"""

import time

import httpx
import pytest

from tests.helpers import free_port, planner_server, sim_process


@pytest.fixture(scope="module")
def stack():
    zport = free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    with planner_server({"S3D_ZENOH_MODE": "peer", "S3D_ZENOH_LISTEN": endpoint, "S3D_ZENOH_CONNECT": ""}) as url:
        with sim_process(endpoint, "stand") as sim:
            yield url, sim


def test_stand_policy_execution_fails_by_timeout(stack):
    url, sim = stack
    with httpx.Client(base_url=url, timeout=60.0) as c:
        plan = c.post("/v1/plans", json={"map_id": "flat", "start": {"x": 1, "y": 1, "heading": 0},
                                         "goal": {"x": 3, "y": 1}, "samples": 100, "cost_model": "analytical"})
        assert plan.status_code == 201, plan.text
        pid = plan.json()["plan_id"]
        # the sim needs a moment to declare its liveliness token: retry robot_unavailable for a while
        deadline = time.monotonic() + 60
        while True:
            r = c.post(f"/v1/plans/{pid}/executions", json={"robot_id": "go1-0", "policy": "stand"})
            if r.status_code == 202 or time.monotonic() > deadline:
                break
            assert r.json()["code"] == "robot_unavailable", r.text
            assert sim.poll() is None, sim.stdout.read()
            time.sleep(0.5)
        assert r.status_code == 202, r.text
        ex = r.json()
        assert ex["status"] == "pending" and ex["predicted_totals"]["energy_j"] > 0
        deadline = time.monotonic() + 120
        while True:
            got = c.get(f"/v1/executions/{ex['execution_id']}").json()
            if got["status"] not in ("pending", "running") or time.monotonic() > deadline:
                break
            time.sleep(0.3)
        assert got["status"] == "failed", got
        assert got["outcome"] == "timeout"
        assert got["edges"] and got["edges"][0]["success"] is False and got["edges"][0]["status"] == "timeout"
        assert got["edges"][0]["time_s"] > 1.0 and got["edges"][0]["energy_j"] > 0.0
        assert got["events"] >= 2  # started + the final timeout


def test_unknown_robot_is_409(stack):
    url, _ = stack
    with httpx.Client(base_url=url, timeout=60.0) as c:
        pid = c.post("/v1/plans", json={"map_id": "flat", "start": {"x": 1, "y": 1}, "goal": {"x": 3, "y": 1},
                                        "samples": 100, "cost_model": "analytical"}).json()["plan_id"]
        r = c.post(f"/v1/plans/{pid}/executions", json={"robot_id": "go1-77"})
        assert r.status_code == 409 and r.json()["code"] == "robot_unavailable"
