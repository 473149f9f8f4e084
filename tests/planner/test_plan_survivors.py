"""The plan group's mutation survivors (bench/results/mutate.md, "plan: survivors") that change what a user sees:
a ``min_success`` query handed to the chance planner with all its arguments (map, cache, deadline, cancel); the
deadline and cancel event reaching the search, and its timeout and cancel errors (codes, statuses, details); the
phase timings in the stats; the heuristic's memo (a hit whatever the start heading, LRU of 8 heuristics and of 4
goals, as GET /v1/maps counts them) and its full backward Dijkstra against an independent one; the roadmap's
build time in the cache report. Small flat maps, so each plan stays well inside its budget under mutmut."""

from __future__ import annotations

import heapq
import threading
import time

import numpy as np
import pytest

from s3d_planner.core.cache import MapCache
from s3d_planner.core.evaluate import CostEvaluator, _union, nonzero_span
from s3d_planner.core.planner import PlanError, PlanQuery, _search, plan
from s3d_planner.core.roadmap import build_roadmap, insert_nodes
from s3d_shared.capability import PROVISIONAL
from s3d_shared.maps import MapCanvas

#: 4 x 4 m of flat ground; from (1, 2) to (3, 2) is one straight 2 m edge.
FLAT = MapCanvas(4.0, 4.0).build("flat4")
Q = dict(start=(1.0, 2.0, 0.0), goal=(3.0, 2.0), samples=40, seed=0)


# --- a min_success query goes to the chance planner, with the map, cache, deadline and cancel -------------------

def test_a_min_success_query_is_planned_by_the_chance_planner_on_the_given_cache(cap, analytical):
    cache = MapCache()
    r = plan(FLAT, cap, analytical, PlanQuery(**Q, objective="energy", min_success=0.5), cache=cache)
    assert r.stats["chance"]["min_success"] == 0.5
    assert r.stats["chance"]["binding"] is False  # flat ground: the cheapest plan succeeds with p > 0.99
    assert r.waypoints == [(1.0, 2.0, 0.0), (3.0, 2.0, 0.0)]
    assert r.energy_j == pytest.approx([120.0])
    rep = cache.report()  # the plan went through the cache it was given
    assert len(rep["roadmaps"]) == 1 and rep["misses"]["roadmap"] == 1 and rep["bytes"] > 0


def test_a_min_success_query_keeps_its_deadline_and_cancel(cap, analytical):
    q = PlanQuery(**Q, objective="energy", min_success=0.5)
    with pytest.raises(PlanError) as e:
        plan(FLAT, cap, analytical, q, deadline=time.perf_counter() - 1.0)
    assert e.value.code == "timeout" and e.value.status == 504
    ev = threading.Event()
    ev.set()
    with pytest.raises(PlanError) as e:
        plan(FLAT, cap, analytical, q, cancel=ev)
    assert e.value.code == "cancelled" and e.value.status == 499


# --- the search gets the plan's deadline and cancel event; its timeout and cancel become PlanErrors ---------------

def test_a_replacement_search_gets_the_plans_deadline_and_cancel_event_and_no_routes(cap, analytical):
    seen = {}

    def spy(rm, start, sh, goal, h, lb, evaluator, q, deadline, table, cancel):  # no ``routes``: those are A*'s
        seen.update(deadline=deadline, cancel=cancel)
        return _search(rm, start, sh, goal, h, lb, evaluator, q, deadline, table, cancel)

    ev = threading.Event()
    t = time.perf_counter()
    r = plan(FLAT, cap, analytical, PlanQuery(**Q, objective="energy"), deadline=t + 20.0, cancel=ev, search=spy)
    assert r.energy_j == pytest.approx([120.0])
    assert seen["cancel"] is ev
    assert t + 19.0 < seen["deadline"] <= t + 20.0  # the caller's deadline (it is earlier than start + 30 s)
    seen.clear()
    t = time.perf_counter()
    plan(FLAT, cap, analytical, PlanQuery(**Q, objective="energy", time_budget_s=5.0), search=spy)
    assert seen["cancel"] is None
    assert t < seen["deadline"] <= t + 5.5  # no deadline given: the start plus the query's budget


def _search_with(deadline=None, cancel=None):
    def run(rm, start, sh, goal, h, lb, evaluator, q, dl, table, cn):
        return _search(rm, start, sh, goal, h, lb, evaluator, q, dl if deadline is None else deadline, table,
                       cn if cancel is None else cancel)
    return run


def test_a_search_past_its_deadline_is_a_504_timeout_that_names_the_budget(cap, analytical):
    q = PlanQuery(**Q, objective="energy", time_budget_s=7.0)
    with pytest.raises(PlanError) as e:
        plan(FLAT, cap, analytical, q, search=_search_with(deadline=time.perf_counter() - 1.0))
    assert e.value.code == "timeout" and e.value.status == 504
    assert e.value.detail == \
        "planning exceeded its time budget of 7 s"


def test_a_cancelled_search_is_a_499(cap, analytical):
    ev = threading.Event()
    ev.set()
    with pytest.raises(PlanError) as e:
        plan(FLAT, cap, analytical, PlanQuery(**Q, objective="energy"), search=_search_with(cancel=ev))
    assert e.value.code == "cancelled" and e.value.status == 499
    assert e.value.detail == \
        "the plan was cancelled (its client went away)"


def test_a_deadline_passed_on_a_cached_roadmap_times_out_in_node_generation(cap, analytical):
    cache = MapCache()
    q = PlanQuery(**Q, objective="energy", time_budget_s=9.0)
    plan(FLAT, cap, analytical, q, cache=cache)
    with pytest.raises(PlanError) as e:
        plan(FLAT, cap, analytical, q, cache=cache, deadline=time.perf_counter() - 1.0)
    assert e.value.code == "timeout" and e.value.status == 504
    assert e.value.detail == \
        "node generation exceeded the time budget of 9 s (queue wait included)"


# --- the phase timings -----------------------------------------------------------------------------------------

def test_the_phase_timings_are_disjoint_parts_of_the_total_and_a_cached_roadmap_samples_nothing(cap, analytical):
    cache = MapCache()
    q = PlanQuery(**Q, objective="energy")
    t = time.perf_counter()
    cold = plan(FLAT, cap, analytical, q, cache=cache).stats
    wall = time.perf_counter() - t
    assert 0.0 < cold["sampling_s"] < wall
    assert 0.0 < cold["total_s"] <= wall
    parts = cold["sampling_s"] + cold["node_generation_s"] + cold["cost_evaluation_s"] + cold["search_s"]
    assert parts <= cold["total_s"]
    assert min(cold["node_generation_s"], cold["cost_evaluation_s"], cold["search_s"]) >= 0.0
    warm = plan(FLAT, cap, analytical, q, cache=cache).stats
    assert warm["cache"]["roadmap"] == "hit"
    assert warm["sampling_s"] == 0.0


# --- the heuristic's memo --------------------------------------------------------------------------------------

def test_the_heuristic_is_a_hit_for_the_same_start_point_whatever_its_heading(cap, analytical):
    cache = MapCache()
    plan(FLAT, cap, analytical, PlanQuery(**Q, objective="energy"), cache=cache)
    r = plan(FLAT, cap, analytical, PlanQuery(**{**Q, "start": (1.0, 2.0, 1.0)}, objective="energy"), cache=cache)
    assert r.stats["cache"]["heuristic"] == "hit"


def _entry(n: int = 4, step: float = 0.6):
    """A cached roadmap entry on an n x n grid of nodes ``step`` apart on flat ground."""
    t = MapCanvas(0.8 + step * n, 0.8 + step * n).build("grid")
    xy = np.array([(0.4 + step * i, 0.4 + step * j) for i in range(n) for j in range(n)])
    cache = MapCache()
    e, hit = cache.entry(("grid", "avoid", "s3d", len(xy), 0), t, PROVISIONAL, False, lambda: (xy, 0))
    assert not hit
    return cache, t, e


def _reference_h(rm, goal: int, lb: float) -> np.ndarray:
    """lb x the shortest edge-length distance from each node to ``goal`` (plain Dijkstra on reversed edges)."""
    into: dict[int, list[tuple[int, float]]] = {}
    for e in range(rm.n_edges):
        into.setdefault(int(rm.dst[e]), []).append((int(rm.src[e]), float(rm.length[e])))
    d = np.full(rm.n_nodes, np.inf)
    d[goal] = 0.0
    heap = [(0.0, goal)]
    while heap:
        dv, v = heapq.heappop(heap)
        if dv > d[v]:
            continue
        for u, w in into.get(v, ()):
            if dv + w < d[u]:
                d[u] = dv + w
                heapq.heappush(heap, (d[u], u))
    return d * lb


def test_with_two_inserted_nodes_besides_the_goal_the_heuristic_is_the_full_backward_dijkstra():
    cache, t, e = _entry()
    pts = np.array([(0.5, 0.6), (1.9, 0.7), (2.5, 2.4)])  # a start, another inserted node, the goal
    rm, _ = insert_nodes(e.base, t, pts, PROVISIONAL)
    goal = rm.n_nodes - 1
    for lb in (1.0, 60.0):
        h, hit = e.heuristic(rm, goal, lb, ("three", lb))
        assert hit is False
        want = _reference_h(rm, goal, lb)
        assert np.isfinite(want).all()
        np.testing.assert_allclose(h, want, rtol=1e-9, atol=1e-9)
        again, hit = e.heuristic(rm, goal, lb, ("three", lb))
        assert hit is True and np.array_equal(again, h)


def test_the_heuristics_are_kept_for_the_last_8_keys():
    cache, t, e = _entry(3)
    rm, _ = insert_nodes(e.base, t, np.array([(0.5, 0.6), (1.3, 0.5), (1.7, 1.8)]), PROVISIONAL)
    goal = rm.n_nodes - 1
    for i in range(9):
        assert e.heuristic(rm, goal, 1.0, ("k", i))[1] is False
    assert cache.report()["roadmaps"][0]["heuristics"] == 8
    for i in range(8, 0, -1):  # the last 8, newest first (a hit moves nothing out)
        assert e.heuristic(rm, goal, 1.0, ("k", i))[1] is True, i
    assert e.heuristic(rm, goal, 1.0, ("k", 0))[1] is False  # the oldest went first


def test_the_goal_heuristics_are_kept_for_the_last_4_goals():
    cache, t, e = _entry(3)
    rm, _ = insert_nodes(e.base, t, np.array([(0.5, 0.6), (1.7, 1.8)]), PROVISIONAL)  # a start and a goal
    goal = rm.n_nodes - 1
    for lb in (1.0, 2.0, 3.0, 4.0, 5.0):  # a goal heuristic per lower bound
        assert e.heuristic(rm, goal, lb, ("g", lb))[1] is False
    assert cache.report()["roadmaps"][0]["goal_heuristics"] == 4
    for lb in (5.0, 4.0, 3.0, 2.0):  # a new start key, the goal's Dijkstra reused
        h, reused = e.heuristic(rm, goal, lb, ("g2", lb))
        assert reused is True, lb
        np.testing.assert_allclose(h, _reference_h(rm, goal, lb), rtol=1e-9, atol=1e-9)
    assert e.heuristic(rm, goal, 1.0, ("g2", 1.0))[1] is False  # the oldest went first


def test_the_cache_report_shows_the_roadmaps_build_time():
    t0 = time.perf_counter()
    cache, _, _ = _entry(3)
    wall = time.perf_counter() - t0
    b = cache.report()["roadmaps"][0]["build_s"]
    assert 0.0 <= b <= wall + 1e-3


# --- the routes kept per goal (the ends of the last 8 plans there, for the last 4 goals) ---------------------------

def _routes(cache, model, start, goal) -> int:
    q = PlanQuery(start=start, goal=goal, samples=40, seed=0, objective="energy")
    return plan(FLAT, PROVISIONAL, model, q, cache=cache).stats["cache"]["routes"]


def test_the_routes_to_a_goal_are_the_last_8_plans_there_for_the_last_4_goals(analytical):
    cache = MapCache()
    g = (3.5, 3.5)
    seen = [_routes(cache, analytical, (0.4 + 0.13 * i, 0.4 + 0.3 * (i % 4), 0.0), g) for i in range(24)]
    # the kept routes (at most the last 8 plans' ends) and one more: the states a few kept transitions before them
    assert seen[0] == 0 and max(seen) == 9 and seen[-3:] == [9, 9, 9]
    for other in ((3.5, 3.0), (3.0, 3.5), (2.5, 3.5)):
        assert _routes(cache, analytical, (0.5, 0.5, 0.0), other) == 0
    assert _routes(cache, analytical, (0.5, 0.5, 0.0), g) == 9  # g is one of the last 4 goals
    new = (3.5, 2.5)
    assert _routes(cache, analytical, (0.5, 0.5, 0.0), new) == 0
    assert _routes(cache, analytical, (0.6, 0.5, 0.0), new) >= 1  # a fifth goal evicts an older one, not itself


# --- nonzero_span: the columns of float32 rows with a bit set, widening a span -----------------------------------

def test_nonzero_span_is_the_columns_with_a_bit_set_widening_the_given_span():
    rows = np.zeros((3, 7), np.float32)
    rows[0, 1] = 2.5
    rows[2, 3] = -1.0
    assert nonzero_span(rows, (0, 0)) == (1, 4)  # an empty span: just the rows' columns
    assert nonzero_span(rows, (5, 5)) == (1, 4)
    assert nonzero_span(rows, (2, 6)) == (1, 6)  # widened to hold both
    assert nonzero_span(rows, (0, 2)) == (0, 4)
    one = np.zeros((2, 7), np.float32)
    one[1, 3] = 0.5
    assert nonzero_span(one, (2, 5)) == (2, 5)  # inside the span already
    assert nonzero_span(one, (0, 0)) == (3, 4)
    neg = np.zeros((2, 7), np.float32)
    neg[0, 6] = -0.0  # −0.0 has its sign bit set
    assert nonzero_span(neg, (0, 0)) == (6, 7)
    assert nonzero_span(np.zeros((4, 7), np.float32), (2, 3)) == (2, 3)  # all +0.0: the span as given
    assert nonzero_span(np.zeros((0, 7), np.float32), (1, 2)) == (1, 2)


def test_the_union_of_two_spans_is_the_smallest_span_holding_both_an_empty_one_holding_nothing():
    assert _union((2, 5), (3, 7)) == (2, 7)
    assert _union((4, 5), (1, 3)) == (1, 5)  # (the columns between them too)
    assert _union((3, 3), (1, 2)) == (1, 2)  # empty: lo ≥ hi
    assert _union((1, 2), (4, 4)) == (1, 2)
    assert _union((6, 2), (0, 0)) == (0, 0)


# --- a patch model's contexts padded with zero rows ------------------------------------------------------------

class _PatchModel:
    """Needs patches; its context row is a literal function of the patch (its mean, max and min, and 1)."""

    needs_patches = True
    lb_energy_per_m = 10.0
    lb_time_per_m = 1.0

    def encode(self, patches, which=None):
        p = np.asarray(patches, np.float64).reshape(len(patches), -1)
        return np.stack([p.mean(axis=1), p.max(axis=1), p.min(axis=1), np.ones(len(p))], axis=1)

    def transition_costs(self, ctx, features, obstacles, which=None):
        n = len(features)
        return {"energy_j": 10.0 * features[:, 0], "time_s": features[:, 0], "success_p": np.full(n, 0.9)}


def test_a_patch_models_contexts_padded_are_the_same_rows_then_zero_rows():
    t = MapCanvas(3.2, 3.2).rect(1.4, 1.8, 1.4, 1.8, 0.12).build("box")
    xy = np.array([(0.4 + 0.6 * i, 0.4 + 0.6 * j) for i in range(5) for j in range(5)])
    base = build_roadmap(t, xy, PROVISIONAL)
    rm, _ = insert_nodes(base, t, np.array([(0.5, 0.6), (2.7, 2.6)]), PROVISIONAL)
    start = rm.n_nodes - 2
    ev = CostEvaluator(t, rm, _PatchModel(), "energy", None, 0, start, 0.0)
    states = np.array([rm.n_edges, 0, 3, 5, 0, 7, rm.n_edges - 1])
    plain = ev.contexts(states)
    assert plain.shape == (7, 4) and np.all(plain[:, 3] == 1.0)
    for pad in (7, 9, 16, 8, 40, 10):
        out = ev.contexts(states, pad_to=pad)
        assert out.shape == (pad, 4)
        np.testing.assert_array_equal(out[:7], plain)
        assert not out[7:].any()
    more = np.arange(12)
    want = ev.contexts(more)
    padded = ev.contexts(more, pad_to=20)
    np.testing.assert_array_equal(padded[:12], want)
    assert padded.shape == (20, 4) and not padded[12:].any()


class _InfoOnly:
    """A model as ``model_fingerprint`` sees it: ``info()`` and no nets."""

    def __init__(self, info: dict) -> None:
        self._info = info

    def info(self) -> dict:
        return self._info


def test_a_fingerprint_ignores_the_order_of_info_and_hashes_values_json_cannot_write():
    from pathlib import Path

    from s3d_planner.core.cache import model_fingerprint

    a = model_fingerprint(_InfoOnly({"kind": "predicted", "dir": Path("models/predictors"), "n": 3}))
    b = model_fingerprint(_InfoOnly({"n": 3, "dir": Path("models/predictors"), "kind": "predicted"}))
    assert a == b  # the same model, however its info() orders the keys
    assert a != model_fingerprint(_InfoOnly({"kind": "predicted", "dir": Path("models/other"), "n": 3}))
