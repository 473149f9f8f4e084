"""``collect --world courses``: cost-data tasks drawn from a planner-like roadmap on course-suite maps (issue 15).

The obstacle worlds (``worlds.py``) hold one obstacle per arena and flat reset legs; plans run over clutter,
stairs, ramps, rough ground and mixed obstacles, arrive at a waypoint from the edge before it, and place waypoints
where the planner samples them. Here a task (R, S, G) is two consecutive roadmap edges R → S → G:

- nodes are uniform samples of the planner's free space — standable (``semantics.standable``) and
  ``EDGE_CLEARANCE_M`` from obstacle edges (the edge tolerance of ``s3d_planner.core.sampling``, restated here:
  the trainer does not import the planner) — plus samples 0.4 m either side of obstacle edges, so that crossings
  exist;
- R → S and S → G are roadmap edges: ``MIN_EDGE_M``–``MAX_EDGE_M`` long and ``traversable`` under the spec, the
  turn at S at most ``MAX_TURN_RAD`` and G inside the patch at S along ψ = heading(R → S);
- R's 0.5 m drop disc (the ``COLLECT`` preset's start offset) stays clear of obstacle edges;
- ``cross_fraction`` of the tasks have an S → G that crosses something (any obstacle feature, or ground that is
  not flat along it), the rest are free.

So the robots arrive at S walking an edge of the terrain, not a flat alignment leg. The maps are read as data
from a folder of course JSON files (``bench/courses/generate.py --out DIR``, schema ``s3d.course/1``), one course
per layout in the folder's ``index.json`` order.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from s3d_shared.capability import CapabilitySpec
from s3d_shared.geometry import wrap_angle
from s3d_shared.rules import COLLECT, EDGE_CLEARANCE_M, MAX_EDGE_M, MAX_TURN_RAD, MIN_EDGE_M, in_patch
from s3d_shared.semantics import standable
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import dilate, segment_features, step_edges, traversable

from .waypoints import Tasks
from .worlds import Arena, World

COURSE_SCHEMA = "s3d.course/1"
CROSSING_OFFSET_M = 0.4
NODES_PER_M2 = 10.0
RESET_CLEARANCE_M = 0.25


def course_files(courses_dir: str | Path) -> list[Path]:
    """The course JSON files of a folder, in its ``index.json`` order (else sorted by name)."""
    d = Path(courses_dir)
    idx = d / "index.json"
    if idx.is_file():
        return [d / e["file"] for e in json.loads(idx.read_text())]
    return sorted(p for p in d.glob("*.json") if p.name != "index.json")


def course_world(courses_dir: str | Path, layout: int) -> World:
    """Course number ``layout`` of the folder as a one-arena ``World`` of kind ``courses``."""
    files = course_files(courses_dir)
    if not files:
        raise ValueError(f"no course JSON files under {courses_dir} (bench/courses/generate.py --out DIR)")
    obj = json.loads(files[layout % len(files)].read_text())
    if obj.get("schema") != COURSE_SCHEMA:
        raise ValueError(f"{files[layout % len(files)]}: not a course (schema {obj.get('schema')!r})")
    t = TerrainMap.from_json(obj["map"], name=obj.get("name", "")).with_unknown_as_walls()
    x0, x1, y0, y1 = t.extent
    return World("courses", layout, t, (Arena(0, x0, x1, y0, y1, "courses", 0.0, None, 0.0),))


def _edge_tolerance_m(terrain: TerrainMap, cap: CapabilitySpec) -> float:
    slope = np.tan(np.radians(max(cap.max_slope_up_deg, cap.max_slope_down_deg)))
    return float(max(cap.step_tolerance_m, 2.0 * cap.max_roughness_m + 2.0 * terrain.resolution * slope))


def _lookup(terrain: TerrainMap, mask: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    r, c = terrain.world_to_cell(x, y)
    rows, cols = mask.shape
    ok = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
    out = np.zeros(np.shape(x), bool)
    out[ok] = mask[r[ok], c[ok]]
    return out


def roadmap_nodes(terrain: TerrainMap, cap: CapabilitySpec, rng: np.random.Generator,
                  per_m2: float = NODES_PER_M2) -> tuple[np.ndarray, np.ndarray]:
    """((M, 2) free nodes, (H, W) mask of cells where R's drop disc is clear)."""
    edges = step_edges(terrain, _edge_tolerance_m(terrain, cap))
    stand = standable(terrain, cap)
    free = stand & ~dilate(edges, int(np.ceil(EDGE_CLEARANCE_M / terrain.resolution)))
    drop = stand & ~dilate(edges, int(np.ceil((COLLECT.start_offset_m + RESET_CLEARANCE_M) / terrain.resolution)))
    x0, x1, y0, y1 = terrain.extent
    n = int(per_m2 * (x1 - x0) * (y1 - y0))
    cand = np.column_stack([rng.uniform(x0, x1, 4 * n), rng.uniform(y0, y1, 4 * n)])
    uni = cand[_lookup(terrain, free, cand[:, 0], cand[:, 1])][:n]
    er, ec = np.nonzero(edges)
    cross = np.zeros((0, 2))
    if len(er):  # either side of obstacle-edge cells, along the height gradient
        pick = rng.integers(0, len(er), n // 5 + 1)
        gy, gx = np.gradient(terrain.heights)
        cx, cy = terrain.cell_centre(er[pick], ec[pick])
        gxx, gyy = gx[er[pick], ec[pick]], -gy[er[pick], ec[pick]]  # row 0 is the top: rows run along −y
        norm = np.hypot(gxx, gyy) + 1e-9
        side = rng.choice([-1.0, 1.0], len(pick))
        pts = np.column_stack([cx + side * CROSSING_OFFSET_M * gxx / norm, cy + side * CROSSING_OFFSET_M * gyy / norm])
        cross = pts[_lookup(terrain, free, pts[:, 0], pts[:, 1])]
    return np.concatenate([uni, cross]), drop


def roadmap_tasks(terrain: TerrainMap, cap: CapabilitySpec, n_tasks: int, seed: int = 0,
                  cross_fraction: float = 0.7, rounds: int = 30, batch: int = 4096) -> Tasks:
    """Up to ``n_tasks`` (R, S, G) tasks of consecutive roadmap edges (see the module docstring)."""
    rng = np.random.default_rng(seed)
    nodes, drop = roadmap_nodes(terrain, cap, rng)
    if len(nodes) < 3:
        return Tasks.concat([])
    want = {True: int(round(cross_fraction * n_tasks)), False: n_tasks - int(round(cross_fraction * n_tasks))}
    got: dict[bool, list[Tasks]] = {True: [], False: []}
    have = {True: 0, False: 0}
    drop_ok = _lookup(terrain, drop, nodes[:, 0], nodes[:, 1])
    seen: set[int] = set()  # (R, S, G) node triples already taken
    for _ in range(rounds):
        if have[True] >= want[True] and have[False] >= want[False]:
            break
        r, s, g = (rng.integers(0, len(nodes), batch) for _ in range(3))
        rs, sg = nodes[s] - nodes[r], nodes[g] - nodes[s]
        d_rs, d_sg = np.hypot(rs[:, 0], rs[:, 1]), np.hypot(sg[:, 0], sg[:, 1])
        psi = np.arctan2(rs[:, 1], rs[:, 0])
        delta = wrap_angle(np.arctan2(sg[:, 1], sg[:, 0]) - psi)
        ok = drop_ok[r] & (d_rs >= MIN_EDGE_M) & (d_rs <= MAX_EDGE_M) & (d_sg >= MIN_EDGE_M) & (d_sg <= MAX_EDGE_M)
        ok &= (np.abs(delta) <= MAX_TURN_RAD) & in_patch(d_sg * np.cos(delta), d_sg * np.sin(delta))
        idx = np.flatnonzero(ok)
        idx = idx[np.unique(r[idx] * len(nodes) ** 2 + s[idx] * len(nodes) + g[idx], return_index=True)[1]]
        idx = idx[~np.isin(r[idx] * len(nodes) ** 2 + s[idx] * len(nodes) + g[idx], list(seen))]
        if len(idx) == 0:
            continue
        f_rs = segment_features(terrain, nodes[r[idx], 0], nodes[r[idx], 1], nodes[s[idx], 0], nodes[s[idx], 1],
                                cap.gap_depth_m)
        f_sg = segment_features(terrain, nodes[s[idx], 0], nodes[s[idx], 1], nodes[g[idx], 0], nodes[g[idx], 1],
                                cap.gap_depth_m)
        keep = traversable(f_rs, cap) & traversable(f_sg, cap)
        crosses = (f_sg.as_array().max(axis=1) > 1e-6) | (f_sg.deviation_m > cap.step_tolerance_m)
        for flag in (True, False):
            need = want[flag] - have[flag]
            sel = idx[keep & (crosses == flag)][:max(need, 0)]
            if len(sel):
                got[flag].append(Tasks(np.zeros(len(sel), np.int64), nodes[r[sel]],
                                       np.column_stack([nodes[s[sel]], psi[sel]]), nodes[g[sel]],
                                       np.full(len(sel), flag)))
                have[flag] += len(sel)
                seen.update((r[sel] * len(nodes) ** 2 + s[sel] * len(nodes) + g[sel]).tolist())
    return Tasks.concat(got[True] + got[False])
