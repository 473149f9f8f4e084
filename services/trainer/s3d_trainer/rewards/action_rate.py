"""Action changes squared (smoothness)."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) Σ (a − a_prev)²."""
    return np.sum(np.square(ctx.action - ctx.last_action), axis=1)
