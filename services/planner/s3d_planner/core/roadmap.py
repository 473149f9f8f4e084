"""The 2-D roadmap: nodes and the directed, traversable edges between them (0.5 m ≤ |e| ≤ 2.5 m).

Edges are stored sorted by source node (CSR: ``out_ptr``), each with its length, heading and obstacle features
(``s3d_shared.traversal``). Heading-implicit states of the search are exactly these directed edges.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from s3d_shared.capability import CapabilitySpec
from s3d_shared.rules import MAX_EDGE_M, MIN_EDGE_M
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import segment_features, traversable

#: Most node pairs one roadmap may check (bounds node-generation time and memory: ~1 s and ~0.5 GB here).
MAX_CANDIDATE_PAIRS = 1_500_000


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

    @property
    def n_nodes(self) -> int:
        return len(self.xy)

    @property
    def n_edges(self) -> int:
        return len(self.src)


def build_roadmap(terrain: TerrainMap, xy: np.ndarray, cap: CapabilitySpec, baseline: bool = False) -> Roadmap:
    """Connect every node pair within [MIN_EDGE_M, MAX_EDGE_M] whose segment is traversable (per direction)."""
    m = len(xy)
    x = xy[:, 0].astype(np.float32)
    y = xy[:, 1].astype(np.float32)
    d2 = np.square(x[:, None] - x[None, :])
    d2 += np.square(y[:, None] - y[None, :])
    pair = (d2 >= MIN_EDGE_M**2) & (d2 <= MAX_EDGE_M**2)
    pair &= np.tri(m, k=-1, dtype=bool).T  # i < j
    n_pairs = int(np.count_nonzero(pair))
    if n_pairs > MAX_CANDIDATE_PAIRS:
        raise RoadmapTooLarge(f"{n_pairs} node pairs within {MAX_EDGE_M} m (limit {MAX_CANDIDATE_PAIRS})")
    iu, ju = np.nonzero(pair)
    f = segment_features(terrain, xy[iu, 0], xy[iu, 1], xy[ju, 0], xy[ju, 1], cap.gap_depth_m)
    fr = f.reversed()
    ok_f = traversable(f, cap, baseline)
    ok_r = traversable(fr, cap, baseline)
    src = np.concatenate([iu[ok_f], ju[ok_r]])
    dst = np.concatenate([ju[ok_f], iu[ok_r]])
    obst = np.concatenate([f.as_array()[ok_f], fr.as_array()[ok_r]]).astype(np.float32)
    order = np.lexsort((dst, src))
    src, dst, obst = src[order], dst[order], obst[order]
    delta = xy[dst] - xy[src]
    out_ptr = np.zeros(m + 1, np.int64)
    np.add.at(out_ptr, src + 1, 1)
    return Roadmap(xy=xy, src=src, dst=dst, length=np.hypot(delta[:, 0], delta[:, 1]),
                   heading=np.arctan2(delta[:, 1], delta[:, 0]), dx=delta[:, 0].copy(), dy=delta[:, 1].copy(),
                   obstacles=obst, out_ptr=np.cumsum(out_ptr))
