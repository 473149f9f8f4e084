"""The no_valid_path detail, pinned word for word (issue 18): which limit is which, inclusive limits, the units, and
every branch of ``why_no_path`` on small hand-built roadmaps over real terrain. The limit names and the sentence
are the API's words (docs/architecture.md, ``no_valid_path``), so they are written out here, not imported."""

from __future__ import annotations

import numpy as np
import pytest

from s3d_planner.core import diagnose
from s3d_planner.core.diagnose import limit_violations, reached_from, why_no_path
from s3d_planner.core.roadmap import Roadmap
from s3d_shared.capability import CapabilitySpec
from s3d_shared.maps import MapCanvas
from s3d_shared.traversal import GroundFeatures, SegmentFeatures, segment_features

#: Distinct, exactly representable limits, so that one limit read for another shows.
CAP = CapabilitySpec(max_climb_up_m=0.25, max_climb_down_m=0.375, max_gap_m=0.5, max_hurdle_m=0.125,
                     step_tolerance_m=0.0625, max_slope_up_deg=16.0, max_slope_down_deg=24.0,
                     max_stair_riser_up_m=0.09375, max_stair_riser_down_m=0.15625, min_stair_tread_m=0.28125,
                     max_roughness_m=0.03125)

#: name: (limit, unit) in the order the detail ranks ties by; the slope across takes the gentler slope limit, the
#: steepest surface the steeper one, a wall within the clearance the higher of climb and hurdle.
GROUND_LIMITS = {
    "riser up": (0.25, "m"), "riser down": (0.375, "m"),
    "stair riser up": (0.09375, "m"), "stair riser down": (0.15625, "m"),
    "stair tread": (0.28125, "m (minimum)"),
    "slope up": (16.0, "°"), "slope down": (24.0, "°"), "slope across": (16.0, "°"), "steepest slope": (24.0, "°"),
    "roughness": (0.03125, "m"), "gap": (0.5, "m"), "hurdle": (0.125, "m"), "wall within the clearance": (0.25, "m"),
}
BASELINE = "flat-ground deviation (obstacle-avoidance baseline)"


def _features(limits: dict[str, float], tread: list[float], ground: bool = True) -> SegmentFeatures:
    """Three segments: [just over every limit, exactly at it, zero]; ``tread`` is the minimum-tread column."""
    def col(lim: float) -> np.ndarray:
        return np.array([lim + 0.5, lim, 0.0], np.float32)  # float32, as segment_features measures them

    g = None
    if ground:
        g = GroundFeatures(col(0.25), col(0.375), col(0.09375), col(0.15625), np.array(tread, np.float32),
                           col(16.0), col(24.0), col(16.0), col(0.03125), col(24.0))
    return SegmentFeatures(climb_up_m=col(0.25), climb_down_m=col(0.375), gap_m=col(0.5), hurdle_m=col(0.125),
                           deviation_m=col(0.0625), deviation_end_m=np.zeros(3), clear_rise_m=col(0.25) if ground
                           else None, ground=g)


@pytest.mark.parametrize("baseline", [False, True])
def test_every_ground_limit_by_name_limit_unit_and_inclusive_edge(baseline):
    out = limit_violations(_features({}, [0.28125 - 0.25, 0.28125, np.inf]), CAP, baseline)
    expected = dict(GROUND_LIMITS, **({BASELINE: (0.0625, "m")} if baseline else {}))
    assert list(out) == list(expected)
    for name, (lim, unit) in expected.items():
        mask, value, got_lim, got_unit = out[name]
        assert (got_lim, got_unit) == (lim, unit), name
        assert mask.tolist() == [True, False, False], name  # at the limit is allowed: limits are inclusive
        assert value.dtype == np.float64 and value.shape == (3,), name
    assert out["riser up"][1].tolist() == [0.75, 0.25, 0.0]
    assert out["stair tread"][1].tolist() == [0.03125, 0.28125, np.inf]  # the measured tread, not a flag


def test_without_real_ground_features_the_obstacle_limits_are_the_climbs():
    f = _features({}, [0.0, 0.0, 0.0], ground=False)
    out = limit_violations(f, CAP)
    assert list(out) == ["climb up", "climb down", "gap", "hurdle"]
    assert [(out[k][2], out[k][3]) for k in out] == [(0.25, "m"), (0.375, "m"), (0.5, "m"), (0.125, "m")]
    assert out["climb up"][1].tolist() == [0.75, 0.25, 0.0] and out["climb down"][1].tolist() == [0.875, 0.375, 0.0]
    assert all(out[k][0].tolist() == [True, False, False] for k in out)
    assert list(limit_violations(f, CAP, baseline=True)) == ["climb up", "climb down", "gap", "hurdle", BASELINE]


def _roadmap(xy: list[tuple[float, float]], edges: list[tuple[int, int]]) -> Roadmap:
    """A roadmap of the given nodes and directed edges (CSR by source)."""
    xy_a = np.array(xy, np.float64).reshape(-1, 2)
    e = np.array(sorted(edges), np.int64).reshape(-1, 2)
    src, dst = e[:, 0], e[:, 1]
    out_ptr = np.searchsorted(src, np.arange(len(xy_a) + 1)).astype(np.int64)
    d = xy_a[dst] - xy_a[src]
    return Roadmap(xy=xy_a, src=src, dst=dst, length=np.hypot(d[:, 0], d[:, 1]), heading=np.arctan2(d[:, 1], d[:, 0]),
                   dx=d[:, 0], dy=d[:, 1], obstacles=np.zeros((len(src), 4)), out_ptr=out_ptr)


HEAD = "the roadmap does not connect start and goal: the start reaches {} of {} nodes"
FLAT = MapCanvas(6.0, 4.0).build("flat")


def test_reached_from_follows_edges_one_way():
    rm = _roadmap([(1, 1), (2, 1), (3, 1), (4, 1)], [(0, 1), (2, 1), (3, 2)])
    assert reached_from(rm, 0).tolist() == [True, True, False, False]
    assert reached_from(rm, 3).tolist() == [False, True, True, True]


def test_no_sample_near_the_start_region():
    rm = _roadmap([(0.5, 0.5), (1.2, 0.5), (5.5, 3.5)], [(0, 1), (1, 0)])
    assert why_no_path(FLAT, CAP, rm, 0, 2) == HEAD.format(2, 3) + (
        "; no sample lies within 2.5 m of that region: more samples, or the free space is cut (walls or unknown "
        "cells, 0.3 m clearance)")


@pytest.mark.parametrize("gap", [0.5, 2.5])
def test_segments_of_exactly_the_shortest_and_longest_edge_count(gap):
    """0.5 m and 2.5 m segments are candidates (inclusive); a node 3 m away is not."""
    rm = _roadmap([(1.0, 2.0), (1.0 + gap, 2.0), (4.5, 2.0 if gap == 0.5 else 0.5)], [(1, 0)])
    if gap == 2.5:
        rm = _roadmap([(1.0, 2.0), (3.5, 2.0), (1.0, 3.5 + 0.5)], [(1, 0)])  # node 2 is 2.0 m from node 0
        expected = 2
    else:
        expected = 1
    assert why_no_path(FLAT, CAP, rm, 0, 1) == HEAD.format(1, 3) + (
        f"; none of the {expected} segments out of it breaks a limit (edges exist one way only)")


def test_a_node_beyond_the_longest_edge_is_not_a_candidate():
    rm = _roadmap([(1.0, 2.0), (1.0, 3.0), (4.0, 2.0)], [(1, 0)])  # node 2 is 3 m from node 0
    assert why_no_path(FLAT, CAP, rm, 0, 2) == HEAD.format(1, 3) + (
        "; none of the 1 segments out of it breaks a limit (edges exist one way only)")


def _four_lanes() -> MapCanvas:
    """An 8 x 5 m map whose far side (x ≥ 3 m) is cut into 1 m lanes: a 0.6 m block, a 0.8 m trench, a thin
    0.35 m hurdle, stairs of 0.06 m risers on 0.12 m treads, and on 0.2 m treads."""
    c = MapCanvas(8.0, 5.0).rect(3.0, 8.0, 0.0, 1.0, 0.6).rect(3.0, 3.8, 1.0, 2.0, -1.0).rect(3.0, 3.1, 2.0, 3.0, 0.35)
    for i in range(8):
        c.rect(3.0 + 0.12 * i, 8.0, 3.0, 4.0, 0.06 * (i + 1))
        c.rect(3.0 + 0.2 * i, 8.0, 4.0, 5.0, 0.06 * (i + 1))
    return c


def test_the_detail_names_the_three_limits_that_block_most_with_their_worst_values():
    m = _four_lanes().build("lanes")
    inside = [(2.0, 0.5), (2.0, 1.5), (2.0, 2.5), (2.0, 3.5), (2.0, 4.5)]
    outside = [(4.4, 0.5), (4.4, 1.5), (4.4, 2.5), (4.4, 3.5), (4.4, 4.5)]
    xy = np.array(inside + outside)
    rm = _roadmap(inside + outside, [(0, 1), (1, 0), (1, 2), (2, 1), (2, 3), (3, 2), (3, 4), (4, 3)])
    detail = why_no_path(m, CAP, rm, 0, 5)
    # the cut: every 0.5-2.5 m segment from the inside nodes 0-4 to the outside nodes 5-9, in (inside, outside) order
    a, b = np.repeat(np.arange(5), 5), np.tile(np.arange(5, 10), 5)
    keep = np.hypot(*(xy[b] - xy[a]).T) <= 2.5
    a, b = a[keep], b[keep]
    f = segment_features(m, *xy[a].T, *xy[b].T, CAP.gap_depth_m)
    viol = limit_violations(f, CAP)
    counts = {k: int(v[0].sum()) for k, v in viol.items() if v[0].any()}
    assert {"stair tread", "riser up", "gap", "hurdle"} <= set(counts)  # four kinds cut it; three are named
    tread = viol["stair tread"][1][viol["stair tread"][0]]
    assert len(tread) == 2 and tread.max() - tread.min() > 0.05  # the smallest of two different treads is named
    top = sorted(((n, name) for name, n in counts.items()), reverse=True)[:3]
    parts = []
    for n, name in top:
        mask, v = viol[name][0], viol[name][1]
        if name == "stair tread":
            parts.append(f"stair tread on {n} (smallest {float(v[mask].min()):.3g} m vs the limit 0.281 m)")
        else:
            lim, unit = GROUND_LIMITS[name][0], GROUND_LIMITS[name][1].split(" ")[0]
            parts.append(f"{name} on {n} (largest {float(v[mask].max()):.3g} {unit} vs the limit {lim:.3g} {unit})")
    assert detail == HEAD.format(5, 10) + f"; of the {len(a)} segments leaving that region, the limits that block " \
                                         "them are: " + "; ".join(parts)


def test_the_tread_is_reported_as_its_smallest_value():
    c = MapCanvas(6.0, 4.0)
    for i in range(8):
        c.rect(3.0 + 0.12 * i, 6.0, 0.0, 4.0, 0.06 * (i + 1))
    m = c.build("stairs")
    rm = _roadmap([(2.0, 2.0), (1.0, 2.0), (4.2, 2.0)], [(0, 1), (1, 0)])
    detail = why_no_path(m, CAP, rm, 0, 2)
    assert "stair tread on 1 (smallest 0.1 m vs the limit 0.281 m)" in detail


def test_more_than_four_million_pairs_is_too_many_to_measure():
    n_in = 2001
    xy = [(0.001 * i, 0.0) for i in range(n_in)] + [(5.0, 0.001 * i) for i in range(2000)]
    rm = _roadmap(xy, [(i, i + 1) for i in range(n_in - 1)])
    assert why_no_path(FLAT, CAP, rm, 0, n_in) == HEAD.format(n_in, n_in + 2000) + " (or too few samples)"


def test_exactly_four_million_pairs_are_measured():
    xy = [(0.5, 0.5 + 0.001 * i) for i in range(2000)] + [(5.5, 0.5 + 0.001 * i) for i in range(2000)]
    rm = _roadmap(xy, [(i, i + 1) for i in range(1999)])
    assert why_no_path(FLAT, CAP, rm, 0, 2000) == HEAD.format(2000, 4000) + (
        "; no sample lies within 2.5 m of that region: more samples, or the free space is cut (walls or unknown "
        "cells, 0.3 m clearance)")


def test_a_large_cut_measures_the_segments_nearest_the_goal(monkeypatch):
    """With more cut segments than MAX_CUT, the ones whose outer end is nearest the goal are measured."""
    m = MapCanvas(6.0, 4.0).rect(3.0, 6.0, 0.0, 1.8, 0.6).build("step")  # a 0.6 m step only for y < 1.8 m
    # node 0 inside; node 1 (over the step, far from the goal) and node 2 (flat, next to the goal at node 3)
    rm = _roadmap([(2.5, 2.0), (4.0, 1.0), (3.6, 3.0), (5.0, 3.5)], [(1, 3), (2, 3), (3, 1), (3, 2)])
    full = why_no_path(m, CAP, rm, 0, 3)
    assert "of the 2 segments leaving that region" in full and "riser up on 1" in full
    monkeypatch.setattr(diagnose, "MAX_CUT", 1)
    assert why_no_path(m, CAP, rm, 0, 3) == HEAD.format(1, 4) + (
        "; none of the 1 segments out of it breaks a limit (edges exist one way only)")
    rm_far = _roadmap([(2.5, 2.0), (4.0, 1.0), (3.6, 3.0), (4.5, 0.8)], [(1, 3), (2, 3), (3, 1), (3, 2)])
    assert "riser up on 1" in why_no_path(m, CAP, rm_far, 0, 3)  # now the step's segment is the nearer one
