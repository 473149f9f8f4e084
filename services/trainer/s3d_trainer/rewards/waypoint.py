"""Sparse bonus: 1 for every waypoint reached this step (not scaled by dt)."""

from __future__ import annotations

import numpy as np

from .context import RewardContext

SPARSE = True


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) 1.0 where a waypoint was reached."""
    return ctx.reached.astype(np.float64)
