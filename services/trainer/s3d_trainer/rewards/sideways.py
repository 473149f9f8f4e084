"""Sideways motion (thesis stage II): squared lateral body velocity (m²/s²), the camera looks forward."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) v_y² in the body frame, capped at 4."""
    return np.minimum(np.square(ctx.lin_vel_b[:, 1]), 4.0)
