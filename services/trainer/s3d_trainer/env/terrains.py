"""Curriculum terrain: one big ``TerrainMap`` of tiles (legged_gym style) and the waypoint tasks placed on them.

The map is a grid of ``n_levels`` rows (difficulty, along y) × ``len(columns)`` columns (terrain kinds, along x);
each tile is ``TILE_X_M`` × ``TILE_Y_M`` m and the robot crosses it along +x. Kinds (thesis 3.2.1):

- ``flat``          random waypoint sequences with turns (turn range grows with the level)
- ``block_up``      a step up at x = 3.0 m of height h
- ``block_down``    the robot starts on a platform of height h that ends at x = 2.6 m
- ``block``         a block of height h and length 1.2 m (up then down), a waypoint on top
- ``gap``           a pit (1 m deep) of width w at x = 2.8 m
- ``hurdle``        a 0.15 m thick bar of height h at x = 3.0 m
- ``wall``          a 1 m wall across 2/3 of the tile: round its open end by waypoints as a plan would (stage II)
- ``block_edge`` / ``gap_edge``   half-width obstacles; the path runs along their edge (stage II)
Tiles may carry ``distractors`` (stage III): random blocks, gaps and walls beside the task corridor.

Real-ground kinds (stage 5, ``REAL_KINDS``): their continuous part (roughness, ramps) is a *base* layer that the
physics gets as a MuJoCo height field (one vertex per map cell centre), their blocky part (stones, stair steps,
hurdles, blocks) a *top* layer of exact boxes; the map height is ``max(base, top)``:

- ``rough``         waypoints with turns (as ``flat``) on uniform ±a noise (0.1 m cells) plus 12 square stones
                    (0.1–0.25 m) up to ``STONE_PER_AMP`` · a high (a = 0.01–0.07 m: stones to ~0.1 m)
- ``slope``         a ramp up at angle θ (1.5 m long), a 0.6 m top, a ramp down (θ = 3–25°)
- ``stairs``        ``STAIR_STEPS`` risers up to a 0.6 m landing, as many down; riser 0.05–0.18 m, tread
                    0.45 → 0.25 m with the level
- ``hurdle_var``    a bar of height h (0.05–0.4 m) on light rough ground; its thickness is drawn from one of
                    ``HURDLE_THICK_M``'s equal bands, the k-th ``hurdle_var`` column of a level taking band
                    (k + level) mod n, so every level draws a thin bar (0.08–0.14 m with two columns). The bar
                    covers the 0.05 m cells whose centres it spans, so it is 0.10, 0.15 or 0.20 m thick: a thin draw
                    above 0.125 m comes out 0.15 m (a quarter of them), and a level may then lack a 0.10 m bar
- ``rough_block``   a step up of h (0.05–0.5 m) on rough ground (a = 0.01–0.04 m)

Obstacle size at level l of L: ``lo + (hi − lo) · l / (L − 1)`` with the ranges in ``LEVEL_RANGES`` (m), or a
config's own range for a kind (``TerrainConfig.level_ranges``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from s3d_shared.maps import MapCanvas
from s3d_shared.terrain import TerrainMap

TILE_X_M = 6.0
TILE_Y_M = 3.0
RES_M = 0.05
GAP_DEPTH_M = -1.0
WALL_HEIGHT_M = 1.0
MAX_WAYPOINTS = 3
Y_CENTRE = TILE_Y_M / 2

#: (lo, hi) obstacle size in m per kind: heights for blocks/hurdles, widths for gaps; turn range (rad) for flat.
LEVEL_RANGES: dict[str, tuple[float, float]] = {
    "flat": (0.5, np.pi),
    "block_up": (0.05, 0.6),
    "block_down": (0.05, 0.6),
    "block": (0.05, 0.6),
    "gap": (0.1, 0.9),
    "hurdle": (0.05, 0.5),
    "wall": (WALL_HEIGHT_M, WALL_HEIGHT_M),
    "block_edge": (0.05, 0.5),
    "gap_edge": (0.1, 0.8),
    # real ground (stage 5): roughness amplitude (m), slope angle (rad), stair riser (m), heights (m)
    "rough": (0.01, 0.07),
    "slope": (float(np.deg2rad(3.0)), float(np.deg2rad(25.0))),
    "stairs": (0.05, 0.18),
    "hurdle_var": (0.05, 0.4),
    "rough_block": (0.05, 0.5),
}
KINDS = tuple(LEVEL_RANGES)
EDGE_KINDS = frozenset({"wall", "block_edge", "gap_edge"})
#: rough-ground tiles (the reward's ``rough_tile``: ``rewards.turn_accel`` applies there)
ROUGH_KINDS = frozenset({"rough"})
#: kinds with a height-field base layer (their tile models carry a live hfield geom)
REAL_KINDS = frozenset({"rough", "slope", "stairs", "hurdle_var", "rough_block"})
STONE_PER_AMP = 1.45  # stone height cap / roughness amplitude (0.07 m → 0.10 m stones)
N_STONES = 12
STAIR_STEPS = 5  # risers up (and down): 4 treads each side and a 0.6 m landing
STAIR_X0_M = 1.4
STAIR_TREAD_M = (0.45, 0.25)  # tread at level 0 → at the top level
SLOPE_RAMP_M = 1.5
HURDLE_THICK_M = (0.08, 0.2)
#: kinds whose obstacle spans the tile across x, so a run-up may cross it at an angle (``TerrainConfig.oblique_*``)
OBLIQUE_KINDS = frozenset({"block_up", "block_down", "block", "gap", "hurdle", "hurdle_var", "rough_block"})
#: the y band (m, tile frame) an oblique task's start and waypoints stay in: clear of the distractor bands
#: (y < 0.6 m, y > 2.4 m) with 0.15 m to spare
OBLIQUE_BAND_M = (0.75, 2.25)
#: the near edge (m, tile frame x) of the obstacle a run-up meets, for the kinds a pre-waypoint may precede
#: (``TerrainConfig.pre_waypoint_*``): there must be room for a turn before the run-up (≥ ``PRE_RUN_UP_M``)
OBSTACLE_FRONT_M: dict[str, float] = {"block_up": 3.0, "block_down": 2.6, "block": 2.6, "gap": 2.8, "hurdle": 3.0,
                                      "hurdle_var": 3.0, "rough_block": 3.0}
#: step-up kinds whose waypoint 0 lies ``plan_offset_m`` past the riser (``TerrainConfig.short_run_out_*``)
SHORT_RUN_OUT_KINDS = frozenset({"block_up", "rough_block"})
#: a pre-waypoint lies at least this far past the start and this far before the obstacle's near edge (m)
PRE_AFTER_START_M = 0.4
PRE_RUN_UP_M = 0.8
#: a near pre-waypoint (``TerrainConfig.pre_near_*``) lies within this of the straight run-up's line (m)
PRE_NEAR_OFFSET_M = 0.05


@dataclass(frozen=True)
class TerrainConfig:
    """Which tiles the curriculum map holds.

    columns: kinds, one per column (repeat a kind to give it more robots).
    n_levels: difficulty rows. distractors: add stage-III distractors beside the corridor.
    """

    columns: tuple[str, ...] = ("flat", "flat", "block_up", "block_up", "block_down", "block", "gap", "gap", "hurdle")
    n_levels: int = 10
    distractors: bool = False
    seed: int = 0
    #: flat tiles: leg length range (m); the planner's edges are 0.5–2.5 m.
    flat_segment_m: tuple[float, float] = (1.0, 2.0)
    #: flat tiles: probability that waypoint 0 is an "approach" (the executor's start alignment): 0.05 m to
    #: ``approach_radius_m`` from the start in any direction, target heading = the start yaw.
    approach_prob: float = 0.0
    approach_radius_m: float = 0.5
    #: flat tiles: probability that the robot starts 0.3–``overshoot_m`` m past waypoint 0 (facing on, its target
    #: heading = the direction it came from): how a robot stands after overshooting a plan's waypoint.
    overshoot_prob: float = 0.0
    overshoot_m: float = 1.2
    #: obstacle tiles: the first waypoint lies a random ``plan_offset_m`` past the obstacle's far edge (where a
    #: planner's node lands), not at a fixed spot; None keeps the fixed spots of stage I.
    plan_offset_m: tuple[float, float] | None = None
    #: obstacle tiles of ``OBLIQUE_KINDS``: probability that the run-up crosses the obstacle at an angle, as plans
    #: on real maps do (a platform's edge taken at 20-30°), not square on; the angle is drawn within
    #: ±``oblique_max_rad`` and narrowed so the start and every waypoint stay in the corridor ``OBLIQUE_BAND_M``.
    oblique_prob: float = 0.0
    oblique_max_rad: float = 0.0
    #: the kinds whose run-ups may be oblique (a subset of ``OBLIQUE_KINDS``, where the run-up geometry allows it)
    oblique_kinds: tuple[str, ...] = tuple(sorted(OBLIQUE_KINDS))
    #: (kind, max size) entries: a kind of ``oblique_kinds`` named here runs up obliquely only on tiles whose size
    #: (``LEVEL_RANGES``'s measure: m) is at most this, e.g. narrow trenches, which plans cross at any angle, while
    #: wide gaps stay square on
    oblique_size_max: tuple[tuple[str, float], ...] = ()
    #: obstacle tiles of ``pre_waypoint_kinds``: probability that the task starts with a waypoint before the
    #: obstacle, ``pre_offset_m`` to one side of the straight run-up, as a plan's node before a climb: the robot
    #: arrives at the run-up walking and turning (it must turn again there), not standing square on
    pre_waypoint_prob: float = 0.0
    pre_offset_m: tuple[float, float] = (0.15, 0.45)
    pre_waypoint_kinds: tuple[str, ...] = ("block", "block_down", "block_up", "rough_block")
    #: of those pre-waypoints, the fraction put on the run-up's line (within ``PRE_NEAR_OFFSET_M``) only
    #: ``pre_near_m`` before the obstacle's near edge, as a plan's node just before a climb: the robot passes a
    #: waypoint and climbs at once (the promoted stage-5 policy climbs 0.6 m 1.00 on a straight 2.5 m run-up and 0.35
    #: with a waypoint on it 1.0 m before the riser; ``bench/climb_contexts.py``)
    pre_near_prob: float = 0.0
    pre_near_m: tuple[float, float] = (0.3, 1.2)
    #: step-up tiles of ``short_run_out_kinds`` (with ``plan_offset_m`` set): probability that waypoint 0 lies only
    #: ``short_run_out_m`` past the riser, where multi-level plans put their node on a platform, instead of a draw
    #: from all of ``plan_offset_m``: the robot must climb and stop (or turn) on a short top
    short_run_out_prob: float = 0.0
    short_run_out_m: tuple[float, float] = (0.3, 0.5)
    short_run_out_kinds: tuple[str, ...] = ("block_up", "rough_block")
    #: rough tiles: probability that the task is a plan's run (``_run_task``) instead of ``_flat_task``'s legs:
    #: waypoints on legs of ``run_leg_m`` along the tile, each leg within ±``run_turn_rad`` of the tile's axis, to
    #: be passed at speed (path headings), as a plan crosses rough ground. ``_flat_task``'s legs bounce inside the
    #: 3 m wide tile with turns to ±137° at level 5, so the robot stops and turns at most waypoints (a median
    #: 0.74 m/s on rough tiles) and almost never runs the 2+ m/s at which it falls on a plan's route.
    run_prob: float = 0.0
    run_leg_m: tuple[float, float] = (1.2, 1.7)
    run_turn_rad: float = float(np.deg2rad(45.0))
    #: (kind, lo, hi) entries that replace ``LEVEL_RANGES[kind]`` on this map (sizes in m, turn ranges in rad)
    level_ranges: tuple[tuple[str, float, float], ...] = ()
    #: block_up tiles: probability that a 1 m wall stands on the step beside the run-up, as where a plan takes a block
    #: in a wall's opening (drawn on a stream of its own, so the rest of the map is the same with or without it): from
    #: the riser ``climb_wall_len_m``'s draw along x, from the tile's side (low y, or high y on a mirrored tile) to a
    #: face ``climb_wall_face_m``'s draw from that side. Tasks there climb square on, ``climb_wall_clear_m``'s draw
    #: from the face (a pre-waypoint turns in from the open side).
    climb_wall_prob: float = 0.0
    climb_wall_len_m: tuple[float, float] = (0.8, 1.6)
    climb_wall_face_m: tuple[float, float] = (0.8, 1.2)
    climb_wall_clear_m: tuple[float, float] = (0.3, 0.6)


@dataclass
class CurriculumTerrain:
    """The compiled curriculum map with per-tile metadata.

    Attributes:
        terrain: the map (origin (0, 0)); tile (level l, column c) spans x ∈ [c·6, c·6+6), y ∈ [l·3, l·3+3).
        kinds: (C,) kind per column. params: (L, C) obstacle size (m) or turn range (rad) per tile.
        mirror: (L, C) bool, wall tiles with the open end at low y.
    """

    cfg: TerrainConfig
    terrain: TerrainMap
    kinds: tuple[str, ...]
    params: np.ndarray
    mirror: np.ndarray
    #: real-ground layers over the whole map: ``base`` (hfield part, 0 elsewhere) and ``top`` (boxes drawn on
    #: real-ground tiles, NaN where none); ``hf_tile`` (L, C) bool: the tile's model has a live height field.
    base: np.ndarray | None = None
    top: np.ndarray | None = None
    hf_tile: np.ndarray | None = None
    #: (L, C) per-tile extra size: hurdle thickness (m) on ``hurdle_var``, tread (m) on ``stairs``, else 0
    extra: np.ndarray | None = None
    #: (L, C) y (m, tile frame) of the face of a wall beside a climb (``TerrainConfig.climb_wall_prob``), NaN where
    #: none; the wall lies below it (``mirror`` False) or above it (True)
    wall_face: np.ndarray | None = None
    edge_column: np.ndarray = field(init=False)
    rough_column: np.ndarray = field(init=False)
    #: kind → the largest tile size that may run up obliquely (``TerrainConfig.oblique_size_max``; inf when uncapped)
    oblique_cap: dict[str, float] = field(init=False)

    def __post_init__(self) -> None:
        self.edge_column = np.array([k in EDGE_KINDS for k in self.kinds])
        self.rough_column = np.array([k in ROUGH_KINDS for k in self.kinds])
        self.oblique_cap = {k: dict(self.cfg.oblique_size_max).get(k, np.inf) for k in self.cfg.oblique_kinds}

    @property
    def n_levels(self) -> int:
        return self.params.shape[0]

    @property
    def n_cols(self) -> int:
        return self.params.shape[1]

    def tile_origin(self, level: np.ndarray, col: np.ndarray) -> np.ndarray:
        """World (x, y) of the lower-left corner of tiles, (M, 2) m."""
        return np.stack([np.asarray(col) * TILE_X_M, np.asarray(level) * TILE_Y_M], axis=-1).astype(np.float64)

    def sample_tasks(
        self, level: np.ndarray, col: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Spawn poses and waypoint sequences for robots on tiles (level, col), each (M,).

        Returns start_xy (M, 2) m, yaw (M,) rad, waypoints (M, MAX_WAYPOINTS, 2) m (padded with the last), count (M,),
        headings (M, MAX_WAYPOINTS) rad: explicit target headings, NaN where the path heading (eq. 3.2) applies.
        """
        level = np.asarray(level, dtype=np.int64)
        col = np.asarray(col, dtype=np.int64)
        m = level.size
        start = np.zeros((m, 2))
        yaw = np.zeros(m)
        wps = np.zeros((m, MAX_WAYPOINTS, 2))
        count = np.full(m, 2, dtype=np.int64)
        headings = np.full((m, MAX_WAYPOINTS), np.nan)
        corridor = 0.2 if self.cfg.distractors else 0.3
        for i in range(m):
            kind = self.kinds[col[i]]
            p = float(self.params[level[i], col[i]])
            yc = Y_CENTRE + rng.uniform(-corridor, corridor)
            j = rng.uniform(-0.25, 0.25, size=2)
            y0 = rng.uniform(-0.3, 0.3)
            if kind == "rough" and self.cfg.run_prob > 0.0 and rng.random() < self.cfg.run_prob:
                s, y, w = _run_task(rng, self.cfg.run_leg_m, self.cfg.run_turn_rad)
                start[i], yaw[i], wps[i], count[i], headings[i] = s, y, w, MAX_WAYPOINTS, np.nan
                continue
            if kind in ("flat", "rough"):
                if kind == "rough":  # turns grow with the level like on flat tiles
                    p = level_param("flat", int(level[i]), self.n_levels, self.cfg.level_ranges)
                u = rng.random()
                r_app = self.cfg.approach_radius_m if u < self.cfg.approach_prob else 0.0
                over = u >= 1.0 - self.cfg.overshoot_prob and r_app == 0.0
                s, y, w, h = _flat_task(p, rng, self.cfg.flat_segment_m, r_app,
                                        self.cfg.overshoot_m if over else 0.0)
                start[i], yaw[i], wps[i], count[i], headings[i] = s, y, w, MAX_WAYPOINTS, h
                continue
            sx = rng.uniform(0.8, 1.2)
            po = self.cfg.plan_offset_m
            off = None if po is None else rng.uniform(*po)  # first waypoint past the far edge (m)
            if (off is not None and kind in self.cfg.short_run_out_kinds and self.cfg.short_run_out_prob > 0.0
                    and rng.random() < self.cfg.short_run_out_prob):
                off = float(rng.uniform(*self.cfg.short_run_out_m))
            if kind == "block_up":
                pts = [(4.2 if off is None else 3.0 + off, yc + j[0]), (5.4, yc + j[1])]
            elif kind == "block_down":
                pts = [(3.8 if off is None else 2.6 + off, yc + j[0]), (5.3, yc + j[1])]
            elif kind == "block":  # on top (≥ 0.3 m from either edge), then past the block
                pts = [(3.2 if off is None else rng.uniform(2.9, 3.5), yc + 0.5 * j[0]),
                       (5.3 if off is None else 3.8 + off, yc + j[1])]
            elif kind == "gap":
                pts = [(min(2.8 + p + (0.8 if off is None else off), 5.0), yc + j[0]), (5.6, yc + j[1])]
            elif kind == "hurdle":
                pts = [(4.3 if off is None else 3.15 + off, yc + j[0]), (5.4, yc + j[1])]
            elif kind == "slope":  # on the top (3.3–3.9 m), then past the down ramp
                pts = [(3.6 + 0.5 * j[0] if off is None else rng.uniform(3.4, 3.8), yc + j[0]),
                       (5.7 if off is None else min(5.4 + 0.5 * off, 5.8), yc + j[1])]
            elif kind == "stairs":  # on the landing, then past the last step down
                x_land, x_end = _stairs_x(float(self.extra[level[i], col[i]]))
                pts = [(x_land + 0.3 + rng.uniform(-0.15, 0.15), yc + j[0]), (min(x_end + 0.3, 5.8), yc + j[1])]
            elif kind == "hurdle_var":
                th = float(self.extra[level[i], col[i]])
                pts = [(4.3 if off is None else 3.0 + th + off, yc + j[0]), (5.4, yc + j[1])]
            elif kind == "rough_block":
                pts = [(4.2 if off is None else 3.0 + off, yc + j[0]), (5.4, yc + j[1])]
            elif kind == "wall":
                # wall covers y in [0, 2.1) (or mirrored [0.9, 3.0)): a planner's way round its open end, start and
                # goal behind the covered part, two waypoints in the opening ~0.45 m from the wall's end
                ys = rng.uniform(0.5, 1.7, size=2)
                yo = rng.uniform(2.45, 2.65, size=2)
                if self.mirror[level[i], col[i]]:
                    ys, yo = TILE_Y_M - ys, TILE_Y_M - yo
                yc = ys[0]
                pts = [(rng.uniform(2.4, 2.7), yo[0]), (rng.uniform(3.5, 3.8), yo[1]), (4.8, ys[1])]
                y0 = 0.0
            elif kind in ("block_edge", "gap_edge"):
                # obstacle covers y < 1.5: run along its edge, the waypoints near the edge on either side (a block's
                # top may hold one; a pit may not: waypoint 0 may lie over the gap's x span, so it keeps to the solid
                # side)
                yc = Y_CENTRE + rng.uniform(-0.45, 0.45)
                x_w0 = 3.3 + rng.uniform(-0.3, 0.3)
                y_w0 = Y_CENTRE + (rng.uniform(0.1, 0.4) if kind == "gap_edge" else rng.uniform(-0.4, 0.4))
                pts = [(x_w0, y_w0), (5.3, Y_CENTRE + rng.uniform(-0.6, 0.6))]
            else:
                raise ValueError(kind)
            face = np.nan if self.wall_face is None else float(self.wall_face[level[i], col[i]])
            away = 0.0
            if not np.isnan(face):  # square on beside the wall: the start, the riser and waypoint 0 at one clearance
                away = -1.0 if self.mirror[level[i], col[i]] else 1.0
                yc = face + away * rng.uniform(*self.cfg.climb_wall_clear_m)
                pts = [(pts[0][0], yc), (pts[1][0], yc + away * abs(j[1]))]
            w = np.array(pts)
            jitter = y0
            if (np.isnan(face) and kind in self.oblique_cap and self.cfg.oblique_prob > 0.0
                    and p <= self.oblique_cap[kind]
                    and rng.random() < self.cfg.oblique_prob):
                yc, a = _oblique(w, sx, self.cfg.oblique_max_rad, rng)
                y0 += a
            if (kind in self.cfg.pre_waypoint_kinds and self.cfg.pre_waypoint_prob > 0.0
                    and rng.random() < self.cfg.pre_waypoint_prob):
                near = self.cfg.pre_near_prob > 0.0 and rng.random() < self.cfg.pre_near_prob
                w = _pre_waypoint(w, sx, yc, OBSTACLE_FRONT_M[kind], self.cfg.pre_offset_m, rng,
                                  self.cfg.pre_near_m if near else None)
                if away * (w[0, 1] - yc) < 0.0:  # beside a wall the turn comes from the open side
                    w[0, 1] = 2.0 * yc - w[0, 1]
                # facing (±0.3 rad) the pre-waypoint it walks to, as a robot arriving from the plan's previous edge
                y0 = jitter + float(np.arctan2(w[0, 1] - yc, w[0, 0] - sx))
            start[i] = (sx, yc)
            yaw[i] = y0
            wps[i, : len(w)] = w
            wps[i, len(w):] = w[-1]
            count[i] = len(w)
        o = self.tile_origin(level, col)
        return start + o, yaw, wps + o[:, None, :], count, headings


def _pre_waypoint(w: np.ndarray, sx: float, sy: float, front: float, offset_m: tuple[float, float],
                  rng: np.random.Generator, near_m: tuple[float, float] | None = None) -> np.ndarray:
    """``w`` (K, 2) with a waypoint put before it (K + 1, 2), tile frame, m: at x drawn between ``PRE_AFTER_START_M``
    past the start (sx, sy) and ``PRE_RUN_UP_M`` before the obstacle's near edge ``front``, off the straight line
    from the start to waypoint 0 by a distance drawn from ``offset_m`` to either side (kept inside
    ``OBLIQUE_BAND_M``), so the robot turns onto the run-up there. ``near_m``: instead on the line (within
    ``PRE_NEAR_OFFSET_M``), a distance drawn from ``near_m`` before ``front`` (never nearer the start than
    ``PRE_AFTER_START_M``)."""
    lo, hi = OBLIQUE_BAND_M
    if near_m is not None:
        x = max(front - float(rng.uniform(*near_m)), sx + PRE_AFTER_START_M)
        f = (x - sx) / max(float(w[0, 0] - sx), 1e-6)
        y = sy + f * float(w[0, 1] - sy) + float(rng.uniform(-PRE_NEAR_OFFSET_M, PRE_NEAR_OFFSET_M))
        return np.vstack([[x, float(np.clip(y, lo, hi))], w])
    xa, xb = sx + PRE_AFTER_START_M, front - PRE_RUN_UP_M
    x = float(rng.uniform(xa, max(xa, xb)))
    f = (x - sx) / max(float(w[0, 0] - sx), 1e-6)
    y_line = sy + f * float(w[0, 1] - sy)
    off = float(rng.uniform(*offset_m)) * (1.0 if rng.random() < 0.5 else -1.0)
    y = y_line + off if lo <= y_line + off <= hi else y_line - off  # the other side where the band ends
    return np.vstack([[x, float(np.clip(y, lo, hi))], w])


def _oblique(w: np.ndarray, sx: float, max_rad: float, rng: np.random.Generator) -> tuple[float, float]:
    """Tilt an obstacle task (start x ``sx``, waypoints ``w`` (K, 2), tile frame, m) in place so that the run-up
    from the start to waypoint 0 crosses the obstacle at an angle a drawn within ±``max_rad`` (narrowed to what
    ``OBLIQUE_BAND_M`` holds); later waypoints keep their lateral offsets from waypoint 0, clipped to the band.
    Returns (start y (m), a (rad)): the robot's yaw is turned by a too, so it faces its run-up."""
    lo, hi = OBLIQUE_BAND_M
    dx = float(w[0, 0] - sx)
    a = float(np.clip(rng.uniform(-max_rad, max_rad), -np.arctan((hi - lo) / dx), np.arctan((hi - lo) / dx)))
    dy = float(np.clip(np.tan(a) * dx, lo - hi, hi - lo))  # (tan ∘ arctan may overshoot the band by an ulp)
    ys = rng.uniform(lo - min(dy, 0.0), max(hi - max(dy, 0.0), lo - min(dy, 0.0)))
    rel = w[1:, 1] - w[0, 1]
    w[0, 1] = ys + dy
    w[1:, 1] = np.clip(w[0, 1] + rel, lo, hi)
    return float(ys), a


def _flat_task(
    turn: float,
    rng: np.random.Generator,
    seg_range: tuple[float, float] = (1.0, 2.0),
    approach_m: float = 0.0,
    overshoot_m: float = 0.0,
) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Local start, yaw, 3 waypoints and their explicit headings (NaN = path heading) on a flat tile; legs of
    ``seg_range`` m, turns within ±``turn`` rad. ``approach_m`` > 0: waypoint 0 lies 0.05–``approach_m`` m from the
    start in any direction with target heading = the start yaw (how the executor aligns a robot at a plan's start).
    ``overshoot_m`` > 0: the robot starts 0.3–``overshoot_m`` m past waypoint 0 (±0.2 m sideways, yaw within ±15°
    of waypoint 0's target heading, which points the way it came): it must back up to it, then go on."""
    lo, hi = np.array([0.4, 0.4]), np.array([TILE_X_M - 0.4, TILE_Y_M - 0.4])
    start = rng.uniform([1.5, 1.0], [4.5, 2.0])
    yaw = float(rng.uniform(-np.pi, np.pi))
    heads = np.full(MAX_WAYPOINTS, np.nan)
    heading = yaw + rng.uniform(-turn, turn)
    p = start
    pts = []
    if approach_m > 0.0:
        r, a = rng.uniform(0.05, approach_m), rng.uniform(-np.pi, np.pi)
        p = np.clip(start + r * np.array([np.cos(a), np.sin(a)]), lo, hi)
        pts.append(p)
        heads[0] = yaw
    elif overshoot_m > 0.0:
        pts.append(p)  # waypoint 0 where the start was drawn; the robot moves past it
        heads[0] = yaw
        d, side = rng.uniform(0.3, overshoot_m), rng.uniform(-0.2, 0.2)
        fwd, left = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
        start = np.clip(p + d * fwd + side * left, lo, hi)
        yaw = yaw + float(rng.uniform(-0.26, 0.26))
    while len(pts) < MAX_WAYPOINTS:
        for _try in range(8):
            seg = rng.uniform(*seg_range)
            q = p + seg * np.array([np.cos(heading), np.sin(heading)])
            if np.all(q >= lo) and np.all(q <= hi):
                break
            heading = heading + rng.uniform(-np.pi, np.pi)
        q = np.clip(q, lo, hi)
        pts.append(q)
        p = q
        heading = heading + rng.uniform(-turn, turn)
    return start, yaw, np.array(pts), heads


def _run_task(
    rng: np.random.Generator, leg_m: tuple[float, float], max_turn_rad: float
) -> tuple[np.ndarray, float, np.ndarray]:
    """Local start, yaw and ``MAX_WAYPOINTS`` waypoints of a plan's run along a tile: from x = 0.5 m, legs of
    ``leg_m`` m, each heading within ±``max_turn_rad`` of +x (mirrored where it would leave the tile's
    0.4 m margin, and turned less where the mirror leaves it too); the robot starts facing the first leg within
    ±15°."""
    lo, hi = 0.4, TILE_Y_M - 0.4
    start = np.array([0.5, rng.uniform(1.0, TILE_Y_M - 1.0)])
    p, pts, first = start, [], 0.0
    for k in range(MAX_WAYPOINTS):
        a, seg = rng.uniform(-max_turn_rad, max_turn_rad), rng.uniform(*leg_m)
        if not lo <= p[1] + seg * np.sin(a) <= hi:
            a = -a
        if not lo <= p[1] + seg * np.sin(a) <= hi:  # out on both sides (a long leg across): end it at the margin
            a = float(np.arcsin((np.clip(p[1] + seg * np.sin(a), lo, hi) - p[1]) / seg))
        first = a if k == 0 else first
        p = p + seg * np.array([np.cos(a), np.sin(a)])
        pts.append(p)
    return start, float(first + rng.uniform(-0.26, 0.26)), np.array(pts)


def level_param(kind: str, level: int, n_levels: int,
                overrides: tuple[tuple[str, float, float], ...] = ()) -> float:
    """Obstacle size (m) or turn range (rad) of ``kind`` at ``level``: ``LEVEL_RANGES[kind]``, or the range an entry
    (kind, lo, hi) of ``overrides`` gives it."""
    lo, hi = next(((a, b) for k, a, b in overrides if k == kind), LEVEL_RANGES[kind])
    return float(lo + (hi - lo) * level / max(n_levels - 1, 1))


def build_curriculum(cfg: TerrainConfig) -> CurriculumTerrain:
    """Draw every tile of the curriculum map (deterministic for ``cfg.seed``)."""
    if not set(cfg.oblique_kinds) <= OBLIQUE_KINDS:
        raise ValueError(f"oblique_kinds {sorted(set(cfg.oblique_kinds) - OBLIQUE_KINDS)} cannot run up obliquely "
                         f"(choose from {sorted(OBLIQUE_KINDS)})")
    capped = {k for k, _ in cfg.oblique_size_max}
    if not capped <= set(cfg.oblique_kinds):
        raise ValueError(f"oblique_size_max caps {sorted(capped - set(cfg.oblique_kinds))}, which do not run up "
                         f"obliquely (oblique_kinds: {sorted(cfg.oblique_kinds)})")
    if not 0.0 < cfg.pre_near_m[0] <= cfg.pre_near_m[1]:
        raise ValueError(f"pre_near_m must be 0 < low <= high (m before the obstacle), got {cfg.pre_near_m}")
    if not set(cfg.pre_waypoint_kinds) <= set(OBSTACLE_FRONT_M):
        raise ValueError(f"pre_waypoint_kinds {sorted(set(cfg.pre_waypoint_kinds) - set(OBSTACLE_FRONT_M))} have no "
                         f"run-up to put a waypoint before (choose from {sorted(OBSTACLE_FRONT_M)})")
    if not set(cfg.short_run_out_kinds) <= SHORT_RUN_OUT_KINDS:
        raise ValueError(f"short_run_out_kinds {sorted(set(cfg.short_run_out_kinds) - SHORT_RUN_OUT_KINDS)} have no "
                         f"riser with a waypoint past it (choose from {sorted(SHORT_RUN_OUT_KINDS)})")
    if not (0.0 <= cfg.climb_wall_prob <= 1.0 and 0.0 < cfg.climb_wall_face_m[0] <= cfg.climb_wall_face_m[1]
            and cfg.climb_wall_face_m[1] + cfg.climb_wall_clear_m[1] <= OBLIQUE_BAND_M[1]
            and 0.0 < cfg.climb_wall_clear_m[0] <= cfg.climb_wall_clear_m[1]):
        raise ValueError(f"climb_wall_*: need 0 <= prob <= 1, 0 < face and clearance ranges, and face + clearance "
                         f"within {OBLIQUE_BAND_M[1]} m of the tile's side (got prob {cfg.climb_wall_prob}, face "
                         f"{cfg.climb_wall_face_m}, clearance {cfg.climb_wall_clear_m})")
    if len({k for k, _, _ in cfg.level_ranges}) < len(cfg.level_ranges):
        raise ValueError(f"level_ranges names a kind twice: {cfg.level_ranges}")
    for k, lo, hi in cfg.level_ranges:
        if k not in LEVEL_RANGES or not 0.0 <= lo <= hi:
            raise ValueError(f"level_ranges entry ({k!r}, {lo}, {hi}) needs a kind of {list(KINDS)} and 0 <= lo <= hi")
    rng = np.random.default_rng(cfg.seed)
    nl, nc = cfg.n_levels, len(cfg.columns)
    can = MapCanvas(nc * TILE_X_M, nl * TILE_Y_M, RES_M)
    base = np.zeros_like(can.heights)
    top = MapCanvas(nc * TILE_X_M, nl * TILE_Y_M, RES_M)
    top.heights[:] = np.nan
    params = np.zeros((nl, nc))
    mirror = np.zeros((nl, nc), dtype=bool)
    hf = np.zeros((nl, nc), dtype=bool)
    extra = np.zeros((nl, nc))
    n_bands = max(cfg.columns.count("hurdle_var"), 1)  # hurdle thickness bands, one per hurdle_var column
    wall_rng = np.random.default_rng([cfg.seed, 1])  # walls beside climbs: a stream of their own
    wall_face = np.full((nl, nc), np.nan)
    for lv in range(nl):
        frac = lv / max(nl - 1, 1)
        for c, kind in enumerate(cfg.columns):
            p = level_param(kind, lv, nl, cfg.level_ranges)
            params[lv, c] = p
            x0, y0 = c * TILE_X_M, lv * TILE_Y_M
            mirror[lv, c] = bool(rng.random() < 0.5)
            if kind in REAL_KINDS:
                hf[lv, c] = True
                band = (cfg.columns[:c].count("hurdle_var") + lv) % n_bands
                extra[lv, c] = _draw_real_tile(base, top, kind, p, frac, lv, c, rng, thick_band=(band, n_bands))
                continue
            _draw_tile(can, kind, p, x0, y0, mirror[lv, c])
            if cfg.distractors and kind not in ("flat", "wall"):  # a wall tile's opening stays open
                _draw_distractors(can, lv, c, frac, rng)
            if kind == "block_up":
                u, length, face = wall_rng.random(), wall_rng.uniform(*cfg.climb_wall_len_m), wall_rng.uniform(
                    *cfg.climb_wall_face_m)
                if u < cfg.climb_wall_prob:
                    wall_face[lv, c] = TILE_Y_M - face if mirror[lv, c] else face
                    ya, yb = (y0 + TILE_Y_M - face, y0 + TILE_Y_M) if mirror[lv, c] else (y0, y0 + face)
                    can.rect(x0 + 3.0, x0 + 3.0 + length, ya, yb, p + WALL_HEIGHT_M)
    h = can.heights + base
    h = np.where(np.isnan(top.heights), h, np.maximum(h, np.nan_to_num(top.heights, nan=-9.0)))
    t = TerrainMap(h.astype(np.float32), RES_M, (0.0, 0.0), name="curriculum",
                   description=f"curriculum {nl} levels x {nc} columns: {','.join(cfg.columns)}")
    return CurriculumTerrain(cfg, t, tuple(cfg.columns), params, mirror, base, top.heights, hf, extra,
                             wall_face if cfg.climb_wall_prob > 0.0 else None)


def tile_slices(level: int, col: int, map_rows: int) -> tuple[slice, slice]:
    """(rows, cols) of tile (level, col) in a map grid of ``map_rows`` rows (image convention, row 0 = top)."""
    ny, nx = round(TILE_Y_M / RES_M), round(TILE_X_M / RES_M)
    r0 = map_rows - (level + 1) * ny
    return slice(r0, r0 + ny), slice(col * nx, (col + 1) * nx)


def _tile_xy(ny: int, nx: int) -> tuple[np.ndarray, np.ndarray]:
    """Local cell-centre x (nx,) and y (ny,) of a tile grid (row 0 = top = highest y)."""
    return (np.arange(nx) + 0.5) * RES_M, TILE_Y_M - (np.arange(ny) + 0.5) * RES_M


def rough_noise(amp: float, ny: int, nx: int, rng: np.random.Generator, cell: int = 2) -> np.ndarray:
    """Uniform ±``amp`` m noise on ``cell``×``cell`` map cells (0.1 m blocks at 0.05 m resolution), (ny, nx)."""
    if amp <= 0.0:
        return np.zeros((ny, nx), dtype=np.float32)
    c = rng.uniform(-amp, amp, size=(-(-ny // cell), -(-nx // cell)))
    return np.kron(c, np.ones((cell, cell)))[:ny, :nx].astype(np.float32)


def _stairs_x(tread: float) -> tuple[float, float]:
    """(landing start, end of the last step down) in local x of a stairs tile with ``tread``."""
    x_land = STAIR_X0_M + (STAIR_STEPS - 1) * tread
    return x_land, x_land + 0.6 + (STAIR_STEPS - 1) * tread


def _draw_real_tile(base: np.ndarray, top: MapCanvas, kind: str, p: float, frac: float, lv: int, c: int,
                    rng: np.random.Generator, thick_band: tuple[int, int] = (0, 1)) -> float:
    """Draw a real-ground tile into the base layer (hfield) and the top canvas (boxes); returns the tile's extra
    size (hurdle thickness, stair tread) or 0. ``thick_band`` (k, n): a hurdle's thickness is drawn from the k-th
    of n equal bands of ``HURDLE_THICK_M``."""
    rs, cs = tile_slices(lv, c, base.shape[0])
    ny, nx = rs.stop - rs.start, cs.stop - cs.start
    xl, yl = _tile_xy(ny, nx)
    x0, y0 = c * TILE_X_M, lv * TILE_Y_M
    extra = 0.0

    def stones(amp: float) -> None:
        for _ in range(N_STONES):
            s = rng.uniform(0.1, 0.25)
            sx, sy = rng.uniform(0.3, TILE_X_M - 0.5), rng.uniform(0.2, TILE_Y_M - 0.45)
            top.rect(x0 + sx, x0 + sx + s, y0 + sy, y0 + sy + s, float(rng.uniform(0.3, 1.0) * STONE_PER_AMP * amp))

    if kind == "rough":
        base[rs, cs] = rough_noise(p, ny, nx, rng)
        stones(p)
    elif kind == "slope":
        t = np.tan(p)
        a, b = 1.8, 1.8 + SLOPE_RAMP_M  # up ramp
        d = b + 0.6 + SLOPE_RAMP_M  # end of the down ramp
        z = np.clip(np.minimum(xl - a, d - xl), 0.0, SLOPE_RAMP_M) * t
        base[rs, cs] = np.broadcast_to(z[None, :], (ny, nx)).astype(np.float32)
    elif kind == "stairs":
        tread = STAIR_TREAD_M[0] + (STAIR_TREAD_M[1] - STAIR_TREAD_M[0]) * frac
        x_land, x_end = _stairs_x(tread)
        for k in range(STAIR_STEPS):  # nested boxes: step k spans up-edge k to down-edge k
            xa = STAIR_X0_M + k * tread
            xb = x_end - k * tread
            top.rect(x0 + xa, x0 + xb, y0, y0 + TILE_Y_M, float((k + 1) * p))
        extra = tread
    elif kind == "hurdle_var":
        base[rs, cs] = rough_noise(0.02 * frac, ny, nx, rng)
        k, n = thick_band
        lo, hi = HURDLE_THICK_M
        w = (hi - lo) / n
        th = float(rng.uniform(lo + k * w, lo + (k + 1) * w))
        top.rect(x0 + 3.0, x0 + 3.0 + th, y0, y0 + TILE_Y_M, p)
        extra = th
    elif kind == "rough_block":
        amp = 0.01 + 0.03 * frac
        base[rs, cs] = rough_noise(amp, ny, nx, rng)
        stones(amp)
        # the step from x = 3 m, with the stones past the riser standing on it (drawn over them, the stones cut
        # square pits down to the ground into its top: 78-107 of its 3600 cells on every tile, up to 293.9 M steps)
        tile_top = top.heights[rs, cs]
        on_step = xl >= 3.0
        tile_top[:, on_step] = p + np.nan_to_num(tile_top[:, on_step], nan=0.0)
    else:
        raise ValueError(f"unknown real-ground kind {kind!r}")
    return extra


def _draw_tile(can: MapCanvas, kind: str, p: float, x0: float, y0: float, mirror: bool) -> None:
    Y = TILE_Y_M
    if kind == "flat":
        return
    if kind == "block_up":
        can.rect(x0 + 3.0, x0 + TILE_X_M, y0, y0 + Y, p)
    elif kind == "block_down":
        can.rect(x0, x0 + 2.6, y0, y0 + Y, p)
    elif kind == "block":
        can.rect(x0 + 2.6, x0 + 3.8, y0, y0 + Y, p)
    elif kind == "gap":
        can.rect(x0 + 2.8, x0 + 2.8 + p, y0, y0 + Y, GAP_DEPTH_M)
    elif kind == "hurdle":
        can.rect(x0 + 3.0, x0 + 3.15, y0, y0 + Y, p)
    elif kind == "wall":
        if mirror:
            can.rect(x0 + 3.0, x0 + 3.2, y0 + 0.9, y0 + Y, p)
        else:
            can.rect(x0 + 3.0, x0 + 3.2, y0, y0 + 2.1, p)
    elif kind == "block_edge":
        can.rect(x0 + 2.6, x0 + 4.0, y0, y0 + Y / 2, p)
    elif kind == "gap_edge":
        can.rect(x0 + 2.8, x0 + 2.8 + p, y0, y0 + Y / 2, GAP_DEPTH_M)
    else:
        raise ValueError(f"unknown terrain kind {kind!r}")


def _draw_distractors(can: MapCanvas, lv: int, c: int, frac: float, rng: np.random.Generator) -> None:
    """Random blocks / gaps / walls in the bands y < 0.6 m and y > 2.4 m of tile (level ``lv``, column ``c``), beside
    the corridor. Blocks and walls stand on the tile as drawn before them (a step's top; the ground over a pit); gaps
    cut down to ``GAP_DEPTH_M``. (Drawn over a step with ``rect``, a block lower than it cut a pit into its top: stage
    V, 679 cells of the block_up tiles, up to 0.43 m deep on a 0.6 m step, before 297.6 M steps.)"""
    rs, cs = tile_slices(lv, c, can.heights.shape[0])
    tile = can.heights[rs, cs]  # a view: writes go to the map
    under = np.maximum(tile, 0.0)  # what a block stands on (a copy)
    xl, yl = _tile_xy(*tile.shape)
    for band in ((0.0, 0.6), (2.4, TILE_Y_M)):
        for _ in range(rng.integers(1, 3)):
            kind = rng.choice(["block", "gap", "wall"])
            xa = rng.uniform(1.8, 5.0)
            xb = xa + rng.uniform(0.2, 1.0)
            ya = rng.uniform(*band)
            yb = min(ya + rng.uniform(0.2, 0.6), band[1])
            z = {"block": rng.uniform(0.05, 0.1 + 0.4 * frac), "gap": GAP_DEPTH_M, "wall": WALL_HEIGHT_M}[kind]
            mask = ((yl >= ya) & (yl < yb))[:, None] & ((xl >= xa) & (xl < min(xb, TILE_X_M)))[None, :]
            tile[mask] = float(z) if kind == "gap" else under[mask] + float(z)
