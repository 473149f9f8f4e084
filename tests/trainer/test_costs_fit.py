"""Analytical fit: NNLS recovers known non-negative coefficients, logistic limits are recovered, the spec loads."""

import numpy as np
import pytest

from s3d_shared.capability import PROVISIONAL
from s3d_shared.costs.analytical import BASIS, AnalyticalCostModel, basis_matrix
from s3d_shared.costs.base import edge_features
from s3d_shared.patch import COLS, ROWS
from s3d_trainer.costs.collect import STATUS_CODES
from s3d_trainer.costs.fit_analytical import (
    SERIES,
    experiment_inputs,
    experiments,
    fit_logistic_limit,
    fit_nnls,
    fit_spec,
)

TRUE = {"d": 70.0, "abs_delta": 25.0, "delta2": 8.0, "d_abs_delta": 5.0, "climb_up_m": 400.0, "climb_down_m2": 600.0,
        "gap_m": 300.0, "hurdle_m": 500.0, "hurdle_m2": 200.0}


def synthetic(n, seed, noise=0.0):
    rng = np.random.default_rng(seed)
    feats = edge_features(rng.uniform(0.5, 2.5, n), rng.uniform(-2.1, 2.1, n))
    obst = np.zeros((n, 4), np.float32)
    kind = rng.integers(0, 5, n)  # one obstacle type (or none) per sample, as in the experiments
    for k in range(4):
        obst[kind == k, k] = rng.uniform(0.0, 0.5, int(np.sum(kind == k)))
    c = np.array([TRUE.get(b, 0.0) for b in BASIS])
    y = basis_matrix(feats, obst) @ c
    return feats, obst, y + noise * rng.normal(size=n)


def test_nnls_recovers_known_coefficients():
    feats, obst, y = synthetic(600, 0)
    coef, m = fit_nnls(feats, obst, y)
    for b in BASIS:
        assert coef[b] >= 0.0
        assert coef[b] == pytest.approx(TRUE.get(b, 0.0), abs=1e-3 * max(1.0, TRUE.get(b, 0.0)))
    assert m["r2"] > 0.999999 and m["rmse"] < 1e-6 * np.std(y) + 1e-6


def test_nnls_with_noise_stays_non_negative_and_close():
    feats, obst, y = synthetic(2000, 1, noise=5.0)
    coef, m = fit_nnls(feats, obst, y)
    assert min(coef.values()) >= 0.0
    assert coef["d"] == pytest.approx(TRUE["d"], rel=0.05)
    assert coef["climb_up_m"] == pytest.approx(TRUE["climb_up_m"], rel=0.1)
    assert 4.0 < m["rmse"] < 6.0


def test_logistic_limit_recovers_the_threshold():
    s = np.linspace(0.05, 0.6, 12)
    rates = 1.0 / (1.0 + np.exp(-(0.33 - s) / 0.03))
    lim, wid, note = fit_logistic_limit(s, rates)
    assert lim == pytest.approx(0.33, abs=0.01) and wid == pytest.approx(0.03, rel=0.3) and note == "least squares"
    lim, _, note = fit_logistic_limit(s, np.ones_like(s))
    assert lim > s.max() and "beyond" in note


def test_fit_spec_from_synthetic_experiments_gives_a_valid_lower_bounded_model():
    exps = experiments(PROVISIONAL)
    assert {e.series for e in exps} == set(SERIES)
    feats, obst = map(np.stack, zip(*(experiment_inputs(e, PROVISIONAL) for e in exps), strict=True))
    k = 10
    c_e = np.array([TRUE.get(b, 0.0) for b in BASIS])
    e = np.repeat((basis_matrix(feats, obst) @ c_e)[:, None], k, 1)
    rng = np.random.default_rng(0)
    # synthetic outcomes: obstacles above 0.2 m fail
    fail = (obst.max(axis=1) > 0.2)[:, None] & np.ones((1, k), bool)
    st = np.where(fail, STATUS_CODES["fell"], STATUS_CODES["reached"]).astype(np.int8)
    data = {"series": np.array([x.series for x in exps]), "value": np.array([x.value for x in exps]),
            "turn_d_m": np.array([x.turn_d_m for x in exps]), "features": feats, "obstacles": obst,
            "trial_energy_j": e + rng.normal(0, 1, e.shape), "trial_energy_signed_j": 0.5 * e,
            "trial_time_s": e / 100.0, "trial_status": st}
    spec = fit_spec(data, PROVISIONAL, "test-policy", "test")
    model = AnalyticalCostModel(spec)  # validates schema + non-negativity
    assert spec["provisional"] is False and spec["policy"] == "test-policy"
    assert spec["energy_j"]["coef"]["d"] == pytest.approx(TRUE["d"], rel=0.05)
    for feat in ("climb_up_m", "gap_m", "hurdle_m"):
        assert 0.1 < spec["success"]["obstacles"][feat]["limit"] < 0.3
    rng = np.random.default_rng(1)
    n = 2000
    f = edge_features(rng.uniform(0.5, 2.5, n), rng.uniform(-2.1, 2.1, n))
    o = np.abs(rng.normal(0, 0.3, (n, 4))).astype(np.float32)
    c = model.costs(np.zeros((n, ROWS, COLS), np.float32), f, o)
    assert np.all(c.energy_j >= model.lb_energy_per_m * f[:, 0] - 1e-9) and model.lb_energy_per_m > 0
    assert np.all(c.time_s >= model.lb_time_per_m * f[:, 0] - 1e-9) and model.lb_time_per_m > 0
    assert np.all((c.success_p > 0) & (c.success_p <= 1))
