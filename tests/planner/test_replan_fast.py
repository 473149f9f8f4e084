"""The replan's shortcuts (issue 14) give what the plain computations give: the context keys of a roadmap with
inserted nodes copied from the cached roadmap's, the inserted edges found from the CSR offsets."""

from __future__ import annotations

import numpy as np
import pytest

from s3d_planner.core.cache import inserted_edges
from s3d_planner.core.evaluate import context_keys, edge_key_of
from s3d_planner.core.roadmap import build_roadmap, insert_nodes
from s3d_planner.core.sampling import sample_nodes
from tests.helpers import clutter


@pytest.mark.parametrize("bins", [32, 7, 1])
def test_context_keys_from_the_cached_roadmaps_equal_the_plain_ones(cap, bins):
    m = clutter(3)
    xy, _ = sample_nodes(m, cap, 200, 0)
    base = build_roadmap(m, xy, cap)
    rng = np.random.default_rng(1)
    for _ in range(5):
        new = rng.uniform(0.5, 7.5, (2, 2))
        rm, base_of = insert_nodes(base, m, new, cap)
        ins = inserted_edges(base, rm)
        assert np.array_equal(ins, np.flatnonzero((base_of < 0) & (rm.src < base.n_nodes)))
        start = rm.n_nodes - 2
        plain = context_keys(rm, start, 0.7, bins)
        fast = context_keys(rm, start, 0.7, bins, (edge_key_of(base.dst, base.heading, bins), ins, base.out_ptr))
        assert all(np.array_equal(a, b) for a, b in zip(plain, fast, strict=True))


def test_the_lookahead_changes_which_calls_cost_a_transition_never_the_plan(cap, analytical, predicted, monkeypatch):
    from s3d_planner.core import kernels, planner
    from s3d_planner.core.cache import MapCache
    from s3d_planner.core.planner import PlanQuery, plan
    from s3d_planner.core.search import astar, backward_dijkstra

    from .test_cache import same
    from .test_search_internals_pinned import Counting, _grid

    rm = _grid(9)
    goal = rm.n_nodes - 1
    h = backward_dijkstra(rm, goal, 1.0)
    runs = {}
    for look in (0, 4, 16):
        ev = Counting(rm, 0.0)
        runs[look] = (astar(rm, 0, 0.0, goal, h, 1.0, ev, batch=2, lb_per_m=1.0, lookahead=look), ev)
    for look in (4, 16):
        assert runs[look][0].states == runs[0][0].states and runs[look][0].total_cost == runs[0][0].total_cost
        assert runs[look][0].stats.expansions == runs[0][0].stats.expansions
        assert runs[look][1].calls < runs[0][1].calls
    m = clutter(4)
    for model in (analytical, predicted):
        qs = [PlanQuery(start=(0.6 + d, 0.6, 0.3), goal=(7.4, 7.4), samples=250) for d in (0.0, 0.5)]
        got = {}
        for look in (0, planner.LOOKAHEAD):
            monkeypatch.setattr(planner, "LOOKAHEAD", look)
            cache = MapCache()
            got[look] = [plan(m, cap, model, q, cache=cache) for q in qs]
        for a, b in zip(got[0], got[planner.LOOKAHEAD], strict=True):
            same(a, b)
    # the Python body of the lookahead, once, on the grid (astar_step calls it compiled or not)
    monkeypatch.setattr(kernels, "_lookahead", kernels._lookahead.py_func)
    monkeypatch.setattr(kernels, "astar_step", kernels.astar_step.py_func)
    again = astar(rm, 0, 0.0, goal, h, 1.0, Counting(rm, 0.0), batch=2, lb_per_m=1.0, lookahead=4)
    assert again.states == runs[4][0].states and again.total_cost == runs[4][0].total_cost


def test_fresh_keys_lists_each_unread_unstored_key_once_with_its_first_f():
    from s3d_planner.core import kernels

    rng = np.random.default_rng(4)
    edge_key = rng.integers(0, 50, 300)
    row = np.where(rng.random(50) < 0.3, 1, -1)
    store_row = np.where(rng.random(50) < 0.3, 2, -1)
    states = rng.integers(0, 300, 400)
    f = rng.random(400)
    want_k, want_f = [], []
    for s, fs in zip(states, f, strict=True):
        k = edge_key[s]
        if row[k] < 0 and not (k < 40 and store_row[k] >= 0) and k not in want_k:
            want_k.append(int(k))
            want_f.append(fs)
    for fn in (kernels.fresh_keys, kernels.fresh_keys.py_func):
        seen = np.zeros(50, bool)
        out_k, out_f = np.empty(400, np.int64), np.empty(400)
        n = fn(states, f, edge_key, row, store_row, 40, seen, out_k, out_f)
        assert out_k[:n].tolist() == want_k and out_f[:n].tolist() == want_f and not seen.any()
