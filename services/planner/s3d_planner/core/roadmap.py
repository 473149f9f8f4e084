"""The 2-D roadmap: nodes and the directed, traversable edges between them (0.5 m ≤ |e| ≤ 2.5 m).

Edges are stored sorted by source node (CSR: ``out_ptr``), each with its length, heading and obstacle features
(``s3d_shared.traversal``). Heading-implicit states of the search are exactly these directed edges.

Candidate pairs come from a k-d tree (no M × M matrix), segment features are computed by the compiled twin of
``segment_features`` (``fast_segment_features``: per segment, so in any chunks the same features), in chunks with a
deadline check between them. ``insert_nodes`` adds a query's start and goal to a cached roadmap of the samples without
rebuilding it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from s3d_planner.core import kernels
from s3d_shared import traversal
from s3d_shared.capability import CapabilitySpec
from s3d_shared.rules import CLIMB_RUN_OUT_M, MAX_EDGE_M, MIN_EDGE_M
from s3d_shared.semantics import FOOT_RADIUS_M
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import GroundFeatures, SegmentFeatures, footprint_extrema, traversable

#: Most node pairs one roadmap may check (bounds node-generation time and memory: ~1 s and ~0.5 GB here).
MAX_CANDIDATE_PAIRS = 1_500_000


#: Segments per feature call once the deadline is near (``segment_features``'s own chunk size).
FEATURE_CHUNK = 16384
#: Segments per feature call otherwise, with a deadline check between calls.
CALL_CHUNK = 4 * FEATURE_CHUNK


class RoadmapTooLarge(Exception):
    """More candidate node pairs than ``MAX_CANDIDATE_PAIRS``."""


@dataclass(frozen=True)
class Roadmap:
    """Nodes (M, 2) xy and directed edges (E,) sorted by ``src``; ``obstacles`` (E, 4) metres."""

    xy: np.ndarray
    src: np.ndarray
    dst: np.ndarray
    length: np.ndarray
    heading: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    obstacles: np.ndarray
    out_ptr: np.ndarray

    def __post_init__(self) -> None:
        """Every field in the dtype the compiled kernels take (so callers pass them as they are): int64 indices,
        float64 geometry; ``obstacles`` keeps its own (float32 from the traversability features)."""
        for name in ("src", "dst", "out_ptr"):
            object.__setattr__(self, name, np.ascontiguousarray(getattr(self, name), np.int64))
        for name in ("xy", "length", "heading", "dx", "dy"):
            object.__setattr__(self, name, np.ascontiguousarray(getattr(self, name), np.float64))

    @property
    def n_nodes(self) -> int:
        return len(self.xy)

    @property
    def n_edges(self) -> int:
        return len(self.src)


    @property
    def nbytes(self) -> int:
        return int(sum(getattr(self, k).nbytes for k in ("xy", "src", "dst", "length", "heading", "dx", "dy",
                                                         "obstacles", "out_ptr")))


def candidate_pairs(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Node pairs i < j with MIN_EDGE_M ≤ |ij| ≤ MAX_EDGE_M (float32 test), sorted by (i, j): (iu, ju)."""
    if len(xy) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    pairs = cKDTree(xy).query_pairs(MAX_EDGE_M + 1e-3, output_type="ndarray").astype(np.int64)
    iu, ju = pairs.min(axis=1), pairs.max(axis=1)
    x = xy[:, 0].astype(np.float32)
    y = xy[:, 1].astype(np.float32)
    d2 = np.square(x[iu] - x[ju])
    d2 += np.square(y[iu] - y[ju])
    ok = (d2 >= MIN_EDGE_M**2) & (d2 <= MAX_EDGE_M**2)
    iu, ju = iu[ok], ju[ok]
    order = np.argsort(iu * len(xy) + ju)  # pairs are unique: any sort gives the (i, j) order
    return iu[order], ju[order]


def pair_features(terrain: TerrainMap, xy: np.ndarray, iu: np.ndarray, ju: np.ndarray, gap_depth_m: float,
                  check: Callable[[], None] | None = None) -> SegmentFeatures:
    """``segment_features`` of the segments iu → ju, in ``CALL_CHUNK``s (``check()`` between them; single
    ``FEATURE_CHUNK``s once ``check.deadline``, a ``time.perf_counter()`` time, is less than 1 s away)."""
    x0, y0, x1, y1 = xy[iu, 0], xy[iu, 1], xy[ju, 0], xy[ju, 1]
    if len(iu) <= CALL_CHUNK:
        return fast_segment_features(terrain, x0, y0, x1, y1, gap_depth_m)
    deadline = getattr(check, "deadline", None)
    parts = []
    lo = 0
    while lo < len(iu):
        if check is not None:
            check()
        # one FEATURE_CHUNK at a time once the deadline is near (under 1 s), so it is overshot by less
        near = deadline is not None and deadline - time.perf_counter() < 1.0
        step = FEATURE_CHUNK if near else CALL_CHUNK
        sel = slice(lo, lo + step)
        lo += step
        parts.append(fast_segment_features(terrain, x0[sel], y0[sel], x1[sel], y1[sel], gap_depth_m))
    return _concat_features(parts)


_LINSPACE: list[np.ndarray] = []


def _linspace_table(top: int) -> np.ndarray:
    """(T + 1, T + 1) float32, T ≥ ``top``: row m holds ``np.linspace(0, 1, m, dtype=float32)`` (kept, grown)."""
    tt = _LINSPACE[0] if _LINSPACE else None
    if tt is None or len(tt) <= top:  # (the local table is returned: another thread may keep a smaller one)
        size = max(top, 64)
        tt = np.zeros((size + 1, size + 1), np.float32)
        for m in range(2, size + 1):
            tt[m, :m] = np.linspace(0.0, 1.0, m, dtype=np.float32)
        _LINSPACE[:] = [tt]
    return tt


def fast_segment_features(terrain: TerrainMap, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray,
                          gap_depth_m: float) -> SegmentFeatures:
    """``traversal.segment_features`` with its per-segment work compiled (``kernels.segment_nn``, one pass per
    segment): the same features, bit for bit (``tests/planner/test_segment_kernel.py``), several times faster."""
    x0, y0, x1, y1 = (np.ascontiguousarray(a, dtype=np.float64) for a in (x0, y0, x1, y1))
    n = x0.shape[0]
    res = terrain.resolution
    length = np.hypot(x1 - x0, y1 - y0)
    mc = traversal._sample_count(length, traversal.COARSE_CELLS * res)
    mf = traversal._sample_count(length, res)
    tt = _linspace_table(int(max(mc.max(), mf.max())) if n else 2)
    fp_max, fp_min = footprint_extrema(terrain)
    fpw_max, fpw_min = footprint_extrema(terrain, widened=True)
    surf = traversal._surface_flat(terrain)
    rows, cols = terrain.shape
    geo = np.array([terrain.origin[0], terrain.origin[1], res], np.float32)
    c32 = np.array([gap_depth_m, traversal.HALF_WIDTH_M, traversal.FLAT_SPAN_M], np.float32)
    c64 = np.array([np.tan(np.radians(traversal.STEEP_DEG)), traversal.RISER_MIN_M, traversal.STAIR_SPACING_M,
                    FOOT_RADIUS_M + res, res, CLIMB_RUN_OUT_M, np.cos(np.radians(traversal.OBLIQUE_TOL_DEG)) ** 2,
                    np.cos(np.radians(traversal.STEEP_OBLIQUE_DEG)) ** 2,
                    2.0 * traversal.HALF_WIDTH_M * np.tan(np.radians(traversal.GAP_OBLIQUE_TOL_DEG))])
    out = np.zeros((19, n), np.float32)
    slopes = np.zeros((5, n), np.float32)
    nonflat = np.zeros(n, np.bool_)
    kernels.segment_nn(x0, y0, (x1 - x0).astype(np.float32), (y1 - y0).astype(np.float32), length,
                       terrain.height_at(x0, y0), terrain.height_at(x1, y1), mc, mf, tt, terrain.padded().ravel(),
                       fp_max, fp_min, fpw_max, fpw_min, surf["gx"], surf["gy"], surf["mag"],
                       surf["roughness_m"], geo, rows, cols, c32, c64, out, slopes, nonflat)
    k = np.flatnonzero(nonflat)
    deg = [np.zeros(n, np.float32) for _ in range(4)]
    for d, raw in zip(deg, slopes[:4]):
        d[k] = np.degrees(np.arctan(raw[k]))
    rough = np.zeros(n, np.float32)
    rough[k] = slopes[4, k]
    ground = GroundFeatures(out[7], out[8], out[9], out[10], out[11], deg[0], deg[1], deg[2], rough, deg[3],
                            out[12], out[13], out[14], out[15], out[16], out[17], out[18])
    return SegmentFeatures(out[0], out[1], out[2], out[3], out[4], out[5], out[6], ground=ground)


def _concat_features(parts: list[SegmentFeatures]) -> SegmentFeatures:
    """Concatenate chunked features."""
    from dataclasses import fields, replace

    def cat(objs: list) -> object:
        out = {}
        for fd in fields(objs[0]):
            vals = [getattr(o, fd.name) for o in objs]
            if vals[0] is None:
                out[fd.name] = None
            elif isinstance(vals[0], np.ndarray):
                out[fd.name] = np.concatenate(vals)
            else:
                out[fd.name] = cat(vals)
        return replace(objs[0], **out)

    return cat(parts)  # type: ignore[return-value]


def _directed(iu: np.ndarray, ju: np.ndarray, f: SegmentFeatures, cap: CapabilitySpec,
              baseline: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both directions of the pairs, kept where traversable: (src, dst, obstacles (n, 4) float32)."""
    fr = f.reversed()
    ok_f = traversable(f, cap, baseline)
    ok_r = traversable(fr, cap, baseline)
    src = np.concatenate([iu[ok_f], ju[ok_r]])
    dst = np.concatenate([ju[ok_f], iu[ok_r]])
    obst = np.concatenate([f.as_array()[ok_f], fr.as_array()[ok_r]]).astype(np.float32)
    return src, dst, obst


def _assemble(xy: np.ndarray, src: np.ndarray, dst: np.ndarray, obst: np.ndarray) -> Roadmap:
    order = np.argsort(src.astype(np.int64) * len(xy) + dst)  # (src, dst) is unique: the lexicographic order
    src, dst, obst = src[order], dst[order], obst[order]
    delta = xy[dst] - xy[src]
    out_ptr = np.zeros(len(xy) + 1, np.int64)
    np.add.at(out_ptr, src + 1, 1)
    return Roadmap(xy=xy, src=src, dst=dst, length=np.hypot(delta[:, 0], delta[:, 1]),
                   heading=np.arctan2(delta[:, 1], delta[:, 0]), dx=delta[:, 0].copy(), dy=delta[:, 1].copy(),
                   obstacles=obst, out_ptr=np.cumsum(out_ptr))


def build_roadmap(terrain: TerrainMap, xy: np.ndarray, cap: CapabilitySpec, baseline: bool = False,
                  check: Callable[[], None] | None = None) -> Roadmap:
    """Connect every node pair within [MIN_EDGE_M, MAX_EDGE_M] whose segment is traversable (per direction)."""
    iu, ju = candidate_pairs(xy)
    if len(iu) > MAX_CANDIDATE_PAIRS:
        raise RoadmapTooLarge(f"{len(iu)} node pairs within {MAX_EDGE_M} m (limit {MAX_CANDIDATE_PAIRS})")
    f = pair_features(terrain, xy, iu, ju, cap.gap_depth_m, check)
    return _assemble(xy, *_directed(iu, ju, f, cap, baseline))


def insert_nodes(rm: Roadmap, terrain: TerrainMap, new_xy: np.ndarray, cap: CapabilitySpec,
                 baseline: bool = False) -> tuple[Roadmap, np.ndarray]:
    """``rm`` with nodes ``new_xy`` (k, 2) appended (indices M..M+k−1) and their edges, without rebuilding:
    (roadmap, base edge id of each new edge id or −1 for an inserted edge). Edge order stays (src, dst)."""
    m, k = rm.n_nodes, len(new_xy)
    xy = np.concatenate([rm.xy, new_xy])
    x = xy[:, 0].astype(np.float32)
    y = xy[:, 1].astype(np.float32)
    iu_l, ju_l = [], []
    for j in range(m, m + k):  # pairs (i, j), i < j, with j a new node
        d2 = np.square(x[:j] - x[j])
        d2 += np.square(y[:j] - y[j])
        i = np.flatnonzero((d2 >= MIN_EDGE_M**2) & (d2 <= MAX_EDGE_M**2))
        iu_l.append(i)
        ju_l.append(np.full(len(i), j, np.int64))
    iu, ju = np.concatenate(iu_l).astype(np.int64), np.concatenate(ju_l)
    order = np.lexsort((ju, iu))
    iu, ju = iu[order], ju[order]
    f = fast_segment_features(terrain, xy[iu, 0], xy[iu, 1], xy[ju, 0], xy[ju, 1], cap.gap_depth_m)
    src, dst, obst = _directed(iu, ju, f, cap, baseline)
    order = np.argsort(src * (m + k) + dst)
    src, dst, obst = src[order], dst[order], obst[order]
    delta = xy[dst] - xy[src]
    attrs = {"src": src, "dst": dst, "obstacles": obst, "length": np.hypot(delta[:, 0], delta[:, 1]),
             "heading": np.arctan2(delta[:, 1], delta[:, 0]), "dx": delta[:, 0].copy(), "dy": delta[:, 1].copy()}
    old = src < m  # edges from old nodes go at the end of their source's run (their dst is >= m)
    pos = rm.out_ptr[src[old] + 1]  # sorted: np.insert's "before index pos" positions
    n_old, n_ins, n_tail = rm.n_edges, int(old.sum()), int((~old).sum())
    fields = {}
    for name, new_vals in attrs.items():  # one compiled merge per field (np.insert's order, then the tail)
        base_vals = getattr(rm, name)
        out = np.empty((n_old + n_ins + n_tail,) + base_vals.shape[1:], base_vals.dtype)
        width = int(np.prod(base_vals.shape[1:], dtype=np.int64))  # not reshape(n, -1): n may be 0
        new_vals = new_vals.astype(base_vals.dtype, copy=False).reshape(len(new_vals), width)
        kernels.merge_insert(base_vals.reshape(n_old, width), new_vals[old], new_vals[~old], pos,
                             out.reshape(len(out), width))
        fields[name] = out
    base_of = np.empty((n_old + n_ins + n_tail, 1), np.int64)
    kernels.merge_insert(np.arange(n_old)[:, None], np.full((n_ins, 1), -1, np.int64),
                         np.full((n_tail, 1), -1, np.int64), pos, base_of)
    base_of = base_of[:, 0]
    per_node = np.bincount(src, minlength=m + k)
    out_ptr = np.zeros(m + k + 1, np.int64)
    out_ptr[:m + 1] = rm.out_ptr + np.concatenate([[0], np.cumsum(per_node[:m])])
    out_ptr[m + 1:] = out_ptr[m] + np.cumsum(per_node[m:])
    new = Roadmap(xy=xy, out_ptr=out_ptr, **fields)
    return new, base_of
