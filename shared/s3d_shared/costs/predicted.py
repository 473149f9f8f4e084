"""Learned edge costs (thesis 3.2.2, Fig 3.7): a CNN on the local patch + an MLP on the edge features.

One ``CostNet`` per output (energy, time, success). The regression outputs carry the lower bound in their form:
``energy_j = lb_per_m · Δd + scale · softplus(raw)`` (same for time), so ``energy_j ≥ lb_per_m · Δd`` for any
input; success is a classifier, ``p = σ(raw)``, so ``−log p ≥ 0``.

Artifacts (``models/predictors/``): ``predictors.json`` (schema ``s3d.predictors/1``: architecture, input
normalisation, per-output lower bound, scale, metrics, provenance) and one ``{output}.pt`` state dict per output,
loaded with ``torch.load(weights_only=True)``.

The planner uses a factored form that is exact: the first head layer splits into a patch part (computed once per
patch, ``encode``) and a feature part (computed per transition, ``transition_costs``), evaluated in numpy
float32 on weights extracted once, their subnormal entries set to zero (``_flush_subnormal``: same floats, many
times faster). ``nets`` stay the trained torch reference (``forward_reference``, ``save``, training).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from s3d_shared.capability import models_dir
from s3d_shared.costs.base import OUTPUTS, EdgeCostModel, EdgeCosts
from s3d_shared.costs.calibration import (
    EdgeCalibration,
    ReliefCalibration,
    edge_relief_m,
    load_edge_calibration,
    load_relief_calibration,
)
from s3d_shared.patch import COLS, ROWS

SCHEMA = "s3d.predictors/1"
EMBED = 64
FEAT_HIDDEN = 32
HEAD_HIDDEN = 64


class CostNet(nn.Module):
    """CNN(patch (B, ROWS, COLS)) ⊕ MLP(features (B, 4)) → FC → raw output (B,)."""

    def __init__(self, channels: tuple[int, int, int] = (8, 16, 16)) -> None:
        super().__init__()
        c1, c2, c3 = channels
        self.cnn = nn.Sequential(
            nn.Conv2d(1, c1, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(c1, c2, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(c2, c3, 3, stride=2, padding=1), nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            flat = self.cnn(torch.zeros(1, 1, ROWS, COLS)).shape[1]
        self.patch_fc = nn.Linear(flat, EMBED)
        self.feat_fc = nn.Linear(4, FEAT_HIDDEN)
        self.head1 = nn.Linear(EMBED + FEAT_HIDDEN, HEAD_HIDDEN)
        self.head2 = nn.Linear(HEAD_HIDDEN, HEAD_HIDDEN)
        self.out = nn.Linear(HEAD_HIDDEN, 1)

    def embed(self, patches: torch.Tensor) -> torch.Tensor:
        """(B, ROWS, COLS) normalised patches → (B, EMBED)."""
        return torch.relu(self.patch_fc(self.cnn(patches.unsqueeze(1))))

    def forward(self, patches: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """Normalised patches (B, ROWS, COLS) and features (B, 4) → raw (B,)."""
        e = self.embed(patches)
        f = torch.relu(self.feat_fc(features))
        h = torch.relu(self.head1(torch.cat([e, f], dim=1)))
        h = torch.relu(self.head2(h))
        return self.out(h).squeeze(1)


def _softplus(x: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, x)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def _flush_subnormal(a: np.ndarray, order: str = "C") -> np.ndarray:
    """``a`` as a contiguous float32 copy (``order``) with its subnormal entries (|x| < 1.2e-38) set to zero.

    Training leaves a few dead weights subnormal (weight decay; 13-148 per matrix in the shipped predictors). An
    x86 core multiplies a subnormal through a microcode assist, ~100× slower than a normal multiply, and a BLAS
    kernel that meets one in a 64×64 block ran 5× slower (0.7 µs instead of 0.12 µs per transition). A product
    with one is below 1.2e-38·|x|, under half an ulp of any partial sum above ~1e-31, so the outputs are the same
    floats (tested: bit-identical on random inputs and real plans)."""
    out = np.array(a, np.float32, order=order, copy=True)
    out[np.abs(out) < np.finfo(np.float32).tiny] = 0.0
    return out


def _inference_copy(net: CostNet) -> CostNet:
    """A frozen copy of ``net`` for encoding, its subnormal weights set to zero (as ``_flush_subnormal``: the
    patch layer of the shipped success net has 148; the same floats out, tested). The original stays the
    trained, saved and fingerprinted net."""
    out = copy.deepcopy(net).eval().requires_grad_(False)
    with torch.no_grad():
        for p in out.parameters():
            p[p.abs() < torch.finfo(torch.float32).tiny] = 0.0
    return out


class _NumpyHead:
    """The per-transition part of one CostNet, in numpy (float32), with the feature normalisation folded into
    the first feature layer: ``relu(((x − mean)/std) W + b) = relu(x (W/std) + (b − (mean/std) W))``.

    Weights are pre-extracted, contiguous and flushed of subnormals (``_flush_subnormal``); ``raw`` works in
    place on its own temporaries (three matmuls, no other allocations)."""

    def __init__(self, net: CostNet, feat_mean: np.ndarray, feat_std: np.ndarray) -> None:
        sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in net.state_dict().items()}
        self.wp = _flush_subnormal(sd["head1.weight"][:, :EMBED].T)  # (EMBED, H)
        self.wf = _flush_subnormal(sd["head1.weight"][:, EMBED:].T)  # (FEAT_HIDDEN, H)
        self.b1 = _flush_subnormal(sd["head1.bias"])
        w = sd["feat_fc.weight"].T  # (4, FEAT_HIDDEN)
        # Fortran order, as ``w / std`` of the transposed view always came out: BLAS sums the 4 terms of a row in
        # another order for the other layout (1 ulp apart), and the plans stay the floats they were
        self.wfeat = _flush_subnormal(w / feat_std[:, None], order="F")
        self.bfeat = _flush_subnormal(sd["feat_fc.bias"] - (feat_mean / feat_std) @ w)
        self.w2 = _flush_subnormal(sd["head2.weight"].T)
        self.b2 = _flush_subnormal(sd["head2.bias"])
        self.w3 = _flush_subnormal(sd["out.weight"].T[:, 0])
        self.b3 = np.float32(sd["out.bias"][0])

    def raw(self, ctx: np.ndarray, feats: np.ndarray) -> np.ndarray:
        """float32 raw outputs (N,) from patch contexts ``ctx`` ((N or 1), H) and raw features ``feats`` (N, 4)."""
        f = feats @ self.wfeat
        f += self.bfeat
        np.maximum(f, 0.0, out=f)
        h = f @ self.wf
        h += ctx
        np.maximum(h, 0.0, out=h)
        h2 = h @ self.w2
        h2 += self.b2
        np.maximum(h2, 0.0, out=h2)
        r = h2 @ self.w3
        r += self.b3
        return r


class PredictedCostModel(EdgeCostModel):
    """The three CostNets with their normalisation; see the module docstring."""

    needs_patches = True

    def __init__(self, config: dict[str, Any], nets: dict[str, CostNet]) -> None:
        if config.get("schema") != SCHEMA:
            raise ValueError(f"not a predictor config (schema {config.get('schema')!r}, expected {SCHEMA})")
        self.config = config
        self.name = "predicted"
        self.nets = {k: nets[k].eval() for k in OUTPUTS}
        self.patch_scale = float(config["patch_scale_m"])
        self.feat_mean = np.asarray(config["feature_mean"], np.float32)
        self.feat_std = np.asarray(config["feature_std"], np.float32)
        outs = config["outputs"]
        self.lb = {k: float(outs[k].get("lb_per_m", 0.0)) for k in OUTPUTS}
        self.scale = {k: float(outs[k].get("scale", 1.0)) for k in OUTPUTS}
        self.lb_energy_per_m = self.lb["energy_j"]
        self.lb_time_per_m = self.lb["time_s"]
        self._heads = {k: _NumpyHead(n, self.feat_mean, self.feat_std) for k, n in self.nets.items()}
        self._encoders = {k: _inference_copy(n) for k, n in self.nets.items()}
        #: raw σ(raw) → calibrated success p (``calibration.py``); None = raw
        self.calibration: EdgeCalibration | None = None
        #: calibrated p of edges crossing relief → what executed plans measured (``calibration.py``); None = as is
        self.relief_calibration: ReliefCalibration | None = None

    # ---- artifacts -----------------------------------------------------------------------------------------
    @classmethod
    def load(cls, directory: str | Path | None = None) -> PredictedCostModel:
        """From ``models/predictors/`` (default), else a randomly initialised PROVISIONAL model."""
        d = Path(directory) if directory is not None else models_dir() / "predictors"
        cfg_path = d / "predictors.json"
        if not cfg_path.is_file():
            return random_provisional()
        config = json.loads(cfg_path.read_text())
        nets = {}
        for k in OUTPUTS:
            net = CostNet(tuple(config["arch"]["channels"]))
            state = torch.load(d / config["outputs"][k]["file"], map_location="cpu", weights_only=True)
            net.load_state_dict(state)
            nets[k] = net
        model = cls(config, nets)
        model.calibration = load_edge_calibration(d)
        model.relief_calibration = load_relief_calibration(d) if model.calibration is not None else None
        return model

    def save(self, directory: str | Path) -> None:
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        for k, net in self.nets.items():
            torch.save(net.state_dict(), d / self.config["outputs"][k]["file"])
        (d / "predictors.json").write_text(json.dumps(self.config, indent=2))

    # ---- EdgeCostModel: the factored interface used by the planner ---------------------------------------------
    def normalise_features(self, features: np.ndarray) -> np.ndarray:
        return ((features - self.feat_mean) / self.feat_std).astype(np.float32)

    @torch.no_grad()
    def encode(self, patches: np.ndarray, which: tuple[str, ...] = OUTPUTS, batch: int = 4096) -> np.ndarray:
        """Per-patch context (N, 3·HEAD_HIDDEN) float32: each net's patch part of its first head layer.

        Only the nets in ``which`` are run (the other columns are left zero): planning for one objective
        encodes patches with that objective's net alone.
        """
        out = np.zeros((len(patches), len(OUTPUTS) * HEAD_HIDDEN), np.float32)
        for lo in range(0, len(patches), batch):
            p = torch.from_numpy(np.ascontiguousarray(patches[lo:lo + batch], np.float32) / self.patch_scale)
            for i, k in enumerate(OUTPUTS):
                if k not in which:
                    continue
                e = self._encoders[k].embed(p).numpy()
                h = self._heads[k]
                out[lo:lo + batch, i * HEAD_HIDDEN:(i + 1) * HEAD_HIDDEN] = e @ h.wp + h.b1
        return out

    def transition_costs(self, ctx: np.ndarray, features: np.ndarray, obstacles: np.ndarray | None = None,
                         which: tuple[str, ...] = OUTPUTS) -> dict[str, np.ndarray]:
        """Requested outputs for N transitions from their patch context rows ``ctx`` ((N or 1), 3·HEAD_HIDDEN)."""
        fn = np.asarray(features, np.float32)  # normalisation is folded into the heads
        d = features[:, 0].astype(np.float64)
        out: dict[str, np.ndarray] = {}
        for i, k in enumerate(OUTPUTS):
            if k not in which:
                continue
            raw = self._heads[k].raw(ctx[:, i * HEAD_HIDDEN:(i + 1) * HEAD_HIDDEN], fn).astype(np.float64)
            if k == "success_p":
                out[k] = self._success(raw, obstacles)
            else:
                out[k] = self.lb[k] * d + self.scale[k] * _softplus(raw)
        return out

    @torch.no_grad()
    def forward_reference(self, patches: np.ndarray, features: np.ndarray,
                          obstacles: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The plain torch forward pass (the exact reference the factored form is tested against)."""
        p = torch.from_numpy(np.asarray(patches, np.float32) / self.patch_scale)
        f = torch.from_numpy(self.normalise_features(features))
        d = features[:, 0].astype(np.float64)
        out = {}
        for k in OUTPUTS:
            raw = self.nets[k](p, f).numpy().astype(np.float64)
            out[k] = self._success(raw, obstacles) if k == "success_p" else \
                self.lb[k] * d + self.scale[k] * _softplus(raw)
        return out

    def _success(self, raw: np.ndarray, obstacles: np.ndarray | None = None) -> np.ndarray:
        """σ(raw), calibrated when a calibration is loaded; then, with ``obstacles`` (N, 4) given, the edges that
        cross relief mapped by the relief calibration (without ``obstacles`` they keep the edge calibration's p)."""
        p = np.clip(_sigmoid(raw), 1e-12, 1.0)
        if self.calibration is None:
            return p
        p = self.calibration.apply(p)
        if self.relief_calibration is not None and obstacles is not None:
            p = self.relief_calibration.apply(p, edge_relief_m(np.asarray(obstacles)[: len(p)]))
        return p

    def costs(self, patches: np.ndarray, features: np.ndarray, obstacles: np.ndarray | None = None) -> EdgeCosts:
        o = self.transition_costs(self.encode(patches), features, obstacles)
        return EdgeCosts(o["energy_j"], o["time_s"], o["success_p"])

    def info(self) -> dict[str, Any]:
        c = self.config
        return {"name": self.name, "schema": SCHEMA, "provisional": bool(c.get("provisional", False)),
                "source": c.get("source"), "policy": c.get("policy"),
                "lb_energy_per_m": self.lb_energy_per_m, "lb_time_per_m": self.lb_time_per_m,
                "metrics": {k: c["outputs"][k].get("metrics", {}) for k in OUTPUTS},
                "calibration": self.calibration.info() if self.calibration else {"loaded": False},
                "relief_calibration": self.relief_calibration.info() if self.relief_calibration else {"loaded": False}}


def default_config(provisional: bool, source: str, lb_energy_per_m: float, lb_time_per_m: float,
                   energy_scale: float, time_scale: float) -> dict[str, Any]:
    """A predictor config with the standard architecture and feature normalisation for Δd ∈ [0.5, 2.5], |δ| ≤ 2π/3."""
    return {
        "schema": SCHEMA,
        "provisional": provisional,
        "source": source,
        "policy": None,
        "arch": {"channels": [8, 16, 16], "embed": EMBED, "feat_hidden": FEAT_HIDDEN, "head_hidden": HEAD_HIDDEN,
                 "patch": [ROWS, COLS]},
        "patch_scale_m": 0.5,
        "feature_mean": [1.5, 0.0, 0.0, 0.5],
        "feature_std": [0.6, 1.2, 0.7, 0.5],
        "outputs": {
            "energy_j": {"file": "energy.pt", "lb_per_m": lb_energy_per_m, "scale": energy_scale, "metrics": {}},
            "time_s": {"file": "time.pt", "lb_per_m": lb_time_per_m, "scale": time_scale, "metrics": {}},
            "success_p": {"file": "success.pt", "metrics": {}},
        },
    }


def random_provisional(seed: int = 0) -> PredictedCostModel:
    """A RANDOMLY INITIALISED predictor (not trained) so the code path is real and measured until the trainer's.

    Its lower bounds match the provisional analytical model's (60 J/m, 2 s/m); the success net's output bias is
    set to +3 (p ≈ 0.95) so that random weights do not prune the roadmap.
    """
    torch.manual_seed(seed)
    nets = {k: CostNet() for k in OUTPUTS}
    with torch.no_grad():
        nets["success_p"].out.bias.fill_(3.0)
    cfg = default_config(True, "randomly initialised, untrained (provisional)", 60.0, 2.0, 20.0, 0.5)
    return PredictedCostModel(cfg, nets)
