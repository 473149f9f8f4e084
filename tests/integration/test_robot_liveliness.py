"""Which robots the planner takes executions for, over real HTTP (uvicorn) and real zenoh (127.0.0.1, no
multicast): a robot is available while its liveliness token is declared, as the planner's subscriber saw it
declared and undeclared (a get per request came back empty now and then under load), and not after."""

from __future__ import annotations

import time

import httpx

from s3d_shared.zenoh_io import ZenohSettings, alive_key, open_session
from tests.helpers import free_port, peer_env, planner_server

ROBOT = "go1-5"


def _post(c: httpx.Client, pid: str) -> httpx.Response:
    return c.post(f"/v1/plans/{pid}/executions", json={"robot_id": ROBOT})


def _until(pred, timeout_s: float = 15.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.2)
    return False


def test_a_robot_is_available_while_its_token_is_declared_and_not_after():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with planner_server(peer_env(endpoint)) as url, httpx.Client(base_url=url, timeout=30.0) as c:
        plan = c.post("/v1/plans", json={"map_id": "flat", "start": {"x": 1.0, "y": 1.0}, "goal": {"x": 2.0, "y": 1.0},
                                         "samples": 60, "cost_model": "analytical"})
        assert plan.status_code == 201, plan.text
        pid = plan.json()["plan_id"]
        r = _post(c, pid)
        assert r.status_code == 409 and r.json()["code"] == "robot_unavailable"  # no token yet
        robot = open_session(ZenohSettings(mode="peer", connect=[endpoint]), wait_s=10.0)
        try:
            token = robot.liveliness().declare_token(alive_key(ROBOT))
            accepted: list[str] = []

            def taken() -> bool:
                r = _post(c, pid)
                if r.status_code == 202:
                    accepted.append(r.json()["execution_id"])
                return bool(accepted)

            assert _until(taken), "the declared token was never seen"
            for _ in range(5):  # seen, it answers every request (each preempts the one before)
                again = c.post(f"/v1/plans/{pid}/executions", json={"robot_id": ROBOT, "preempt": True})
                assert again.status_code == 202, again.text
            running = again.json()["execution_id"]
            token.undeclare()
            assert _until(lambda: _post(c, pid).status_code == 409), "the undeclared token still counted"
            last = _post(c, pid)
            assert last.status_code == 409 and last.json()["code"] == "robot_unavailable"
            # and the execution still running on it (the earlier ones were preempted) ended as the robot's loss
            rec = c.get(f"/v1/executions/{running}").json()
            assert rec["status"] == "error" and rec["outcome"] == "robot_lost", rec
        finally:
            robot.close()
