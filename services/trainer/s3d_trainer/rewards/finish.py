"""Sparse completion bonus: the episode time left (s) when the last waypoint is reached.

Finishing ends the episode, and with it the dense reward a robot could keep collecting until the time limit; this
term pays that time back (weight ≈ the best dense rate per second), so finishing early is never worse than
lingering and the policy learns to complete its task quickly rather than to loiter near the goal.
"""

from __future__ import annotations

import numpy as np

from .context import RewardContext

SPARSE = True


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) seconds left in the episode where the last waypoint was reached this step, else 0."""
    if ctx.time_left_s is None:
        return np.zeros(ctx.reached.shape[0])
    return np.where(ctx.reached & ctx.finished, np.maximum(ctx.time_left_s, 0.0), 0.0)
