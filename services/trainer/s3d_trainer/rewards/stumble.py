"""Stumbling (thesis stage II): a foot whose horizontal contact force exceeds ``ratio`` × its vertical force."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext, ratio: float = 4.0, min_force_n: float = 5.0) -> np.ndarray:
    """(N,) number of stumbling feet."""
    f = ctx.foot_force
    horiz = np.hypot(f[..., 0], f[..., 1])
    vert = np.abs(f[..., 2])
    return ((horiz > ratio * vert) & (horiz > min_force_n)).sum(axis=1).astype(np.float64)
