"""The planning pipeline: sample → roadmap (node generation) → lazy batched cost evaluation inside A* → plan.

Every plan goes through a ``MapCache`` (``core.cache``): a stored map's own, or a fresh one for a map planned
once, so a cold and a warm plan run the same code and return the same plan. The samples' roadmap is built (or
taken from the cache) without the query's start and goal, which are then inserted; the heuristic is a compiled
backward Dijkstra; the search is ``search.astar`` (compiled expansion loop) with ``evaluate.CostEvaluator``
(lazy batched CNN contexts and MLP transition costs, see there). The deadline (the request's time budget, less
its queue wait) and a cancel event are checked after sampling, between roadmap feature chunks, before each
encoding batch and each evaluation, and between search steps.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from s3d_planner.core.cache import MapCache, RoadmapEntry, inserted_edges, model_fingerprint, roadmap_key
from s3d_planner.core.diagnose import why_no_path
from s3d_planner.core.evaluate import CostEvaluator
from s3d_planner.core.roadmap import Roadmap, RoadmapTooLarge, insert_nodes
from s3d_planner.core.sampling import free_mask, sample_nodes
from s3d_planner.core.search import NoPath, SearchCancelled, SearchResult, SearchTimeout, TransitionTable, astar
from s3d_shared.capability import CapabilitySpec
from s3d_shared.costs.base import EdgeCostModel
from s3d_shared.geometry import wrap_angle
from s3d_shared.semantics import why_not_standable
from s3d_shared.terrain import TerrainMap

#: Open states whose missing transitions a small evaluation of the search adds (``search.astar``'s ``lookahead``;
#: measured by hand, interleaved: 4 % less CPU for the 50 m replans, within noise at 10 m, where evaluations are
#: large; unconditionally it cost the 10 m replans 6 %).
LOOKAHEAD = 16

#: The search step of ``plan``: (roadmap, start, start heading, goal, h, lb, evaluator, query, deadline, table,
#: cancel) -> ``SearchResult``, raising ``PlanError``; ``_search`` (A*) unless ``plan`` is given another.
SearchFn = Callable[..., SearchResult]


class PlanError(Exception):
    """A request that cannot be planned; ``code`` is the stable problem code, ``extra`` further members of the
    problem document."""

    def __init__(self, code: str, detail: str, status: int = 422, extra: dict[str, Any] | None = None) -> None:
        super().__init__(detail)
        self.code, self.detail, self.status, self.extra = code, detail, status, dict(extra or {})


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
    #: chance constraint: the least-objective plan whose predicted success is at least this (``core/chance.py``)
    min_success: float | None = None
    #: the plan-level calibration min_success applies to: (a, b) of P(plan) = σ(a + b·logit Π p), b > 0
    #: (``PlanCalibration.product_map``); None: min_success applies to Π p itself
    success_map: tuple[float, float] | None = None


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


def plan(terrain: TerrainMap, cap: CapabilitySpec, model: EdgeCostModel, q: PlanQuery,
         cache: MapCache | None = None, deadline: float | None = None,
         cancel: threading.Event | None = None, search: SearchFn | None = None) -> PlanResult:
    """Plan from ``q.start`` to ``q.goal``; raises ``PlanError`` with a stable code on failure.

    ``cache``: the map's caches (default: a fresh one, i.e. a cold plan). ``deadline``: an absolute
    ``time.perf_counter()`` time that caps ``q.time_budget_s`` (the service passes the request's arrival plus its
    budget, so queue wait counts). ``cancel``: set it to stop the plan (code ``cancelled``).
    The phases, timed as the thesis's columns: check the query, sample, node generation (roadmap and heuristic),
    the search with lazy cost evaluation, and the report of the chosen path's predicted costs.
    ``search``: replaces the A* step (same arguments as ``_search``; ``core/chance.py`` passes its
    chance-constrained search).
    """
    if q.min_success is not None and search is None:
        from s3d_planner.core.chance import plan_chance  # it plans through this function

        return plan_chance(terrain, cap, model, q, cache=cache, deadline=deadline, cancel=cancel)
    t_begin = time.perf_counter()
    deadline = min(deadline if deadline is not None else np.inf, t_begin + q.time_budget_s)
    check = deadline_check(deadline, cancel, q.time_budget_s)
    cache = cache if cache is not None else MapCache()
    unknown_cells = terrain.unknown_cells
    terrain = planning_terrain(terrain, q.unknown)
    check_query(terrain, cap, q)
    baseline = q.planner == "obstacle_avoidance"

    t0 = time.perf_counter()
    timing: dict[str, float] = {}

    def sample() -> tuple[np.ndarray, int]:
        out = sample_nodes(terrain, cap, q.samples, q.seed)
        timing["sampling_s"] = time.perf_counter() - t0
        check()
        return out

    try:
        entry, rm_hit = cache.entry(roadmap_key(cap, q.unknown, q.planner, q.samples, q.seed), terrain, cap,
                                    baseline, sample, check)
    except RoadmapTooLarge as exc:
        raise PlanError("roadmap_too_large", f"{exc}: use fewer samples for this map") from None
    with entry.lock:
        return _plan_on(entry, rm_hit, cache, terrain, cap, model, q, check, deadline, cancel, t_begin, t0,
                        timing.get("sampling_s", 0.0), unknown_cells, baseline, search or _search)


def _plan_on(entry: RoadmapEntry, rm_hit: bool, cache: MapCache, terrain: TerrainMap, cap: CapabilitySpec,
             model: EdgeCostModel, q: PlanQuery, check: Callable[[], None], deadline: float,
             cancel: threading.Event | None, t_begin: float, t0: float, t_sampling: float, unknown_cells: int,
             baseline: bool, search: SearchFn) -> PlanResult:
    """``plan`` once the roadmap entry is known and locked."""
    endpoints = np.array([[q.start[0], q.start[1]], [q.goal[0], q.goal[1]]], np.float64)
    rm, base_of = insert_nodes(entry.base, terrain, endpoints, cap, baseline)
    start, goal = rm.n_nodes - 2, rm.n_nodes - 1
    lb = objective_lower_bound(model, q.objective)
    inserted = inserted_edges(entry.base, rm)
    h, h_hit = entry.heuristic(rm, goal, lb, (q.start[:2], q.goal, lb), inserted)
    (cache.hits if h_hit else cache.misses)["heuristic"] += 1
    t_nodegen = time.perf_counter() - t0 - t_sampling
    check("node generation")
    if not np.isfinite(h[start]):
        raise PlanError("no_valid_path", why_no_path(terrain, cap, rm, start, goal, baseline))

    sh = float(wrap_angle(q.start[2]))
    fp = model_fingerprint(model)
    base_keys = (entry.edge_keys(q.heading_bins), inserted, entry.base.out_ptr) if q.heading_bins > 0 else None
    evaluator = CostEvaluator(terrain, rm, model, q.objective, q.success_threshold, q.heading_bins, start, sh,
                              store=None, n_base=entry.base.n_nodes, check=check, base_keys=base_keys)
    evaluator.store = entry.context_store(fp, evaluator.which, q.heading_bins) if model.needs_patches else None
    tkey = (fp, q.objective, q.success_threshold, q.heading_bins)
    table = entry.table(rm, start, goal, base_of, inserted, tkey, cache.under_budget)
    rkey = tkey + (tuple(rm.xy[goal]), q.goal_heading)  # the routes to this goal (``RoadmapEntry.routes``)
    routes = {"routes": entry.routes_to(rm, goal, rkey)} if search is _search else {}
    t0 = time.perf_counter()
    res = search(rm, start, sh, goal, h, lb, evaluator, q, deadline, table, cancel, **routes)
    t_search_total = time.perf_counter() - t0
    if search is _search:
        entry.remember_route(rm, rkey, base_of, res.states[1:], res.step_costs)
    cache.trim()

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
        **_counts(terrain, cap, rm, res, evaluator, entry.n_cross, q.heading_bins),
        "unknown_cells": unknown_cells,
        "cache": {"roadmap": "hit" if rm_hit else "miss", "heuristic": "hit" if h_hit else "miss",
                  "transitions_reused": res.stats.reused, "routes": len(routes.get("routes", ())),
                  "bytes": cache.nbytes},
    }
    return PlanResult(waypoints=waypoints, energy_j=costs["energy_j"], time_s=costs["time_s"],
                      success_p=costs["success_p"], objective_cost=res.total_cost, stats=stats)


def deadline_check(deadline: float, cancel: threading.Event | None, budget_s: float) -> Callable[..., None]:
    """``check(phase="planning")``: raise ``PlanError`` ``cancelled`` if ``cancel`` is set, ``timeout`` (504)
    once ``deadline`` (``time.perf_counter()``) has passed."""

    def check(phase: str = "planning") -> None:
        if cancel is not None and cancel.is_set():
            raise PlanError("cancelled", "the plan was cancelled (its client went away)", status=499)
        if time.perf_counter() > deadline:
            raise PlanError("timeout", f"{phase} exceeded the time budget of {budget_s:.3g} s (queue wait "
                            "included)", status=504)

    check.deadline = deadline  # type: ignore[attr-defined]  (roadmap.pair_features sizes its calls by it)
    return check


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


def objective_lower_bound(model: EdgeCostModel, objective: str) -> float:
    """The model's lower bound of the objective cost per metre (J/m, s/m; 0 for −log success)."""
    return {"energy": model.lb_energy_per_m, "time": model.lb_time_per_m, "success": 0.0}[objective]


def _search(rm: Roadmap, start: int, start_heading: float, goal: int, h: np.ndarray, lb: float,
            evaluator: CostEvaluator, q: PlanQuery, deadline: float, table: TransitionTable,
            cancel: threading.Event | None, routes: Sequence[tuple[np.ndarray, np.ndarray]] = ()) -> SearchResult:
    """``astar`` for ``q`` with its errors as ``PlanError`` (timeout 504, cancelled 499, no_valid_path 422);
    ``routes``: known routes to the goal, which bound the optimum (``astar``)."""
    try:
        return astar(rm, start, start_heading, goal, h, q.heuristic_weight, evaluator, goal_heading=q.goal_heading,
                     deadline=deadline, lb_per_m=lb, table=table, cancel=cancel, routes=routes, lookahead=LOOKAHEAD)
    except SearchTimeout:
        raise PlanError("timeout", f"planning exceeded its time budget of {q.time_budget_s:.3g} s",
                        status=504) from None
    except SearchCancelled:
        raise PlanError("cancelled", "the plan was cancelled (its client went away)", status=499) from None
    except NoPath:
        detail = "no sequence of allowed transitions reaches the goal, although the roadmap connects them: "
        limits = ["the turn limit (120°) and the patch rule"]
        if q.goal_heading is not None:
            limits.append("the goal heading (±15°)")
        if q.success_threshold is not None:
            limits.append(f"the success threshold ({q.success_threshold:g})")
        raise PlanError("no_valid_path", detail + " or ".join(limits) + " cut every route") from None


def _counts(terrain: TerrainMap, cap: CapabilitySpec, rm: Roadmap, res: SearchResult, evaluator: CostEvaluator,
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
        "patches_encoded": evaluator.encoded,
        "contexts_used": evaluator.n_ctx,
        "heading_bins": heading_bins,
        "free_fraction": float(free_mask(terrain, cap).mean()),
    }
