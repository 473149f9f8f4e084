"""``eval-policy``: measure the committed policy in the shared sim executor and write the capability report.

Cells (each run with ``trials`` robots through ``s3d_shared.executor.execute_plan``, starts jittered by up to
``START_OFFSET_M``): block up / block down heights, gap widths, hurdle heights on 6 × 3 m maps crossed along +x,
and turning angles on flat ground (a 1.5 m leg then a 1.5 m leg turned by the angle). Measured per cell: success
rate, mean energy (J) and time (s) over successful trials; for turns also the heading error at the waypoints
(|wrap(yaw − target heading)| when the waypoint was reached, without the ±5° rule) and the success rate WITH the
±5° rule (stage IV).

Real-ground cells (issue 11, ``REAL_SIZES``; ``--cells real``): slope up / down (deg; a 2 m ramp), stairs up /
down (riser m; 5 risers, 0.30 m treads), rough ground (amplitude m; uniform ±a on 0.1 m cells plus stones to
1.45·a, 8 m of waypoints with ±45° turns), hurdles of 0.1 and 0.2 m thickness (height m), friction (flat with a
90° turn; every geom's friction scaled), push recovery (m/s; a 5 m straight walk with two sideways kicks of that
speed, applied as a 20 ms horizontal gravity pulse on the executor's scene), and a step up of height m taken at
``OBLIQUE_DEG`` from square on, as plans on multi-level maps take a platform's edge. Plan-like cells
(``PLAN_LIKE_KINDS``): a step up with the next waypoint ``CLIMB_SHORT_RUN_OUT_M`` past the riser, a step up
reached walking through a waypoint ``CLIMB_RUNNING_RUN_UP_M`` before it, a step down crossed ``DOWN_OBLIQUE_DEG``
off square, terraces (``STEEP_RISERS`` steps up, and down) crossed ``STEEP_OBLIQUE_EVAL_DEG`` off square, a trench
crossed ``GAP_OBLIQUE_EVAL_DEG`` off square. Their limits
(``REAL_LIMITS``) are written into the report beside the old ones.

``models/capability.json`` keeps the four top-level keys the planner reads (``s3d_shared.capability``):
``max_climb_up_m``, ``max_climb_down_m``, ``max_gap_m``, ``max_hurdle_m`` = the largest tested size such that it and
every smaller tested size reach ``SUCCESS_THRESHOLD``; 0.0 when even the smallest does not. Plus the curves.
"""

from __future__ import annotations

import datetime as dt
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from s3d_shared.capability import models_dir
from s3d_shared.executor import ExecConfig, ExecEvent, StepInfo, execute_plan
from s3d_shared.maps import WALL_HEIGHT_M, MapCanvas
from s3d_shared.observation import quat_yaw, wrap_angle
from s3d_shared.policy import MLPPolicy
from s3d_shared.policy import policy_path as resolve_policy_path
from s3d_shared.rules import CAPABILITY, CLIMB_RUN_OUT_M, CLIMB_SHORT_RUN_OUT_M, HEADING_TOL_RAD
from s3d_shared.scene import build_scene
from s3d_shared.terrain import TerrainMap

SUCCESS_THRESHOLD = 0.8
GAP_DEPTH_M = -1.0

SIZES: dict[str, list[float]] = {
    "block_up": [0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6],
    "block_down": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
    "gap": [0.1, 0.2, 0.3, 0.4, 0.5, 0.7, 0.9],
    "hurdle": [0.05, 0.1, 0.2, 0.3, 0.4],
    "turn_deg": [0.0, 45.0, 90.0, 135.0],
}
HEADING_RULE_TURNS_DEG = [0.0, 90.0]
#: A curve stops after this many consecutive sizes below ``STOP_BELOW`` success (larger ones are not run).
STOP_AFTER = 2
STOP_BELOW = 0.05
#: Trials run together in one MuJoCo model (several batches make a cell).
BATCH = 50
QUICK_SIZES: dict[str, list[float]] = {
    "block_up": [0.1, 0.3],
    "block_down": [0.1],
    "gap": [0.2],
    "hurdle": [0.1],
    "turn_deg": [0.0, 90.0],
}
QUICK_HEADING_TURNS_DEG = [0.0]

#: real-ground cells (issue 11): grids extend past the targets until the curves drop. Slopes, thick and thin
#: hurdles and friction passed at the top of their first grids (35°, 0.4 m, μ 0.15: 0.975-1.00 for the 191.9 M
#: stage-5 policy, 200 trials), so they go on until a size fails
REAL_SIZES: dict[str, list[float]] = {
    "slope_up_deg": [10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0],
    "slope_down_deg": [10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0],
    "stairs_up_m": [0.05, 0.1, 0.15, 0.18, 0.2, 0.25],
    "stairs_down_m": [0.05, 0.1, 0.15, 0.18, 0.2, 0.25],
    "rough_m": [0.02, 0.04, 0.05, 0.06, 0.08, 0.1],
    "hurdle_t0.1_m": [0.1, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6],
    "hurdle_t0.2_m": [0.1, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6],
    "friction": [1.0, 0.6, 0.4, 0.3, 0.2, 0.15, 0.1, 0.05],  # run from easy to hard
    "push_mps": [0.5, 1.0, 1.5, 2.0, 2.5, 3.0],
    "climb_oblique_m": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
    # a step up with the next waypoint CLIMB_SHORT_RUN_OUT_M past the riser, where the course suite's multi-level
    # plans put it (the block_up cell puts it CLIMB_RUN_OUT_M past); the planner holds such climbs to its limit
    "climb_short_m": [0.3, 0.4, 0.5, 0.6, 0.7],
    # a step up reached walking, as every climb in a plan is (the service walks the robot to the start too): a
    # waypoint CLIMB_RUNNING_RUN_UP_M before the riser, arrived at from 1.5 m further back, the next one
    # CLIMB_RUN_OUT_M past it. The block_up cell starts standing 2 m before the riser
    "climb_running_m": [0.3, 0.4, 0.5, 0.6, 0.7],
    # a step down crossed DOWN_OBLIQUE_DEG off square (the planner holds every descent more than
    # traversal.OBLIQUE_TOL_DEG off square to it: square-on and 20–30° descents of 0.45 m succeed 0.95–1.00)
    "climb_down_oblique_m": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
    # STEEP_RISERS steps up STEEP_TREAD_M apart crossed STEEP_OBLIQUE_EVAL_DEG off square, as a plan crosses a DEM's
    # terraces diagonally (the planner holds every riser up crossed more than traversal.STEEP_OBLIQUE_DEG off square
    # to it; a lone riser does better: 0.15 m at 55° 0.93 in bench/climb_contexts.py, in this series 0.40)
    "climb_steep_m": [0.05, 0.08, 0.1, 0.12, 0.15, 0.2, 0.3],
    # the same terraces walked down (every riser down crossed more than traversal.STEEP_OBLIQUE_DEG off square)
    "climb_down_steep_m": [0.05, 0.1, 0.15, 0.2, 0.3],
    # a 1 m deep trench crossed GAP_OBLIQUE_EVAL_DEG off square (the planner holds every gap crossed more than
    # traversal.GAP_OBLIQUE_TOL_DEG off square to it: a 0.2 m trench at 35° succeeds 0.62, bench/climb_contexts.py)
    "gap_oblique_m": [0.1, 0.15, 0.2, 0.3, 0.4, 0.6],
}
#: plan-like cells (a plan's geometry rather than an isolated obstacle's)
PLAN_LIKE_KINDS = frozenset({"climb_short_m", "climb_running_m", "climb_down_oblique_m", "climb_steep_m",
                             "climb_down_steep_m", "gap_oblique_m", "climb_by_wall_m"})
#: a bench cell (``bench/policy_spot.py --set edges``, not in the capability grid), ``climb_by_wall_m``: the built-in
#: min_energy map's first climb, where the promoted 363.6 M policy fell 16 of 20 on the 191.9 M models' plan (trunk
#: contact): a block BY_WALL_BLOCK_M long in the opening of a 1 m wall, climbed BY_WALL_CLEAR_M from the wall's face,
#: reached walking through a waypoint CLIMB_TURN_RUN_UP_M before the riser with a CLIMB_TURN_DEG turn there, the next
#: waypoint BY_WALL_RUN_OUT_M past the riser, then down off the block's far side
CLIMB_TURN_RUN_UP_M = 1.9
CLIMB_TURN_DEG = 22.0
BY_WALL_BLOCK_M = 1.2
BY_WALL_CLEAR_M = 0.375
BY_WALL_RUN_OUT_M = 0.425
#: the running climb's last waypoint before the riser (m before it)
CLIMB_RUNNING_RUN_UP_M = 1.0
QUICK_REAL_SIZES: dict[str, list[float]] = {
    "slope_up_deg": [20.0], "stairs_up_m": [0.15], "rough_m": [0.05], "hurdle_t0.1_m": [0.3], "friction": [0.4],
    "push_mps": [0.5],
}
#: report key → (curve, sense): the largest size passing (every smaller one too); friction: the smallest passing
REAL_LIMITS: dict[str, str] = {
    "max_slope_up_deg": "slope_up_deg", "max_slope_down_deg": "slope_down_deg",
    "max_stair_riser_up_m": "stairs_up_m", "max_stair_riser_down_m": "stairs_down_m",
    "max_roughness_m": "rough_m", "max_hurdle_t0.1_m": "hurdle_t0.1_m", "max_hurdle_t0.2_m": "hurdle_t0.2_m",
    "min_friction": "friction", "max_push_mps": "push_mps", "max_climb_oblique_m": "climb_oblique_m",
    "max_climb_short_m": "climb_short_m", "max_climb_running_m": "climb_running_m",
    "max_climb_down_oblique_m": "climb_down_oblique_m", "max_climb_steep_m": "climb_steep_m",
    "max_climb_down_steep_m": "climb_down_steep_m", "max_gap_oblique_m": "gap_oblique_m",
}
STAIR_TREAD_M = 0.30
STAIR_RISERS = 5
SLOPE_RAMP_M = 2.0
PUSH_TIMES_S = (1.5, 3.5)
PUSH_PULSE_S = 0.02
#: the oblique climb's crossing angle from square on (deg)
OBLIQUE_DEG = 25.0
#: the oblique step down's crossing angle (deg): descents hold up to 30° off square and drop from 40°
#: (bench/climb_contexts.py)
DOWN_OBLIQUE_DEG = 40.0
#: the steep oblique climb's crossing angle (deg) and its terraces (the promoted policy: 0.12 m 0.945, 0.15 m 0.40 at
#: 55°; flights of 5 with 0.3 m treads, 0.15 m: 0.97 square on, 0.47 at 40°, 0.07 at 55°, bench/climb_contexts.py)
STEEP_OBLIQUE_EVAL_DEG = 55.0
STEEP_RISERS = 3
STEEP_TREAD_M = 0.6
#: the oblique gap's crossing angle (deg): trenches of 0.2-0.6 m hold 0.95-1.00 to 20° and drop at 35°
GAP_OBLIQUE_EVAL_DEG = 35.0


def crossing_line(deg: float, run_up_m: float, qs: Any) -> list[tuple[float, float]]:
    """Points on a straight line ``deg`` off square to a face at x = 3 m that starts ``run_up_m`` before the face at
    y = 1 m, at signed distances ``qs`` (m) along it from the face."""
    c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    return [(3.0 + q * c, 1.0 + (run_up_m + q) * s) for q in qs]


def _plan(pts: list[tuple[float, float]]) -> np.ndarray:
    p = np.asarray(pts, dtype=np.float64)
    d = np.diff(p, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.column_stack([p, np.concatenate([[h[0]], h])])


def real_cell_map_and_plan(kind: str, size: float, seed: int = 0) -> tuple[TerrainMap, np.ndarray]:
    """Map and plan of a real-ground cell (``REAL_SIZES`` kinds); crossings along +x at y = 1.5 m."""
    from .env.terrains import STONE_PER_AMP, rough_noise

    y = 1.5
    if kind in ("slope_up_deg", "slope_down_deg"):
        can = MapCanvas(7.0, 3.0)
        xc = (np.arange(can.heights.shape[1]) + 0.5) * can.res
        z = np.clip(xc - 2.0, 0.0, SLOPE_RAMP_M) * np.tan(np.deg2rad(size))
        if kind == "slope_down_deg":
            z = z[::-1]
        can.heights[:] = z[None, :]
        # up: ramp 2–4 m, then the top; down: start on the top, ramp 3–5 m, then flat
        pts = [(1.0, y), (4.5, y), (5.8, y)] if kind == "slope_up_deg" else [(1.0, y), (5.5, y), (6.4, y)]
    elif kind in ("stairs_up_m", "stairs_down_m"):
        can = MapCanvas(6.0, 3.0)
        for k in range(STAIR_RISERS):
            if kind == "stairs_up_m":
                can.rect(2.0 + k * STAIR_TREAD_M, 6.0, 0.0, 3.0, (k + 1) * size)
            else:
                can.rect(0.0, 2.0 + (STAIR_RISERS - 1 - k) * STAIR_TREAD_M, 0.0, 3.0, (k + 1) * size)
        top = 2.0 + (STAIR_RISERS - 1) * STAIR_TREAD_M
        pts = [(1.0, y), (top + 0.6, y), (5.4, y)]
    elif kind == "rough_m":
        can = MapCanvas(9.0, 8.0)
        rng = np.random.default_rng(seed)
        ny, nx = can.heights.shape
        can.heights[:] = rough_noise(size, ny, nx, rng)
        for _ in range(48):
            sz = rng.uniform(0.1, 0.25)
            sx, sy = rng.uniform(0.3, 8.5), rng.uniform(0.3, 7.5)
            cur = can.heights.copy()
            can.rect(sx, sx + sz, sy, sy + sz, float(rng.uniform(0.3, 1.0) * STONE_PER_AMP * size))
            can.heights[:] = np.maximum(cur, can.heights)
        pts = [(1.0, 3.0)]
        for hd in (0.0, 45.0, 0.0, -45.0, 0.0):  # 5 legs of 1.6 m = 8 m with four 45° turns
            a = np.deg2rad(hd)
            pts.append((pts[-1][0] + 1.6 * np.cos(a), pts[-1][1] + 1.6 * np.sin(a)))
    elif kind.startswith("hurdle_t"):
        th = float(kind.split("_t")[1].split("_")[0])
        can = MapCanvas(6.0, 3.0).rect(3.0, 3.0 + th, 0.0, 3.0, size)
        pts = [(1.0, y), (3.0 + th + 1.15, y), (5.4, y)]
    elif kind == "friction":
        return cell_map_and_plan("turn_deg", 90.0)
    elif kind == "push_mps":
        can = MapCanvas(7.0, 4.0)
        pts = [(1.0, 2.0), (3.5, 2.0), (6.0, 2.0)]
    elif kind == "climb_short_m":  # a step up at x = 3 m, the waypoint just past the riser as plans put it
        can = MapCanvas(6.0, 3.0).rect(3.0, 6.0, 0.0, 3.0, size)
        pts = [(1.0, y), (3.0 + CLIMB_SHORT_RUN_OUT_M, y), (5.4, y)]
    elif kind == "climb_running_m":  # a step up at x = 3 m reached walking through a waypoint before it
        can = MapCanvas(6.0, 3.0).rect(3.0, 6.0, 0.0, 3.0, size)
        w1 = 3.0 - CLIMB_RUNNING_RUN_UP_M
        pts = [(w1 - 1.5, y), (w1, y), (3.0 + CLIMB_RUN_OUT_M, y), (5.4, y)]
    elif kind == "climb_by_wall_m":
        return by_wall_map_and_plan(size)
    elif kind == "climb_oblique_m":  # a step up at x = 3 m across the map, run-up and on at OBLIQUE_DEG
        can = MapCanvas(6.0, 4.0).rect(3.0, 6.0, 0.0, 4.0, size)
        t = np.tan(np.deg2rad(OBLIQUE_DEG))
        pts = [(1.0, 1.0), (4.2, 1.0 + 3.2 * t), (5.4, 1.0 + 4.4 * t)]
    elif kind in ("climb_steep_m", "climb_down_steep_m"):  # terraces from x = 3 m crossed STEEP_OBLIQUE_EVAL_DEG
        can = MapCanvas(7.0, 8.0)  # off square, 2 m run-up; up, or down from the top
        for k in range(STEEP_RISERS):
            z = (k + 1) * size if kind == "climb_steep_m" else (STEEP_RISERS - 1 - k) * size
            can.rect(3.0 + k * STEEP_TREAD_M, 7.0, 0.0, 8.0, z)
        if kind == "climb_down_steep_m":
            can.heights[:, : int(round(3.0 / can.res))] = STEEP_RISERS * size
        last = (STEEP_RISERS - 1) * STEEP_TREAD_M / np.cos(np.deg2rad(STEEP_OBLIQUE_EVAL_DEG))  # first → last riser
        # from the start 2 m before the first riser to 1.2 m past the last in equal edges of at most 2 m (a plan's
        # are at most 2.5 m), then 2.4 m past it
        n = int(np.ceil((last + 3.2) / 2.0))
        pts = crossing_line(STEEP_OBLIQUE_EVAL_DEG, 2.0, [*np.linspace(-2.0, last + 1.2, n + 1), last + 2.4])
    elif kind == "gap_oblique_m":  # a trench from x = 3 m across the map, crossed GAP_OBLIQUE_EVAL_DEG off square
        can = MapCanvas(7.0, 6.0).rect(3.0, 3.0 + size, 0.0, 6.0, GAP_DEPTH_M)
        across = size / np.cos(np.deg2rad(GAP_OBLIQUE_EVAL_DEG))  # along the line, over the trench
        pts = crossing_line(GAP_OBLIQUE_EVAL_DEG, 2.0, (-2.0, across + 1.2, across + 2.4))
    elif kind == "climb_down_oblique_m":  # a step down at x = 3 m across the map, walked at DOWN_OBLIQUE_DEG
        can = MapCanvas(6.0, 5.5).rect(0.0, 3.0, 0.0, 5.5, size)
        t = np.tan(np.deg2rad(DOWN_OBLIQUE_DEG))
        pts = [(1.0, 1.0), (4.2, 1.0 + 3.2 * t), (5.4, 1.0 + 4.4 * t)]
    else:
        raise ValueError(kind)
    return can.build(f"eval_{kind}_{size:g}"), _plan(pts)


def by_wall_map_and_plan(size: float, clear_m: float = BY_WALL_CLEAR_M) -> tuple[TerrainMap, np.ndarray]:
    """The ``climb_by_wall_m`` cell: a ``size`` m block at x = 4-5.2 m in a 1 m wall's opening (the wall at
    y < 2 - ``clear_m``), climbed along y = 2 m, ``clear_m`` from the wall's face; map and plan (M, 3)."""
    yw = 2.0 - clear_m
    can = MapCanvas(7.5, 4.0).rect(4.0, 4.0 + BY_WALL_BLOCK_M, 0.0, yw, WALL_HEIGHT_M)
    can.rect(4.0, 4.0 + BY_WALL_BLOCK_M, yw, 4.0, size)
    w1, a = 4.0 - CLIMB_TURN_RUN_UP_M, np.deg2rad(CLIMB_TURN_DEG)
    pts = [(w1 - 1.5 * np.cos(a), 2.0 + 1.5 * np.sin(a)), (w1, 2.0), (4.0 + BY_WALL_RUN_OUT_M, 2.0),
           (4.0 + BY_WALL_BLOCK_M + 1.3, 2.3), (7.0, 2.5)]
    return can.build(f"eval_climb_by_wall_m_{size:g}_{clear_m:g}"), _plan(pts)


def cell_map_and_plan(kind: str, size: float) -> tuple[TerrainMap, np.ndarray]:
    """A 6 × 3 m map with one obstacle and the plan (M, 3) (x, y, heading) crossing it along +x."""
    can = MapCanvas(6.0, 3.0)
    y = 1.5
    if kind == "block_up":
        can.rect(3.0, 6.0, 0.0, 3.0, size)
        pts = [(1.0, y), (3.0 + CLIMB_RUN_OUT_M, y), (5.4, y)]
    elif kind == "block_down":
        can.rect(0.0, 2.6, 0.0, 3.0, size)
        pts = [(1.0, y), (3.8, y), (5.3, y)]
    elif kind == "gap":
        can.rect(2.8, 2.8 + size, 0.0, 3.0, GAP_DEPTH_M)
        pts = [(1.0, y), (min(2.8 + size + 0.8, 5.0), y), (5.6, y)]
    elif kind == "hurdle":
        can.rect(3.0, 3.15, 0.0, 3.0, size)
        pts = [(1.0, y), (4.3, y), (5.4, y)]
    elif kind == "turn_deg":
        can = MapCanvas(8.0, 8.0)
        a = np.deg2rad(size)
        p1 = (3.0, 4.0)
        pts = [(1.5, 4.0), p1, (p1[0] + 1.5 * np.cos(a), p1[1] + 1.5 * np.sin(a))]
    else:
        raise ValueError(kind)
    p = np.asarray(pts, dtype=np.float64)
    d = np.diff(p, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    heads = np.concatenate([[h[0]], h])
    return can.build(f"eval_{kind}_{size:g}"), np.column_stack([p, heads])


def run_cell(policy: Any, kind: str, size: float, trials: int, seed: int, require_heading: bool,
             cell: tuple[TerrainMap, np.ndarray] | None = None) -> dict[str, Any]:
    """One cell: success rate, energy/time means, and heading errors (rad) at reached waypoints. ``cell``: the map
    and plan to run instead of the cell's own (a variant of it, e.g. ``by_wall_map_and_plan`` at another clearance)."""
    real = kind in REAL_SIZES or kind in PLAN_LIKE_KINDS
    if cell is not None:
        tmap, plan = cell
    else:
        tmap, plan = real_cell_map_and_plan(kind, size, seed) if real else cell_map_and_plan(kind, size)
    scene_box: list[Any] = []
    pending: list[tuple[int, int]] = []
    head_err: list[float] = []

    def on_event(ev: ExecEvent) -> None:
        if ev.kind == "waypoint_reached" and ev.waypoint is not None:
            pending.append((ev.trial, ev.waypoint))

    def on_step(info: StepInfo) -> None:
        if kind == "push_mps" and scene_box:  # a sideways kick: horizontal gravity for one control step
            g = scene_box[0].model.opt.gravity
            on = any(t <= info.time_s < t + PUSH_PULSE_S - 1e-9 for t in PUSH_TIMES_S)
            g[1] = (size / PUSH_PULSE_S) if on else 0.0
        if pending:
            yaw = quat_yaw(info.qpos[:, 3:7])
            for tr, w in pending:
                head_err.append(float(abs(wrap_angle(yaw[tr] - plan[w, 2]))))
            pending.clear()

    t0 = time.time()
    trials_out = []
    done = 0
    b = 0
    while done < trials:
        k = min(BATCH, trials - done)
        cfg = ExecConfig.of(CAPABILITY, trials=k, seed=seed * 1000 + b, require_heading=require_heading)
        scene = build_scene(tmap, k, mode=cfg.terrain_mode)
        if kind == "friction":
            scene.model.geom_friction[:, 0] *= size
        scene_box[:] = [scene]
        res = execute_plan(scene, plan, policy, cfg, on_step=on_step, on_event=on_event)
        trials_out.extend(res.trials)
        done += k
        b += 1
    reasons: dict[str, int] = {}
    for tr in trials_out:
        if not tr.success:
            key = tr.fall_reason or tr.status
            reasons[key] = reasons.get(key, 0) + 1
    ok = [t for t in trials_out if t.success]
    return {
        "size": size,
        "trials": len(trials_out),
        "success_rate": len(ok) / max(len(trials_out), 1),
        "energy_j_mean": float(np.mean([t.energy_j for t in ok])) if ok else None,
        "time_s_mean": float(np.mean([t.time_s for t in ok])) if ok else None,
        "heading_error_deg_mean": float(np.rad2deg(np.mean(head_err))) if head_err else None,
        "heading_error_deg_p90": float(np.rad2deg(np.percentile(head_err, 90))) if head_err else None,
        "within_5deg_rate": float(np.mean(np.asarray(head_err) <= HEADING_TOL_RAD)) if head_err else None,
        "failures": reasons,
        "wall_s": round(time.time() - t0, 1),
    }


def max_passing(curve: list[dict[str, Any]], threshold: float = SUCCESS_THRESHOLD) -> float:
    """Largest size whose success (and that of every smaller size) is ≥ threshold; 0.0 if none."""
    best = 0.0
    for c in sorted(curve, key=lambda c: c["size"]):
        if c["success_rate"] >= threshold:
            best = float(c["size"])
        else:
            break
    return best


#: the PNG's real-ground panels: (x label, ((curve, legend), ...))
REAL_PANELS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("slope (deg)", (("slope_up_deg", "up"), ("slope_down_deg", "down"))),
    ("stair riser (m)", (("stairs_up_m", "up"), ("stairs_down_m", "down"))),
    ("roughness amplitude (m)", (("rough_m", "rough, 8 m with turns"),)),
    ("hurdle height (m)", (("hurdle_t0.1_m", "0.1 m thick"), ("hurdle_t0.2_m", "0.2 m thick"))),
    ("friction coefficient (hard to the right)", (("friction", "flat, 90° turn"),)),
    ("push (m/s)", (("push_mps", "sideways kicks"),)),
    ("climb height (m)", (("climb_oblique_m", f"{OBLIQUE_DEG:g}° off square"),
                          ("climb_short_m", f"waypoint {CLIMB_SHORT_RUN_OUT_M} m past"),
                          ("climb_running_m", "reached walking"),
                          ("climb_steep_m", f"{STEEP_RISERS} terraces {STEEP_OBLIQUE_EVAL_DEG:g}° off square"))),
    ("gap width (m)", (("gap_oblique_m", f"1 m deep trench, {GAP_OBLIQUE_EVAL_DEG:g}° off square"),)),
    ("step down height (m)", (("climb_down_oblique_m", f"{DOWN_OBLIQUE_DEG:g}° off square"),
                              ("climb_down_steep_m",
                               f"{STEEP_RISERS} terraces {STEEP_OBLIQUE_EVAL_DEG:g}° off square"))),
)


#: line styles of a real-ground panel's curves, in order (a panel has at most this many)
PANEL_MARKS = ("o-", "s--", "^-.", "v:")


def plot(report: dict[str, Any], path: Path) -> Path:
    """Success curves (the old cells, then the real-ground ones present in ``report``) and heading error as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = report["curves"]
    real = [p for p in REAL_PANELS if any(curves.get(k) for k, _ in p[1])]
    rows = 2 + (len(real) + 2) // 3
    fig, axes = plt.subplots(rows, 3, figsize=(13, 3.75 * rows), squeeze=False)
    titles = {"block_up": "block up height (m)", "block_down": "block down height (m)",
              "gap": "gap width (m)", "hurdle": "hurdle height (m)", "turn_deg": "turn angle (deg)"}
    for ax, (xlabel, series) in zip(axes.ravel()[6:], real, strict=False):
        for (kind, label), mark in zip(series, PANEL_MARKS, strict=False):
            c = curves.get(kind, [])
            ax.plot([p["size"] for p in c], [p["success_rate"] for p in c], mark, label=label)
        ax.axhline(SUCCESS_THRESHOLD, color="grey", lw=0.8, ls=":")
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("success rate")
        ax.legend(loc="lower left", fontsize=8)
        ax.grid(alpha=0.3)
        if xlabel.startswith("friction"):
            ax.invert_xaxis()
    for ax in axes.ravel()[6 + len(real):]:
        ax.axis("off")
    for ax, kind in zip(axes.ravel()[:5], ["block_up", "block_down", "gap", "hurdle", "turn_deg"], strict=True):
        c = curves.get(kind, [])
        xs = [p["size"] for p in c]
        ax.plot(xs, [p["success_rate"] for p in c], "o-", label="success")
        if kind == "turn_deg" and "turn_deg_heading_rule" in curves:
            ch = curves["turn_deg_heading_rule"]
            ax.plot([p["size"] for p in ch], [p["success_rate"] for p in ch], "s--", label="success with ±5° rule")
        ax.axhline(SUCCESS_THRESHOLD, color="grey", lw=0.8, ls=":")
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel(titles[kind])
        ax.set_ylabel("success rate")
        ax.legend(loc="lower left", fontsize=8)
        ax.grid(alpha=0.3)
    ax = axes.ravel()[5]
    c = curves.get("turn_deg", [])
    ax.plot([p["size"] for p in c], [p["heading_error_deg_mean"] or np.nan for p in c], "o-", label="mean")
    ax.plot([p["size"] for p in c], [p["heading_error_deg_p90"] or np.nan for p in c], "s--", label="p90")
    ax.axhline(5.0, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("turn angle (deg)")
    ax.set_ylabel("heading error at waypoints (deg)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.suptitle(f"Go1 policy capability ({report['policy'].get('stage_name', '')}, stage "
                 f"{report['policy'].get('stage')}, {report['trials_per_cell']} trials/cell)")
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.12 / rows))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def run_eval(
    trials: int = 200,
    policy_path: str | Path | None = None,
    out_path: str | Path | None = None,
    quick: bool = False,
    log=print,
    cells: str = "all",
    ray: str | None = None,
) -> dict[str, Any]:
    """Evaluate and write capability.json (+ capability.png beside it). Returns the report. ``cells``: ``old``
    (blocks, gaps, hurdles, turns), ``real`` (the real-ground cells only) or ``all``. ``ray``: a Ray address
    (``s3d_trainer.fanout``): each curve runs as one Ray task, with the same seeds, so the same cells."""
    if cells not in ("old", "real", "all"):
        raise ValueError("cells must be old, real or all")
    src = resolve_policy_path(policy_path)
    policy = MLPPolicy.load(src)
    out = Path(out_path) if out_path else models_dir() / "capability.json"
    sizes: dict[str, list[float]] = {}
    if cells in ("old", "all"):
        sizes.update(QUICK_SIZES if quick else SIZES)
    if cells in ("real", "all"):
        sizes.update(QUICK_REAL_SIZES if quick else REAL_SIZES)
    # every cell's seed, in the order of the sizes (a cell a curve stops before keeps its seed unused)
    tasks: list[tuple[str, list[tuple[float, int]], bool]] = []
    seed = 0
    for kind, vals in sizes.items():
        tasks.append((kind, [(v, seed + 1 + i) for i, v in enumerate(vals)], False))
        seed += len(vals)
    turns = [] if cells == "real" else QUICK_HEADING_TURNS_DEG if quick else HEADING_RULE_TURNS_DEG
    tasks.append(("turn_deg_heading_rule", [(v, seed + 1 + i) for i, v in enumerate(turns)], True))
    curves: dict[str, list[dict[str, Any]]] = {}
    t0 = time.time()
    if ray:
        from s3d_trainer.fanout import ray_map_unordered

        blob = src.read_bytes()  # the policy travels as its .npz bytes: no path on the workers, no pickle
        for kind, cells_done, lines in ray_map_unordered(_curve_task, [(blob, k, c, trials, h) for k, c, h in tasks],
                                                          ray):
            curves[kind] = cells_done
            for line in lines:
                log(line)
            if kind != "turn_deg_heading_rule":
                _write_partial(curves, policy, trials, quick, t0, out)
        curves = {k: curves[k] for k, _, _ in tasks}  # the report's order, not the finishing order
    else:
        for kind, pairs, heading in tasks:
            curves[kind] = []

            def on_cell(done: list[dict[str, Any]], kind: str = kind, heading: bool = heading) -> None:
                curves[kind] = done
                if not heading:
                    _write_partial(curves, policy, trials, quick, t0, out)

            _curve(policy, kind, pairs, trials, heading, log, t0, on_cell)
    report = _report(curves, policy, trials, quick, t0, complete=True)
    out.with_name(out.stem + ".partial.json").unlink(missing_ok=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    png = plot(report, out.with_suffix(".png")) if cells != "real" else None
    log(f"[eval] wrote {out} and {png}")
    if policy_path is None and cells != "real":
        _update_card(report, out)
    return report


def _curve(policy: Any, kind: str, pairs: list[tuple[float, int]], trials: int, heading_rule: bool, log,
           t0: float, on_cell=None) -> list[dict[str, Any]]:
    """One curve's cells in size order, each with its own seed; a capability curve stops after ``STOP_AFTER``
    sizes in a row below ``STOP_BELOW`` (the heading-rule turns always run every size). ``on_cell(cells so far)``
    after each cell (the partial report)."""
    out: list[dict[str, Any]] = []
    low = 0
    for v, seed in pairs:
        if low >= STOP_AFTER and not heading_rule:
            log(f"[eval] {kind} {v:g}: not run (curve stopped after {STOP_AFTER} sizes below {STOP_BELOW})")
            continue
        c = run_cell(policy, "turn_deg" if heading_rule else kind, v, trials, seed, require_heading=heading_rule)
        out.append(c)
        if on_cell is not None:
            on_cell(out)
        low = low + 1 if c["success_rate"] < STOP_BELOW else 0
        if heading_rule:
            log(f"[eval] turn {v:g} with ±5° rule: success {c['success_rate']:.2f}")
        else:
            log(f"[eval] {kind} {v:g}: success {c['success_rate']:.2f} energy {c['energy_j_mean']} "
                f"time {c['time_s_mean']} ({c['wall_s']} s) {time.time() - t0:.0f} s total")
    return out


def _curve_task(args: tuple[bytes, str, list[tuple[float, int]], int, bool]) -> tuple[str, list, list[str]]:
    """A Ray task: one curve (``_curve``) with the policy given as its .npz bytes; returns (kind, cells, log)."""
    import io

    blob, kind, pairs, trials, heading_rule = args
    lines: list[str] = []
    t0 = time.time()
    return kind, _curve(MLPPolicy.load(io.BytesIO(blob)), kind, pairs, trials, heading_rule, lines.append, t0), lines


def _report(curves: dict[str, list[dict[str, Any]]], policy: Any, trials: int, quick: bool, t0: float,
            complete: bool) -> dict[str, Any]:
    """The capability report from the curves measured so far (``complete`` False while eval is running)."""
    curves.setdefault("turn_deg", [])
    for k in ("block_up", "block_down", "gap", "hurdle"):
        curves.setdefault(k, [])
    flat = curves["turn_deg"][0] if curves["turn_deg"] and curves["turn_deg"][0]["size"] == 0.0 else None
    report = {
        "max_climb_up_m": max_passing(curves["block_up"]),
        "max_climb_down_m": max_passing(curves["block_down"]),
        "max_gap_m": max_passing(curves["gap"]),
        "max_hurdle_m": max_passing(curves["hurdle"]),
        "provisional": False,
        "source": "python -m s3d_trainer eval-policy" + (" --quick" if quick else "") + f" --trials {trials}",
        "success_threshold": SUCCESS_THRESHOLD,
        "trials_per_cell": trials,
        "flat_success_rate": flat["success_rate"] if flat else None,
        "heading_within_5deg_rate_flat": flat["within_5deg_rate"] if flat else None,
        "curves": curves,
        "policy": {**{k: policy.meta.get(k) for k in ("stage", "stage_name", "iterations", "total_steps",
                                                       "exported_utc", "obs_version")},
                   **{k: policy.meta[k] for k in ("run_id", "averaged_from") if k in policy.meta}},
        "executor": {"rules": "capability", "start_offset_m": CAPABILITY.start_offset_m,
                     "approach": CAPABILITY.approach, "gap_depth_m": -GAP_DEPTH_M,
                     "edge_timeout_base_s": CAPABILITY.edge_timeout_base_s,
                     "edge_timeout_per_m_s": CAPABILITY.edge_timeout_per_m_s,
                     "curve_stop": f"after {STOP_AFTER} consecutive sizes below {STOP_BELOW} success"},
        "created_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "wall_s": round(time.time() - t0, 1),
    }
    real = {}
    for key, kind in REAL_LIMITS.items():
        if curves.get(kind):
            real[key] = (min_passing_desc(curves[kind]) if key.startswith("min_") else max_passing(curves[kind]))
    if real:
        report["real_ground"] = real
        report["real_ground_cells"] = {
            "stairs": f"{STAIR_RISERS} risers, {STAIR_TREAD_M} m treads", "slope": f"{SLOPE_RAMP_M} m ramp",
            "rough": "uniform ±a on 0.1 m cells + 48 stones to 1.45·a on 9 × 8 m, 8 m of waypoints, 45° turns",
            "friction": "flat, 1.5 m + 1.5 m turned 90°; every geom's friction × value",
            "push": f"5 m straight, sideways kicks at {PUSH_TIMES_S} s ({PUSH_PULSE_S} s gravity pulse)",
            "climb_short": f"a step up, the next waypoint {CLIMB_SHORT_RUN_OUT_M} m past the riser",
            "climb_running": f"a step up reached walking: waypoints 1.5 m apart, the last {CLIMB_RUNNING_RUN_UP_M} m "
                             f"before the riser, the next {CLIMB_RUN_OUT_M} m past it",
            "climb_down_oblique": f"a step down crossed {DOWN_OBLIQUE_DEG:g}° off square",
            "climb_steep": f"{STEEP_RISERS} steps up {STEEP_TREAD_M} m apart crossed {STEEP_OBLIQUE_EVAL_DEG:g}° "
                           f"off square, 2 m run-up, waypoints 1.2 and 2.4 m past the last",
            "climb_down_steep": "the same terraces walked down",
            "gap_oblique": f"a 1 m deep trench crossed {GAP_OBLIQUE_EVAL_DEG:g}° off square, 2 m run-up, waypoints "
                           f"1.2 and 2.4 m past it"}
    report["complete"] = complete
    return report


def min_passing_desc(curve: list[dict[str, Any]], threshold: float = SUCCESS_THRESHOLD) -> float | None:
    """Smallest value (e.g. friction) whose success, and that of every larger tested value, is ≥ threshold."""
    best = None
    for c in sorted(curve, key=lambda c: -c["size"]):
        if c["success_rate"] >= threshold:
            best = float(c["size"])
        else:
            break
    return best


def _write_partial(curves, policy, trials, quick, t0, out: Path) -> None:
    rep = _report({k: list(v) for k, v in curves.items()}, policy, trials, quick, t0, complete=False)
    p = out.with_name(out.stem + ".partial.json")  # the planner reads only the complete file
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(rep, indent=2) + "\n")


def _update_card(report: dict[str, Any], cap_path: Path) -> None:
    """Copy the headline numbers into models/policy/card.json (the card says what the policy can do, measured)."""
    card_p = models_dir() / "policy" / "card.json"
    if not card_p.is_file():
        return
    card = json.loads(card_p.read_text())
    turns = {c["size"]: c["success_rate"] for c in report["curves"].get("turn_deg", [])}
    rule = {c["size"]: c["success_rate"] for c in report["curves"].get("turn_deg_heading_rule", [])}
    card["evaluation"] = {
        "report": str(cap_path.name),
        "command": report["source"],
        "created_utc": report["created_utc"],
        "trials_per_cell": report["trials_per_cell"],
        "policy_stage": report["policy"].get("stage"),
        "flat_success_rate": report["flat_success_rate"],
        "turn_success_rate_by_deg": turns,
        "turn_success_rate_with_5deg_rule_by_deg": rule,
        "heading_within_5deg_rate_flat": report["heading_within_5deg_rate_flat"],
        "max_climb_up_m": report["max_climb_up_m"],
        "max_climb_down_m": report["max_climb_down_m"],
        "max_gap_m": report["max_gap_m"],
        "max_hurdle_m": report["max_hurdle_m"],
        "success_threshold": report["success_threshold"],
    }
    card_p.write_text(json.dumps(card, indent=2, sort_keys=True) + "\n")
