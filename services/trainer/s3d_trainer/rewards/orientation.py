"""Non-flat base orientation: squared xy components of the body-frame gravity direction."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) g_x² + g_y²."""
    return np.sum(np.square(ctx.gravity_b[:, :2]), axis=1)
