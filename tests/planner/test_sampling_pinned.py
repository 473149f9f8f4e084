"""sampling.py pinned with literal expectations (issue 18): the edge tolerance, the mask lookup at the map's
borders, exactly ``n`` free uniform samples however little is free, and crossing samples 0.4 m either side of an
obstacle edge along its normal."""

from __future__ import annotations

import numpy as np
import pytest

from s3d_planner.core.sampling import edge_tolerance_m, free_mask, in_mask, sample_nodes
from s3d_shared.capability import PROVISIONAL
from s3d_shared.maps import MapCanvas


def test_the_edge_tolerance_is_the_step_tolerance_or_rough_sloped_ground_whichever_is_larger():
    m = MapCanvas(4.0, 4.0, 0.05).build("flat")
    steep = PROVISIONAL.model_copy(update={"step_tolerance_m": 0.05, "max_roughness_m": 0.03,
                                           "max_slope_up_deg": 20.0, "max_slope_down_deg": 45.0})
    # 2 x 0.03 m of roughness + two 0.05 m cells of the steepest slope (45 deg: rise 1 per 1)
    assert edge_tolerance_m(m, steep) == pytest.approx(0.06 + 0.1)
    gentle = steep.model_copy(update={"step_tolerance_m": 0.3})
    assert edge_tolerance_m(m, gentle) == 0.3


def test_in_mask_is_false_off_every_side_of_the_map_and_reads_the_cell_inside():
    m = MapCanvas(2.0, 1.0, 0.5).build("tiny")  # 2 rows x 4 columns of 0.5 m; row 0 is the top (y in [0.5, 1))
    mask = np.array([[True, False, True, True], [True, True, False, True]])
    x = np.array([0.25, 0.75, 1.25, 1.75, 0.25, 1.25, -0.01, 2.0, 0.25, 0.25, 1.999, 0.0])
    y = np.array([0.75, 0.75, 0.25, 0.25, 0.25, 0.75, 0.5, 0.5, -0.01, 1.0, 0.999, 0.0])
    assert in_mask(m, mask, x, y).tolist() == [True, False, False, True, True, True,
                                              False, False, False, False, True, True]


def _mostly_blocked() -> MapCanvas:
    """A 10 x 10 m map whose heights are unknown except a 2 x 2 m flat pocket: a few % of it is free."""
    return MapCanvas(10.0, 10.0).rect(0.0, 10.0, 0.0, 10.0, np.nan).rect(4.0, 6.0, 4.0, 6.0, 0.0)


@pytest.mark.parametrize("n", [1, 100])
def test_exactly_n_free_uniform_samples_even_when_little_is_free(n):
    m = _mostly_blocked().build("pocket")
    free = free_mask(m, PROVISIONAL)
    assert 0.0 < free.mean() < 0.05  # several rounds of candidates are needed for 100 samples
    xy, n_cross = sample_nodes(m, PROVISIONAL, n, seed=0, crossing_fraction=0.0)
    assert n_cross == 0 and xy.shape == (n, 2)
    assert in_mask(m, free, xy[:, 0], xy[:, 1]).all()
    again, _ = sample_nodes(m, PROVISIONAL, n, seed=0, crossing_fraction=0.0)
    assert np.array_equal(xy, again)  # seeded


def test_crossing_samples_lie_0_4_m_either_side_of_an_edge_along_its_normal():
    cap = PROVISIONAL
    m = MapCanvas(8.0, 8.0).rect(0.0, 8.0, 4.0, 8.0, 0.12).build("terrace")  # a 0.12 m step along y = 4 m
    xy, n_cross = sample_nodes(m, cap, 50, seed=2)
    assert n_cross == 10  # round(0.2 x 50): enough edge cells for all of them
    cross = xy[-n_cross:]
    d = np.abs(cross[:, 1] - 4.0)
    assert np.all(np.abs(d - 0.4) <= 0.1), d  # the edge cells straddle y = 4 m (one 0.1 m cell)
    assert (cross[:, 1] > 4.0).any() and (cross[:, 1] < 4.0).any()  # on top of the step and below it
    assert len(np.unique(cross, axis=0)) == n_cross  # drawn without replacement
    one, k1 = sample_nodes(m, cap, 5, seed=2)  # round(0.2 x 5) = 1 crossing sample
    assert k1 == 1 and abs(abs(one[-1, 1] - 4.0) - 0.4) <= 0.1
