"""Local patch geometry: size, orientation along the heading, front offset (thesis Fig 3.8)."""

import numpy as np
import pytest

from s3d_shared.geometry import to_local, to_world, wrap_angle
from s3d_shared.maps import MapCanvas
from s3d_shared.patch import BACK_M, COLS, LENGTH_M, ROWS, WIDTH_M, extract_patches, in_patch


def test_dimensions():
    assert (ROWS, COLS) == (40, 32)
    assert LENGTH_M == pytest.approx(3.44) and WIDTH_M == pytest.approx(2.752)


def test_orientation_on_asymmetric_map():
    # a 0.5 m block north-east of the robot at (5, 5): centre 1.0 m east, 0.6 m north
    m = MapCanvas(10.0, 10.0, 0.05).rect(5.8, 6.2, 5.4, 5.8, 0.5).build("asym")
    # facing east: ahead 1.0 m and 0.6 m to the LEFT; row 0 = front edge (2.752 m ahead), col 0 = left edge
    rows, cols = np.nonzero(extract_patches(m, 5.0, 5.0, 0.0)[0] > 0.25)
    assert abs(rows.mean() - (2.752 - 1.0) / 0.086) < 1.5
    assert abs(cols.mean() - (1.376 - 0.6) / 0.086) < 1.5
    # facing north: ahead 0.6 m and 1.0 m to the RIGHT
    rows, cols = np.nonzero(extract_patches(m, 5.0, 5.0, np.pi / 2)[0] > 0.25)
    assert abs(rows.mean() - (2.752 - 0.6) / 0.086) < 1.5
    assert abs(cols.mean() - (1.376 + 1.0) / 0.086) < 1.5
    # facing west: the block is 1.0 m behind, beyond the patch's 0.688 m back extent
    assert (extract_patches(m, 5.0, 5.0, np.pi)[0] > 0.25).sum() == 0


def test_relative_to_ground_and_off_map():
    m = MapCanvas(4.0, 4.0, 0.05).rect(0.0, 4.0, 0.0, 4.0, 0.2).build("raised")
    p = extract_patches(m, 3.9, 2.0, 0.0)[0]  # most of the patch is off the map (east)
    assert np.allclose(p, 0.0)


def test_local_world_round_trip():
    rng = np.random.default_rng(0)
    px, py, x, y, h = rng.uniform(-5, 5, (5, 100))
    f, lft = to_local(px, py, x, y, h)
    bx, by = to_world(f, lft, x, y, h)
    assert np.allclose(bx, px) and np.allclose(by, py)
    assert in_patch(np.array([-BACK_M + 1e-6]), np.array([0.0]))[0]
    assert not in_patch(np.array([-BACK_M - 1e-3]), np.array([0.0]))[0]
    assert np.all(np.abs(wrap_angle(rng.uniform(-20, 20, 1000))) <= np.pi)
