"""The evaluator's shortcuts (issue 14) give what the plain computations give: the transition inputs written in
one compiled pass (``kernels.eval_inputs``), and a plan's report that reads the search's contexts for the
objective's nets and encodes only the other nets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from s3d_planner.core import kernels
from s3d_planner.core.evaluate import (
    ContextStore,
    CostEvaluator,
    encode_fixed,
    fast_patches,
    nonzero_span,
    transition_fixed,
)
from s3d_shared.costs.base import OUTPUTS, edge_features
from s3d_shared.geometry import wrap_angle

from .test_cache import ROUNDING
from .test_plan_pinned import grid_roadmap


def plain_outputs(ev: CostEvaluator, states: np.ndarray, es: np.ndarray, delta: np.ndarray) -> dict:
    """``CostEvaluator.outputs`` as numpy calls: features, obstacle rows and contexts, padded by
    ``transition_fixed``."""
    return transition_fixed(ev.model, ev.contexts(states), edge_features(ev.rm.length[es], delta),
                            ev.rm.obstacles[es], ev.which)


def plain_report(ev: CostEvaluator, states: list[int]) -> dict:
    """``CostEvaluator.report`` as it was: every net encodes the path's patches."""
    rm = ev.rm
    prev, nxt = np.array(states[:-1]), np.array(states[1:])
    prev_heading = np.where(prev == ev.start_state, ev.start_heading, rm.heading[np.minimum(prev, rm.n_edges - 1)])
    feats = edge_features(rm.length[nxt], wrap_angle(rm.heading[nxt] - prev_heading))
    keys = ev.edge_key[prev]
    nodes = ev.key_node[keys]
    ctx = encode_fixed(ev.model, fast_patches(ev.terrain, rm.xy[nodes, 0], rm.xy[nodes, 1], ev.key_heading[keys]),
                       OUTPUTS)
    o = transition_fixed(ev.model, ctx, feats, rm.obstacles[nxt], OUTPUTS)
    return {k: [float(v) for v in o[k]] for k in OUTPUTS}


def evaluators(predicted, rm, base, objective: str, threshold: float | None):
    """Evaluators over ``rm``: per-state contexts, binned ones, and binned ones backed by a part-filled store."""
    start = rm.n_nodes - 2
    yield CostEvaluator(base[0], rm, predicted, objective, threshold, 0, start, 0.4)
    yield CostEvaluator(base[0], rm, predicted, objective, threshold, 16, start, 0.4)
    store = ContextStore(base[1].n_nodes * 16)
    ev = CostEvaluator(base[0], rm, predicted, objective, threshold, 16, start, 0.4, store=store,
                       n_base=base[1].n_nodes)
    some = np.arange(0, rm.n_edges, 3)
    ev.outputs(some, rm.out_ptr[rm.dst[some]], np.zeros(len(some)))  # stores the base keys among them
    yield ev
    ev2 = CostEvaluator(base[0], rm, predicted, objective, threshold, 16, start, 0.4, store=store,
                        n_base=base[1].n_nodes)
    yield ev2  # (a fresh plan on the filled store: its base contexts read from there)


@pytest.mark.parametrize("objective,threshold", [("energy", None), ("time", 0.3), ("success", None)])
def test_the_compiled_inputs_give_the_plain_outputs(predicted, objective, threshold):
    t, base, rm = grid_roadmap(7)
    rng = np.random.default_rng(3)
    for ev in evaluators(predicted, rm, (t, base), objective, threshold):
        for n in (1, 63, 64, 65, 200):
            states = rng.integers(0, rm.n_edges + 1, n)
            es = rng.integers(0, rm.n_edges, n)
            delta = rng.uniform(-2.0, 2.0, n)
            fast = ev.outputs(states, es, delta)
            plain = plain_outputs(ev, states, es, delta)
            assert fast.keys() == plain.keys()
            for k in fast:
                assert np.array_equal(fast[k], plain[k]), (k, n)


@pytest.mark.parametrize("py", [False, True])
def test_eval_inputs_reports_missing_contexts_and_writes_nothing_then(py):
    fn = kernels.eval_inputs.py_func if py else kernels.eval_inputs
    length = np.array([1.0, 2.0, 3.0])
    obstacles = np.arange(12, dtype=np.float32).reshape(3, 4)
    edge_key = np.array([0, 1, 2, 3])
    row = np.array([-1, 0, -1, -1])  # key 0: stored, not read yet; key 1: an own context; 2, 3: missing
    store_row = np.array([1])
    own = np.array([[5.0, 5.0]], np.float32)
    stored = np.array([[7.0, 7.0], [8.0, 8.0]], np.float32)
    feats, obst, ctx = np.full((64, 4), 9, np.float32), np.full((64, 4), 9, np.float32), \
        np.full((64, 2), 9, np.float32)
    args = (length, obstacles, edge_key, row, store_row, 1, own, stored, feats, obst, ctx, 64, 0, 2)
    assert fn(np.array([0, 2, 3]), np.array([0, 1, 2]), np.zeros(3), *args) == 2
    assert (feats == 9).all() and (ctx == 9).all() and row.tolist() == [1, 0, -1, -1]  # the stored one read
    assert fn(np.array([0, 1]), np.array([2, 0]), np.array([0.5, -0.25]), *args) == 0
    assert feats[:2, :2].tolist() == [[3.0, 0.5], [1.0, -0.25]] and obst[:2].tolist() == [obstacles[2].tolist(),
                                                                                        obstacles[0].tolist()]
    assert ctx[:2].tolist() == [[8.0, 8.0], [5.0, 5.0]]
    assert (feats[2:] == 0).all() and (obst[2:] == 0).all() and (ctx[2:] == 0).all()
    ctx[:] = 9
    assert fn(np.array([0, 1]), np.array([2, 0]), np.array([0.5, -0.25]), *args[:-2], 1, 2) == 0  # column 1 only
    assert ctx[:2].tolist() == [[9.0, 8.0], [9.0, 5.0]] and (ctx[2:, 0] == 9).all() and (ctx[2:, 1] == 0).all()


def test_the_nonzero_span_covers_every_set_bit():
    rows = np.zeros((3, 6), np.float32)
    assert nonzero_span(rows, (0, 0)) == (0, 0) and nonzero_span(rows[:0], (2, 3)) == (2, 3)
    rows[1, 4] = -0.0  # a sign bit counts
    assert nonzero_span(rows, (0, 0)) == (4, 5)
    rows[2, 1] = 1e-45
    assert nonzero_span(rows, (0, 0)) == (1, 5) and nonzero_span(rows, (5, 6)) == (1, 6)
    store = ContextStore(10)
    store.add(np.array([3]), np.array([[0, 0, 2, 0]], np.float32))
    store.add(np.array([4]), np.array([[0, 1, 0, 0]], np.float32))
    assert store.span == (1, 3)


def test_outputs_equal_the_plain_ones_for_contexts_with_columns_of_every_sign(predicted):
    """Contexts whose live columns differ per row (a store filled by another plan, -0.0 entries, all-zero
    rows): the span-limited copy gives the plain rows."""
    t, base, rm = grid_roadmap(6)
    start = rm.n_nodes - 2
    store = ContextStore(base.n_nodes * 8)
    ev = CostEvaluator(t, rm, predicted, "energy", None, 8, start, 0.1, store=store, n_base=base.n_nodes)
    some = np.arange(0, rm.n_edges, 2)
    ev.outputs(some, rm.out_ptr[rm.dst[some]], np.zeros(len(some)))
    width = store.ctx.shape[1]
    keys = np.flatnonzero(store.row >= 0)
    store.ctx[store.row[keys[::3]], :] = 0.0  # all-zero rows
    store.ctx[store.row[keys[1::3]], width - 1] = -0.0
    store.span = nonzero_span(store.ctx[:store.n], (0, 0))
    ev2 = CostEvaluator(t, rm, predicted, "energy", None, 8, start, 0.1, store=store, n_base=base.n_nodes)
    rng = np.random.default_rng(8)
    for n in (5, 64, 130):
        states = rng.integers(0, rm.n_edges + 1, n)
        es, delta = rng.integers(0, rm.n_edges, n), rng.uniform(-1, 1, n)
        fast = ev2.outputs(states, es, delta)
        plain = plain_outputs(ev2, states, es, delta)
        assert all(np.array_equal(fast[k], plain[k]) for k in fast)


@pytest.mark.parametrize("objective,threshold", [("energy", None), ("time", 0.3), ("success", None)])
def test_the_report_reading_the_search_contexts_equals_the_plain_report(predicted, objective, threshold):
    t, base, rm = grid_roadmap(7)
    rng = np.random.default_rng(4)
    for ev in evaluators(predicted, rm, (t, base), objective, threshold):
        for n in (2, 3, 40, 80):
            states = [rm.n_edges] + rng.integers(0, rm.n_edges, n - 1).tolist()
            got, want = ev.report(states), plain_report(ev, states)
            assert got.keys() == want.keys()
            for k in want:  # the same numbers to float32 rounding (test_cache.ROUNDING: batch-size dependent BLAS)
                assert got[k] == pytest.approx(want[k], rel=ROUNDING), k
    assert not math.isnan(sum(ev.report([rm.n_edges, 0, 1])["energy_j"]))


def test_a_built_entry_keeps_the_in_edge_order_its_first_replan_sorted_for(cap, analytical):
    from s3d_planner.core.cache import MapCache
    from s3d_planner.core.planner import PlanQuery, plan
    from s3d_planner.core.search import in_edges
    from tests.helpers import clutter

    cache = MapCache()
    plan(clutter(2), cap, analytical, PlanQuery(start=(0.6, 0.6, 0.0), goal=(7.4, 7.4), samples=150), cache=cache)
    (entry,) = cache._entries.values()
    assert entry.in_edge is not None and np.array_equal(entry.in_edge, in_edges(entry.base)[2])
