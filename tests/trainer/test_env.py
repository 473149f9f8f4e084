"""The batched Go1 env: shapes, finiteness, resets, curriculum, and the shared observation code."""

import numpy as np
import pytest

from s3d_shared import executor, observation
from s3d_trainer.env import go1_env
from s3d_trainer.env.go1_env import CRITIC_DIM, Go1WaypointEnv
from s3d_trainer.env.terrains import TerrainConfig, build_curriculum
from s3d_trainer.rewards import TERMS, RewardConfig


def test_observation_code_is_the_executors():
    assert go1_env.build_observation is observation.build_observation is executor.build_observation
    assert go1_env.WaypointTask is observation.WaypointTask is executor.WaypointTask


def test_env_steps_with_finite_obs_and_rewards(make_env_cfg):
    env = Go1WaypointEnv(make_env_cfg(8))
    try:
        obs, critic = env.observations()
        assert obs.shape == (8, observation.OBS_DIM) and critic.shape == (8, CRITIC_DIM)
        assert obs.dtype == np.float32 and np.isfinite(obs).all() and np.isfinite(critic).all()
        rng = np.random.default_rng(0)
        joints0 = obs[:, 6:18].copy()
        for _ in range(30):
            obs, critic, rew, term, trunc, info = env.step(rng.standard_normal((8, 12)))
            assert obs.shape == (8, observation.OBS_DIM) and rew.shape == (8,)
            assert np.isfinite(obs).all() and np.isfinite(critic).all() and np.isfinite(rew).all()
            assert set(info["reward_terms"]) <= set(TERMS)
        # the physics runs: random targets moved every robot's joints (obs[6:18], angles - default)
        assert np.all(np.abs(obs[:, 6:18] - joints0).max(axis=1) > 0.05)
    finally:
        env.close()


def test_zero_actions_stand_upright_on_their_tiles(make_env_cfg):
    """Holding the default pose for 0.6 s, no robot falls or leaves its tile, and each stays level: the gravity
    direction in the body frame (obs[3:6]) within ~11 deg of straight down."""
    env = Go1WaypointEnv(make_env_cfg(8))
    try:
        for _ in range(30):
            obs, _, _, term, trunc, _ = env.step(np.zeros((8, 12)))
            assert not term.any() and not trunc.any()
        assert np.all(obs[:, 5] < -0.98)
    finally:
        env.close()


def test_truncation_resets_and_curriculum_moves(make_env_cfg):
    env = Go1WaypointEnv(make_env_cfg(8, init_max_level=0))
    try:
        env.episode_len[:] = env.max_episode_length - 1
        env.task.index[:4] = 0
        _, _, _, term, trunc, info = env.step(np.zeros((8, 12)))
        done = term | trunc
        assert done.all() and "episodes" in info
        assert np.all(env.episode_len == 0) and np.all(env.task.index == 0)
        # an env that finished its waypoints is promoted, one that reached none is not
        before = env.level.copy()
        env._update_curriculum(np.ones(8, bool), np.array([True] * 4 + [False] * 4), np.zeros(8, bool))
        assert np.all(env.level[:4] == np.minimum(before[:4] + 1, 1)) and np.all(env.level[4:] == 0)
    finally:
        env.close()


def test_dense_reward_is_clipped_at_zero(make_env_cfg):
    cfg = make_env_cfg(4)
    env = Go1WaypointEnv(cfg)
    try:
        _, _, r0, *_ = env.step(np.zeros((4, 12)))
        assert np.all(r0 >= 0.0)  # only_positive dense sum, no sparse events at the first step
    finally:
        env.close()
    assert RewardConfig(weights={"tracking_goal_vel": 1.0}).only_positive


def test_curriculum_tiles_and_tasks_stay_on_the_tile():
    ct = build_curriculum(TerrainConfig(columns=("flat", "block_up", "gap", "hurdle", "wall", "block_edge"),
                                        n_levels=3, distractors=True, seed=0))
    rng = np.random.default_rng(0)
    lv = np.repeat(np.arange(3), 6)
    col = np.tile(np.arange(6), 3)
    start, yaw, wps, count, headings = ct.sample_tasks(lv, col, rng)
    o = ct.tile_origin(lv, col)
    for p in [start, *wps.transpose(1, 0, 2)]:
        rel = p - o
        assert np.all(rel >= 0.0) and np.all(rel[:, 0] <= 6.0) and np.all(rel[:, 1] <= 3.0)
    assert np.all(count >= 2)
    # obstacles grow with the level: block_up at level 2 is higher than at level 0
    assert ct.params[2, 1] > ct.params[0, 1]
    h = ct.terrain.height_at(o[1::6, 0] + 4.0, o[1::6, 1] + 1.5)  # on the block_up tiles, past the step
    assert np.all(np.diff(h) > 0)


def test_flat_approach_tasks_match_the_executors_start_alignment():
    cfg = TerrainConfig(columns=("flat",), n_levels=2, seed=0, flat_segment_m=(0.5, 2.5), approach_prob=1.0)
    ct = build_curriculum(cfg)
    rng = np.random.default_rng(1)
    n = 200
    start, yaw, wps, count, headings = ct.sample_tasks(np.zeros(n, int), np.zeros(n, int), rng)
    r = np.hypot(*(wps[:, 0] - start).T)
    assert np.all(r <= 0.5 + 1e-9) and r.max() > 0.3  # waypoint 0 within the executor's start offset
    np.testing.assert_allclose(headings[:, 0], yaw)  # target heading = the start yaw, not the direction
    assert np.isnan(headings[:, 1:]).all()
    legs = np.hypot(*(np.diff(wps, axis=1)).transpose(2, 0, 1))
    assert legs.min() < 1.0 and legs.max() > 2.0  # the planner's 0.5-2.5 m edges, not only 1-2 m
    task = observation.WaypointTask(wps, count, start)
    task.reset(np.ones(n, bool), wps, count, start, headings)
    np.testing.assert_allclose(task.headings[:, 0], yaw)
    np.testing.assert_allclose(task.headings[:, 1:], observation.WaypointTask.path_headings(start, wps)[:, 1:])


def test_easy_replay_episodes_do_not_move_the_curriculum(make_env_cfg):
    env = Go1WaypointEnv(make_env_cfg(8, init_max_level=0))
    try:
        env.level[:] = 0
        env.play_level[:] = 0
        env.play_level[:4] = -1  # a replay of another level than the curriculum's
        env._update_curriculum(np.ones(8, bool), np.ones(8, bool), np.ones(8, bool))
        assert np.all(env.level[:4] == 0) and np.all(env.level[4:] == 1)
    finally:
        env.close()


def test_top_level_robots_stay_there_with_top_stay_prob(make_env_cfg):
    """legged_gym's rule sends a robot that solved the top level to a random level; with ``top_stay_prob`` a share
    stays at the top (the sizes the capability limits rest on)."""
    # two levels: a random move lands on the top half the time, so the share is p + (1 − p) / 2
    for prob, lo, hi in ((0.0, 0.35, 0.65), (0.6, 0.7, 0.9), (1.0, 1.0, 1.0)):
        env = Go1WaypointEnv(make_env_cfg(8, init_max_level=0, top_stay_prob=prob))
        try:
            nl = env.curriculum.n_levels
            stayed = []
            for _ in range(40):
                env.level[:] = nl - 1
                env.play_level[:] = nl - 1
                env._update_curriculum(np.ones(8, bool), np.ones(8, bool), np.ones(8, bool))
                stayed.append(env.level == nl - 1)
            share = float(np.mean(stayed))  # with random moves 1/nl land on the top again by chance
            assert lo - 1e-9 <= share <= hi + 1e-9, (prob, share)
        finally:
            env.close()


def test_wall_tasks_round_the_open_end_on_free_ground():
    ct = build_curriculum(TerrainConfig(columns=("wall",), n_levels=4, distractors=True, seed=3))
    rng = np.random.default_rng(2)
    n = 64
    lv = np.arange(n) % 4
    start, yaw, wps, count, _ = ct.sample_tasks(lv, np.zeros(n, int), rng)
    assert np.all(count == 3)
    path = np.concatenate([start[:, None], wps], axis=1)  # (n, 4, 2)
    t = np.linspace(0.0, 1.0, 50)[None, None, :, None]
    pts = path[:, :-1, None] + (path[:, 1:, None] - path[:, :-1, None]) * t  # (n, 3, 50, 2)
    z = ct.terrain.height_at(pts[..., 0].ravel(), pts[..., 1].ravel())
    assert np.all(np.abs(z) < 1e-6)  # every leg stays off the wall (and no distractor closes the opening)


def test_flat_overshoot_tasks_start_past_waypoint_0_facing_on():
    cfg = TerrainConfig(columns=("flat",), n_levels=2, seed=0, overshoot_prob=1.0, overshoot_m=1.2)
    ct = build_curriculum(cfg)
    n = 200
    start, yaw, wps, count, headings = ct.sample_tasks(np.zeros(n, int), np.zeros(n, int), np.random.default_rng(4))
    h0 = headings[:, 0]
    assert np.isfinite(h0).all() and np.isnan(headings[:, 1:]).all()
    rel = start - wps[:, 0]
    ahead = rel[:, 0] * np.cos(h0) + rel[:, 1] * np.sin(h0)
    clipped = np.any((start < 0.4 + 1e-9) | (start > np.array([5.6, 2.6]) - 1e-9), axis=1)  # pushed back on the tile
    assert np.all(ahead[~clipped] > 0.25) and np.all(ahead <= 1.2 + 1e-9) and ahead.max() > 1.0
    assert np.all(np.abs(observation.wrap_angle(yaw - h0)) <= 0.26 + 1e-9)  # still facing the way it came


def test_plan_offsets_put_the_first_waypoint_past_the_obstacle():
    cols = ("block_up", "gap", "hurdle")
    ct = build_curriculum(TerrainConfig(columns=cols, n_levels=3, seed=0, plan_offset_m=(0.3, 1.2)))
    n = 300
    lv, col = np.arange(n) % 3, np.arange(n) % len(cols)
    _, _, wps, _, _ = ct.sample_tasks(lv, col, np.random.default_rng(5))
    x = wps[:, 0, 0] - ct.tile_origin(lv, col)[:, 0]
    far_edge = np.select([col == 0, col == 1, col == 2], [3.0, 2.8 + ct.params[lv, col], 3.15])
    past = x - far_edge
    assert np.all(past >= 0.2 - 1e-9) and np.all(past <= 1.2 + 1e-9)
    assert past.std() > 0.15  # spread, not a fixed spot


def test_running_starts_spawn_with_forward_speed(make_env_cfg):
    env = Go1WaypointEnv(make_env_cfg(16, spawn_speed_prob=1.0, spawn_speed_mps=1.5))
    try:
        qv = env.state[:, env._qv]
        yaw = observation.quat_yaw(env.state[:, env._qp][:, 3:7])
        speed = np.hypot(qv[:, 0], qv[:, 1])
        assert np.all(speed <= 1.5 + 1e-9) and speed.max() > 0.5
        along = qv[:, 0] * np.cos(yaw) + qv[:, 1] * np.sin(yaw)
        np.testing.assert_allclose(along, speed, atol=1e-6)  # forward, along the spawn yaw
    finally:
        env.close()


def test_env_fall_rule_is_fall_check(make_env_cfg, monkeypatch):
    """The env flags falls through s3d_shared.go1.state.fall_check: a robot posed past the roll limit falls, and
    replacing fall_check changes the env's verdict."""
    from s3d_shared.go1 import state as st

    env = Go1WaypointEnv(make_env_cfg(4, init_max_level=0))
    try:
        calls = []
        real = st.fall_check
        monkeypatch.setattr(go1_env, "fall_check", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
        q = env.state[:, env._qp]
        r = env.cfg.fall.max_roll_rad + 0.2
        q[0, 3:7] = [np.cos(r / 2), np.sin(r / 2), 0.0, 0.0]  # rolled past the limit
        env.state[:, env._qp] = q
        m = env._measure()
        fell, _left, _bad = env._falls(m)
        assert calls and fell[0] and not fell[1:].any()
    finally:
        env.close()


@pytest.mark.parametrize("seed", range(6))
def test_distractors_stand_on_a_step_and_never_cut_pits_into_it(seed):
    """On block_up tiles with distractors every cell of the step (x ≥ 3 m) is at least the step's height, except
    where a gap distractor cuts down to GAP_DEPTH_M; a distractor block there stands on the step (also where it
    covers an earlier gap distractor)."""
    from s3d_trainer.env.terrains import GAP_DEPTH_M, RES_M, tile_slices

    nl = 6
    ct = build_curriculum(TerrainConfig(columns=("block_up", "flat"), n_levels=nl, distractors=True, seed=seed))
    raised = 0
    for lv in range(nl):
        rs, cs = tile_slices(lv, 0, ct.terrain.shape[0])
        step = ct.terrain.heights[rs, cs][:, round(3.0 / RES_M):].astype(np.float64)
        p = ct.params[lv, 0]
        pit = np.isclose(step, GAP_DEPTH_M)
        assert np.all(step[~pit] >= p - 1e-6), lv
        raised += int(np.sum(step[~pit] > p + 0.04))  # blocks (≥ 0.05 m) and walls standing on the step
    assert raised > 0


def test_gap_edge_waypoints_lie_on_solid_ground():
    """A gap_edge task's waypoints lie beside the half-width pit, never over it (one did in a fifth of the tasks)."""
    ct = build_curriculum(TerrainConfig(columns=("gap_edge",), n_levels=10, seed=0))
    n = 400
    lv = np.arange(n) % 10
    _, _, wps, count, _ = ct.sample_tasks(lv, np.zeros(n, int), np.random.default_rng(0))
    assert np.all(count == 2)
    z = ct.terrain.height_at(wps[:, :2, 0].ravel(), wps[:, :2, 1].ravel())
    assert np.all(z > -0.5)
