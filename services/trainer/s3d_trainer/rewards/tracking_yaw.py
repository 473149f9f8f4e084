"""Yaw tracking: face the next waypoint while travelling, the target heading once within the reach radius.

Halved on stage-II edge terrains (thesis 3.2.1) via ``edge_scale``."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext, edge_scale: float = 1.0) -> np.ndarray:
    """(N,) in (0, 1]: exp(−|yaw error|)."""
    err = np.where(ctx.near_goal, ctx.yaw_err_target, ctx.yaw_err_goal)
    return np.exp(-np.abs(err)) * np.where(ctx.edge_tile, edge_scale, 1.0)
