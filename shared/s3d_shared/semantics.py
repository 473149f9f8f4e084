"""Local terrain semantics: where the robot can stand, judged from the ground around each cell, never from a
global floor (a map whose median is not the start's level — stairs to a landing, a ramp to a platform — used to
read its start as a wall).

``surface(terrain)`` fits a plane to the heights within ``FOOT_RADIUS_M`` of every cell (box-filter moments, so a
whole map costs a few correlations) and returns per cell: the fitted slope (deg), its downhill direction, the
roughness (``√3 ×`` the RMS residual: the amplitude ``a`` of uniform ±a relief with that RMS, the unit
``eval-policy`` measures roughness in) and whether any cell in the window is unknown (NaN).

``standable(terrain, cap)`` → (H, W) bool: known, slope ≤ the steeper of the spec's slope limits, roughness ≤ its
limit. A cell beside a riser, a wall or a pit edge fails the roughness test (the step is inside its footprint), so
waypoints keep off stair treads shorter than the footprint and off block edges.

``why_not_standable(terrain, cap, x, y)`` gives the reason for one point: ``unknown``, ``slope`` (with the angle),
a wall, a riser or an edge under the footprint, a pit (ground on every side rises higher than the robot can climb),
a wall top or ledge (ground on every side drops further than it can climb down), or ``""``. Pit and ledge are
judged only for starts and goals: as sampled nodes they are harmless (no traversable edge leaves them).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import ndimage

from s3d_shared.capability import CapabilitySpec
from s3d_shared.terrain import TerrainMap

#: Radius (m) of the disc the surface is fitted over: the Go1's footprint (feet ±0.19 m × ±0.13 m from the trunk).
FOOT_RADIUS_M = 0.2
#: A pit: ground within this radius (m) rises above the point by more than the spec's climb in every quadrant.
PIT_RADIUS_M = 1.0


def _disc(radius_cells: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r = radius_cells
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1].astype(np.float64)
    w = (dx * dx + dy * dy <= r * r + 1e-9).astype(np.float64)
    return w, dx * w, -dy * w  # rows grow downwards (−y)


def surface(terrain: TerrainMap, radius_m: float = FOOT_RADIUS_M) -> dict[str, np.ndarray]:
    """Per-cell local plane fit (cached per map): ``slope_deg``, ``gx``/``gy`` (dz/dx, dz/dy), ``roughness_m``,
    ``unknown`` (any NaN within the disc), all (H, W)."""
    key = f"surface:{radius_m:.3f}"
    if key in terrain.cache:
        return terrain.cache[key]
    h = np.asarray(terrain.heights, dtype=np.float64)
    nan = ~np.isfinite(h)
    for mask in (terrain.unknown, terrain.cache.get("source_unknown")):  # the map's own, or the one it stands for
        if mask is not None:
            nan = nan | mask
    z = np.where(nan, 0.0, h)
    res = terrain.resolution
    r = max(1, int(round(radius_m / res)))
    w, wx, wy = _disc(r)
    n = w.sum()
    sxx = float((wx * wx / np.maximum(w, 1e-12)).sum()) * res * res  # Σ dx² (m²)
    syy = float((wy * wy / np.maximum(w, 1e-12)).sum()) * res * res

    def corr(a: np.ndarray, k: np.ndarray) -> np.ndarray:
        return ndimage.correlate(a, k, mode="nearest")

    mean = corr(z, w) / n
    gx = corr(z, wx) * res / sxx
    gy = corr(z, wy) * res / syy
    ss = corr(z * z, w)
    resid = ss - n * mean**2 - gx**2 * sxx - gy**2 * syy  # Σ residual² (orthogonal basis on a symmetric disc)
    rough = np.sqrt(3.0 * np.maximum(resid, 0.0) / n)
    unknown = corr(nan.astype(np.float64), w) > 0.5
    out = {"slope_deg": np.degrees(np.arctan(np.hypot(gx, gy))), "gx": gx, "gy": gy, "roughness_m": rough,
           "unknown": unknown}
    terrain.cache[key] = out
    return out


def standable(terrain: TerrainMap, cap: CapabilitySpec) -> np.ndarray:
    """(H, W) bool: cells the robot can stand on (see the module docstring); cached per map and spec."""
    key = f"standable:{cap.max_slope_up_deg}:{cap.max_slope_down_deg}:{cap.max_roughness_m}"
    if key not in terrain.cache:
        s = surface(terrain)
        terrain.cache[key] = (~s["unknown"] & (s["slope_deg"] <= max(cap.max_slope_up_deg, cap.max_slope_down_deg))
                              & (s["roughness_m"] <= cap.max_roughness_m))
    return terrain.cache[key]


def in_pit(terrain: TerrainMap, cap: CapabilitySpec, x: float, y: float, radius_m: float = PIT_RADIUS_M) -> bool:
    """Whether (x, y) lies in a pit: in each of the four quadrants around it, ground within ``radius_m`` rises
    more than the spec's climb above it (the robot cannot step out on any side)."""
    return _every_quadrant(terrain, x, y, radius_m, lambda q, z0: q.max() - z0 > cap.plan_climb_up_m)


def on_ledge(terrain: TerrainMap, cap: CapabilitySpec, x: float, y: float, radius_m: float = PIT_RADIUS_M) -> bool:
    """Whether (x, y) lies on top of a wall or ledge: in each of the four quadrants around it, ground within
    ``radius_m`` drops more than the spec's climb down below it (the robot cannot step off on any side)."""
    return _every_quadrant(terrain, x, y, radius_m, lambda q, z0: z0 - q.min() > cap.max_climb_down_m)


def _every_quadrant(terrain: TerrainMap, x: float, y: float, radius_m: float,
                    holds: Callable[[np.ndarray, float], bool]) -> bool:
    """Whether ``holds(heights of the quadrant, z at the point)`` is true in all four quadrants of ``radius_m``
    around (x, y) (False off the map). Heights are finite: unknown cells hold their filled heights."""
    h = terrain.heights
    r0, c0 = (int(v[0]) for v in terrain.world_to_cell(np.array([x]), np.array([y])))
    rows, cols = h.shape
    if not (0 <= r0 < rows and 0 <= c0 < cols):
        return False
    k = int(round(radius_m / terrain.resolution))
    z0 = float(h[r0, c0])
    up, down = slice(max(0, r0 - k), r0 + 1), slice(r0, min(rows, r0 + k + 1))
    left, right = slice(max(0, c0 - k), c0 + 1), slice(c0, min(cols, c0 + k + 1))
    return all(bool(holds(h[rs, cs], z0)) for rs in (up, down) for cs in (left, right))


def why_not_standable(terrain: TerrainMap, cap: CapabilitySpec, x: float, y: float) -> str:
    """The reason (x, y) is not a place to stand, for an error detail; "" when it is one."""
    r, c = (int(v[0]) for v in terrain.world_to_cell(np.array([x]), np.array([y])))
    s = surface(terrain)
    if s["unknown"][r, c]:
        return "unknown: the map has no height there (or within the robot's footprint)"
    if in_pit(terrain, cap, x, y):
        return f"inside a pit: the ground rises more than {cap.plan_climb_up_m:g} m on every side"
    if on_ledge(terrain, cap, x, y):
        return f"on a wall or ledge: the ground drops more than {cap.max_climb_down_m:g} m on every side"
    slope, rough = float(s["slope_deg"][r, c]), float(s["roughness_m"][r, c])
    lim = max(cap.max_slope_up_deg, cap.max_slope_down_deg)
    if rough > cap.max_roughness_m:
        return (f"on a wall, a step or an edge: the ground under the footprint varies by ±{rough:.3f} m "
                f"(> {cap.max_roughness_m:g} m)")
    if slope > lim:
        return f"too steep: slope {slope:.0f}° > {lim:g}°"
    return ""
