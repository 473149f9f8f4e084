"""Contract: ``objective: "pareto"`` over real HTTP to a real uvicorn — the front, its stored members, the
request bounds and the OpenAPI document."""

import httpx
import numpy as np
import pytest

from s3d_planner.core.pareto import pareto_filter
from tests.helpers import planner_server


@pytest.fixture(scope="module")
def client():
    with planner_server({"S3D_ZENOH_ENABLED": "0"}) as url, httpx.Client(base_url=url, timeout=120.0) as c:
        yield c


def body(**kw):
    b = {"map_id": "min_energy", "start": {"x": 1, "y": 5, "heading": 0}, "goal": {"x": 9, "y": 5},
         "objective": "pareto", "samples": 200, "seed": 0}
    return b | kw


def test_pareto_front_round_trip(client):
    r = client.post("/v1/plans", json=body(max_plans=6))
    assert r.status_code == 201, r.text
    out = r.json()
    front = out["front"]
    assert 1 <= len(front) <= 6 and front[0]["plan_id"] == out["plan_id"]
    assert out["stats"]["front_size"] >= len(front) and out["stats"]["labels"] > 0
    assert out["stats"]["pareto_epsilon"] == 0.0
    costs = np.array([[m["costs"]["energy_j"], m["costs"]["time_s"], m["costs"]["neg_log_success"]] for m in front])
    assert list(pareto_filter(costs)) == list(range(len(front)))  # no returned plan dominates another
    assert np.all(np.diff(costs[:, 0]) >= 0)
    for m in front:
        p = client.get(f"/v1/plans/{m['plan_id']}").json()  # every member is a stored plan of its own
        assert p["waypoints"] == m["waypoints"] and p["totals"] == m["totals"]
        assert p["totals"]["energy_j"] == pytest.approx(sum(e["energy_j"] for e in m["edges"]))
        assert m["costs"]["neg_log_success"] == pytest.approx(-np.log(m["totals"]["success_p"]))
        assert p["waypoints"][0] == {"x": 1.0, "y": 5.0, "heading": 0.0}
    # an energy plan is the front's least-energy member (same roadmap, same model)
    r = client.post("/v1/plans", json=body(objective="energy"))
    assert r.status_code == 201, r.text
    e = r.json()
    assert e["front"] is None and e["stats"]["front_size"] is None
    assert costs[0, 0] == pytest.approx(e["totals"]["energy_j"], rel=1e-6)


def test_pareto_epsilon_and_bounds(client):
    exact = client.post("/v1/plans", json=body(max_plans=50)).json()
    approx = client.post("/v1/plans", json=body(max_plans=50, pareto_epsilon=0.1)).json()
    assert approx["stats"]["front_size"] <= exact["stats"]["front_size"]
    for m in exact["front"]:
        c = m["costs"]
        assert any(a["costs"]["energy_j"] <= 1.1 * c["energy_j"] + 1e-6 and a["costs"]["time_s"] <= 1.1 * c["time_s"]
                   + 1e-6 and a["costs"]["neg_log_success"] <= c["neg_log_success"] + 0.1 + 1e-6
                   for a in approx["front"])
    for kw in ({"max_plans": 0}, {"max_plans": 51}, {"pareto_epsilon": -0.1}, {"pareto_epsilon": "0.1"},
               {"objective": "fast"}):
        r = client.post("/v1/plans", json=body(**kw))
        assert r.status_code == 422 and r.json()["code"] == "validation_error", (kw, r.text)
    r = client.post("/v1/plans", json=body(time_budget_s=0.001))
    assert r.status_code == 504 and r.json()["code"] == "timeout"


def test_openapi_documents_pareto(client):
    doc = client.get("/openapi.json").json()
    schemas = doc["components"]["schemas"]
    req = schemas["PlanRequest"]["properties"]
    assert "pareto" in str(req["objective"]) and req["max_plans"]["maximum"] == 50
    assert "pareto_epsilon" in req and "ParetoMember" in schemas
    assert "front" in schemas["PlanOut"]["properties"]
    assert "preempt" in schemas["ExecutionRequest"]["properties"]
    assert "`front_too_large`" in doc["paths"]["/v1/plans"]["post"]["responses"]["422"]["description"]
    assert "`robot_busy`" in doc["paths"]["/v1/plans/{plan_id}/executions"]["post"]["responses"]["409"]["description"]
