"""Success calibration (issue 15): PAV against brute force, Platt recovering a known map, ECE/Brier by hand, JSON
round trips, the committed predictors applying a calibration file at load, and the plan-level aggregation."""

import itertools
import json
import shutil

import numpy as np
import pytest

from s3d_shared.capability import models_dir
from s3d_shared.costs.base import edge_features
from s3d_shared.costs.calibration import (
    EDGE_FILE,
    EdgeCalibration,
    PlanCalibration,
    brier,
    calibration_metrics,
    ece,
    load_edge_calibration,
    load_plan_calibration,
    logit,
    pav,
    sigmoid,
)
from s3d_shared.costs.predicted import PredictedCostModel
from s3d_shared.patch import COLS, ROWS


def _expand(vals, ends):
    out, lo = [], 0
    for v, e in zip(vals, ends, strict=True):
        out += [v] * (e - lo)
        lo = e
    return np.array(out)


def _brute_isotonic(y, w):
    """The best non-decreasing step fit over every partition into consecutive blocks (small n only)."""
    n, best = len(y), (np.inf, None)
    for cuts in itertools.product([0, 1], repeat=n - 1):
        ends = [i + 1 for i, c in enumerate(cuts) if c] + [n]
        lo, vals = 0, []
        for e in ends:
            vals.append(np.average(y[lo:e], weights=w[lo:e]))
            lo = e
        if np.all(np.diff(vals) >= -1e-12):
            fit = _expand(vals, ends)
            err = float(np.sum(w * (y - fit) ** 2))
            if err < best[0] - 1e-12:
                best = (err, fit)
    return best[1]


@pytest.mark.parametrize("seed", range(6))
def test_pav_is_the_least_squares_monotone_fit(seed):
    rng = np.random.default_rng(seed)
    y, w = rng.uniform(0, 1, 8), rng.uniform(0.5, 3, 8)
    vals, wts, ends = pav(y, w)
    fit = _expand(vals, ends)
    assert np.all(np.diff(vals) > 0) and ends[-1] == len(y)
    np.testing.assert_allclose(wts.sum(), w.sum())
    np.testing.assert_allclose(fit, _brute_isotonic(y, w), atol=1e-9)


def test_ece_and_brier_by_hand():
    p = np.array([0.1, 0.15, 0.9])
    rate = np.array([0.0, 0.5, 1.0])
    w = np.array([2.0, 2.0, 4.0])
    # bin 1: mean p 0.125, rate 0.25 (weight 4); bin 9: p 0.9, rate 1 (weight 4)
    assert ece(p, rate, w) == pytest.approx((4 * 0.125 + 4 * 0.1) / 8)
    # per trial: (p - r)^2 + r(1 - r)
    assert brier(p, rate, w) == pytest.approx((2 * 0.01 + 2 * (0.35 ** 2 + 0.25) + 4 * 0.01) / 8)
    m = calibration_metrics(p, rate, w)
    assert m["trials"] == 8 and [b["n"] for b in m["bins"]] == [2, 1]
    assert ece(np.array([0.3, 0.7]), np.array([0.3, 0.7])) == pytest.approx(0.0)


def test_platt_recovers_a_known_distortion_and_isotonic_calibrates():
    rng = np.random.default_rng(0)
    z = rng.normal(0, 2.5, 20000)
    p_raw = sigmoid(z)
    true_p = sigmoid(0.5 * z - 1.0)  # the classifier is over-confident and optimistic
    trials = np.full(len(z), 10.0)
    rate = rng.binomial(10, true_p) / 10.0
    platt = EdgeCalibration.fit("platt", p_raw, rate, trials)
    assert platt.a == pytest.approx(0.5, abs=0.03) and platt.b == pytest.approx(-1.0, abs=0.05)
    iso = EdgeCalibration.fit("isotonic", p_raw, rate, trials)
    assert np.all(np.diff(iso.apply(np.sort(p_raw))) >= -1e-12)  # monotone: edge rankings are kept
    for cal in (platt, iso):
        assert ece(cal.apply(p_raw), rate, trials) < 0.02 < ece(p_raw, rate, trials)
        out = cal.apply(np.array([0.0, 1e-30, 0.5, 1.0]))
        assert np.all((out > 0) & (out < 1))  # -log p finite and >= 0


def test_calibration_json_round_trip_and_schema(tmp_path):
    cal = EdgeCalibration("isotonic", (-2.0, 0.0, 3.0), (0.1, 0.4, 0.95), metrics={"test_after": {"ece": 0.02}})
    back = EdgeCalibration.from_json(json.loads(json.dumps(cal.to_json())))
    p = np.linspace(0.01, 0.99, 7)
    np.testing.assert_allclose(back.apply(p), cal.apply(p))
    assert back.info()["ece"] == 0.02 and back.info()["loaded"]
    with pytest.raises(ValueError, match="schema"):
        EdgeCalibration.from_json({"schema": "other", "method": "platt"})
    with pytest.raises(ValueError, match="length"):
        EdgeCalibration.from_json({**cal.to_json(), "knots_p": [0.1]})
    assert load_edge_calibration(tmp_path) is None and load_plan_calibration(tmp_path) is None


def _uncalibrated_predictors(d):
    """The committed predictors' nets, without any calibration file, copied into ``d`` (skips when none)."""
    src = models_dir() / "predictors"
    if not (src / "predictors.json").is_file():
        pytest.skip("no trained predictors committed")
    for f in ("predictors.json", "energy.pt", "time.pt", "success.pt"):
        shutil.copy(src / f, d / f)


def test_the_predictor_applies_a_calibration_next_to_it_at_the_success_output(tmp_path):
    _uncalibrated_predictors(tmp_path)
    raw = PredictedCostModel.load(tmp_path)
    assert raw.calibration is None and raw.info()["calibration"] == {"loaded": False}
    cal = EdgeCalibration("platt", a=0.6, b=-0.4, metrics={"test_after": {"ece": 0.03}, "test_before": {"ece": 0.1}})
    (tmp_path / EDGE_FILE).write_text(json.dumps(cal.to_json()))
    model = PredictedCostModel.load(tmp_path)
    rng = np.random.default_rng(1)
    patches = rng.uniform(-0.2, 0.4, (16, ROWS, COLS)).astype(np.float32)
    feats = edge_features(rng.uniform(0.5, 2.5, 16), rng.uniform(-2, 2, 16))
    a, b = raw.costs(patches, feats), model.costs(patches, feats)
    np.testing.assert_allclose(b.success_p, cal.apply(a.success_p), rtol=1e-6)
    np.testing.assert_allclose(b.energy_j, a.energy_j)  # only the success output changes
    np.testing.assert_allclose(model.forward_reference(patches, feats)["success_p"], b.success_p, rtol=1e-4)
    info = model.info()["calibration"]
    assert info["loaded"] and info["method"] == "platt" and info["ece"] == 0.03 and info["ece_before"] == 0.1


def test_plan_aggregation_learns_what_correlated_edges_do():
    """Plans whose edges fail together (one shared draw decides the run): Π p is pessimistic, min p is closer;
    the learned aggregation fitted on such plans beats Π p on fresh ones."""
    rng = np.random.default_rng(0)

    def plans(n):
        eps, rates = [], []
        for _ in range(n):
            k = rng.integers(2, 12)
            p = rng.uniform(0.6, 1.0, k)
            eps.append(p)
            rates.append(rng.binomial(10, p.min()) / 10)  # comonotone edges: P(all) = min p
        return eps, np.array(rates)

    fit_p, fit_r = plans(200)
    pc = PlanCalibration.fit(fit_p, fit_r, np.full(200, 10.0))
    ev_p, ev_r = plans(200)
    w = np.full(200, 10.0)
    prod = np.array([np.prod(p) for p in ev_p])
    learned = np.array([pc.predict(p) for p in ev_p])
    assert ece(learned, ev_r, w) < 0.5 * ece(prod, ev_r, w)
    back = PlanCalibration.from_json(json.loads(json.dumps(pc.to_json())))
    assert back.predict(ev_p[0]) == pytest.approx(pc.predict(ev_p[0]))
    with pytest.raises(ValueError, match="features"):
        PlanCalibration.from_json({**pc.to_json(), "coef": [1.0]})


def test_product_map_recovers_a_known_map_and_inverts_for_min_success():
    """Plans whose measured success is σ(a + b·logit Π p): the fit finds (a, b), ``product_threshold`` is the inverse
    of ``success_of_product``, and the map survives its JSON round trip (b ≤ 0 is refused: it must be monotone)."""
    rng = np.random.default_rng(4)
    prod = rng.uniform(0.3, 0.999, 4000)
    a, b = -0.4, 0.6
    k = 200
    rate = rng.binomial(k, sigmoid(a + b * logit(prod))) / k
    fa, fb = PlanCalibration.fit_product_map(prod, rate, np.full(len(prod), float(k)), l2=1e-6)
    assert fa == pytest.approx(a, abs=0.05) and fb == pytest.approx(b, abs=0.03)
    pc = PlanCalibration((0.0, 0.0, 0.0, 0.0), product_map=(a, b))
    for ms in (0.2, 0.5, 0.9, 0.97):
        th = pc.product_threshold(ms)
        assert pc.success_of_product(th) == pytest.approx(ms, abs=1e-9)
        assert pc.success_of_product(th * 0.999) < ms <= pc.success_of_product(min(1.0, th * 1.0001)) + 1e-12
    assert pc.product_threshold(0.0) == 0.0 and pc.product_threshold(1.0) == 1.0
    assert PlanCalibration((0.0, 0.0, 0.0, 0.0)).product_threshold(0.9) == 0.9  # no map: Π p itself
    back = PlanCalibration.from_json(json.loads(json.dumps(pc.to_json())))
    assert back.product_map == (a, b)
    bad = {**pc.to_json(), "product_map": {"a": 0.0, "b": 0.0}}
    with pytest.raises(ValueError, match="product_map"):
        PlanCalibration.from_json(bad)


def test_product_threshold_never_refuses_what_every_plan_is_stated_to_reach():
    pc = PlanCalibration((0.0, 0.0, 0.0, 0.0), product_map=(0.035, 0.483))
    floor = pc.success_of_product(0.0)  # the least success any plan is stated (Π p clipped at P_MIN)
    assert floor > 1e-3
    assert pc.product_threshold(floor * 0.5) == 0.0 and pc.product_threshold(floor) == 0.0
    assert pc.product_threshold(floor * 2) > 0.0


def test_relief_calibration_maps_only_edges_that_cross_relief_and_round_trips(tmp_path):
    from s3d_shared.costs.calibration import (
        RELIEF_FILE,
        RELIEF_MIN_M,
        ReliefCalibration,
        edge_relief_m,
        load_relief_calibration,
    )

    rng = np.random.default_rng(4)
    p = rng.uniform(0.9, 0.999, 4000)
    rate = (rng.random(4000) < 0.95 * p).astype(float)  # relief edges: 95 % of what the edge calibration says
    rel = ReliefCalibration.fit(p, rate, np.ones(4000))
    obst = np.zeros((4, 4))
    obst[1, 0], obst[2, 3], obst[3, 2] = RELIEF_MIN_M, 0.3, RELIEF_MIN_M - 1e-3  # climb up, hurdle, a small gap
    relief = edge_relief_m(obst)
    assert relief.tolist() == [0.0, RELIEF_MIN_M, 0.3, RELIEF_MIN_M - 1e-3]
    q = np.full(4, 0.99)
    out = rel.apply(q, relief)
    assert out[0] == out[3] == 0.99  # flat edges (and relief below the threshold) keep their p
    assert out[1] == out[2] and abs(out[1] - 0.95 * 0.99) < 0.02  # relief edges: what the data measured
    assert np.all(np.diff(rel.apply(np.linspace(0.5, 0.999, 50), np.ones(50))) >= 0)  # increasing in p
    assert rel.apply(q, None).tolist() == q.tolist()
    back = ReliefCalibration.from_json(json.loads(json.dumps(rel.to_json())))
    np.testing.assert_allclose(back.apply(q, relief), out)
    with pytest.raises(ValueError, match="schema"):
        ReliefCalibration.from_json({**rel.to_json(), "schema": "other"})
    with pytest.raises(ValueError, match="increasing"):
        ReliefCalibration.from_json({**rel.to_json(), "knots_p": list(rel.knots_p)[::-1]})
    with pytest.raises(ValueError, match="one length"):
        ReliefCalibration.from_json({**rel.to_json(), "knots_p": [0.5]})
    assert load_relief_calibration(tmp_path) is None
    (tmp_path / RELIEF_FILE).write_text(json.dumps(rel.to_json()))
    assert load_relief_calibration(tmp_path).knots_p == rel.knots_p


def test_the_predictor_applies_the_relief_calibration_with_the_obstacles(tmp_path):
    from s3d_shared.costs.calibration import RELIEF_FILE, ReliefCalibration

    _uncalibrated_predictors(tmp_path)
    rel = ReliefCalibration((-5.0, 0.0, 8.0), (0.001, 0.3, 0.9))
    (tmp_path / RELIEF_FILE).write_text(json.dumps(rel.to_json()))
    assert PredictedCostModel.load(tmp_path).relief_calibration is None  # only on top of an edge calibration
    cal = EdgeCalibration("platt", a=0.6, b=-0.4)
    (tmp_path / EDGE_FILE).write_text(json.dumps(cal.to_json()))
    model = PredictedCostModel.load(tmp_path)
    assert model.relief_calibration is not None and model.info()["relief_calibration"]["loaded"]
    rng = np.random.default_rng(1)
    patches = rng.uniform(-0.2, 0.4, (16, ROWS, COLS)).astype(np.float32)
    feats = edge_features(rng.uniform(0.5, 2.5, 16), rng.uniform(-2, 2, 16))
    obst = np.zeros((16, 4), np.float32)
    obst[::2, 0] = 0.2  # every other edge climbs 0.2 m
    flat, mixed = model.costs(patches, feats), model.costs(patches, feats, obst)
    np.testing.assert_allclose(mixed.success_p[1::2], flat.success_p[1::2])
    np.testing.assert_allclose(mixed.success_p[::2], rel.apply(flat.success_p[::2], np.full(8, 0.2)), rtol=1e-6)
    # the map moves every climbing edge (which way depends on the committed net's p: these knots lower p > 0.5 and
    # raise some low ones, so the direction is pinned on the map alone, not on the net's outputs)
    assert np.all(np.abs(mixed.success_p[::2] - flat.success_p[::2]) > 1e-4)
    p_in = np.array([0.6, 0.9, 0.99], np.float32)
    assert np.all(rel.apply(p_in, np.full(3, 0.2)) < p_in)
    np.testing.assert_allclose(model.forward_reference(patches, feats, obst)["success_p"], mixed.success_p,
                               rtol=1e-4)


def test_isotonic_pools_equal_p_before_fitting():
    from s3d_shared.costs.calibration import fit_isotonic

    xs, ys = fit_isotonic(np.full(4, 0.99), np.array([0.2, 0.6, 0.8, 1.0]), np.array([1.0, 1.0, 1.0, 2.0]))
    assert len(xs) == 1 and ys[0] == pytest.approx((0.2 + 0.6 + 0.8 + 2.0) / 5)
    xs, ys = fit_isotonic(np.array([0.5, 0.9, 0.9]), np.array([0.3, 1.0, 0.0]), np.ones(3))
    assert len(xs) == 2 and ys == pytest.approx([0.3, 0.5])


@pytest.mark.parametrize("bad", [{"knots_p": "01"}, {"knots_logit": "12"}, {"knots_p": [True, 0.5]},
                                 {"relief_min_m": 0.0}, {"relief_min_m": "0.05"}, {"metrics": [1]},
                                 {"knots_p": [0.2, 1.5]}, {"knots_logit": [0.0, float("nan")]}])
def test_relief_calibration_rejects_malformed_files(bad):
    from s3d_shared.costs.calibration import ReliefCalibration

    good = ReliefCalibration((0.0, 2.0), (0.5, 0.9)).to_json()
    ReliefCalibration.from_json(good)
    with pytest.raises(ValueError):
        ReliefCalibration.from_json({**good, **bad})


def test_edge_relief_needs_four_obstacle_columns():
    from s3d_shared.costs.calibration import edge_relief_m

    assert edge_relief_m(np.zeros((0, 4))).shape == (0,)
    for shape in ((4,), (3, 3)):
        with pytest.raises(ValueError, match="obstacles"):
            edge_relief_m(np.zeros(shape))
