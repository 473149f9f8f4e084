"""Heading-implicit A* over the roadmap's directed edges (thesis 3.2.3 step 3).

A state is a directed edge (i → j): the robot stands at j facing along i → j. The start is a virtual state at
the start node with the requested heading. A transition (i → j) → (j → k) is allowed when the turn
δ = wrap(ψ_jk − ψ_ij) satisfies |δ| ≤ ``MAX_TURN_RAD`` and k lies inside the local patch at j (``in_patch``);
edges already satisfy 0.5 m ≤ |jk| ≤ 2.5 m and traversability. A goal state with a goal heading must face it
within ``GOAL_HEADING_TOL_RAD``. These limits are the planner ↔ trainer contract of ``s3d_shared.rules``.

f = g + w·h with h from a backward Dijkstra over the 2-D roadmap with per-edge cost ``lb_per_m · |e|``, a lower
bound of every transition cost on that edge (the cost models state it), so h is consistent and w = 1 returns the
optimum; w = 0 is Dijkstra.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from s3d_planner.core.roadmap import Roadmap
from s3d_shared.geometry import wrap_angle
from s3d_shared.rules import GOAL_HEADING_TOL_RAD, MAX_TURN_RAD, in_patch


class SearchTimeout(Exception):
    """The search ran past its time budget."""


class NoPath(Exception):
    """The open list emptied without reaching the goal."""


@dataclass
class SearchStats:
    expansions: int = 0
    transitions: int = 0
    cost_eval_s: float = 0.0


@dataclass
class SearchResult:
    """States (edge ids, the start state is ``-1``) from start to goal and the per-transition costs paid."""

    states: list[int]
    step_costs: list[float]
    total_cost: float
    stats: SearchStats = field(default_factory=SearchStats)


def backward_dijkstra(rm: Roadmap, goal: int, lb_per_m: float) -> np.ndarray:
    """(M,) lower-bound cost-to-go to ``goal`` along directed edges weighted ``lb_per_m · length`` (inf if none)."""
    order = np.argsort(rm.dst, kind="stable")
    in_ptr = np.zeros(rm.n_nodes + 1, np.int64)
    np.add.at(in_ptr, rm.dst + 1, 1)
    in_ptr = np.cumsum(in_ptr)
    in_src = rm.src[order]
    in_w = rm.length[order] * lb_per_m
    h = np.full(rm.n_nodes, np.inf)
    h[goal] = 0.0
    done = np.zeros(rm.n_nodes, bool)
    heap = [(0.0, goal)]
    while heap:
        d, u = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        lo, hi = in_ptr[u], in_ptr[u + 1]
        if lo == hi:
            continue
        v = in_src[lo:hi]
        nd = d + in_w[lo:hi]
        better = nd < h[v]
        for dv, vv in zip(nd[better].tolist(), v[better].tolist()):
            h[vv] = dv
            heapq.heappush(heap, (dv, vv))
    return h


#: ``evaluate(src_states, edge_ids, delta) -> (cost (n,), keep mask (n,))`` for n candidate transitions, row r
#: leaving state ``src_states[r]`` along edge ``edge_ids[r]`` with turn ``delta[r]`` (rad).
Evaluator = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _ranges(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Concatenated ``arange(lo[i], hi[i])`` and the owner index i of each element."""
    counts = hi - lo
    owner = np.repeat(np.arange(len(lo)), counts)
    starts = np.cumsum(counts) - counts
    return lo[owner] + (np.arange(int(counts.sum())) - starts[owner]), owner


def astar(rm: Roadmap, start: int, start_heading: float, goal: int, h: np.ndarray, weight: float,
          evaluate: Evaluator, goal_heading: float | None = None,
          deadline: float | None = None, on_push: Callable[[np.ndarray, np.ndarray], None] | None = None,
          batch: int = 16, lb_per_m: float = 0.0) -> SearchResult:
    """Weighted A* from the virtual start state, expanding up to ``batch`` lowest-f states per step.

    Batched expansion keeps A*'s guarantee: a state is re-opened whenever a cheaper g reaches it, a goal state
    found at push time becomes the incumbent, and the search stops once the lowest f left is no better than the
    incumbent, so with an admissible h and w = 1 the result is optimal (w = 0: Dijkstra; w > 1: within w× of it).
    Raises ``NoPath`` or ``SearchTimeout``. ``on_push(states, f)`` is told about every push (the lazy cost
    evaluator prefetches patch contexts with it). ``lb_per_m``: the cost model's lower bound per metre; a
    transition that could not improve its successor's g (or beat the incumbent) even at that bound is never
    evaluated, which changes no result.
    """
    n_states = rm.n_edges + 1
    start_state = rm.n_edges  # index of the virtual start state
    g = np.full(n_states, np.inf)
    expanded_g = np.full(n_states, np.inf)
    parent = np.full(n_states, -2, np.int64)
    step = np.zeros(n_states)
    g[start_state] = 0.0
    heap: list[tuple[float, int]] = [(weight * float(h[start]), start_state)]
    stats = SearchStats()
    cos_max_turn = float(np.cos(MAX_TURN_RAD))
    heading_of_state = np.append(rm.heading, start_heading)
    node_of_state = np.append(rm.dst, start)
    goal_ok = rm.dst == goal
    if goal_heading is not None:
        goal_ok &= np.abs(wrap_angle(rm.heading - goal_heading)) <= GOAL_HEADING_TOL_RAD
    goal_ok = np.append(goal_ok, False)
    best, best_state = np.inf, -1
    while heap and heap[0][0] < best:
        popped: list[int] = []
        while heap and len(popped) < batch and heap[0][0] < best:
            f, s = heapq.heappop(heap)
            if g[s] >= expanded_g[s] or f > g[s] + weight * h[node_of_state[s]] + 1e-9:
                continue  # stale entry, or already expanded with this g
            expanded_g[s] = g[s]
            popped.append(s)
        if not popped:
            continue
        stats.expansions += len(popped)
        if deadline is not None and time.perf_counter() > deadline:
            raise SearchTimeout
        src = np.asarray(popped, np.int64)
        nodes = node_of_state[src]
        es, owner = _ranges(rm.out_ptr[nodes], rm.out_ptr[nodes + 1])
        if len(es) == 0:
            continue
        psi = heading_of_state[src]
        c, sn = np.cos(psi)[owner], np.sin(psi)[owner]
        dx, dy, length = rm.dx[es], rm.dy[es], rm.length[es]
        fwd = dx * c + dy * sn  # successor k in the robot frame at j: forward = d cos δ, lateral = d sin δ
        lat = dy * c - dx * sn
        ok = (fwd >= cos_max_turn * length) & in_patch(fwd, lat)
        if not ok.any():
            continue
        # exact prune: cost >= lb·d, so a transition whose lower bound cannot improve g (or the incumbent) is
        # skipped before the (expensive) cost model sees it
        g_lb = g[src][owner] + lb_per_m * length
        ok &= (g_lb < g[es]) & (g_lb + weight * h[rm.dst[es]] < best)
        if not ok.any():
            continue
        es, owner = es[ok], owner[ok]
        delta = np.arctan2(lat[ok], fwd[ok])
        t0 = time.perf_counter()
        cost, keep = evaluate(src[owner], es, delta)
        stats.cost_eval_s += time.perf_counter() - t0
        stats.transitions += len(es)
        es, owner, cost = es[keep], owner[keep], cost[keep]
        gn = g[src][owner] + cost
        # the same successor reached from two popped states: keep the cheaper (sort by state, then g)
        order = np.lexsort((gn, es))
        es, owner, cost, gn = es[order], owner[order], cost[order], gn[order]
        first = np.ones(len(es), bool)
        first[1:] = es[1:] != es[:-1]
        es, owner, cost, gn = es[first], owner[first], cost[first], gn[first]
        better = gn < g[es]
        if not better.any():
            continue
        es, owner, cost, gn = es[better], owner[better], cost[better], gn[better]
        g[es] = gn
        parent[es] = src[owner]
        step[es] = cost
        at_goal = goal_ok[es]
        if at_goal.any():
            i = int(np.argmin(np.where(at_goal, gn, np.inf)))
            if gn[i] < best:
                best, best_state = float(gn[i]), int(es[i])
        hv = h[rm.dst[es]]
        push = np.isfinite(hv) & ~at_goal  # never push states that cannot reach the goal; goals are incumbents
        fn = gn[push] + weight * hv[push]
        es = es[push]
        for fv, ev in zip(fn.tolist(), es.tolist()):
            heapq.heappush(heap, (fv, ev))
        if on_push is not None and len(es):
            on_push(es, fn)
    if best_state < 0:
        raise NoPath
    return _unwind(best_state, parent, step, g, start_state, stats)


def _unwind(s: int, parent: np.ndarray, step: np.ndarray, g: np.ndarray, start_state: int,
            stats: SearchStats) -> SearchResult:
    states, costs = [], []
    while s != start_state:
        states.append(s)
        costs.append(float(step[s]))
        s = int(parent[s])
    states.reverse()
    costs.reverse()
    return SearchResult(states=[-1] + states, step_costs=costs, total_cost=float(sum(costs)), stats=stats)
