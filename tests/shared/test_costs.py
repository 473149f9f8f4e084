"""Cost models: stated lower bounds hold, the factored form equals the plain forward pass, artifacts round-trip."""

import numpy as np
import pytest
import torch

from s3d_shared.capability import PROVISIONAL
from s3d_shared.costs.analytical import AnalyticalCostModel, provisional_spec
from s3d_shared.costs.base import edge_features
from s3d_shared.costs.predicted import OUTPUTS, PredictedCostModel, random_provisional
from s3d_shared.patch import COLS, ROWS


def random_inputs(n, seed=0):
    rng = np.random.default_rng(seed)
    patches = rng.choice([0.0, 0.1, 0.3, -1.0, 1.0], size=(n, ROWS, COLS)).astype(np.float32)
    patches *= rng.uniform(0, 1, (n, 1, 1)).astype(np.float32)
    d = rng.uniform(0.5, 2.5, n)
    delta = rng.uniform(-2.1, 2.1, n)
    obst = np.abs(rng.normal(0, 0.2, (n, 4))).astype(np.float32)
    return patches, edge_features(d, delta), obst


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lower_bounds_hold_on_random_inputs(seed):
    patches, feats, obst = random_inputs(3000, seed)
    d = feats[:, 0]
    torch.manual_seed(seed)
    for model in (AnalyticalCostModel(provisional_spec(PROVISIONAL)), random_provisional(seed)):
        c = model.costs(patches, feats, obst)
        assert np.all(c.energy_j >= model.lb_energy_per_m * d - 1e-6)
        assert np.all(c.time_s >= model.lb_time_per_m * d - 1e-6)
        assert np.all((c.success_p > 0) & (c.success_p <= 1.0))
        assert model.lb_energy_per_m > 0 and model.lb_time_per_m > 0


def test_factored_predicted_equals_forward_reference():
    patches, feats, _ = random_inputs(257, 5)
    m = random_provisional(3)
    ref = m.forward_reference(patches, feats)
    ctx = m.encode(patches)
    fac = m.transition_costs(ctx, feats)
    for k in OUTPUTS:
        np.testing.assert_allclose(fac[k], ref[k], rtol=1e-4, atol=1e-4)
    # one context row broadcast over many transitions (how the planner calls it)
    one = m.transition_costs(ctx[:1], feats)
    ref1 = m.forward_reference(np.repeat(patches[:1], len(feats), 0), feats)
    np.testing.assert_allclose(one["energy_j"], ref1["energy_j"], rtol=1e-4, atol=1e-4)


def test_predictor_artifacts_round_trip(tmp_path):
    m = random_provisional(7)
    m.save(tmp_path)
    m2 = PredictedCostModel.load(tmp_path)
    patches, feats, _ = random_inputs(50, 9)
    a, b = m.forward_reference(patches, feats), m2.forward_reference(patches, feats)
    for k in OUTPUTS:
        np.testing.assert_allclose(a[k], b[k])
    assert m2.info()["provisional"] is True


def test_analytical_rejects_negative_coefficients():
    spec = provisional_spec(PROVISIONAL)
    spec["energy_j"]["coef"]["abs_delta"] = -1.0
    with pytest.raises(ValueError, match="non-negative"):
        AnalyticalCostModel(spec)


def test_analytical_costs_grow_with_obstacles_and_turns():
    m = AnalyticalCostModel(provisional_spec(PROVISIONAL))
    feats = edge_features(np.array([1.0, 1.0, 1.0]), np.array([0.0, 1.0, 0.0]))
    obst = np.array([[0, 0, 0, 0], [0, 0, 0, 0], [0.15, 0, 0, 0]], np.float32)
    c = m.costs(np.zeros((3, ROWS, COLS), np.float32), feats, obst)
    assert c.energy_j[1] > c.energy_j[0] and c.energy_j[2] > c.energy_j[0]
    assert c.success_p[0] > 0.9
