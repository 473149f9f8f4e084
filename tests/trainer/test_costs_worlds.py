"""Cost-data worlds and 3-waypoint generation: sizes from the capability spec, the thesis's validity rules."""

import numpy as np
import pytest

from s3d_shared.capability import PROVISIONAL, CapabilitySpec
from s3d_shared.traversal import segment_features, step_edges
from s3d_trainer.costs.waypoints import CROSS_FEATURES, generate_tasks
from s3d_trainer.costs.worlds import WORLD_KINDS, capability_limit, make_world, obstacle_sizes

# the planner <-> trainer contract as the spec's literals (thesis 3.3, Fig 3.8), not the modules' constants
MIN_D_M, MAX_D_M = 0.5, 2.5
MAX_TURN_RAD = np.deg2rad(120.0)
EDGE_CLEARANCE_M = 0.3


def in_patch(forward, left):
    return (forward >= -0.688) & (forward < 3.44 - 0.688) & (np.abs(left) < 2.752 / 2)


@pytest.mark.parametrize("kind", WORLD_KINDS)
def test_sizes_cover_the_capability_and_beyond(kind):
    cap = CapabilitySpec(max_climb_up_m=0.4, max_climb_down_m=0.5, max_gap_m=0.6, max_hurdle_m=0.3)
    sizes = obstacle_sizes(kind, cap)
    lim = capability_limit(kind, cap)
    assert sizes[0] == 0.0 and sorted(sizes) == sizes
    assert max(sizes) > lim and min(s for s in sizes if s > 0) < lim


@pytest.mark.parametrize("kind", WORLD_KINDS)
def test_world_has_one_obstacle_of_each_size(kind):
    w = make_world(kind, 2, PROVISIONAL)
    got = sorted(a.size_m for a in w.arenas)
    np.testing.assert_allclose(got, obstacle_sizes(kind, PROVISIONAL), atol=0.0101)  # layouts jitter sizes ±1 cm
    for a in w.arenas:
        cx, cy = a.centre
        assert w.arena_of(np.array([cx]), np.array([cy]))[0] == a.index
        if a.rect is not None:  # the obstacle's height is in the map at its rectangle's centre
            x = 0.5 * (a.rect[0] + a.rect[1])
            y = 0.5 * (a.rect[2] + a.rect[3])
            assert w.terrain.height_at(np.array([x]), np.array([y]))[0] == pytest.approx(a.z_m, abs=1e-6)
    # layouts differ, and each is deterministic
    assert not np.array_equal(make_world(kind, 3, PROVISIONAL).terrain.heights, w.terrain.heights)
    assert np.array_equal(make_world(kind, 2, PROVISIONAL).terrain.heights, w.terrain.heights)


@pytest.mark.parametrize("kind", WORLD_KINDS)
def test_generated_tasks_obey_the_validity_rules(kind):
    cap = PROVISIONAL
    w = make_world(kind, 1, cap)
    tasks = generate_tasks(w, 12, cap, seed=3)
    assert len(tasks) >= 0.8 * 12 * len(w.arenas)
    d, delta = tasks.distance, tasks.delta
    assert np.all((d >= MIN_D_M) & (d <= MAX_D_M)) and np.all(np.abs(delta) <= MAX_TURN_RAD + 1e-9)
    assert np.all(in_patch(d * np.cos(delta), d * np.sin(delta)))
    t = w.terrain
    er, ec = np.nonzero(step_edges(t, cap.step_tolerance_m))
    ex, ey = t.cell_centre(er, ec)
    for px, py in (tasks.start[:, :2].T, tasks.goal.T):
        dist = np.min(np.hypot(px[:, None] - ex[None], py[:, None] - ey[None]), axis=1)
        assert np.all(dist >= EDGE_CLEARANCE_M - t.resolution)
        assert np.all(t.height_at(px, py) > -cap.step_tolerance_m)  # never in a pit
    # every task stays in its arena; crossing tasks do cross the world's obstacle, free ones may not
    assert np.all(w.arena_of(tasks.goal[:, 0], tasks.goal[:, 1]) == tasks.arena)
    obs = segment_features(t, tasks.start[:, 0], tasks.start[:, 1], tasks.goal[:, 0], tasks.goal[:, 1],
                           cap.gap_depth_m).as_array()
    crossed = (obs[:, list(CROSS_FEATURES[kind])] > 0).any(axis=1)
    assert np.array_equal(crossed, tasks.cross) and tasks.cross.mean() > 0.5
    # the reset leg is flat and the measured edge starts along it
    rl = segment_features(t, tasks.reset[:, 0], tasks.reset[:, 1], tasks.start[:, 0], tasks.start[:, 1],
                          cap.gap_depth_m).as_array()
    assert np.all(rl == 0)
    psi = np.arctan2(tasks.start[:, 1] - tasks.reset[:, 1], tasks.start[:, 0] - tasks.reset[:, 0])
    np.testing.assert_allclose(np.cos(psi - tasks.start[:, 2]), 1.0, atol=1e-9)
    plans = tasks.plans()
    assert plans.shape == (len(tasks), 3, 3)


def test_thesis_size_range_overrides_the_spec():
    assert obstacle_sizes("gap", PROVISIONAL, n=10, top="thesis")[-1] == pytest.approx(1.2)
    sizes = obstacle_sizes("block", PROVISIONAL, n=10, top="thesis")
    assert len(sizes) == 11 and sizes[-1] == pytest.approx(1.0)
    assert obstacle_sizes("hurdle", PROVISIONAL, n=4, top=0.4) == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
