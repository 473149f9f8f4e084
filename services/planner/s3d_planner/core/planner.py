"""The planning pipeline: sample → roadmap (node generation) → lazy batched cost evaluation inside A* → plan.

Cost evaluation design: costs are computed lazily, only for the successors of states A* expands. The learned
model is factored (``PredictedCostModel.encode`` / ``transition_costs``): the CNN runs once per patch context,
a (node, quantised heading) pair, in batches of up to ``ENCODE_BATCH`` contexts (the popped state's plus the
not-yet-encoded contexts of pushed states with the lowest f, the ones A* will expand next), and the small
per-transition MLP runs in numpy for each expansion's successors. ``heading_bins = 0`` uses each state's exact
heading (the exact reference).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from s3d_planner.core.roadmap import Roadmap, RoadmapTooLarge, build_roadmap
from s3d_planner.core.sampling import free_mask, sample_nodes
from s3d_planner.core.search import NoPath, SearchResult, SearchTimeout, astar, backward_dijkstra
from s3d_shared.capability import CapabilitySpec
from s3d_shared.costs.base import OUTPUTS, EdgeCostModel, edge_features
from s3d_shared.geometry import wrap_angle
from s3d_shared.patch import extract_patches
from s3d_shared.semantics import why_not_standable
from s3d_shared.terrain import TerrainMap

ENCODE_BATCH = 384
OBJECTIVE_OUTPUT = {"energy": "energy_j", "time": "time_s", "success": "success_p"}
#: The context a model that ``needs_patches`` is False gets: one empty row, shared by every transition.
NO_CONTEXT = np.zeros((1, 0), np.float32)


class PlanError(Exception):
    """A request that cannot be planned; ``code`` is the stable problem code."""

    def __init__(self, code: str, detail: str, status: int = 422) -> None:
        super().__init__(detail)
        self.code, self.detail, self.status = code, detail, status


@dataclass(frozen=True)
class PlanQuery:
    start: tuple[float, float, float]
    goal: tuple[float, float]
    goal_heading: float | None = None
    objective: str = "energy"
    success_threshold: float | None = None
    planner: str = "s3d"
    heuristic_weight: float = 1.0
    samples: int = 1000
    seed: int = 0
    heading_bins: int = 32
    time_budget_s: float = 30.0
    #: what unknown map cells mean: "avoid" (walls: never stood on or crossed) or "traversable" (filled heights)
    unknown: str = "avoid"


@dataclass
class PlanResult:
    """Waypoints (x, y, heading) from start to goal, per-edge predicted costs and the thesis's stats columns."""

    waypoints: list[tuple[float, float, float]]
    energy_j: list[float]
    time_s: list[float]
    success_p: list[float]
    objective_cost: float
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def totals(self) -> dict[str, float]:
        return {"energy_j": float(sum(self.energy_j)), "time_s": float(sum(self.time_s)),
                "success_p": float(np.prod(self.success_p)) if self.success_p else 1.0}


def check_endpoint(terrain: TerrainMap, cap: CapabilitySpec, x: float, y: float, which: str) -> None:
    """Raise ``PlanError`` (``{which}_outside_map`` / ``{which}_occupied``) for a bad start or goal."""
    if not bool(terrain.contains(x, y)):
        raise PlanError(f"{which}_outside_map", f"{which} ({x:.3f}, {y:.3f}) lies outside the map extent "
                        f"{tuple(round(v, 3) for v in terrain.extent)}")
    why = why_not_standable(terrain, cap, x, y)  # the standable mask's tests, plus pits and ledges
    if why:
        raise PlanError(f"{which}_occupied", f"{which} ({x:.3f}, {y:.3f}) is not standable: {why}")


class _CostEvaluator:
    """Lazily evaluates the objective cost of candidate transitions (see the module docstring).

    Patch contexts are keyed by (node, heading bin) — or by state with ``heading_bins = 0`` — in flat arrays:
    ``row[key]`` (−1 until encoded) and ``pending_f[key]``, the lowest f of a pushed state with that key.
    """

    def __init__(self, terrain: TerrainMap, rm: Roadmap, model: EdgeCostModel, objective: str, threshold: float | None,
                 heading_bins: int, start: int, start_heading: float) -> None:
        self.terrain, self.rm, self.model = terrain, rm, model
        self.out = OBJECTIVE_OUTPUT[objective]
        self.threshold = threshold
        self.which = tuple(sorted({self.out} | ({"success_p"} if threshold is not None else set())))
        self.start_state, self.start_heading = rm.n_edges, start_heading
        if heading_bins > 0:
            ebin = np.floor((rm.heading + np.pi) / (2 * np.pi) * heading_bins + 0.5).astype(np.int64) % heading_bins
            sbin = int(np.floor((start_heading + np.pi) / (2 * np.pi) * heading_bins + 0.5)) % heading_bins
            self.edge_key = np.append(rm.dst * heading_bins + ebin, start * heading_bins + sbin)
            n_keys = rm.n_nodes * heading_bins
            keys = np.arange(n_keys)
            self.key_node = keys // heading_bins
            self.key_heading = -np.pi + (keys % heading_bins) * (2 * np.pi / heading_bins)
        else:
            n_keys = rm.n_edges + 1
            self.edge_key = np.arange(n_keys)
            self.key_node = np.append(rm.dst, start)
            self.key_heading = np.append(rm.heading, start_heading)
        self.row = np.full(n_keys, -1, np.int64)
        self.pending_f = np.full(n_keys, np.inf)
        self.ctx = np.zeros((0, 0), np.float32)
        self.n_ctx = 0
        self.encode_s = 0.0

    def _encode(self, keys: np.ndarray) -> None:
        t0 = time.perf_counter()
        nodes = self.key_node[keys]
        patches = extract_patches(self.terrain, self.rm.xy[nodes, 0], self.rm.xy[nodes, 1], self.key_heading[keys])
        new = self.model.encode(patches, self.which)
        need = self.n_ctx + len(keys)
        if need > len(self.ctx):
            grown = np.zeros((max(need, 2 * len(self.ctx), 1024), new.shape[1]), np.float32)
            if self.n_ctx:
                grown[:self.n_ctx] = self.ctx[:self.n_ctx]
            self.ctx = grown
        self.ctx[self.n_ctx:need] = new
        self.row[keys] = np.arange(self.n_ctx, need)
        self.pending_f[keys] = np.inf
        self.n_ctx = need
        self.encode_s += time.perf_counter() - t0

    def contexts(self, states: np.ndarray) -> np.ndarray:
        """(n, C) patch contexts of the robot poses of ``states`` (encoding a batch for any that are missing)."""
        if not self.model.needs_patches:
            return NO_CONTEXT
        keys = self.edge_key[states]
        missing = np.unique(keys[self.row[keys] < 0])
        if len(missing):
            self.pending_f[missing] = np.inf
            cand = np.flatnonzero(np.isfinite(self.pending_f))
            take = min(len(cand), max(0, ENCODE_BATCH - len(missing)))
            if take < len(cand):
                cand = cand[np.argpartition(self.pending_f[cand], take - 1)[:take]] if take > 0 else cand[:0]
            self._encode(np.concatenate([missing, cand]).astype(np.int64))
        return self.ctx[self.row[keys]]

    def on_push(self, states: np.ndarray, f: np.ndarray) -> None:
        """Remember the lowest f per not-yet-encoded context so the next encoding batch takes the likeliest."""
        if self.model.needs_patches:
            keys = self.edge_key[states]
            fresh = self.row[keys] < 0
            np.minimum.at(self.pending_f, keys[fresh], f[fresh])

    def report(self, states: list[int]) -> dict[str, list[float]]:
        """All three predicted costs of a path's transitions (patches re-encoded with every net)."""
        rm = self.rm
        if len(states) < 2:
            return {k: [] for k in OUTPUTS}
        prev = np.array(states[:-1])
        nxt = np.array(states[1:])
        prev_heading = np.where(prev == self.start_state, self.start_heading,
                                rm.heading[np.minimum(prev, rm.n_edges - 1)])
        delta = wrap_angle(rm.heading[nxt] - prev_heading)
        feats = edge_features(rm.length[nxt], delta)
        if self.model.needs_patches:
            keys = self.edge_key[prev]
            nodes = self.key_node[keys]
            patches = extract_patches(self.terrain, rm.xy[nodes, 0], rm.xy[nodes, 1], self.key_heading[keys])
            ctx = self.model.encode(patches, OUTPUTS)
        else:
            ctx = NO_CONTEXT
        o = self.model.transition_costs(ctx, feats, rm.obstacles[nxt], OUTPUTS)
        return {k: [float(v) for v in o[k]] for k in OUTPUTS}

    def __call__(self, states: np.ndarray, es: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The search's ``Evaluator``: (objective cost (n,), kept by the success threshold (n,)) of the transitions
        leaving ``states`` (n,) along edges ``es`` (n,) with turns ``delta`` (n,) rad."""
        feats = edge_features(self.rm.length[es], delta)
        o = self.model.transition_costs(self.contexts(states), feats, self.rm.obstacles[es], self.which)
        keep = np.ones(len(es), bool)
        if self.threshold is not None:
            keep = o["success_p"] >= self.threshold
        cost = -np.log(o["success_p"]) if self.out == "success_p" else o[self.out]
        return cost, keep


def plan(terrain: TerrainMap, cap: CapabilitySpec, model: EdgeCostModel, q: PlanQuery) -> PlanResult:
    """Plan from ``q.start`` to ``q.goal``; raises ``PlanError`` with a stable code on failure.

    The phases, timed as the thesis's columns: check the query, sample, node generation (roadmap and heuristic),
    the search with lazy cost evaluation, and the report of the chosen path's predicted costs.
    """
    t_begin = time.perf_counter()
    deadline = t_begin + q.time_budget_s
    unknown_cells = terrain.unknown_cells
    terrain = planning_terrain(terrain, q.unknown)
    check_query(terrain, cap, q)

    t0 = time.perf_counter()
    samples, n_cross = sample_nodes(terrain, cap, q.samples, q.seed)
    t_sampling = time.perf_counter() - t0

    t0 = time.perf_counter()
    rm, start, goal = _roadmap(terrain, cap, q, samples)
    lb = objective_lower_bound(model, q.objective)
    h = backward_dijkstra(rm, goal, lb)
    t_nodegen = time.perf_counter() - t0
    if time.perf_counter() > deadline:
        raise PlanError("timeout", f"node generation exceeded the time budget of {q.time_budget_s:.1f} s", status=504)
    if not np.isfinite(h[start]):
        raise PlanError("no_valid_path", "the goal is not connected to the start on the roadmap "
                        "(walls, untraversable obstacles, or too few samples)")

    sh = float(wrap_angle(q.start[2]))
    evaluator = _CostEvaluator(terrain, rm, model, q.objective, q.success_threshold, q.heading_bins, start, sh)
    t0 = time.perf_counter()
    res = _search(rm, start, sh, goal, h, lb, evaluator, q, deadline)
    t_search_total = time.perf_counter() - t0

    # report all three predicted costs of the chosen transitions
    waypoints = [(float(q.start[0]), float(q.start[1]), sh)] + [
        (float(rm.xy[rm.dst[e], 0]), float(rm.xy[rm.dst[e], 1]), float(rm.heading[e])) for e in res.states[1:]]
    costs = evaluator.report([rm.n_edges] + res.states[1:])
    cost_eval = res.stats.cost_eval_s
    stats = {
        "sampling_s": t_sampling,
        "node_generation_s": t_nodegen,
        "cost_evaluation_s": cost_eval,
        "search_s": t_search_total - cost_eval,
        "total_s": time.perf_counter() - t_begin,
        **_counts(terrain, cap, rm, res, evaluator, n_cross, q.heading_bins),
        "unknown_cells": unknown_cells,
    }
    return PlanResult(waypoints=waypoints, energy_j=costs["energy_j"], time_s=costs["time_s"],
                      success_p=costs["success_p"], objective_cost=res.total_cost, stats=stats)


def planning_terrain(terrain: TerrainMap, unknown: str) -> TerrainMap:
    """The map the planner plans on: unknown cells as walls (``avoid``) or as their filled heights
    (``traversable``); the map itself when every cell is known."""
    if unknown not in ("avoid", "traversable"):
        raise PlanError("validation_error", f"unknown must be 'avoid' or 'traversable', got {unknown!r}")
    if terrain.unknown is None:
        return terrain
    return terrain.with_unknown_as_walls() if unknown == "avoid" else terrain.with_unknown_known()


def check_query(terrain: TerrainMap, cap: CapabilitySpec, q: PlanQuery) -> None:
    """Raise ``PlanError`` for a start or goal off the map or occupied, or a start that is the goal."""
    sx, sy, _ = q.start
    gx, gy = q.goal
    check_endpoint(terrain, cap, sx, sy, "start")
    check_endpoint(terrain, cap, gx, gy, "goal")
    if np.hypot(gx - sx, gy - sy) < 1e-6:
        raise PlanError("start_is_goal", "start and goal coincide")


def _roadmap(terrain: TerrainMap, cap: CapabilitySpec, q: PlanQuery, samples: np.ndarray) -> tuple[Roadmap, int, int]:
    """The roadmap over ``samples`` plus the start and goal nodes (the last two): (roadmap, start, goal)."""
    xy = np.concatenate([samples, [[q.start[0], q.start[1]], [q.goal[0], q.goal[1]]]])
    try:
        rm = build_roadmap(terrain, xy, cap, baseline=(q.planner == "obstacle_avoidance"))
    except RoadmapTooLarge as exc:
        raise PlanError("roadmap_too_large", f"{exc}: use fewer samples for this map") from None
    return rm, len(xy) - 2, len(xy) - 1


def objective_lower_bound(model: EdgeCostModel, objective: str) -> float:
    """The model's lower bound of the objective cost per metre (J/m, s/m; 0 for −log success)."""
    return {"energy": model.lb_energy_per_m, "time": model.lb_time_per_m, "success": 0.0}[objective]


def _search(rm: Roadmap, start: int, start_heading: float, goal: int, h: np.ndarray, lb: float,
            evaluator: _CostEvaluator, q: PlanQuery, deadline: float) -> SearchResult:
    """``astar`` for ``q`` with its errors as ``PlanError`` (timeout 504, no_valid_path 422)."""
    try:
        return astar(rm, start, start_heading, goal, h, q.heuristic_weight, evaluator, goal_heading=q.goal_heading,
                     deadline=deadline, on_push=evaluator.on_push, lb_per_m=lb)
    except SearchTimeout:
        raise PlanError("timeout", f"planning exceeded its time budget of {q.time_budget_s:.1f} s",
                        status=504) from None
    except NoPath:
        raise PlanError("no_valid_path", "no sequence of allowed transitions reaches the goal "
                        "(turn, patch, traversability or success-threshold limits)") from None


def _counts(terrain: TerrainMap, cap: CapabilitySpec, rm: Roadmap, res: SearchResult, evaluator: _CostEvaluator,
            n_cross: int, heading_bins: int) -> dict[str, Any]:
    """The stats besides the phase timings: encoding time, graph sizes and the search's work."""
    return {
        "patch_encoding_s": evaluator.encode_s,
        "nodes": rm.n_nodes,
        "crossing_samples": n_cross,
        "edges": rm.n_edges,
        "states": rm.n_edges + 1,
        "expansions": res.stats.expansions,
        "transitions_evaluated": res.stats.transitions,
        "patches_encoded": evaluator.n_ctx,
        "heading_bins": heading_bins,
        "free_fraction": float(free_mask(terrain, cap).mean()),
    }
