"""Map generators and the built-in maps (modelled on thesis Figs 4.12–4.14).

Obstacle sizes of the built-ins come from the capability spec (0.8 × its limits, with a floor of ``MIN_BLOCK_M``
and ``MIN_GAP_M``), so a block is climbable and a gap jumpable by the policy the spec describes, while walls are
not. All maps use 0.05 m cells with origin (0, 0).
"""

from __future__ import annotations

import numpy as np

from s3d_shared.capability import CapabilitySpec, load_capability
from s3d_shared.terrain import TerrainMap

RESOLUTION_M = 0.05
WALL_HEIGHT_M = 1.0
GAP_DEPTH_M = -1.0
#: Smallest obstacles the built-ins draw: below these a weak policy's spec would erase them (they are then simply
#: untraversable for it, and its plans go round, honestly).
MIN_BLOCK_M = 0.08
MIN_GAP_M = 0.15


def _block_height(cap: CapabilitySpec) -> float:
    """0.8 × the spec's smaller climb (up or down), at least ``MIN_BLOCK_M``."""
    return round(max(MIN_BLOCK_M, 0.8 * min(cap.max_climb_up_m, cap.max_climb_down_m)), 3)


def _gap_width(cap: CapabilitySpec) -> float:
    """0.8 × the spec's gap, at least ``MIN_GAP_M``."""
    return round(max(MIN_GAP_M, 0.8 * cap.max_gap_m), 3)


class MapCanvas:
    """Mutable builder of a height grid in world coordinates (x, y in metres, origin (0, 0))."""

    def __init__(self, width_m: float, height_m: float, res: float = RESOLUTION_M) -> None:
        self.res = res
        self.heights = np.zeros((round(height_m / res), round(width_m / res)), dtype=np.float32)

    def rect(self, x0: float, x1: float, y0: float, y1: float, z: float) -> MapCanvas:
        """Set cells whose centres lie in [x0, x1) × [y0, y1) to height ``z`` (m)."""
        rows, cols = self.heights.shape
        xc = (np.arange(cols) + 0.5) * self.res
        yc = (rows - np.arange(rows) - 0.5) * self.res
        cm = (xc >= x0) & (xc < x1)
        rm = (yc >= y0) & (yc < y1)
        self.heights[np.ix_(rm, cm)] = z
        return self

    def build(self, name: str, description: str = "") -> TerrainMap:
        return TerrainMap(self.heights.copy(), self.res, (0.0, 0.0), name=name, description=description)


def flat(width_m: float = 10.0, height_m: float = 10.0, res: float = RESOLUTION_M) -> TerrainMap:
    """Flat ground at z = 0."""
    return MapCanvas(width_m, height_m, res).build("flat", "flat ground")


def with_block(height_m: float, width_m: float = 6.0, length_m: float = 6.0, block_x: tuple[float, float] = (2.5, 3.5),
               res: float = RESOLUTION_M) -> TerrainMap:
    """A block of ``height_m`` spanning the whole map in y between ``block_x`` (a step up then down)."""
    return MapCanvas(width_m, length_m, res).rect(*block_x, -1.0, 1e9, height_m).build(
        f"block_{height_m:.2f}", f"block {height_m:.2f} m high across the map")


def with_gap(gap_m: float, width_m: float = 6.0, length_m: float = 6.0, x0: float = 3.0,
             res: float = RESOLUTION_M) -> TerrainMap:
    """A gap (pit of depth 1 m) ``gap_m`` wide across the map in y, starting at x = ``x0``."""
    return MapCanvas(width_m, length_m, res).rect(x0, x0 + gap_m, -1.0, 1e9, GAP_DEPTH_M).build(
        f"gap_{gap_m:.2f}", f"gap {gap_m:.2f} m wide across the map")


def min_energy(cap: CapabilitySpec) -> TerrainMap:
    """10 × 10 m (thesis Fig 4.12): a wall across the map with a climbable block in it, or walk around its end.

    Start (1, 5) → goal (9, 5). The wall spans y ∈ [2, 10] at x ∈ [4.4, 5.6]; its middle y ∈ [4, 6.5] is a block
    0.8 × the spec's climb height, so the skilled path climbs over while the baseline detours below y = 2.
    """
    block = _block_height(cap)
    c = MapCanvas(10.0, 10.0)
    c.rect(4.4, 5.6, 2.0, 10.0, WALL_HEIGHT_M)
    c.rect(4.4, 5.6, 4.0, 6.5, block)
    return c.build("min_energy", f"wall with a {block:.2f} m block in it vs a detour; start (1,5) goal (9,5)")


def min_time(cap: CapabilitySpec) -> TerrainMap:
    """10 × 10 m (thesis Fig 4.13): two gaps across the map, open at opposite ends (a long zig-zag detour).

    Start (1, 5) → goal (9, 5). Gaps 0.8 × the spec's gap width at x ≈ 3.2 (open below y = 0.8) and x ≈ 6.5
    (open above y = 9.2).
    """
    g = _gap_width(cap)
    c = MapCanvas(10.0, 10.0)
    c.rect(3.2, 3.2 + g, 0.8, 10.0, GAP_DEPTH_M)
    c.rect(6.5, 6.5 + g, 0.0, 9.2, GAP_DEPTH_M)
    return c.build("min_time", f"two {g:.2f} m gaps vs a zig-zag detour; start (1,5) goal (9,5)")


def long_horizon(cap: CapabilitySpec) -> TerrainMap:
    """15 × 20 m (thesis Fig 4.14): blocks and gaps in series between start (7.5, 1) and goal (7.5, 19).

    Four barriers across x, alternately a climbable block and a jumpable gap, each open at alternating ends.
    """
    block = _block_height(cap)
    g = _gap_width(cap)
    c = MapCanvas(15.0, 20.0)
    c.rect(1.5, 15.0, 4.0, 5.2, block)          # block, open at the left
    c.rect(0.0, 13.5, 8.0, 8.0 + g, GAP_DEPTH_M)  # gap, open at the right
    c.rect(1.5, 15.0, 11.5, 12.7, block)        # block, open at the left
    c.rect(0.0, 13.5, 15.5, 15.5 + g, GAP_DEPTH_M)  # gap, open at the right
    return c.build("long_horizon", f"{block:.2f} m blocks and {g:.2f} m gaps in series; start (7.5,1) goal (7.5,19)")


#: Suggested start/goal (x, y, heading) for each built-in map (used by the demo and the benchmark).
BUILTIN_TASKS: dict[str, tuple[tuple[float, float, float], tuple[float, float]]] = {
    "flat": ((1.0, 1.0, 0.0), (9.0, 9.0)),
    "min_energy": ((1.0, 5.0, 0.0), (9.0, 5.0)),
    "min_time": ((1.0, 5.0, 0.0), (9.0, 5.0)),
    "long_horizon": ((7.5, 1.0, np.pi / 2), (7.5, 19.0)),
}


def builtin_maps(cap: CapabilitySpec | None = None) -> dict[str, TerrainMap]:
    """The built-in maps keyed by name, sized for ``cap`` (default: ``load_capability()``)."""
    cap = cap or load_capability()
    return {"flat": flat(), "min_energy": min_energy(cap), "min_time": min_time(cap),
            "long_horizon": long_horizon(cap)}
