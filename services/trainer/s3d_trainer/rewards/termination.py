"""Sparse: 1 when the episode ends by a fall (weight negative)."""

from __future__ import annotations

import numpy as np

from .context import RewardContext

SPARSE = True


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) 1.0 on a fall."""
    return ctx.fell.astype(np.float64)
