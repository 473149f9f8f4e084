"""Static data-collection worlds (thesis 4.0.2, Fig 4.4): block, gap and hurdle worlds as ``TerrainMap``s.

A world is a grid of square arenas (``ARENA_M`` on a side), each holding ONE obstacle of one size, so that a local
patch (3.44 × 2.75 m) sees one obstacle type and size at a time. Sizes come from the capability spec and reach a bit
beyond it (``obstacle_sizes``), so the data holds failures as well as successes; size 0 is a flat arena (walking).

- block world:  a square plateau of height ``size`` (side 2.2–3.0 m): climbing up onto it, down off it.
- gap world:    a trench ``size`` wide (depth ``GAP_DEPTH_M``) and 3.5–5 m long, along x or y: jumping across.
- hurdle world: a wall ``size`` high, 0.10–0.20 m thick and 3.5–5 m long, along x or y: crossing over.

A *layout* is one seeded draw of the world (arena order, obstacle footprints and orientations, a small jitter of the
sizes): datasets are split into train / validation / test by layout, never by sample.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from s3d_shared.capability import CapabilitySpec
from s3d_shared.maps import MapCanvas
from s3d_shared.terrain import TerrainMap

WORLD_KINDS = ("block", "gap", "hurdle")
ARENA_M = 6.0
RESOLUTION_M = 0.05
GAP_DEPTH_M = -1.0
#: Sizes reach ``max(BEYOND_FACTOR · capability, capability + BEYOND_M)`` (the policy's limit and a bit beyond).
BEYOND_FACTOR = 1.5
BEYOND_M = 0.15
N_SIZES = 8


@dataclass(frozen=True)
class Arena:
    """One arena of a world: bounds (m, world frame), obstacle kind and size (m; 0 = flat), obstacle rectangle."""

    index: int
    x0: float
    x1: float
    y0: float
    y1: float
    kind: str  # block | gap | hurdle
    size_m: float
    rect: tuple[float, float, float, float] | None  # obstacle (x0, x1, y0, y1), None for a flat arena
    z_m: float  # height of the cells inside ``rect`` (negative for a gap)

    @property
    def centre(self) -> tuple[float, float]:
        return 0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1)


@dataclass(frozen=True)
class World:
    """A generated world: its kind, layout id, map and arenas."""

    kind: str
    layout: int
    terrain: TerrainMap
    arenas: tuple[Arena, ...]

    def arena_of(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(N,) arena index containing each point, -1 outside every arena."""
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        out = np.full(x.shape, -1, np.int64)
        for a in self.arenas:
            out[(x >= a.x0) & (x < a.x1) & (y >= a.y0) & (y < a.y1)] = a.index
        return out


def capability_limit(kind: str, cap: CapabilitySpec) -> float:
    """The capability spec's limit (m) for the obstacle of a world kind."""
    if kind == "block":
        return max(cap.max_climb_up_m, cap.max_climb_down_m)
    if kind == "gap":
        return cap.max_gap_m
    if kind == "hurdle":
        return cap.max_hurdle_m
    raise ValueError(f"unknown world kind {kind!r} (expected one of {WORLD_KINDS})")


#: The thesis's size ranges (4.0.2: blocks and hurdles up to 1.0 m, gaps up to 1.2 m), for ``top="thesis"``.
THESIS_TOP_M = {"block": 1.0, "gap": 1.2, "hurdle": 1.0}


def obstacle_sizes(kind: str, cap: CapabilitySpec, n: int = N_SIZES, top: float | str | None = None) -> list[float]:
    """Obstacle sizes (m) of a world: 0 (flat) then ``n`` sizes evenly up to the capability limit and beyond.

    The top size is ``max(BEYOND_FACTOR · limit, limit + BEYOND_M)`` (at least 0.2 m), or ``top`` (m, or
    ``"thesis"`` for ``THESIS_TOP_M``) when the spec is known to understate the policy; heights are rounded to
    centimetres, gap widths to whole map cells.
    """
    lim = capability_limit(kind, cap)
    if top == "thesis":
        top = THESIS_TOP_M[kind]
    top = float(top) if top is not None else max(BEYOND_FACTOR * lim, lim + BEYOND_M, 0.2)
    sizes = np.linspace(top / n, top, n)
    quantum = RESOLUTION_M if kind == "gap" else 0.01  # gap widths are whole map cells (no aliasing)
    sizes = np.round(np.round(sizes / quantum) * quantum, 4)
    return [0.0] + sorted({float(s) for s in sizes if s > 0})


def _seed(kind: str, layout: int, seed: int) -> int:
    return zlib.crc32(f"{kind}:{layout}:{seed}".encode())


def make_world(kind: str, layout: int, cap: CapabilitySpec, sizes: list[float] | None = None, seed: int = 0,
               arena_m: float = ARENA_M, res: float = RESOLUTION_M) -> World:
    """Draw layout ``layout`` of a world ``kind`` (deterministic in ``kind``, ``layout``, ``seed``).

    ``sizes`` (m) default to ``obstacle_sizes(kind, cap)``; each layout shuffles their arena order and jitters
    non-zero heights by up to ±0.01 m (layout 0 keeps them exact; gap widths stay whole cells).
    """
    if kind not in WORLD_KINDS:
        raise ValueError(f"unknown world kind {kind!r} (expected one of {WORLD_KINDS})")
    rng = np.random.default_rng(_seed(kind, layout, seed))
    sizes = list(obstacle_sizes(kind, cap) if sizes is None else sizes)
    order = rng.permutation(len(sizes)) if layout > 0 else np.arange(len(sizes))
    n = len(sizes)
    ncols = int(np.ceil(np.sqrt(n)))
    nrows = int(np.ceil(n / ncols))
    canvas = MapCanvas(ncols * arena_m, nrows * arena_m, res)
    arenas = []
    for i, si in enumerate(order.tolist()):
        size = float(sizes[si])
        if size > 0 and layout > 0 and kind != "gap":
            size = float(max(0.01, size + rng.uniform(-0.01, 0.01)))
        gx, gy = i % ncols, i // ncols
        ax0, ay0 = gx * arena_m, gy * arena_m
        cx = ax0 + arena_m / 2 + rng.uniform(-0.3, 0.3)
        cy = ay0 + arena_m / 2 + rng.uniform(-0.3, 0.3)
        rect = None
        z = 0.0
        if size > 0:
            if kind == "block":
                sx, sy = rng.uniform(2.2, 3.0, 2)
                along, across = sx, sy
                z = size
            elif kind == "gap":
                along, across = rng.uniform(3.5, 5.0), size
                z = GAP_DEPTH_M
            else:
                along, across = rng.uniform(3.5, 5.0), rng.uniform(0.10, 0.20)
                z = size
            if kind != "block" and rng.uniform() < 0.5:  # trench / wall along x instead of y
                along, across = across, along
            # (along, across) = (extent in y, extent in x) for gaps/hurdles running along y
            hx, hy = (across / 2, along / 2) if kind != "block" else (along / 2, across / 2)
            rect = (cx - hx, cx + hx, cy - hy, cy + hy)
            canvas.rect(*rect, z)
        arenas.append(Arena(i, ax0, ax0 + arena_m, ay0, ay0 + arena_m, kind, round(size, 4), rect, z))
    terrain = canvas.build(f"{kind}_world_{layout}", f"{kind} world, layout {layout}: sizes {sorted(sizes)} m")
    return World(kind, layout, terrain, tuple(arenas))
