"""Oblique run-ups on obstacle tiles (``TerrainConfig.oblique_*``): plans on real maps take a platform's edge at an
angle, so stage-5 tasks must too. Expected values are the spec's: angles within ±30°, the run-up from the start to
waypoint 0 at that angle, the robot's yaw turned with it, everything inside the 0.75–2.25 m corridor that keeps
clear of the distractor bands (y < 0.6 m, y > 2.4 m)."""

from __future__ import annotations

import numpy as np
import pytest

from s3d_trainer.env.terrains import TILE_X_M, TILE_Y_M, TerrainConfig, build_curriculum

COLS = ("block_up", "block_down", "block", "gap", "hurdle")
MAX = np.deg2rad(30.0)


def _tasks(prob: float, n: int = 400, seed: int = 3):
    ct = build_curriculum(TerrainConfig(columns=COLS, n_levels=2, seed=0, distractors=True, plan_offset_m=(0.3, 1.2),
                                        oblique_prob=prob, oblique_max_rad=MAX if prob else 0.0))
    rng = np.random.default_rng(seed)
    level = rng.integers(0, 2, n)
    col = rng.integers(0, len(COLS), n)
    start, yaw, wps, count, _ = ct.sample_tasks(level, col, np.random.default_rng(seed))
    o = np.stack([col * TILE_X_M, level * TILE_Y_M], axis=-1)
    return start - o, yaw, wps - o[:, None, :], count


def test_square_on_without_oblique():
    start, yaw, wps, _ = _tasks(0.0)
    run_up = np.degrees(np.arctan2(wps[:, 0, 1] - start[:, 1], wps[:, 0, 0] - start[:, 0]))
    assert np.abs(run_up).max() < 12.0  # ±0.3 m corridor and ±0.25 m jitter over ≥ 2.3 m
    assert np.abs(yaw).max() <= 0.3 + 1e-12


def test_oblique_run_ups_cross_at_an_angle_inside_the_corridor():
    start, yaw, wps, count = _tasks(1.0)
    run_up = np.arctan2(wps[:, 0, 1] - start[:, 1], wps[:, 0, 0] - start[:, 0])
    assert np.abs(run_up).max() <= MAX + 1e-9
    assert np.mean(np.abs(run_up) > np.deg2rad(15.0)) > 0.3  # it really is oblique, both ways
    assert (run_up > np.deg2rad(10.0)).any() and (run_up < -np.deg2rad(10.0)).any()
    assert np.abs(yaw - run_up).max() <= 0.3 + 1e-9  # the robot faces its run-up (±0.3 rad as square on)
    k = np.arange(wps.shape[1])[None, :] < count[:, None]
    ys = np.concatenate([start[:, 1], wps[:, :, 1][k]])
    assert ys.min() >= 0.75 - 1e-9 and ys.max() <= 2.25 + 1e-9


@pytest.mark.parametrize("prob", [0.0, 0.5])
def test_start_x_and_waypoint_x_unchanged(prob):
    start, _, wps, _ = _tasks(prob)
    assert ((start[:, 0] >= 0.8) & (start[:, 0] <= 1.2)).all()
    assert (wps[:, 0, 0] > 2.5).all()  # the first waypoint is on or past the obstacle, as square-on tasks


def test_long_run_ups_at_the_band_limit_stay_inside():
    """A run-up so long that ±30° would leave the corridor is narrowed to its diagonal, never out of it (it once
    raised: tan(arctan(x)) overshot the band by an ulp)."""
    from s3d_trainer.env.terrains import _oblique

    rng = np.random.default_rng(0)
    for _ in range(2000):
        w = np.array([[5.0, 1.5], [5.6, 1.4]])
        ys, a = _oblique(w, 1.0, MAX, rng)
        assert 0.75 - 1e-9 <= ys <= 2.25 + 1e-9 and (w[:, 1] >= 0.75 - 1e-9).all() and (w[:, 1] <= 2.25 + 1e-9).all()
        assert abs(np.arctan2(w[0, 1] - ys, 4.0)) <= abs(a) + 1e-9


def test_only_the_configured_kinds_run_up_obliquely():
    """Stage 5 runs up obliquely on the climbs and on gaps no wider than 0.45 m: hurdles and wide gaps stay square
    on."""
    from s3d_trainer.stages import stage_config

    terrain = stage_config(5, 8).env.terrain
    assert set(terrain.oblique_kinds) == {"block", "block_down", "block_up", "rough_block", "gap"}
    assert terrain.oblique_size_max == (("gap", 0.45),)
    ct = build_curriculum(TerrainConfig(columns=COLS, n_levels=2, seed=0, distractors=True, plan_offset_m=(0.3, 1.2),
                                        oblique_prob=1.0, oblique_max_rad=MAX, oblique_kinds=("block_up",)))
    rng = np.random.default_rng(1)
    col = np.repeat(np.arange(len(COLS)), 80)
    level = rng.integers(0, 2, len(col))
    start, _, wps, _, _ = ct.sample_tasks(level, col, np.random.default_rng(2))
    run_up = np.degrees(np.abs(np.arctan2(wps[:, 0, 1] - start[:, 1], wps[:, 0, 0] - start[:, 0])))
    by_kind = {k: run_up[col == i] for i, k in enumerate(COLS)}
    assert np.mean(by_kind["block_up"] > 15.0) > 0.3
    for k in ("block_down", "block", "gap", "hurdle"):
        assert by_kind[k].max() < 12.0, k  # square on, as without oblique run-ups


def test_a_kind_that_cannot_run_up_obliquely_is_refused():
    with pytest.raises(ValueError, match="oblique_kinds"):
        build_curriculum(TerrainConfig(columns=COLS, n_levels=2, oblique_prob=0.5, oblique_max_rad=MAX,
                                       oblique_kinds=("wall",)))


def test_a_size_cap_keeps_wide_obstacles_square_on():
    """``oblique_size_max``: gaps up to the cap run up obliquely, wider ones square on (the 8-level stage-5 range
    0.1-0.9 m: levels 0-3 are 0.10-0.44 m)."""
    cols = ("gap",)
    ct = build_curriculum(TerrainConfig(columns=cols, n_levels=8, seed=0, distractors=True, plan_offset_m=(0.3, 1.2),
                                        oblique_prob=1.0, oblique_max_rad=MAX, oblique_kinds=("gap",),
                                        oblique_size_max=(("gap", 0.45),)))
    level = np.repeat(np.arange(8), 60)
    col = np.zeros_like(level)
    start, _, wps, _, _ = ct.sample_tasks(level, col, np.random.default_rng(4))
    start, wps = start - ct.tile_origin(level, col), wps - ct.tile_origin(level, col)[:, None, :]
    run_up = np.degrees(np.abs(np.arctan2(wps[:, 0, 1] - start[:, 1], wps[:, 0, 0] - start[:, 0])))
    narrow = ct.params[level, col] <= 0.45
    assert narrow.sum() == 4 * 60
    assert np.mean(run_up[narrow] > 15.0) > 0.3 and run_up[narrow].max() <= 30.0 + 1e-6
    assert run_up[~narrow].max() < 12.0  # square on, as without oblique run-ups


def test_a_size_cap_on_a_kind_that_does_not_run_up_obliquely_is_refused():
    with pytest.raises(ValueError, match="oblique_size_max"):
        build_curriculum(TerrainConfig(columns=COLS, n_levels=2, oblique_prob=0.5, oblique_max_rad=MAX,
                                       oblique_kinds=("block_up",), oblique_size_max=(("gap", 0.4),)))
