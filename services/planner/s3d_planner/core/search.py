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


def goal_states(rm: Roadmap, goal: int, goal_heading: float | None = None) -> np.ndarray:
    """(E + 1,) bool: the states that reach the goal, edges into ``goal`` (facing ``goal_heading`` within
    ``GOAL_HEADING_TOL_RAD`` when one is given). The last state, the virtual start, never does."""
    ok = rm.dst == goal
    if goal_heading is not None:
        ok &= np.abs(wrap_angle(rm.heading - goal_heading)) <= GOAL_HEADING_TOL_RAD
    return np.append(ok, False)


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
    search = _Search(rm, start, start_heading, h, weight, goal_states(rm, goal, goal_heading), lb_per_m)
    while search.heap and search.heap[0][0] < search.best:
        popped = search.pop_batch(batch)
        if not popped:
            continue
        search.stats.expansions += len(popped)
        if deadline is not None and time.perf_counter() > deadline:
            raise SearchTimeout
        search.expand(np.asarray(popped, np.int64), evaluate, on_push)
    if search.best_state < 0:
        raise NoPath
    return search.unwind()


class _Search:
    """The state of one ``astar`` run and its phases: ``pop_batch`` (the open list), ``expand`` = ``successors``
    (the transition rule and the exact prune) → evaluation → ``relax`` (g, parents, incumbent, pushes), ``unwind``.

    States are the roadmap's E directed edges plus the virtual start state (index E). Per state: ``g``, the g it
    was last expanded with, its parent, the cost of the transition into it, its heading and the node it stands on.
    """

    def __init__(self, rm: Roadmap, start: int, start_heading: float, h: np.ndarray, weight: float,
                 goal_ok: np.ndarray, lb_per_m: float) -> None:
        self.rm, self.h, self.weight, self.goal_ok, self.lb_per_m = rm, h, weight, goal_ok, lb_per_m
        n_states = rm.n_edges + 1
        self.start_state = rm.n_edges
        self.g = np.full(n_states, np.inf)
        self.expanded_g = np.full(n_states, np.inf)
        self.parent = np.full(n_states, -2, np.int64)
        self.step = np.zeros(n_states)
        self.g[self.start_state] = 0.0
        self.heap: list[tuple[float, int]] = [(weight * float(h[start]), self.start_state)]
        self.stats = SearchStats()
        self.cos_max_turn = float(np.cos(MAX_TURN_RAD))
        self.heading_of_state = np.append(rm.heading, start_heading)
        self.node_of_state = np.append(rm.dst, start)
        self.best, self.best_state = np.inf, -1  # the incumbent: cheapest goal state found so far

    def pop_batch(self, batch: int) -> list[int]:
        """Pop up to ``batch`` open states with f below the incumbent, skipping stale entries (a cheaper g was
        pushed since) and states already expanded with their current g."""
        g, h, heap = self.g, self.h, self.heap
        popped: list[int] = []
        while heap and len(popped) < batch and heap[0][0] < self.best:
            f, s = heapq.heappop(heap)
            if g[s] >= self.expanded_g[s] or f > g[s] + self.weight * h[self.node_of_state[s]] + 1e-9:
                continue  # stale entry, or already expanded with this g
            self.expanded_g[s] = g[s]
            popped.append(s)
        return popped

    def successors(self, src: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The allowed, not pruned transitions out of states ``src``: (edge ids, index into ``src``, turn δ rad),
        or None if there are none.

        Allowed: |δ| ≤ MAX_TURN_RAD and the successor node inside the patch at the robot's pose. Pruned (exact,
        since cost ≥ lb·d): transitions whose lower bound cannot improve the successor's g or beat the incumbent,
        so the (expensive) cost model never sees them.
        """
        rm = self.rm
        nodes = self.node_of_state[src]
        es, owner = _ranges(rm.out_ptr[nodes], rm.out_ptr[nodes + 1])
        if len(es) == 0:
            return None
        psi = self.heading_of_state[src]
        c, sn = np.cos(psi)[owner], np.sin(psi)[owner]
        dx, dy, length = rm.dx[es], rm.dy[es], rm.length[es]
        fwd = dx * c + dy * sn  # successor k in the robot frame at j: forward = d cos δ, lateral = d sin δ
        lat = dy * c - dx * sn
        ok = (fwd >= self.cos_max_turn * length) & in_patch(fwd, lat)
        if not ok.any():
            return None
        g_lb = self.g[src][owner] + self.lb_per_m * length
        ok &= (g_lb < self.g[es]) & (g_lb + self.weight * self.h[rm.dst[es]] < self.best)
        if not ok.any():
            return None
        return es[ok], owner[ok], np.arctan2(lat[ok], fwd[ok])

    def expand(self, src: np.ndarray, evaluate: Evaluator,
               on_push: Callable[[np.ndarray, np.ndarray], None] | None) -> None:
        """Expand the popped states ``src``: their successors, evaluated by ``evaluate``, relaxed."""
        succ = self.successors(src)
        if succ is None:
            return
        es, owner, delta = succ
        t0 = time.perf_counter()
        cost, keep = evaluate(src[owner], es, delta)
        self.stats.cost_eval_s += time.perf_counter() - t0
        self.stats.transitions += len(es)
        self.relax(src, es[keep], owner[keep], cost[keep], on_push)

    def relax(self, src: np.ndarray, es: np.ndarray, owner: np.ndarray, cost: np.ndarray,
              on_push: Callable[[np.ndarray, np.ndarray], None] | None) -> None:
        """Apply the transitions src[owner] → es costing ``cost``: every successor reached more cheaply than
        before gets its new g and parent, becomes the incumbent if it is a goal state (never pushed) and is
        pushed otherwise if it can reach the goal at all."""
        gn = self.g[src][owner] + cost
        # the same successor reached from two popped states: keep the cheaper (sort by state, then g)
        order = np.lexsort((gn, es))
        es, owner, cost, gn = es[order], owner[order], cost[order], gn[order]
        first = np.ones(len(es), bool)
        first[1:] = es[1:] != es[:-1]
        es, owner, cost, gn = es[first], owner[first], cost[first], gn[first]
        better = gn < self.g[es]
        if not better.any():
            return
        es, owner, cost, gn = es[better], owner[better], cost[better], gn[better]
        self.g[es] = gn
        self.parent[es] = src[owner]
        self.step[es] = cost
        at_goal = self.goal_ok[es]
        if at_goal.any():
            i = int(np.argmin(np.where(at_goal, gn, np.inf)))
            if gn[i] < self.best:
                self.best, self.best_state = float(gn[i]), int(es[i])
        hv = self.h[self.rm.dst[es]]
        push = np.isfinite(hv) & ~at_goal  # never push states that cannot reach the goal; goals are incumbents
        fn = gn[push] + self.weight * hv[push]
        es = es[push]
        for fv, ev in zip(fn.tolist(), es.tolist()):
            heapq.heappush(self.heap, (fv, ev))
        if on_push is not None and len(es):
            on_push(es, fn)

    def unwind(self) -> SearchResult:
        """The path from the virtual start to the incumbent, by parents, with the cost of each transition."""
        states, costs = [], []
        s = self.best_state
        while s != self.start_state:
            states.append(s)
            costs.append(float(self.step[s]))
            s = int(self.parent[s])
        states.reverse()
        costs.reverse()
        return SearchResult(states=[-1] + states, step_costs=costs, total_cost=float(sum(costs)), stats=self.stats)
