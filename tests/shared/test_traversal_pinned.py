"""Traversal pinned where mutation testing found it loose: limits are inclusive (an obstacle AT the spec's limit is
traversable), walking a segment backwards swaps exactly the directed features, the obstacle-edge and clearance
neighbourhoods have their stated shapes (3 x 3 cells; a disc), the footprint covers ±0.15 m (4 cells at 0.05 m;
6 with the 0.1 m clearance), deviation is measured from the start's own ground, and a pit under the centre line
alone is still a gap."""

from dataclasses import replace

import numpy as np
import pytest

from s3d_shared.capability import CapabilitySpec
from s3d_shared.maps import MapCanvas
from s3d_shared.traversal import (
    GroundFeatures,
    SegmentFeatures,
    dilate,
    footprint_extrema,
    footprint_radius_cells,
    segment_features,
    step_edges,
    traversable,
)

#: limits that float32 features hold exactly (binary fractions), so "at the limit" is exact
CAP = CapabilitySpec(max_climb_up_m=0.25, max_climb_down_m=0.375, max_gap_m=0.5, max_hurdle_m=0.125,
                     step_tolerance_m=0.0625)


def seg(up=0.0, down=0.0, gap=0.0, hurdle=0.0, dev=0.0, dev_end=0.0, rise=0.0, ground=None) -> SegmentFeatures:
    a = [np.array([v], np.float32) for v in (up, down, gap, hurdle, dev, dev_end, rise)]
    return SegmentFeatures(*a, ground=ground)


@pytest.mark.parametrize("kw,ok", [
    ({}, True),
    ({"up": 0.25}, True), ({"up": 0.2501}, False),
    ({"down": 0.375}, True), ({"down": 0.3751}, False),
    ({"gap": 0.5}, True), ({"gap": 0.5001}, False),
    ({"hurdle": 0.125}, True), ({"hurdle": 0.1251}, False),
    ({"rise": 0.25}, True), ({"rise": 0.2501}, False),  # a wall within the clearance: above max(climb, hurdle)
])
def test_limits_are_inclusive(kw, ok):
    assert bool(traversable(seg(**kw), CAP)[0]) is ok


@pytest.mark.parametrize("dev,ok", [(0.0, True), (0.0625, True), (0.0626, False)])
def test_baseline_keeps_within_the_step_tolerance(dev, ok):
    assert bool(traversable(seg(dev=dev), CAP, baseline=True)[0]) is ok
    assert bool(traversable(seg(dev=dev), CAP)[0])  # the skilled test ignores deviation


def test_reversed_swaps_exactly_the_directed_features():
    g = GroundFeatures(*[np.array([v], np.float32) for v in (0.1, 0.2, 0.3, 0.4, 0.5, 6.0, 7.0, 8.0, 0.9, 10.0,
                                                                0.11, 0.12, 0.13, 0.14, 0.15, 0.16, 0.17)])
    f = seg(up=0.11, down=0.22, gap=0.33, hurdle=0.044, dev=0.055, dev_end=0.066, rise=0.077, ground=g)
    r = f.reversed()
    assert (r.climb_up_m[0], r.climb_down_m[0]) == (f.climb_down_m[0], f.climb_up_m[0])
    assert (r.gap_m[0], r.hurdle_m[0]) == (f.gap_m[0], f.hurdle_m[0])
    assert (r.deviation_m[0], r.deviation_end_m[0]) == (f.deviation_end_m[0], f.deviation_m[0])
    assert r.clear_rise_m[0] == f.clear_rise_m[0]
    rg = r.ground
    assert (rg.riser_up_m[0], rg.riser_down_m[0]) == (g.riser_down_m[0], g.riser_up_m[0])
    assert (rg.stair_up_m[0], rg.stair_down_m[0]) == (g.stair_down_m[0], g.stair_up_m[0])
    assert (rg.slope_up_deg[0], rg.slope_down_deg[0]) == (g.slope_down_deg[0], g.slope_up_deg[0])
    assert (rg.min_tread_m[0], rg.slope_across_deg[0], rg.roughness_m[0], rg.slope_max_deg[0]) == (
        g.min_tread_m[0], g.slope_across_deg[0], g.roughness_m[0], g.slope_max_deg[0])
    assert (rg.riser_up_end_m[0], rg.riser_down_start_m[0]) == (g.riser_down_start_m[0], g.riser_up_end_m[0])
    assert (rg.riser_up_oblique_m[0], rg.riser_down_oblique_m[0]) == (g.riser_down_oblique_m[0],
                                                                       g.riser_up_oblique_m[0])
    assert (rg.riser_up_steep_m[0], rg.riser_down_steep_m[0]) == (g.riser_down_steep_m[0], g.riser_up_steep_m[0])
    assert rg.gap_oblique_m[0] == g.gap_oblique_m[0]  # a gap is crossed at the same angle either way
    assert seg(rise=0.1).reversed().ground is None


def test_step_edges_mark_the_3x3_neighbourhood_of_a_step():
    m = MapCanvas(1.0, 1.0).rect(0.5, 0.55, 0.45, 0.5, 0.2).build("one_cell")  # one raised cell (row 10, col 10)
    e = step_edges(m, 0.05)
    rows, cols = np.nonzero(e)
    assert sorted(set(rows.tolist())) == [9, 10, 11] and sorted(set(cols.tolist())) == [9, 10, 11]
    assert e.sum() == 9
    assert not step_edges(MapCanvas(1.0, 1.0).rect(0.5, 0.55, 0.45, 0.5, 0.04).build("low"), 0.05).any()


def test_dilate_is_a_disc_of_the_radius():
    mask = np.zeros((11, 11), bool)
    mask[5, 5] = True
    d = dilate(mask, 2)
    rr, cc = np.nonzero(d)
    assert d.sum() == 13  # (dr, dc) with dr² + dc² <= 4
    assert set(zip((rr - 5).tolist(), (cc - 5).tolist())) == {
        (dr, dc) for dr in range(-2, 3) for dc in range(-2, 3) if dr * dr + dc * dc <= 4}


def test_footprint_radius_in_cells():
    assert footprint_radius_cells(0.05) == 4  # ceil(hypot(0.15, 0.05) / 0.05) = ceil(3.16)
    assert footprint_radius_cells(0.05, 0.15 + 0.1) == 6  # with the clearance: ceil(5.10)
    assert footprint_radius_cells(0.1) == 2


def test_footprint_extrema_are_discs_and_the_border_repeats_the_edge():
    m = MapCanvas(2.0, 2.0).rect(1.0, 1.05, 0.95, 1.0, 1.0).build("spike")  # one 1 m cell at row 20, col 20
    hi, lo = footprint_extrema(m)
    rows, cols = m.shape
    hi = hi.reshape(rows + 2, cols + 2)[1:-1, 1:-1]
    rr, cc = np.nonzero(hi == 1.0)
    assert set(zip((rr - 20).tolist(), (cc - 20).tolist())) == {
        (dr, dc) for dr in range(-4, 5) for dc in range(-4, 5) if dr * dr + dc * dc <= 16}
    assert np.all(lo == 0.0)
    raised = MapCanvas(2.0, 2.0).rect(0.0, 2.0, 0.0, 2.0, 0.5).build("raised")
    for widened in (False, True):
        hi, lo = footprint_extrema(raised, widened=widened)
        assert np.all(hi == 0.5) and np.all(lo == 0.5)  # no phantom floor at the map's border


def test_deviation_is_from_the_starts_own_ground():
    """On ground raised to 0.5 m, a 0.04 m bump (and, elsewhere, a 0.04 m dip) beside the segment deviates by 0.04 m
    from the start, not by 0.5 m ± 0.04 m."""
    for z in (0.54, 0.46):
        m = MapCanvas(4.0, 2.0).rect(0.0, 4.0, 0.0, 2.0, 0.5).rect(2.0, 2.1, 1.1, 1.2, z).build("bump")
        f = segment_features(m, np.array([1.0]), np.array([1.0]), np.array([3.0]), np.array([1.0]), 0.15)
        assert f.deviation_m[0] == pytest.approx(0.04, abs=1e-5)
        assert f.deviation_end_m[0] == pytest.approx(0.04, abs=1e-5)
        assert f.climb_up_m[0] == 0.0 and f.climb_down_m[0] == 0.0


def test_a_pit_under_the_centre_line_only_is_a_gap():
    """A 0.4 m long pit only 0.2 m wide, centred on the segment: the footprint's side lines (±0.15 m) pass beside
    it, the centre line crosses it."""
    m = MapCanvas(4.0, 2.0).rect(1.8, 2.2, 0.9, 1.1, -1.0).build("slot")
    f = segment_features(m, np.array([1.0]), np.array([1.0]), np.array([3.0]), np.array([1.0]), 0.15)
    assert f.gap_m[0] == pytest.approx(0.4, abs=0.06)


# ---- real-ground limits are inclusive too (binary fractions again): exactly at its limit is within it
def _at_limit_spec() -> CapabilitySpec:
    return CapabilitySpec(max_climb_up_m=0.25, max_climb_down_m=0.375, max_gap_m=0.5, max_hurdle_m=0.3,
                          max_slope_up_deg=20.0, max_slope_down_deg=12.0, max_stair_riser_up_m=0.125,
                          max_stair_riser_down_m=0.1875, min_stair_tread_m=0.25, max_roughness_m=0.0625,
                          max_climb_short_m=0.125, max_climb_oblique_m=0.1875, max_climb_down_oblique_m=0.0625,
                          max_climb_steep_m=0.125, max_climb_down_steep_m=0.125, max_gap_oblique_m=0.125)


# (GroundFeatures field, value exactly at the spec above's limit, value just past it)
AT_LIMIT = [
    ("riser_up_m", 0.25, 0.2501),
    ("riser_down_m", 0.375, 0.3751),
    ("stair_up_m", 0.125, 0.1251),
    ("stair_down_m", 0.1875, 0.1876),
    ("min_tread_m", 0.25, 0.2499),
    ("slope_up_deg", 20.0, 20.01),
    ("slope_down_deg", 12.0, 12.01),
    ("slope_across_deg", 12.0, 12.01),  # across: the lower of the two slope limits
    ("slope_max_deg", 20.0, 20.01),  # any direction: the higher one
    ("roughness_m", 0.0625, 0.0626),
    ("riser_up_end_m", 0.125, 0.1251),
    ("riser_up_oblique_m", 0.1875, 0.1876),
    ("riser_down_oblique_m", 0.0625, 0.0626),
    ("riser_up_steep_m", 0.125, 0.1251),
    ("riser_down_steep_m", 0.125, 0.1251),
    ("gap_oblique_m", 0.125, 0.1251),
]


@pytest.mark.parametrize("field,at,past", AT_LIMIT, ids=[a[0] for a in AT_LIMIT])
def test_real_ground_limits_are_inclusive(field, at, past):
    z = np.zeros(2, np.float32)
    g = GroundFeatures.zeros(2)
    g = replace(g, **{field: np.array([at, past], np.float32)})
    f = SegmentFeatures(z, z, z, z, z, z, None, g)
    assert traversable(f, _at_limit_spec()).tolist() == [True, False]


def test_features_of_a_segment_do_not_depend_on_its_batch():
    """A segment's features are the same alone, beside a long segment, or in a shuffled batch (sample counts follow
    each segment's own length, not the batch's longest)."""
    c = MapCanvas(8.0, 8.0)
    rng = np.random.default_rng(3)
    for _ in range(40):  # steps, pits and ramps-by-terraces of random sizes
        x, y = rng.uniform(0.5, 7.0, 2)
        c.rect(x, x + rng.uniform(0.1, 0.6), y, y + rng.uniform(0.1, 0.6), rng.uniform(-0.3, 0.3))
    t = c.build("batch_invariance")
    n = 300
    x0, y0 = rng.uniform(0.5, 7.5, n), rng.uniform(0.5, 7.5, n)
    ang, ln = rng.uniform(-np.pi, np.pi, n), rng.uniform(0.3, 2.5, n)
    x1, y1 = np.clip(x0 + ln * np.cos(ang), 0.1, 7.9), np.clip(y0 + ln * np.sin(ang), 0.1, 7.9)
    whole = segment_features(t, x0, y0, x1, y1, 0.15)
    perm = rng.permutation(n)
    shuffled = segment_features(t, x0[perm], y0[perm], x1[perm], y1[perm], 0.15, chunk=37)
    names = ["climb_up_m", "climb_down_m", "gap_m", "hurdle_m", "deviation_m", "deviation_end_m", "clear_rise_m"]
    gnames = ["riser_up_m", "riser_down_m", "stair_up_m", "stair_down_m", "min_tread_m", "slope_up_deg",
              "slope_down_deg", "slope_across_deg", "roughness_m", "slope_max_deg", "riser_up_end_m",
              "riser_down_start_m", "riser_up_oblique_m", "riser_down_oblique_m", "riser_up_steep_m",
              "riser_down_steep_m", "gap_oblique_m"]
    for i in rng.choice(n, 25, replace=False):
        alone = segment_features(t, x0[i:i + 1], y0[i:i + 1], x1[i:i + 1], y1[i:i + 1], 0.15)
        j = int(np.flatnonzero(perm == i)[0])
        for f in names:
            assert getattr(alone, f)[0] == getattr(whole, f)[i] == getattr(shuffled, f)[j], (f, i)
        for f in gnames:
            a, w, s = (getattr(v.ground, f) for v in (alone, whole, shuffled))
            assert a[0] == w[i] == s[j], (f, i)
