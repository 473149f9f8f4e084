"""Segment obstacle features and the traversability test against the capability spec."""

import numpy as np
import pytest

from s3d_shared.capability import PROVISIONAL
from s3d_shared.maps import MapCanvas
from s3d_shared.traversal import HALF_WIDTH_M, footprint_radius_cells, segment_features, traversable


def features(m, a, b):
    f = segment_features(m, np.array([a[0]]), np.array([a[1]]), np.array([b[0]]), np.array([b[1]]), 0.15)
    return {k: float(getattr(f, k)[0]) for k in ("climb_up_m", "climb_down_m", "gap_m", "hurdle_m", "deviation_m")}


def test_block_gap_hurdle_features():
    blk = MapCanvas(6, 4).rect(3.0, 6.0, 0, 4, 0.15).build("b")
    up = features(blk, (2.0, 2.0), (4.0, 2.0))
    assert up["climb_up_m"] == pytest.approx(0.15) and up["climb_down_m"] == 0 and up["gap_m"] == 0
    down = features(blk, (4.0, 2.0), (2.0, 2.0))
    assert down["climb_down_m"] == pytest.approx(0.15) and down["climb_up_m"] == 0
    gap = MapCanvas(6, 4).rect(3.0, 3.3, 0, 4, -1.0).build("g")
    g = features(gap, (2.0, 2.0), (4.5, 2.0))
    assert g["gap_m"] == pytest.approx(0.3, abs=0.06) and g["climb_up_m"] == 0
    hur = MapCanvas(6, 4).rect(3.0, 3.1, 0, 4, 0.12).build("h")
    h = features(hur, (2.0, 2.0), (4.0, 2.0))
    assert h["hurdle_m"] == pytest.approx(0.12) and h["climb_up_m"] == 0


def test_footprint_side_lines_see_a_post_beside_the_centre_line():
    post = MapCanvas(6, 4).rect(3.0, 3.1, 2.05, 2.1, 1.0).build("post")  # 0.05..0.1 m left of the line y=2
    f = features(post, (2.0, 2.0), (4.0, 2.0))
    assert f["hurdle_m"] == pytest.approx(1.0)
    far = features(post, (2.0, 1.5), (4.0, 1.5))  # 0.55 m away: outside the footprint
    assert far["hurdle_m"] == 0.0 and HALF_WIDTH_M < 0.55


def _seg_dist(cx, cy, a, b):
    """Distance of points (cx, cy) to segment a-b."""
    ab = b - a
    t = np.clip(((cx - a[0]) * ab[0] + (cy - a[1]) * ab[1]) / (ab @ ab), 0.0, 1.0)
    return np.hypot(cx - (a[0] + t * ab[0]), cy - (a[1] + t * ab[1]))


def test_fast_features_match_brute_force_reference():
    """Against a slow reference: hurdles over every cell under the footprint, gaps along three lines."""
    rng = np.random.default_rng(3)
    c = MapCanvas(8, 8)
    for _ in range(12):
        x, y = rng.uniform(0, 7, 2)
        c.rect(x, x + rng.uniform(0.1, 1.0), y, y + rng.uniform(0.1, 1.0), rng.choice([-1.0, 0.1, 0.2, 0.5]))
    m = c.build("rnd")
    n = 200
    p0 = rng.uniform(0.2, 7.8, (n, 2))
    ang = rng.uniform(-np.pi, np.pi, n)
    d = rng.uniform(0.5, 2.5, n)
    p1 = np.clip(p0 + d[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1), 0.01, 7.99)
    f = segment_features(m, p0[:, 0], p0[:, 1], p1[:, 0], p1[:, 1], 0.15, chunk=64)
    rr, cc = np.mgrid[0:m.shape[0], 0:m.shape[1]]
    cx, cy = m.cell_centre(rr, cc)
    res = m.resolution
    outer = footprint_radius_cells(res) * res + res  # the farthest a footprint-extrema cell can lie from the line
    for i in range(n):
        a, b = p0[i], p1[i]
        L = np.hypot(*(b - a))
        k = int(np.ceil(L / res)) + 1
        t = np.linspace(0, 1, k)
        u = (b - a) / L
        zs, ze = float(m.height_at(*a)), float(m.height_at(*b))
        dist = _seg_dist(cx, cy, a, b)
        # every cell under the footprint counts; nothing beyond the extrema disc may
        hur_lo = m.heights[dist <= HALF_WIDTH_M - res].max() - max(zs, ze)
        hur_hi = m.heights[dist <= outer].max() - max(zs, ze)
        assert max(0.0, hur_lo) - 1e-6 <= f.hurdle_m[i] <= max(0.0, hur_hi) + 1e-6
        gap = 0.0
        for side in (-HALF_WIDTH_M, 0.0, HALF_WIDTH_M):
            px = a[0] + (b[0] - a[0]) * t - u[1] * side
            py = a[1] + (b[1] - a[1]) * t + u[0] * side
            prof = m.height_at(px, py, outside=zs)
            run = best = 0
            for v in prof < min(zs, ze) - 0.15:
                run = run + 1 if v else 0
                best = max(best, run)
            gap = max(gap, best * L / (k - 1))
        assert f.climb_up_m[i] == pytest.approx(max(0.0, ze - zs), abs=1e-6)
        # run lengths are counted on the chunk's sample spacing: they agree to within a cell or two
        assert f.gap_m[i] == pytest.approx(gap, abs=2 * res + 1e-6)


def test_traversable_and_baseline_subset():
    cap = PROVISIONAL
    blk = MapCanvas(6, 4).rect(3.0, 6.0, 0, 4, 0.15).build("b")
    wall = MapCanvas(6, 4).rect(3.0, 6.0, 0, 4, 0.6).build("w")
    args = (np.array([2.0]), np.array([2.0]), np.array([4.0]), np.array([2.0]), 0.15)
    fb = segment_features(blk, *args)
    fw = segment_features(wall, *args)
    assert traversable(fb, cap)[0] and not traversable(fb, cap, baseline=True)[0]
    assert not traversable(fw, cap)[0]
    rng = np.random.default_rng(0)
    c = MapCanvas(6, 6)
    for _ in range(8):
        x, y = rng.uniform(0, 5, 2)
        c.rect(x, x + 0.8, y, y + 0.8, rng.choice([-1.0, 0.03, 0.1, 0.4]))
    m = c.build("r")
    p = rng.uniform(0.1, 5.9, (2000, 4))
    f = segment_features(m, p[:, 0], p[:, 1], p[:, 2], p[:, 3], 0.15)
    assert np.all(traversable(f, cap, baseline=True) <= traversable(f, cap))


def test_segments_keep_the_clearance_from_walls_but_not_from_climbable_blocks():
    from s3d_shared.traversal import CLEARANCE_M

    wall = MapCanvas(6, 4).rect(3.0, 3.2, 2.0, 4.0, 1.0).build("wall")  # wall end (corner) at y = 2.0
    cap = PROVISIONAL

    def ok(m, a, b, baseline=False):
        f = segment_features(m, np.array([a[0]]), np.array([a[1]]), np.array([b[0]]), np.array([b[1]]), 0.15)
        return bool(traversable(f, cap, baseline=baseline)[0])

    gap_m = 0.22  # the footprint (radius 4 cells of 0.05 m) misses the corner, the margin does not
    assert HALF_WIDTH_M < gap_m < HALF_WIDTH_M + CLEARANCE_M
    assert features(wall, (2.0, 2.0 - gap_m), (4.0, 2.0 - gap_m))["hurdle_m"] == 0.0
    assert not ok(wall, (2.0, 2.0 - gap_m), (4.0, 2.0 - gap_m))
    clear = 0.4
    assert ok(wall, (2.0, 2.0 - clear), (4.0, 2.0 - clear))
    assert ok(wall, (2.0, 2.0 - clear), (4.0, 2.0 - clear), baseline=True)
    # beside a block it can climb, the skilled planner passes at the same distance; the baseline keeps clear
    blk = MapCanvas(6, 4).rect(3.0, 3.2, 2.0, 4.0, 0.5 * cap.max_climb_up_m).build("blk")
    assert ok(blk, (2.0, 2.0 - gap_m), (4.0, 2.0 - gap_m))
    assert not ok(blk, (2.0, 2.0 - gap_m), (4.0, 2.0 - gap_m), baseline=True)
