"""Terrain height maps (docs/architecture.md §3.2).

A map is a height grid ``heights[r, c]`` in metres with ``resolution`` m/cell and ``origin`` the world (x, y) of
the grid's lower-left corner. Image convention: row 0 is the TOP (largest y), column 0 the left (smallest x), so
cell (r, c) has its centre at ``x = ox + (c + 0.5)·res``, ``y = oy + (H − r − 0.5)·res``.

Unknown cells (where the sensor saw nothing) come as NaN, JSON ``null`` or PNG alpha 0. The map keeps them in
``unknown`` ((H, W) bool) and fills ``heights`` there with the nearest known cell's height, so every consumer
(physics, height scans, patches) reads finite numbers; what unknown cells MEAN is the planner's choice
(``avoid``: ``with_unknown_as_walls()``; ``traversable``: the filled heights as they are).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Largest grid accepted from users (cells). 1000 × 1000 at 0.05 m is 50 × 50 m.
MAX_CELLS = 1_000_000
#: Height values outside this range (m) are rejected as nonsense.
MAX_ABS_HEIGHT_M = 100.0


class MapError(ValueError):
    """An invalid map. ``code`` is the stable problem code (``invalid_map``, ``map_too_large``)."""

    def __init__(self, detail: str, code: str = "invalid_map") -> None:
        super().__init__(detail)
        self.code = code
        self.detail = detail


@dataclass(frozen=True, eq=False)
class TerrainMap:
    """A height grid. ``heights``: (H, W) float32 metres, row 0 = top (largest y)."""

    heights: np.ndarray
    resolution: float
    origin: tuple[float, float] = (0.0, 0.0)
    name: str = ""
    description: str = field(default="", compare=False)
    #: Derived grids computed once per map (padded heights, masks); never part of the map's value.
    cache: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    #: (H, W) bool, True where the height is unknown (NaN on input); None when every cell is known.
    unknown: np.ndarray | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        h = np.asarray(self.heights, dtype=np.float32)
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise MapError(f"heights must be a 2-D grid of at least 2x2 cells, got shape {h.shape}")
        if h.size > MAX_CELLS:
            raise MapError(f"map has {h.size} cells, the limit is {MAX_CELLS}", code="map_too_large")
        if np.isinf(h).any():
            raise MapError("heights contain infinite values")
        nan = np.isnan(h)
        if self.unknown is not None:
            nan = nan | np.asarray(self.unknown, dtype=bool)
        if nan.all():
            raise MapError("every height is unknown")
        if nan.any():
            h = _fill_nearest(np.where(nan, np.nan, h), nan)
            nan.setflags(write=False)
            object.__setattr__(self, "unknown", nan)
        else:
            object.__setattr__(self, "unknown", None)
        if np.abs(h).max() > MAX_ABS_HEIGHT_M:
            raise MapError(f"heights must lie within ±{MAX_ABS_HEIGHT_M} m")
        if not (isinstance(self.resolution, (int, float)) and 0.005 <= self.resolution <= 1.0):
            raise MapError(f"resolution must be within [0.005, 1.0] m/cell, got {self.resolution!r}")
        ox, oy = (float(v) for v in self.origin)
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise MapError("origin must be finite")
        h.setflags(write=False)
        object.__setattr__(self, "heights", h)
        object.__setattr__(self, "resolution", float(self.resolution))
        object.__setattr__(self, "origin", (ox, oy))

    @property
    def unknown_cells(self) -> int:
        """Number of unknown cells."""
        return 0 if self.unknown is None else int(self.unknown.sum())

    def with_unknown_as_walls(self, rise_m: float = 2.0) -> TerrainMap:
        """A copy where unknown cells are walls ``rise_m`` above the highest known cell (never stood on, never
        crossed, never passed within the clearance): the planner's ``unknown: "avoid"``. Cached."""
        if self.unknown is None:
            return self
        if "unknown_as_walls" not in self.cache:
            top = float(self.heights[~self.unknown].max()) + rise_m
            h = np.where(self.unknown, np.float32(min(top, MAX_ABS_HEIGHT_M)), self.heights)
            t = TerrainMap(h, self.resolution, self.origin, self.name, self.description)
            t.cache["source_unknown"] = self.unknown
            self.cache["unknown_as_walls"] = t
        return self.cache["unknown_as_walls"]

    def with_unknown_known(self) -> TerrainMap:
        """A copy that treats the filled heights as known (the planner's ``unknown: "traversable"``)."""
        if self.unknown is None:
            return self
        if "unknown_known" not in self.cache:
            self.cache["unknown_known"] = TerrainMap(self.heights, self.resolution, self.origin, self.name,
                                                     self.description)
        return self.cache["unknown_known"]

    # ---- geometry ----------------------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) in cells."""
        return self.heights.shape  # type: ignore[return-value]

    @property
    def size_m(self) -> tuple[float, float]:
        """(width along x, height along y) in metres."""
        h, w = self.shape
        return w * self.resolution, h * self.resolution

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) world bounds in metres."""
        w, h = self.size_m
        ox, oy = self.origin
        return ox, ox + w, oy, oy + h

    def cell_centre(self, r: Any, c: Any) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) of cell centres; ``r``, ``c`` scalars or arrays."""
        rows = self.shape[0]
        x = self.origin[0] + (np.asarray(c) + 0.5) * self.resolution
        y = self.origin[1] + (rows - np.asarray(r) - 0.5) * self.resolution
        return x, y

    def world_to_cell(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        """Integer (r, c) of the cells containing world points (may be out of range)."""
        rows = self.shape[0]
        c = np.floor((np.asarray(x, dtype=np.float64) - self.origin[0]) / self.resolution).astype(np.int64)
        r = rows - 1 - np.floor((np.asarray(y, dtype=np.float64) - self.origin[1]) / self.resolution).astype(np.int64)
        return r, c

    def contains(self, x: Any, y: Any) -> np.ndarray:
        """Whether world points lie inside the map (bool array)."""
        x0, x1, y0, y1 = self.extent
        x = np.asarray(x)
        y = np.asarray(y)
        return (x >= x0) & (x < x1) & (y >= y0) & (y < y1)

    def padded(self) -> np.ndarray:
        """The height grid with a 1-cell NaN border, (H + 2, W + 2) float32 (cached)."""
        if "padded" not in self.cache:
            self.cache["padded"] = np.pad(self.heights, 1, mode="constant", constant_values=np.nan)
        return self.cache["padded"]

    def lookup_index(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Flat indices into ``padded().ravel()`` of the cells containing world points (off-map → NaN border)."""
        rows, cols = self.shape
        res = self.resolution
        c = np.floor((np.asarray(x, np.float32) - np.float32(self.origin[0])) / np.float32(res))
        rb = np.floor((np.asarray(y, np.float32) - np.float32(self.origin[1])) / np.float32(res))
        c = np.clip(c, -1, cols).astype(np.int32) + 1
        r = np.clip(rows - 1 - rb, -1, rows).astype(np.int32) + 1
        return r * (cols + 2) + c

    def height_at(self, x: Any, y: Any, outside: float = 0.0) -> np.ndarray:
        """Height (m) of the cell containing each world point; ``outside`` where off the map."""
        r, c = self.world_to_cell(x, y)
        rows, cols = self.shape
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        out = np.full(np.shape(r), outside, dtype=np.float32)
        out[inside] = self.heights[r[inside], c[inside]]
        return out

    # ---- I/O -------------------------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """JSON-able dict: ``{"resolution", "origin", "heights", "name"}`` (heights rounded to 0.1 mm)."""
        rows = np.round(self.heights.astype(np.float64), 4)
        if self.unknown is not None:
            rows = np.where(self.unknown, np.nan, rows)
            heights = [[None if v != v else v for v in row] for row in rows.tolist()]  # NaN -> null
        else:
            heights = rows.tolist()
        return {"name": self.name, "resolution": self.resolution, "origin": list(self.origin), "heights": heights}

    @classmethod
    def from_json(cls, obj: dict[str, Any], name: str = "") -> TerrainMap:
        """Parse ``{"resolution", "origin", "heights"}`` (``null`` = unknown); raises ``MapError`` with a clear
        message."""
        if not isinstance(obj, dict):
            raise MapError("map must be a JSON object with resolution, origin and heights")
        missing = [k for k in ("resolution", "heights") if k not in obj]
        if missing:
            raise MapError(f"map is missing {', '.join(missing)}")
        heights = obj["heights"]
        if not isinstance(heights, list) or not heights or not all(isinstance(row, list) for row in heights):
            raise MapError("heights must be a list of rows (lists of numbers)")
        widths = {len(row) for row in heights}
        if len(widths) != 1:
            raise MapError(f"all rows of heights must have the same length, got lengths {sorted(widths)[:5]}")
        if len(heights) * next(iter(widths)) > MAX_CELLS:
            raise MapError(f"map has more than {MAX_CELLS} cells", code="map_too_large")
        try:
            if any(isinstance(v, bool) or not (v is None or isinstance(v, (int, float))) for row in heights
                   for v in row):
                raise TypeError("a height is neither a number nor null")
            arr = np.asarray(heights, dtype=np.float64).astype(np.float32)  # null -> NaN (unknown)
        except (TypeError, ValueError) as exc:
            raise MapError(f"heights must be numbers (or null for unknown): {exc}") from None
        origin = obj.get("origin", (0.0, 0.0))
        if not (isinstance(origin, (list, tuple)) and len(origin) == 2):
            raise MapError("origin must be [x, y]")
        res = obj["resolution"]
        if isinstance(res, bool) or not isinstance(res, (int, float)):
            raise MapError("resolution must be a number (m/cell)")
        try:
            origin_t = (float(origin[0]), float(origin[1]))
        except (TypeError, ValueError):
            raise MapError("origin must be two numbers") from None
        return cls(arr, float(res), origin_t, name=str(obj.get("name", name) or name))

    @classmethod
    def from_png(
        cls,
        data: bytes,
        resolution: float,
        z_min: float,
        z_max: float,
        origin: tuple[float, float] = (0.0, 0.0),
        name: str = "",
    ) -> TerrainMap:
        """Decode a grayscale 8- or 16-bit PNG: pixel 0 → ``z_min``, the format's max pixel → ``z_max``; with an
        alpha channel (8-bit ``LA``), alpha 0 marks unknown cells."""
        from PIL import Image, UnidentifiedImageError

        if not z_max > z_min:
            raise MapError("z_max must be greater than z_min")
        try:
            img = Image.open(io.BytesIO(data))
            img.load()
        except (UnidentifiedImageError, OSError) as exc:
            raise MapError(f"not a readable PNG image: {exc}") from None
        if img.format != "PNG":
            raise MapError(f"expected a PNG image, got {img.format}")
        if img.width * img.height > MAX_CELLS:
            raise MapError(f"image has {img.width * img.height} pixels, the limit is {MAX_CELLS}", code="map_too_large")
        if img.mode in ("I;16", "I;16B", "I;16L", "I"):
            arr = np.asarray(img, dtype=np.float64)
            full = 65535.0
        elif img.mode == "L":
            arr = np.asarray(img, dtype=np.float64)
            full = 255.0
        elif img.mode == "LA":
            la = np.asarray(img, dtype=np.float64)
            arr = np.where(la[..., 1] == 0, np.nan, la[..., 0])
            full = 255.0
        else:
            raise MapError(f"PNG must be 8- or 16-bit grayscale (8-bit with alpha for unknown cells), got mode "
                           f"{img.mode}")
        heights = z_min + (arr / full) * (z_max - z_min)
        return cls(heights.astype(np.float32), resolution, origin, name=name)

    def to_png(self) -> tuple[bytes, float, float]:
        """Encode as a 16-bit grayscale PNG; returns (png bytes, z_min, z_max)."""
        from PIL import Image

        z_min = float(self.heights.min())
        z_max = float(self.heights.max())
        if z_max <= z_min:
            z_max = z_min + 1.0
        pix = np.round((self.heights - z_min) / (z_max - z_min) * 65535.0).astype(np.uint16)
        buf = io.BytesIO()
        Image.fromarray(pix).save(buf, format="PNG")
        return buf.getvalue(), z_min, z_max


def _fill_nearest(h: np.ndarray, nan: np.ndarray) -> np.ndarray:
    """``h`` with each NaN cell set to its nearest known cell's height (float32)."""
    from scipy import ndimage

    _, (ri, ci) = ndimage.distance_transform_edt(nan, return_indices=True)
    return h[ri, ci].astype(np.float32)
