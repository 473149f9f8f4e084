"""The waypoint executor on real MuJoCo: waypoint rule, edge accounting, timeouts, falls, K batched trials."""

import numpy as np
import pytest

from s3d_shared import maps
from s3d_shared.executor import ExecConfig, execute_plan, start_poses
from s3d_shared.go1 import constants as C
from s3d_shared.observation import OBS_DIM
from s3d_shared.policy import ZeroPolicy


class ConstantPolicy:
    """Outputs one fixed action for every robot (a real controller: e.g. folds the knees)."""

    def __init__(self, action: np.ndarray) -> None:
        self.obs_dim, self.action_dim = OBS_DIM, 12
        self.action = np.asarray(action, dtype=np.float32)
        self.seen: list[np.ndarray] = []

    def act(self, obs: np.ndarray) -> np.ndarray:
        assert obs.shape[1] == OBS_DIM and np.all(np.isfinite(obs))
        self.seen.append(obs)
        return np.repeat(self.action[None], obs.shape[0], axis=0)

    def reset(self, mask=None) -> None:
        pass


FAST = {"edge_timeout_base_s": 1.0, "edge_timeout_per_m_s": 0.5, "settle_s": 0.1}


def test_stand_reaches_near_aligned_waypoint_then_times_out_honestly():
    # wp1 is 0.1 m ahead on the same heading -> reached at once; wp2 is 2 m away -> timeout on edge 1
    wp = [(1.0, 2.0, 0.0), (1.1, 2.0, 0.0), (3.1, 2.0, 0.0)]
    events, steps = [], []
    res = execute_plan(maps.flat(5, 4), wp, ZeroPolicy(), ExecConfig(trials=1, **FAST), on_event=events.append,
                       on_step=steps.append)
    kinds = [e.kind for e in events]
    assert kinds == ["started", "waypoint_reached", "waypoint_reached", "timeout"]
    assert [e.waypoint for e in events[1:3]] == [0, 1]
    tr = res.trials[0]
    assert not tr.success and tr.status == "timeout" and tr.failed_edge == 1
    assert [e.status for e in tr.edges] == ["reached", "timeout"]
    assert tr.edges[0].success and tr.edges[0].time_s == pytest.approx(C.CONTROL_DT)  # checked each control step
    timeout_s = 1.0 + 0.5 * 2.0
    assert tr.edges[1].time_s == pytest.approx(timeout_s, abs=C.CONTROL_DT + 1e-9)
    # edges are charged the meter's cumulative energy between their waypoints (the 50 Hz stream): the approach
    # (waypoint 0, first step) is charged to no edge, edge 0 is the second step, edge 1 the rest
    cum = [s.energy_j[0] for s in steps]
    assert tr.edges[0].energy_j == pytest.approx(cum[1] - cum[0], rel=1e-9)
    assert tr.edges[1].energy_j == pytest.approx(cum[-1] - cum[1], rel=1e-9)
    assert tr.energy_j == pytest.approx(cum[-1] - cum[0], rel=1e-9) and cum[0] > 0.0
    assert 0.0 < tr.energy_j < 2.0  # standing still costs little
    assert res.n_success == 0 and res.success_rate == 0.0 and res.energy_j_mean is None
    assert res.edges[0].success_rate == 1.0 and res.edges[1].attempts == 1 and res.edges[1].successes == 0


def test_heading_rule_blocks_a_misaligned_waypoint():
    wp = [(1.0, 2.0, 0.0), (1.1, 2.0, np.deg2rad(20.0))]  # in reach but 20° off
    res = execute_plan(maps.flat(5, 4), wp, ZeroPolicy(), ExecConfig(trials=1, **FAST))
    assert res.trials[0].status == "timeout" and res.trials[0].failed_edge == 0
    res = execute_plan(maps.flat(5, 4), wp, ZeroPolicy(), ExecConfig(trials=1, require_heading=False, **FAST))
    assert res.trials[0].success and res.success_rate == 1.0
    assert res.energy_j_mean is not None and res.time_s_mean == pytest.approx(C.CONTROL_DT)


def test_folding_knees_is_a_fall():
    fold = np.zeros(12)
    fold[2::3] = -4.0  # calf targets -1.8 - 1.0 rad: the robot sits down on its belly
    fold[1::3] = 4.0
    events = []
    res = execute_plan(maps.flat(5, 4), [(1.0, 2.0, 0.0), (3.0, 2.0, 0.0)], ConstantPolicy(fold),
                       ExecConfig(trials=1, approach=False, **FAST), on_event=events.append)
    tr = res.trials[0]
    assert tr.status == "fell" and tr.fall_reason in ("trunk_contact", "height")
    assert events[-1].kind == "fell" and events[-1].edge.status == "fell"
    assert tr.edges[0].time_s < 1.0 and tr.energy_j > 1.0  # folding does real work


def test_k_trials_offsets_and_batching_matches_single():
    cfg = ExecConfig(trials=4, seed=3, approach=False, **FAST)
    wp = np.array([(2.0, 2.0, 0.5), (4.0, 3.0, 0.5)])
    starts = start_poses(wp, cfg)
    assert starts[0] == pytest.approx([2.0, 2.0, 0.5])
    off = np.hypot(starts[:, 0] - 2.0, starts[:, 1] - 2.0)
    assert np.all(off <= 0.5) and np.all(off[1:] > 0) and np.allclose(starts[:, 2], 0.5)
    steps = []
    act = np.full(12, 0.3)
    res = execute_plan(maps.flat(6, 5), wp, ConstantPolicy(act), cfg, on_step=steps.append)
    assert res.n_trials == 4 and len({tr.start for tr in res.trials}) == 4
    single = execute_plan(maps.flat(6, 5), wp, ConstantPolicy(act), ExecConfig(trials=1, approach=False, **FAST))
    assert res.trials[0].energy_j == pytest.approx(single.trials[0].energy_j, rel=1e-3)
    assert res.trials[0].status == single.trials[0].status
    # the 50 Hz step stream: time advances by CONTROL_DT, cumulative energy matches the trial totals
    assert np.diff([s.time_s for s in steps]) == pytest.approx(C.CONTROL_DT)
    assert steps[-1].energy_j == pytest.approx([tr.energy_j for tr in res.trials])
    assert steps[0].qpos.shape == (4, 19) and steps[0].tau.shape == (4, 12)


def test_observation_sees_the_goal():
    pol = ConstantPolicy(np.zeros(12))
    execute_plan(maps.flat(5, 4), [(1.0, 2.0, 0.0), (1.0, 3.5, np.pi / 2)], pol,
                 ExecConfig(trials=1, approach=False, **FAST))
    goal = pol.seen[0][0, 42:49]
    assert goal[0] == pytest.approx(0.0, abs=0.1) and goal[1] == pytest.approx(1.0, abs=0.05)  # waypoint to the left
    assert goal[2] == pytest.approx(1.5, abs=0.05)  # 1.5 m away


def test_should_stop_cancels():
    res = execute_plan(maps.flat(5, 4), [(1.0, 2.0, 0.0), (3.0, 2.0, 0.0)], ZeroPolicy(),
                       ExecConfig(trials=2, **FAST), should_stop=lambda: True)
    assert res.cancelled and all(tr.status == "cancelled" for tr in res.trials)


def test_bad_plans_raise():
    with pytest.raises(ValueError):
        execute_plan(maps.flat(5, 4), [(1.0, 2.0, 0.0)], ZeroPolicy())


def test_waypoints_array_accepts_dicts_tuples_and_fills_headings():
    from s3d_shared.executor import waypoints_array
    from s3d_shared.messages import Waypoint

    a = waypoints_array([{"x": 0.0, "y": 0.0}, (1.0, 1.0), Waypoint(x=1.0, y=2.0, heading=0.3)])
    assert a.shape == (3, 3)
    assert a[0, 2] == pytest.approx(np.pi / 4)  # start: towards the next waypoint
    assert a[1, 2] == pytest.approx(np.pi / 4)  # from the previous waypoint (thesis eq. 3.2)
    assert a[2, 2] == pytest.approx(0.3)  # given
