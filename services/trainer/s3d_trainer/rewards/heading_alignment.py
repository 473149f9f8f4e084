"""Sharper heading shaping near the waypoint: exp(−(err/0.1)²) inside the reach radius (stage IV rule ±5°)."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext, scale_rad: float = 0.1) -> np.ndarray:
    """(N,) in [0, 1]; 0 away from the waypoint."""
    return np.where(ctx.near_goal, np.exp(-np.square(ctx.yaw_err_target / scale_rad)), 0.0)
