"""Replans bounded by earlier routes (issue 14: ``RoadmapEntry.routes`` and ``search.astar``'s ``routes``): a
replan to the same goal starts its search with an upper bound of the optimum taken from the ends of earlier plans,
evaluates fewer transitions, and returns exactly the plan a fresh cache gives; a wrong bound is dropped, and the
routes are keyed by the model, the objective and the goal (heading included)."""

from __future__ import annotations

import numpy as np
import pytest

from s3d_planner.core import search
from s3d_planner.core.cache import MapCache, RoadmapEntry
from s3d_planner.core.planner import PlanQuery, plan
from s3d_planner.core.search import astar, backward_dijkstra
from s3d_shared.costs.predicted import random_provisional
from tests.helpers import clutter

from .test_cache import same
from .test_search_internals_pinned import Counting, _grid

GOAL = (7.4, 7.4)


def query(start, **kw):
    return PlanQuery(**{**dict(start=start, goal=GOAL, samples=250, seed=0, objective="energy"), **kw})


def moves(m, cap, n: int, seed: int = 0):
    """Standable starts that walk from (0.8, 0.8) in steps of 0.3-1.0 m, up and right, within 3.5 m of the
    corner (away from the goal at the opposite one)."""
    from s3d_shared.semantics import why_not_standable

    rng = np.random.default_rng(seed)
    x, y = 0.8, 0.8
    out = []
    while len(out) < n:
        a, d = rng.uniform(0, np.pi / 2), rng.uniform(0.3, 1.0)
        nx, ny = x + d * np.cos(a), y + d * np.sin(a)
        if nx > 3.5 or ny > 3.5:
            nx, ny = 0.8, 0.8
        if not why_not_standable(m, cap, nx, ny):
            x, y = nx, ny
            out.append((x, y, 0.3))
    return out


@pytest.mark.parametrize("model_name", ["analytical", "predicted"])
def test_bounded_replans_equal_fresh_plans_and_cost_fewer_transitions(model_name, cap, request, monkeypatch):
    model = request.getfixturevalue(model_name)
    m = clutter(1)
    starts = [(0.6, 0.6, 0.3)] + moves(m, cap, 5)
    cache, unbounded = MapCache(), MapCache()
    with_routes = []
    for s in starts:
        warm = plan(m, cap, model, query(s), cache=cache)
        same(warm, plan(m, cap, model, query(s)))  # == a fresh cache (no routes)
        with_routes.append(warm)
    assert with_routes[0].stats["cache"]["routes"] == 0
    assert all(r.stats["cache"]["routes"] >= 1 for r in with_routes[1:])
    monkeypatch.setattr(RoadmapEntry, "routes_to", lambda *a: [])
    without = [plan(m, cap, model, query(s), cache=unbounded) for s in starts]
    for a, b in zip(with_routes, without, strict=True):
        same(a, b)
        # the same search, less of it costed: a batch may no longer carry states the bound cuts (f above it)
        assert a.stats["expansions"] <= b.stats["expansions"]
    assert (sum(r.stats["transitions_evaluated"] for r in with_routes)
            < sum(r.stats["transitions_evaluated"] for r in without))


def test_a_wrong_route_is_dropped_and_the_plan_is_the_same(cap, analytical):
    """Routes whose cost to go is far too low bound the search below its optimum: it finds nothing under the
    bound and searches again without it, and returns the fresh plan."""
    m = clutter(1)
    cache = MapCache()
    plan(m, cap, analytical, query((0.6, 0.6, 0.3)), cache=cache)
    (entry,) = cache._entries.values()
    for key, routes in entry.routes.items():
        entry.routes[key] = [(b, x, 0.01 * t) for b, x, t in routes]
    s = moves(m, cap, 1)[0]
    warm = plan(m, cap, analytical, query(s), cache=cache)
    assert warm.stats["cache"]["routes"] >= 1
    same(warm, plan(m, cap, analytical, query(s)))


def test_routes_are_kept_per_model_objective_and_goal(cap, analytical):
    m = clutter(2)
    cache = MapCache()
    a, b = random_provisional(0), random_provisional(1)  # same info(), different weights
    s0, s1 = (0.6, 0.6, 0.3), moves(m, cap, 1)[0]
    plan(m, cap, a, query(s0), cache=cache)
    assert plan(m, cap, a, query(s1), cache=cache).stats["cache"]["routes"] >= 1
    r = plan(m, cap, b, query(s1), cache=cache)  # another model never reads a's routes
    assert r.stats["cache"]["routes"] == 0
    same(r, plan(m, cap, b, query(s1)))
    for other in (query(s1, objective="time"), query(s1, goal_heading=0.7), query(s1, goal=(7.0, 7.4))):
        assert plan(m, cap, a, other, cache=cache).stats["cache"]["routes"] == 0
    # w = 2 keeps its routes but is never bounded by them (its plan depends on the incumbent it finds)
    w2 = query(s1, heuristic_weight=2.0)
    same(plan(m, cap, a, w2, cache=cache), plan(m, cap, a, w2))


def test_the_search_with_a_route_expands_the_same_states():
    """On a hand-built grid: the diagonal's end as a route, with its true cost to go, leaves the path as it was
    and costs fewer transitions; with a cost to go below the truth it still returns
    the optimum (the bound is dropped)."""
    rm = _grid()
    goal = rm.n_nodes - 1
    h = backward_dijkstra(rm, goal, 1.0)
    plain_ev = Counting(rm, 0.0)
    plain = astar(rm, 8, 0.0, goal, h, 1.0, plain_ev, lb_per_m=1.0)
    states = np.array(plain.states[2:], np.int64)  # after the start's first edge
    into = np.asarray(plain.step_costs[1:])  # the cost paid into each route state
    to_go = np.cumsum(into[::-1])[::-1] - into
    bounded_ev = Counting(rm, 0.0)
    bounded = astar(rm, 8, 0.0, goal, h, 1.0, bounded_ev, lb_per_m=1.0, routes=[(states, to_go)])
    assert bounded.states == plain.states and bounded.total_cost == plain.total_cost
    assert bounded.stats.expansions <= plain.stats.expansions
    assert bounded_ev.rows < plain_ev.rows
    low = astar(rm, 8, 0.0, goal, h, 1.0, Counting(rm, 0.0), lb_per_m=1.0, routes=[(states, 0.1 * to_go)])
    assert low.states == plain.states and low.total_cost == plain.total_cost
    # before the start batch filled the table, no route connects to the start
    assert search.route_bound(rm, 8, rm.n_edges, search.TransitionTable(rm, np.append(rm.dst, 8)),
                              [(states, to_go)]) == np.inf


def test_known_costs_to_go_follow_the_kept_transitions_back_from_the_routes(cap, analytical, monkeypatch):
    """``routes_to``'s last entry: states up to ``ROUTE_STEPS`` kept transitions before a route state, each with
    a cost it reaches the goal at: a kept transition's cost plus the known cost of the state it leads to (checked
    here link by link); the kernel's Python body gives the same."""
    from s3d_planner.core import kernels
    from s3d_planner.core.roadmap import insert_nodes

    m = clutter(1)
    cache = MapCache()
    for s in [(0.6, 0.6, 0.3)] + moves(m, cap, 2):
        plan(m, cap, analytical, query(s), cache=cache)
    (entry,) = cache._entries.values()
    (key,) = entry.routes
    base = entry.base
    rm, base_of = insert_nodes(base, m, np.array([moves(m, cap, 3)[2][:2], GOAL]), cap)
    got = entry.routes_to(rm, rm.n_nodes - 1, key)
    monkeypatch.setattr(kernels, "kept_to_go", kernels.kept_to_go.py_func)
    again = entry.routes_to(rm, rm.n_nodes - 1, key)
    assert all(np.array_equal(a, b) for x, y in zip(got, again, strict=True) for a, b in zip(x, y, strict=True))
    assert len(got) == len(entry.routes[key]) + 1
    known = np.full(base.n_edges, np.inf)
    for b_states, _, to_go in entry.routes[key]:
        np.minimum.at(known, b_states, to_go[:-1])
    states, to_go = got[-1]
    b = base_of[states]
    assert len(b) > 0 and (b >= 0).all() and (to_go < known[b]).all()
    known[b] = to_go
    kept = entry.transitions[key[:-2]]
    for s, t in zip(b, to_go, strict=True):  # a witness: s's kept transition into a state whose cost is known
        v = base.dst[s]
        slots = kept.cost[kept.ptr[s]:kept.ptr[s] + base.out_ptr[v + 1] - base.out_ptr[v]]
        assert np.any(slots + known[base.out_ptr[v]:base.out_ptr[v + 1]] <= t)
