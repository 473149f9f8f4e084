"""Roll and pitch rates squared (rad²/s²)."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) ω_x² + ω_y² (body frame), capped at 25."""
    return np.minimum(np.sum(np.square(ctx.ang_vel_b[:, :2]), axis=1), 25.0)
