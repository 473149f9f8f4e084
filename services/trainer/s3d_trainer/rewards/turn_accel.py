"""Turning fast at speed on rough ground: the trunk's centripetal acceleration |v_xy|·|ω_z| above a cap, squared.

The 149.7 M stage-V checkpoint fell on the ±5 cm rough-ground target cell mostly in the turns: the median |yaw rate|
over the 0.5 s before a fall was 1.4 rad/s, twice the 0.67 rad/s of all its steps, at its usual 1.3 m/s
(``bench/rough_falls.py``). On flat ground the same turns are safe, so the term applies on rough tiles only
(``RewardContext.rough_tile``). ``UNCLIPPED`` like ``overspeed``: a penalty the positive terms cannot hide.
"""

from __future__ import annotations

import numpy as np

from .context import RewardContext

UNCLIPPED = True
MAX_ACCEL_MPS2 = 1.0


def compute(ctx: RewardContext, max_accel_mps2: float = MAX_ACCEL_MPS2) -> np.ndarray:
    """(N,) (m/s²)²: max(0, |v_xy|·|ω_z| − cap)², capped at 9, on rough tiles; 0 elsewhere."""
    if ctx.rough_tile is None:
        return np.zeros(ctx.vel_w.shape[0])
    a = np.hypot(ctx.vel_w[:, 0], ctx.vel_w[:, 1]) * np.abs(ctx.ang_vel_b[:, 2])
    return np.where(ctx.rough_tile, np.minimum(np.square(np.maximum(a - max_accel_mps2, 0.0)), 9.0), 0.0)
