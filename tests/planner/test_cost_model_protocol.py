"""Both cost models implement ``EdgeCostModel``, the interface the planner is typed against, and the planner needs
nothing beyond it."""

import inspect

import numpy as np
import pytest

from s3d_planner.core.planner import PlanQuery, plan
from s3d_shared.costs.analytical import AnalyticalCostModel
from s3d_shared.costs.base import OUTPUTS, EdgeCostModel, edge_features
from s3d_shared.costs.predicted import PredictedCostModel
from s3d_shared.maps import MapCanvas
from s3d_shared.patch import COLS, ROWS

MEMBERS = {"needs_patches", "lb_energy_per_m", "lb_time_per_m", "encode", "transition_costs", "info"}


def protocol_members():
    methods = {k for k, v in vars(EdgeCostModel).items() if callable(v) and not k.startswith("_")}
    return set(EdgeCostModel.__annotations__) | methods


def test_protocol_has_exactly_what_the_planner_calls():
    assert protocol_members() == MEMBERS


@pytest.fixture(params=["analytical", "predicted"])
def model(request, analytical, predicted):
    return {"analytical": analytical, "predicted": predicted}[request.param]


def test_models_declare_and_satisfy_the_protocol(model):
    assert EdgeCostModel in AnalyticalCostModel.__mro__ and EdgeCostModel in PredictedCostModel.__mro__  # declared
    assert isinstance(model, EdgeCostModel)
    assert isinstance(model.needs_patches, bool)
    assert isinstance(model.lb_energy_per_m, float) and isinstance(model.lb_time_per_m, float)
    for name in ("encode", "transition_costs", "info"):
        want = list(inspect.signature(getattr(EdgeCostModel, name)).parameters.values())[1:]
        have = list(inspect.signature(getattr(model, name)).parameters.values())
        assert [p.name for p in have[:len(want)]] == [p.name for p in want], name
        for w, h in zip(want, have):
            if w.default is not inspect.Parameter.empty:
                assert h.default is not inspect.Parameter.empty, (name, w.name)
        assert all(p.default is not inspect.Parameter.empty for p in have[len(want):]), name


def test_models_return_the_documented_shapes(model):
    n = 7
    rng = np.random.default_rng(0)
    patches = rng.uniform(-0.2, 0.2, (n, ROWS, COLS)).astype(np.float32)
    feats = edge_features(rng.uniform(0.5, 2.5, n), rng.uniform(-2.0, 2.0, n))
    obst = np.zeros((n, 4), np.float32)
    ctx = model.encode(patches, OUTPUTS)
    assert ctx.shape[0] == n and ctx.dtype == np.float32
    assert (ctx.shape[1] == 0) == (not model.needs_patches)
    for rows in (ctx, ctx[:1]):  # one row per transition, or one shared by all
        out = model.transition_costs(rows, feats, obst, OUTPUTS)
        assert set(out) == set(OUTPUTS)
        assert all(v.shape == (n,) and v.dtype == np.float64 for v in out.values())
        assert np.all(out["energy_j"] >= model.lb_energy_per_m * feats[:, 0] - 1e-6)
        assert np.all(out["time_s"] >= model.lb_time_per_m * feats[:, 0] - 1e-6)
        assert np.all((out["success_p"] > 0) & (out["success_p"] <= 1))
    assert set(model.transition_costs(ctx, feats, obst, ("time_s",))) == {"time_s"}
    info = model.info()
    assert info["lb_energy_per_m"] == model.lb_energy_per_m and "provisional" in info


class LengthCost:
    """The smallest EdgeCostModel: 2 J and 1 s per metre plus 0.5 s per radian of turn, always succeeds."""

    needs_patches = False
    lb_energy_per_m = 2.0
    lb_time_per_m = 1.0

    def encode(self, patches, which=OUTPUTS):
        return np.zeros((len(patches), 0), np.float32)

    def transition_costs(self, ctx, features, obstacles, which=OUTPUTS):
        d = features[:, 0].astype(np.float64)
        out = {"energy_j": 2.0 * d, "time_s": d + 0.5 * np.abs(features[:, 1]), "success_p": np.ones(len(d))}
        return {k: out[k] for k in which}

    def info(self):
        return {"name": "length", "lb_energy_per_m": 2.0, "lb_time_per_m": 1.0, "provisional": True}


def test_planner_runs_on_any_protocol_implementation(cap):
    model = LengthCost()
    assert isinstance(model, EdgeCostModel)
    m = MapCanvas(6.0, 6.0).build("flat6")
    r = plan(m, cap, model, PlanQuery(start=(1.0, 1.0, 0.0), goal=(5.0, 5.0), objective="energy", samples=150))
    length = sum(np.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(r.waypoints, r.waypoints[1:]))
    assert r.objective_cost == pytest.approx(2.0 * length)
    assert r.totals["energy_j"] == pytest.approx(r.objective_cost) and r.totals["success_p"] == 1.0
