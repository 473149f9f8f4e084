"""Reward design: the stage-IV loitering exploit stays closed (finishing beats parking near the goal)."""

import numpy as np
import pytest

from s3d_shared.go1 import constants as C
from s3d_trainer.rewards import RewardConfig, RewardContext
from s3d_trainer.stages import stage_config


def _ctx(n: int, near: bool, yaw_err: float, reached: bool, finished: bool, time_left: float) -> RewardContext:
    z3, z12 = np.zeros((n, 3)), np.zeros((n, 12))
    return RewardContext(
        dt=C.CONTROL_DT, lin_vel_b=z3, ang_vel_b=z3, gravity_b=np.tile([0.0, 0.0, -1.0], (n, 1)),
        joint_pos=np.tile(C.Q_STAND, (n, 1)), joint_vel=z12, joint_vel_prev=z12, joint_pos_default=C.Q_STAND,
        joint_lower=C.JOINT_LOWER, joint_upper=C.JOINT_UPPER, action=z12, last_action=z12, torque=z12,
        power_w=np.zeros(n), goal_dir_w=np.tile([1.0, 0.0], (n, 1)), goal_dist=np.full(n, 0.1), vel_w=z3,
        yaw_err_goal=np.full(n, yaw_err), yaw_err_target=np.full(n, yaw_err), near_goal=np.full(n, near),
        reached=np.full(n, reached), finished=np.full(n, finished), fell=np.zeros(n, bool),
        foot_contact=np.ones((n, 4), bool), foot_force=np.zeros((n, 4, 3)), body_contact=np.zeros((n, 5), bool),
        foot_first_contact=np.zeros((n, 4), bool), foot_air_time=np.zeros((n, 4)), edge_tile=np.zeros(n, bool),
        time_left_s=np.full(n, time_left),
    )


def test_finishing_now_beats_parking_in_the_reach_radius_until_the_time_limit():
    rc: RewardConfig = stage_config(4, 4).env.rewards
    time_left = 8.0
    park, _ = rc.compute(_ctx(1, near=True, yaw_err=np.deg2rad(6.0), reached=False, finished=False,
                              time_left=time_left))
    parked_total = float(park[0]) * time_left / C.CONTROL_DT  # standing 6° off the heading until the time-out
    finish, parts = rc.compute(_ctx(1, near=True, yaw_err=0.0, reached=True, finished=True, time_left=time_left))
    assert parts["finish"][0] == stage_config(4, 4).env.rewards.weights["finish"] * time_left
    assert float(finish[0]) > parked_total


def test_sitting_in_the_radius_earns_no_goal_velocity_reward():
    rc = RewardConfig(weights={"tracking_goal_vel": 1.0})
    _, parts = rc.compute(_ctx(2, near=True, yaw_err=0.0, reached=False, finished=False, time_left=5.0))
    assert np.all(parts["tracking_goal_vel"] == 0.0)


def test_overspeed_penalises_only_speed_above_the_cap():
    ctx = _ctx(3, near=False, yaw_err=0.0, reached=False, finished=False, time_left=5.0)
    ctx.vel_w = np.array([[1.0, 0.0, 0.0], [0.0, 2.5, 0.3], [9.0, 0.0, 0.0]])
    rc = RewardConfig(weights={"overspeed": -1.0}, only_positive=False)
    total, parts = rc.compute(ctx)
    np.testing.assert_allclose(parts["overspeed"] / C.CONTROL_DT, [0.0, -1.0, -9.0])  # (2.5 − 1.5)², capped at 9
    np.testing.assert_allclose(total, parts["overspeed"])
    assert stage_config(4, 4).env.rewards.weights["overspeed"] < 0.0
    assert "overspeed" not in stage_config(3, 4).env.rewards.weights


def test_turn_accel_penalises_fast_turns_at_speed_on_rough_tiles_only():
    ctx = _ctx(4, near=False, yaw_err=0.0, reached=False, finished=False, time_left=5.0)
    ctx.vel_w = np.array([[1.0, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, 1.5, 0.0], [2.0, 0.0, 0.0]])
    ctx.ang_vel_b = np.array([[0.0, 0.0, 0.9], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    ctx.rough_tile = np.array([True, True, False, True])
    rc = RewardConfig(weights={"turn_accel": -1.0}, only_positive=False)
    _, parts = rc.compute(ctx)
    # 0.9 m/s² is under the 1 m/s² cap; (1.5 − 1)²; flat tile: none; (2 − 1)²
    np.testing.assert_allclose(parts["turn_accel"] / C.CONTROL_DT, [0.0, -0.25, 0.0, -1.0])
    ctx.rough_tile = None
    _, none = rc.compute(ctx)
    assert np.all(none["turn_accel"] == 0.0)


def test_turn_accel_is_not_hidden_by_the_positive_clip():
    ctx = _ctx(1, near=False, yaw_err=0.0, reached=False, finished=False, time_left=5.0)
    ctx.vel_w = np.array([[2.0, 0.0, 0.0]])
    ctx.ang_vel_b = np.array([[0.0, 0.0, 2.0]])
    ctx.rough_tile = np.array([True])
    rc = RewardConfig(weights={"tracking_goal_vel": 2.0, "turn_accel": -1.0})
    total, parts = rc.compute(ctx)
    np.testing.assert_allclose(total, parts["tracking_goal_vel"] + parts["turn_accel"])


def test_rough_overspeed_caps_speed_on_rough_tiles_of_enough_amplitude_only():
    ctx = _ctx(5, near=False, yaw_err=0.0, reached=False, finished=False, time_left=5.0)
    ctx.vel_w = np.array([[0.9, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, 1.5, 0.0], [1.5, 0.0, 0.0], [5.0, 0.0, 0.0]])
    ctx.rough_amp_m = np.array([0.05, 0.05, 0.0, 0.02, 0.07])
    rc = RewardConfig(weights={"rough_overspeed": -1.0}, only_positive=False)
    _, parts = rc.compute(ctx)
    # under the 1 m/s cap; (1.5 − 1)²; not rough; rough under 3 cm (looks flat); capped at 9
    np.testing.assert_allclose(parts["rough_overspeed"] / C.CONTROL_DT, [0.0, -0.25, 0.0, 0.0, -9.0])
    ctx.rough_amp_m = None
    _, none = rc.compute(ctx)
    assert np.all(none["rough_overspeed"] == 0.0)
    ctx.rough_amp_m = np.array([0.05] * 5)
    total, parts = RewardConfig(weights={"tracking_goal_vel": 2.0, "rough_overspeed": -3.0}).compute(ctx)
    np.testing.assert_allclose(total, parts["tracking_goal_vel"] + parts["rough_overspeed"])  # not clipped away
    assert stage_config(5, 4).env.rewards.weights["rough_overspeed"] < 0.0
    assert "rough_overspeed" not in stage_config(4, 4).env.rewards.weights


def test_env_reports_the_rough_amplitude_of_each_robots_tile():
    from s3d_trainer.env.go1_env import Go1WaypointEnv
    from s3d_trainer.env.terrains import level_param

    cfg = stage_config(5, 34).env
    env = Go1WaypointEnv(cfg)
    try:
        amp = env._rough_amp()
        kinds = [env.curriculum.kinds[c] for c in env.col]
        for i, k in enumerate(kinds):
            want = level_param("rough", int(env.play_level[i]), env.curriculum.n_levels) if k == "rough" else 0.0
            assert amp[i] == pytest.approx(want)
        assert amp.max() > 0.0
    finally:
        env.close()


def test_rough_columns_are_the_rough_kind():
    from s3d_trainer.env.terrains import TerrainConfig, build_curriculum

    ct = build_curriculum(TerrainConfig(columns=("flat", "rough", "rough_block", "rough"), n_levels=2, seed=0))
    assert ct.rough_column.tolist() == [False, True, False, True]


def test_overspeed_is_not_hidden_by_the_positive_clip():
    ctx = _ctx(1, near=False, yaw_err=0.0, reached=False, finished=False, time_left=5.0)
    ctx.vel_w = np.array([[3.5, 0.0, 0.0]])
    rc = RewardConfig(weights={"tracking_goal_vel": 2.0, "overspeed": -1.0})  # only_positive
    total, parts = rc.compute(ctx)
    assert parts["tracking_goal_vel"][0] > 0.0
    np.testing.assert_allclose(total, parts["tracking_goal_vel"] + parts["overspeed"])  # below 0: not clipped away
    assert total[0] < 0.0
