"""Contract tests of the planner API's limits over real HTTP to a real uvicorn: bounded stores that evict their
oldest user entries (a plan whose map was evicted answers 410 ``map_gone``), the body limit on CHUNKED bodies
(no Content-Length to refuse up front), and the catch-all 500 problem document (in-process ASGI app)."""

import json

import httpx
import numpy as np
import pytest

from tests.helpers import planner_server

PROBLEM = "application/problem+json"
BODY_LIMIT = 200_000
MAX_USER_MAPS = 2
MAX_PLANS = 3


@pytest.fixture(scope="module")
def client():
    env = {"S3D_ZENOH_ENABLED": "0", "S3D_MAX_BODY_BYTES": str(BODY_LIMIT),
           "S3D_MAX_USER_MAPS": str(MAX_USER_MAPS), "S3D_MAX_PLANS": str(MAX_PLANS)}
    with planner_server(env) as url, httpx.Client(base_url=url, timeout=60.0) as c:
        yield c


def assert_problem(r: httpx.Response, status: int, code: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["code"] == code and body["status"] == status and body["detail"]
    return body


def small_map(c: httpx.Client, name: str) -> str:
    r = c.post("/v1/maps", json={"name": name, "resolution": 0.1, "heights": np.zeros((30, 40)).tolist()})
    assert r.status_code == 201, r.text
    return r.json()["map_id"]


def plan_on(c: httpx.Client, map_id: str) -> str:
    r = c.post("/v1/plans", json={"map_id": map_id, "start": {"x": 0.5, "y": 0.5}, "goal": {"x": 2.0, "y": 1.0},
                                  "cost_model": "analytical", "samples": 30})
    assert r.status_code == 201, r.text
    return r.json()["plan_id"]


def test_oldest_user_map_is_evicted_and_its_plans_answer_410(client):
    first = small_map(client, "first")
    pid = plan_on(client, first)
    later = [small_map(client, f"later{i}") for i in range(MAX_USER_MAPS)]
    assert_problem(client.get(f"/v1/maps/{first}"), 404, "map_not_found")
    for mid in later:
        assert client.get(f"/v1/maps/{mid}").status_code == 200
    listed = {m["map_id"] for m in client.get("/v1/maps").json()}
    assert first not in listed and set(later) <= listed
    assert {"flat", "min_energy", "min_time", "long_horizon"} <= listed  # built-ins are never evicted
    assert len(listed) == 4 + MAX_USER_MAPS
    # the plan outlived its map: executing it is refused as gone (before zenoh is even considered)
    assert client.get(f"/v1/plans/{pid}").status_code == 200
    assert_problem(client.post(f"/v1/plans/{pid}/executions", json={"robot_id": "go1-0"}), 410, "map_gone")
    assert_problem(client.post("/v1/plans", json={"map_id": first, "start": {"x": 0.5, "y": 0.5},
                                                  "goal": {"x": 2.0, "y": 1.0}}), 404, "map_not_found")


def test_oldest_plan_is_evicted(client):
    ids = [plan_on(client, "flat") for _ in range(MAX_PLANS + 1)]
    assert_problem(client.get(f"/v1/plans/{ids[0]}"), 404, "plan_not_found")
    assert_problem(client.post(f"/v1/plans/{ids[0]}/executions", json={}), 404, "plan_not_found")
    for pid in ids[1:]:
        assert client.get(f"/v1/plans/{pid}").json()["plan_id"] == pid


def _chunks(payload: bytes, size: int = 16_384):
    for i in range(0, len(payload), size):
        yield payload[i:i + size]


def test_chunked_body_over_the_limit_is_413(client):
    heights = np.zeros((200, 200)).round(3).tolist()  # ~ 600 kB of JSON, well over the 200 kB limit
    payload = json.dumps({"resolution": 0.05, "heights": heights}).encode()
    assert len(payload) > BODY_LIMIT
    r = client.post("/v1/maps", content=_chunks(payload), headers={"content-type": "application/json"})
    assert "content-length" not in r.request.headers and r.request.headers["transfer-encoding"] == "chunked"
    assert_problem(r, 413, "body_too_large")


def test_chunked_body_under_the_limit_is_read_whole(client):
    heights = np.zeros((80, 100))
    heights[:, 40:44] = 0.1
    payload = json.dumps({"name": "chunked", "resolution": 0.1, "heights": heights.tolist()}).encode()
    assert 16_384 < len(payload) < BODY_LIMIT  # several chunks
    r = client.post("/v1/maps", content=_chunks(payload, 4096), headers={"content-type": "application/json"})
    assert r.request.headers["transfer-encoding"] == "chunked"
    assert r.status_code == 201, r.text
    got = client.get(f"/v1/maps/{r.json()['map_id']}").json()
    assert np.allclose(np.array(got["heights"]), heights)  # every chunk arrived, in order


def test_declared_length_over_the_limit_is_413(client):
    assert_problem(client.post("/v1/maps", content=b"{" + b" " * BODY_LIMIT + b"}",
                               headers={"content-type": "application/json"}), 413, "body_too_large")


# ---- the catch-all 500 handler (in-process: a cost model that breaks) --------------------------------------------
class BrokenModel:
    """Looks like a cost model until it is asked for a cost."""

    needs_patches = False
    lb_energy_per_m = lb_time_per_m = 1.0

    def info(self):
        return {"name": "broken"}

    def encode(self, *a, **kw):
        raise RuntimeError("kaboom in the cost model")

    def transition_costs(self, *a, **kw):
        raise RuntimeError("kaboom in the cost model")


def test_an_unexpected_error_is_a_500_problem_and_the_service_survives():
    from fastapi.testclient import TestClient

    from s3d_planner.api.app import create_app
    from s3d_planner.settings import PlannerSettings

    app = create_app(PlannerSettings(zenoh_enabled=False))
    body = {"map_id": "flat", "start": {"x": 1, "y": 1}, "goal": {"x": 3, "y": 1}, "samples": 30,
            "cost_model": "analytical"}
    with TestClient(app, raise_server_exceptions=False) as c:
        good = app.state.planner.models["analytical"]
        app.state.planner.models["analytical"] = BrokenModel()
        r = c.post("/v1/plans", json=body)
        assert r.status_code == 500 and r.headers["content-type"].startswith(PROBLEM)
        p = r.json()
        assert p["code"] == "internal_error" and p["status"] == 500 and p["instance"] == "/v1/plans"
        assert "RuntimeError" not in p["detail"] and "kaboom" not in p["detail"]  # internals stay in the log
        app.state.planner.models["analytical"] = good
        assert c.post("/v1/plans", json=body).status_code == 201
