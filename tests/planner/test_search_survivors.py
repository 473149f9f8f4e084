"""search.py's mutation survivors pinned (group "search" of tools/mutate.py): the fresh transition table's layout
and its growth, the kernel parameters, the search's defaults, the open-list view handed to a prefetching cost
model, dropped transitions costed once, the route bound against a brute-force reference and on a hand-built table,
the rerun after a wrong bound (same search, same table, its work added up), and the bound's margin at any cost
scale. Expectations are literals from the rulebook (tests/planner/bruteforce.py) or computed here independently;
the work counts pinned as literals are those of the plain search on these small roadmaps."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from s3d_planner.core import kernels, search
from s3d_planner.core.search import (
    NoPath,
    SearchTimeout,
    TransitionTable,
    astar,
    backward_dijkstra,
    grown,
    patch_params,
    route_bound,
)
from s3d_shared.geometry import to_local, wrap_angle

from .bruteforce import MAX_TURN_RAD, in_patch
from .test_search_internals_pinned import LINE, Counting, _grid, _roadmap

GOAL_TOL_RAD = np.deg2rad(15.0)


def _cost(rm, scale: float = 1.0):
    """Length + 1 per transition + 0.5 per radian turned, times ``scale`` (lb per metre: ``scale``)."""
    def ev(s, e, d):
        return scale * (rm.length[e] + 1.0 + 0.5 * np.abs(d)), np.ones(len(e), bool)
    return ev


class Recording:
    """An evaluator that records every (state, edge) row, drops the rows ``drop(s, e)`` says, and otherwise costs
    like ``_cost``."""

    def __init__(self, rm, drop=lambda s, e: False, scale: float = 1.0, turn: float = 0.5) -> None:
        self.rm, self.drop, self.scale, self.turn, self.rows, self.calls = rm, drop, scale, turn, [], []

    def __call__(self, s, e, d):
        pairs = list(zip(s.tolist(), e.tolist(), strict=True))
        self.rows += pairs
        self.calls.append(set(pairs))
        keep = np.array([not self.drop(a, b) for a, b in pairs], bool)
        return self.scale * (self.rm.length[e] + 1.0 + self.turn * np.abs(d)), keep


def allowed(rm, start: int, start_heading: float, s: int) -> list[tuple[int, float]]:
    """(edge, turn) of every transition the rules allow from state ``s`` (the virtual start: ``rm.n_edges``),
    written out from the thesis' limits."""
    if s == rm.n_edges:
        n, psi = start, start_heading
    else:
        n, psi = int(rm.dst[s]), float(rm.heading[s])
    x, y = rm.xy[n]
    out = []
    for e in range(rm.out_ptr[n], rm.out_ptr[n + 1]):
        fwd, left = to_local(rm.xy[rm.dst[e], 0], rm.xy[rm.dst[e], 1], x, y, psi)
        delta = float(wrap_angle(rm.heading[e] - psi))
        if abs(delta) <= MAX_TURN_RAD + 1e-12 and in_patch(fwd, left):
            out.append((e, delta))
    return out


def dijkstra_states(rm, start, start_heading, goal, cost_of, goal_heading=None) -> float:
    """The optimum by plain Dijkstra over states; ``cost_of(s, e, delta)``: a cost, or None when dropped."""
    import heapq

    best = {rm.n_edges: 0.0}
    heap = [(0.0, rm.n_edges)]
    while heap:
        g, s = heapq.heappop(heap)
        if g > best[s]:
            continue
        if s != rm.n_edges and rm.dst[s] == goal and (
                goal_heading is None or abs(wrap_angle(rm.heading[s] - goal_heading)) <= GOAL_TOL_RAD):
            return g
        for e, d in allowed(rm, start, start_heading, s):
            c = cost_of(s, e, d)
            if c is not None and g + c < best.get(e, np.inf):
                best[e] = g + c
                heapq.heappush(heap, (g + c, e))
    return np.inf


class Spy:
    """``search.astar`` wrapped: the arguments of each call (the first is the test's, a second the rerun)."""

    def __init__(self, monkeypatch) -> None:
        self.calls: list[tuple[tuple, dict]] = []
        self.inner = search.astar
        monkeypatch.setattr(search, "astar", self)

    def __call__(self, *a, **kw):
        self.calls.append((a, kw))
        return self.inner(*a, **kw)


class KernelSpy:
    """``kernels.astar_step`` wrapped: (expansions, reused) at each DONE."""

    def __init__(self, monkeypatch) -> None:
        self.done: list[tuple[int, int]] = []
        inner = kernels.astar_step

        def step(*a):
            status = inner(*a)
            if status == kernels.DONE:
                ints = a[15]
                self.done.append((int(ints[4]), int(ints[7])))
            return status
        monkeypatch.setattr(kernels, "astar_step", step)


def route_of(plain, k: int = 2, scale: float = 1.0):
    """The plain plan's states from its ``k``-th on, with their true costs to go times ``scale``."""
    states = np.array(plain.states[k:], np.int64)
    into = np.asarray(plain.step_costs[k - 1:])
    return states, scale * (np.cumsum(into[::-1])[::-1] - into)


# --- the transition table and its growth -------------------------------------------------------------------------

def test_a_fresh_table_has_no_slots_and_keeps_nothing():
    node_of = np.append(LINE.dst, 0)
    t = TransitionTable(LINE, node_of)
    assert t.ptr.tolist() == [-1] * (LINE.n_edges + 1)  # one per state, the virtual start included
    assert t.base_of.tolist() == [-1] * (LINE.n_edges + 1) and t.gslot.tolist() == [-1] * LINE.n_nodes
    assert len(t.cost) == 4096
    base_of, kptr, kcost, bptr, bdst, gslot, gcost = t.kept()
    assert base_of is t.base_of and gslot is t.gslot
    assert [a.tolist() for a in (kptr, bptr, bdst)] == [[0]] * 3 and kcost.tolist() == [0.0] == gcost.tolist()
    t.grow(0)  # one more slot: twice the length plus 4096
    assert len(t.cost) == 3 * 4096
    t.cost[:5] = np.arange(5.0)
    t.grow(5, 40_000)
    assert len(t.cost) == 40_000 and t.cost[:5].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_grown_keeps_a_buffer_that_holds_enough_else_copies_into_a_larger_one():
    buf = np.arange(10)
    assert grown(buf, 3, 10) is buf and grown(buf, 3, 4) is buf
    out = grown(buf, 3, 11)
    assert out.dtype == buf.dtype and len(out) == 2 * 10 + 4096 and out[:3].tolist() == [0, 1, 2]
    assert len(grown(buf, 10, 9000)) == 9000
    assert len(grown(np.zeros(5000), 0, 5001)) == 14096


def test_patch_params_are_the_rulebook_limits():
    assert patch_params(1.5, 0.25, 8).tolist() == pytest.approx(
        [1.5, 0.25, np.cos(np.deg2rad(120.0)), 0.688, 3.44 - 0.688, 2.752 / 2, 8, 0])
    assert patch_params(1.0, 0.0, 4, 3)[7] == 3


def test_a_long_straight_edge_past_the_patch_front_is_never_taken():
    """Edges end inside the patch: 2.752 m ahead at most (3.44 m long, 0.688 m of it behind)."""
    rm = _roadmap([(0, 0), (2.9, 0), (1.4, 0.6), (2.9, 0.01)], [(0, 1), (0, 2), (2, 3), (3, 1)])
    ev = Recording(rm)
    r = astar(rm, 0, 0.0, 1, backward_dijkstra(rm, 1, 1.0), 1.0, ev, lb_per_m=1.0)
    e = {(int(s), int(d)): i for i, (s, d) in enumerate(zip(rm.src, rm.dst, strict=True))}
    assert r.states == [-1, e[0, 2], e[2, 3], e[3, 1]]
    assert all(b != e[0, 1] for _, b in ev.rows)


# --- the search's defaults, its stats and the open-list view ------------------------------------------------------

def test_the_defaults_are_batch_16_no_lower_bound_no_lookahead():
    rm = _grid()
    goal = rm.n_nodes - 1
    h = backward_dijkstra(rm, goal, 1.0)
    a_ev, b_ev = Counting(rm, 0.0), Counting(rm, 0.0)
    a = astar(rm, 0, 0.0, goal, h, 1.0, a_ev)
    b = astar(rm, 0, 0.0, goal, h, 1.0, b_ev, batch=16, lb_per_m=0.0, lookahead=0)
    assert a.states == b.states and (a_ev.calls, a_ev.rows) == (b_ev.calls, b_ev.rows)
    assert (a.stats.expansions, a.stats.transitions) == (b.stats.expansions, b.stats.transitions)
    assert a.stats.reused == 0 == b.stats.reused  # no cache: nothing reused
    c_ev, d_ev = Counting(rm, 0.0), Counting(rm, 0.0)  # batches of one: a lookahead would merge their evaluations
    c = astar(rm, 0, 0.0, goal, h, 1.0, c_ev, batch=1)
    d = astar(rm, 0, 0.0, goal, h, 1.0, d_ev, batch=1, lookahead=0)
    assert c.states == d.states and (c_ev.calls, c_ev.rows) == (d_ev.calls, d_ev.rows) == (43, 163)


class Prefetching(Recording):
    """Reads the open list the search hands it (``set_open``) at each call."""

    def __init__(self, rm) -> None:
        super().__init__(rm)
        self.view = None
        self.seen: list[tuple[np.ndarray, np.ndarray]] = []

    def set_open(self, view) -> None:
        self.view = view

    def __call__(self, s, e, d):
        states, f = self.view()
        self.seen.append((np.array(states), np.array(f)))
        return super().__call__(s, e, d)


def test_a_prefetching_cost_model_sees_the_open_list():
    rm = _grid()
    goal = rm.n_nodes - 1
    h = backward_dijkstra(rm, goal, 1.0)
    ev = Prefetching(rm)
    r = astar(rm, 0, 0.0, goal, h, 1.0, ev, batch=1, lb_per_m=1.0)
    assert ev.view is not None and r.stats.transitions == len(ev.rows)
    assert max(len(s) for s, _ in ev.seen) > 1
    node_of = np.append(rm.dst, 0)
    for states, f in ev.seen:
        assert len(states) == len(f)
        assert ((states >= 0) & (states <= rm.n_edges)).all()
        assert (f >= h[node_of[states]] - 1e-9).all()  # f = g + h, g >= 0
        assert all(f[(i - 1) // 2] <= f[i] for i in range(1, len(f)))  # a binary heap: its first is its least


# --- the start batch ---------------------------------------------------------------------------------------------

def test_a_start_whose_only_edge_is_allowed_costs_that_edge_on_in_the_first_batch():
    ev = Recording(LINE)
    astar(LINE, 0, 0.0, 3, backward_dijkstra(LINE, 3, 1.0), 1.0, ev, lb_per_m=1.0)
    e = {(int(s), int(d)): i for i, (s, d) in enumerate(zip(LINE.src, LINE.dst, strict=True))}
    start = LINE.n_edges
    assert ev.calls[0] == {(start, e[0, 1]), (e[0, 1], e[1, 2]), (e[0, 1], e[1, 4])}


def test_a_start_at_the_last_node():
    e = {(int(s), int(d)): i for i, (s, d) in enumerate(zip(LINE.src, LINE.dst, strict=True))}
    ev = Recording(LINE)
    r = astar(LINE, 5, -np.pi / 2, 2, backward_dijkstra(LINE, 2, 1.0), 1.0, ev, lb_per_m=1.0)
    assert r.states == [-1, e[5, 0], e[0, 1], e[1, 2]]
    assert ev.calls[0] == {(LINE.n_edges, e[5, 0]), (e[5, 0], e[0, 1])}


def test_a_single_allowed_start_transition_into_a_dead_end_is_still_costed():
    """From node 2 facing east only 2 -> 3 is allowed, and 3 leads only back (3 -> 0, a 180 degree turn): the
    start batch costs that one transition; the search then finds nothing."""
    ev = Recording(LINE)
    with pytest.raises(NoPath):
        astar(LINE, 2, 0.0, 5, backward_dijkstra(LINE, 5, 1.0), 1.0, ev, lb_per_m=1.0)
    assert ev.rows == [(LINE.n_edges, 3)]  # edge 3 is 2 -> 3


def _drop(s: int, e: int) -> bool:
    return (3 * s + e) % 4 == 0


def test_dropped_transitions_are_costed_once_and_never_taken():
    rm = _grid(6)
    goal = rm.n_nodes - 1
    start = 7  # (1, 1)
    ev = Recording(rm, _drop)
    r = astar(rm, start, 0.0, goal, backward_dijkstra(rm, goal, 1.0), 1.0, ev, lb_per_m=1.0)
    assert len(ev.rows) == len(set(ev.rows)) == r.stats.transitions
    assert any(_drop(s, e) for s, e in ev.rows if s == rm.n_edges)  # the start batch drops some too
    path = [rm.n_edges, *r.states[1:]]
    assert not any(_drop(a, b) for a, b in zip(path, path[1:], strict=False))
    want = dijkstra_states(rm, start, 0.0, goal, lambda s, e, d: None if _drop(s, e) else rm.length[e] + 1.0
                           + 0.5 * abs(d))
    assert r.total_cost == pytest.approx(want, rel=1e-12)
    # an admissible but inconsistent per-state heuristic re-opens states: their dropped transitions stay dropped
    node_of = np.append(rm.dst, start)
    h_state = backward_dijkstra(rm, goal, 1.0)[node_of] * (np.random.default_rng(2).uniform(0, 1, len(node_of)) > 0.5)
    for batch in (1, 4):
        ev = Recording(rm, _drop)
        r = astar(rm, start, 0.0, goal, h_state, 1.0, ev, lb_per_m=1.0, batch=batch, h_state=h_state)
        assert len(ev.rows) == len(set(ev.rows)) == r.stats.transitions
        assert r.total_cost == pytest.approx(want, rel=1e-12)


# --- the route bound ---------------------------------------------------------------------------------------------

def _bound_reference(rm, start, start_heading, routes, cost_of):
    best = np.inf
    for e1, d1 in allowed(rm, start, start_heading, rm.n_edges):
        c1 = cost_of(rm.n_edges, e1, d1)
        for e2, d2 in allowed(rm, start, start_heading, e1):
            for states, to_go in routes:
                for s, t in zip(states.tolist(), to_go.tolist(), strict=True):
                    if s == e2:
                        best = min(best, c1 + cost_of(e1, e2, d2) + t)
    return best


@pytest.mark.parametrize("start", [0, 9, 24, 35])
def test_the_route_bound_is_the_cheapest_two_transitions_into_a_route(start):
    rm = _grid(6)
    goal = 20
    rng = np.random.default_rng(start)
    ev = Recording(rm, _drop)
    table = TransitionTable(rm, np.append(rm.dst, start))
    with pytest.raises(NoPath):
        astar(rm, start, 0.3, goal, np.full(rm.n_nodes, np.inf), 1.0, ev, table=table)  # the start batch only
    routes = [(np.zeros(0, np.int64), np.zeros(0))]  # an empty route first: the others still count
    for _ in range(4):
        states = rng.choice(rm.n_edges, 40, replace=False)
        routes.append((states, rng.uniform(0.0, 5.0, 40)))
    far = np.flatnonzero(np.hypot(*(rm.xy[rm.src] - rm.xy[start]).T) > 3.0)  # routes out of reach go first
    routes.insert(1, (far[:5], np.zeros(5)))

    def cost_of(s, e, d):
        return np.inf if _drop(s, e) else rm.length[e] + 1.0 + 0.5 * abs(d)

    want = _bound_reference(rm, start, 0.3, routes, cost_of)
    assert np.isfinite(want)
    assert route_bound(rm, start, rm.n_edges, table, routes) == pytest.approx(want, rel=1e-12)
    # every start edge's own route, one at a time (the last of the start's edges included)
    for e1, _ in allowed(rm, start, 0.3, rm.n_edges):
        nxt = np.array([e for e, _ in allowed(rm, start, 0.3, e1)], np.int64)
        if len(nxt):
            one = [(nxt, np.ones(len(nxt)))]
            assert route_bound(rm, start, rm.n_edges, table, one) == pytest.approx(
                _bound_reference(rm, start, 0.3, one, cost_of), rel=1e-12)
    assert route_bound(rm, start, rm.n_edges, table, routes[:2]) == np.inf


def test_the_route_bound_from_a_start_with_no_edges_is_inf():
    table = TransitionTable(LINE, np.append(LINE.dst, 3))
    with pytest.raises(NoPath):
        astar(LINE, 3, 0.0, 5, backward_dijkstra(LINE, 5, 1.0), 1.0, Recording(LINE), table=table)
    # node 3's only edge 3 -> 0 faces back: a start at 3 facing west has it, one facing east nothing; node 5 is last
    rm = _roadmap([(0, 0), (1, 0), (2, 0)], [(0, 1), (1, 2)])
    t = TransitionTable(rm, np.append(rm.dst, 2))
    with pytest.raises(NoPath):
        astar(rm, 2, 0.0, 0, backward_dijkstra(rm, 0, 1.0), 1.0, Recording(rm), table=t)
    assert t.ptr[rm.n_edges] >= 0  # the start has its (no) slots
    assert route_bound(rm, 2, rm.n_edges, t, [(np.array([0, 1]), np.zeros(2))]) == np.inf


@pytest.mark.parametrize("first", ["start", "edge"])
def test_the_route_bound_on_a_hand_built_table(first):
    """LINE from node 1: start edges 1 -> 2 (slot 0) and 1 -> 4 (slot 1); route states 2 -> 3 and 4 -> 3. Slots
    at offset 0 are slots like any other."""
    e = {(int(s), int(d)): i for i, (s, d) in enumerate(zip(LINE.src, LINE.dst, strict=True))}
    start_state = LINE.n_edges
    t = TransitionTable(LINE, np.append(LINE.dst, 1))
    t.cost[:] = np.nan
    order = [start_state, e[1, 2], e[1, 4]] if first == "start" else [e[1, 4], e[1, 2], start_state]
    off = 0
    for s in order:
        t.ptr[s] = off
        off += 2 if s == start_state else 1  # node 1 has 2 out edges, nodes 2 and 4 one each
    t.cost[t.ptr[start_state]:t.ptr[start_state] + 2] = [1.0, 2.0]  # into 1 -> 2, into 1 -> 4
    t.cost[t.ptr[e[1, 2]]] = 10.0  # 1 -> 2 into 2 -> 3
    t.cost[t.ptr[e[1, 4]]] = 0.5  # 1 -> 4 into 4 -> 3
    routes = [(np.array([e[2, 3], e[4, 3]]), np.array([0.25, 0.75]))]
    assert route_bound(LINE, 1, start_state, t, routes) == 2.0 + 0.5 + 0.75
    t.cost[t.ptr[e[1, 4]]] = np.nan  # not allowed: only the way through 2 is left
    assert route_bound(LINE, 1, start_state, t, routes) == 1.0 + 10.0 + 0.25


# --- bounded searches: the margin, the weight, the rerun -----------------------------------------------------------

@pytest.mark.parametrize("scale", [2.0 ** -20, 1.0, 2.0 ** 20])
def test_an_exact_route_bounds_the_search_without_a_rerun_at_any_cost_scale(scale, monkeypatch):
    """Costs scaled by a power of two scale every sum exactly: the bounded search does the same work at each
    scale, in one run (the bound is a hair above the optimum: 1e-9 of it and 1e-12). Turns cost 10 per radian and
    the start faces the diagonal it takes: the first hops that turn have f above the optimum, and the bound keeps
    them off the second batch."""
    rm = _grid()
    goal = rm.n_nodes - 1
    h = backward_dijkstra(rm, goal, scale)
    plain_ev = Recording(rm, scale=scale, turn=10.0)
    plain = astar(rm, 8, np.pi / 4, goal, h, 1.0, plain_ev, lb_per_m=scale)
    states, to_go = route_of(plain)
    to_go *= 1.0 - 1e-11  # a hair below the truth (rounding): the margin covers it
    spy = Spy(monkeypatch)
    ev = Recording(rm, scale=scale, turn=10.0)
    r = search.astar(rm, 8, np.pi / 4, goal, h, 1.0, ev, lb_per_m=scale, routes=[(states, to_go)])
    assert len(spy.calls) == 1
    assert r.states == plain.states and r.total_cost == plain.total_cost
    assert (len(plain_ev.rows), plain.stats.expansions) == (174, 49)
    assert (len(ev.rows), r.stats.expansions) == (25, 5)


def test_a_route_ending_in_edge_0_is_a_plan_found(monkeypatch):
    """The plan ends in state 0 (edge 0 -> 1): an incumbent like any other, no rerun."""
    rm = _roadmap([(2, 0), (3, 0), (0, 0), (1, 0)], [(2, 3), (3, 0), (0, 1)])
    h = backward_dijkstra(rm, 1, 1.0)
    plain = astar(rm, 2, 0.0, 1, h, 1.0, _cost(rm), lb_per_m=1.0)
    assert plain.states[-1] == 0
    spy = Spy(monkeypatch)
    r = search.astar(rm, 2, 0.0, 1, h, 1.0, _cost(rm), lb_per_m=1.0, routes=[route_of(plain)])
    assert len(spy.calls) == 1 and r.states == plain.states and r.stats.expansions == plain.stats.expansions


@pytest.mark.parametrize("weight", [1.5, 2.0])
def test_routes_never_bound_a_weighted_search(weight, monkeypatch):
    rm = _grid()
    goal = rm.n_nodes - 1
    h = backward_dijkstra(rm, goal, 1.0)
    opt = astar(rm, 8, 0.0, goal, h, 1.0, _cost(rm), lb_per_m=1.0)
    plain_ev, ev = Recording(rm), Recording(rm)
    plain = astar(rm, 8, 0.0, goal, h, weight, plain_ev, lb_per_m=1.0)
    spy = Spy(monkeypatch)
    r = search.astar(rm, 8, 0.0, goal, h, weight, ev, lb_per_m=1.0, routes=[route_of(opt, scale=0.5)])
    assert len(spy.calls) == 1 and r.states == plain.states
    assert (r.stats.expansions, len(ev.rows)) == (plain.stats.expansions, len(plain_ev.rows))


class Timed(Counting):
    """``Counting`` that also sums the time spent inside it."""

    def __init__(self, rm) -> None:
        super().__init__(rm, 0.002)
        self.inside_s = 0.0

    def __call__(self, s, e, d):
        t0 = time.perf_counter()
        out = super().__call__(s, e, d)
        self.inside_s += time.perf_counter() - t0
        return out


def test_a_wrong_bound_reruns_the_same_search_on_the_same_table_and_adds_up_its_work(monkeypatch):
    rm = _grid()
    goal = rm.n_nodes - 2  # (5, 6), reached facing east
    h = backward_dijkstra(rm, goal, 1.0)
    args = dict(goal_heading=0.0, batch=4, lb_per_m=1.0, lookahead=2)
    node_of = np.append(rm.dst, 8)
    h_state = h[node_of] * 0.9
    plain = astar(rm, 8, 0.0, goal, h, 1.0, _cost(rm), h_state=h_state, **args)
    assert rm.heading[plain.states[-1]] == 0.0
    unheaded = astar(rm, 8, 0.0, goal, h, 1.0, _cost(rm), h_state=h_state, **{**args, "goal_heading": None})
    assert unheaded.total_cost < plain.total_cost  # the goal heading matters here
    states, to_go = route_of(plain)
    table = TransitionTable(rm, node_of)
    cancel = threading.Event()
    deadline = time.perf_counter() + 600.0
    ev = Timed(rm)
    spy = Spy(monkeypatch)
    kspy = KernelSpy(monkeypatch)
    r = search.astar(rm, 8, 0.0, goal, h, 1.0, ev, deadline=deadline, table=table, cancel=cancel, h_state=h_state,
                     routes=[(states, 0.1 * to_go)], **args)
    assert r.states == plain.states and r.total_cost == plain.total_cost
    assert len(spy.calls) == 2
    (a0, k0), (a1, k1) = spy.calls
    first, again = {**dict(zip(["rm", "start", "start_heading", "goal", "h", "weight", "evaluate"], a0)), **k0}, {
        **dict(zip(["rm", "start", "start_heading", "goal", "h", "weight", "evaluate", "goal_heading", "deadline",
                    "batch", "lb_per_m", "table", "cancel", "h_state"], a1)), **k1}
    for k in ("rm", "start", "start_heading", "goal", "h", "weight", "evaluate", "goal_heading", "deadline", "batch",
              "lb_per_m", "table", "cancel", "h_state", "lookahead"):
        assert again[k] is first[k] or again[k] == first[k], k
    assert not again.get("routes")
    assert len(kspy.done) == 2 and kspy.done[0][0] > 0 and kspy.done[1][0] > 0
    assert r.stats.expansions == kspy.done[0][0] + kspy.done[1][0]
    assert r.stats.reused == 0
    assert r.stats.transitions == ev.rows
    assert ev.inside_s <= r.stats.cost_eval_s <= time.perf_counter() - (deadline - 600.0)
    assert kspy.done[0][0] < r.stats.expansions


def test_a_rerun_costs_no_transition_twice_and_keeps_the_deadline(monkeypatch):
    rm = _grid(6)
    goal = rm.n_nodes - 1
    h = backward_dijkstra(rm, goal, 1.0)
    plain = astar(rm, 7, 0.0, goal, h, 1.0, Recording(rm, _drop), lb_per_m=1.0)
    ev = Recording(rm, _drop)
    r = astar(rm, 7, 0.0, goal, h, 1.0, ev, lb_per_m=1.0, routes=[route_of(plain, scale=0.1)])
    assert r.states == plain.states and len(ev.rows) == len(set(ev.rows)) == r.stats.transitions

    class Clock:  # the search's clock: past the deadline once the rerun starts
        now = 0.0

        @staticmethod
        def perf_counter():
            return Clock.now

    spy = Spy(monkeypatch)

    def late(*a, **kw):
        Clock.now = 10.0
        return spy.inner(*a, **kw)

    monkeypatch.setattr(search, "time", Clock)
    monkeypatch.setattr(search, "astar", late)
    with pytest.raises(SearchTimeout):
        spy.inner(rm, 7, 0.0, goal, h, 1.0, Recording(rm, _drop), deadline=5.0, lb_per_m=1.0,
                  routes=[route_of(plain, scale=0.1)])


def test_a_rerun_after_a_wrong_bound_returns_the_plain_plan():
    """It once started its slot count at 0 on the same table: its new states' slots overlapped the first run's,
    whose costs it then read for other transitions (5 of 108 wrongly bounded searches in a sweep came back wrong)."""
    rm = _grid(9)
    goal, start = 76, 72

    def ev(s, e, d):  # a cost that depends on the state too
        return rm.length[e] + 1.0 + 0.5 * np.abs(d) + 0.01 * (s % 7), np.ones(len(e), bool)

    h = backward_dijkstra(rm, goal, 1.0)
    plain = astar(rm, start, 0.0, goal, h, 1.0, ev, lb_per_m=1.0)
    low = astar(rm, start, 0.0, goal, h, 1.0, ev, lb_per_m=1.0, routes=[route_of(plain, scale=0.9)])
    assert low.total_cost == pytest.approx(plain.total_cost, rel=1e-12) and low.states == plain.states


def test_a_start_batch_larger_than_the_table_grows_it_first():
    """120 nodes all in front of a start facing east, every pair joined both ways: the start batch allocates
    119 × 120 slots (the first-hop states' and the start's), more than a fresh table's 4096 and its first growth's
    3 × 4096; each transition is still costed once, the start's in the first call."""
    rng = np.random.default_rng(5)
    xy = [(0.0, 0.0)] + [(float(x), float(y)) for x, y in zip(rng.uniform(0.3, 2.4, 119), rng.uniform(-1.2, 1.2, 119),
                                                              strict=True)]
    rm = _roadmap(xy, [(i, j) for i in range(120) for j in range(120) if i != j])
    goal = int(np.argmax(rm.xy[:, 0]))
    ev = Recording(rm)
    r = astar(rm, 0, 0.0, goal, backward_dijkstra(rm, goal, 1.0), 1.0, ev, lb_per_m=1.0)
    first_hop = [e for e, _ in allowed(rm, 0, 0.0, rm.n_edges)]
    assert len(first_hop) == 119
    want = {(rm.n_edges, e) for e in first_hop} | {(s, e) for s in first_hop for e, _ in allowed(rm, 0, 0.0, s)}
    assert ev.calls[0] == want
    assert len(ev.rows) == len(set(ev.rows)) == r.stats.transitions
    assert r.states[1:] == [goal - 1]  # straight there (edge 0 -> goal: node 0's out edges skip itself)


def test_kept_costs_reused_by_a_rerun_add_up(monkeypatch):
    """A table prefilled with kept costs (as a per-map cache's: here a kept roadmap equal to this one, every state
    kept with the costs of its allowed transitions): both runs of a wrongly bounded search reuse some, and the
    result reports their sum."""
    rm = _grid()
    goal, start = rm.n_nodes - 1, 8
    h = backward_dijkstra(rm, goal, 1.0)
    ev = _cost(rm)
    plain = astar(rm, start, 0.0, goal, h, 1.0, ev, lb_per_m=1.0)
    table = TransitionTable(rm, np.append(rm.dst, start))
    deg = np.diff(rm.out_ptr)[rm.dst]
    table.base_of = np.append(np.arange(rm.n_edges), -1)
    table.bptr, table.bdst = rm.out_ptr, rm.dst
    table.kptr = np.concatenate([[0], np.cumsum(deg)[:-1]]).astype(np.int64)
    table.kcost = np.full(int(deg.sum()), np.nan)
    for s in range(rm.n_edges):
        for e, d in allowed(rm, start, 0.0, s):
            table.kcost[table.kptr[s] + e - rm.out_ptr[rm.dst[s]]] = ev(np.array([s]), np.array([e]),
                                                                        np.array([d]))[0][0]
    kspy = KernelSpy(monkeypatch)
    r = astar(rm, start, 0.0, goal, h, 1.0, ev, lb_per_m=1.0, table=table, routes=[route_of(plain, scale=0.1)])
    assert r.total_cost == pytest.approx(plain.total_cost, rel=1e-12)
    assert len(kspy.done) == 2 and kspy.done[0][1] > 0 and kspy.done[1][1] > 0
    assert r.stats.reused == kspy.done[0][1] + kspy.done[1][1]
