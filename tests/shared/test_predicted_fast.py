"""The learned cost model's fast per-transition path (numpy float32, pre-extracted weights flushed of subnormals)
against the torch nets it is taken from: on random inputs, and on real plans (same states, same costs)."""

import numpy as np
import pytest
import torch

from s3d_planner.core.planner import PlanQuery, plan
from s3d_shared.costs.base import edge_features
from s3d_shared.costs.predicted import EMBED, HEAD_HIDDEN, OUTPUTS, PredictedCostModel, random_provisional
from s3d_shared.patch import COLS, ROWS
from tests.helpers import clutter

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def shipped():
    """The shipped predictors, with their success calibration (their weights hold subnormals)."""
    return PredictedCostModel.load()


def models(shipped):
    return [shipped, random_provisional(4)]


def random_inputs(n, seed=0):
    rng = np.random.default_rng(seed)
    patches = rng.choice([0.0, 0.1, 0.3, -1.0, 1.0], size=(n, ROWS, COLS)).astype(np.float32)
    patches *= rng.uniform(0, 1, (n, 1, 1)).astype(np.float32)
    return patches, edge_features(rng.uniform(0.5, 2.5, n), rng.uniform(-2.1, 2.1, n))


class TorchHead(PredictedCostModel):
    """The same nets and calibration with the factored form evaluated in torch, layer by layer (the reference)."""

    def __init__(self, base: PredictedCostModel) -> None:
        self.__dict__.update(base.__dict__)
        self.__dict__.pop("_s3d_fingerprint", None)

    @torch.no_grad()
    def encode(self, patches, which=OUTPUTS, batch=4096):
        p = torch.from_numpy(np.asarray(patches, np.float32) / self.patch_scale)
        out = np.zeros((len(patches), len(OUTPUTS) * HEAD_HIDDEN), np.float32)
        for i, k in enumerate(OUTPUTS):
            if k in which:
                net = self.nets[k]
                w = net.head1.weight[:, :EMBED]
                out[:, i * HEAD_HIDDEN:(i + 1) * HEAD_HIDDEN] = (net.embed(p) @ w.T + net.head1.bias).numpy()
        return out

    @torch.no_grad()
    def transition_costs(self, ctx, features, obstacles=None, which=OUTPUTS):
        f = torch.from_numpy(self.normalise_features(features))
        d = features[:, 0].astype(np.float64)
        out = {}
        for i, k in enumerate(OUTPUTS):
            if k not in which:
                continue
            net = self.nets[k]
            c = torch.from_numpy(np.ascontiguousarray(ctx[:, i * HEAD_HIDDEN:(i + 1) * HEAD_HIDDEN]))
            h = torch.relu(c + torch.relu(net.feat_fc(f)) @ net.head1.weight[:, EMBED:].T)
            raw = net.out(torch.relu(net.head2(h))).squeeze(1).numpy().astype(np.float64)
            out[k] = self._success(raw) if k == "success_p" else self.lb[k] * d + self.scale[k] * np.logaddexp(0, raw)
        return out


def unflushed_raw(model, k, ctx, feats):
    """The numpy head as it was before the fast path: weights as trained (subnormals kept), fresh temporaries."""
    net = model.nets[k]
    sd = {n: v.numpy().astype(np.float32) for n, v in net.state_dict().items()}
    w = sd["feat_fc.weight"].T
    wfeat = (w / model.feat_std[:, None]).astype(np.float32)
    bfeat = (sd["feat_fc.bias"] - (model.feat_mean / model.feat_std) @ w).astype(np.float32)
    f = np.maximum(feats @ wfeat + bfeat, 0.0)
    h = np.maximum(ctx + f @ sd["head1.weight"][:, EMBED:].T.copy(), 0.0)
    h = np.maximum(h @ sd["head2.weight"].T.copy() + sd["head2.bias"], 0.0)
    return h @ sd["out.weight"].T.copy()[:, 0] + float(sd["out.bias"][0])


def test_shipped_weights_have_subnormals_and_the_fast_head_has_none(shipped):
    tiny = np.finfo(np.float32).tiny
    if not shipped.config.get("provisional"):
        assert any(((v.numpy() != 0) & (np.abs(v.numpy()) < tiny)).any()
                   for net in shipped.nets.values() for v in net.state_dict().values())
    for h in shipped._heads.values():
        for a in (h.wp, h.wf, h.b1, h.wfeat, h.bfeat, h.w2, h.b2, h.w3):
            assert a.dtype == np.float32 and (a.flags.c_contiguous or a.flags.f_contiguous)
            assert not ((a != 0) & (np.abs(a) < tiny)).any()


@pytest.mark.parametrize("seed", [0, 1])
def test_fast_path_equals_the_torch_forward_pass(shipped, seed):
    patches, feats = random_inputs(700, seed)
    for m in models(shipped):
        ref = m.forward_reference(patches, feats)  # the plain torch CostNet forward (+ calibration)
        ctx = m.encode(patches)
        fast = m.transition_costs(ctx, feats)
        layered = TorchHead(m).transition_costs(TorchHead(m).encode(patches), feats)
        for k in OUTPUTS:
            np.testing.assert_allclose(fast[k], ref[k], rtol=1e-5, atol=1e-7)
            np.testing.assert_allclose(fast[k], layered[k], rtol=1e-5, atol=1e-7)
        # one context row broadcast over many transitions, and a single output
        one = m.transition_costs(ctx[:1], feats, None, ("energy_j",))
        assert set(one) == {"energy_j"}
        ref1 = m.forward_reference(np.repeat(patches[:1], len(feats), 0), feats)
        np.testing.assert_allclose(one["energy_j"], ref1["energy_j"], rtol=1e-5)


def test_calibration_is_applied_at_the_success_output(shipped):
    patches, feats = random_inputs(300, 3)
    ctx = shipped.encode(patches)
    raw = shipped._heads["success_p"].raw(ctx[:, 2 * HEAD_HIDDEN:], feats).astype(np.float64)
    p = np.clip(0.5 * (1.0 + np.tanh(0.5 * raw)), 1e-12, 1.0)
    want = p if shipped.calibration is None else shipped.calibration.apply(p)
    np.testing.assert_array_equal(shipped.transition_costs(ctx, feats, None, ("success_p",))["success_p"], want)


@pytest.mark.parametrize("n", [1, 64, 333])
def test_flushing_subnormal_weights_changes_no_float(shipped, n):
    patches, feats = random_inputs(n, 7)
    ctx = shipped.encode(patches)
    for i, k in enumerate(OUTPUTS):
        c = ctx[:, i * HEAD_HIDDEN:(i + 1) * HEAD_HIDDEN]
        np.testing.assert_array_equal(shipped._heads[k].raw(c, feats), unflushed_raw(shipped, k, c, feats))


@pytest.mark.parametrize("objective", ["energy", "success"])
def test_real_plan_equals_the_torch_path(shipped, cap, objective):
    m = clutter(2)
    q = PlanQuery(start=(0.6, 0.6, 0.3), goal=(7.4, 7.4), samples=250, seed=0, objective=objective)
    fast = plan(m, cap, shipped, q)
    ref = plan(m, cap, TorchHead(shipped), q)
    assert fast.waypoints == ref.waypoints
    assert fast.objective_cost == pytest.approx(ref.objective_cost, rel=1e-6)
    for k in ("energy_j", "time_s", "success_p"):
        np.testing.assert_allclose(getattr(fast, k), getattr(ref, k), rtol=1e-6)


@pytest.fixture(scope="module")
def cap():
    from s3d_shared.capability import PROVISIONAL

    return PROVISIONAL


def test_real_plan_is_bit_identical_to_the_unflushed_weights(shipped, cap, monkeypatch):
    import s3d_shared.costs.predicted as predicted

    monkeypatch.setattr(predicted, "_flush_subnormal",
                        lambda a, order="C": np.array(a, np.float32, order=order, copy=True))
    raw_weights = PredictedCostModel(shipped.config, shipped.nets)
    raw_weights.calibration, raw_weights.relief_calibration = shipped.calibration, shipped.relief_calibration
    m = clutter(3)
    q = PlanQuery(start=(0.6, 0.6, 0.3), goal=(7.4, 7.4), samples=250, seed=1, objective="energy")
    a, b = plan(m, cap, shipped, q), plan(m, cap, raw_weights, q)
    assert a.waypoints == b.waypoints and a.objective_cost == b.objective_cost
    assert a.energy_j == b.energy_j and a.time_s == b.time_s and a.success_p == b.success_p


@pytest.mark.parametrize("n", [1, 64, 200])
def test_encode_is_bit_identical_to_the_trained_nets(shipped, n):
    patches, _ = random_inputs(n, 11)
    ctx = shipped.encode(patches)
    p = torch.from_numpy(patches / shipped.patch_scale)
    with torch.no_grad():
        for i, k in enumerate(OUTPUTS):
            net = shipped.nets[k]
            sd = {name: v.numpy() for name, v in net.state_dict().items()}
            want = net.embed(p).numpy() @ sd["head1.weight"][:, :EMBED].T.copy() + sd["head1.bias"]
            np.testing.assert_array_equal(ctx[:, i * HEAD_HIDDEN:(i + 1) * HEAD_HIDDEN], want)
    assert all(e is not shipped.nets[k] for k, e in shipped._encoders.items())
