"""A plan's run on rough tiles (``TerrainConfig.run_*``): with probability p a rough tile's task is three legs of
1.2-1.7 m along the tile, each within ±45° of +x, inside the tile's 0.4 m margin, the robot starting at x = 0.5 m
facing the first leg within ±15°; otherwise ``_flat_task``'s legs. Expected values are the spec's."""

from __future__ import annotations

import numpy as np

from s3d_trainer.env.terrains import MAX_WAYPOINTS, TILE_X_M, TILE_Y_M, TerrainConfig, build_curriculum


def _tasks(prob: float, n: int = 600, seed: int = 3):
    ct = build_curriculum(TerrainConfig(columns=("rough", "flat"), n_levels=4, seed=0, run_prob=prob))
    rng = np.random.default_rng(seed)
    level, col = rng.integers(0, 4, n), rng.integers(0, 2, n)
    start, yaw, wps, count, heads = ct.sample_tasks(level, col, np.random.default_rng(seed))
    o = ct.tile_origin(level, col)
    return col, start - o, yaw, wps - o[:, None, :], count, heads


def _is_run(start: np.ndarray, wps: np.ndarray) -> np.ndarray:
    pts = np.concatenate([start[:, None, :], wps], axis=1)
    d = np.diff(pts, axis=1)
    leg = np.hypot(d[..., 0], d[..., 1])
    ang = np.abs(np.arctan2(d[..., 1], d[..., 0]))
    return (np.isclose(start[:, 0], 0.5) & np.all((leg >= 1.2 - 1e-9) & (leg <= 1.7 + 1e-9), axis=1)
            & np.all(ang <= np.deg2rad(45.0) + 1e-9, axis=1))


def test_every_rough_task_is_a_run_inside_the_tile_at_probability_1():
    col, start, yaw, wps, count, heads = _tasks(1.0)
    rough = col == 0
    assert np.all(_is_run(start[rough], wps[rough]))
    assert np.all(count[rough] == MAX_WAYPOINTS) and np.all(np.isnan(heads[rough]))  # path headings
    w = wps[rough]
    assert w[..., 0].max() <= TILE_X_M - 0.4 + 1e-9 and w[..., 1].min() >= 0.4 - 1e-9
    assert w[..., 1].max() <= TILE_Y_M - 0.4 + 1e-9
    first = np.arctan2(w[:, 0, 1] - start[rough, 1], w[:, 0, 0] - start[rough, 0])
    assert np.all(np.abs(yaw[rough] - first) <= 0.26 + 1e-9)
    assert not np.any(_is_run(start[~rough], wps[~rough]))  # flat tiles keep their tasks


def test_share_of_runs_follows_the_probability():
    col, start, _, wps, _, _ = _tasks(0.6, n=2000)
    rough = col == 0
    assert abs(np.mean(_is_run(start[rough], wps[rough])) - 0.6) < 0.05
    col0, start0, _, wps0, _, _ = _tasks(0.0)
    assert not np.any(_is_run(start0[col0 == 0], wps0[col0 == 0]))


def test_stage5_trains_runs_on_rough_tiles():
    from s3d_trainer.stages import STAGE5_ROUGH_RUN_PROB, stage_config

    assert stage_config(5, 4).env.terrain.run_prob == STAGE5_ROUGH_RUN_PROB > 0.0
    assert stage_config(4, 4).env.terrain.run_prob == 0.0


def test_runs_keep_the_margin_over_many_draws():
    """20 000 runs: every waypoint inside the 0.4 m margin, every leg within ±45° (mirroring alone left 0.2 % out)."""
    from s3d_trainer.env.terrains import _run_task

    rng = np.random.default_rng(11)
    ys, angs = [], []
    for _ in range(20_000):
        start, _, w = _run_task(rng, (1.2, 1.7), np.deg2rad(45.0))
        pts = np.vstack([start, w])
        d = np.diff(pts, axis=0)
        ys.append(w[:, 1])
        angs.append(np.abs(np.arctan2(d[:, 1], d[:, 0])))
    ys, angs = np.concatenate(ys), np.concatenate(angs)
    assert ys.min() >= 0.4 - 1e-9 and ys.max() <= TILE_Y_M - 0.4 + 1e-9
    assert angs.max() <= np.deg2rad(45.0) + 1e-9
