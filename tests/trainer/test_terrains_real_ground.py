"""Real-ground terrain kinds (stage 5): heights match their spec, tile models share one size signature and step
together in one rollout, the map the policy scans is the map the physics uses."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from s3d_trainer.env import terrains as T
from s3d_trainer.env.go1_env import Go1WaypointEnv, build_tile_models
from s3d_trainer.env.terrains import TerrainConfig, build_curriculum, tile_slices

COLS = ("flat", "rough", "slope", "stairs", "hurdle_var", "rough_block", "gap")


@pytest.fixture(scope="module")
def ct():
    return build_curriculum(TerrainConfig(columns=COLS, n_levels=2, seed=0))


def _tile(ct, kind, lv):
    rs, cs = tile_slices(lv, COLS.index(kind), ct.terrain.shape[0])
    return ct.terrain.heights[rs, cs].astype(np.float64), ct.base[rs, cs], ct.top[rs, cs]


def test_every_kind_builds_and_only_real_kinds_have_a_live_hfield(ct):
    for c, k in enumerate(COLS):
        assert ct.hf_tile[:, c].all() == (k in T.REAL_KINDS)
    assert np.isfinite(ct.terrain.heights).all()


def test_rough_amplitude_and_stones(ct):
    for lv in range(2):
        h, base, top = _tile(ct, "rough", lv)
        amp = T.level_param("rough", lv, 2)
        assert np.abs(base).max() <= amp + 1e-6 and np.abs(base).max() > 0.8 * amp
        stones = top[~np.isnan(top)]
        assert stones.size > 0 and stones.max() <= T.STONE_PER_AMP * amp + 1e-6
        assert np.allclose(h, np.where(np.isnan(top), base, np.maximum(base, np.nan_to_num(top, nan=-9))))


def test_slope_angle(ct):
    for lv in range(2):
        h, *_ = _tile(ct, "slope", lv)
        prof = h[h.shape[0] // 2]
        ang = T.level_param("slope", lv, 2)
        grad = np.diff(prof) / T.RES_M
        assert np.isclose(grad.max(), np.tan(ang), rtol=1e-3) and np.isclose(grad.min(), -np.tan(ang), rtol=1e-3)
        assert np.isclose(prof.max(), T.SLOPE_RAMP_M * np.tan(ang), atol=0.01)


def test_stairs_risers_and_treads(ct):
    for lv in range(2):
        h, *_ = _tile(ct, "stairs", lv)
        prof = h[h.shape[0] // 2]
        riser = T.level_param("stairs", lv, 2)
        tread = float(ct.extra[lv, COLS.index("stairs")])
        steps = np.diff(prof)
        ups, downs = steps[steps > 1e-6], steps[steps < -1e-6]
        assert len(ups) == len(downs) == T.STAIR_STEPS
        assert np.allclose(ups, riser, atol=1e-5) and np.allclose(downs, -riser, atol=1e-5)
        edges = np.flatnonzero(steps > 1e-6) * T.RES_M
        assert np.allclose(np.diff(edges), tread, atol=T.RES_M + 1e-9)
        assert 0.25 - 1e-9 <= tread <= 0.45 + 1e-9


def test_hurdle_thickness_and_height(ct):
    for lv in range(2):
        h, base, top = _tile(ct, "hurdle_var", lv)
        th = float(ct.extra[lv, COLS.index("hurdle_var")])
        assert T.HURDLE_THICK_M[0] <= th <= T.HURDLE_THICK_M[1]
        bar = ~np.isnan(top)
        assert np.allclose(top[bar], T.level_param("hurdle_var", lv, 2))
        assert abs(bar[0].sum() * T.RES_M - th) <= T.RES_M + 1e-9


def test_every_level_has_a_thin_hurdle_when_two_columns_share_the_bands():
    """Two hurdle_var columns split HURDLE_THICK_M into a thin and a thick band, swapping them level by level: a
    thickness fixed per tile (U over the whole range) left the 0.25-0.35 m levels without a bar under 0.14 m."""
    cfg = T.TerrainConfig(columns=("hurdle_var", "flat", "hurdle_var"), n_levels=4, distractors=False, seed=7)
    ct = T.build_curriculum(cfg)
    lo, hi = T.HURDLE_THICK_M
    mid = (lo + hi) / 2
    th = ct.extra[:, [0, 2]]
    assert ((th >= lo) & (th <= hi)).all()
    # band (k + level) mod 2: the first column is thin on even levels, the second on odd ones
    assert (th[0::2, 0] < mid).all() and (th[1::2, 0] >= mid).all()
    assert (th[1::2, 1] < mid).all() and (th[0::2, 1] >= mid).all()


def test_tile_models_share_a_signature_and_step_in_one_rollout(ct, make_env_cfg):
    models = build_tile_models(ct)
    flat = [m for row in models for m in row]
    sig = {(m.nq, m.nv, m.nu, m.ngeom, m.nsensordata, m.nhfielddata) for m in flat}
    assert len(sig) == 1
    cfg = make_env_cfg(len(COLS) * 2)
    env = Go1WaypointEnv(replace(cfg, terrain=TerrainConfig(columns=COLS, n_levels=2, seed=0)))
    try:
        assert len({id(m) for m in env.models}) > 1  # robots on different tile models, one rollout call
        for _ in range(5):
            obs, *_ = env.step(np.zeros((env.n, 12)))
        assert np.isfinite(obs).all()
    finally:
        env.close()


def test_physics_ground_is_the_scanned_map(ct):
    """A ray cast down onto each real-ground tile model hits the map height the policy scans (within the hfield's
    linear interpolation between cell centres)."""
    models = build_tile_models(ct)
    rng = np.random.default_rng(0)
    for kind in ("rough", "slope", "stairs", "rough_block"):
        c = COLS.index(kind)
        m = models[1][c]
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        gid = np.zeros(1, np.int32)
        x0, y0 = c * T.TILE_X_M, 1 * T.TILE_Y_M
        for _ in range(20):
            # at cell centres the hfield vertex equals the cell value
            i, j = rng.integers(2, 118), rng.integers(2, 58)
            x, y = x0 + (i + 0.5) * T.RES_M, y0 + (j + 0.5) * T.RES_M
            dist = mujoco.mj_ray(m, d, np.array([x, y, 3.0]), np.array([0, 0, -1.0]), None, 1, -1, gid)
            hz = float(ct.terrain.height_at(np.array([x]), np.array([y]))[0])
            assert abs((3.0 - dist) - hz) < 1e-3, (kind, x, y, 3.0 - dist, hz)



def test_real_ground_eval_cells_match_their_spec():
    from s3d_trainer import evaluate as E

    t, plan = E.real_cell_map_and_plan("slope_up_deg", 20.0)
    prof = t.heights[t.shape[0] // 2].astype(np.float64)
    assert np.isclose(np.diff(prof).max() / t.resolution, np.tan(np.deg2rad(20.0)), rtol=1e-3)
    t, plan = E.real_cell_map_and_plan("stairs_down_m", 0.15)
    steps = np.diff(t.heights[t.shape[0] // 2].astype(np.float64))
    assert np.allclose(steps[np.abs(steps) > 1e-6], -0.15, atol=1e-5) and (np.abs(steps) > 1e-6).sum() == 5
    t, plan = E.real_cell_map_and_plan("rough_m", 0.05, seed=3)
    assert t.heights.min() >= -0.05 - 1e-6 and t.heights.max() <= 1.45 * 0.05 + 1e-6
    assert np.isclose(np.hypot(*np.diff(plan[:, :2], axis=0).T).sum(), 8.0)
    t, plan = E.real_cell_map_and_plan("hurdle_t0.1_m", 0.3)
    row = t.heights[t.shape[0] // 2]
    assert np.isclose(row.max(), 0.3) and np.isclose((row > 0).sum() * t.resolution, 0.1)
    t, plan = E.real_cell_map_and_plan("climb_oblique_m", 0.4)  # a 0.4 m step taken 25° off square on
    assert np.allclose(np.degrees(plan[1:, 2]), 25.0) and np.isclose(t.heights.max(), 0.4)
    xs = (np.arange(t.shape[1]) + 0.5) * t.resolution
    assert np.allclose(t.heights[:, xs > 3.0], 0.4) and np.allclose(t.heights[:, xs < 3.0], 0.0)
    assert (plan[:, 1] > 0.3).all() and (plan[:, 1] < 4.0 - 0.3).all()  # on the map, clear of its sides
    t, plan = E.real_cell_map_and_plan("climb_short_m", 0.6)  # the multi-level plans' geometry: 0.4 m run-out
    xs = (np.arange(t.shape[1]) + 0.5) * t.resolution
    assert np.allclose(t.heights[:, xs > 3.0], 0.6) and np.allclose(t.heights[:, xs < 3.0], 0.0)
    assert np.isclose(plan[1, 0] - 3.0, 0.4) and np.allclose(plan[:, 2], 0.0)
    t, plan = E.real_cell_map_and_plan("climb_running_m", 0.6)  # reached walking: a waypoint 1 m before the riser
    assert np.allclose(t.heights[:, xs > 3.0], 0.6)
    assert np.allclose(plan[:3, 0], [0.5, 2.0, 4.2]) and np.allclose(plan[:, 2], 0.0)
    t, plan = E.real_cell_map_and_plan("climb_by_wall_m", 0.48)  # min_energy's first climb: a 0.48 m block at
    xs = (np.arange(t.shape[1]) + 0.5) * t.resolution  # x = 4-5.2 m in a 1 m wall's opening (y < 1.625 m)
    ys = 4.0 - (np.arange(t.shape[0]) + 0.5) * t.resolution  # row 0 is the top (highest y)
    on = (xs > 4.0) & (xs < 5.2)
    assert np.allclose(t.heights[:, ~on], 0.0)
    assert np.allclose(t.heights[np.ix_(ys > 1.625, on)], 0.48) and np.allclose(t.heights[np.ix_(ys < 1.625, on)], 1.0)
    assert np.isclose(np.degrees(plan[1, 2]), -22.0) and np.allclose(plan[2, 2], 0.0)  # a 22° turn at waypoint 1,
    assert np.allclose(plan[1:3], [[2.1, 2.0, plan[1, 2]], [4.425, 2.0, 0.0]])  # 1.9 m before the riser, and on
    assert (plan[:, :2] > 0.3).all() and (plan[:, 0] < 7.5 - 0.3).all()  # the top 0.425 m past it, by the wall
    far, far_plan = E.by_wall_map_and_plan(0.48, clear_m=0.7)  # bench/climb_by_wall.py's variant: the wall moved
    assert np.allclose(far.heights[np.ix_(ys < 1.3, on)], 1.0) and np.allclose(far.heights[np.ix_(ys > 1.3, on)], 0.48)
    assert np.allclose(far_plan, plan)  # the same path, 0.7 m from the wall's face
    t, plan = E.real_cell_map_and_plan("climb_down_oblique_m", 0.3)  # a step down at x = 3 m, 40° off square
    xs = (np.arange(t.shape[1]) + 0.5) * t.resolution
    assert np.allclose(t.heights[:, xs < 3.0], 0.3) and np.allclose(t.heights[:, xs > 3.0], 0.0)
    assert np.allclose(np.degrees(plan[1:, 2]), 40.0) and (plan[:, 1] < 5.5 - 0.3).all()
    t, plan = E.real_cell_map_and_plan("climb_steep_m", 0.15)  # 3 terraces from x = 3 m, crossed 55° off square
    xs = (np.arange(t.shape[1]) + 0.5) * t.resolution
    row = t.heights[t.shape[0] // 2].astype(np.float64)
    steps = np.flatnonzero(np.diff(row) > 1e-6)
    assert len(steps) == E.STEEP_RISERS and np.allclose(np.diff(row)[steps], 0.15, atol=1e-5)
    assert np.allclose(np.diff(xs[steps]), E.STEEP_TREAD_M) and np.isclose(xs[steps[0]] + t.resolution / 2, 3.0)
    assert np.allclose(np.degrees(plan[1:, 2]), E.STEEP_OBLIQUE_EVAL_DEG)
    assert (plan[:, 1] > 0.3).all() and (plan[:, 1] < 8.0 - 0.3).all() and (plan[:, 0] < 7.0 - 0.3).all()
    assert np.hypot(*np.diff(plan[:, :2], axis=0).T).max() <= 2.5  # edges as long as a plan's at most
    c = np.cos(np.deg2rad(E.STEEP_OBLIQUE_EVAL_DEG))
    assert np.allclose(plan[0, :2], (3.0 - 2.0 * c, 1.0))  # a 2 m run-up along the line
    down, dplan = E.real_cell_map_and_plan("climb_down_steep_m", 0.15)  # the same terraces walked down
    drow = down.heights[down.shape[0] // 2].astype(np.float64)
    dsteps = np.flatnonzero(np.diff(drow) < -1e-6)
    assert len(dsteps) == E.STEEP_RISERS and np.allclose(np.diff(drow)[dsteps], -0.15, atol=1e-5)
    assert np.allclose(xs[dsteps], xs[steps]) and np.allclose(dplan, plan)
    t, plan = E.real_cell_map_and_plan("gap_oblique_m", 0.2)  # a 1 m deep trench at x = 3-3.2 m, 35° off square
    xs = (np.arange(t.shape[1]) + 0.5) * t.resolution
    assert np.allclose(t.heights[:, (xs > 3.0) & (xs < 3.2)], -1.0) and np.allclose(t.heights[:, xs > 3.2], 0.0)
    assert np.allclose(np.degrees(plan[1:, 2]), E.GAP_OBLIQUE_EVAL_DEG) and (plan[:, 1] < 6.0 - 0.3).all()
    assert plan[0, 0] < 3.0 < plan[1, 0] and plan[-1, 0] < 7.0 - 0.3


def test_real_ground_eval_quick_writes_the_limits(tmp_path):
    from s3d_shared.observation import OBS_DIM
    from s3d_shared.policy import MLPPolicy
    from s3d_trainer.evaluate import QUICK_REAL_SIZES, REAL_LIMITS, run_eval

    rng = np.random.default_rng(0)
    pol = MLPPolicy([rng.standard_normal((12, OBS_DIM)) * 0.01], [np.zeros(12)], np.zeros(OBS_DIM),
                    np.ones(OBS_DIM), {"stage": 0})
    p = pol.save(tmp_path / "p.npz")
    rep = run_eval(trials=1, policy_path=p, out_path=tmp_path / "cap.json", quick=True, log=lambda s: None,
                   cells="real")
    assert set(rep["curves"]) >= set(QUICK_REAL_SIZES)
    lim = rep["real_ground"]
    assert {k for k, v in REAL_LIMITS.items() if v in QUICK_REAL_SIZES} == set(lim)
    assert lim["max_slope_up_deg"] == 0.0 and lim["min_friction"] is None  # a standing policy passes nothing


def test_capability_png_panels_name_real_curves_and_cover_every_limit():
    from s3d_trainer.evaluate import PANEL_MARKS, REAL_LIMITS, REAL_PANELS, REAL_SIZES

    shown = {k for _, series in REAL_PANELS for k, _ in series}
    assert shown <= set(REAL_SIZES) and set(REAL_LIMITS.values()) <= shown
    assert all(len(series) <= len(PANEL_MARKS) for _, series in REAL_PANELS)  # zip would drop a curve


def test_a_config_range_replaces_the_kinds_level_range():
    """``TerrainConfig.level_ranges``: the top rough_block level's step is the config's 0.6 m, not 0.5 m, and the
    top layer draws it; other kinds keep ``LEVEL_RANGES``."""
    cfg = TerrainConfig(columns=("rough_block", "block_up"), n_levels=3, seed=0,
                        level_ranges=(("rough_block", 0.1, 0.6),))
    ct2 = build_curriculum(cfg)
    assert np.allclose(ct2.params[:, 0], [0.1, 0.35, 0.6])
    assert np.allclose(ct2.params[:, 1], [T.LEVEL_RANGES["block_up"][0], np.mean(T.LEVEL_RANGES["block_up"]),
                                          T.LEVEL_RANGES["block_up"][1]])
    rs, cs = tile_slices(2, 0, ct2.terrain.shape[0])
    top = ct2.top[rs, cs]
    step = top[:, round(3.0 / T.RES_M):]  # the step from x = 3 m to the tile's end
    assert step.min() == pytest.approx(0.6, abs=1e-6) and np.median(step) == pytest.approx(0.6, abs=1e-6)
    assert T.level_param("rough_block", 2, 3) == pytest.approx(T.LEVEL_RANGES["rough_block"][1])


@pytest.mark.parametrize("entries", [(("stone", 0.0, 0.1),), (("rough_block", 0.6, 0.5),),
                                     (("rough_block", -0.1, 0.5),),
                                     (("rough_block", 0.1, 0.5), ("rough_block", 0.1, 0.6))])
def test_a_bad_level_range_is_refused(entries):
    with pytest.raises(ValueError, match="level_ranges"):
        build_curriculum(TerrainConfig(columns=("rough_block",), n_levels=2, level_ranges=entries))


def test_stage5_climbs_0_6_m_on_rough_block_tiles():
    from s3d_trainer.stages import STAGE5_ROUGH_BLOCK_M, stage_config

    t = stage_config(5, 4).env.terrain
    assert dict((k, (lo, hi)) for k, lo, hi in t.level_ranges)["rough_block"] == STAGE5_ROUGH_BLOCK_M
    assert STAGE5_ROUGH_BLOCK_M[1] == T.LEVEL_RANGES["block_up"][1] == 0.6
    assert stage_config(4, 4).env.terrain.level_ranges == ()


def test_stones_stand_on_the_rough_block_step(ct):
    """No cell of the step (x ≥ 3 m) lies below it: stones past the riser stand on it, up to STONE_PER_AMP · a above
    it, and the ground before the riser keeps its stones."""
    for lv in range(2):
        h, base, top = _tile(ct, "rough_block", lv)
        p = ct.params[lv, COLS.index("rough_block")]
        amp = 0.01 + 0.03 * lv  # the tile's roughness (frac = lv with 2 levels)
        step, before = h[:, round(3.0 / T.RES_M):], top[:, : round(3.0 / T.RES_M)]
        assert step.min() >= p - 1e-6
        assert step.max() <= p + T.STONE_PER_AMP * amp + 1e-6
        assert np.isfinite(before).any() and np.nanmax(before) <= T.STONE_PER_AMP * amp + 1e-6
