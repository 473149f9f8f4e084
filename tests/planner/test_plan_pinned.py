"""planner.py pinned with literal expectations (issue 18): a plan whose answer is computed by hand (one straight
2 m edge on flat ground: 60 J/m and 2 s/m, the PROVISIONAL analytical coefficients), its waypoints, costs, totals
and stats; what a second plan on the same cache reports; the error codes, statuses and details of bad queries, of
the deadline and cancel check, and of a search that no transition survives."""

from __future__ import annotations

import math
import re
import threading
import time

import numpy as np
import pytest

from s3d_planner.core.cache import MapCache, inserted_edges, model_fingerprint
from s3d_planner.core.evaluate import (
    NO_CONTEXT,
    ContextStore,
    CostEvaluator,
    context_keys,
    encode_fixed,
    fast_patches,
    transition_fixed,
)
from s3d_planner.core.planner import (
    PlanError,
    PlanQuery,
    PlanResult,
    check_query,
    deadline_check,
    objective_lower_bound,
    plan,
    planning_terrain,
)
from s3d_planner.core.roadmap import build_roadmap, insert_nodes
from s3d_shared.capability import PROVISIONAL
from s3d_shared.costs.analytical import AnalyticalCostModel, provisional_spec
from s3d_shared.costs.base import OUTPUTS
from s3d_shared.maps import MapCanvas
from s3d_shared.patch import extract_patches
from s3d_shared.terrain import TerrainMap

#: 4 x 4 m of flat ground.
FLAT = MapCanvas(4.0, 4.0).build("flat4")
#: From (1, 2) facing +x to (3, 2): 2 m straight ahead, one edge (every other route is longer and turns).
Q = dict(start=(1.0, 2.0, 0.0), goal=(3.0, 2.0), samples=40, seed=0)


def test_one_straight_edge_is_the_plan_and_its_costs_are_the_coefficients_times_its_length(cap, analytical):
    for objective, cost in (("energy", 120.0), ("time", 4.0)):
        r = plan(FLAT, cap, analytical, PlanQuery(**Q, objective=objective))
        assert r.waypoints == [(1.0, 2.0, 0.0), (3.0, 2.0, 0.0)]
        assert r.energy_j == pytest.approx([120.0]) and r.time_s == pytest.approx([4.0])
        assert r.objective_cost == pytest.approx(cost)
        assert len(r.success_p) == 1 and 0.99 < r.success_p[0] < 1.0
        assert r.totals == {"energy_j": pytest.approx(120.0), "time_s": pytest.approx(4.0),
                            "success_p": pytest.approx(r.success_p[0])}
    r = plan(FLAT, cap, analytical, PlanQuery(**Q, objective="success"))
    assert r.objective_cost == pytest.approx(-math.log(np.prod(r.success_p)), rel=1e-9)
    assert r.objective_cost > 0.0


def test_the_start_heading_is_reported_wrapped_and_each_waypoint_faces_along_its_edge(cap, analytical):
    q = PlanQuery(**{**Q, "start": (1.0, 2.0, 2 * math.pi)}, objective="energy")  # 2π: facing +x, wrapped to 0
    r = plan(FLAT, cap, analytical, q)
    assert r.waypoints[0] == (1.0, 2.0, pytest.approx(0.0, abs=1e-12))
    assert r.waypoints[1] == (3.0, 2.0, 0.0)
    back = plan(FLAT, cap, analytical, PlanQuery(start=(3.0, 2.0, math.pi), goal=(1.0, 2.0), samples=40, seed=0))
    assert back.waypoints == [(3.0, 2.0, pytest.approx(math.pi)), (1.0, 2.0, pytest.approx(math.pi))]
    assert back.energy_j == pytest.approx([120.0])


def test_the_stats_count_the_graph_and_the_cache_hits_of_a_second_plan(cap, analytical):
    cache = MapCache()
    q = PlanQuery(**Q, objective="energy", heading_bins=8)
    cold = plan(FLAT, cap, analytical, q, cache=cache)
    s = cold.stats
    assert s["nodes"] == 40 + 2  # the samples (no obstacle edge on flat ground: no crossing samples), start, goal
    assert s["crossing_samples"] == 0
    assert s["states"] == s["edges"] + 1 and s["edges"] > 0
    assert s["heading_bins"] == 8 and s["unknown_cells"] == 0
    assert s["patches_encoded"] == 0 and s["contexts_used"] == 0  # the analytical model reads no patch
    assert s["expansions"] >= 1 and s["transitions_evaluated"] >= 1
    assert s["cache"]["roadmap"] == "miss" and s["cache"]["heuristic"] == "miss"
    assert s["cache"]["bytes"] == cache.nbytes > 0
    assert 0.0 < s["free_fraction"] <= 1.0
    for k in ("sampling_s", "node_generation_s", "cost_evaluation_s", "search_s", "patch_encoding_s"):
        assert 0.0 <= s[k] <= s["total_s"], k
    warm = plan(FLAT, cap, analytical, q, cache=cache)
    assert warm.waypoints == cold.waypoints and warm.objective_cost == cold.objective_cost
    assert warm.stats["cache"]["roadmap"] == "hit" and warm.stats["cache"]["heuristic"] == "hit"
    assert warm.stats["cache"]["transitions_reused"] == 0  # its only transitions leave the (inserted) start
    assert cache.hits["heuristic"] == 1 and cache.misses["heuristic"] == 1


def test_unknown_cells_are_counted_and_avoided_or_walked_on(cap, analytical):
    h = np.zeros((40, 40), np.float32)
    h[:, 19:21] = np.nan  # a 0.2 m strip of unknown cells across the map at x = 1.9–2.1 m
    m = TerrainMap(h, 0.1, (0.0, 0.0), name="strip")
    walk = plan(m, cap, analytical, PlanQuery(**Q, objective="energy", unknown="traversable"))
    assert walk.stats["unknown_cells"] == 80
    assert walk.waypoints == [(1.0, 2.0, 0.0), (3.0, 2.0, 0.0)]  # filled with the heights around: flat
    with pytest.raises(PlanError) as e:
        plan(m, cap, analytical, PlanQuery(**Q, objective="energy", unknown="avoid"))
    assert e.value.code == "no_valid_path"  # a wall across the whole map
    assert planning_terrain(FLAT, "avoid") is FLAT and planning_terrain(FLAT, "traversable") is FLAT
    assert float(planning_terrain(m, "avoid").height_at(2.0, 2.0)) == pytest.approx(2.0)  # 2 m above the top
    assert float(planning_terrain(m, "traversable").height_at(2.0, 2.0)) == 0.0
    with pytest.raises(PlanError) as e:
        planning_terrain(FLAT, "ignore")
    assert (e.value.code, e.value.status) == ("validation_error", 422)
    assert e.value.detail == "unknown must be 'avoid' or 'traversable', got 'ignore'"


@pytest.mark.parametrize("start, goal, code, detail", [
    ((5.0, 2.0, 0.0), (3.0, 2.0), "start_outside_map",
     "start (5.000, 2.000) lies outside the map extent (0.0, 4.0, 0.0, 4.0)"),
    ((1.0, 2.0, 0.0), (3.0, -0.5), "goal_outside_map",
     "goal (3.000, -0.500) lies outside the map extent (0.0, 4.0, 0.0, 4.0)"),
    ((1.0, 2.0, 0.0), (1.0, 2.0), "start_is_goal", "start and goal coincide"),
])
def test_bad_endpoints_are_refused_with_their_code_and_detail(cap, analytical, start, goal, code, detail):
    q = PlanQuery(start=start, goal=goal, samples=40)
    with pytest.raises(PlanError) as e:
        plan(FLAT, cap, analytical, q)
    assert (e.value.code, e.value.status, e.value.detail) == (code, 422, detail)
    assert str(e.value) == detail and e.value.extra == {}


def test_occupied_endpoints_say_why_and_a_goal_a_micrometre_away_is_not_the_start(cap):
    m = MapCanvas(4.0, 4.0).rect(2.5, 3.5, 1.5, 2.5, 1.0).build("wall")  # a 1 m block around (3, 2)
    for q, which in ((PlanQuery(start=(3.0, 2.0, 0.0), goal=(1.0, 1.0)), "start"),
                     (PlanQuery(start=(1.0, 1.0, 0.0), goal=(3.0, 2.0)), "goal")):
        with pytest.raises(PlanError) as e:
            check_query(m, cap, q)
        assert e.value.code == f"{which}_occupied"
        assert e.value.detail.startswith(f"{which} (3.000, 2.000) is not standable: ")
    check_query(FLAT, cap, PlanQuery(start=(1.0, 2.0, 0.0), goal=(1.0 + 2e-6, 2.0)))  # no error


def test_the_deadline_check_names_its_phase_and_cancel_comes_first():
    chk = deadline_check(time.perf_counter() - 1.0, None, 2.0)
    with pytest.raises(PlanError) as e:
        chk("node generation")
    assert (e.value.code, e.value.status) == ("timeout", 504)
    assert e.value.detail == "node generation exceeded the time budget of 2 s (queue wait included)"
    with pytest.raises(PlanError) as e:
        chk()
    assert e.value.detail == "planning exceeded the time budget of 2 s (queue wait included)"
    far = time.perf_counter() + 100.0
    assert deadline_check(far, None, 100.0).deadline == far
    deadline_check(far, threading.Event(), 100.0)()  # neither cancelled nor late
    ev = threading.Event()
    ev.set()
    for d in (far, time.perf_counter() - 1.0):
        with pytest.raises(PlanError) as e:
            deadline_check(d, ev, 1.0)()
        assert (e.value.code, e.value.status) == ("cancelled", 499)
        assert e.value.detail == "the plan was cancelled (its client went away)"


def test_a_cancelled_or_late_plan_stops_with_its_code(cap, analytical):
    ev = threading.Event()
    ev.set()
    with pytest.raises(PlanError) as e:
        plan(FLAT, cap, analytical, PlanQuery(**Q), cancel=ev)
    assert (e.value.code, e.value.status) == ("cancelled", 499)
    with pytest.raises(PlanError) as e:
        plan(FLAT, cap, analytical, PlanQuery(**Q), deadline=time.perf_counter() - 1.0)
    assert (e.value.code, e.value.status) == ("timeout", 504)
    with pytest.raises(PlanError) as e:
        plan(FLAT, cap, analytical, PlanQuery(**Q, time_budget_s=1e-9))
    assert (e.value.code, e.value.status) == ("timeout", 504)
    assert "exceeded the time budget of 1e-09 s" in e.value.detail


@pytest.mark.parametrize("goal_heading, limits", [
    (None, "the turn limit (120°) and the patch rule or the success threshold (1)"),
    (math.pi / 2, "the turn limit (120°) and the patch rule or the goal heading (±15°) or the success threshold (1)"),
])
def test_a_threshold_no_transition_meets_names_every_rule_that_cut_the_routes(cap, analytical, goal_heading, limits):
    """The analytical success is below 1 on every transition: a threshold of 1 drops them all, though the roadmap
    connects start and goal."""
    with pytest.raises(PlanError) as e:
        plan(FLAT, cap, analytical, PlanQuery(**Q, success_threshold=1.0, goal_heading=goal_heading))
    assert (e.value.code, e.value.status) == ("no_valid_path", 422)
    assert e.value.detail == ("no sequence of allowed transitions reaches the goal, although the roadmap connects "
                              f"them: {limits} cut every route")


def test_the_objective_lower_bounds_are_the_models_per_metre_coefficients(analytical):
    assert objective_lower_bound(analytical, "energy") == 60.0
    assert objective_lower_bound(analytical, "time") == 2.0
    assert objective_lower_bound(analytical, "success") == 0.0


def test_plan_result_totals():
    r = PlanResult(waypoints=[], energy_j=[1.5, 2.0], time_s=[0.25, 0.5], success_p=[0.5, 0.8], objective_cost=0.0)
    assert r.totals == {"energy_j": 3.5, "time_s": 0.75, "success_p": pytest.approx(0.4)}
    empty = PlanResult(waypoints=[], energy_j=[], time_s=[], success_p=[], objective_cost=0.0)
    assert empty.totals == {"energy_j": 0.0, "time_s": 0.0, "success_p": 1.0}


# ---- evaluate.py: fixed-size batches, the context stores, the keys, the prefetch --------------------------------


class Recorder:
    """A cost model that records what it is given: a patch's context is (sum of its heights, the batch's size);
    a transition's energy is 10 × its length plus its context's first column plus 100 × |its turn|, its success
    0.5."""

    needs_patches = True
    lb_energy_per_m, lb_time_per_m = 10.0, 1.0

    def __init__(self, needs_patches: bool = True, sleep_s: float = 0.0) -> None:
        self.needs_patches, self.sleep_s = needs_patches, sleep_s
        self.encodes: list[tuple] = []
        self.transitions: list[tuple] = []

    def encode(self, patches, which=OUTPUTS):
        time.sleep(self.sleep_s)
        self.encodes.append((patches.shape, patches.dtype, which))
        n = len(patches)
        return np.stack([patches.reshape(n, -1).sum(1), np.full(n, n)], 1).astype(np.float32)

    def transition_costs(self, ctx, feats, obstacles, which=OUTPUTS):
        self.transitions.append((None if ctx is None else ctx.shape, feats.shape, feats.dtype,
                                 None if obstacles is None else (obstacles.shape, obstacles.dtype), which))
        c0 = ctx[:, 0] if ctx is not None and ctx.shape[1] and len(ctx) == len(feats) else 0.0
        n = len(feats)
        return {"energy_j": 10.0 * feats[:, 0] + c0 + 100.0 * np.abs(feats[:, 1]), "time_s": np.ones(n),
                "success_p": np.full(n, 0.5)}


def test_encode_fixed_encodes_zero_padded_chunks_of_64_and_keeps_the_rows_asked_for():
    patches = (np.arange(130, dtype=np.float32) + 1.0)[:, None, None] * np.ones((1, 2, 3), np.float32)
    rec = Recorder()
    out = encode_fixed(rec, patches, ("energy_j",))
    assert rec.encodes == [((64, 2, 3), np.float32, ("energy_j",))] * 3
    assert out.shape == (130, 2) and out.dtype == np.float32
    assert out[:, 0].tolist() == [6.0 * (i + 1) for i in range(130)]  # each patch's own sum: the padding is zeros
    assert out[:, 1].tolist() == [64.0] * 130
    empty = encode_fixed(rec, patches[:0], ("energy_j",))
    assert empty.shape[0] == 0 and empty.dtype == np.float32 and len(rec.encodes) == 3


def test_transition_fixed_pads_rows_to_64_for_patch_models_only_and_returns_n():
    rng = np.random.default_rng(0)
    feats = rng.uniform(0, 1, (70, 4)).astype(np.float32)
    obst = rng.uniform(0, 1, (70, 4)).astype(np.float32)
    ctx = rng.uniform(0, 1, (70, 2)).astype(np.float32)
    rec = Recorder()
    o = transition_fixed(rec, ctx, feats, obst, ("energy_j", "success_p"))
    assert rec.transitions[-1] == ((128, 2), (128, 4), np.float32, ((128, 4), np.float32),
                                   ("energy_j", "success_p"))
    assert o["energy_j"] == pytest.approx(10.0 * feats[:, 0] + ctx[:, 0] + 100.0 * feats[:, 1])  # cut back to 70
    assert {k: len(v) for k, v in o.items()} == {"energy_j": 70, "time_s": 70, "success_p": 70}
    transition_fixed(rec, ctx[:1], feats[:1], obst[:1], ("energy_j",))  # one row: its context is not padded
    assert rec.transitions[-1][:2] == ((1, 2), (64, 4))
    transition_fixed(rec, ctx[:2], feats[:2], obst[:2], ("energy_j",))
    assert rec.transitions[-1][:2] == ((64, 2), (64, 4))
    transition_fixed(rec, np.zeros((64, 2), np.float32), feats[:2], obst[:2], ("energy_j",))  # padded already
    assert rec.transitions[-1][:2] == ((64, 2), (64, 4))
    flat = Recorder(needs_patches=False)
    o = transition_fixed(flat, NO_CONTEXT, feats, obst, ("time_s",))
    assert flat.transitions[-1] == ((1, 0), (70, 4), np.float32, ((70, 4), np.float32), ("time_s",))
    assert len(o["time_s"]) == 70


def test_a_context_store_keeps_the_first_context_of_each_key():
    s = ContextStore(3000)
    assert s.row.tolist() == [-1] * 3000 and s.n == 0
    s.add(np.array([3]), np.array([[1.0, 2.0]], np.float32))
    s.add(np.array([3, 5, 7]), np.array([[9.0, 9.0], [3.0, 4.0], [5.0, 6.0]], np.float32))
    assert (s.row[3], s.row[5], s.row[7], s.n) == (0, 1, 2, 3)
    assert s.ctx[:3].tolist() == [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]] and s.ctx.dtype == np.float32
    s.add(np.array([3, 5]), np.array([[0.0, 0.0], [0.0, 0.0]], np.float32))  # neither is fresh
    s.add(np.zeros(0, np.int64), np.zeros((0, 2), np.float32))
    assert s.n == 3 and s.ctx[:3].tolist() == [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]
    keys = np.arange(1000, 2500)
    s.add(keys, np.stack([keys, -keys], 1).astype(np.float32))  # 1500 at once: grown past 1024
    assert s.n == 1503 and s.ctx[s.row[keys]].tolist() == np.stack([keys, -keys], 1).tolist()
    assert s.ctx[:3].tolist() == [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]] and s.ctx.dtype == np.float32
    assert (s.row[2500:] == -1).all() and s.nbytes == s.row.nbytes + s.ctx.nbytes
    bulk = ContextStore(2000)
    bulk.add(np.arange(1500), np.ones((1500, 2), np.float32))
    assert bulk.n == 1500


def grid_roadmap(n: int = 6, step: float = 0.6):
    """An n x n grid of nodes ``step`` apart on flat ground, plus a start and a goal inserted (the last two)."""
    t = MapCanvas(0.8 + step * n, 0.8 + step * n).build("grid")
    xy = np.array([(0.4 + step * i, 0.4 + step * j) for i in range(n) for j in range(n)])
    base = build_roadmap(t, xy, PROVISIONAL)
    rm, _ = insert_nodes(base, t, np.array([(0.5, 0.6), (0.3 + step * n, 0.2 + step * n)]), PROVISIONAL)
    return t, base, rm


def test_context_keys_are_the_nearest_heading_bin_of_each_state_or_the_state_itself():
    _, _, rm = grid_roadmap(3)
    start = rm.n_nodes - 2
    for bins in (1, 4):
        ek, kn, kh = context_keys(rm, start, 1.0, bins)
        assert kn.tolist() == [k // bins for k in range(rm.n_nodes * bins)]
        assert kh == pytest.approx([-math.pi + (k % bins) * 2 * math.pi / bins for k in range(rm.n_nodes * bins)])
        # the bin whose centre is nearest the heading (a tie rounds up), the start's last
        want = [int(d) * bins + int(math.floor((h + math.pi) / (2 * math.pi) * bins + 0.5)) % bins
                for d, h in zip(rm.dst, rm.heading)]
        assert ek.tolist() == want + [start * bins + (3 if bins == 4 else 0)]  # 1 rad: nearest π/2 of 4 bins
    ek, kn, kh = context_keys(rm, start, 1.0, 4)
    by_heading = {0.0: 2, math.pi: 0, -math.pi / 4: 2, -math.pi / 2: 1, math.pi / 4 + 0.01: 3, -3.0: 0}
    for e in range(rm.n_edges):
        h = float(rm.heading[e])
        for ref, b in by_heading.items():
            if abs(h - ref) < 1e-9:
                assert ek[e] == rm.dst[e] * 4 + b, (h, ek[e] % 4)
    ek, kn, kh = context_keys(rm, start, 1.0, 0)
    assert ek.tolist() == list(range(rm.n_edges + 1))
    assert kn.tolist() == rm.dst.tolist() + [start] and kh.tolist() == rm.heading.tolist() + [1.0]


def test_a_roadmap_entry_keeps_a_context_store_only_for_binned_headings(cap, analytical):
    cache = MapCache()
    plan(FLAT, cap, analytical, PlanQuery(**Q), cache=cache)
    entry = next(iter(cache._entries.values()))
    assert entry.context_store("fp", ("energy_j",), 0) is None
    one = entry.context_store("fp", ("energy_j",), 1)
    assert one is not None and len(one.row) == entry.base.n_nodes
    assert entry.context_store("fp", ("energy_j",), 1) is one
    assert len(entry.context_store("fp", ("energy_j",), 8).row) == 8 * entry.base.n_nodes


def one_state_per_key(ev, states) -> list[int]:
    by_key: dict[int, int] = {}
    for st in states:
        by_key.setdefault(int(ev.edge_key[st]), int(st))
    return list(by_key.values())


def encoded_keys(ev) -> set[int]:
    return set(np.flatnonzero(ev.row >= 0).tolist())


def test_contexts_of_base_nodes_come_from_the_store_and_the_inserted_ones_are_not_stored():
    t, base, rm = grid_roadmap(12)
    bins, start = 32, rm.n_nodes - 2
    store = ContextStore(base.n_nodes * bins)
    rec = Recorder()
    ev = CostEvaluator(t, rm, rec, "energy", None, bins, start, -math.pi, store=store, n_base=base.n_nodes)
    states = np.arange(rm.n_edges)
    keys = ev.edge_key[states]
    base_states = states[keys < base.n_nodes * bins]
    stored = np.unique(ev.edge_key[base_states])
    assert len(stored) > 1100
    store.add(stored, np.stack([stored, np.zeros(len(stored))], 1).astype(np.float32))  # a context = its key
    ctx = ev.contexts(base_states)
    assert ctx.dtype == np.float32 and ctx[:, 0].tolist() == ev.edge_key[base_states].tolist()
    assert ev.encoded == 0 and rec.encodes == [] and ev.n_ctx == len(stored)
    # the start state's key is the first one past the base keys (node n_base, heading −π: bin 0)
    assert ev.edge_key[rm.n_edges] == base.n_nodes * bins
    out = ev.contexts(np.array([rm.n_edges]))  # no open list: only the missing one, in a padded batch of 64
    assert ev.encoded == 1 and len(rec.encodes) == 1 and out[0, 1] == 64.0
    assert store.n == len(stored)  # an inserted node's context is not stored
    assert encoded_keys(ev) == set(stored.tolist()) | {base.n_nodes * bins}


def test_a_batch_is_topped_up_with_the_lowest_f_open_states_not_encoded_yet():
    t, base, rm = grid_roadmap(8)
    ev = CostEvaluator(t, rm, Recorder(), "energy", None, 0, rm.n_nodes - 2, 0.0)  # a context per state
    asked, opened = 0, list(range(1, 201))
    f = np.random.default_rng(5).permutation(200).astype(float)  # in no particular order
    ev.set_open(lambda: (np.array(opened, np.int64), f))
    ev.contexts(np.array([asked]))
    first = {asked} | {opened[i] for i in np.argsort(f)[:63]}
    assert ev.encoded == 64 and encoded_keys(ev) == first
    # 63 missing: topped up with one, the lowest-f open state not encoded yet (the encoded ones now lowest)
    opened2 = sorted(first) + list(range(201, 300))
    f2 = np.concatenate([np.zeros(len(first)), np.arange(99, 0, -1)])
    ev.set_open(lambda: (np.array(opened2, np.int64), f2))
    ev.contexts(np.arange(300, 363))
    assert ev.encoded == 128 and encoded_keys(ev) == first | set(range(300, 363)) | {299}
    ev.contexts(np.arange(400, 464))  # 64 missing: a full batch, nothing added
    assert ev.encoded == 192 and encoded_keys(ev) == first | set(range(300, 363)) | {299} | set(range(400, 464))


def test_stored_contexts_are_not_prefetched():
    t, base, rm = grid_roadmap(12)
    bins, start = 32, rm.n_nodes - 2
    store = ContextStore(base.n_nodes * bins)
    ev = CostEvaluator(t, rm, Recorder(), "energy", None, bins, start, -math.pi, store=store, n_base=base.n_nodes)
    states = one_state_per_key(ev, [s for s in range(rm.n_edges) if ev.edge_key[s] < base.n_nodes * bins])
    in_store, fresh = states[:50], states[50:400]
    store.add(ev.edge_key[in_store], np.ones((50, 2), np.float32))
    asked, opened = fresh[0], fresh[1:]
    view = np.array(in_store + [rm.n_edges] + opened, np.int64)  # stored first (lowest f), then the start
    f = np.concatenate([np.full(50, -1.0), [0.0], np.arange(len(opened), 0, -1)])
    ev.set_open(lambda: (view, f))
    ev.contexts(np.array([asked]))
    want = {int(ev.edge_key[asked]), base.n_nodes * bins} | {int(ev.edge_key[s]) for s in opened[-62:]}
    assert ev.encoded == 64 and encoded_keys(ev) == want


def test_encoding_time_adds_up_over_calls():
    t, base, rm = grid_roadmap(3)
    rec = Recorder(sleep_s=0.02)
    t0 = time.perf_counter()
    ev = CostEvaluator(t, rm, rec, "energy", None, 0, rm.n_nodes - 2, 0.0)
    ev.contexts(np.array([0]))
    ev.contexts(np.array([1]))
    assert ev.encoded == 2 and len(rec.encodes) == 2
    assert 0.04 <= ev.encode_s <= time.perf_counter() - t0


def test_the_evaluator_costs_and_thresholds_transitions_through_the_model():
    t, base, rm = grid_roadmap(3)
    rec = Recorder()
    start = rm.n_nodes - 2
    es = np.arange(min(5, rm.n_edges))
    states = np.full(len(es), rm.n_edges)
    for thr, keep in ((None, True), (0.5, True), (0.51, False)):
        ev = CostEvaluator(t, rm, rec, "energy", thr, 0, start, 0.0)
        cost, k = ev(states, es, np.zeros(len(es)))
        assert k.tolist() == [keep] * len(es)
        ctx0 = float(fast_patches(t, rm.xy[start, 0], rm.xy[start, 1], 0.0).sum())
        assert cost == pytest.approx(10.0 * rm.length[es] + ctx0, rel=1e-6)
        assert rec.transitions[-1][4] == (("energy_j",) if thr is None else ("energy_j", "success_p"))
    ev = CostEvaluator(t, rm, rec, "success", None, 0, start, 0.0)
    cost, k = ev(states, es, np.zeros(len(es)))
    assert cost == pytest.approx([math.log(2.0)] * len(es)) and k.all()
    assert rec.transitions[-1][4] == ("success_p",)
    ev = CostEvaluator(t, rm, rec, "time", 0.2, 0, start, 0.0)
    ev(states, es, np.zeros(len(es)))
    assert rec.transitions[-1][4] == ("success_p", "time_s")


def test_the_evaluator_checks_its_deadline_and_stores_nothing_without_heading_bins():
    t, base, rm = grid_roadmap(3)
    start = rm.n_nodes - 2

    class Stop(Exception):
        pass

    def stop():
        raise Stop

    ev = CostEvaluator(t, rm, Recorder(), "energy", None, 8, start, 0.0, check=stop)
    with pytest.raises(Stop):
        ev(np.array([rm.n_edges]), np.array([0]), np.zeros(1))
    with pytest.raises(Stop):
        ev.contexts(np.array([0]))  # before each encoding batch
    store = ContextStore(base.n_nodes * 8)
    ev = CostEvaluator(t, rm, Recorder(), "energy", None, 0, start, 0.0, store=store, n_base=base.n_nodes)
    assert (ev.row == -1).all() and len(ev.row) == rm.n_edges + 1
    ev.contexts(np.arange(10))
    assert ev.encoded == 10 and store.n == 0  # exact headings (0 bins): nothing kept across plans
    ev = CostEvaluator(t, rm, Recorder(), "energy", None, 8, start, 0.0, store=store, n_base=base.n_nodes)
    assert (ev.row == -1).all() and len(ev.row) == rm.n_nodes * 8
    ev.contexts(np.arange(10))
    assert store.n == len({int(k) for k in ev.edge_key[:10] if k < base.n_nodes * 8}) > 0


def test_compiled_patches_read_a_map_with_an_offset_origin():
    m = MapCanvas(4.0, 3.0).rect(1.0, 2.0, 1.0, 2.0, 0.3).rect(3.0, 3.5, 0.0, 3.0, -0.4).build("x")
    shifted = TerrainMap(np.array(m.heights), m.resolution, (-2.5, 1.5), name="shifted")
    rng = np.random.default_rng(1)
    x, y, h = rng.uniform(-3.5, 2.5, 300), rng.uniform(0.5, 5.5, 300), rng.uniform(-4, 4, 300)
    got = fast_patches(shifted, x, y, h)
    assert np.array_equal(got, extract_patches(shifted, x, y, h))
    assert np.array_equal(got, fast_patches(m, x + 2.5, y - 1.5, h))  # the same ground under the same poses
    assert got.any()


def test_the_cache_report_lists_each_roadmap_and_its_sets(cap, analytical):
    cache = MapCache(max_bytes=10**9)
    q = PlanQuery(**Q, objective="energy", heading_bins=8)
    plan(FLAT, cap, analytical, q, cache=cache)
    plan(FLAT, cap, analytical, q, cache=cache)
    plan(FLAT, cap, analytical, PlanQuery(**{**Q, "goal": (3.0, 2.5), "seed": 3}, objective="time",
                                          planner="obstacle_avoidance", unknown="traversable"), cache=cache)
    r = cache.report()
    assert set(r) == {"bytes", "max_bytes", "roadmaps", "hits", "misses"}
    assert r["max_bytes"] == 10**9 and r["bytes"] == cache.nbytes
    assert r["hits"] == {"roadmap": 1, "heuristic": 1} and r["misses"] == {"roadmap": 2, "heuristic": 2}
    a, b = r["roadmaps"]
    keys = {"samples", "seed", "planner", "unknown", "nodes", "edges", "bytes", "build_s", "context_sets", "contexts",
            "transition_sets", "transitions", "heuristics", "goal_sets", "goal_heuristics"}
    assert set(a) == set(b) == keys
    assert (a["samples"], a["seed"], a["planner"], a["unknown"]) == (40, 0, "s3d", "avoid")
    assert (b["samples"], b["seed"], b["planner"], b["unknown"]) == (40, 3, "obstacle_avoidance", "traversable")
    entries = list(cache._entries.values())
    for row, e in zip((a, b), entries):
        assert (row["nodes"], row["edges"], row["bytes"]) == (e.base.n_nodes, e.base.n_edges, e.nbytes)
        assert row["nodes"] == 40 and row["edges"] > 0 and row["bytes"] > 0
        assert row["build_s"] == round(e.build_s, 4) and 0.0 <= row["build_s"]
        assert (row["context_sets"], row["contexts"]) == (0, 0)  # the analytical model reads no patch
        assert row["transition_sets"] == 1 and row["heuristics"] == 1 and row["goal_sets"] == 1
        assert row["transitions"] == sum(t.used for t in e.transitions.values())
        assert row["goal_heuristics"] == 1
    assert a["bytes"] + b["bytes"] == r["bytes"]


def test_inserted_edges_are_the_sample_nodes_edges_into_the_query_nodes():
    t, base, rm = grid_roadmap(4)
    m = base.n_nodes
    want = np.flatnonzero((rm.src < m) & (rm.dst >= m))
    assert len(want) > 3 and inserted_edges(base, rm).tolist() == want.tolist()
    far, _ = insert_nodes(base, t, np.array([(0.5, 0.6), (50.0, 50.0)]), PROVISIONAL)  # the second: no edge
    assert inserted_edges(base, far).tolist() == np.flatnonzero((far.src < m) & (far.dst >= m)).tolist()
    assert not (far.dst == m + 1).any()


def test_a_models_fingerprint_hashes_its_info_and_is_memoised_on_it(cap):
    a = AnalyticalCostModel(provisional_spec(cap))
    spec = provisional_spec(cap)
    spec["energy_j"]["coef"]["d"] = 61.0
    b = AnalyticalCostModel(spec)  # no nets: only its info tells it apart
    fa, fb = model_fingerprint(a), model_fingerprint(b)
    assert fa != fb and len(fa) == 16
    assert model_fingerprint(AnalyticalCostModel(provisional_spec(cap))) == fa
    assert a._s3d_fingerprint == fa
    a._s3d_fingerprint = "memo"
    assert model_fingerprint(a) == "memo"
    # one cache, two models: each plan is costed by its own model
    cache = MapCache()
    ra = plan(FLAT, cap, AnalyticalCostModel(provisional_spec(cap)), PlanQuery(**Q), cache=cache)
    rb = plan(FLAT, cap, b, PlanQuery(**Q), cache=cache)
    assert ra.objective_cost == pytest.approx(120.0) and rb.objective_cost == pytest.approx(122.0)


def test_the_report_costs_the_path_the_search_costed():
    """The Recorder's energy reads the context (the patch's height sum): the report re-encodes each transition's
    patch at its source pose, so its energies are the search's."""
    t = MapCanvas(5.0, 5.0).rect(2.0, 3.0, 0.0, 5.0, 0.1).rect(3.5, 4.0, 3.0, 5.0, 0.05).build("steps")
    xy = np.array([(0.5, 0.6), (1.5, 1.9), (2.5, 3.1), (3.6, 4.2), (4.4, 1.3), (1.2, 3.7)])
    base = build_roadmap(t, xy, PROVISIONAL)
    rm, _ = insert_nodes(base, t, np.array([(0.4, 2.5), (4.6, 4.6)]), PROVISIONAL)
    start = rm.n_nodes - 2
    last = rm.n_edges - 1  # a path through the last edge, whose heading the next turn reads
    into = int(np.flatnonzero(rm.dst == rm.src[last])[0])
    out = int(rm.out_ptr[rm.dst[last]])
    assert rm.out_ptr[rm.dst[last] + 1] > out
    for bins in (0, 8):
        ev = CostEvaluator(t, rm, Recorder(), "energy", None, bins, start, 0.3)
        path = [rm.n_edges, int(np.flatnonzero(rm.src == start)[0]), into, last, out]
        prev, nxt = np.array(path[:-1]), np.array(path[1:])
        ph = np.where(prev == rm.n_edges, 0.3, rm.heading[np.minimum(prev, rm.n_edges - 1)])
        delta = np.angle(np.exp(1j * (rm.heading[nxt] - ph)))
        cost, _ = ev(prev, nxt, delta)
        rep = ev.report(path)
        assert rep["energy_j"] == pytest.approx(cost.tolist(), rel=1e-6)
        assert len(set(np.round(cost, 6))) == len(cost) > 1  # distinct contexts: a wrong pose would show


def test_a_roadmap_over_the_pair_limit_is_roadmap_too_large(cap, analytical, monkeypatch):
    from s3d_planner.core import roadmap

    monkeypatch.setattr(roadmap, "MAX_CANDIDATE_PAIRS", 10)
    with pytest.raises(PlanError) as e:
        plan(FLAT, cap, analytical, PlanQuery(**Q))
    assert (e.value.code, e.value.status) == ("roadmap_too_large", 422)
    assert re.fullmatch(r"\d+ node pairs within 2\.5 m \(limit 10\): use fewer samples for this map", e.value.detail)
