"""The edge-cost interface shared by the analytical and the learned models (``EdgeCostModel``).

A transition leaves a waypoint j where the robot faces heading ψ (along the previous edge), towards waypoint k.
Inputs per transition: the local patch at j oriented along ψ (``s3d_shared.patch``; (N, ROWS, COLS) m), the edge
features (Δd, δ, sin δ, cos δ) with Δd = |jk| (m) and δ = wrap(ψ_jk − ψ) (rad), and the obstacle features of
segment j → k (``s3d_shared.traversal.OBSTACLE_FEATURES``; (N, 4) m).

Every model also states a lower bound: ``energy_j ≥ lb_energy_per_m · Δd``, ``time_s ≥ lb_time_per_m · Δd`` and
``−log success_p ≥ 0`` for every input, which the planner's heuristic relies on (tests check it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np


def neg_log_p(p) -> np.ndarray:
    """−log p of success probabilities, float64, with p clipped to [1e-300, 1] (a zero p costs ~690, finite):
    the risk objective the multi-objective searches and their reports share."""
    return -np.log(np.clip(np.asarray(p, np.float64), 1e-300, 1.0))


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


#: The three outputs a cost model predicts per transition, in this order.
OUTPUTS = ("energy_j", "time_s", "success_p")


@runtime_checkable
class EdgeCostModel(Protocol):
    """What the planner calls on a cost model (``s3d_planner.core.planner``, ``s3d_planner.plans``, ``/v1/models``).

    The model is factored so that the planner can evaluate its successors lazily: ``encode`` turns the local patch
    at a robot pose into a context row once, ``transition_costs`` evaluates many transitions from those rows.
    The lower bounds are what the planner's heuristic and its exact prune rely on (``core/search.py``):
    ``energy_j ≥ lb_energy_per_m · Δd`` and ``time_s ≥ lb_time_per_m · Δd`` for every input, ``success_p ≤ 1``.

    ``which`` names a subset of ``OUTPUTS`` (energy_j in J, time_s in s, success_p in (0, 1]); a model may skip
    the work of the outputs not asked for.
    """

    #: Whether the contexts matter. False: the planner extracts no patches and passes a (1, 0) context.
    needs_patches: bool
    #: Lower bound of energy per metre of edge (J/m), ≥ 0.
    lb_energy_per_m: float
    #: Lower bound of time per metre of edge (s/m), ≥ 0.
    lb_time_per_m: float

    def encode(self, patches: np.ndarray, which: tuple[str, ...] = OUTPUTS) -> np.ndarray:
        """Context rows (N, C) float32 of N patches (N, ROWS, COLS) float32 (m, relative to the robot's ground,
        ``s3d_shared.patch``); C is the model's (0 when ``needs_patches`` is False). Only the columns of the
        outputs in ``which`` need be filled."""
        ...

    def transition_costs(self, ctx: np.ndarray, features: np.ndarray, obstacles: np.ndarray,
                         which: tuple[str, ...] = OUTPUTS) -> dict[str, np.ndarray]:
        """The outputs in ``which``, each (N,) float64, of N transitions: context rows ``ctx`` (N, C) from
        ``encode``, or (1, C) shared by all; edge features (N, 4) [Δd m, δ rad, sin δ, cos δ] (``edge_features``);
        obstacle sizes (N, 4) m (``s3d_shared.traversal.OBSTACLE_FEATURES``)."""
        ...

    def info(self) -> dict[str, Any]:
        """The loaded artifact for ``GET /v1/models`` and a plan's ``cost_model``: name, schema, provenance,
        ``provisional``, the lower bounds and the metrics."""
        ...
