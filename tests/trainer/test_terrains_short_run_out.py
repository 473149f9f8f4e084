"""Short run-outs on step-ups (``TerrainConfig.short_run_out_*``): multi-level plans put their node on a platform
0.4 m past the riser. Expected values are the spec's: with probability p waypoint 0 lies 0.3-0.5 m past the riser
(x = 3.0 m on block_up and rough_block tiles), otherwise anywhere ``plan_offset_m`` (0.3-1.2 m) puts it."""

from __future__ import annotations

import numpy as np
import pytest

from s3d_trainer.env.terrains import TILE_X_M, TerrainConfig, build_curriculum

COLS = ("block_up", "rough_block", "block_down", "gap", "flat")
RISER_X_M = 3.0


def _w0_past_riser(prob: float, n: int = 2000, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """(kinds (n,), x of waypoint 0 past the riser (n,) m) for ``n`` drawn tasks."""
    ct = build_curriculum(TerrainConfig(columns=COLS, n_levels=2, seed=0, plan_offset_m=(0.3, 1.2),
                                        short_run_out_prob=prob))
    rng = np.random.default_rng(seed)
    level, col = rng.integers(0, 2, n), rng.integers(0, len(COLS), n)
    _, _, wps, _, _ = ct.sample_tasks(level, col, np.random.default_rng(seed))
    return np.array(COLS)[col], wps[:, 0, 0] - col * TILE_X_M - RISER_X_M


def test_short_run_outs_put_waypoint_0_just_past_the_riser():
    kinds, past = _w0_past_riser(1.0)
    up = np.isin(kinds, ["block_up", "rough_block"])
    assert past[up].min() >= 0.3 - 1e-9 and past[up].max() <= 0.5 + 1e-9


def test_share_of_short_run_outs_follows_the_probability():
    kinds, past0 = _w0_past_riser(0.0)
    _, past = _w0_past_riser(0.5)
    up = np.isin(kinds, ["block_up", "rough_block"])
    # plan_offset_m alone: U(0.3, 1.2), so 2/9 of them lie within 0.5 m; with p = 0.5: 0.5 + 0.5 · 2/9 = 0.61
    assert abs(np.mean(past0[up] <= 0.5) - 2 / 9) < 0.05
    assert abs(np.mean(past[up] <= 0.5) - (0.5 + 0.5 * 2 / 9)) < 0.05
    assert past[up].max() > 1.0  # the long ones are still drawn


def test_other_kinds_are_unchanged_in_a_batch_without_step_ups():
    # (in a mixed batch the extra draw shifts later tasks' random streams; their distribution is unchanged)
    ct0 = build_curriculum(TerrainConfig(columns=("gap", "block_down"), n_levels=2, seed=0, plan_offset_m=(0.3, 1.2)))
    ct1 = build_curriculum(TerrainConfig(columns=("gap", "block_down"), n_levels=2, seed=0, plan_offset_m=(0.3, 1.2),
                                         short_run_out_prob=1.0))
    level, col = np.zeros(50, dtype=np.int64), np.arange(50) % 2
    a = ct0.sample_tasks(level, col, np.random.default_rng(1))
    b = ct1.sample_tasks(level, col, np.random.default_rng(1))
    assert all(np.allclose(x, y, equal_nan=True) for x, y in zip(a, b))


def test_unknown_short_run_out_kind_is_refused():
    with pytest.raises(ValueError, match="short_run_out_kinds"):
        build_curriculum(TerrainConfig(columns=("gap",), n_levels=2, short_run_out_kinds=("gap",)))


def test_stage5_trains_short_run_outs_on_step_ups():
    from s3d_trainer.stages import stage_config

    t = stage_config(5, 8).env.terrain
    assert 0.0 < t.short_run_out_prob < 1.0 and t.plan_offset_m is not None
    assert set(t.short_run_out_kinds) == {"block_up", "rough_block"}
