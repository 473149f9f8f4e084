"""Pre-waypoints on climbs (``TerrainConfig.pre_waypoint_*``): a plan's node before a climb makes the robot arrive at
the run-up walking and turn there. Expected values are the spec's: the extra waypoint lies 0.4 m past the start at
least and 0.8 m before the obstacle's near edge at least, 0.15–0.45 m to one side of the straight run-up, inside the
0.75–2.25 m corridor; the robot faces it (±0.3 rad); the rest of the task is the one without it."""

from __future__ import annotations

import numpy as np
import pytest

from s3d_trainer.env.terrains import OBSTACLE_FRONT_M, TILE_X_M, TILE_Y_M, TerrainConfig, build_curriculum

COLS = ("block_up", "block_down", "block", "rough_block", "gap", "hurdle", "flat")


def _tasks(prob: float, kinds=("block", "block_down", "block_up", "rough_block"), n: int = 600, seed: int = 3):
    ct = build_curriculum(TerrainConfig(columns=COLS, n_levels=2, seed=0, distractors=True, plan_offset_m=(0.3, 1.2),
                                        pre_waypoint_prob=prob, pre_waypoint_kinds=kinds))
    rng = np.random.default_rng(seed)
    level = rng.integers(0, 2, n)
    col = rng.integers(0, len(COLS), n)
    start, yaw, wps, count, _ = ct.sample_tasks(level, col, np.random.default_rng(seed))
    o = np.stack([col * TILE_X_M, level * TILE_Y_M], axis=-1)
    return col, start - o, yaw, wps - o[:, None, :], count


def test_without_pre_waypoints_obstacle_tasks_have_two_waypoints():
    col, _, _, _, count = _tasks(0.0)
    kinds = np.array(COLS)[col]
    assert (count[kinds != "flat"] == 2).all()


def test_pre_waypoint_lies_before_the_run_up_and_to_one_side():
    col, start, yaw, wps, count = _tasks(1.0)
    kinds = np.array(COLS)[col]
    climb = np.isin(kinds, ["block", "block_down", "block_up", "rough_block"])
    assert (count[climb] == 3).all() and (count[np.isin(kinds, ["gap", "hurdle"])] == 2).all()
    s, w, y = start[climb], wps[climb], yaw[climb]
    front = np.array([OBSTACLE_FRONT_M[k] for k in kinds[climb]])
    pre, w0 = w[:, 0], w[:, 1]
    assert (pre[:, 0] >= s[:, 0] + 0.4 - 1e-9).all() and (pre[:, 0] <= front - 0.8 + 1e-9).all()
    # off the straight line from the start to the old waypoint 0 by 0.15-0.45 m (measured along y)
    f = (pre[:, 0] - s[:, 0]) / (w0[:, 0] - s[:, 0])
    off = pre[:, 1] - (s[:, 1] + f * (w0[:, 1] - s[:, 1]))
    inside = (pre[:, 1] > 0.75 + 1e-9) & (pre[:, 1] < 2.25 - 1e-9)
    assert (np.abs(off[inside]) >= 0.15 - 1e-9).all() and (np.abs(off[inside]) <= 0.45 + 1e-9).all()
    assert (off > 0.1).any() and (off < -0.1).any()  # both sides
    assert pre[:, 1].min() >= 0.75 - 1e-9 and pre[:, 1].max() <= 2.25 + 1e-9
    to_pre = np.arctan2(pre[:, 1] - s[:, 1], pre[:, 0] - s[:, 0])
    assert np.abs(np.angle(np.exp(1j * (y - to_pre)))).max() <= 0.3 + 1e-9
    # the robot turns at it: the run-up from it to waypoint 0 leaves at another angle than it arrived
    run_up = np.arctan2(w0[:, 1] - pre[:, 1], w0[:, 0] - pre[:, 0])
    assert np.mean(np.abs(run_up - to_pre) > np.deg2rad(10.0)) > 0.5


def test_pre_waypoint_keeps_the_rest_of_the_task():
    """Waypoints past the obstacle are where they were: the pre-waypoint draws come after them."""
    col, _, _, wps0, c0 = _tasks(0.0, kinds=("block_up",))
    col1, _, _, wps1, c1 = _tasks(1.0, kinds=("block_up",))
    up = np.array(COLS)[col] == "block_up"
    first_up = np.flatnonzero(up)[0]  # before the first block_up task the rng streams are the same
    assert c1[first_up] == 3 and np.allclose(wps1[first_up, 1:3], wps0[first_up, 0:2])


def test_unknown_pre_waypoint_kind_is_refused():
    with pytest.raises(ValueError, match="pre_waypoint_kinds"):
        build_curriculum(TerrainConfig(columns=("stairs",), n_levels=2, pre_waypoint_kinds=("stairs",)))


def test_stage5_uses_pre_waypoints_on_the_climbs():
    from s3d_trainer.stages import stage_config

    t = stage_config(5, 8).env.terrain
    assert t.pre_waypoint_prob > 0.0
    assert set(t.pre_waypoint_kinds) == {"block", "block_down", "block_up", "rough_block"}


def test_a_near_pre_waypoint_lies_on_the_run_up_line_just_before_the_obstacle():
    """``pre_near_prob`` = 1: the pre-waypoint lies 0.3–1.2 m before the near edge (never within 0.4 m of the
    start) and within 0.05 m of the straight line from the start to waypoint 0: the robot passes it and climbs."""
    kinds = ("block", "block_down", "block_up", "rough_block")
    ct = build_curriculum(TerrainConfig(columns=COLS, n_levels=2, seed=0, distractors=True, plan_offset_m=(0.3, 1.2),
                                        pre_waypoint_prob=1.0, pre_waypoint_kinds=kinds, pre_near_prob=1.0))
    rng = np.random.default_rng(4)
    n = 600
    level, col = rng.integers(0, 2, n), rng.integers(0, len(COLS), n)
    start, _, wps, count, _ = ct.sample_tasks(level, col, np.random.default_rng(4))
    o = np.stack([col * TILE_X_M, level * TILE_Y_M], axis=-1)
    start, wps = start - o, wps - o[:, None, :]
    k = np.array(COLS)[col]
    climb = np.isin(k, kinds)
    assert (count[climb] == 3).all()
    s, pre, w0 = start[climb], wps[climb, 0], wps[climb, 1]
    front = np.array([OBSTACLE_FRONT_M[c] for c in k[climb]])
    before = front - pre[:, 0]
    assert (before <= 1.2 + 1e-9).all() and (pre[:, 0] >= s[:, 0] + 0.4 - 1e-9).all()
    assert ((before >= 0.3 - 1e-9) | np.isclose(pre[:, 0], s[:, 0] + 0.4)).all()
    assert before.max() > 1.0 and before.min() < 0.5  # the whole range is drawn
    f = (pre[:, 0] - s[:, 0]) / (w0[:, 0] - s[:, 0])
    off = pre[:, 1] - (s[:, 1] + f * (w0[:, 1] - s[:, 1]))
    inside = (pre[:, 1] > 0.75 + 1e-9) & (pre[:, 1] < 2.25 - 1e-9)
    assert (np.abs(off[inside]) <= 0.05 + 1e-9).all()


def test_pre_near_m_must_be_a_positive_range():
    with pytest.raises(ValueError, match="pre_near_m"):
        build_curriculum(TerrainConfig(columns=COLS, n_levels=2, pre_near_m=(0.0, 1.0)))
