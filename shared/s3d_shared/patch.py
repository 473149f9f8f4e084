"""The planner's local terrain patch (thesis Fig 3.8): 3.44 m × 2.752 m, oriented along the robot's heading.

The patch covers ``forward ∈ [-BACK_M, LENGTH_M - BACK_M)`` (one robot length behind, four ahead: offset to the
front) and ``left ∈ [-WIDTH_M/2, WIDTH_M/2)`` in the robot frame, sampled on a ``ROWS × COLS`` grid of
``CELL_M`` cells. Array convention as for maps, seen from above with the robot facing up: row 0 is the FRONT
(farthest ahead), column 0 the robot's LEFT. Values are heights relative to the ground under the robot (m).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from s3d_shared.terrain import TerrainMap

ROBOT_LENGTH_M = 0.688
LENGTH_M = 5 * ROBOT_LENGTH_M  # 3.44 along the heading
WIDTH_M = 4 * ROBOT_LENGTH_M  # 2.752 across
BACK_M = ROBOT_LENGTH_M  # extent behind the robot
CELL_M = 0.086
ROWS = round(LENGTH_M / CELL_M)  # 40
COLS = round(WIDTH_M / CELL_M)  # 32

#: Cell-centre offsets in the robot frame: forward (ROWS,), left (COLS,).
FORWARD_OFFSETS = (LENGTH_M - BACK_M) - (np.arange(ROWS) + 0.5) * CELL_M
LEFT_OFFSETS = WIDTH_M / 2 - (np.arange(COLS) + 0.5) * CELL_M


def in_patch(forward: Any, left: Any) -> np.ndarray:
    """Whether robot-frame points (m) lie inside the patch."""
    f = np.asarray(forward)
    lft = np.asarray(left)
    return (f >= -BACK_M) & (f < LENGTH_M - BACK_M) & (np.abs(lft) < WIDTH_M / 2)


def extract_patches(terrain: TerrainMap, x: Any, y: Any, heading: Any) -> np.ndarray:
    """Patches for robots at world (x, y) facing ``heading`` (arrays of N): float32 (N, ROWS, COLS).

    Heights (nearest cell) relative to the map height under each robot; off-map points read as the robot's own
    ground (0 after the subtraction).
    """
    x = np.atleast_1d(np.asarray(x, dtype=np.float64))
    y = np.atleast_1d(np.asarray(y, dtype=np.float64))
    heading = np.broadcast_to(np.asarray(heading, dtype=np.float64), x.shape)
    rows, cols = terrain.shape
    res = terrain.resolution
    padded = terrain.padded()
    cs = (np.cos(heading) / res).astype(np.float32)[:, None, None]
    sn = (np.sin(heading) / res).astype(np.float32)[:, None, None]
    f = FORWARD_OFFSETS.astype(np.float32)[None, :, None]
    lft = LEFT_OFFSETS.astype(np.float32)[None, None, :]
    # fractional column / row-from-bottom of every sample point, then nearest cell
    cx = ((x - terrain.origin[0]) / res).astype(np.float32)[:, None, None]
    cy = ((y - terrain.origin[1]) / res).astype(np.float32)[:, None, None]
    col = np.floor(cx + cs * f - sn * lft)
    rb = np.floor(cy + sn * f + cs * lft)
    col = np.clip(col, -1, cols).astype(np.int32) + 1
    row = np.clip(rows - 1 - rb, -1, rows).astype(np.int32) + 1
    h = padded[row, col]
    ground = terrain.height_at(x, y)[:, None, None]
    h = np.where(np.isnan(h), ground, h)
    return (h - ground).astype(np.float32)
