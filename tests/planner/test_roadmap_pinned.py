"""roadmap.py pinned with literal expectations (issue 18): the edge-length rule 0.5 m ≤ |e| ≤ 2.5 m with both ends
included (and tested in float32, as documented), the edges of a hand-drawn roadmap over a 0.1 m terrace (within the
spec's climb, beyond the baseline's step tolerance) with their lengths, headings, deltas and CSR pointers, the same
edges when a query's nodes are inserted into a cached roadmap (with ``base_of`` −1 for the inserted edges), the
candidate-pair limit, the field dtypes the Roadmap documents, and the feature chunking with its ``check()`` calls."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from s3d_planner.core import roadmap as R
from s3d_planner.core.roadmap import (
    CALL_CHUNK,
    FEATURE_CHUNK,
    Roadmap,
    RoadmapTooLarge,
    build_roadmap,
    candidate_pairs,
    fast_segment_features,
    insert_nodes,
    pair_features,
)
from s3d_shared.capability import PROVISIONAL
from s3d_shared.maps import MapCanvas
from s3d_shared.traversal import segment_features

#: 6 x 3 m, flat (z = 0) for x < 2 m and a 0.1 m terrace for x >= 2 m: within PROVISIONAL's climbs (0.2 m up,
#: 0.3 m down), beyond its step tolerance (0.05 m, the obstacle-avoidance baseline's limit).
TERRACE = MapCanvas(6.0, 3.0).rect(2.0, 6.0, -1.0, 9.0, 0.1).build("terrace")
#: A (0.5, 1), B (1.5, 1) and D (1.5, 1.6) below the terrace, C (3, 1) on it; every pair is 0.6–2.5 m apart
#: (A–C exactly 2.5 m).
A, B, C, D = (0.5, 1.0), (1.5, 1.0), (3.0, 1.0), (1.5, 1.6)
#: Far from all of them (> 2.5 m): a node without edges.
E = (5.8, 2.8)
#: All twelve directed edges of A, B, C, D in (src, dst) order, and those that do not cross the terrace's edge.
ALL_EDGES = [(0, 1), (0, 2), (0, 3), (1, 0), (1, 2), (1, 3), (2, 0), (2, 1), (2, 3), (3, 0), (3, 1), (3, 2)]
FLAT_EDGES = [(0, 1), (0, 3), (1, 0), (1, 3), (3, 0), (3, 1)]


def edges(rm: Roadmap) -> list[tuple[int, int]]:
    return list(zip(rm.src.tolist(), rm.dst.tolist()))


def assert_geometry(rm: Roadmap, pts: list[tuple[float, float]]) -> None:
    """Each edge's length, heading and (dx, dy) from the node coordinates, written out per edge."""
    for e, (s, d) in enumerate(edges(rm)):
        dx, dy = pts[d][0] - pts[s][0], pts[d][1] - pts[s][1]
        assert rm.dx[e] == pytest.approx(dx, abs=1e-12) and rm.dy[e] == pytest.approx(dy, abs=1e-12), (s, d)
        assert rm.length[e] == pytest.approx(math.sqrt(dx * dx + dy * dy), abs=1e-12), (s, d)
        assert rm.heading[e] == pytest.approx(math.atan2(dy, dx), abs=1e-12), (s, d)


# ---- the edge-length rule -------------------------------------------------------------------------------------

FLAT6 = MapCanvas(6.0, 6.0).build("flat")
#: node 1 is 0.5 m from node 0, node 2 2.5 m in float32 (5.5 + 1e-9 is 5.5 in float32; in float64 the pair is
#: 2.500000001 m apart) and 2 m from node 1; node 3 is 0.49 m and node 4 2.51 m from node 0, neither a pair.
LENGTH_XY = np.array([(3.0, 3.0), (3.5, 3.0), (5.5 + 1e-9, 3.0), (3.0, 3.49), (3.0, 0.49)])
LENGTH_PAIRS = [(0, 1), (0, 2), (1, 2), (1, 3)]  # 1-3: 0.70 m; every other pair is < 0.5 or > 2.5 m
LENGTH_EDGES = [(0, 1), (0, 2), (1, 0), (1, 2), (1, 3), (2, 0), (2, 1), (3, 1)]


def test_pairs_exactly_0_5_m_and_2_5_m_apart_are_candidates_and_the_test_is_float32():
    rm = build_roadmap(FLAT6, LENGTH_XY, PROVISIONAL)
    iu, ju = candidate_pairs(LENGTH_XY)
    assert list(zip(iu.tolist(), ju.tolist())) == LENGTH_PAIRS
    assert iu.dtype.kind == "i" and ju.dtype.kind == "i"
    assert edges(rm) == LENGTH_EDGES


def test_the_float32_length_test_holds_along_y_too():
    # 5.5 + 2e-7 is 5.5 in float32: 2.5 m apart in float32, 2.5000002 m in float64 (squared: 6.250001, which
    # float32 keeps apart from 6.25)
    xy = np.array([(3.0, 3.0), (3.0, 5.5 + 2e-7)])
    iu, ju = candidate_pairs(xy)
    assert iu.tolist() == [0] and ju.tolist() == [1]
    rm, base_of = insert_nodes(build_roadmap(FLAT6, xy[:1], PROVISIONAL), FLAT6, xy[1:], PROVISIONAL)
    assert edges(rm) == [(0, 1), (1, 0)] and base_of.tolist() == [-1, -1]


def test_two_nodes_one_metre_apart_are_one_pair_and_one_node_is_none():
    iu, ju = candidate_pairs(np.array([(0.5, 1.0), (1.5, 1.0)]))
    assert iu.tolist() == [0] and ju.tolist() == [1]
    for xy in (np.zeros((1, 2)), np.zeros((0, 2))):
        iu, ju = candidate_pairs(xy)
        assert len(iu) == 0 and len(ju) == 0
        assert iu.dtype.kind == "i" and ju.dtype.kind == "i"
    rm = build_roadmap(TERRACE, np.array([A, B]), PROVISIONAL)
    assert edges(rm) == [(0, 1), (1, 0)] and rm.out_ptr.tolist() == [0, 1, 2]


def test_inserted_nodes_follow_the_same_length_rule_in_float32():
    base = build_roadmap(FLAT6, LENGTH_XY[:1], PROVISIONAL)
    assert base.n_edges == 0
    rm, base_of = insert_nodes(base, FLAT6, LENGTH_XY[1:], PROVISIONAL)
    assert edges(rm) == LENGTH_EDGES
    assert base_of.tolist() == [-1] * len(LENGTH_EDGES)
    assert rm.out_ptr.tolist() == [0, 2, 5, 7, 8, 8]  # node 4 has no edge


# ---- a hand-drawn roadmap ---------------------------------------------------------------------------------------


def test_the_terrace_roadmap_has_every_pair_both_ways_with_their_geometry_and_climbs():
    pts = [A, B, C, D]
    rm = build_roadmap(TERRACE, np.array(pts), PROVISIONAL)  # baseline=False by default: the skilled roadmap
    assert edges(rm) == ALL_EDGES
    assert rm.out_ptr.tolist() == [0, 3, 6, 9, 12]
    assert_geometry(rm, pts)
    # (climb up, climb down, gap, hurdle): onto the terrace (into C) 0.1 m up, off it 0.1 m down, else nothing
    up = np.float32(0.1)
    expect = {(s, d): ((up, 0) if d == 2 else (0, up) if s == 2 else (0, 0)) for s, d in ALL_EDGES}
    for e, sd in enumerate(edges(rm)):
        assert rm.obstacles[e, :2].tolist() == pytest.approx(expect[sd], abs=1e-6), sd
        assert rm.obstacles[e, 2:].tolist() == [0.0, 0.0], sd
    assert rm.obstacles.dtype == np.float32  # the features' own dtype (Roadmap's docstring)
    assert rm.src.dtype == rm.dst.dtype == rm.out_ptr.dtype == np.int64
    assert rm.xy.dtype == rm.length.dtype == rm.heading.dtype == np.float64


def test_the_baseline_roadmap_keeps_only_the_edges_below_the_terrace():
    rm = build_roadmap(TERRACE, np.array([A, B, C, D]), PROVISIONAL, baseline=True)
    assert edges(rm) == FLAT_EDGES
    assert rm.out_ptr.tolist() == [0, 2, 4, 4, 6]  # C (on the terrace) has no edge
    assert_geometry(rm, [A, B, C, D])


@pytest.mark.parametrize("baseline", [False, True])
def test_inserting_nodes_gives_the_edges_of_a_rebuild_and_marks_the_inserted_ones(baseline):
    pts = [A, B, C, D, E]
    base = build_roadmap(TERRACE, np.array([A, B]), PROVISIONAL, baseline=baseline)
    assert edges(base) == [(0, 1), (1, 0)]
    rm, base_of = insert_nodes(base, TERRACE, np.array([C, D, E]), PROVISIONAL, baseline=baseline)
    want = FLAT_EDGES if baseline else ALL_EDGES
    assert edges(rm) == want
    assert rm.n_nodes == 5
    per_node = [sum(s == i for s, _ in want) for i in range(5)]
    assert rm.out_ptr.tolist() == np.concatenate([[0], np.cumsum(per_node)]).tolist()
    assert rm.out_ptr[-1] == rm.out_ptr[-2]  # E, the last node, has no edge
    # the two base edges keep their ids (0 and 1); every edge into or out of C, D is inserted (-1)
    assert base_of.tolist() == [{(0, 1): 0, (1, 0): 1}.get(sd, -1) for sd in want]
    assert_geometry(rm, pts)
    full = build_roadmap(TERRACE, np.array(pts), PROVISIONAL, baseline=baseline)
    for name in ("src", "dst", "length", "heading", "dx", "dy", "obstacles", "out_ptr"):
        a, b = getattr(rm, name), getattr(full, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name


def test_a_roadmap_takes_its_fields_in_the_kernels_dtypes():
    rm = Roadmap(xy=np.array([[0, 0], [1, 0]], np.float32), src=np.array([0], np.int32),
                 dst=np.array([1], np.int32), length=[1.0], heading=np.zeros(1, np.float32),
                 dx=np.ones(1, np.float32), dy=np.zeros(1, np.float32), obstacles=np.zeros((1, 4), np.float32),
                 out_ptr=np.array([0, 1, 1], np.int32))
    for name in ("src", "dst", "out_ptr"):
        assert getattr(rm, name).dtype == np.int64, name
    for name in ("xy", "length", "heading", "dx", "dy"):
        assert getattr(rm, name).dtype == np.float64, name
    assert rm.obstacles.dtype == np.float32
    assert rm.n_nodes == 2 and rm.n_edges == 1


# ---- the candidate-pair limit -----------------------------------------------------------------------------------


def test_more_candidate_pairs_than_the_limit_is_refused_and_the_limit_itself_is_not(monkeypatch):
    xy = np.array([A, B, C, D])  # 6 pairs
    monkeypatch.setattr(R, "MAX_CANDIDATE_PAIRS", 6)
    assert build_roadmap(TERRACE, xy, PROVISIONAL).n_edges == 12
    monkeypatch.setattr(R, "MAX_CANDIDATE_PAIRS", 5)
    with pytest.raises(RoadmapTooLarge, match=r"^6 node pairs within 2\.5 m \(limit 5\)$"):
        build_roadmap(TERRACE, xy, PROVISIONAL)


# ---- feature chunks and check() -------------------------------------------------------------------------------

#: A 1 m segment over a 0.3 m wide, 1 m deep trench (x in [1.5, 1.8)): a 0.3 m gap at the default gap depth.
TRENCH = MapCanvas(4.0, 2.0).rect(1.5, 1.8, -1.0, 9.0, -1.0).build("trench")
TRENCH_XY = np.array([(1.2, 1.0), (2.2, 1.0)])


def assert_trench_gap(gap: np.ndarray) -> None:
    """The trench's width within one 0.1 m cell, the same for every segment (all are the same segment)."""
    assert np.all(gap == gap[0]) and abs(gap[0] - 0.3) <= 0.1, gap[:3]


class Counter:
    def __init__(self, deadline: float | None = None) -> None:
        self.calls = 0
        if deadline is not None:
            self.deadline = deadline

    def __call__(self) -> None:
        self.calls += 1


def test_one_call_chunk_or_fewer_is_one_feature_call_without_check_and_reads_the_gap_depth():
    n = CALL_CHUNK
    chk = Counter()
    f = pair_features(TRENCH, TRENCH_XY, np.zeros(n, np.int64), np.ones(n, np.int64), 0.15, chk)
    assert chk.calls == 0
    assert_trench_gap(f.gap_m)
    deep = pair_features(TRENCH, TRENCH_XY, np.zeros(1, np.int64), np.ones(1, np.int64), 1.5)
    assert deep.gap_m.tolist() == [0.0]  # 1 m deep is no gap when a gap must be 1.5 m deep


@pytest.mark.parametrize("deadline_s, calls", [(None, 2), (100.0, 2), (1.6, 2), (-1.0, 5), (0.5, 5)])
def test_call_chunks_with_a_check_before_each_and_single_feature_chunks_within_1_s_of_the_deadline(deadline_s, calls):
    n = 5 * FEATURE_CHUNK  # 81920: two CALL_CHUNKs (65536 + 16384) or five FEATURE_CHUNKs
    chk = Counter(None if deadline_s is None else time.perf_counter() + deadline_s)
    f = pair_features(TRENCH, TRENCH_XY, np.zeros(n, np.int64), np.ones(n, np.int64), 0.15, chk)
    assert chk.calls == calls
    assert len(f.gap_m) == n
    assert_trench_gap(f.gap_m)
    assert len(f.ground.slope_max_deg) == n and f.clear_rise_m is not None and len(f.clear_rise_m) == n


def test_build_roadmap_passes_its_check_and_gap_depth_to_the_features():
    class Stop(Exception):
        pass

    def stop() -> None:
        raise Stop

    # two clusters of 300 nodes, 1 m apart: 90000 candidate pairs, more than one CALL_CHUNK
    rng = np.random.default_rng(0)
    xy = np.concatenate([rng.uniform(0, 0.05, (300, 2)) + (1.0, 1.0), rng.uniform(0, 0.05, (300, 2)) + (2.0, 1.0)])
    with pytest.raises(Stop):
        build_roadmap(MapCanvas(4.0, 2.0).build("flat"), xy, PROVISIONAL, check=stop)
    # across the 0.3 m trench: a gap within PROVISIONAL's 0.3 m jump, both ways, with the gap feature
    rm = build_roadmap(TRENCH, TRENCH_XY, PROVISIONAL)
    assert edges(rm) == [(0, 1), (1, 0)]
    assert_trench_gap(rm.obstacles[:, 2])
    narrow = PROVISIONAL.model_copy(update={"max_gap_m": 0.25})
    assert build_roadmap(TRENCH, TRENCH_XY, narrow).n_edges == 0
    rm, base_of = insert_nodes(build_roadmap(TRENCH, TRENCH_XY[:1], narrow), TRENCH, TRENCH_XY[1:], narrow)
    assert rm.n_edges == 0 and len(base_of) == 0


# ---- the sample-position table --------------------------------------------------------------------------------


def test_features_equal_the_reference_from_a_cold_position_table_through_its_growth(monkeypatch):
    """Segments needing 2 to 251 samples (0.01 m cells), starting from an empty table: the features equal
    ``traversal.segment_features``'s, so every row of positions the kernel reads is right."""
    monkeypatch.setattr(R, "_LINSPACE", [], raising=False)
    t = MapCanvas(2.6, 0.6, 0.01).rect(1.0, 1.02, -1.0, 9.0, 0.12).rect(1.5, 1.56, -1.0, 9.0, -0.5).build("fine")
    for length in (0.005, 0.3, 0.63, 0.64, 0.65, 0.66, 1.3, 2.5):
        x0, y0 = np.array([0.05, 0.05]), np.array([0.3, 0.25])
        x1, y1 = x0 + length, y0 + np.array([0.0, 0.01])
        a, b = fast_segment_features(t, x0, y0, x1, y1, 0.15), segment_features(t, x0, y0, x1, y1, 0.15)
        for name in ("climb_up_m", "climb_down_m", "gap_m", "hurdle_m", "deviation_m", "deviation_end_m",
                     "clear_rise_m"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), (length, name)
        assert np.array_equal(a.ground.slope_max_deg, b.ground.slope_max_deg), length
        assert np.array_equal(a.ground.min_tread_m, b.ground.min_tread_m), length


def test_the_position_table_rows_are_float32_linspaces_kept_and_grown(monkeypatch):
    monkeypatch.setattr(R, "_LINSPACE", [])
    t = R._linspace_table(5)
    assert t.dtype == np.float32 and t.shape[0] == t.shape[1] and len(t) > 5
    for m in range(2, len(t)):
        assert np.array_equal(t[m, :m], np.linspace(0.0, 1.0, m, dtype=np.float32)), m
        assert not t[m, m:].any()
    assert not t[:2].any()
    top = len(t)  # one more than the table has rows for: grown
    g = R._linspace_table(top)
    assert len(g) > top and g.shape[0] == g.shape[1]
    assert np.array_equal(g[top, :top], np.linspace(0.0, 1.0, top, dtype=np.float32))
    assert R._linspace_table(3) is g and R._linspace_table(top) is g  # kept, never shrunk
