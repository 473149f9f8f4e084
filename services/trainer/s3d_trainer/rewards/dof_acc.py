"""Joint accelerations squared ((rad/s²)²), from the velocity change over one control step."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) Σ ((ω − ω_prev) / dt)²."""
    return np.sum(np.square((ctx.joint_vel - ctx.joint_vel_prev) / ctx.dt), axis=1)
