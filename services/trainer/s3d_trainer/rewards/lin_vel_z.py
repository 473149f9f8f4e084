"""Vertical base velocity squared (m²/s²), capped — kept small so that jumping stays possible (thesis 3.2.1)."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext, cap: float = 4.0) -> np.ndarray:
    """(N,) v_z² (body frame), at most ``cap``."""
    return np.minimum(np.square(ctx.lin_vel_b[:, 2]), cap)
