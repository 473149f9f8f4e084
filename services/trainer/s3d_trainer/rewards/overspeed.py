"""Speed above a cap, squared: keeps the robot at speeds it can stop and climb from.

Without it the finish bonus made the stage-IV policy sprint at 3–4 m/s on long flat legs; in plans with 2.5 m
run-ups it then hit 0.4 m blocks too fast to climb and overshot waypoints just past gaps by 1 m. Added after the
only_positive clip (``UNCLIPPED``): inside the clip, sprinting cost at most the lost tracking reward and the policy
kept jumping gaps at 3.5 m/s with the penalty at −2/s."""

from __future__ import annotations

import numpy as np

from .context import RewardContext

UNCLIPPED = True
MAX_SPEED_MPS = 1.5


def compute(ctx: RewardContext, max_speed_mps: float = MAX_SPEED_MPS) -> np.ndarray:
    """(N,) (m/s)²: max(0, |v_xy| − v_max)², capped at 9."""
    v = np.hypot(ctx.vel_w[:, 0], ctx.vel_w[:, 1])
    return np.minimum(np.square(np.maximum(v - max_speed_mps, 0.0)), 9.0)
