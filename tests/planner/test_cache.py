"""Per-map planning caches (core/cache.py): warm plans equal cold ones, what invalidates each cache, the memory
bound, incremental start/goal insertion, and the compiled kernels against their Python bodies."""

import time

import numpy as np
import pytest

from s3d_planner.core import kernels
from s3d_planner.core.cache import MapCache, model_fingerprint
from s3d_planner.core.planner import PlanQuery, plan
from s3d_planner.core.roadmap import build_roadmap, candidate_pairs, insert_nodes
from s3d_planner.core.sampling import sample_nodes
from s3d_planner.core.search import backward_dijkstra
from s3d_shared.costs.predicted import random_provisional
from s3d_shared.maps import MapCanvas
from s3d_shared.rules import MAX_EDGE_M, MIN_EDGE_M
from s3d_shared.traversal import segment_features, traversable
from tests.helpers import clutter


def query(**kw):
    base = dict(start=(0.6, 0.6, 0.3), goal=(7.4, 7.4), samples=250, seed=0, objective="energy")
    return PlanQuery(**{**base, **kw})


#: float32 rounding of one transition's costs: the CNN (oneDNN) and the heads' matmuls (BLAS) may pick another
#: kernel for another batch size on some CPUs, and a cached plan costs its transitions in other batches than a fresh
#: one (measured on an AMD EPYC: 1-2e-6 absolute on the raw outputs, 3e-11 relative on plan totals). A wrong cost,
#: a wrong edge or a wrong heading bin is orders of magnitude above it.
ROUNDING = 1e-6


def same(a, b):
    """The same plan: the same waypoints, exactly, and the same costs to float32 rounding (``ROUNDING``)."""
    assert a.waypoints == b.waypoints
    assert a.objective_cost == pytest.approx(b.objective_cost, rel=ROUNDING)
    for k in ("energy_j", "time_s", "success_p"):
        assert len(getattr(a, k)) == len(getattr(b, k))
        assert getattr(a, k) == pytest.approx(getattr(b, k), rel=ROUNDING), k


@pytest.mark.parametrize("model_name", ["analytical", "predicted"])
def test_warm_plans_equal_cold_plans(model_name, cap, request):
    model = request.getfixturevalue(model_name)
    m = clutter(1)
    cache = MapCache()
    q = query()
    cold = plan(m, cap, model, q, cache=cache)
    assert cold.stats["cache"]["roadmap"] == "miss"
    # other work on the same cache: other starts, another objective, w = 2, a threshold
    for other in (query(start=(1.0, 0.7, 1.0)), query(objective="time"), query(heuristic_weight=2.0),
                  query(start=(0.9, 1.2, 0.0), success_threshold=0.5)):
        same(plan(m, cap, model, other, cache=cache), plan(m, cap, model, other))  # warm == fresh cache
    warm = plan(m, cap, model, q, cache=cache)
    same(warm, cold)
    assert warm.stats["cache"]["roadmap"] == "hit" and warm.stats["cache"]["heuristic"] == "hit"
    assert warm.stats["cache"]["transitions_reused"] > 0
    assert warm.stats["transitions_evaluated"] < cold.stats["transitions_evaluated"]
    if model.needs_patches:
        assert warm.stats["patches_encoded"] < cold.stats["patches_encoded"]
    # and with no cache at all (the planner builds a fresh one)
    same(plan(m, cap, model, q), cold)


def test_caches_are_keyed_by_model_settings_and_invalidated(cap, analytical):
    m = clutter(2)
    cache = MapCache()
    a, b = random_provisional(0), random_provisional(1)  # same info(), different weights
    assert model_fingerprint(a) != model_fingerprint(b) and model_fingerprint(a) == model_fingerprint(a)
    q = query()
    pa = plan(m, cap, a, q, cache=cache)
    pb = plan(m, cap, b, q, cache=cache)
    same(pb, plan(m, cap, b, q))  # b never read a's contexts or costs
    rep = cache.report()
    assert len(rep["roadmaps"]) == 1 and rep["roadmaps"][0]["context_sets"] == 2
    assert rep["roadmaps"][0]["transition_sets"] == 2
    assert rep["roadmaps"][0]["goal_sets"] == 2  # the goal transitions are per model too
    assert pa.objective_cost != pb.objective_cost
    plan(m, cap, analytical, q, cache=cache)  # no patches: no context set, its own transitions
    assert cache.report()["roadmaps"][0]["context_sets"] == 2
    assert cache.report()["roadmaps"][0]["transition_sets"] == 3
    assert cache.report()["roadmaps"][0]["goal_sets"] == 3
    lbs = {a.lb_energy_per_m, b.lb_energy_per_m, analytical.lb_energy_per_m}
    assert cache.report()["roadmaps"][0]["goal_heuristics"] == len(lbs)  # per goal and lower bound only
    # samples, seed, planner kind each key their own roadmap
    plan(m, cap, analytical, query(seed=1), cache=cache)
    plan(m, cap, analytical, query(samples=200), cache=cache)
    plan(m, cap, analytical, query(planner="obstacle_avoidance"), cache=cache)
    rep = cache.report()
    assert len(rep["roadmaps"]) == 4 and rep["misses"]["roadmap"] == 4 and rep["hits"]["roadmap"] == 2
    assert rep["bytes"] == cache.nbytes > 0
    cache.clear()
    assert cache.nbytes == 0 and plan(m, cap, analytical, q, cache=cache).stats["cache"]["roadmap"] == "miss"


def test_memory_bound_drops_the_least_recently_used_roadmaps(cap, analytical):
    m = clutter(3)
    cache = MapCache(max_bytes=1)  # nothing fits: only the newest entry is kept
    for seed in range(3):
        plan(m, cap, analytical, query(seed=seed), cache=cache)
        assert len(cache.report()["roadmaps"]) == 1 and cache.report()["roadmaps"][0]["seed"] == seed
    big = MapCache()
    for seed in range(3):
        plan(m, cap, analytical, query(seed=seed), cache=big)
    one = big.report()["roadmaps"][0]["bytes"]
    bounded = MapCache(max_bytes=int(2.5 * one))
    for seed in range(3):
        plan(m, cap, analytical, query(seed=seed), cache=bounded)
    assert [e["seed"] for e in bounded.report()["roadmaps"]] == [1, 2]
    assert bounded.nbytes <= 2.5 * one


def test_inserted_start_and_goal_get_exactly_their_traversable_edges(cap):
    m = clutter(4)
    xy, _ = sample_nodes(m, cap, 300, 0)
    base = build_roadmap(m, xy, cap)
    new = np.array([[0.6, 0.6], [4.0, 4.1]])
    rm, base_of = insert_nodes(base, m, new, cap)
    assert rm.n_nodes == base.n_nodes + 2
    kept = base_of >= 0
    for k in ("src", "dst", "length", "heading"):  # the base edges, unchanged, in order
        assert np.array_equal(getattr(rm, k)[kept], getattr(base, k)[base_of[kept]])
    assert np.all(np.diff(rm.src) >= 0)
    order_ok = (np.diff(rm.src) > 0) | (np.diff(rm.dst) > 0)
    assert order_ok.all()  # sorted by (src, dst), no duplicates
    assert np.array_equal(np.diff(rm.out_ptr), np.bincount(rm.src, minlength=rm.n_nodes))
    # the inserted edges are every traversable segment 0.5-2.5 m between a new node and any node
    allxy = rm.xy
    want = set()
    for j in range(base.n_nodes, rm.n_nodes):
        for i in range(j):
            d = np.hypot(*(allxy[j] - allxy[i]))
            if MIN_EDGE_M <= d <= MAX_EDGE_M:
                for a, b in ((i, j), (j, i)):
                    f = segment_features(m, allxy[[a], 0], allxy[[a], 1], allxy[[b], 0], allxy[[b], 1],
                                         cap.gap_depth_m)
                    if traversable(f, cap)[0]:
                        want.add((a, b))
    got = set(zip(rm.src[~kept].tolist(), rm.dst[~kept].tolist()))
    assert len(got ^ want) <= 0.02 * len(want)  # features sampled per batch: a boundary case may differ
    assert len(want) > 20


def test_candidate_pairs_are_the_pairs_in_range(cap):
    xy = np.random.default_rng(0).uniform(0, 6, (400, 2))
    iu, ju = candidate_pairs(xy)
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    ref_i, ref_j = np.nonzero(np.triu((d >= MIN_EDGE_M) & (d <= MAX_EDGE_M), 1))
    assert np.array_equal(iu, ref_i) and np.array_equal(ju, ref_j)
    assert candidate_pairs(xy[:1])[0].size == 0


def test_compiled_kernels_equal_their_python_bodies(cap, analytical, monkeypatch):
    """The numba kernels and their .py_func give the same heuristic and the same plan (and the Python bodies
    run under coverage)."""
    m = clutter(5)
    q = query()
    compiled = plan(m, cap, analytical, q)
    xy, _ = sample_nodes(m, cap, 250, 0)
    rm = build_roadmap(m, np.concatenate([xy, [[0.6, 0.6], [7.4, 7.4]]]), cap)
    h = backward_dijkstra(rm, rm.n_nodes - 1, 60.0)
    for name in ("heap_push", "heap_pop", "dijkstra_in", "successor_ok", "allowed_successors", "astar_step",
                 "store_costs", "merge_insert", "patches_nn"):
        monkeypatch.setattr(kernels, name, getattr(kernels, name).py_func)
    assert np.array_equal(backward_dijkstra(rm, rm.n_nodes - 1, 60.0), h)
    same(plan(m, cap, analytical, q), compiled)


def test_jit_falls_back_without_a_disk_cache(monkeypatch):
    import numba

    calls = []

    def njit(**kw):
        calls.append(kw)
        if kw.get("cache"):
            raise RuntimeError("cannot cache function: no locator available")
        return numba.njit(**kw)

    monkeypatch.setattr(kernels, "njit", njit)
    f = kernels.jit(lambda a: a + 1)
    assert f(1) == 2 and calls == [{"cache": True}, {"cache": False}]


def test_deadline_and_cancel_are_honoured_in_node_generation(cap, analytical):
    import threading

    from s3d_planner.core.planner import PlanError

    m = clutter(6, 20.0)
    q = query(goal=(19.0, 19.0), samples=3000, time_budget_s=0.05)
    t0 = time.perf_counter()
    with pytest.raises(PlanError) as e:
        plan(m, cap, analytical, q)
    took = time.perf_counter() - t0
    assert e.value.code == "timeout" and e.value.status == 504
    assert took < 1.0, took  # one feature chunk past the budget at most (seconds for the whole roadmap)
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(PlanError) as e:
        plan(m, cap, analytical, query(goal=(19.0, 19.0), samples=3000), cancel=cancel)
    assert e.value.code == "cancelled"
    with pytest.raises(PlanError) as e:  # an absolute deadline already past (a request that queued too long)
        plan(m, cap, analytical, query(goal=(19.0, 19.0)), deadline=time.perf_counter() - 1.0)
    assert e.value.code == "timeout"


def test_compiled_patches_equal_extract_patches():
    from s3d_planner.core.evaluate import fast_patches
    from s3d_shared.patch import extract_patches

    c = MapCanvas(6.0, 5.0).rect(2.0, 3.0, 1.0, 4.0, 0.4).rect(4.0, 4.5, 0.0, 5.0, -0.6)
    m = c.build("mixed")
    rng = np.random.default_rng(0)
    x, y, h = rng.uniform(-1, 7, 500), rng.uniform(-1, 6, 500), rng.uniform(-7, 7, 500)
    assert np.array_equal(fast_patches(m, x, y, h), extract_patches(m, x, y, h))
    compiled = kernels.patches_nn
    try:
        kernels.patches_nn = compiled.py_func  # the Python body, on a few poses
        assert np.array_equal(fast_patches(m, x[:8], y[:8], h[:8]), extract_patches(m, x[:8], y[:8], h[:8]))
    finally:
        kernels.patches_nn = compiled
    holes = np.array(m.heights)
    holes[10:30, 10:60] = np.nan
    from s3d_shared.terrain import TerrainMap

    t = TerrainMap(holes, m.resolution)
    assert np.array_equal(fast_patches(t, x, y, h), extract_patches(t, x, y, h))


def test_the_cached_heuristic_is_the_backward_dijkstra_of_the_whole_roadmap(cap, analytical):
    from s3d_planner.core.cache import dijkstra_inserted
    from s3d_planner.core.search import in_edges

    m = clutter(7)
    xy, _ = sample_nodes(m, cap, 250, 0)
    base = build_roadmap(m, xy, cap)
    rm, _ = insert_nodes(base, m, np.array([[0.6, 0.6], [7.4, 7.4]]), cap)
    in_ptr, in_src, order = in_edges(base)

    class Entry:
        pass

    e = Entry()
    e.base, e.in_ptr, e.in_src, e.in_len = base, in_ptr, in_src, base.length[order]
    for goal in (rm.n_nodes - 1, rm.n_nodes - 2, 5):
        assert np.array_equal(dijkstra_inserted(e, rm, goal, 60.0), backward_dijkstra(rm, goal, 60.0))


def test_chunked_features_equal_one_call(cap, monkeypatch):
    """pair_features in several calls (deadline checks between them) gives exactly one call's features."""
    from s3d_planner.core import roadmap

    m = clutter(8, 6.0)
    xy, _ = sample_nodes(m, cap, 700, 0)
    iu, ju = candidate_pairs(xy)
    assert len(iu) > 2 * roadmap.FEATURE_CHUNK
    whole = segment_features(m, xy[iu, 0], xy[iu, 1], xy[ju, 0], xy[ju, 1], cap.gap_depth_m)
    monkeypatch.setattr(roadmap, "CALL_CHUNK", roadmap.FEATURE_CHUNK)
    checks = []
    parts = roadmap.pair_features(m, xy, iu, ju, cap.gap_depth_m, check=lambda: checks.append(1))
    assert len(checks) >= 3
    assert np.array_equal(parts.as_array(), whole.as_array())
    assert np.array_equal(parts.deviation_m, whole.deviation_m) and np.array_equal(parts.clear_rise_m,
                                                                                   whole.clear_rise_m)
    assert np.array_equal(parts.ground.slope_max_deg, whole.ground.slope_max_deg)
    assert np.array_equal(parts.ground.riser_up_m, whole.ground.riser_up_m)
    for name in ("riser_up_end_m", "riser_down_start_m", "riser_up_oblique_m", "riser_down_oblique_m",
                 "riser_up_steep_m", "riser_down_steep_m", "gap_oblique_m"):
        assert np.array_equal(getattr(parts.ground, name), getattr(whole.ground, name)), name

    def near():  # a deadline under 1 s away: single segment_features chunks, the same features
        checks.append(2)

    near.deadline = time.perf_counter() + 0.5
    monkeypatch.setattr(roadmap, "CALL_CHUNK", 4 * roadmap.FEATURE_CHUNK)
    again = roadmap.pair_features(m, xy, iu, ju, cap.gap_depth_m, check=near)
    assert checks.count(2) == -(-len(iu) // roadmap.FEATURE_CHUNK)
    assert np.array_equal(again.as_array(), whole.as_array())


def test_warm_up_plans_with_every_model(cap, analytical, predicted, caplog):
    from s3d_planner import warmup

    warmup.start(cap, {"analytical": analytical, "predicted": predicted}).join(60)
    assert "warm-up plan failed" not in caplog.text


class Broken:
    needs_patches = False

    def __getattr__(self, name):
        raise RuntimeError("broken model")


def test_warm_up_logs_a_failing_model(cap, caplog):
    from s3d_planner import warmup

    warmup.warm_up(cap, {"broken": Broken()})
    assert "warm-up plan failed" in caplog.text


@pytest.mark.parametrize("model_name", ["analytical", "predicted"])
def test_replans_to_kept_goals_equal_fresh_plans(model_name, cap, request):
    """Replans from moved starts to a goal whose transitions the cache keeps (and to another goal, and back) equal
    plans on fresh caches; a repeated query then evaluates only the start's transitions."""
    model = request.getfixturevalue(model_name)
    m = clutter(9)
    cache = MapCache()
    queries = [query(start=(0.6 + dx, 0.6 + dy, 0.3)) for dx, dy in ((0, 0), (0.4, 0.1), (0.2, 0.7), (0.9, 0.3))]
    queries += [query(goal=(6.8, 1.2)), query(start=(1.0, 1.0, 1.2), goal=(6.8, 1.2)), query(start=(1.1, 0.9, 0.3)),
                query(start=(1.1, 0.9, 0.3), goal_heading=0.5), query(start=(1.1, 0.9, 0.3), objective="time")]
    for q in queries:
        same(plan(m, cap, model, q, cache=cache), plan(m, cap, model, q))
    assert cache.report()["roadmaps"][0]["goal_sets"] == 3  # energy to two goals, time to one
    q = queries[2]
    again = plan(m, cap, model, q, cache=cache)
    fresh = plan(m, cap, model, q)
    same(again, fresh)
    assert again.stats["transitions_evaluated"] < 0.5 * fresh.stats["transitions_evaluated"]


def test_merge_insert_is_np_insert():
    rng = np.random.default_rng(0)
    for dtype, cols in ((np.float64, 1), (np.float32, 4), (np.int64, 1)):
        base = rng.normal(size=(50, cols)).astype(dtype)
        pos = np.sort(rng.integers(0, 51, 12))
        ins = rng.normal(size=(12, cols)).astype(dtype)
        tail = rng.normal(size=(3, cols)).astype(dtype)
        want = np.concatenate([np.insert(base, pos, ins, axis=0), tail])
        for fn in (kernels.merge_insert, kernels.merge_insert.py_func):
            out = np.empty_like(want)
            fn(base, ins, tail, pos, out)
            assert np.array_equal(out, want)


def test_the_start_repaired_heuristic_is_the_full_backward_dijkstra(cap, monkeypatch):
    """Per goal, the Dijkstra over the samples and the goal is kept and a new start only repairs it: the same h as
    a full Dijkstra of the roadmap with that start, bit for bit, also where the start's edges bring nodes closer."""
    from s3d_planner.core.cache import RoadmapEntry, dijkstra_inserted
    from s3d_planner.core.search import in_edges

    m = clutter(10)
    xy, _ = sample_nodes(m, cap, 120, 0)  # sparse: a start often bridges nodes
    base = build_roadmap(m, xy, cap)
    in_ptr, in_src, order = in_edges(base)
    entry = RoadmapEntry(("k",), xy, 0, base, in_ptr, in_src, base.length[order], 0.0)
    rng = np.random.default_rng(0)
    repaired = 0
    for i in range(25):
        start = rng.uniform(0.5, 7.5, 2)
        rm, _ = insert_nodes(base, m, np.array([start, [7.4, 7.4]]), cap)
        goal = rm.n_nodes - 1
        h, reused = entry.heuristic(rm, goal, 60.0, (tuple(start), (7.4, 7.4), 60.0))
        assert reused == (i > 0)
        full = dijkstra_inserted(entry, rm, goal, 60.0)
        assert np.array_equal(h, full)
        without = dijkstra_inserted(entry, rm, goal, 60.0, skip=rm.n_nodes - 2)
        repaired += int(np.sum(full[:base.n_nodes] < without[:base.n_nodes]) > 0)
    assert repaired >= 3
    for name in ("heap_push", "heap_pop", "dijkstra_repair"):  # the repair kernel as Python
        monkeypatch.setattr(kernels, name, getattr(kernels, name).py_func)
    for _ in range(5):
        start = rng.uniform(0.5, 7.5, 2)
        rm, _ = insert_nodes(base, m, np.array([start, [7.4, 7.4]]), cap)
        h, _ = entry.heuristic(rm, rm.n_nodes - 1, 60.0, (tuple(start), (7.4, 7.4), 60.0))
        assert np.array_equal(h, dijkstra_inserted(entry, rm, rm.n_nodes - 1, 60.0))
