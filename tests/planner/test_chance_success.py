"""The plan's served success and its interval (``s3d_shared.costs.calibration.plan_success``, ``plans.py``)."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from s3d_planner import plans
from s3d_shared.costs.calibration import PLAN_FILE, PlanCalibration, plan_model_info, plan_success, wilson


def test_wilson_known_values():
    lo, hi = wilson(0.5, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    assert wilson(1.0, 10)[1] == pytest.approx(1.0) and wilson(1.0, 10)[0] == pytest.approx(0.7225, abs=1e-4)
    assert wilson(0.3, 0) == (0.0, 1.0)


def test_edge_product_interval_is_frechet():
    p = [0.9, 0.8, 0.95]
    s = plan_success(p)
    assert s["method"] == "edge_product" and s["p"] == pytest.approx(0.684)
    assert s["low"] == pytest.approx(0.65) and s["high"] == pytest.approx(0.8)
    assert s["low"] <= s["p"] <= s["high"]
    assert plan_success([0.3, 0.4])["low"] == 0.0  # 1 − Σ(1 − p) < 0
    assert plan_success([]) == {"p": 1.0, "low": 1.0, "high": 1.0, "method": "edge_product", "edge_product": 1.0}


def model_with_bins() -> PlanCalibration:
    rel = [{"lo": 0.5, "hi": 0.6, "p_mean": 0.55, "rate": 0.56, "plans": 90, "executions": 900.0, "low": 0.46,
            "high": 0.65},
           {"lo": 0.9, "hi": 1.0, "p_mean": 0.95, "rate": 0.9, "plans": 3, "executions": 30.0, "low": 0.4,
            "high": 0.99}]
    return PlanCalibration((0.0, 0.0, 0.0, 0.2), metrics={"reliability": rel})  # σ(0.2) = 0.55 for any plan


def test_learned_aggregation_takes_its_bins_interval():
    s = plan_success([0.9, 0.8], model_with_bins())
    assert s["method"] == "learned_aggregation" and s["p"] == pytest.approx(1 / (1 + math.exp(-0.2)))
    assert (s["low"], s["high"]) == (0.46, 0.65) and s["bin"]["plans"] == 90
    assert s["edge_product"] == pytest.approx(0.72)
    none = plan_success([0.9], PlanCalibration((0.0, 0.0, 0.0, -3.0)))  # no bins: the interval says nothing
    assert (none["low"], none["high"]) == (0.0, 1.0) and "bin" not in none
    assert plan_model_info(model_with_bins())["loaded"] is True
    assert plan_model_info(None) == {"loaded": False, "method": "edge_product",
                                     "interval": plan_model_info(None)["interval"]}


def test_served_plan_model_reads_json_safely(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("S3D_MODELS_DIR", str(tmp_path))
    (tmp_path / "predictors").mkdir()
    f = tmp_path / "predictors" / PLAN_FILE
    assert plans.served_plan_model() is None  # absent
    f.write_text(json.dumps(model_with_bins().to_json()))
    pm = plans.served_plan_model()
    assert pm is not None and pm.metrics["reliability"][0]["plans"] == 90
    for bad in ("not json", json.dumps({"schema": "other"}),
                json.dumps({**model_with_bins().to_json(), "coef": [1, 2, 3, "nan"]}),
                json.dumps({**model_with_bins().to_json(), "metrics": {"reliability": [{"lo": 0, "hi": 2}]}}),
                # a bin without the rate and counts the served interval reports (a KeyError on every plan before)
                json.dumps({**model_with_bins().to_json(),
                            "metrics": {"reliability": [{"lo": 0, "hi": 1, "low": 0.1, "high": 0.9}]}})):
        f.write_text(bad)
        st = f.stat()
        os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # a new modification time: read again
        assert plans.served_plan_model() is None
    assert "ignoring" in caplog.text


def test_plan_model_only_for_calibrated_predictors(analytical, predicted):
    assert plans.plan_model_for(analytical) is None
    assert plans.plan_model_for(predicted) is None or predicted.calibration is not None
    assert np.isfinite(plan_success([0.99] * 5)["p"])
