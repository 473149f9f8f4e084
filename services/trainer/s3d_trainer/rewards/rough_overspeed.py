"""Speed above a lower cap on rough ground, squared: walk the brick field, do not run it.

The stage-V policy ran the ±5 cm rough-ground target cell at a median 1.47 m/s (``bench/rough_falls.py``, 191.9 M
steps), well past the 1 m/s at which ``tracking_goal_vel`` saturates: the waypoint and finish bonuses pay for
arriving sooner, and ``overspeed`` only starts at 1.5 m/s. It fell in 15-20 % of the runs, mostly on trunk contact
in the turns. This term holds it to ``max_speed_mps`` on rough tiles whose amplitude is at least ``min_amp_m``
(``RewardContext.rough_amp_m``): the lowest rough levels look like flat ground in the scan and stay as fast as flat
ground. ``UNCLIPPED`` like ``overspeed``: a penalty the positive terms cannot hide.
"""

from __future__ import annotations

import numpy as np

from .context import RewardContext

UNCLIPPED = True
MAX_SPEED_MPS = 1.0
MIN_AMP_M = 0.03


def compute(ctx: RewardContext, max_speed_mps: float = MAX_SPEED_MPS, min_amp_m: float = MIN_AMP_M) -> np.ndarray:
    """(N,) (m/s)²: max(0, |v_xy| − v_max)², capped at 9, where the tile's roughness ≥ ``min_amp_m``; 0 elsewhere."""
    if ctx.rough_amp_m is None:
        return np.zeros(ctx.vel_w.shape[0])
    v = np.hypot(ctx.vel_w[:, 0], ctx.vel_w[:, 1])
    pen = np.minimum(np.square(np.maximum(v - max_speed_mps, 0.0)), 9.0)
    return np.where(ctx.rough_amp_m >= min_amp_m, pen, 0.0)
