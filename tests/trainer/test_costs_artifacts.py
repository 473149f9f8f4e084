"""The committed cost artifacts load the way the planner loads them, keep their lower bounds on random inputs, and
the manifest says which policy made them."""

import json

import numpy as np
import pytest

from s3d_shared.capability import REPO_ROOT
from s3d_shared.costs.analytical import AnalyticalCostModel
from s3d_shared.costs.base import edge_features
from s3d_shared.costs.predicted import PredictedCostModel
from s3d_shared.patch import COLS, ROWS

MODELS = REPO_ROOT / "models"


def random_inputs(n, seed):
    rng = np.random.default_rng(seed)
    patches = rng.choice([0.0, 0.1, 0.3, -1.0, 1.0], size=(n, ROWS, COLS)).astype(np.float32)
    patches *= rng.uniform(0, 1, (n, 1, 1)).astype(np.float32)
    feats = edge_features(rng.uniform(0.05, 3.0, n), rng.uniform(-np.pi, np.pi, n))
    obst = np.abs(rng.normal(0, 0.3, (n, 4))).astype(np.float32)
    return patches, feats, obst


def _manifest():
    p = MODELS / "manifest.json"
    return json.loads(p.read_text()) if p.is_file() else {}


@pytest.mark.skipif(not (MODELS / "analytical.json").is_file(), reason="no committed models/analytical.json")
def test_committed_analytical_model_loads_and_bounds_hold():
    m = AnalyticalCostModel.load(MODELS / "analytical.json")
    assert m.spec["schema"] == "s3d.analytical/1" and m.spec["policy"]
    patches, feats, obst = random_inputs(5000, 0)
    c = m.costs(patches, feats, obst)
    assert m.lb_energy_per_m > 0 and m.lb_time_per_m > 0
    assert np.all(c.energy_j >= m.lb_energy_per_m * feats[:, 0] - 1e-9)
    assert np.all(c.time_s >= m.lb_time_per_m * feats[:, 0] - 1e-9)
    entry = _manifest().get("analytical")
    assert entry and entry["policy"]["id"] == m.spec["policy"]


@pytest.mark.skipif(not (MODELS / "predictors" / "predictors.json").is_file(), reason="no committed predictors")
def test_committed_predictors_load_and_bounds_hold():
    m = PredictedCostModel.load(MODELS / "predictors")
    patches, feats, obst = random_inputs(3000, 1)
    c = m.costs(patches, feats, obst)
    assert m.lb_energy_per_m > 0 and m.lb_time_per_m > 0
    assert np.all(c.energy_j >= m.lb_energy_per_m * feats[:, 0] - 1e-6)
    assert np.all(c.time_s >= m.lb_time_per_m * feats[:, 0] - 1e-6)
    assert np.all((c.success_p > 0) & (c.success_p <= 1))
    a = MODELS / "analytical.json"
    if a.is_file() and not json.loads(a.read_text()).get("provisional", True):
        am = AnalyticalCostModel.load(a)  # the predictor's bound never exceeds the analytical one
        assert m.lb_energy_per_m <= am.lb_energy_per_m + 1e-9 and m.lb_time_per_m <= am.lb_time_per_m + 1e-9
    entry = _manifest().get("predictors")
    assert entry and entry["policy"] and entry["metrics"]


@pytest.mark.skipif(not (MODELS / "datasets" / "costs" / "summary.json").is_file(), reason="no committed datasets")
def test_committed_datasets_are_small_and_described():
    root = MODELS / "datasets"
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    assert size < 20e6
    assert (root / "costs" / "DATASHEET.md").is_file()
    assert _manifest().get("cost_datasets", {}).get("policy")


def test_manifest_keeps_no_copy_of_the_capability_limits():
    """The limits live in capability.json only (a hand-kept copy in the manifest went stale: 0.4/0.6/0.7/0.0 vs
    the measured 0.6/0.6/0.9/0.4)."""
    entry = _manifest().get("capability", {})
    assert "limits" not in entry
    assert (MODELS / entry.get("file", "capability.json")).is_file()


def test_manifest_policy_hash_is_the_committed_policy():
    import hashlib

    entry = _manifest().get("policy", {})
    data = (MODELS / entry.get("file", "policy/policy.npz")).read_bytes()
    assert entry.get("sha256") == hashlib.sha256(data).hexdigest()
