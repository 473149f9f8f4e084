"""Pareto plan sets: an exact multi-objective label-setting search over (energy J, time s, −log success).

The search runs on the same heading-implicit edge-state graph as ``search.astar`` (a state is a directed roadmap
edge; the start is a virtual state; the same turn, patch and goal-heading rules) but keeps, per state, every
cost *vector* not dominated by another (NAMOA* with the dimensionality reduction of NAMOA*dr / BOA*):

- Labels are popped in lexicographic order of f = g + h, with h the per-objective backward Dijkstra over the
  2-D roadmap (energy, time: the model's ``lb_per_m · length``; −log success: 0). Each h is consistent, so the
  labels popped at a state come with non-decreasing g₁ and a new label is dominated at that state exactly when a
  label already expanded there has g₂ ≤ and g₃ ≤ its own (a 2-D test instead of a 3-D one).
- A label whose f is dominated by a solution already found is pruned (every completion costs ≥ f).
- A transition's cost vector depends only on (state, edge), so each state's successors are evaluated once, on
  the first expansion there, with all three nets.

With ``epsilon = 0`` the result is the exact Pareto front (one plan per distinct non-dominated cost vector; of
equal vectors the first found). With ``epsilon > 0`` labels are also pruned when a solution ε-dominates their
f: energy and time within a factor (1 + ε), −log success within +ε (success within a factor e^−ε). Then every
plan of the exact front has a returned plan that ε-dominates it in that sense, and no returned plan is
dominated by another returned one.

When the front holds more than ``max_plans`` plans, ``select_spread`` keeps the least-energy, least-time and
most-likely plans, then adds, one at a time, the plan farthest (max-min Euclidean distance in costs normalised
by the front's range) from those kept: a spread of the trade-off, never a dominated plan.
"""

from __future__ import annotations

import heapq
import time
from bisect import bisect_left, bisect_right
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from s3d_planner.core import kernels
from s3d_planner.core.evaluate import context_keys
from s3d_planner.core.planner import PlanError, PlanQuery, PlanResult, check_query, planning_terrain
from s3d_planner.core.roadmap import Roadmap, RoadmapTooLarge, build_roadmap
from s3d_planner.core.sampling import free_mask, sample_nodes
from s3d_planner.core.search import SearchTimeout, backward_dijkstra, goal_states, patch_params
from s3d_shared.capability import CapabilitySpec
from s3d_shared.costs.base import OUTPUTS, EdgeCostModel, edge_features, neg_log_p
from s3d_shared.geometry import wrap_angle
from s3d_shared.patch import extract_patches
from s3d_shared.terrain import TerrainMap

#: Most labels one search may create (≈ 100 B each in Python lists): past it, ``LabelLimit`` (the service's
#: ``front_too_large``): a front that large needs fewer samples or ``epsilon > 0``.
MAX_LABELS = 3_000_000

#: States whose successors one cost-model call evaluates (the one expanded plus open ones near the top).
EVAL_BATCH = 32

#: The objectives, in the search's lexicographic order: energy (J), time (s), −log success.
OBJECTIVES = ("energy_j", "time_s", "neg_log_success")

#: The transition rule's parameters for ``kernels.allowed_successors`` (A*'s turn limit and patch; the weight,
#: lower bound and batch size in them are not read there).
_RULE = patch_params(1.0, 0.0, EVAL_BATCH)

#: ``evaluate(src_states, edge_ids, delta) -> (costs (n, 3), keep (n,))``: the three objective costs of each
#: candidate transition (energy J, time s, −log success, all ≥ 0) and whether it is allowed at all.
Evaluator3 = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


class LabelLimit(Exception):
    """The search created more than its ``max_labels`` labels."""


@dataclass
class ParetoStats:
    labels: int = 0
    expansions: int = 0
    states_expanded: int = 0
    transitions: int = 0
    cost_eval_s: float = 0.0


@dataclass
class ParetoSearchResult:
    """Solutions: per plan its states (edge ids, the virtual start first as −1), its cost vector (``costs`` row,
    (3,)) and the cost vectors of its transitions (``steps[i]``, (n_i, 3))."""

    paths: list[list[int]]
    costs: np.ndarray
    steps: list[np.ndarray]
    stats: ParetoStats = field(default_factory=ParetoStats)


class Staircase:
    """A 2-D non-dominated set of points (a, b), sorted by a ascending (so b descending), for O(log n) tests."""

    __slots__ = ("a", "b")

    def __init__(self) -> None:
        self.a: list[float] = []
        self.b: list[float] = []

    def dominates(self, x: float, y: float) -> bool:
        """Whether some point has a ≤ x and b ≤ y (the point with the largest a ≤ x has the least such b)."""
        i = bisect_right(self.a, x)
        return i > 0 and self.b[i - 1] <= y

    def add(self, x: float, y: float) -> None:
        """Insert (x, y), dropping the points it dominates (call only when ``dominates(x, y)`` is False)."""
        i = bisect_left(self.a, x)
        j = i
        while j < len(self.a) and self.b[j] >= y:
            j += 1
        self.a[i:j] = [x]
        self.b[i:j] = [y]


def pareto_search(rm: Roadmap, start: int, start_heading: float, goal_ok: np.ndarray, h: np.ndarray,
                  evaluate: Evaluator3, epsilon: float = 0.0, deadline: float | None = None,
                  on_push: Callable[[np.ndarray, np.ndarray], None] | None = None,
                  max_labels: int = MAX_LABELS) -> ParetoSearchResult:
    """The Pareto front from the virtual start state to the goal states ``goal_ok`` ((E + 1,) bool).

    ``h``: (M, 3) consistent lower bounds of the cost-to-go per node and objective (inf: goal unreachable).
    Returns the solutions sorted by energy (an empty list if no goal state can be reached). Raises
    ``SearchTimeout`` past ``deadline`` (``time.perf_counter`` s) and ``LabelLimit`` past ``max_labels`` labels.
    ``on_push(states, f1)`` is told about pushed labels (the cost evaluator prefetches their patch contexts).
    """
    n_states = rm.n_edges + 1
    start_state = rm.n_edges
    node_of = np.append(rm.dst, start).tolist()
    heading_of = np.append(rm.heading, start_heading)
    hl = [tuple(r) for r in np.asarray(h, float).tolist()]
    goal = goal_ok.tolist()
    stats = ParetoStats()
    # labels: g vector, state, parent label
    lab_g: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)]
    lab_s: list[int] = [start_state]
    lab_p: list[int] = [-1]
    closed: list[Staircase | None] = [None] * n_states
    succ: list[tuple[list[int], list[tuple[float, float, float]]] | None] = [None] * n_states
    sols: list[tuple[float, float, float]] = []
    front = Staircase()  # the solutions' (g2, g3): every solution found has g1 <= the f1 of any label left
    r = 1.0 + epsilon
    sol_labels: list[int] = []
    h0 = hl[start]
    heap: list[tuple[float, float, float, int]] = [(h0[0], h0[1], h0[2], 0)]
    while heap:
        f1, f2, f3, lid = heapq.heappop(heap)
        if front.dominates(r * f2, f3 + epsilon):
            continue
        s = lab_s[lid]
        g1, g2, g3 = lab_g[lid]
        if goal[s]:  # f = g here; not covered by any solution found before, all of which have f1 <= this one
            sols.append((g1, g2, g3))
            sol_labels.append(lid)
            front.add(g2, g3)
            continue
        cl = closed[s]
        if cl is None:
            cl = closed[s] = Staircase()
        elif cl.dominates(g2, g3):
            continue
        cl.add(g2, g3)
        stats.expansions += 1
        if stats.expansions % 64 == 1:
            if deadline is not None and time.perf_counter() > deadline:
                raise SearchTimeout
            if len(lab_s) > max_labels:
                raise LabelLimit
        sx = succ[s]
        if sx is None:  # evaluate this state and up to EVAL_BATCH - 1 others near the top of the open list
            batch = [s] + list(dict.fromkeys(lab_s[e[3]] for e in heap[:4 * EVAL_BATCH]
                                             if succ[lab_s[e[3]]] is None and not goal[lab_s[e[3]]]
                                             and lab_s[e[3]] != s))[:EVAL_BATCH - 1]
            _evaluate_states(rm, batch, node_of, heading_of, evaluate, succ, stats)
            sx = succ[s]
        pushed_s, pushed_f = [], []
        for t, (c1, c2, c3) in zip(*sx):
            n1, n2, n3 = g1 + c1, g2 + c2, g3 + c3
            ht = hl[node_of[t]]
            e1, e2, e3 = n1 + ht[0], n2 + ht[1], n3 + ht[2]
            if e1 == np.inf:
                continue
            ct = closed[t]
            if (ct is not None and ct.dominates(n2, n3)) or front.dominates(r * e2, e3 + epsilon):
                continue
            lab_g.append((n1, n2, n3))
            lab_s.append(t)
            lab_p.append(lid)
            heapq.heappush(heap, (e1, e2, e3, len(lab_s) - 1))
            pushed_s.append(t)
            pushed_f.append(e1)
        if on_push is not None and pushed_s:
            on_push(np.asarray(pushed_s, np.int64), np.asarray(pushed_f))
    stats.labels = len(lab_s)
    paths, steps = [], []
    for lid in sol_labels:
        path, step = [], []
        while lid > 0:
            parent = lab_p[lid]
            path.append(lab_s[lid])
            step.append(np.subtract(lab_g[lid], lab_g[parent]))
            lid = parent
        paths.append([-1] + path[::-1])
        steps.append(np.asarray(step[::-1], float).reshape(-1, 3))
    costs = np.asarray(sols, float).reshape(-1, 3)
    return ParetoSearchResult(paths=paths, costs=costs, steps=steps, stats=stats)


def _evaluate_states(rm: Roadmap, states: list[int], node_of: list[int], heading_of: np.ndarray,
                     evaluate: Evaluator3, succ: list, stats: ParetoStats) -> None:
    """Fill ``succ[s]`` for each of ``states``: its allowed successors and their cost vectors, as Python lists for
    the label loop, from one ``evaluate`` call over all their transitions. The transitions are A*'s
    (``kernels.allowed_successors``: |δ| ≤ MAX_TURN_RAD and the successor inside the patch at the pose), with δ
    as A* computes it. ``node_of`` (a list or an array) and ``heading_of``: each state's node and heading."""
    st = np.asarray(states, np.int64)
    stats.states_expanded += len(st)
    for s in states:
        succ[s] = ([], [])
    nodes = np.array([node_of[s] for s in states], np.int64)  # the kernel reads the batch's own poses
    room = int((rm.out_ptr[nodes + 1] - rm.out_ptr[nodes]).sum())
    at, es, delta = np.zeros(room, np.int64), np.zeros(room, np.int64), np.zeros(room)
    k = kernels.allowed_successors(np.arange(len(st)), rm.out_ptr, rm.dx, rm.dy, rm.length, heading_of[st], nodes,
                                   _RULE, at, es, delta)
    if k == 0:
        return
    src, es, delta = st[at[:k]], es[:k], delta[:k]
    t0 = time.perf_counter()
    cost, keep = evaluate(src, es, delta)
    stats.cost_eval_s += time.perf_counter() - t0
    stats.transitions += k
    cost = np.asarray(cost, float)[keep].tolist()
    for s, e, c in zip(src[keep].tolist(), es[keep].tolist(), cost):  # each state's transitions in edge order
        succ[s][0].append(e)
        succ[s][1].append(tuple(c))


def pareto_filter(costs: np.ndarray) -> np.ndarray:
    """Indices of the rows of ``costs`` (n, k) no other row dominates (≤ everywhere, < somewhere); of equal rows
    the first. Brute force, O(n²): the reference the tests compare the search with."""
    keep = []
    for i in range(len(costs)):
        le = np.all(costs <= costs[i], axis=1)
        lt = np.any(costs < costs[i], axis=1)
        eq = np.all(costs == costs[i], axis=1)
        if not np.any(le & lt) and not np.any(eq[:i]):
            keep.append(i)
    return np.asarray(keep, np.int64)


def select_spread(costs: np.ndarray, k: int) -> np.ndarray:
    """Indices of at most ``k`` rows of a front ``costs`` (n, 3): each objective's best first (ties: the lowest
    index), then greedily the row farthest from those chosen in range-normalised costs. Sorted ascending."""
    n = len(costs)
    if n <= k:
        return np.arange(n)
    lo, hi = costs.min(axis=0), costs.max(axis=0)
    z = (costs - lo) / np.where(hi > lo, hi - lo, 1.0)
    chosen: list[int] = []
    for j in range(costs.shape[1]):
        i = int(np.argmin(costs[:, j]))
        if i not in chosen and len(chosen) < k:
            chosen.append(i)
    d = np.min(np.linalg.norm(z[:, None, :] - z[None, chosen, :], axis=2), axis=1)
    while len(chosen) < k:
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(z - z[i], axis=1))
    return np.sort(np.asarray(chosen, np.int64))


#: Patch contexts encoded per batch: the missing ones plus the pending ones with the lowest f₁.
ENCODE_BATCH = 384


class TripleCosts:
    """``Evaluator3`` over a cost model: (energy J, time s, −log success) of candidate transitions, ``keep`` by
    the success threshold. The learned model's patch contexts are keyed by (node, heading bin) — by state with
    ``heading_bins = 0`` — and encoded lazily in batches (``on_push`` remembers the lowest f₁ of pushed labels
    per context not yet encoded, so a batch takes the contexts the search will need next)."""

    def __init__(self, terrain: TerrainMap, rm: Roadmap, model: EdgeCostModel, threshold: float | None,
                 heading_bins: int, start: int, start_heading: float) -> None:
        self.terrain, self.rm, self.model, self.threshold = terrain, rm, model, threshold
        self.edge_key, self.key_node, self.key_heading = context_keys(rm, start, start_heading, heading_bins)
        self.row = np.full(len(self.key_node), -1, np.int64)
        self.pending_f = np.full(len(self.key_node), np.inf)
        self.ctx: list[np.ndarray] = []
        self.n_ctx = 0
        self.encode_s = 0.0

    def on_push(self, states: np.ndarray, f: np.ndarray) -> None:
        if self.model.needs_patches:
            keys = self.edge_key[states]
            fresh = self.row[keys] < 0
            np.minimum.at(self.pending_f, keys[fresh], f[fresh])

    def contexts(self, states: np.ndarray) -> np.ndarray:
        """(n, C) patch contexts of the robot poses of ``states`` ((1, 0) for a model without patches)."""
        if not self.model.needs_patches:
            return np.zeros((1, 0), np.float32)
        keys = self.edge_key[states]
        missing = np.unique(keys[self.row[keys] < 0])
        if len(missing):
            t0 = time.perf_counter()
            self.pending_f[missing] = np.inf
            cand = np.flatnonzero(np.isfinite(self.pending_f))
            take = max(0, ENCODE_BATCH - len(missing))
            if take < len(cand):
                cand = cand[np.argpartition(self.pending_f[cand], take - 1)[:take]] if take > 0 else cand[:0]
            batch = np.concatenate([missing, cand]).astype(np.int64)
            nodes = self.key_node[batch]
            patches = extract_patches(self.terrain, self.rm.xy[nodes, 0], self.rm.xy[nodes, 1],
                                      self.key_heading[batch])
            self.ctx.append(np.asarray(self.model.encode(patches, OUTPUTS), np.float32))
            self.row[batch] = np.arange(self.n_ctx, self.n_ctx + len(batch))
            self.pending_f[batch] = np.inf
            self.n_ctx += len(batch)
            if len(self.ctx) > 1:
                self.ctx = [np.concatenate(self.ctx)]
            self.encode_s += time.perf_counter() - t0
        return self.ctx[0][self.row[keys]]

    def __call__(self, states: np.ndarray, es: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        feats = edge_features(self.rm.length[es], delta)
        o = self.model.transition_costs(self.contexts(states), feats, self.rm.obstacles[es], OUTPUTS)
        p = np.asarray(o["success_p"], float)
        cost = np.stack([np.asarray(o["energy_j"], float), np.asarray(o["time_s"], float),
                         neg_log_p(p)], axis=1)
        keep = p >= self.threshold if self.threshold is not None else np.ones(len(es), bool)
        return cost, keep


@dataclass
class ParetoPlanResult:
    """The returned front members (each a ``PlanResult`` whose ``objective_cost`` is its energy, J), sorted by
    energy, the size of the front the search found, and the stats shared by all members."""

    plans: list[PlanResult]
    front_size: int
    stats: dict[str, Any]


def plan_pareto(terrain: TerrainMap, cap: CapabilitySpec, model: EdgeCostModel, q: PlanQuery, max_plans: int = 10,
                epsilon: float = 0.0) -> ParetoPlanResult:
    """The Pareto plan set for ``q`` (its objective and heuristic weight are ignored: the search is exact, or
    ε-approximate for ``epsilon > 0``); raises ``PlanError`` like ``planner.plan``."""
    t_begin = time.perf_counter()
    deadline = t_begin + q.time_budget_s
    unknown_cells = terrain.unknown_cells
    terrain = planning_terrain(terrain, q.unknown)
    check_query(terrain, cap, q)
    t0 = time.perf_counter()
    samples, n_cross = sample_nodes(terrain, cap, q.samples, q.seed)
    t_sampling = time.perf_counter() - t0
    t0 = time.perf_counter()
    xy = np.concatenate([samples, [[q.start[0], q.start[1]], [q.goal[0], q.goal[1]]]])
    try:
        rm = build_roadmap(terrain, xy, cap, baseline=(q.planner == "obstacle_avoidance"))
    except RoadmapTooLarge as exc:
        raise PlanError("roadmap_too_large", f"{exc}: use fewer samples for this map") from None
    start, goal = len(xy) - 2, len(xy) - 1
    h = np.stack([backward_dijkstra(rm, goal, model.lb_energy_per_m), backward_dijkstra(rm, goal, model.lb_time_per_m),
                  backward_dijkstra(rm, goal, 0.0)], axis=1)
    t_nodegen = time.perf_counter() - t0
    if time.perf_counter() > deadline:
        raise PlanError("timeout", f"node generation exceeded the time budget of {q.time_budget_s:.1f} s", status=504)
    if not np.isfinite(h[start, 0]):
        raise PlanError("no_valid_path", "the goal is not connected to the start on the roadmap "
                        "(walls, untraversable obstacles, or too few samples)")
    sh = float(wrap_angle(q.start[2]))
    costs = TripleCosts(terrain, rm, model, q.success_threshold, q.heading_bins, start, sh)
    t0 = time.perf_counter()
    try:
        res = pareto_search(rm, start, sh, goal_states(rm, goal, q.goal_heading), h, costs, epsilon, deadline,
                            on_push=costs.on_push, max_labels=MAX_LABELS)
    except SearchTimeout:
        raise PlanError("timeout", f"the Pareto search exceeded its time budget of {q.time_budget_s:.1f} s",
                        status=504) from None
    except LabelLimit:
        raise PlanError("front_too_large", f"the Pareto search passed {MAX_LABELS} labels: use fewer samples or "
                        "pareto_epsilon > 0") from None
    t_search = time.perf_counter() - t0
    if not res.paths:
        raise PlanError("no_valid_path", "no sequence of allowed transitions reaches the goal "
                        "(turn, patch, traversability or success-threshold limits)")
    keep = select_spread(res.costs, max_plans)
    plans = [_plan_result(rm, res.steps[i], res.paths[i], sh, q) for i in keep]
    cost_eval = res.stats.cost_eval_s
    stats = {
        "sampling_s": t_sampling, "node_generation_s": t_nodegen, "cost_evaluation_s": cost_eval,
        "search_s": t_search - cost_eval, "total_s": time.perf_counter() - t_begin,
        "patch_encoding_s": costs.encode_s, "nodes": rm.n_nodes, "crossing_samples": n_cross, "edges": rm.n_edges,
        "states": rm.n_edges + 1, "expansions": res.stats.expansions, "transitions_evaluated": res.stats.transitions,
        "patches_encoded": costs.n_ctx, "heading_bins": q.heading_bins,
        "free_fraction": float(free_mask(terrain, cap).mean()), "unknown_cells": unknown_cells,
        "labels": res.stats.labels, "front_size": len(res.paths), "pareto_epsilon": epsilon,
    }
    for p in plans:
        p.stats = stats
    return ParetoPlanResult(plans=plans, front_size=len(res.paths), stats=stats)


def _plan_result(rm: Roadmap, steps: np.ndarray, path: list[int], start_heading: float,
                 q: PlanQuery) -> PlanResult:
    """One front member as a ``PlanResult``: its waypoints and the (n, 3) cost vectors of its transitions."""
    waypoints = [(float(q.start[0]), float(q.start[1]), start_heading)] + [
        (float(rm.xy[rm.dst[e], 0]), float(rm.xy[rm.dst[e], 1]), float(rm.heading[e])) for e in path[1:]]
    return PlanResult(waypoints=waypoints, energy_j=[float(v) for v in steps[:, 0]],
                      time_s=[float(v) for v in steps[:, 1]], success_p=[float(v) for v in np.exp(-steps[:, 2])],
                      objective_cost=float(steps[:, 0].sum()))
