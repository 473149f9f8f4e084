"""A public, seeded course suite of 2.5D maps for legged navigation: families × difficulty levels × sizes.

``make_course(family, level, size_m, seed, pairs)`` returns a ``Course``: a ``TerrainMap`` in the documented map
format (0.05 m cells, origin (0, 0), row 0 at the top, heights in m, NaN = unknown) and ``pairs`` seeded
start/goal poses. Every course runs along +x: starts lie in the strip x ∈ [0.6, 1.8] m, goals in
x ∈ [size − 1.8, size − 0.6] m (``ZONE_M``), both strips free of walls, pits and stones, so a route exists
whenever the family's obstacles are traversable. Level 0 is easy, 2 is hard; each family's parameters at a level
are in ``family_params`` (the README table is generated from them). Same arguments → the same bytes.

Families (``FAMILIES``): clutter (walls and boxes), stairs (up to a landing and down), ramps (up to a plateau and
down), rough (uniform noise plus stones), hurdles (rows of bars), gaps (trenches and pits), blocks (a field of
boxes), multilevel (start low, goal on a platform reached by stairs or a ramp), mixed (rough ground under
blocks, a trench and hurdles), dem (a smooth random elevation model with terraces and unknown patches).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from s3d_shared.terrain import TerrainMap

RES_M = 0.05
ZONE_M = (0.6, 1.8)  # start strip x range; the goal strip mirrors it at the far end
WALL_M = 1.0
PIT_M = -1.0
COURSE_SCHEMA = "s3d.course/1"


@dataclass
class Course:
    """One course: the map and its start/goal pairs (start (x, y, heading) m, m, rad; goal (x, y) m)."""

    family: str
    level: int
    size_m: float
    seed: int
    heights: np.ndarray  # (rows, cols) float32 m, row 0 = top; NaN = unknown
    pairs: list[tuple[tuple[float, float, float], tuple[float, float]]]
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return f"{self.family}-L{self.level}-{self.size_m:g}m-s{self.seed}"

    @property
    def unknown_cells(self) -> int:
        return int(np.isnan(self.heights).sum())

    @property
    def terrain(self) -> TerrainMap:
        """The map as a ``TerrainMap``; unknown cells read as walls (the conservative "avoid" meaning) for as long
        as ``TerrainMap`` has no unknown cells of its own."""
        h = np.where(np.isfinite(self.heights), self.heights, np.float32(WALL_M)).astype(np.float32)
        return TerrainMap(h, RES_M, (0.0, 0.0), name=self.name,
                          description=f"course suite: {self.family} level {self.level}, {self.size_m:g} x "
                                      f"{self.size_m:g} m, seed {self.seed}")

    def to_json(self) -> dict[str, Any]:
        """The course as plain JSON: ``map`` in the documented map format (unknown cells → null), ``pairs``."""
        m = self.terrain.to_json()
        m["heights"] = [[None if np.isnan(v) else float(v) for v in row] for row in self.heights.tolist()]
        return {"schema": COURSE_SCHEMA, "name": self.name, "family": self.family, "level": self.level,
                "size_m": self.size_m, "seed": self.seed, "params": self.params, "map": m,
                "pairs": [{"start": {"x": s[0], "y": s[1], "heading": s[2]}, "goal": {"x": g[0], "y": g[1]}}
                          for s, g in self.pairs]}


class _Grid:
    """Height grid in world coordinates (x right, y up; row 0 = the top, largest y)."""

    def __init__(self, size_m: float) -> None:
        n = round(size_m / RES_M)
        self.size = size_m
        self.h = np.zeros((n, n), dtype=np.float64)
        self.xc = (np.arange(n) + 0.5) * RES_M
        self.yc = (n - np.arange(n) - 0.5) * RES_M
        self.X, self.Y = np.meshgrid(self.xc, self.yc)

    def box(self, x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
        return (self.X >= x0) & (self.X < x1) & (self.Y >= y0) & (self.Y < y1)

    def set(self, x0: float, x1: float, y0: float, y1: float, z: float) -> None:
        self.h[self.box(x0, x1, y0, y1)] = z

    def add(self, x0: float, x1: float, y0: float, y1: float, z: float) -> None:
        self.h[self.box(x0, x1, y0, y1)] += z

    def free_x(self) -> tuple[float, float]:
        """The x range between the start and goal strips (obstacles go here)."""
        return ZONE_M[1] + 0.4, self.size - ZONE_M[1] - 0.4


def _lerp(lo: float, hi: float, level: int) -> float:
    return lo + (hi - lo) * level / 2.0


def family_params(family: str, level: int) -> dict[str, Any]:
    """The difficulty parameters of ``family`` at ``level`` (0..2), in m and deg."""
    L = level
    table: dict[str, dict[str, Any]] = {
        "clutter": {"walls_per_100m2": _lerp(2, 6, L), "boxes_per_100m2": _lerp(3, 9, L), "box_h_m": (0.3, 1.0)},
        "stairs": {"riser_m": _lerp(0.08, 0.18, L), "tread_m": _lerp(0.45, 0.25, L), "steps": int(_lerp(3, 5, L))},
        "ramps": {"slope_deg": _lerp(5, 25, L), "rise_m": _lerp(0.3, 0.6, L)},
        "rough": {"amplitude_m": _lerp(0.02, 0.06, L), "stones_per_m2": _lerp(0.05, 0.3, L),
                  "stone_h_m": (0.03, _lerp(0.06, 0.10, L))},
        "hurdles": {"height_m": _lerp(0.1, 0.3, L), "thickness_m": (0.1, 0.2), "rows_per_10m": _lerp(2, 4, L)},
        "gaps": {"width_m": _lerp(0.2, 0.7, L), "trenches_per_10m": _lerp(1, 3, L), "pits_per_100m2": _lerp(1, 4, L)},
        "blocks": {"height_m": (0.1, _lerp(0.25, 0.55, L)), "blocks_per_100m2": _lerp(4, 10, L)},
        "multilevel": {"platform_m": _lerp(0.4, 0.8, L), "riser_m": _lerp(0.10, 0.16, L),
                       "ramp_deg": _lerp(10, 20, L)},
        "mixed": {"amplitude_m": _lerp(0.01, 0.04, L), "block_h_m": _lerp(0.2, 0.45, L),
                  "trench_m": _lerp(0.2, 0.6, L), "hurdle_m": _lerp(0.1, 0.25, L)},
        "dem": {"relief_m": _lerp(0.3, 1.0, L), "terrace_m": _lerp(0.0, 0.15, L) if L else 0.0,
                "unknown_fraction": _lerp(0.0, 0.03, L)},
    }
    if family not in table:
        raise ValueError(f"unknown family {family!r}; one of {sorted(table)}")
    return table[family]


def _clutter(g: _Grid, p: dict, rng: np.random.Generator) -> None:
    x0, x1 = g.free_x()
    area = (x1 - x0) * g.size / 100.0
    for _ in range(int(round(p["walls_per_100m2"] * area))):
        length, cx, cy = rng.uniform(1.0, 3.0), rng.uniform(x0, x1), rng.uniform(0, g.size)
        if rng.random() < 0.5:
            g.set(cx - 0.1, cx + 0.1, cy - length / 2, cy + length / 2, WALL_M)
        else:
            g.set(cx - length / 2, cx + length / 2, cy - 0.1, cy + 0.1, WALL_M)
    for _ in range(int(round(p["boxes_per_100m2"] * area))):
        w, d, cx, cy = rng.uniform(0.4, 1.0), rng.uniform(0.4, 1.0), rng.uniform(x0, x1), rng.uniform(0, g.size)
        g.set(cx - w / 2, cx + w / 2, cy - d / 2, cy + d / 2, rng.uniform(*p["box_h_m"]))


def _staircase(g: _Grid, x: float, riser: float, tread: float, steps: int, y0: float, y1: float,
               base: float = 0.0, up: bool = True) -> float:
    """Steps from x along +x, each ``tread`` long and ``riser`` higher (lower if not ``up``); returns the end x."""
    for k in range(steps):
        z = base + (k + 1) * riser if up else base - (k + 1) * riser
        g.set(x + k * tread, g.size if up else x + (k + 1) * tread, y0, y1, z)
    return x + steps * tread


def _stairs(g: _Grid, p: dict, rng: np.random.Generator) -> None:
    x0, x1 = g.free_x()
    r, t, n = p["riser_m"], p["tread_m"], p["steps"]
    xs = x0 + rng.uniform(0.0, max(0.0, (x1 - x0) - 2 * n * t - 2.0) * 0.5)
    top = n * r
    for k in range(n):  # up
        g.set(xs + k * t, xs + (k + 1) * t, 0, g.size, (k + 1) * r)
    landing = max(1.5, 0.6 * (x1 - x0) - 2 * n * t)
    g.set(xs + n * t, xs + n * t + landing, 0, g.size, top)
    xd = xs + n * t + landing
    for k in range(n):  # down
        g.set(xd + k * t, xd + (k + 1) * t, 0, g.size, top - (k + 1) * r)


def _ramp(g: _Grid, x: float, slope_deg: float, rise: float, y0: float, y1: float, up: bool = True,
          base: float = 0.0) -> float:
    run = rise / np.tan(np.deg2rad(slope_deg))
    m = g.box(x, x + run, y0, y1)
    frac = np.clip((g.X - x) / run, 0.0, 1.0)
    g.h[m] = base + (rise * frac[m] if up else rise * (1.0 - frac[m]))
    return x + run


def _ramps(g: _Grid, p: dict, rng: np.random.Generator) -> None:
    x0, x1 = g.free_x()
    a, rise = p["slope_deg"], p["rise_m"]
    run = rise / np.tan(np.deg2rad(a))
    plateau = max(1.5, (x1 - x0) - 2 * run - 1.0)
    xs = x0 + 0.5
    xe = _ramp(g, xs, a, rise, 0, g.size, up=True)
    g.set(xe, xe + plateau, 0, g.size, rise)
    _ramp(g, xe + plateau, a, rise, 0, g.size, up=False)


def _smooth_noise(g: _Grid, rng: np.random.Generator, amp: float, corr_cells: int = 2) -> np.ndarray:
    """Uniform noise in ±amp, box-smoothed over ``corr_cells`` (ground is correlated at a few cm) and rescaled."""
    n = rng.uniform(-1.0, 1.0, g.h.shape)
    k = 2 * corr_cells + 1
    c = np.cumsum(np.cumsum(np.pad(n, ((k, 0), (k, 0))), 0), 1)
    s = (c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]) / (k * k)
    s = np.roll(np.roll(s, -corr_cells, 0), -corr_cells, 1)
    return amp * s / max(np.abs(s).max(), 1e-9)


def _stones(g: _Grid, rng: np.random.Generator, per_m2: float, h: tuple[float, float], x0: float, x1: float) -> None:
    for _ in range(int(round(per_m2 * (x1 - x0) * g.size))):
        w, cx, cy = rng.uniform(0.1, 0.3), rng.uniform(x0, x1), rng.uniform(0, g.size)
        g.add(cx - w / 2, cx + w / 2, cy - w / 2, cy + w / 2, rng.uniform(*h))


def _rough(g: _Grid, p: dict, rng: np.random.Generator) -> None:
    g.h += _smooth_noise(g, rng, p["amplitude_m"])
    _stones(g, rng, p["stones_per_m2"], p["stone_h_m"], *g.free_x())


def _hurdles(g: _Grid, p: dict, rng: np.random.Generator) -> None:
    x0, x1 = g.free_x()
    rows = max(1, int(round(p["rows_per_10m"] * (x1 - x0) / 10.0)))
    for x in np.linspace(x0 + 0.5, x1 - 0.5, rows):
        th = rng.uniform(*p["thickness_m"])
        g.set(x, x + th, 0, g.size, p["height_m"] * rng.uniform(0.85, 1.0))


def _gaps(g: _Grid, p: dict, rng: np.random.Generator) -> None:
    x0, x1 = g.free_x()
    n = max(1, int(round(p["trenches_per_10m"] * (x1 - x0) / 10.0)))
    for x in np.linspace(x0 + 0.5, x1 - 1.0, n):
        g.set(x, x + p["width_m"] * rng.uniform(0.85, 1.0), 0, g.size, PIT_M)
    for _ in range(int(round(p["pits_per_100m2"] * (x1 - x0) * g.size / 100.0))):
        w, cx, cy = rng.uniform(0.3, 1.0), rng.uniform(x0, x1), rng.uniform(0, g.size)
        g.set(cx - w / 2, cx + w / 2, cy - w / 2, cy + w / 2, PIT_M)


def _blocks(g: _Grid, p: dict, rng: np.random.Generator) -> None:
    x0, x1 = g.free_x()
    for _ in range(int(round(p["blocks_per_100m2"] * (x1 - x0) * g.size / 100.0))):
        w, d, cx, cy = rng.uniform(0.8, 2.0), rng.uniform(0.8, 2.0), rng.uniform(x0, x1), rng.uniform(0, g.size)
        g.set(cx - w / 2, cx + w / 2, cy - d / 2, cy + d / 2, rng.uniform(*p["height_m"]))


def _multilevel(g: _Grid, p: dict, rng: np.random.Generator) -> None:
    """Low ground on the start side, a platform on the goal side; its front face is a wall except for a staircase
    in one band of y and a ramp in another."""
    x0, x1 = g.free_x()
    top, r = p["platform_m"], p["riser_m"]
    n = int(np.ceil(top / r))
    r = top / n
    tread = 0.32
    run = top / np.tan(np.deg2rad(p["ramp_deg"]))
    xp = min(x0 + 0.5 + max(n * tread, run), x1 - 1.0)  # the platform's front edge
    g.set(xp, g.size, 0, g.size, top)
    s = g.size
    band = max(1.2, 0.15 * s)
    ys = rng.uniform(0.1 * s, 0.45 * s - band)
    yr = rng.uniform(0.55 * s, 0.9 * s - band)
    for k in range(n):  # stairs: step k at x in [xp - (n - k) * tread, xp - (n - k - 1) * tread)
        g.set(xp - (n - k) * tread, xp - (n - k - 1) * tread, ys, ys + band, (k + 1) * r)
    _ramp(g, xp - run, p["ramp_deg"], top, yr, yr + band, up=True)


def _mixed(g: _Grid, p: dict, rng: np.random.Generator) -> None:
    x0, x1 = g.free_x()
    span = x1 - x0
    g.h += _smooth_noise(g, rng, p["amplitude_m"])
    for _ in range(max(2, int(g.size / 3))):
        w, cx, cy = rng.uniform(0.8, 1.6), rng.uniform(x0, x0 + 0.4 * span), rng.uniform(0, g.size)
        g.set(cx - w / 2, cx + w / 2, cy - w / 2, cy + w / 2, p["block_h_m"] * rng.uniform(0.6, 1.0))
    xt = x0 + 0.5 * span
    g.set(xt, xt + p["trench_m"], 0, g.size, PIT_M)
    for x in (x0 + 0.7 * span, x0 + 0.85 * span):
        g.set(x, x + rng.uniform(0.1, 0.2), 0, g.size, p["hurdle_m"])


def _dem(g: _Grid, p: dict, rng: np.random.Generator) -> None:
    """A sum of Gaussian hills (2–5 m wide) scaled to ``relief_m``, quantised into terraces, with unknown blobs."""
    x0, x1 = g.free_x()
    z = np.zeros_like(g.h)
    for _ in range(max(4, int(g.size))):
        cx, cy, sig = rng.uniform(x0, x1), rng.uniform(0, g.size), rng.uniform(1.0, 2.5)
        z += rng.uniform(-1, 1) * np.exp(-((g.X - cx) ** 2 + (g.Y - cy) ** 2) / (2 * sig**2))
    z = p["relief_m"] * z / max(np.abs(z).max(), 1e-9)
    if p["terrace_m"] > 0:
        z = np.round(z / p["terrace_m"]) * p["terrace_m"]
    g.h += z
    if p["unknown_fraction"] > 0:
        target = p["unknown_fraction"] * (x1 - x0) * g.size
        covered = 0.0
        while covered < target:
            w, cx, cy = rng.uniform(0.3, 1.0), rng.uniform(x0, x1), rng.uniform(0, g.size)
            g.h[g.box(cx - w / 2, cx + w / 2, cy - w / 2, cy + w / 2)] = np.nan
            covered += w * w


_BUILD = {"clutter": _clutter, "stairs": _stairs, "ramps": _ramps, "rough": _rough, "hurdles": _hurdles,
          "gaps": _gaps, "blocks": _blocks, "multilevel": _multilevel, "mixed": _mixed, "dem": _dem}
FAMILIES: tuple[str, ...] = tuple(_BUILD)
LEVELS = (0, 1, 2)
SIZES_M = (10.0, 20.0, 30.0)


def _zone_heights(g: _Grid, family: str) -> None:
    """Keep the start and goal strips free of walls, pits, stones and unknown cells (rough ground stays rough)."""
    lo, hi = ZONE_M
    for a, b in ((0.0, hi + 0.3), (g.size - hi - 0.3, g.size)):
        m = g.box(a, b, 0, g.size)
        if family in ("rough", "mixed"):
            g.h[m] = np.clip(np.nan_to_num(g.h[m]), -0.02, 0.02)
        elif family == "dem":
            g.h[m] = np.nanmedian(g.h[m]) if np.isfinite(g.h[m]).any() else 0.0
        elif family == "multilevel":
            pass  # the start side is the low ground, the goal side the platform: both already flat
        else:
            g.h[m] = g.h[m].min() if family in ("stairs", "ramps") else 0.0


def _pairs(g: _Grid, n: int, rng: np.random.Generator) -> list[tuple[tuple[float, float, float], tuple[float, float]]]:
    lo, hi = ZONE_M
    out = []
    for _ in range(n):
        sx, sy = rng.uniform(lo, hi), rng.uniform(0.8, g.size - 0.8)
        gx, gy = rng.uniform(g.size - hi, g.size - lo), rng.uniform(0.8, g.size - 0.8)
        heading = float(np.arctan2(gy - sy, gx - sx) + rng.uniform(-0.5, 0.5))
        out.append(((round(sx, 3), round(sy, 3), round(heading, 4)), (round(gx, 3), round(gy, 3))))
    return out


def make_course(family: str, level: int, size_m: float = 10.0, seed: int = 0, pairs: int = 5) -> Course:
    """One seeded course (deterministic in its arguments)."""
    if level not in LEVELS:
        raise ValueError(f"level must be one of {LEVELS}")
    if not 8.0 <= size_m <= 60.0:
        raise ValueError("size_m must be within 8..60 m")
    p = family_params(family, level)
    key = (FAMILIES.index(family), level, int(round(size_m * 100)), seed)
    rng = np.random.default_rng(np.random.SeedSequence(list(key)))
    g = _Grid(size_m)
    _BUILD[family](g, p, rng)
    _zone_heights(g, family)
    h = np.round(g.h, 4).astype(np.float32)
    return Course(family, level, size_m, seed, h, _pairs(g, pairs, rng), p)


def suite(sizes: tuple[float, ...] = (10.0, 20.0), levels: tuple[int, ...] = LEVELS,
          families: tuple[str, ...] = FAMILIES, seed: int = 0, pairs: int = 5) -> list[Course]:
    """Every (family, level, size) course for ``seed``."""
    return [make_course(f, lv, s, seed, pairs) for f in families for lv in levels for s in sizes]
