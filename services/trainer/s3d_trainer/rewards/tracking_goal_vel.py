"""Velocity towards the next waypoint, saturating at the target speed (Extreme Parkour's tracking_goal_vel).

0 inside the reach radius: sitting there must not pay (with the stage-IV ±5° rule a robot parked in the radius,
slightly off the heading, used to earn the term's maximum and learnt to never finish)."""

from __future__ import annotations

import numpy as np

from .context import RewardContext

TARGET_SPEED_MPS = 1.0


def compute(ctx: RewardContext, target_speed_mps: float = TARGET_SPEED_MPS) -> np.ndarray:
    """(N,) in [−1, 1]: min(v·d̂, v*) / v*; 0 within the reach radius."""
    v = np.sum(ctx.vel_w[:, :2] * ctx.goal_dir_w, axis=1)
    r = np.minimum(v, target_speed_mps) / target_speed_mps
    return np.where(ctx.near_goal, 0.0, np.maximum(r, -1.0))
