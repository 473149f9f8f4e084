"""Walls beside climbs (``TerrainConfig.climb_wall_*``): a plan takes a block in a wall's opening close to the wall
(built-in min_energy: 0.375 m from it), which the stage-5 policy climbed 15 of 40 times against 1.00 in the open.
Expected values are the config's: a 1 m wall on the step from the riser, its face 0.8-1.2 m from the tile's side,
tasks square on 0.3-0.6 m from the face, the rest of the map unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from s3d_trainer.env.terrains import TILE_Y_M, TerrainConfig, build_curriculum, tile_slices

COLS = ("block_up", "gap", "block_up", "block")


def _ct(prob: float, **kw):
    return build_curriculum(TerrainConfig(columns=COLS, n_levels=3, seed=2, distractors=True,
                                          plan_offset_m=(0.3, 1.2), climb_wall_prob=prob, oblique_prob=1.0,
                                          oblique_max_rad=np.deg2rad(30.0), **kw))


def test_walls_stand_on_block_up_steps_and_leave_the_rest_of_the_map_alone():
    plain, walled = _ct(0.0), _ct(1.0)
    assert plain.wall_face is None
    face = walled.wall_face
    up = np.array([k == "block_up" for k in COLS])
    assert np.isfinite(face[:, up]).all() and np.isnan(face[:, ~up]).all()
    h0, h1 = plain.terrain.heights, walled.terrain.heights
    for lv in range(3):
        for c in range(len(COLS)):
            rs, cs = tile_slices(lv, c, h0.shape[0])
            a, b = h0[rs, cs], h1[rs, cs]
            if not up[c]:
                assert np.array_equal(a, b)  # the walls' own stream: nothing else moved
                continue
            changed = a != b
            xs = (np.arange(a.shape[1]) + 0.5) * 0.05
            ys = TILE_Y_M - (np.arange(a.shape[0]) + 0.5) * 0.05
            assert np.allclose(b[changed], walled.params[lv, c] + 1.0)  # 1 m over the step
            assert (xs[changed.any(axis=0)] > 3.0).all() and 0.8 - 0.05 <= np.ptp(xs[changed.any(axis=0)]) + 0.05
            f = face[lv, c]
            wall_ys = ys[changed.any(axis=1)]
            assert (wall_ys < f).all() if not walled.mirror[lv, c] else (wall_ys > f).all()


def test_tasks_climb_square_on_beside_the_wall():
    ct = _ct(1.0, pre_waypoint_prob=0.5, pre_waypoint_kinds=("block_up",))
    n = 300
    level = np.random.default_rng(0).integers(0, 3, n)
    col = np.where(np.arange(n) % 2 == 0, 0, 2)
    start, yaw, wps, count, _ = ct.sample_tasks(level, col, np.random.default_rng(1))
    o = ct.tile_origin(level, col)
    start, wps = start - o, wps - o[:, None, :]
    face = ct.wall_face[level, col]
    away = np.where(ct.mirror[level, col], -1.0, 1.0)
    clear = away * (start[:, 1] - face)
    assert (clear >= 0.3 - 1e-9).all() and (clear <= 0.6 + 1e-9).all()
    riser = wps[np.arange(n), count - 2]  # the waypoint past the riser (after any pre-waypoint)
    assert np.allclose(riser[:, 1], start[:, 1])  # square on, at the start's clearance: never oblique
    pre = count == 3
    assert pre.any() and (away[pre] * (wps[pre, 0, 1] - start[pre, 1]) >= -1e-9).all()  # turns in from the open side
    assert (away * (wps[np.arange(n), count - 1, 1] - face) >= 0.3 - 1e-9).all()


def test_stage5_puts_walls_beside_some_climbs():
    from s3d_trainer.stages import stage_config

    cfg = stage_config(5, 8).env.terrain
    assert 0.0 < cfg.climb_wall_prob < 1.0
    ct = build_curriculum(cfg)
    up = [c for c, k in enumerate(cfg.columns) if k == "block_up"]
    assert 2 <= np.isfinite(ct.wall_face[:, up]).sum() <= 8  # a few of the 16 step-up tiles


@pytest.mark.parametrize("bad", [dict(climb_wall_prob=1.5), dict(climb_wall_face_m=(0.0, 1.0)),
                                 dict(climb_wall_face_m=(1.5, 2.0))])
def test_bad_wall_settings_are_refused(bad):
    with pytest.raises(ValueError, match="climb_wall"):
        build_curriculum(TerrainConfig(columns=COLS, n_levels=2, **bad))
