"""Calibrated success over HTTP (issue 15): ``GET /v1/models`` reports the loaded calibration, and a plan's
per-edge success p is the calibration applied to the success net's raw output (real uvicorn, committed models)."""

import json
from pathlib import Path

import httpx
import numpy as np
import pytest

from s3d_shared.capability import load_capability
from s3d_shared.costs.calibration import EDGE_FILE, edge_relief_m, load_edge_calibration, load_relief_calibration
from s3d_shared.costs.predicted import PredictedCostModel
from s3d_shared.edgelog import path_inputs
from s3d_shared.maps import builtin_maps
from tests.helpers import planner_server

REPO = Path(__file__).resolve().parents[2]
PRED = REPO / "models" / "predictors"

pytestmark = pytest.mark.skipif(not (PRED / EDGE_FILE).is_file(), reason="no committed success calibration")


@pytest.fixture(scope="module")
def client():
    with planner_server({"S3D_ZENOH_ENABLED": "0"}) as u, httpx.Client(base_url=u, timeout=60.0) as c:
        yield c


def test_models_report_the_calibration_and_its_ece(client):
    cal = json.loads((PRED / EDGE_FILE).read_text())
    got = client.get("/v1/models").json()["cost_models"]["predicted"]["calibration"]
    assert got["loaded"] is True and got["method"] == cal["method"]
    assert got["ece"] == pytest.approx(cal["metrics"]["test_after"]["ece"])
    assert got["ece_before"] == pytest.approx(cal["metrics"]["test_before"]["ece"])
    rel = load_relief_calibration(PRED)
    got_rel = client.get("/v1/models").json()["cost_models"]["predicted"]["relief_calibration"]
    assert got_rel["loaded"] is (rel is not None)
    if rel is not None:
        assert got_rel["knots_p"] == list(rel.knots_p) and got_rel["relief_min_m"] == rel.relief_min_m


@pytest.mark.parametrize("objective", ["success", "energy"])
def test_plan_success_p_is_calibrated(client, objective):
    body = {"map_id": "min_energy", "start": {"x": 1, "y": 5, "heading": 0}, "goal": {"x": 9, "y": 5},
            "objective": objective, "samples": 400, "seed": 0, "heading_bins": 0, "success_threshold": 0.05}
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 201, r.text
    plan = r.json()
    wp = np.array([[w["x"], w["y"], w["heading"]] for w in plan["waypoints"]])
    raw = PredictedCostModel.load(PRED)
    raw.calibration = None
    inp = path_inputs(builtin_maps(load_capability())["min_energy"], wp, 0.15)
    p_raw = raw.costs(inp["patch"], inp["features"]).success_p
    cal, rel = load_edge_calibration(PRED), load_relief_calibration(PRED)
    want = cal.apply(p_raw)
    if rel is not None:  # edges that cross relief: what executed plans' relief edges measured
        want = rel.apply(want, edge_relief_m(inp["obstacles"]))
    np.testing.assert_allclose(plan["success_p"], want, rtol=1e-4, atol=1e-6)
    assert min(plan["success_p"]) >= 0.05  # the threshold reads calibrated p
    assert plan["totals"]["success_p"] == pytest.approx(float(np.prod(plan["success_p"])), rel=1e-6)
