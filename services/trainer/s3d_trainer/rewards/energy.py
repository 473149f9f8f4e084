"""Mechanical power of the 12 motors, Σ|τ·ω| (W) — the quantity the planner's energy cost measures."""

from __future__ import annotations

import numpy as np

from .context import RewardContext


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) W."""
    return ctx.power_w
