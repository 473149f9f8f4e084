"""Predictor training: layout split, a short training run that learns, artifacts that round-trip and keep the
planner's lower bound (the heuristic stays admissible)."""

import json

import numpy as np
import pytest

from s3d_shared.costs.base import edge_features
from s3d_shared.costs.predicted import OUTPUTS, PredictedCostModel
from s3d_shared.patch import COLS, ROWS
from s3d_trainer.costs import predictors
from s3d_trainer.costs.predictors import roc_auc, split_by_layout, train_predictors


def synthetic_dataset(n_per_layout=60, layouts=3, seed=0):
    """Two worlds × ``layouts``: a block of height h ahead in the patch; energy/time grow with d and h; success iff
    h < 0.2 (so the patch carries the label)."""
    rng = np.random.default_rng(seed)
    cols = {k: [] for k in ("world", "layout", "patch", "features", "obstacles", "n_attempts", "success_rate",
                            "energy_j", "time_s")}
    for w in ("block", "hurdle"):
        for lay in range(layouts):
            n = n_per_layout
            h = rng.uniform(0.0, 0.4, n)
            d = rng.uniform(0.5, 2.5, n)
            delta = rng.uniform(-2.0, 2.0, n)
            p = np.zeros((n, ROWS, COLS), np.float32)
            p[:, 5:15, :] = h[:, None, None]
            ok = h < 0.2
            cols["world"].append(np.full(n, w, "<U8"))
            cols["layout"].append(np.full(n, lay, np.int16))
            cols["patch"].append(p)
            cols["features"].append(edge_features(d, delta))
            cols["obstacles"].append(np.column_stack([h, 0 * h, 0 * h, 0 * h]).astype(np.float32))
            cols["n_attempts"].append(np.full(n, 10, np.int16))
            cols["success_rate"].append(np.where(ok, 0.9, 0.1).astype(np.float32))
            cols["energy_j"].append((55 * d + 20 * np.abs(delta) + 300 * h + rng.normal(0, 3, n)).astype(np.float32))
            cols["time_s"].append((0.8 * d + 0.3 * np.abs(delta) + 2 * h + rng.normal(0, 0.05, n)).astype(np.float32))
    return {k: np.concatenate(v) for k, v in cols.items()}


def test_split_is_by_layout():
    d = synthetic_dataset(10, layouts=4)
    s = split_by_layout(d["world"], d["layout"])
    for w in ("block", "hurdle"):
        m = d["world"] == w
        sets = {k: set(d["layout"][m & (s == k)].tolist()) for k in ("train", "val", "test")}
        assert sets == {"train": {0, 1}, "val": {2}, "test": {3}}


def test_roc_auc_matches_pair_counting():
    rng = np.random.default_rng(0)
    y = rng.uniform(size=200) < 0.4
    s = rng.normal(size=200) + y
    pos, neg = s[y], s[~y]
    brute = np.mean((pos[:, None] > neg[None, :]) + 0.5 * (pos[:, None] == neg[None, :]))
    assert roc_auc(y, s) == pytest.approx(brute)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("pred")
    data = synthetic_dataset()
    cfg = train_predictors(data, out, minutes=0.5, analytical_lb={"energy_j": 50.0, "time_s": 0.7},
                           policy_id="test-policy", source="test", max_epochs=25, lr=1e-3, log=lambda *_: None)
    return out, data, cfg


def test_training_learns_and_reports_metrics(trained):
    _, _, cfg = trained
    m = cfg["outputs"]
    assert cfg["provisional"] is False and cfg["policy"] == "test-policy"
    assert m["success_p"]["metrics"]["test"]["roc_auc"] > 0.9
    assert set(m["success_p"]["metrics"]["test"]["confusion"]) == {"tn", "fp", "fn", "tp"}
    for k in ("energy_j", "time_s"):
        assert m[k]["metrics"]["test"]["r2"] > 0.5
        assert m[k]["metrics"]["lower_bound_violations"] == 0


def test_artifacts_round_trip_and_keep_the_lower_bound(trained):
    out, data, cfg = trained
    model = PredictedCostModel.load(out)
    assert json.loads((out / "predictors.json").read_text())["outputs"]["energy_j"]["metrics"]
    for f in ("pred_vs_truth_energy_j.png", "pred_vs_truth_time_s.png", "success_confusion_roc.png"):
        assert (out / f).is_file()
    # the bound sits at the LB_QUANTILE quantile of the measured cost per metre, never above the analytical one
    d = data["features"][:, 0]
    ok = data["success_rate"] >= 0.5
    for k, lb, cap in (("energy_j", model.lb_energy_per_m, 50.0), ("time_s", model.lb_time_per_m, 0.7)):
        ratio = data[k][ok] / d[ok]
        assert lb <= cap + 1e-12
        assert np.mean(ratio < lb) <= predictors.LB_QUANTILE + 0.01
        assert cfg["outputs"][k]["metrics"]["below_bound_fraction"] == pytest.approx(np.mean(ratio < lb), abs=0.01)
    assert model.lb_energy_per_m > 0 and model.lb_time_per_m > 0
    rng = np.random.default_rng(5)
    n = 3000
    patches = rng.choice([0.0, 0.2, -1.0, 1.0], size=(n, ROWS, COLS)).astype(np.float32)
    feats = edge_features(rng.uniform(0.5, 2.5, n), rng.uniform(-2.1, 2.1, n))
    c = model.costs(patches, feats, np.zeros((n, 4), np.float32))
    assert np.all(c.energy_j >= model.lb_energy_per_m * feats[:, 0] - 1e-6)
    assert np.all(c.time_s >= model.lb_time_per_m * feats[:, 0] - 1e-6)
    assert np.all((c.success_p > 0) & (c.success_p <= 1))
    # the saved artifact is the trained model: loaded, it reproduces the test-split metrics that training computed
    # from the nets in memory (a save/load that lost or mixed up weights, scales or bounds would not)
    split = split_by_layout(data["world"], data["layout"])
    use = (data["n_attempts"] >= 3) & (data["success_rate"] >= 0.5) & (split == "test")
    got = model.forward_reference(data["patch"][use], data["features"][use])
    for k in ("energy_j", "time_s"):
        y, p = data[k][use].astype(np.float64), got[k].astype(np.float64)
        r2 = 1.0 - np.sum((y - p) ** 2) / np.sum((y - y.mean()) ** 2)
        assert cfg["outputs"][k]["metrics"]["test"]["n"] == int(use.sum())
        assert r2 == pytest.approx(cfg["outputs"][k]["metrics"]["test"]["r2"], abs=1e-4)
    assert set(got) == set(OUTPUTS)
