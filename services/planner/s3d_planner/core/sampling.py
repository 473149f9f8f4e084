"""PRM sampling in 2-D (thesis 3.2.3 step 1, 4.0.2): free-space rules and seeded samples.

Free space for waypoints is judged locally (``s3d_shared.semantics``), never against a global floor: a cell is free
when the robot can stand there (known ground, slope and roughness within the spec over its footprint) and it lies
at least ``EDGE_CLEARANCE_M`` (the contract constant of ``s3d_shared.rules``) from any obstacle edge. An edge is a
cell whose 3×3 neighbourhood spans more height than flat, sloped or rough ground can (``edge_tolerance_m``: the
step tolerance, or ±roughness plus two cells of the steepest allowed slope, whichever is larger).
Extra samples are placed on both sides of obstacle edges so that crossings exist.
"""

from __future__ import annotations

import numpy as np

from s3d_shared.capability import CapabilitySpec
from s3d_shared.rules import EDGE_CLEARANCE_M
from s3d_shared.semantics import standable
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import dilate, step_edges

#: Distance from an obstacle edge at which the crossing samples are placed (m).
CROSSING_OFFSET_M = 0.4


def edge_tolerance_m(terrain: TerrainMap, cap: CapabilitySpec) -> float:
    """Height span (m) of a 3×3 neighbourhood above which its centre is an obstacle edge: what flat ground (the
    step tolerance), or ground at the spec's roughness and steepest slope, can span."""
    slope = np.tan(np.radians(max(cap.max_slope_up_deg, cap.max_slope_down_deg)))
    return float(max(cap.step_tolerance_m, 2.0 * cap.max_roughness_m + 2.0 * terrain.resolution * slope))


def occupancy(terrain: TerrainMap, cap: CapabilitySpec) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) bool masks: (not standable, obstacle-edge cells), cached per map and spec."""
    return ~standable(terrain, cap), step_edges(terrain, edge_tolerance_m(terrain, cap))


def free_mask(terrain: TerrainMap, cap: CapabilitySpec) -> np.ndarray:
    """(H, W) bool: cells where a waypoint may be sampled, ``EDGE_CLEARANCE_M`` from obstacle edges (cached per map
    and spec)."""
    key = f"free:{cap.model_dump_json()}:{EDGE_CLEARANCE_M}"
    if key not in terrain.cache:
        occupied, edges = occupancy(terrain, cap)
        near = dilate(edges, int(np.ceil(EDGE_CLEARANCE_M / terrain.resolution)))
        terrain.cache[key] = ~(occupied | near)
    return terrain.cache[key]


def in_mask(terrain: TerrainMap, mask: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Look up a cell mask at world points; False off the map."""
    r, c = terrain.world_to_cell(x, y)
    rows, cols = mask.shape
    ok = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
    out = np.zeros(np.shape(r), bool)
    out[ok] = mask[r[ok], c[ok]]
    return out


def sample_nodes(terrain: TerrainMap, cap: CapabilitySpec, n: int, seed: int,
                 crossing_fraction: float = 0.2) -> tuple[np.ndarray, int]:
    """``n`` uniform free-space samples plus crossing samples: ((M, 2) world xy, number of crossing samples).

    Reproducible for a given seed. Uniform samples are drawn until ``n`` are free (bounded attempts).
    """
    rng = np.random.default_rng(seed)
    free = free_mask(terrain, cap)
    x0, x1, y0, y1 = terrain.extent
    pts: list[np.ndarray] = []
    have = 0
    for _ in range(50):
        if have >= n:
            break
        k = max(64, int((n - have) * 1.5 / max(free.mean(), 0.05)))
        cand = np.stack([rng.uniform(x0, x1, k), rng.uniform(y0, y1, k)], axis=1)
        cand = cand[in_mask(terrain, free, cand[:, 0], cand[:, 1])][: n - have]
        pts.append(cand)
        have += len(cand)
    uniform = np.concatenate(pts) if pts else np.zeros((0, 2))
    crossing = _crossing_samples(terrain, cap, free, rng, int(round(crossing_fraction * n)))
    return np.concatenate([uniform, crossing]), len(crossing)


def _crossing_samples(terrain: TerrainMap, cap: CapabilitySpec, free: np.ndarray, rng: np.random.Generator,
                      k: int) -> np.ndarray:
    """Pairs of points ``CROSSING_OFFSET_M`` either side of edge cells of traversable obstacles (kept if free)."""
    if k <= 0:
        return np.zeros((0, 2))
    h = terrain.heights
    _, edges = occupancy(terrain, cap)
    gy, gx = np.gradient(h.astype(np.float64))  # along rows (down = -y) and columns (+x)
    rr, cc = np.nonzero(edges)
    if len(rr) == 0:
        return np.zeros((0, 2))
    pick = rng.choice(len(rr), size=min(len(rr), 4 * k), replace=len(rr) < 4 * k)
    rr, cc = rr[pick], cc[pick]
    nx, ny = gx[rr, cc], -gy[rr, cc]
    norm = np.hypot(nx, ny)
    keep = norm > 1e-9
    rr, cc, nx, ny, norm = rr[keep], cc[keep], nx[keep], ny[keep], norm[keep]
    nx, ny = nx / norm, ny / norm
    ex, ey = terrain.cell_centre(rr, cc)
    out = []
    for sgn in (1.0, -1.0):
        px = ex + sgn * CROSSING_OFFSET_M * nx
        py = ey + sgn * CROSSING_OFFSET_M * ny
        out.append(np.stack([px, py], axis=1))
    both = np.concatenate(out)
    both = both[in_mask(terrain, free, both[:, 0], both[:, 1])]
    if len(both) > k:
        both = both[rng.choice(len(both), size=k, replace=False)]
    return both
