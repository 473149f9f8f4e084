"""Automatic 3-waypoint generation for the cost datasets (thesis 4.0.2, Figs 4.1 and 4.5).

A task is (reset R, start S, goal G). The robots are dropped within ``RESET_RADIUS_M`` of R, walk to S (aligning
with the heading ψ = heading(R → S)), then S → G is the measured edge with features Δd = |SG| and
δ = wrap(heading(S → G) − ψ). Validity rules (the thesis's, plus what makes the reset leg clean):

- S and G lie inside the arena (``MARGIN_M`` from its border), on level ground, at least ``EDGE_CLEARANCE_M``
  (0.3 m, about half the robot's length) from any obstacle edge, and never in a pit;
- Δd ∈ [``MIN_D_M``, ``MAX_D_M``] = [0.5, 2.5] m, |δ| ≤ ``MAX_TURN_RAD`` (120°);
- G lies inside the local patch at S oriented along ψ (``s3d_shared.patch.in_patch``);
- in most tasks (``cross_fraction``) G is across the arena's obstacle: the segment S → G has a non-zero obstacle
  feature of the world's kind (climb up/down, gap, hurdle); the rest are free (any valid G);
- the reset leg is flat: the disc of ``RESET_RADIUS_M`` around R stays ``RESET_CLEARANCE_M`` clear of obstacle
  edges and at S's height, and |RS| ∈ [``MIN_RESET_M``, ``MAX_RESET_M``].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from s3d_shared.capability import CapabilitySpec
from s3d_shared.geometry import wrap_angle
from s3d_shared.rules import COLLECT, EDGE_CLEARANCE_M, MAX_EDGE_M, MAX_TURN_RAD, MIN_EDGE_M, in_patch
from s3d_shared.traversal import dilate, segment_features, step_edges

from .worlds import Arena, World

MARGIN_M = 0.3
MIN_D_M, MAX_D_M = MIN_EDGE_M, MAX_EDGE_M
#: the reset disc around R is where COLLECT's executor places the robots (its start offset)
RESET_RADIUS_M = COLLECT.start_offset_m
RESET_CLEARANCE_M = 0.25
MIN_RESET_M, MAX_RESET_M = 0.8, 1.3
#: Index of the obstacle feature (``OBSTACLE_FEATURES`` order) that "crossing" means per world kind.
CROSS_FEATURES = {"block": (0, 1), "gap": (2,), "hurdle": (3,)}


@dataclass
class Tasks:
    """N generated tasks (arrays of N): arena index, R (x, y), S (x, y, ψ), G (x, y), whether meant to cross."""

    arena: np.ndarray  # (N,) int
    reset: np.ndarray  # (N, 2) m
    start: np.ndarray  # (N, 3) m, m, rad (ψ = heading R → S)
    goal: np.ndarray  # (N, 2) m
    cross: np.ndarray  # (N,) bool

    def __len__(self) -> int:
        return len(self.arena)

    @property
    def delta(self) -> np.ndarray:
        """(N,) δ = wrap(heading(S → G) − ψ) (rad)."""
        h = np.arctan2(self.goal[:, 1] - self.start[:, 1], self.goal[:, 0] - self.start[:, 0])
        return wrap_angle(h - self.start[:, 2])

    @property
    def distance(self) -> np.ndarray:
        """(N,) Δd = |SG| (m)."""
        return np.hypot(self.goal[:, 0] - self.start[:, 0], self.goal[:, 1] - self.start[:, 1])

    def plans(self) -> np.ndarray:
        """(N, 3, 3) executor plans [[R, ψ], [S, ψ], [G, heading(S → G)]]."""
        psi = self.start[:, 2]
        hg = psi + self.delta
        r = np.column_stack([self.reset, psi])
        s = self.start
        g = np.column_stack([self.goal, wrap_angle(hg)])
        return np.stack([r, s, g], axis=1)

    def take(self, idx: np.ndarray) -> Tasks:
        return Tasks(self.arena[idx], self.reset[idx], self.start[idx], self.goal[idx], self.cross[idx])

    @staticmethod
    def concat(parts: list[Tasks]) -> Tasks:
        if not parts:
            return Tasks(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 3)), np.zeros((0, 2)),
                         np.zeros(0, bool))
        return Tasks(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                       ("arena", "reset", "start", "goal", "cross")))


def _masks(world: World, cap: CapabilitySpec) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) bool masks: cells invalid for S/G (near an edge or in a pit), cells invalid for R's reset disc."""
    t = world.terrain
    edges = step_edges(t, cap.step_tolerance_m)
    pit = t.heights < -cap.step_tolerance_m
    near = dilate(edges, int(np.ceil(EDGE_CLEARANCE_M / t.resolution))) | pit
    near_reset = dilate(edges, int(np.ceil((RESET_RADIUS_M + RESET_CLEARANCE_M) / t.resolution))) | pit
    return near, near_reset


def _lookup(world: World, mask: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Mask value at world points; off-map counts as True (invalid)."""
    r, c = world.terrain.world_to_cell(x, y)
    rows, cols = mask.shape
    inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
    out = np.ones(np.shape(x), bool)
    out[inside] = mask[r[inside], c[inside]]
    return out


def _inside(a: Arena, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return (x >= a.x0 + MARGIN_M) & (x < a.x1 - MARGIN_M) & (y >= a.y0 + MARGIN_M) & (y < a.y1 - MARGIN_M)


def generate_tasks(world: World, n_per_arena: int, cap: CapabilitySpec, seed: int = 0,
                   cross_fraction: float = 0.8, max_rounds: int = 40, batch: int = 2048) -> Tasks:
    """Up to ``n_per_arena`` valid tasks per arena (deterministic in ``seed``); see the module docstring.

    Flat arenas (size 0) only have free tasks. An arena whose geometry admits fewer valid tasks after
    ``max_rounds`` rounds of ``batch`` candidates yields what it found.
    """
    rng = np.random.default_rng(seed)
    t = world.terrain
    near, near_reset = _masks(world, cap)
    out = []
    for a in world.arenas:
        n_cross = int(round(cross_fraction * n_per_arena)) if a.size_m > 0 else 0
        want = {True: n_cross, False: n_per_arena - n_cross}
        got: dict[bool, list[Tasks]] = {True: [], False: []}
        have = {True: 0, False: 0}
        for _ in range(max_rounds):
            if have[True] >= want[True] and have[False] >= want[False]:
                break
            m = batch
            sx = rng.uniform(a.x0 + MARGIN_M, a.x1 - MARGIN_M, m)
            sy = rng.uniform(a.y0 + MARGIN_M, a.y1 - MARGIN_M, m)
            psi = rng.uniform(-np.pi, np.pi, m)
            lr = rng.uniform(MIN_RESET_M, MAX_RESET_M, m)
            rx, ry = sx - lr * np.cos(psi), sy - lr * np.sin(psi)
            d = rng.uniform(MIN_D_M, MAX_D_M, m)
            delta = rng.uniform(-MAX_TURN_RAD, MAX_TURN_RAD, m)
            gx, gy = sx + d * np.cos(psi + delta), sy + d * np.sin(psi + delta)
            zs = t.height_at(sx, sy)
            ok = ~_lookup(world, near, sx, sy) & ~_lookup(world, near, gx, gy)
            ok &= ~_lookup(world, near_reset, rx, ry) & (np.abs(t.height_at(rx, ry) - zs) < 1e-3)
            ok &= in_patch(d * np.cos(delta), d * np.sin(delta))
            ok &= _inside(a, rx, ry) & _inside(a, gx, gy)
            idx = np.flatnonzero(ok)
            if len(idx) == 0:
                continue
            # the reset leg must be obstacle-free; the measured edge's obstacle decides crossing
            feats_r = segment_features(t, rx[idx], ry[idx], sx[idx], sy[idx], cap.gap_depth_m)
            clean = (feats_r.as_array().max(axis=1) < 1e-6) & (feats_r.deviation_m <= cap.step_tolerance_m)
            idx = idx[clean]
            if len(idx) == 0:
                continue
            obs = segment_features(t, sx[idx], sy[idx], gx[idx], gy[idx], cap.gap_depth_m).as_array()
            crosses = (obs[:, list(CROSS_FEATURES[world.kind])] > 1e-6).any(axis=1)
            for flag in (True, False):
                need = want[flag] - have[flag]
                if need <= 0:
                    continue
                sel = idx[crosses == flag][:need]
                if len(sel):
                    got[flag].append(Tasks(np.full(len(sel), a.index), np.column_stack([rx[sel], ry[sel]]),
                                           np.column_stack([sx[sel], sy[sel], psi[sel]]),
                                           np.column_stack([gx[sel], gy[sel]]), np.full(len(sel), flag)))
                    have[flag] += len(sel)
        out.extend(got[True] + got[False])
    return Tasks.concat(out)
