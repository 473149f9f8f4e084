"""What a straight segment of terrain asks of the robot, and whether the capability spec allows it.

A segment is sampled every ``COARSE_CELLS`` map cells along its centre line, reading the highest and lowest
terrain within ``footprint_radius_cells`` of each sample (a disc that covers the robot's footprint half-width
``HALF_WIDTH_M`` between samples); where that shows a pit, gaps are measured cell by cell along the centre line
and the two footprint edge lines. From the height profile we read, per directed segment (start → end):

- ``climb_up_m``   = max(0, z_end − z_start)          (stepping up onto a block)
- ``climb_down_m`` = max(0, z_start − z_end)          (stepping down)
- ``hurdle_m``     = max(0, max(footprint max) − max(z_start, z_end))   (something to cross and come down from)
- ``gap_m``        = longest run along the line lower than min(z_start, z_end) − gap_depth (a pit to jump)
- ``deviation_m``  = max |height − z_start| over the footprint widened by ``CLEARANCE_M`` (how far from flat;
  the obstacle-avoidance baseline's test, so it keeps that margin from every obstacle)
- ``deviation_end_m`` = the same from z_end            (for ``reversed``)
- ``clear_rise_m`` = max(0, max(widened footprint) − max(z_start, z_end)): terrain the robot passes within
  ``CLEARANCE_M`` of its width; above anything it can climb or cross (a wall), the segment is not traversable
  (executed baseline plans whose segment passed a wall corner 0.18 m from the centre line fell on trunk contact)

``z_start``/``z_end`` are the heights under the endpoints. Those seven are what the cost models were trained on.
What the robot meets along the way, for the traversability test on real ground (issue 12), comes on top:

- ``riser_up_m`` / ``riser_down_m`` = the largest single riser crossed up / down: a run of cells along the centre
  line each steeper than ``STEEP_DEG``, summed, counted when at least ``RISER_MIN_M``. A block's face is one riser
  (its height), a ramp has none, stairs have one per step.
- ``riser_up_end_m`` = the largest riser up whose top lies less than ``rules.CLIMB_RUN_OUT_M`` before the segment's
  end (``riser_down_start_m``: down, its top less than that after the start; each is the other direction's
  ``riser_up_end_m``). The capability's climb limit was measured with the edge ending that far past the riser; a
  climb that ends nearer is held to the spec's ``max_climb_short_m`` (the robot must stop and turn on the block).
- ``riser_up_oblique_m`` / ``riser_down_oblique_m`` = the largest riser up / down crossed more than
  ``OBLIQUE_TOL_DEG`` off square (the surface gradient at the riser's middle against the segment), held to the spec's
  ``max_climb_oblique_m`` / ``max_climb_down_oblique_m``. Near a block's corner, or on a block narrower than the
  fit, the gradient is diagonal and a square-on climb may read as oblique: the error is on the safe side.
- ``riser_up_steep_m`` / ``riser_down_steep_m`` = the same for risers crossed more than ``STEEP_OBLIQUE_DEG`` off
  square, held to the spec's ``max_climb_steep_m`` / ``max_climb_down_steep_m`` (a climb that far off square fails
  well below the oblique limit: a DEM's terraces crossed diagonally).
- ``gap_oblique_m`` = the longest gap (``gap_m``'s run) when it is crossed more than ``GAP_OBLIQUE_TOL_DEG`` off
  square, else 0: the angle from where the footprint's two edge lines first drop into it (their offset along the
  segment against the footprint's width, read to one sample: about ±5°; a gap only one edge line meets, or
  neither, reads square on). Held to the spec's ``max_gap_oblique_m``: a 0.2 m trench crossed 35° off square
  succeeds 0.62 (eval-policy, 200 trials: 0.515).
- ``stair_up_m`` / ``stair_down_m`` = the largest riser in a flight (two or more risers of the same direction less
  than ``STAIR_SPACING_M`` apart), 0 without one; ``min_tread_m`` = the shortest spacing inside a flight (inf).
- ``slope_up_deg`` / ``slope_down_deg`` / ``slope_across_deg`` / ``slope_max_deg`` = the steepest local surface (a
  plane fitted over the footprint, ``s3d_shared.semantics.surface``) along the segment uphill, downhill, across it
  and in any direction (a diagonal walk up a 20° ramp climbs 14° but stands on 20°), away from
  risers (within ``semantics.FOOT_RADIUS_M`` + one cell of a riser the fit straddles the step and is skipped).
- ``roughness_m`` = the roughest local surface along it, away from risers (``semantics.surface``'s amplitude).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from s3d_shared.capability import CapabilitySpec
from s3d_shared.rules import CLIMB_RUN_OUT_M
from s3d_shared.semantics import FOOT_RADIUS_M, surface
from s3d_shared.terrain import TerrainMap

HALF_WIDTH_M = 0.15
#: A cell-to-cell rise steeper than this is part of a riser, not of a slope (deg).
STEEP_DEG = 35.0
#: Risers lower than this are relief, not steps (m).
RISER_MIN_M = 0.05
#: Two risers of the same direction closer than this make a flight of stairs (m).
STAIR_SPACING_M = 0.6
#: A riser crossed more than this off square is an oblique climb (deg): the promoted policy climbs 0.3–0.5 m
#: 0.95–1.00 up to 20° off square and 0.72–0.87 at 25°, the angle eval-policy's oblique cell measures
#: (``bench/climb_contexts.py``)
OBLIQUE_TOL_DEG = 20.0
#: A riser crossed more than this off square is a steep oblique climb (deg), held to the spec's
#: ``max_climb_steep_m`` / ``max_climb_down_steep_m`` (eval-policy's terraces crossed 55° off square): the promoted
#: policy climbs a lone 0.3 m riser 0.87 at 25° but 0.13 at 40°, 0.2 m 0.75 at 45° and 0.30 at 55°, 0.12 m 0.93–1.00
#: up to 75° (``bench/climb_contexts.py``); three 0.15 m terraces 0.6 m apart 0.40 at 55° (eval-policy, 200 trials)
STEEP_OBLIQUE_DEG = 35.0
#: A gap crossed more than this off square is an oblique gap (deg): the promoted policy crosses a 1 m deep trench of
#: 0.2–0.6 m 0.95–1.00 up to 20° off square, and 0.2 m 0.62, 0.4 m 0.05 at 35° (``bench/climb_contexts.py``); a
#: 0.75 m trench crossed 23° off square failed 10 of 10 in a course plan. The angle is read to one sample (about
#: ±5°), so the line sits at 15°: every crossing beyond 20° is caught, some at 10–20° are held too (the safe side)
GAP_OBLIQUE_TOL_DEG = 15.0
#: Segments whose footprint spans less height than this get no ground features measured (they are ~0: m).
FLAT_SPAN_M = 0.04
#: Margin (m) either side of the footprint kept from walls (and, for the baseline, from every obstacle).
CLEARANCE_M = 0.1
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
    clear_rise_m: np.ndarray | None = None  # None: not measured (treated as 0)
    ground: GroundFeatures | None = None  # real-ground features (module docstring); None: not measured

    def as_array(self) -> np.ndarray:
        """(N, 4) in ``OBSTACLE_FEATURES`` order."""
        return np.stack([self.climb_up_m, self.climb_down_m, self.gap_m, self.hurdle_m], axis=1)

    def reversed(self) -> SegmentFeatures:
        """The same segments walked end → start (deviation is then measured from the other end)."""
        return SegmentFeatures(self.climb_down_m, self.climb_up_m, self.gap_m, self.hurdle_m,
                               self.deviation_end_m, self.deviation_m, self.clear_rise_m,
                               None if self.ground is None else self.ground.reversed())


@dataclass(frozen=True)
class GroundFeatures:
    """What a directed segment meets on real ground (module docstring), each (N,) float32 (m or deg)."""

    riser_up_m: np.ndarray
    riser_down_m: np.ndarray
    stair_up_m: np.ndarray
    stair_down_m: np.ndarray
    min_tread_m: np.ndarray
    slope_up_deg: np.ndarray
    slope_down_deg: np.ndarray
    slope_across_deg: np.ndarray
    roughness_m: np.ndarray
    slope_max_deg: np.ndarray  # the steepest surface in any direction (a diagonal walk still stands on it)
    # the largest riser up whose top lies less than rules.CLIMB_RUN_OUT_M before the end, and the largest riser down
    # whose top lies less than that after the start (the other direction's riser up near its end); None: not measured
    riser_up_end_m: np.ndarray | None = None
    riser_down_start_m: np.ndarray | None = None
    # the largest riser up / down crossed more than OBLIQUE_TOL_DEG off square (the surface's gradient at the
    # riser's middle against the segment); None: not measured
    riser_up_oblique_m: np.ndarray | None = None
    riser_down_oblique_m: np.ndarray | None = None
    # the same for risers crossed more than STEEP_OBLIQUE_DEG off square; None: not measured
    riser_up_steep_m: np.ndarray | None = None
    riser_down_steep_m: np.ndarray | None = None
    # the longest gap when crossed more than GAP_OBLIQUE_TOL_DEG off square, else 0 (either direction); None: not
    # measured
    gap_oblique_m: np.ndarray | None = None

    @classmethod
    def zeros(cls, n: int) -> GroundFeatures:
        z = [np.zeros(n, np.float32) for _ in range(17)]
        z[4] = np.full(n, np.inf, np.float32)
        return cls(*z)

    def reversed(self) -> GroundFeatures:
        return GroundFeatures(self.riser_down_m, self.riser_up_m, self.stair_down_m, self.stair_up_m,
                              self.min_tread_m, self.slope_down_deg, self.slope_up_deg, self.slope_across_deg,
                              self.roughness_m, self.slope_max_deg, self.riser_down_start_m, self.riser_up_end_m,
                              self.riser_down_oblique_m, self.riser_up_oblique_m, self.riser_down_steep_m,
                              self.riser_up_steep_m, self.gap_oblique_m)


def step_edges(terrain: TerrainMap, step_tol_m: float) -> np.ndarray:
    """(H, W) bool: cells whose 3×3 neighbourhood spans more than ``step_tol_m`` of height (obstacle edges)."""
    key = f"edges:{step_tol_m:.4f}"
    if key not in terrain.cache:
        h = terrain.heights
        pad = np.pad(h, 1, mode="edge")
        rows, cols = h.shape
        hi = np.full_like(h, -np.inf)
        lo = np.full_like(h, np.inf)
        for dr in (0, 1, 2):
            for dc in (0, 1, 2):
                win = pad[dr:dr + rows, dc:dc + cols]
                hi = np.maximum(hi, win)
                lo = np.minimum(lo, win)
        terrain.cache[key] = (hi - lo) > step_tol_m
    return terrain.cache[key]


def dilate(mask: np.ndarray, radius_cells: int) -> np.ndarray:
    """Binary dilation of ``mask`` by a disc of ``radius_cells``."""
    rows, cols = mask.shape
    r = radius_cells
    pad = np.pad(mask, r, mode="constant", constant_values=False)
    out = np.zeros_like(mask)
    for dr in range(-r, r + 1):
        for dc in range(-r, r + 1):
            if dr * dr + dc * dc <= r * r:
                out |= pad[r + dr:r + dr + rows, r + dc:r + dc + cols]
    return out


#: Centre-line sample spacing (map cells) for the footprint extrema.
COARSE_CELLS = 2


def footprint_radius_cells(res: float, half_width_m: float = HALF_WIDTH_M) -> int:
    """Disc radius (cells) of the footprint extrema: covers ±half_width_m between samples COARSE_CELLS apart."""
    return int(np.ceil(np.hypot(half_width_m, 0.5 * COARSE_CELLS * res) / res - 1e-9))


def footprint_extrema(terrain: TerrainMap, widened: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Flat arrays over ``terrain.padded()``: max and min height within ``footprint_radius_cells`` (cached);
    ``widened``: of the footprint plus ``CLEARANCE_M``."""
    kmax, kmin = ("fpw_max", "fpw_min") if widened else ("fp_max", "fp_min")
    if kmax not in terrain.cache:
        h = terrain.heights
        r = footprint_radius_cells(terrain.resolution, HALF_WIDTH_M + (CLEARANCE_M if widened else 0.0))
        rows, cols = h.shape
        pad = np.pad(h, r, mode="edge")
        hi = np.full_like(h, -np.inf)
        lo = np.full_like(h, np.inf)
        for dr in range(-r, r + 1):
            for dc in range(-r, r + 1):
                if dr * dr + dc * dc <= r * r:
                    win = pad[r + dr:r + dr + rows, r + dc:r + dc + cols]
                    hi = np.maximum(hi, win)
                    lo = np.minimum(lo, win)
        terrain.cache[kmax] = np.pad(hi, 1, mode="edge").ravel()  # the border repeats the edge cells
        terrain.cache[kmin] = np.pad(lo, 1, mode="edge").ravel()
    return terrain.cache[kmax], terrain.cache[kmin]


def _samples(a0: np.ndarray, b0: np.ndarray, dx: np.ndarray, dy: np.ndarray, m: int) -> tuple[np.ndarray, ...]:
    t = np.linspace(0.0, 1.0, m, dtype=np.float32)[None, :]
    return a0.astype(np.float32)[:, None] + dx * t, b0.astype(np.float32)[:, None] + dy * t


def segment_features(terrain: TerrainMap, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray,
                     gap_depth_m: float, chunk: int = 16384) -> SegmentFeatures:
    """Features of the directed segments (x0, y0) → (x1, y1); arrays of N, metres.

    Hurdle and deviation read the footprint extrema along the centre line, so nothing under the robot's width
    escapes them. Gap lengths are runs below the lower end's ground, counted every cell along the centre line and
    the footprint's two edge lines, for the segments whose footprint reaches that low at all.
    Speed: segments go in chunks of equal sample count (each segment samples as densely as its own length asks, so
    its features do not depend on the batch it came in).
    """
    x0, y0, x1, y1 = (np.asarray(a, dtype=np.float64) for a in (x0, y0, x1, y1))
    n = x0.shape[0]
    outs = [np.zeros(n, np.float32) for _ in range(7)]
    ground = GroundFeatures.zeros(n)
    surf = _surface_flat(terrain)
    res = terrain.resolution
    flat_h = terrain.padded().ravel()
    fp_max, fp_min = footprint_extrema(terrain)
    fpw_max, fpw_min = footprint_extrema(terrain, widened=True)
    length_all = np.hypot(x1 - x0, y1 - y0)
    order = np.argsort(length_all, kind="stable")
    z_start_all = terrain.height_at(x0, y0)
    z_end_all = terrain.height_at(x1, y1)
    # the sample counts follow each segment's own length (never its batch's longest), so a segment's features are
    # the same in any batch: segments go in groups of equal coarse count, longest-first order within
    mc_all = _sample_count(length_all[order], COARSE_CELLS * res)
    for sel, mc in _groups(order, mc_all, chunk):
        a0, b0 = x0[sel], y0[sel]
        length = length_all[sel]
        dx = (x1[sel] - a0).astype(np.float32)[:, None]
        dy = (y1[sel] - b0).astype(np.float32)[:, None]
        z_start = z_start_all[sel]
        z_end = z_end_all[sel]
        zs = z_start[:, None]
        zlo = (np.minimum(z_start, z_end) - gap_depth_m)[:, None]
        # centre-line samples between in-map endpoints lie in the map (the border repeats edge cells anyway)
        idx = terrain.lookup_index(*_samples(a0, b0, dx, dy, mc))
        hmin = fp_min[idx]
        top = fp_max[idx].max(axis=1)
        wtop = fpw_max[idx].max(axis=1)
        wlow = fpw_min[idx].min(axis=1)
        zmax = np.maximum(z_start, z_end)
        outs[3][sel] = np.maximum(0.0, top - zmax)
        outs[4][sel] = np.maximum(wtop - z_start, z_start - wlow)
        outs[5][sel] = np.maximum(wtop - z_end, z_end - wlow)
        outs[6][sel] = np.maximum(0.0, wtop - zmax)
        outs[0][sel] = np.maximum(0.0, z_end - z_start)
        outs[1][sel] = np.maximum(0.0, z_start - z_end)
        # ground features only where the footprint spans more than FLAT_SPAN_M (elsewhere they are 0 to within
        # atan(FLAT_SPAN_M / FOOT_RADIUS_M) = 11 deg of slope and FLAT_SPAN_M / 2 of roughness)
        nonflat = (top - hmin.min(axis=1)) > FLAT_SPAN_M
        if nonflat.any():
            k = np.flatnonzero(nonflat)
            zfloor = np.minimum(z_start, z_end)[k, None]
            near = _risers(terrain, flat_h, surf, a0[k], b0[k], dx[k], dy[k], length[k], zfloor, mc, ground,
                           sel[k])
            _slopes(surf, idx[k], near, dx[k, 0], dy[k, 0], length[k], ground, sel[k])
        pit = (hmin < zlo).any(axis=1)
        if pit.any():
            k = np.flatnonzero(pit)
            outs[2][sel[k]], ground.gap_oblique_m[sel[k]] = _gaps(terrain, flat_h, a0[k], b0[k], dx[k], dy[k],
                                                                  length[k], zs[k], zlo[k])
    return SegmentFeatures(*outs, ground=ground)


def _sample_count(length: np.ndarray, spacing_m: float) -> np.ndarray:
    """Samples (ends included) at most ``spacing_m`` apart along segments of ``length`` (N,) m: (N,) int, >= 2."""
    return np.maximum(2, np.ceil(np.asarray(length, np.float64) / spacing_m).astype(np.int64) + 1)


def _groups(idx: np.ndarray, m: np.ndarray, chunk: int):
    """``(idx[k], m)`` for each run of equal sample count ``m`` (N,), in pieces of at most ``chunk`` segments."""
    cuts = np.flatnonzero(np.diff(m)) + 1
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(m)]):
        for lo in range(a, b, chunk):
            yield idx[lo:min(lo + chunk, b)], int(m[a])


def _gaps(terrain: TerrainMap, flat_h: np.ndarray, a0, b0, dx, dy, length, zs, zlo) -> tuple[np.ndarray, np.ndarray]:
    """Longest run (m) below ``zlo`` along the centre line and the footprint's two edge lines of K segments (one
    sample per cell of each segment's own length), and that run again where the gap is crossed more than
    ``GAP_OBLIQUE_TOL_DEG`` off square (else 0)."""
    mf_all = _sample_count(length, terrain.resolution)
    order = np.argsort(mf_all, kind="stable")
    gap = np.zeros(len(a0), np.float64)
    oblique = np.zeros(len(a0), np.float64)
    for k, mf in _groups(order, mf_all[order], len(order)):
        gap[k], oblique[k] = _gaps_m(terrain, flat_h, a0[k], b0[k], dx[k], dy[k], length[k], zs[k], zlo[k], mf)
    return gap, oblique


def _gaps_m(terrain: TerrainMap, flat_h: np.ndarray, a0, b0, dx, dy, length, zs, zlo, mf: int) -> np.ndarray:
    """``_gaps`` of segments that all take ``mf`` samples."""
    px, py = _samples(a0, b0, dx, dy, mf)
    ln = np.maximum(length, 1e-9).astype(np.float32)[:, None]
    ux, uy = dx / ln, dy / ln
    gap = np.zeros(len(a0), np.float32)
    first = []
    for side in (-HALF_WIDTH_M, 0.0, HALF_WIDTH_M):
        prof = flat_h[terrain.lookup_index(px - uy * side, py + ux * side)]
        prof = np.where(np.isnan(prof), zs, prof)
        low = prof < zlo
        gap = np.maximum(gap, _longest_run(low))
        first.append(np.where(low.any(axis=1), np.argmax(low, axis=1), -1))
    step = length / (mf - 1)
    both = (first[0] >= 0) & (first[2] >= 0)
    offset = np.abs(first[0] - first[2]) * step  # along the segment, between the edge lines' first drops
    skew = both & (offset > 2.0 * HALF_WIDTH_M * np.tan(np.radians(GAP_OBLIQUE_TOL_DEG)))
    out = gap * step
    return out, np.where(skew, out, 0.0)


def _surface_flat(terrain: TerrainMap) -> dict[str, np.ndarray]:
    """``semantics.surface`` grids padded like ``terrain.padded()`` and flattened (lookup by ``lookup_index``), with
    ``mag`` = |(gx, gy)| (float32, what the compiled segment features read)."""
    key = "surface_flat"
    if key not in terrain.cache:
        s = surface(terrain)
        flat = {k: np.pad(s[k].astype(np.float32), 1, mode="edge").ravel() for k in ("gx", "gy", "roughness_m")}
        flat["mag"] = np.hypot(flat["gx"], flat["gy"])
        terrain.cache[key] = flat
    return terrain.cache[key]


def _risers(terrain: TerrainMap, flat_h: np.ndarray, surf: dict[str, np.ndarray], a0, b0, dx, dy, length, zfloor,
            mc: int, g: GroundFeatures, out_idx: np.ndarray) -> np.ndarray:
    """Risers along the centre lines of K segments (one sample per cell of each segment's own length): fills ``g``
    at ``out_idx`` and returns (K, mc) bool, the coarse samples within a footprint of a riser. The profile is clamped
    at ``zfloor`` (K, 1), the lower end's height: what lies below it is a gap (the gap rule's business), not a climb
    down and back up."""
    mf_all = _sample_count(length, terrain.resolution)
    order = np.argsort(mf_all, kind="stable")
    near = np.zeros((len(a0), mc), bool)
    for k, mf in _groups(order, mf_all[order], len(order)):
        near[k] = _risers_m(terrain, flat_h, surf, a0[k], b0[k], dx[k], dy[k], length[k], zfloor[k], mc, g,
                            out_idx[k], mf)
    return near


def _risers_m(terrain: TerrainMap, flat_h: np.ndarray, surf: dict[str, np.ndarray], a0, b0, dx, dy, length, zfloor,
              mc: int, g: GroundFeatures, out_idx: np.ndarray, mf: int) -> np.ndarray:
    """``_risers`` of segments that all take ``mf`` fine samples."""
    res = terrain.resolution
    px, py = _samples(a0, b0, dx, dy, mf)
    cell = terrain.lookup_index(px, py)
    prof = flat_h[cell]
    raw = np.where(np.isnan(prof), zfloor, prof).astype(np.float64)
    prof = np.maximum(raw, zfloor)
    step = (length / (mf - 1))[:, None]  # m between samples, per segment
    tan_steep = np.tan(np.radians(STEEP_DEG)) * _cell_distance(cell, terrain.shape[1], res)
    kk = len(a0)
    raw_steep = np.abs(np.diff(raw, axis=1)) > tan_steep
    hit = np.flatnonzero(raw_steep.any(axis=1))  # the centre lines that cross a step at all
    near = np.zeros((kk, mc), bool)
    if hit.size == 0:
        return near
    d = np.diff(prof[hit], axis=1)  # (H, mf - 1)
    steep = np.abs(d) > tan_steep[hit]
    step, out_idx = step[hit], out_idx[hit]
    n_steps = mf - 1
    ln = np.maximum(length[hit], 1e-9)
    ux, uy = dx[hit, 0].astype(np.float64) / ln, dy[hit, 0].astype(np.float64) / ln
    cos2_tol = np.cos(np.radians(OBLIQUE_TOL_DEG)) ** 2
    cos2_steep = np.cos(np.radians(STEEP_OBLIQUE_DEG)) ** 2
    for sign, riser, stair, near_end, oblique, steep_ob in (
            (1.0, g.riser_up_m, g.stair_up_m, g.riser_up_end_m, g.riser_up_oblique_m, g.riser_up_steep_m),
            (-1.0, g.riser_down_m, g.stair_down_m, g.riser_down_start_m, g.riser_down_oblique_m,
             g.riser_down_steep_m)):
        m = steep & (np.sign(d) == sign)
        mp = np.pad(m, ((0, 0), (1, 0)))  # runs never cross rows
        start = mp[:, 1:] & ~mp[:, :-1]
        lab = np.cumsum(start.ravel()) * m.ravel()
        if not lab.any():
            continue
        nrun = int(lab.max())
        height = np.bincount(lab, weights=np.abs(d).ravel(), minlength=nrun + 1)[1:]
        count = np.bincount(lab, minlength=nrun + 1)[1:]  # steps per riser
        first = np.flatnonzero(start.ravel())
        row, pos = first // d.shape[1], first % d.shape[1]
        ok = height >= RISER_MIN_M
        row, pos, height, count = row[ok], pos[ok], height[ok], count[ok]
        if row.size == 0:
            continue
        best = np.zeros(len(hit))
        np.maximum.at(best, row, height)
        riser[out_idx] = np.maximum(riser[out_idx], best.astype(np.float32))
        # the riser's top: up, the sample after its last step (run-out to the end); down, its first sample (from the
        # start)
        # (the face lies between that sample and the one before; a half-sample each side, so an edge ending
        # CLIMB_RUN_OUT_M past the face is never "close" by sampling luck)
        run_out = (n_steps - (pos + count)) * step[row, 0] if sign > 0 else pos * step[row, 0]
        close = run_out < CLIMB_RUN_OUT_M - step[row, 0]
        if close.any():
            nb = np.zeros(len(hit))
            np.maximum.at(nb, row[close], height[close])
            near_end[out_idx] = np.maximum(near_end[out_idx], nb.astype(np.float32))
        # off square: the surface gradient at the riser's middle sample against the segment's direction
        mid = cell[hit[row], pos + count // 2]
        gx, gy = surf["gx"][mid].astype(np.float64), surf["gy"][mid].astype(np.float64)
        dot = gx * ux[row] + gy * uy[row]
        skew = dot * dot < cos2_tol * (gx * gx + gy * gy)
        if skew.any():
            ob = np.zeros(len(hit))
            np.maximum.at(ob, row[skew], height[skew])
            oblique[out_idx] = np.maximum(oblique[out_idx], ob.astype(np.float32))
        skew2 = dot * dot < cos2_steep * (gx * gx + gy * gy)
        if skew2.any():
            ob = np.zeros(len(hit))
            np.maximum.at(ob, row[skew2], height[skew2])
            steep_ob[out_idx] = np.maximum(steep_ob[out_idx], ob.astype(np.float32))
        # flights: consecutive risers (same row) closer than STAIR_SPACING_M
        spacing = (pos[1:] - pos[:-1]) * step[row[1:], 0]
        pair = (row[1:] == row[:-1]) & (spacing < STAIR_SPACING_M)
        if pair.any():
            sb = np.zeros(len(hit))
            np.maximum.at(sb, row[1:][pair], np.maximum(height[1:], height[:-1])[pair])
            tb = np.full(len(hit), np.inf)
            np.minimum.at(tb, row[1:][pair], spacing[pair])
            stair[out_idx] = np.maximum(stair[out_idx], sb.astype(np.float32))
            g.min_tread_m[out_idx] = np.minimum(g.min_tread_m[out_idx], tb.astype(np.float32))
    # coarse samples within a footprint (+ a cell) of any steep cell (a riser, a gap's edge) are skipped by the
    # surface features: there the fit straddles the step
    rows_, cols_ = np.nonzero(raw_steep)
    if rows_.size:
        reach = (FOOT_RADIUS_M + res) / np.maximum(length[rows_], 1e-9)  # as a fraction of the segment
        t = cols_ / (mf - 1)
        lo = np.clip(np.floor((t - reach) * (mc - 1)), 0, mc - 1).astype(np.int64)
        hi = np.clip(np.ceil((t + reach) * (mc - 1)), 0, mc - 1).astype(np.int64)
        w = mc + 1
        diff = (np.bincount(rows_ * w + lo, minlength=kk * w)
                - np.bincount(rows_ * w + hi + 1, minlength=kk * w)).reshape(kk, w)
        near = np.cumsum(diff, axis=1)[:, :mc] > 0
    return near


def _cell_distance(cell: np.ndarray, cols: int, res: float) -> np.ndarray:
    """(K, M − 1) float64 m between the centres of consecutive samples' cells ``cell`` (K, M), flat indices into
    ``padded()`` of a map ``cols`` wide. Steepness is a rise over this distance, not over the sample spacing: at a
    spacing of exactly one cell, float32 rounding sometimes puts consecutive samples two cells apart, which doubled
    a ramp's cell rise (a 20° ramp read as steep, and its slope as 0° since steep samples are skipped)."""
    r, c = np.divmod(cell.astype(np.int64), cols + 2)
    return res * np.hypot(np.diff(r, axis=1), np.diff(c, axis=1))


def _slopes(surf: dict[str, np.ndarray], idx: np.ndarray, near: np.ndarray, dx: np.ndarray, dy: np.ndarray,
            length: np.ndarray, g: GroundFeatures, out_idx: np.ndarray) -> None:
    """Slope (along up/down, across) and roughness at the coarse samples ``idx`` (N, mc) away from risers."""
    ln = np.maximum(length, 1e-9)
    ux, uy = (dx / ln)[:, None], (dy / ln)[:, None]
    gx, gy, rough = surf["gx"][idx], surf["gy"][idx], surf["roughness_m"][idx]
    along = gx * ux + gy * uy
    across = np.abs(-gx * uy + gy * ux)
    use = ~near
    deg = np.degrees

    def mx(v: np.ndarray) -> np.ndarray:
        return np.where(use, v, 0.0).max(axis=1).astype(np.float32)

    g.slope_up_deg[out_idx] = deg(np.arctan(mx(along)))
    g.slope_down_deg[out_idx] = deg(np.arctan(mx(-along)))
    g.slope_across_deg[out_idx] = deg(np.arctan(mx(across)))
    g.slope_max_deg[out_idx] = deg(np.arctan(mx(np.hypot(gx, gy))))
    g.roughness_m[out_idx] = mx(rough)


def _longest_run(mask: np.ndarray) -> np.ndarray:
    """Length (in samples) of the longest run of True in each row of a (N, M) bool array."""
    n, m = mask.shape
    if m == 0:
        return np.zeros(n)
    idx = np.arange(1, m + 1)[None, :]
    # position of the last False up to each sample; run length = idx - last_false
    last_false = np.maximum.accumulate(np.where(mask, 0, idx), axis=1)
    return (idx - last_false).max(axis=1).astype(np.float64)


#: The plan-like limits: (what ``no_valid_path`` calls it, ``GroundFeatures`` field, spec field). Each applies where
#: the spec measured it and the features hold it (``plan_limits``); ``traversable`` and the planner's diagnosis read
#: this one table. The spec fields are ``capability.PLAN_LIMIT_FIELDS``.
PLAN_LIMIT_RULES: tuple[tuple[str, str, str], ...] = (
    ("riser up reached walking", "riser_up_m", "max_climb_running_m"),
    (f"riser up crossed more than {OBLIQUE_TOL_DEG:g}° off square", "riser_up_oblique_m", "max_climb_oblique_m"),
    (f"riser down crossed more than {OBLIQUE_TOL_DEG:g}° off square", "riser_down_oblique_m",
     "max_climb_down_oblique_m"),
    (f"riser up crossed more than {STEEP_OBLIQUE_DEG:g}° off square", "riser_up_steep_m", "max_climb_steep_m"),
    (f"gap crossed more than {GAP_OBLIQUE_TOL_DEG:g}° off square", "gap_oblique_m", "max_gap_oblique_m"),
    (f"riser down crossed more than {STEEP_OBLIQUE_DEG:g}° off square", "riser_down_steep_m",
     "max_climb_down_steep_m"),
    (f"riser up less than {CLIMB_RUN_OUT_M:g} m before the edge's end", "riser_up_end_m", "max_climb_short_m"),
)


def plan_limits(gr: GroundFeatures, cap: CapabilitySpec) -> list[tuple[str, np.ndarray, float]]:
    """The ``PLAN_LIMIT_RULES`` that apply to ``gr`` under ``cap``: (name, feature (N,), limit)."""
    out = []
    for name, feature, field in PLAN_LIMIT_RULES:
        limit, value = getattr(cap, field), getattr(gr, feature)
        if limit is not None and value is not None:
            out.append((name, value, float(limit)))
    return out


def traversable(f: SegmentFeatures, cap: CapabilitySpec, baseline: bool = False) -> np.ndarray:
    """(N,) bool: the skill-aware test against ``cap``, or (``baseline``) flat ground only within the step tolerance.

    With real-ground features (``f.ground``) a climb is judged per riser (a flight of stairs is many small climbs,
    each within the spec's stair risers and treads, not one climb of its full height, and a ramp is judged by its
    slope); without them by the net height change of the segment, as the cost datasets were made."""
    gr = f.ground
    if gr is None:
        climbs = (f.climb_up_m <= cap.max_climb_up_m) & (f.climb_down_m <= cap.max_climb_down_m)
        if cap.max_climb_running_m is not None:  # every climb in a plan is reached walking
            climbs &= f.climb_up_m <= cap.max_climb_running_m
    else:
        climbs = ((gr.riser_up_m <= cap.max_climb_up_m) & (gr.riser_down_m <= cap.max_climb_down_m)
                  & (gr.stair_up_m <= cap.max_stair_riser_up_m) & (gr.stair_down_m <= cap.max_stair_riser_down_m)
                  & (gr.min_tread_m >= cap.min_stair_tread_m)
                  & (gr.slope_up_deg <= cap.max_slope_up_deg) & (gr.slope_down_deg <= cap.max_slope_down_deg)
                  & (gr.slope_across_deg <= min(cap.max_slope_up_deg, cap.max_slope_down_deg))
                  & (gr.slope_max_deg <= max(cap.max_slope_up_deg, cap.max_slope_down_deg))
                  & (gr.roughness_m <= cap.max_roughness_m))
        for _, feature, limit in plan_limits(gr, cap):
            climbs &= feature <= limit
    skilled = climbs & (f.gap_m <= cap.max_gap_m) & (f.hurdle_m <= cap.max_hurdle_m)
    if f.clear_rise_m is not None:  # no wall within the clearance margin
        skilled &= f.clear_rise_m <= max(cap.max_climb_up_m, cap.max_hurdle_m)
    if baseline:  # the conjunction makes the baseline's roadmap a subgraph of the skilled one by construction
        return skilled & (f.deviation_m <= cap.step_tolerance_m)
    return skilled
