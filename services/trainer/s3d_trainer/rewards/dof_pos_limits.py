"""Joint angles beyond 95 % of their range (rad)."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext, soft: float = 0.95) -> np.ndarray:
    """(N,) Σ of the excursion beyond the soft limits."""
    mid = (ctx.joint_upper + ctx.joint_lower) / 2
    half = (ctx.joint_upper - ctx.joint_lower) / 2 * soft
    lo, hi = mid - half, mid + half
    return np.sum(np.maximum(lo - ctx.joint_pos, 0.0) + np.maximum(ctx.joint_pos - hi, 0.0), axis=1)
