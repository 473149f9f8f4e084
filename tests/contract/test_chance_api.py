"""min_success and the served plan success over HTTP (issue 15): real uvicorn, committed models, no mocks."""

import json
from pathlib import Path

import httpx
import numpy as np
import pytest

from s3d_shared.costs.calibration import PLAN_FILE, load_plan_calibration
from tests.helpers import planner_server

REPO = Path(__file__).resolve().parents[2]
PRED = REPO / "models" / "predictors"
BODY = {"map_id": "min_energy", "start": {"x": 1, "y": 5, "heading": 0}, "goal": {"x": 9, "y": 5},
        "samples": 300, "seed": 0, "time_budget_s": 120}


@pytest.fixture(scope="module")
def client():
    with planner_server({"S3D_ZENOH_ENABLED": "0", "S3D_PLAN_TIME_BUDGET_S": "120"}) as u, \
            httpx.Client(base_url=u, timeout=180.0) as c:
        yield c


def post(client, **kw):
    return client.post("/v1/plans", json=BODY | kw)


@pytest.mark.skipif(not (PRED / PLAN_FILE).is_file(), reason="no committed plan calibration")
def test_models_report_the_plan_aggregation(client):
    pc = json.loads((PRED / PLAN_FILE).read_text())
    got = client.get("/v1/models").json()["plan_success"]
    assert got["loaded"] is True and got["method"] == "learned_aggregation"
    assert got["coef"] == pytest.approx(pc["coef"])
    assert got["ece"] == pytest.approx(pc["metrics"]["cross_fitted"]["learned"]["ece"])
    assert got["reliability"] and all(0 <= b["low"] <= b["high"] <= 1 for b in got["reliability"])
    assert "Wilson" in got["interval"]
    sm = got["min_success_map"]
    assert (sm["a"], sm["b"]) == pytest.approx((pc["product_map"]["a"], pc["product_map"]["b"]))
    assert sm["ece"] == pytest.approx(pc["metrics"]["cross_fitted"]["product_map"]["ece"])


def test_plan_carries_success_with_an_interval(client):
    r = post(client, objective="time")
    assert r.status_code == 201, r.text
    out = r.json()
    s = out["success"]
    assert s["edge_product"] == pytest.approx(out["totals"]["success_p"])
    assert 0.0 <= s["low"] <= s["high"] <= 1.0 and 0.0 < s["p"] < 1.0
    assert (PRED / PLAN_FILE).is_file()  # committed with the predictors
    assert s["method"] == "learned_aggregation"
    assert s["bin"]["lo"] <= s["p"] <= s["bin"]["hi"]
    assert client.get(f"/v1/plans/{out['plan_id']}").json()["success"] == s  # stored with the plan
    ana = post(client, objective="time", cost_model="analytical").json()
    p = np.array(ana["success_p"])
    assert ana["success"]["method"] == "edge_product"
    assert ana["success"]["p"] == pytest.approx(np.prod(p))
    assert ana["success"]["low"] == pytest.approx(max(0.0, 1 - np.sum(1 - p)))
    assert ana["success"]["high"] == pytest.approx(p.min())


def test_min_success(client):
    """min_success applies to the committed plan calibration's map of Π p (``product_map``: monotone, so the
    constraint stays a budget on Σ −log p); the targets below are in that calibrated scale."""
    pc = load_plan_calibration(PRED)
    assert pc is not None and pc.product_map is not None  # committed with the predictors
    plain = post(client, objective="time").json()
    zero = post(client, objective="time", min_success=0.0).json()
    assert zero["waypoints"] == plain["waypoints"] and zero["objective_cost"] == plain["objective_cost"]
    assert zero["stats"]["chance"]["binding"] is False and zero["request"]["min_success"] == 0.0
    likely = post(client, objective="success").json()
    p0, p1 = (pc.success_of_product(x["totals"]["success_p"]) for x in (plain, likely))
    assert p1 > p0
    target = p0 + 0.5 * (p1 - p0)
    r = post(client, objective="time", min_success=target)
    assert r.status_code == 201, r.text
    tight = r.json()
    ch = tight["stats"]["chance"]
    assert pc.success_of_product(tight["totals"]["success_p"]) >= target - 1e-9
    assert ch["predicted_success"] >= target - 1e-9
    assert ch["edge_product"] == pytest.approx(tight["totals"]["success_p"])
    assert ch["success_map"] == list(pc.product_map)
    assert tight["objective_cost"] >= plain["objective_cost"] - 1e-9
    assert ch["binding"] is True
    # more than the most likely plan: no_valid_path, stating the best achievable (calibrated) success
    ms = min(1.0, p1 + 0.5 * (1 - p1))
    r = post(client, objective="time", min_success=ms)
    assert r.status_code == 422 and r.headers["content-type"].startswith("application/problem+json")
    prob = r.json()
    assert prob["code"] == "no_valid_path"
    assert prob["min_success"] == pytest.approx(ms)
    assert prob["best_success"] == pytest.approx(p1, rel=1e-6)
    assert f"{p1:.4g}" in prob["detail"]
    # the analytical model has no plan calibration: min_success applies to Π p itself
    ana = post(client, objective="time", cost_model="analytical", min_success=0.0).json()
    assert "success_map" not in ana["stats"]["chance"]


@pytest.mark.parametrize("bad", [{"min_success": 1.5}, {"min_success": -0.1}, {"min_success": "0.9"},
                                 {"min_success": 0.9, "objective": "pareto"}])
def test_min_success_validation(client, bad):
    r = post(client, **bad)
    assert r.status_code == 422 and r.json()["code"] == "validation_error"
