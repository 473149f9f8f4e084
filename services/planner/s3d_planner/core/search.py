"""Heading-implicit A* over the roadmap's directed edges (thesis 3.2.3 step 3).

A state is a directed edge (i → j): the robot stands at j facing along i → j. The start is a virtual state at
the start node with the requested heading. A transition (i → j) → (j → k) is allowed when the turn
δ = wrap(ψ_jk − ψ_ij) satisfies |δ| ≤ ``MAX_TURN_RAD`` and k lies inside the local patch at j (``in_patch``);
edges already satisfy 0.5 m ≤ |jk| ≤ 2.5 m and traversability. A goal state with a goal heading must face it
within ``GOAL_HEADING_TOL_RAD``. These limits are the planner ↔ trainer contract of ``s3d_shared.rules``.

f = g + w·h with h from a backward Dijkstra over the 2-D roadmap with per-edge cost ``lb_per_m · |e|``, a lower
bound of every transition cost on that edge (the cost models state it), so h is consistent and w = 1 returns the
optimum; w = 0 is Dijkstra.

The expansion loop is compiled (``kernels.astar_step``); this module's ``astar`` drives it: it allocates the
per-state transition slots (``TransitionTable``, which a per-map cache may prefill), evaluates the transitions
the kernel reports missing in one batch per A* batch, checks the deadline and the cancel flag between calls, and
grows the open list when it is full.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from s3d_planner.core import kernels
from s3d_planner.core.roadmap import Roadmap
from s3d_shared.geometry import wrap_angle
from s3d_shared.rules import GOAL_HEADING_TOL_RAD, MAX_TURN_RAD, PATCH_BACK_M, PATCH_LENGTH_M, PATCH_WIDTH_M, in_patch


class SearchTimeout(Exception):
    """The search ran past its time budget."""


class NoPath(Exception):
    """The open list emptied without reaching the goal."""


class SearchCancelled(Exception):
    """The caller set the cancel event (e.g. the HTTP client went away)."""


@dataclass
class SearchStats:
    expansions: int = 0
    transitions: int = 0
    cost_eval_s: float = 0.0
    #: transition costs a cache supplied (prefilled slots that held a cost)
    reused: int = 0


@dataclass
class SearchResult:
    """States (edge ids, the start state is ``-1``) from start to goal and the per-transition costs paid."""

    states: list[int]
    step_costs: list[float]
    total_cost: float
    stats: SearchStats = field(default_factory=SearchStats)


def in_edges(rm: Roadmap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Incoming-edge CSR of ``rm``: (in_ptr (M+1,), source node per entry, edge id per entry)."""
    small = rm.n_nodes <= np.iinfo(np.int16).max  # int16 keys: numpy's stable sort is then a radix sort
    order = np.argsort(rm.dst.astype(np.int16) if small else rm.dst, kind="stable")
    in_ptr = np.zeros(rm.n_nodes + 1, np.int64)
    in_ptr[1:] = np.cumsum(np.bincount(rm.dst, minlength=rm.n_nodes))
    return in_ptr, rm.src[order], order  # a new int64 array (Roadmap fields are int64)


def backward_dijkstra(rm: Roadmap, goal: int, lb_per_m: float) -> np.ndarray:
    """(M,) lower-bound cost-to-go to ``goal`` along directed edges weighted ``lb_per_m · length`` (inf if none)."""
    in_ptr, in_src, order = in_edges(rm)
    return kernels.dijkstra_in(in_ptr, in_src, np.ascontiguousarray(rm.length[order] * lb_per_m, np.float64),
                               int(goal), rm.n_nodes)


#: ``evaluate(src_states, edge_ids, delta) -> (cost (n,), keep mask (n,))`` for n candidate transitions, row r
#: leaving state ``src_states[r]`` along edge ``edge_ids[r]`` with turn ``delta[r]`` (rad).
Evaluator = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def goal_states(rm: Roadmap, goal: int, goal_heading: float | None = None) -> np.ndarray:
    """(E + 1,) bool: the states that reach the goal, edges into ``goal`` (facing ``goal_heading`` within
    ``GOAL_HEADING_TOL_RAD`` when one is given). The last state, the virtual start, never does."""
    ok = rm.dst == goal
    if goal_heading is not None:
        ok &= np.abs(wrap_angle(rm.heading - goal_heading)) <= GOAL_HEADING_TOL_RAD
    return np.append(ok, False)


def patch_params(weight: float, lb_per_m: float, batch: int, lookahead: int = 0) -> np.ndarray:
    """The kernel's ``params``: the rulebook's turn limit and patch (``in_patch``: forward in [−back, front),
    |left| < half width), the weight, the lower bound, the batch size and the lookahead (``astar``)."""
    return np.array([weight, lb_per_m, np.cos(MAX_TURN_RAD), PATCH_BACK_M, PATCH_LENGTH_M - PATCH_BACK_M,
                     PATCH_WIDTH_M / 2, batch, lookahead])


__all__ = ["in_patch"]  # the rule the kernel's inlined patch test implements (tests compare them)


class TransitionTable:
    """Transition costs of one search: per state, one slot per out edge of its node (CSR order), NaN until
    evaluated, +inf where the success threshold drops the transition. The kernel allocates the slots and
    prefills them from ``kept`` costs (a per-map cache's, see ``core.cache``; none here); ``store`` records what
    was evaluated."""

    def __init__(self, rm: Roadmap, node_of: np.ndarray) -> None:
        self.rm, self.node_of = rm, node_of
        self.ptr = np.full(rm.n_edges + 1, -1, np.int64)
        self.cost = np.empty(4096)
        #: slots allocated so far (``cost[:used]``): a search on a table that holds slots goes on from here
        self.used = 0
        self.base_of = np.full(rm.n_edges + 1, -1, np.int64)
        self.bptr = self.bdst = self.kptr = np.zeros(1, np.int64)
        self.kcost = np.zeros(1)
        self.gslot = np.full(rm.n_nodes, -1, np.int64)
        self.gcost = np.zeros(1)

    def kept(self) -> tuple[np.ndarray, ...]:
        """(base_of, kptr, kcost, bptr, bdst, gslot, gcost) for the kernel."""
        return self.base_of, self.kptr, self.kcost, self.bptr, self.bdst, self.gslot, self.gcost

    def grow(self, used: int, need: int | None = None) -> None:
        """Room for at least ``need`` slots (default: one more than now), the first ``used`` kept."""
        self.cost = grown(self.cost, used, len(self.cost) + 1 if need is None else need)

    def store(self, states: np.ndarray, es: np.ndarray, cost: np.ndarray) -> None:
        """Record evaluated transitions ``states`` → ``es`` costing ``cost`` (+inf: dropped)."""
        self.cost[self.ptr[states] + es - self.rm.out_ptr[self.node_of[states]]] = cost


def grown(buf: np.ndarray, used: int, need: int) -> np.ndarray:
    """``buf`` if it holds ``need`` entries, else a buffer of at least ``need`` and twice (+ 4096) its length
    with its first ``used`` entries copied."""
    if need <= len(buf):
        return buf
    out = np.empty(max(need, 2 * len(buf) + 4096), buf.dtype)
    out[:used] = buf[:used]
    return out


def astar(rm: Roadmap, start: int, start_heading: float, goal: int, h: np.ndarray, weight: float,
          evaluate: Evaluator, goal_heading: float | None = None, deadline: float | None = None,
          batch: int = 16, lb_per_m: float = 0.0, table: TransitionTable | None = None,
          cancel: threading.Event | None = None, h_state: np.ndarray | None = None,
          routes: Sequence[tuple[np.ndarray, np.ndarray]] = (), lookahead: int = 0) -> SearchResult:
    """Weighted A* from the virtual start state, expanding up to ``batch`` lowest-f states per step.

    Batched expansion keeps A*'s guarantee: a state is re-opened whenever a cheaper g reaches it, a goal state
    found at relax time becomes the incumbent, and the search stops once the lowest f left is no better than the
    incumbent, so with an admissible h and w = 1 the result is optimal (w = 0: Dijkstra; w > 1: within w× of it).
    Raises ``NoPath``, ``SearchTimeout`` or ``SearchCancelled``. ``lb_per_m``: the cost model's lower bound per
    metre; a transition that could not improve its successor's g (or beat the incumbent) even at that bound is
    never evaluated, which changes no result. ``table``: where transition costs are kept (a cache's subclass
    reuses them across plans). An ``evaluate`` with a ``set_open`` method is handed a view of the open list
    (states, f) so it can prefetch. ``h_state`` (E + 1,): a per-state heuristic used instead of ``h`` at each
    state's node (``h[node_of]``); it must be admissible too. ``lookahead``: with a batch's missing transitions,
    when they are fewer than 4 × this, evaluate those of up to this many of the next open states too (the
    kernel's ``_lookahead``): fewer, larger evaluations, the same plan.

    ``routes``: what is known of the ways to the goal, each (states (n,), a cost at which each can reach the goal
    (n,)), e.g. the ends of earlier plans to the same goal and the kept transitions into them (``core.cache``).
    With ``weight`` ≤ 1 the cheapest way from the virtual start into one of them (two transitions, which the
    start batch costs anyway) is an upper bound of the optimum, and the search starts with it, a hair above, as
    its incumbent cost; each state it reaches at g with a known cost c lowers that bound to g + c (the kernel's
    ``to_go``). The transitions that could not beat the bound are then never evaluated. A state whose f is below
    the optimum is expanded either way, in the same order (the heap's order is total); what the bound cuts are
    states and transitions with f above the optimum, which the search without it only pops to fill a batch
    (before an incumbent is known, a batch takes ``batch`` states whatever their f) and which cannot change the
    plan: the same plan (tested). A bound that was wrong after all (no plan under it) reruns the search without
    it on the same table.
    """
    n_states = rm.n_edges + 1
    start_state = rm.n_edges
    heading_of = np.append(rm.heading, start_heading)  # the Roadmap holds int64 / float64 fields
    node_of = np.append(rm.dst, start)
    table = table or TransitionTable(rm, node_of)
    g = np.full(n_states, np.inf)
    g[start_state] = 0.0
    expanded_g = np.full(n_states, np.inf)
    parent = np.full(n_states, -2, np.int64)
    step = np.empty(n_states)  # (read only where parent is set)
    hf = np.empty(max(1024, n_states // 4))
    hs = np.empty(len(hf), np.int64)
    ints = np.zeros(9, np.int64)
    ints[6] = table.used  # the slot counter: a rerun on the same table must not hand out its slots again
    ints[8] = -1  # (no batch scanned)
    hst = np.asarray(h, np.float64)[node_of] if h_state is None else np.asarray(h_state, np.float64)
    ints[0] = kernels.heap_push(hf, hs, 0, weight * float(hst[start_state]), start_state)
    best = np.array([np.inf, -1.0])
    buf = np.zeros(batch, np.int64)
    deg = np.diff(rm.out_ptr)
    room = (batch + lookahead) * max(int(deg.max()) if len(deg) else 1, 1)
    miss_s, miss_e, miss_d = np.zeros(room, np.int64), np.zeros(room, np.int64), np.zeros(room)
    pass_b, pass_e = np.zeros(room, np.int64), np.zeros(room, np.int64)
    # scratch: cand_g is +inf between kernel calls, the others are read only where it was just set
    cand_g, cand_p, cand_c, touch = np.full(n_states, np.inf), np.empty(n_states, np.int64), np.empty(n_states), \
        np.empty(n_states, np.int64)
    params = patch_params(weight, lb_per_m, batch, lookahead)
    arrays = (rm.out_ptr, rm.dst, rm.dx, rm.dy, rm.length, heading_of, node_of,
              hst, goal_states(rm, goal, goal_heading))
    if hasattr(evaluate, "set_open"):
        evaluate.set_open(lambda: (hs[:ints[0]], hf[:ints[0]]))
    stats = SearchStats()
    _start_batch(rm, start, start_state, heading_of, node_of, params, table, ints, evaluate, stats)
    to_go = np.full(n_states, np.inf)
    bound = np.inf
    routes = [r for r in routes if len(r[0])] if weight <= 1.0 else []
    if routes:
        bound = route_bound(rm, start, start_state, table, routes)
        for states, cost in routes:
            np.minimum.at(to_go, states, cost)
    if np.isfinite(bound):
        best[0] = bound + 1e-9 * abs(bound) + 1e-12
    while True:
        if deadline is not None and time.perf_counter() > deadline:
            raise SearchTimeout
        if cancel is not None and cancel.is_set():
            raise SearchCancelled
        status = kernels.astar_step(*arrays, g, expanded_g, parent, step, hf, hs, ints, best, table.ptr, table.cost,
                                    *table.kept(), to_go, buf, miss_s, miss_e, miss_d, pass_b, pass_e, cand_g, cand_p,
                                    cand_c, touch, params, 32)
        if status == kernels.DONE:
            break
        if status == kernels.NEED_SLOTS:
            table.grow(int(ints[6]))
        elif status == kernels.NEED_COSTS:
            k = int(ints[3])
            s_, e_, d_ = miss_s[:k].copy(), miss_e[:k].copy(), miss_d[:k].copy()
            t0 = time.perf_counter()
            cost, keep = evaluate(s_, e_, d_)
            stats.cost_eval_s += time.perf_counter() - t0
            stats.transitions += k
            table.store(s_, e_, np.where(keep, cost, np.inf))
        elif status == kernels.NEED_HEAP:
            hf = np.concatenate([hf, np.empty(len(hf))])
            hs = np.concatenate([hs, np.empty(len(hs), np.int64)])
    stats.expansions = int(ints[4])
    stats.reused = int(ints[7])
    table.used = int(ints[6])
    if best[1] < 0 and routes:  # a bound was below the optimum (a stale route): search without it
        again = astar(rm, start, start_heading, goal, h, weight, evaluate, goal_heading, deadline, batch, lb_per_m,
                      table, cancel, h_state, lookahead=lookahead)
        again.stats.transitions += stats.transitions
        again.stats.cost_eval_s += stats.cost_eval_s
        again.stats.expansions += stats.expansions
        again.stats.reused += stats.reused
        return again
    if best[1] < 0:
        raise NoPath
    return _unwind(int(best[1]), start_state, parent, step, stats)


def _start_batch(rm: Roadmap, start: int, start_state: int, heading_of: np.ndarray, node_of: np.ndarray,
                 params: np.ndarray, table: TransitionTable, ints: np.ndarray, evaluate: Evaluator,
                 stats: SearchStats) -> None:
    """Evaluate, in one batch, every transition the turn and patch rules allow from the virtual start and from
    the start node's edges it may take (no cache holds them: they are new with each start), instead of one
    kernel return per A* batch that reaches them (27 returns for 3890 transitions at 10 m). The same costs, so
    the same plan; the search finds them in its table."""
    first = rm.out_ptr[start + 1] - rm.out_ptr[start] + 1
    s0, e0, d0 = np.zeros(first, np.int64), np.zeros(first, np.int64), np.zeros(first)
    n0 = kernels.allowed_successors(np.array([start_state], np.int64), rm.out_ptr, rm.dx, rm.dy, rm.length,
                                    heading_of, node_of, params, s0, e0, d0)
    states = np.append(e0[:n0], start_state)  # int64, as e0
    states = states[table.ptr[states] < 0]
    if not len(states):
        return
    room = int(np.sum(rm.out_ptr[node_of[states] + 1] - rm.out_ptr[node_of[states]]))
    table.grow(int(ints[6]), int(ints[6]) + room)
    kernels.alloc_slots(states, len(states), rm.out_ptr, node_of, table.ptr, table.cost, *table.kept(), ints)
    s_, e_, d_ = np.zeros(room, np.int64), np.zeros(room, np.int64), np.zeros(room)
    n = kernels.allowed_successors(states, rm.out_ptr, rm.dx, rm.dy, rm.length, heading_of, node_of, params, s_,
                                   e_, d_)
    if n == 0:
        return
    s_, e_, d_ = s_[:n], e_[:n], d_[:n]
    t0 = time.perf_counter()
    cost, keep = evaluate(s_, e_, d_)
    stats.cost_eval_s += time.perf_counter() - t0
    stats.transitions += n
    table.store(s_, e_, np.where(keep, cost, np.inf))


def route_bound(rm: Roadmap, start: int, start_state: int, table: TransitionTable,
                routes: Sequence[tuple[np.ndarray, np.ndarray]]) -> float:
    """The cheapest cost from the virtual start to the goal through a state of ``routes`` (see ``astar``): the
    start's transition into its edge start → n, that edge's transition into a route state leaving n (both read
    from ``table``: the start batch filled them; NaN: not allowed), and the route's cost on from that state. inf
    if none connects."""
    lo, hi = int(rm.out_ptr[start]), int(rm.out_ptr[start + 1])
    p0 = int(table.ptr[start_state])
    best = np.inf
    if hi == lo or p0 < 0:
        return best
    run = rm.dst[lo:hi]  # sorted: edges are in (src, dst) order
    for states, to_go in routes:
        if not len(states):
            continue
        node = rm.src[states]
        k = np.minimum(np.searchsorted(run, node), hi - lo - 1)
        p1 = table.ptr[lo + k]
        ok = (run[k] == node) & (p1 >= 0)
        if not ok.any():
            continue
        k, p1, states, node, to_go = k[ok], p1[ok], states[ok], node[ok], to_go[ok]
        total = table.cost[p0 + k] + table.cost[p1 + states - rm.out_ptr[node]] + to_go
        total = total[~np.isnan(total)]
        if len(total):
            best = min(best, float(total.min()))
    return best


def _unwind(best_state: int, start_state: int, parent: np.ndarray, step: np.ndarray,
            stats: SearchStats) -> SearchResult:
    """The path from the virtual start to the incumbent, by parents, with the cost of each transition."""
    states, costs = [], []
    s = best_state
    while s != start_state:
        states.append(s)
        costs.append(float(step[s]))
        s = int(parent[s])
    states.reverse()
    costs.reverse()
    return SearchResult(states=[-1] + states, step_costs=costs, total_cost=float(sum(costs)), stats=stats)
