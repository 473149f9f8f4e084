"""The edge-cost interface shared by the analytical and the learned models.

A transition leaves a waypoint j where the robot faces heading ψ (along the previous edge), towards waypoint k.
Inputs per transition: the local patch at j oriented along ψ (``s3d_shared.patch``; (N, ROWS, COLS) m), the edge
features (Δd, δ, sin δ, cos δ) with Δd = |jk| (m) and δ = wrap(ψ_jk − ψ) (rad), and the obstacle features of
segment j → k (``s3d_shared.traversal.OBSTACLE_FEATURES``; (N, 4) m).

Every model also states a lower bound: ``energy_j ≥ lb_energy_per_m · Δd``, ``time_s ≥ lb_time_per_m · Δd`` and
``−log success_p ≥ 0`` for every input, which the planner's heuristic relies on (tests check it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


def edge_features(d: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """(N, 4) float32 edge features [Δd (m), δ (rad), sin δ, cos δ]."""
    delta = np.asarray(delta)
    out = np.empty(delta.shape + (4,), np.float32)
    out[..., 0] = d
    out[..., 1] = delta
    np.sin(delta, out=out[..., 2], casting="same_kind")
    np.cos(delta, out=out[..., 3], casting="same_kind")
    return out


@dataclass(frozen=True)
class EdgeCosts:
    """Per-transition costs, each (N,) float64: energy (J), time (s), success probability in (0, 1]."""

    energy_j: np.ndarray
    time_s: np.ndarray
    success_p: np.ndarray


class CostModel(Protocol):
    """Batched edge costs. ``name`` and ``info()`` describe the loaded artifact for ``GET /v1/models``."""

    name: str
    lb_energy_per_m: float
    lb_time_per_m: float

    def costs(self, patches: np.ndarray, features: np.ndarray, obstacles: np.ndarray) -> EdgeCosts:
        """Costs of N transitions: patches (N, ROWS, COLS), features (N, 4), obstacles (N, 4)."""
        ...

    def info(self) -> dict[str, Any]:
        """Version, provenance, metrics and whether the artifact is provisional."""
        ...
