"""``calibrate``: the committed predictors calibrated on the committed cost datasets (a fit, no training) write a
calibration the predictor loads, a per-kind report and its reliability diagram."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from s3d_shared.costs.calibration import EDGE_FILE, load_edge_calibration
from s3d_shared.costs.predicted import PredictedCostModel
from s3d_trainer.costs.calibrate import calibrate
from s3d_trainer.costs.collect import load_datasets

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "models" / "datasets" / "costs"
PRED = REPO / "models" / "predictors"

pytestmark = pytest.mark.skipif(not (DATA / "block").is_dir() or not (PRED / "success.pt").is_file(),
                                reason="no committed datasets / predictors")


@pytest.fixture
def predictors(tmp_path):
    d = tmp_path / "predictors"
    d.mkdir()
    for f in ("predictors.json", "energy.pt", "time.pt", "success.pt"):
        shutil.copy(PRED / f, d / f)
    return d


def test_calibrate_cli_writes_the_calibration_report_and_plot(predictors, tmp_path):
    env = {**os.environ, "S3D_MODELS_DIR": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "s3d_trainer", "calibrate", "--data", str(DATA), "--predictors",
                        str(predictors), "--method", "isotonic"], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    cal = load_edge_calibration(predictors)
    assert cal is not None and cal.method == "isotonic" and len(cal.knots_p) >= 2
    assert np.all(np.diff(cal.knots_p) > 0) and np.all(np.diff(cal.knots_logit) > 0)
    md = (predictors / "calibration.md").read_text()
    for k in ("block", "gap", "hurdle", "overall"):
        assert f"| {k} |" in md
    assert (predictors / "calibration_reliability.png").stat().st_size > 10_000
    assert PredictedCostModel.load(predictors).info()["calibration"]["method"] == "isotonic"
    man = json.loads((tmp_path / "manifest.json").read_text())  # S3D_MODELS_DIR's manifest, never the repo's
    assert man["success_calibration"]["method"] == "isotonic"
    kinds = {p.name for p in DATA.iterdir() if p.is_dir() and any(p.glob("shard_*.npz"))}
    assert set(man["success_calibration"]["metrics"]) == kinds | {"overall"}


def test_calibration_is_fitted_on_validation_layouts_only(predictors):
    data = load_datasets([DATA])
    model = PredictedCostModel.load(predictors)
    res = calibrate(data, model, method="platt")
    rep, arr = res["report"], res["arrays"]
    assert rep["samples"]["test"] == int(arr["test"].sum()) > 0
    # refitting on the same validation samples gives the same map; test samples change nothing
    again = calibrate({k: v for k, v in data.items()}, model, method="platt")["calibration"]
    assert again.a == pytest.approx(res["calibration"].a) and again.b == pytest.approx(res["calibration"].b)
    assert model.calibration is None  # calibrate evaluates the raw net and leaves the model as it was
    ov = rep["per_kind"]["overall"]
    assert ov["before"]["n"] == ov["after"]["n"] == rep["samples"]["test"]
    assert ov["after"]["roc_auc"] == pytest.approx(ov["before"]["roc_auc"])  # Platt is monotone
    assert EDGE_FILE == "success_calibration.json"


def test_a_new_edge_calibration_drops_the_relief_map_fitted_on_the_old_one(predictors):
    from s3d_shared.costs.calibration import RELIEF_FILE, ReliefCalibration
    from s3d_trainer.costs.calibrate import run_calibrate

    data = load_datasets([DATA])
    relief = json.dumps(ReliefCalibration((0.0, 2.0), (0.5, 0.9)).to_json())
    (predictors / RELIEF_FILE).write_text(relief)
    run_calibrate(data, predictors, method="platt")  # a new edge calibration: the relief map is stale
    assert not (predictors / RELIEF_FILE).exists()
    (predictors / RELIEF_FILE).write_text(relief)
    run_calibrate(data, predictors, method="platt")  # the same one again: the relief map still holds
    assert (predictors / RELIEF_FILE).read_text() == relief
