"""Trunk and thigh contacts with the terrain (count)."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) number of trunk/thigh bodies touching the terrain."""
    return ctx.body_contact.sum(axis=1).astype(np.float64)
