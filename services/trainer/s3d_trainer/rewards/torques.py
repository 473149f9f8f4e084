"""Joint torques squared (N²·m²)."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) Σ τ²."""
    return np.sum(np.square(ctx.torque), axis=1)
