"""Steps with a real swing phase: at each first contact, air time − 0.25 s (legged_gym), only while travelling."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext, threshold_s: float = 0.25) -> np.ndarray:
    """(N,) Σ over feet touching down of (air_time − threshold), 0 inside the reach radius."""
    r = np.sum((ctx.foot_air_time - threshold_s) * ctx.foot_first_contact, axis=1)
    return np.where(ctx.near_goal, 0.0, np.minimum(r, 1.0))
