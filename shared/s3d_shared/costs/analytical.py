"""Analytical edge costs (thesis 4.0.1): non-negative polynomial fits of energy and time, a logistic success model.

Energy and time are linear in non-negative basis functions of (Δd, |δ|) and the obstacle sizes
(``BASIS`` below) with NON-NEGATIVE coefficients (the trainer fits them by non-negative least squares), so every
term is ≥ 0 and ``cost ≥ coef["d"] · Δd``: that coefficient is the model's stated lower bound per metre.

Success: ``p = σ((turn_limit − |δ|)/turn_width) · Π_k σ((limit_k − s_k)/width_k)`` over the obstacle sizes s_k.

File format (``models/analytical.json``)::

    {"schema": "s3d.analytical/1", "provisional": bool, "source": str, "policy": str | null,
     "energy_j": {"coef": {basis: value}, "rmse": float | null},
     "time_s":   {"coef": {basis: value}, "rmse": float | null},
     "success":  {"turn_limit_rad": float, "turn_width_rad": float,
                  "obstacles": {"climb_up_m": {"limit": m, "width": m}, ...}},
     "metrics": {...}}
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from s3d_shared.capability import CapabilitySpec, models_dir
from s3d_shared.costs.base import OUTPUTS, EdgeCostModel, EdgeCosts
from s3d_shared.traversal import OBSTACLE_FEATURES

SCHEMA = "s3d.analytical/1"
#: Names of the non-negative basis functions, in order.
BASIS = (
    "d", "d_abs_delta", "d_delta2", "abs_delta", "delta2",
    "climb_up_m", "climb_up_m2", "climb_down_m", "climb_down_m2",
    "gap_m", "gap_m2", "hurdle_m", "hurdle_m2",
)


def basis_matrix(features: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """(N, len(BASIS)) non-negative basis values from edge features (N, 4) and obstacle sizes (N, 4)."""
    d = features[:, 0].astype(np.float64)
    ad = np.abs(features[:, 1].astype(np.float64))
    cols = [d, d * ad, d * ad * ad, ad, ad * ad]
    for k in range(len(OBSTACLE_FEATURES)):
        s = np.maximum(obstacles[:, k].astype(np.float64), 0.0)
        cols += [s, s * s]
    return np.stack(cols, axis=1)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


class AnalyticalCostModel(EdgeCostModel):
    """Edge costs from a fit file; see the module docstring for the form and the lower bound."""

    needs_patches = False

    def __init__(self, spec: dict[str, Any]) -> None:
        if spec.get("schema") != SCHEMA:
            raise ValueError(f"not an analytical cost file (schema {spec.get('schema')!r}, expected {SCHEMA})")
        self.spec = spec
        self.name = "analytical"
        self.coef: dict[str, np.ndarray] = {}
        for target in ("energy_j", "time_s"):
            c = spec[target]["coef"]
            vec = np.array([float(c.get(b, 0.0)) for b in BASIS])
            if np.any(vec < 0):
                raise ValueError(f"{target} coefficients must be non-negative (lower-bound guarantee)")
            self.coef[target] = vec
        s = spec["success"]
        self.turn_limit = float(s["turn_limit_rad"])
        self.turn_width = float(s["turn_width_rad"])
        self.obs_limit = np.array([float(s["obstacles"][k]["limit"]) for k in OBSTACLE_FEATURES])
        self.obs_width = np.array([float(s["obstacles"][k]["width"]) for k in OBSTACLE_FEATURES])
        self.lb_energy_per_m = float(self.coef["energy_j"][0])
        self.lb_time_per_m = float(self.coef["time_s"][0])

    @classmethod
    def load(cls, path: str | Path | None = None, cap: CapabilitySpec | None = None) -> AnalyticalCostModel:
        """From ``path`` (default ``models/analytical.json``), else the provisional coefficients for ``cap``."""
        p = Path(path) if path is not None else models_dir() / "analytical.json"
        if p.is_file():
            return cls(json.loads(p.read_text()))
        if cap is None:
            from s3d_shared.capability import load_capability

            cap = load_capability()
        return cls(provisional_spec(cap))

    # ---- EdgeCostModel: the factored interface used by the planner ---------------------------------------------
    def encode(self, patches: np.ndarray, which: tuple[str, ...] = OUTPUTS) -> np.ndarray:
        """No patch context is needed: (N, 0)."""
        return np.zeros((len(patches), 0), np.float32)

    def transition_costs(self, ctx: np.ndarray | None, features: np.ndarray, obstacles: np.ndarray,
                         which: tuple[str, ...] = OUTPUTS) -> dict[str, np.ndarray]:
        """Only the requested outputs, each (N,) float64; ``ctx`` is not used (may be None)."""
        out: dict[str, np.ndarray] = {}
        if "energy_j" in which or "time_s" in which:
            basis = basis_matrix(features, obstacles)
            for t in ("energy_j", "time_s"):
                if t in which:
                    out[t] = basis @ self.coef[t]
        if "success_p" in which:
            ad = np.abs(features[:, 1].astype(np.float64))
            p = _sigmoid((self.turn_limit - ad) / self.turn_width)
            z = (self.obs_limit[None, :] - obstacles.astype(np.float64)) / self.obs_width[None, :]
            p = p * np.prod(_sigmoid(z), axis=1)
            out["success_p"] = np.clip(p, 1e-12, 1.0)
        return out

    def costs(self, patches: np.ndarray, features: np.ndarray, obstacles: np.ndarray) -> EdgeCosts:
        o = self.transition_costs(None, features, obstacles)
        return EdgeCosts(o["energy_j"], o["time_s"], o["success_p"])

    def info(self) -> dict[str, Any]:
        return {"name": self.name, "schema": SCHEMA, "provisional": bool(self.spec.get("provisional", False)),
                "source": self.spec.get("source"), "policy": self.spec.get("policy"),
                "lb_energy_per_m": self.lb_energy_per_m, "lb_time_per_m": self.lb_time_per_m,
                "metrics": self.spec.get("metrics", {})}


def provisional_spec(cap: CapabilitySpec) -> dict[str, Any]:
    """PROVISIONAL coefficients (not measured): a Go1 walking ~0.5 m/s at ~60 J/m, climbs and jumps cost extra.

    Success limits sit 10 % beyond the capability spec. Replaced by ``trainer fit-analytical``.
    """
    energy = {"d": 60.0, "d_abs_delta": 10.0, "abs_delta": 20.0, "delta2": 5.0,
              "climb_up_m": 300.0, "climb_up_m2": 500.0, "climb_down_m": 150.0, "gap_m": 200.0,
              "gap_m2": 300.0, "hurdle_m": 400.0, "hurdle_m2": 500.0}
    time = {"d": 2.0, "d_abs_delta": 0.2, "abs_delta": 1.0, "delta2": 0.3,
            "climb_up_m": 5.0, "climb_down_m": 2.0, "gap_m": 1.0, "hurdle_m": 5.0}
    limits = {"climb_up_m": cap.max_climb_up_m, "climb_down_m": cap.max_climb_down_m, "gap_m": cap.max_gap_m,
              "hurdle_m": cap.max_hurdle_m}
    return {
        "schema": SCHEMA,
        "provisional": True,
        "source": "provisional coefficients (hand-set, not measured) for the "
                  + ("provisional" if cap.provisional else "measured") + " capability spec",
        "policy": None,
        "energy_j": {"coef": energy, "rmse": None},
        "time_s": {"coef": time, "rmse": None},
        "success": {"turn_limit_rad": float(np.deg2rad(130.0)), "turn_width_rad": 0.2,
                    "obstacles": {k: {"limit": 1.1 * v + 0.01, "width": 0.02} for k, v in limits.items()}},
        "metrics": {},
    }
