"""What a straight segment of terrain asks of the robot, and whether the capability spec allows it.

A segment is sampled along three parallel lines (its centre line and ±``HALF_WIDTH_M`` beside it, the robot's
footprint) every map cell. From the height profile we read, per directed segment (start → end):

- ``climb_up_m``   = max(0, z_end − z_start)          (stepping up onto a block)
- ``climb_down_m`` = max(0, z_start − z_end)          (stepping down)
- ``hurdle_m``     = max(0, max(profile) − max(z_start, z_end))   (something to cross and come down from)
- ``gap_m``        = longest run along the line lower than min(z_start, z_end) − gap_depth (a pit to jump)
- ``deviation_m``  = max |profile − z_start|          (how far from flat; the obstacle-avoidance baseline's test)
- ``deviation_end_m`` = max |profile − z_end|         (the same seen from the other end, for ``reversed``)

``z_start``/``z_end`` are the heights under the endpoints. Features are maxima over the three lines.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from s3d_shared.capability import CapabilitySpec
from s3d_shared.terrain import TerrainMap

HALF_WIDTH_M = 0.15
#: Number of obstacle features and their order in ``SegmentFeatures.as_array``.
OBSTACLE_FEATURES = ("climb_up_m", "climb_down_m", "gap_m", "hurdle_m")


@dataclass(frozen=True)
class SegmentFeatures:
    """Per-segment obstacle features, each (N,) float32 metres."""

    climb_up_m: np.ndarray
    climb_down_m: np.ndarray
    gap_m: np.ndarray
    hurdle_m: np.ndarray
    deviation_m: np.ndarray
    deviation_end_m: np.ndarray

    def as_array(self) -> np.ndarray:
        """(N, 4) in ``OBSTACLE_FEATURES`` order."""
        return np.stack([self.climb_up_m, self.climb_down_m, self.gap_m, self.hurdle_m], axis=1)

    def reversed(self) -> SegmentFeatures:
        """The same segments walked end → start (deviation is then measured from the other end)."""
        return SegmentFeatures(self.climb_down_m, self.climb_up_m, self.gap_m, self.hurdle_m,
                               self.deviation_end_m, self.deviation_m)


def segment_features(terrain: TerrainMap, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray,
                     gap_depth_m: float, chunk: int = 20000) -> SegmentFeatures:
    """Features of the directed segments (x0, y0) → (x1, y1); arrays of N, metres."""
    x0, y0, x1, y1 = (np.asarray(a, dtype=np.float64) for a in (x0, y0, x1, y1))
    n = x0.shape[0]
    outs = [np.empty(n, np.float32) for _ in range(6)]
    res = terrain.resolution
    for lo in range(0, n, chunk):
        sl = slice(lo, min(n, lo + chunk))
        a0, b0, a1, b1 = x0[sl], y0[sl], x1[sl], y1[sl]
        length = np.hypot(a1 - a0, b1 - b0)
        m = max(2, int(np.ceil(length.max() / res)) + 1 if length.size else 2)
        t = np.linspace(0.0, 1.0, m)
        ux = np.where(length > 0, (a1 - a0) / np.maximum(length, 1e-9), 1.0)
        uy = np.where(length > 0, (b1 - b0) / np.maximum(length, 1e-9), 0.0)
        z_start = terrain.height_at(a0, b0)
        z_end = terrain.height_at(a1, b1)
        zhi = np.maximum(z_start, z_end)
        zlo = np.minimum(z_start, z_end)
        hurdle = np.zeros(a0.shape, np.float32)
        gap = np.zeros(a0.shape, np.float32)
        dev = np.zeros(a0.shape, np.float32)
        dev_end = np.zeros(a0.shape, np.float32)
        step = length / (m - 1)
        for side in (-HALF_WIDTH_M, 0.0, HALF_WIDTH_M):
            ox, oy = -uy * side, ux * side
            px = a0[:, None] + (a1 - a0)[:, None] * t[None, :] + ox[:, None]
            py = b0[:, None] + (b1 - b0)[:, None] * t[None, :] + oy[:, None]
            prof = terrain.height_at(px, py, outside=0.0)
            hurdle = np.maximum(hurdle, prof.max(axis=1) - zhi)
            dev = np.maximum(dev, np.abs(prof - z_start[:, None]).max(axis=1))
            dev_end = np.maximum(dev_end, np.abs(prof - z_end[:, None]).max(axis=1))
            low = prof < (zlo - gap_depth_m)[:, None]
            gap = np.maximum(gap, _longest_run(low) * step)
        outs[0][sl] = np.maximum(0.0, z_end - z_start)
        outs[1][sl] = np.maximum(0.0, z_start - z_end)
        outs[2][sl] = gap
        outs[3][sl] = np.maximum(0.0, hurdle)
        outs[4][sl] = dev
        outs[5][sl] = dev_end
    return SegmentFeatures(*outs)


def _longest_run(mask: np.ndarray) -> np.ndarray:
    """Length (in samples) of the longest run of True in each row of a (N, M) bool array."""
    n, m = mask.shape
    if m == 0:
        return np.zeros(n)
    idx = np.arange(1, m + 1)[None, :]
    # position of the last False up to each sample; run length = idx - last_false
    last_false = np.maximum.accumulate(np.where(mask, 0, idx), axis=1)
    return (idx - last_false).max(axis=1).astype(np.float64)


def traversable(f: SegmentFeatures, cap: CapabilitySpec, baseline: bool = False) -> np.ndarray:
    """(N,) bool: the skill-aware test against ``cap``, or (``baseline``) flat ground only within the step tolerance."""
    skilled = ((f.climb_up_m <= cap.max_climb_up_m) & (f.climb_down_m <= cap.max_climb_down_m)
            & (f.gap_m <= cap.max_gap_m) & (f.hurdle_m <= cap.max_hurdle_m))
    if baseline:  # the conjunction makes the baseline's roadmap a subgraph of the skilled one by construction
        return skilled & (f.deviation_m <= cap.step_tolerance_m)
    return skilled
