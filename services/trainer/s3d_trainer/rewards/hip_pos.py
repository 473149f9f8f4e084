"""Hip abduction away from the default (keeps the legs under the body)."""

from __future__ import annotations

import numpy as np

from .context import RewardContext

HIP_INDEX = np.array([0, 3, 6, 9])


def compute(ctx: RewardContext) -> np.ndarray:
    """(N,) Σ (q_hip − q_hip_default)² (rad²)."""
    d = ctx.joint_pos[:, HIP_INDEX] - ctx.joint_pos_default[HIP_INDEX]
    return np.sum(np.square(d), axis=1)
