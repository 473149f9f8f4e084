"""Heading-implicit A* over the roadmap's directed edges (thesis 3.2.3 step 3).

A state is a directed edge (i → j): the robot stands at j facing along i → j. The start is a virtual state at
the start node with the requested heading. A transition (i → j) → (j → k) is allowed when the turn
δ = wrap(ψ_jk − ψ_ij) satisfies |δ| ≤ ``MAX_TURN_RAD`` and k lies inside the local patch at j (edges already
satisfy 0.5 m ≤ |jk| ≤ 2.5 m and traversability). f = g + w·h with h from a backward Dijkstra over the 2-D
roadmap with per-edge cost ``lb_per_m · |e|``, a lower bound of every transition cost on that edge (the cost
models state it), so h is consistent and w = 1 returns the optimum; w = 0 is Dijkstra.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from s3d_planner.core.roadmap import Roadmap
from s3d_shared.geometry import wrap_angle
from s3d_shared.patch import BACK_M, LENGTH_M, WIDTH_M

MAX_TURN_RAD = np.deg2rad(120.0)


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


#: ``evaluate(state, node, heading, edge_ids, delta) -> (cost (n,), keep mask (n,))`` for candidate transitions.
Evaluator = Callable[[int, int, float, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def astar(rm: Roadmap, start: int, start_heading: float, goal: int, h: np.ndarray, weight: float,
          evaluate: Evaluator, goal_heading: float | None = None, goal_tol_rad: float = np.deg2rad(15.0),
          deadline: float | None = None,
          on_push: Callable[[np.ndarray, np.ndarray], None] | None = None) -> SearchResult:
    """Weighted A* from the virtual start state; raises ``NoPath`` or ``SearchTimeout``.

    ``on_push(states, f)`` is told about every push (the lazy cost evaluator prefetches patch contexts with it).
    """
    n_states = rm.n_edges + 1
    start_state = rm.n_edges  # index of the virtual start state
    g = np.full(n_states, np.inf)
    parent = np.full(n_states, -2, np.int64)
    step = np.zeros(n_states)
    closed = np.zeros(n_states, bool)
    g[start_state] = 0.0
    heap = [(weight * h[start], start_state)]
    stats = SearchStats()
    half_w = WIDTH_M / 2
    cos_max_turn = float(np.cos(MAX_TURN_RAD))
    front = LENGTH_M - BACK_M
    heading_of_state = np.append(rm.heading, start_heading)
    node_of_state = np.append(rm.dst, start)
    while heap:
        _, s = heapq.heappop(heap)
        if closed[s]:
            continue
        closed[s] = True
        node = int(node_of_state[s])
        psi = float(heading_of_state[s])
        if node == goal and s != start_state and (
                goal_heading is None or abs(float(wrap_angle(psi - goal_heading))) <= goal_tol_rad):
            return _unwind(s, parent, step, g, start_state, stats)
        stats.expansions += 1
        if deadline is not None and (stats.expansions & 127) == 0 and time.perf_counter() > deadline:
            raise SearchTimeout
        lo, hi = int(rm.out_ptr[node]), int(rm.out_ptr[node + 1])
        if lo == hi:
            continue
        # successor k in the robot frame at j: forward = d cos δ, lateral = d sin δ (no trig per expansion)
        c, sn = np.cos(psi), np.sin(psi)
        dx, dy = rm.dx[lo:hi], rm.dy[lo:hi]
        fwd = dx * c + dy * sn
        lat = dy * c - dx * sn
        ok = (fwd >= cos_max_turn * rm.length[lo:hi]) & (fwd >= -BACK_M) & (fwd < front) & (np.abs(lat) < half_w)
        ok &= ~closed[lo:hi]
        if not ok.any():
            continue
        es = np.flatnonzero(ok) + lo
        delta = np.arctan2(lat[ok], fwd[ok])
        t0 = time.perf_counter()
        cost, keep = evaluate(s, node, psi, es, delta)
        stats.cost_eval_s += time.perf_counter() - t0
        stats.transitions += len(es)
        es, cost = es[keep], cost[keep]
        gn = g[s] + cost
        better = gn < g[es]
        if not better.any():
            continue
        es, gn, cost = es[better], gn[better], cost[better]
        g[es] = gn
        parent[es] = s
        step[es] = cost
        hv = h[rm.dst[es]]
        reach = np.isfinite(hv)  # states that cannot reach the goal are never pushed
        fn = gn[reach] + weight * hv[reach]
        es = es[reach]
        for fv, ev in zip(fn.tolist(), es.tolist()):
            heapq.heappush(heap, (fv, ev))
        if on_push is not None:
            on_push(es, fn)
    raise NoPath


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
