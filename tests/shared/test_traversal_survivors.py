"""Traversal rules that mutation testing showed no test pinned (bench/results/mutate.md, "traversal").

The real-ground features (risers, stairs, slopes) on terrain built cell by cell at 0.05 m, with segments that run
through cell centres (so each fine sample reads one known cell), and the small helpers the planner's compiled
kernels share (sample counts, the flattened surface grids, the obstacle-edge mask). Expected values are the
geometry written out: riser heights, tread lengths, plane gradients.
"""

import numpy as np
import pytest

from s3d_shared.maps import MapCanvas
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import (
    _cell_distance,
    _longest_run,
    _sample_count,
    _surface_flat,
    footprint_extrema,
    footprint_radius_cells,
    segment_features,
    step_edges,
)

RES = 0.05
Y = 0.625  # a cell centre row of the profile maps below (1.2 m wide)


def profile(z_of_x, length_m: float = 4.0, width_m: float = 1.2) -> TerrainMap:
    """Heights varying along x only: cell column centre x -> z_of_x(x)."""
    xc = (np.arange(round(length_m / RES)) + 0.5) * RES
    row = np.array([z_of_x(x) for x in xc], np.float32)
    return TerrainMap(np.tile(row, (round(width_m / RES), 1)), RES)


def feats(t: TerrainMap, a, b, gap_depth_m: float = 0.15):
    return segment_features(t, np.array([a[0]]), np.array([a[1]]), np.array([b[0]]), np.array([b[1]]), gap_depth_m)


def ground(t: TerrainMap, a, b) -> dict[str, float]:
    g = feats(t, a, b).ground
    return {k: float(getattr(g, k)[0]) for k in g.__dataclass_fields__}


# ---- what the cost models and the planner read: shapes, order, dtypes -------------------------------------------
def test_obstacle_array_is_n_by_4_in_the_feature_order():
    m = MapCanvas(6, 4).rect(3.0, 6.0, 0, 4, 0.25).build("b")
    x0, y0, x1, y1 = np.array([2.0, 4.0, 2.0]), np.array([2.0, 2.0, 1.0]), np.array([4.0, 2.0, 2.5]), np.array(
        [2.0, 2.0, 1.0])
    a = segment_features(m, x0, y0, x1, y1, 0.15).as_array()
    assert a.shape == (3, 4)
    # (climb_up, climb_down, gap, hurdle): up onto the block, down off it, along the floor
    assert a.tolist() == [[0.25, 0.0, 0.0, 0.0], [0.0, 0.25, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]]


def test_every_feature_is_float32():
    m = MapCanvas(6, 4).rect(3.0, 6.0, 0, 4, 0.25).build("b")
    f = segment_features(m, np.array([2.0, 2.0]), np.array([2.0, 1.0]), np.array([4.0, 2.5]), np.array([2.0, 1.0]),
                         0.15)
    for k in ("climb_up_m", "climb_down_m", "gap_m", "hurdle_m", "deviation_m", "deviation_end_m", "clear_rise_m"):
        assert getattr(f, k).dtype == np.float32, k
    for k in f.ground.__dataclass_fields__:
        assert getattr(f.ground, k).dtype == np.float32, k
    assert f.ground.min_tread_m.tolist() == [np.inf, np.inf]  # no flight of stairs


def test_footprint_extrema_are_float32():
    m = MapCanvas(1.0, 1.0).rect(0.5, 0.55, 0.45, 0.5, 0.2).build("one_cell")
    for widened in (False, True):
        hi, lo = footprint_extrema(m, widened=widened)
        assert hi.dtype == np.float32 and lo.dtype == np.float32


def test_surface_grids_are_flat_like_the_padded_map_with_their_magnitude():
    """The planner's compiled kernels index these with ``lookup_index`` (a 1-cell border) and read ``mag``."""
    rows, cols = 10, 12
    yy, xx = np.mgrid[0:rows, 0:cols]
    t = TerrainMap((0.1 * xx * RES - 0.2 * yy * RES).astype(np.float32), RES)  # dz/dx = 0.1, dz/dy = +0.2
    s = _surface_flat(t)
    assert s["gx"].shape == s["gy"].shape == s["roughness_m"].shape == ((rows + 2) * (cols + 2),)
    assert all(v.dtype == np.float32 for v in s.values())
    assert s["mag"] == pytest.approx(np.hypot(s["gx"], s["gy"]))
    i = t.lookup_index(np.array([0.3]), np.array([0.25]))[0]  # a cell well inside the plane
    assert (s["gx"][i], s["gy"][i], s["mag"][i]) == pytest.approx((0.1, 0.2, np.hypot(0.1, 0.2)), abs=1e-5)


def test_sample_counts_keep_samples_at_most_the_spacing_apart():
    n = _sample_count(np.array([0.0, 0.05, 0.1, 0.25, 2.0]), 0.1)
    assert n.dtype.kind == "i"
    assert n.tolist() == [2, 2, 2, 4, 21]  # ends included, never fewer than the two ends


def test_footprint_radius_at_a_coarse_resolution():
    """Samples 2 cells = 0.6 m apart at 0.3 m cells: a footprint of ±0.15 m between two samples reaches
    hypot(0.15, 0.3) = 0.335 m from the nearer one, i.e. 2 cells."""
    assert footprint_radius_cells(0.3) == 2


def test_longest_run_counts_a_run_that_starts_the_row():
    mask = np.array([[True, True, False, True], [False, True, True, True], [False] * 4])
    assert _longest_run(mask).tolist() == [2.0, 3.0, 0.0]


# ---- obstacle edges -------------------------------------------------------------------------------------------
def test_step_edges_per_tolerance_and_at_the_border():
    """A 0.25 m block on a 2 x 2 m map: a tolerance below its height marks its rim, one equal to it marks nothing
    (more than the tolerance is an edge), and asking again with another tolerance is not served the first answer.
    A map raised to 0.5 m everywhere has no edge at its border."""
    m = MapCanvas(2.0, 2.0).rect(0.5, 1.5, 0.5, 1.5, 0.25).build("block")
    e = step_edges(m, 0.125)
    assert e.dtype == bool
    assert e.sum() == (4 * 20 - 4) + (4 * 22 - 4)  # the rings of cells either side of the rim (20 and 22 a side)
    assert not e[15, 15] and not e[0, 0]  # the block's middle and the floor far from it
    assert not step_edges(m, 0.25).any()
    assert step_edges(m, 0.125).sum() == e.sum()
    raised = MapCanvas(2.0, 2.0).rect(0.0, 2.0, 0.0, 2.0, 0.5).build("raised")
    assert not step_edges(raised, 0.125).any()


# ---- gap length ---------------------------------------------------------------------------------------------------
def test_gap_length_is_the_pit_width():
    """A 1.0 m segment through cell centres crosses a 0.5 m (10 cell) pit: 10 of its 21 fine samples, 0.05 m
    apart, lie over it."""
    t = profile(lambda x: -0.5 if 1.5 <= x < 2.0 else 0.0)
    f = feats(t, (1.025, Y), (2.025, Y))
    assert f.gap_m[0] == pytest.approx(0.5, abs=1e-5)


# ---- risers and stairs --------------------------------------------------------------------------------------------
def test_a_block_face_down_is_a_riser_down():
    t = profile(lambda x: 0.3 if x < 2.0 else 0.0)
    g = ground(t, (1.025, Y), (3.025, Y))
    assert g["riser_down_m"] == pytest.approx(0.3, abs=1e-5) and g["riser_up_m"] == 0.0
    assert g["stair_down_m"] == 0.0 and g["stair_up_m"] == 0.0
    g = ground(t, (3.025, Y), (1.025, Y))
    assert g["riser_up_m"] == pytest.approx(0.3, abs=1e-5) and g["riser_down_m"] == 0.0


def test_a_flight_of_stairs_up():
    """Four 0.1 m risers 0.3 m apart: each riser 0.1 m, a flight with 0.3 m treads."""
    t = profile(lambda x: 0.1 * np.clip(np.floor((x - 1.0) / 0.3) + 1, 0, 4))
    g = ground(t, (0.525, Y), (3.025, Y))
    assert g["riser_up_m"] == pytest.approx(0.1, abs=1e-5) and g["riser_down_m"] == 0.0
    assert g["stair_up_m"] == pytest.approx(0.1, abs=1e-5) and g["stair_down_m"] == 0.0
    assert g["min_tread_m"] == pytest.approx(0.3, abs=1e-5)


def test_risers_below_the_minimum_are_relief():
    """Four 0.04 m steps (steeper than 35 deg over one cell, but lower than 0.05 m) 0.3 m apart: no riser, no
    flight."""
    t = profile(lambda x: 0.04 * np.clip(np.floor((x - 1.0) / 0.3) + 1, 0, 4))
    g = ground(t, (0.525, Y), (3.025, Y))
    assert g["riser_up_m"] == 0.0 and g["stair_up_m"] == 0.0 and g["min_tread_m"] == np.inf


def test_a_riser_over_two_cells_is_one_riser():
    """0.15 m up, one 0.05 m cell, 0.15 m up again: both rises are steep and adjacent, one 0.3 m riser, no flight."""
    t = profile(lambda x: 0.0 if x < 2.0 else (0.15 if x < 2.05 else 0.3))
    g = ground(t, (1.025, Y), (3.025, Y))
    assert g["riser_up_m"] == pytest.approx(0.3, abs=1e-5)
    assert g["stair_up_m"] == 0.0 and g["min_tread_m"] == np.inf


def test_a_small_lip_before_a_drop_does_not_hide_the_drop():
    """A 0.3 m block with a 0.04 m lip at its edge (a rise below the riser minimum), then down to the floor."""
    t = profile(lambda x: 0.3 if x < 1.8 else (0.34 if x < 2.0 else 0.0))
    g = ground(t, (1.025, Y), (3.025, Y))
    assert g["riser_up_m"] == 0.0
    assert g["riser_down_m"] == pytest.approx(0.34, abs=1e-5)


def test_a_flight_is_judged_by_its_own_risers():
    """A lone 0.2 m block face, then 1.2 m later a flight of three 0.1 m risers 0.3 m apart: the largest riser is
    0.2 m, the largest riser IN a flight 0.1 m."""
    t = profile(lambda x: 0.0 if x < 0.8 else 0.2 + 0.1 * np.clip(np.floor((x - 2.0) / 0.3) + 1, 0, 3))
    g = ground(t, (0.525, Y), (3.525, Y))
    assert g["riser_up_m"] == pytest.approx(0.2, abs=1e-5)
    assert g["stair_up_m"] == pytest.approx(0.1, abs=1e-5)
    assert g["min_tread_m"] == pytest.approx(0.3, abs=1e-5)


def test_a_riser_in_a_band_of_the_map_is_read_on_the_segments_own_line():
    """A 0.3 m block 0.4 m wide in y (elsewhere floor): walked along the band's middle, it is a 0.3 m riser."""
    c = MapCanvas(4.0, 4.0).rect(2.0, 4.0, 1.8, 2.2, 0.3)
    f = feats(c.build("band"), (1.025, 2.025), (3.025, 2.025))
    assert f.ground.riser_up_m[0] == pytest.approx(0.3, abs=1e-5)


# ---- slopes -------------------------------------------------------------------------------------------------------
def _plane(gx: float, gy: float, z0: float, size_m: float = 4.0) -> TerrainMap:
    """z = z0 + gx x + gy y on a size_m square (cell centres)."""
    n = round(size_m / RES)
    c = (np.arange(n) + 0.5) * RES
    xx, yy = np.meshgrid(c, c[::-1])  # row 0 = top (largest y)
    return TerrainMap((z0 + gx * xx + gy * yy).astype(np.float32), RES)


def _deg(v: float) -> float:
    return float(np.degrees(np.arctan(v)))


@pytest.mark.parametrize("z0", [0.0, -1.0])  # below zero too: the footprint's span decides, not its heights
def test_slope_along_and_across_a_short_oblique_segment(z0):
    """On the plane gradient (0.1, 0.2), a 0.5 m segment along (0.6, 0.8) climbs 0.1·0.6 + 0.2·0.8 = 0.22 and
    crosses |−0.1·0.8 + 0.2·0.6| = 0.04; the surface is 12.6 deg steep in its own direction (|(0.1, 0.2)|)."""
    t = _plane(0.1, 0.2, z0)
    a, b = (1.5, 1.5), (1.8, 1.9)
    up = ground(t, a, b)
    assert up["slope_up_deg"] == pytest.approx(_deg(0.22), abs=0.05)
    assert up["slope_down_deg"] <= 0.0  # never downhill
    assert up["slope_across_deg"] == pytest.approx(_deg(0.04), abs=0.05)
    assert up["slope_max_deg"] == pytest.approx(_deg(np.hypot(0.1, 0.2)), abs=0.05)
    down = ground(t, b, a)
    assert down["slope_down_deg"] == pytest.approx(_deg(0.22), abs=0.05)
    assert down["slope_up_deg"] <= 0.0
    assert down["slope_across_deg"] == pytest.approx(_deg(0.04), abs=0.05)


def test_slope_along_a_segment_in_y():
    """Gradient (0, 0.25) walked in +y then −y over 1.5 m: 14.0 deg up, then down; nothing across."""
    t = _plane(0.0, 0.25, 0.0)
    up = ground(t, (2.025, 1.025), (2.025, 2.525))
    assert up["slope_up_deg"] == pytest.approx(_deg(0.25), abs=0.05) and up["slope_down_deg"] <= 0.0
    assert up["slope_across_deg"] == pytest.approx(0.0, abs=0.05)
    down = ground(t, (2.025, 2.525), (2.025, 1.025))
    assert down["slope_down_deg"] == pytest.approx(_deg(0.25), abs=0.05) and down["slope_up_deg"] <= 0.0


def test_slope_beyond_a_riser_is_read_the_fit_across_the_riser_is_not():
    """Floor, a 0.2 m block face at x = 1.5, flat to x = 2.0, then a ramp of gradient 0.25 (14 deg): the segment
    sees the ramp's slope, and none of the block face's (the fits straddling the face are skipped)."""
    t = profile(lambda x: 0.0 if x < 1.5 else 0.2 + 0.25 * max(0.0, x - 2.0))
    g = ground(t, (1.025, Y), (3.025, Y))
    assert g["riser_up_m"] == pytest.approx(0.2, abs=1e-5)
    assert g["slope_up_deg"] == pytest.approx(_deg(0.25), abs=0.05)
    flat_top = profile(lambda x: 0.0 if x < 1.5 else 0.2)
    g = ground(flat_top, (1.025, Y), (3.025, Y))
    assert g["riser_up_m"] == pytest.approx(0.2, abs=1e-5)
    assert g["slope_up_deg"] == pytest.approx(0.0, abs=0.05) and g["slope_max_deg"] == pytest.approx(0.0, abs=0.05)


@pytest.mark.parametrize("a,b", [((1.025, Y), (3.025, Y)), ((0.525, Y), (2.075, Y))])
def test_no_slope_from_a_fit_across_a_riser_at_either_end(a, b):
    """0.2 m block faces at x = 1.1 and x = 2.0: a segment starting 0.075 m before the first face, or ending 0.075 m
    past the second (its first / last sample's fit straddles a face), reads flat treads only."""
    t = profile(lambda x: 0.0 if x < 1.1 else (0.2 if x < 2.0 else 0.4))
    g = ground(t, a, b)
    assert g["riser_up_m"] == pytest.approx(0.2, abs=1e-5)
    assert g["slope_up_deg"] == pytest.approx(0.0, abs=0.05) and g["slope_max_deg"] == pytest.approx(0.0, abs=0.05)


def test_slope_of_a_ramp_before_a_riser_is_read():
    """A ramp of gradient 0.25 up to x = 1.5, flat to x = 2.5, a 0.2 m face: the ramp's 14 deg, well before the face,
    counts."""
    t = profile(lambda x: 0.25 * min(x, 1.5) + (0.2 if x >= 2.5 else 0.0))
    g = ground(t, (0.525, Y), (3.025, Y))
    assert g["riser_up_m"] == pytest.approx(0.2, abs=1e-5)
    assert g["slope_up_deg"] == pytest.approx(_deg(0.25), abs=0.05)


def test_only_the_fits_near_a_riser_are_skipped_on_a_long_segment():
    """3 m: a 0.2 m face at x = 2.0 in the middle, a ramp of gradient 0.25 from x = 2.5: the ramp is 0.5 m past the
    face (beyond a foot radius and a cell), so its slope counts."""
    t = profile(lambda x: 0.0 if x < 2.0 else 0.2 + 0.25 * max(0.0, x - 2.5))
    g = ground(t, (0.525, Y), (3.525, Y))
    assert g["riser_up_m"] == pytest.approx(0.2, abs=1e-5)
    assert g["slope_up_deg"] == pytest.approx(_deg(0.25), abs=0.05)


def _ramp_20deg() -> TerrainMap:
    """A 20° ramp along x from x = 0.5 to 3.5 m (0.018 m per 0.05 m cell, never steep), flat before and after."""
    return profile(lambda x: float(np.clip(x - 0.5, 0.0, 3.0) * np.tan(np.radians(20.0))), length_m=5.0,
                   width_m=1.5)


def ramp_segments() -> tuple[np.ndarray, ...]:
    """Segments up the ramp starting on cell boundaries, with lengths a whole number of cells (0.5–2 m), on
    three rows: where float32 put two consecutive fine samples two cells apart when they were a cell apart."""
    x0, length, y = np.meshgrid(np.arange(0.6, 2.0, 0.05), np.arange(0.5, 2.0, 0.05), (0.5, 0.525, 0.75))
    x0, length, y = x0.ravel(), length.ravel(), y.ravel()
    return x0, y, x0 + length, y


def test_a_20_degree_ramp_reads_20_degrees_whatever_the_segment_length():
    """Issue 18's bug: segments whose length is a multiple of the cell read the ramp as 0° (132 of these 2520
    segments): two consecutive samples two cells apart doubled the cell rise, which looked steep over the sample
    spacing, and the samples around it were skipped as near a riser."""
    t = _ramp_20deg()
    g = segment_features(t, *ramp_segments(), 0.15).ground
    assert np.abs(g.slope_up_deg - 20.0).max() < 1.0
    assert (g.riser_up_m == 0).all() and (g.riser_down_m == 0).all()


def test_steepness_is_judged_over_the_distance_between_the_cells():
    """Consecutive samples in one cell, in neighbours along x, along y, diagonally, and two cells apart."""
    cols = 8
    w = cols + 2
    cell = np.array([[w + 1, w + 1, w + 2, 2 * w + 2, 3 * w + 3, 3 * w + 5]])
    assert np.allclose(_cell_distance(cell, cols, RES), RES * np.array([[0.0, 1.0, 1.0, np.sqrt(2), 2.0]]))
