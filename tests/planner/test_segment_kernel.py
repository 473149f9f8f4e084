"""The compiled segment features (``roadmap.fast_segment_features``, ``kernels.segment_nn``) equal
``traversal.segment_features`` bit for bit, on every course family (stairs, ramps, rough ground, gaps, walls),
on maps with unknown cells, for segments that leave the map, and as the kernel's Python body."""

from __future__ import annotations

import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from s3d_planner.core import kernels
from s3d_planner.core.roadmap import build_roadmap, fast_segment_features
from s3d_planner.core.sampling import sample_nodes
from s3d_shared.maps import MapCanvas
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import segment_features

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))


def assert_same(a, b) -> None:
    for fd in fields(a):
        x, y = getattr(a, fd.name), getattr(b, fd.name)
        if fd.name == "ground":
            assert_same(x, y)
            continue
        assert x.dtype == y.dtype, fd.name
        assert np.array_equal(x, y, equal_nan=True), (fd.name, np.flatnonzero(x != y)[:5])


def segments(t: TerrainMap, n: int, seed: int, margin: float = 0.0) -> tuple[np.ndarray, ...]:
    """``n`` random segments 0.3–2.6 m long (some ending off the map when ``margin`` > 0)."""
    rng = np.random.default_rng(seed)
    w, h = t.shape[1] * t.resolution, t.shape[0] * t.resolution
    p0 = rng.uniform([t.origin[0], t.origin[1]], [t.origin[0] + w, t.origin[1] + h], (n, 2))
    ang = rng.uniform(-np.pi, np.pi, n)
    d = rng.uniform(0.3, 2.6, n)
    p1 = p0 + d[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
    if margin <= 0:
        p1 = np.clip(p1, [t.origin[0] + 0.01, t.origin[1] + 0.01], [t.origin[0] + w - 0.01, t.origin[1] + h - 0.01])
    return p0[:, 0], p0[:, 1], p1[:, 0], p1[:, 1]


@pytest.mark.parametrize("family", ["clutter", "stairs", "ramps", "rough", "hurdles", "gaps", "blocks", "multilevel",
                                    "mixed", "dem"])
def test_compiled_features_equal_segment_features_on_every_family(family):
    from courses.families import make_course

    for level in (1, 2):
        t = make_course(family, level, 10.0, 0, 1).terrain
        for gap_depth in (0.15, 0.05):
            x0, y0, x1, y1 = segments(t, 3000, level)
            assert_same(fast_segment_features(t, x0, y0, x1, y1, gap_depth),
                        segment_features(t, x0, y0, x1, y1, gap_depth))


def test_compiled_features_equal_on_a_roadmap_with_unknown_cells_and_off_map_ends(cap):
    c = MapCanvas(6.0, 5.0, 0.05).rect(2.0, 3.0, 1.0, 4.0, 0.4).rect(4.0, 4.5, 0.0, 5.0, -0.6)
    c.rect(1.0, 1.6, 0.5, 0.9, 0.12).rect(1.2, 1.8, 0.5, 0.9, 0.24)
    heights = c.build("mixed").heights.copy()
    heights[10:30, 10:60] = np.nan
    t = TerrainMap(heights, 0.05, (-1.0, 2.0))
    for terrain in (t, t.with_unknown_as_walls(), t.with_unknown_known()):
        x0, y0, x1, y1 = segments(terrain, 4000, 7, margin=1.0)
        assert_same(fast_segment_features(terrain, x0, y0, x1, y1, 0.15),
                    segment_features(terrain, x0, y0, x1, y1, 0.15))
    # the roadmap's own segments (as build_roadmap measures them), and a degenerate zero-length one
    m = t.with_unknown_as_walls()
    xy, _ = sample_nodes(m, cap, 300, 0)
    rm = build_roadmap(m, xy, cap)
    a = np.r_[rm.xy[rm.src, 0], 0.5]
    b = np.r_[rm.xy[rm.src, 1], 2.5]
    assert_same(fast_segment_features(m, a, b, np.r_[rm.xy[rm.dst, 0], 0.5], np.r_[rm.xy[rm.dst, 1], 2.5], 0.15),
                segment_features(m, a, b, np.r_[rm.xy[rm.dst, 0], 0.5], np.r_[rm.xy[rm.dst, 1], 2.5], 0.15))
    empty = fast_segment_features(m, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), 0.15)
    assert empty.as_array().shape == (0, 4)


def test_the_kernels_python_body_gives_the_same_features(monkeypatch):
    from courses.families import make_course

    t = make_course("mixed", 2, 10.0, 0, 1).terrain
    x0, y0, x1, y1 = segments(t, 150, 3)
    compiled = fast_segment_features(t, x0, y0, x1, y1, 0.15)
    for name in ("_cell", "_mx", "_mn", "_run_risers", "segment_nn"):
        monkeypatch.setattr(kernels, name, getattr(kernels, name).py_func)
    assert_same(fast_segment_features(t, x0, y0, x1, y1, 0.15), compiled)
    assert_same(compiled, segment_features(t, x0, y0, x1, y1, 0.15))


def test_compiled_features_equal_on_a_ramp_sampled_on_cell_boundaries():
    """Steepness over the cells' distance is the same in both: segments up a 20° ramp whose lengths are whole cells,
    where a rise over the sample spacing read the ramp as 0°."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "shared"))
    from test_traversal_survivors import _ramp_20deg, ramp_segments

    t = _ramp_20deg()
    segs = ramp_segments()
    fast = fast_segment_features(t, *segs, 0.15)
    assert_same(fast, segment_features(t, *segs, 0.15))
    assert np.abs(fast.ground.slope_up_deg - 20.0).max() < 1.0
