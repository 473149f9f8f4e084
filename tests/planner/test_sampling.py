"""PRM sampling rules (thesis 4.0.2): free space only, 0.3 m from obstacle edges, seeded, crossings exist."""

import numpy as np

from s3d_planner.core.sampling import sample_nodes
from s3d_shared.maps import min_energy, min_time
from s3d_shared.traversal import step_edges

#: Thesis 4.0.2, as a literal: the test checks the planner against the spec, not against the rulebook.
EDGE_CLEARANCE_M = 0.3


def test_samples_respect_free_space_and_clearance(cap):
    for m in (min_energy(cap), min_time(cap)):
        xy, n_cross = sample_nodes(m, cap, 600, seed=1)
        assert len(xy) >= 600 and n_cross > 0
        z = m.height_at(xy[:, 0], xy[:, 1])
        assert np.all(z >= -cap.gap_depth_m)  # never in a gap
        # standable where sampled: the ground under the 0.2 m footprint disc is flat (no step inside it)
        r, c = m.world_to_cell(xy[:, 0], xy[:, 1])
        k = 4
        pad = np.pad(m.heights, k, mode="edge")
        span = np.array([np.ptp(pad[ri:ri + 2 * k + 1, ci:ci + 2 * k + 1]) for ri, ci in zip(r, c, strict=True)])
        assert span.max() <= 0.05
        er, ec = np.nonzero(step_edges(m, cap.step_tolerance_m))
        ex, ey = m.cell_centre(er, ec)
        d = np.sqrt(((xy[:, None, 0] - ex[None]) ** 2 + (xy[:, None, 1] - ey[None]) ** 2).min(axis=1))
        assert d.min() >= EDGE_CLEARANCE_M - m.resolution  # cell-centre distance, one cell of discretisation


def test_sampling_is_reproducible(cap):
    m = min_energy(cap)
    a, _ = sample_nodes(m, cap, 300, seed=7)
    b, _ = sample_nodes(m, cap, 300, seed=7)
    c, _ = sample_nodes(m, cap, 300, seed=8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_crossing_samples_on_both_sides_and_on_top_of_the_block(cap):
    m = min_energy(cap)  # block x in [4.4, 5.6], y in [4, 6.5]
    xy, n_cross = sample_nodes(m, cap, 200, seed=0, crossing_fraction=1.0)
    cross = xy[-n_cross:]
    band = (cross[:, 1] > 4.3) & (cross[:, 1] < 6.2)
    assert np.any(band & (cross[:, 0] < 4.4))
    assert np.any(band & (cross[:, 0] > 4.4) & (cross[:, 0] < 5.6))  # on top
    assert np.any(band & (cross[:, 0] > 5.6))
