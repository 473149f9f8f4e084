"""The executor's task rule and bookkeeping pinned with literal spec values on real MuJoCo: a waypoint counts within
0.25 m and ±5° of its heading, the policy's action is clipped to its ``action_clip``, an approach that never reaches
waypoint 0 fails as the approach (edge −1, no edge charged), and K-trial summaries average only the successful
trials while counting every attempt.

The standing (zero-action) policy barely moves, so whether a waypoint is "reached" is decided by where it is placed:
the expectations follow from the geometry, not from the code under test."""

import math

import numpy as np
import pytest

from s3d_shared import maps
from s3d_shared.executor import ExecConfig, execute_plan, start_poses
from s3d_shared.go1 import constants as C
from s3d_shared.observation import OBS_DIM
from s3d_shared.policy import ZeroPolicy

FAST = {"edge_timeout_base_s": 1.0, "edge_timeout_per_m_s": 0.5, "settle_s": 0.1}
REACH_M = 0.25
HEADING_TOL_DEG = 5.0


class ConstantPolicy:
    """One fixed action for every robot, with the given ``meta``; records the observations it is shown."""

    def __init__(self, action, meta=None) -> None:
        self.obs_dim, self.action_dim = OBS_DIM, 12
        self.action = np.asarray(action, dtype=np.float32)
        self.meta = dict(meta or {})
        self.seen: list[np.ndarray] = []

    def act(self, obs):
        self.seen.append(np.array(obs))
        return np.repeat(self.action[None], obs.shape[0], axis=0)

    def reset(self, mask=None) -> None:
        pass


def one_waypoint(dist_m=0.1, heading_deg=0.0, **cfg):
    """Stand on (1, 2) facing +x; the one waypoint ``dist_m`` ahead with heading ``heading_deg``."""
    wp = [(1.0, 2.0, 0.0), (1.0 + dist_m, 2.0, math.radians(heading_deg))]
    return execute_plan(maps.flat(5, 4), wp, ZeroPolicy(), ExecConfig(trials=1, **{**FAST, **cfg}))


@pytest.mark.parametrize("heading_deg,reached", [
    (0.0, True), (4.0, True), (-4.0, True), (6.0, False), (-6.0, False), (8.0, False), (-9.0, False),
])
def test_waypoint_heading_tolerance_is_5_deg(heading_deg, reached):
    """In reach (0.1 m) and ``heading_deg`` off the standing robot's yaw: counted only within ±5° (a doubled
    tolerance would count 6°-9°)."""
    tr = one_waypoint(heading_deg=heading_deg).trials[0]
    assert tr.success is reached
    assert tr.status == ("finished" if reached else "timeout")
    if not reached:
        assert tr.failed_edge == 0 and tr.edges[0].status == "timeout"


@pytest.mark.parametrize("dist_m,reached", [(0.2, True), (0.235, True), (0.265, False), (0.3, False)])
def test_reach_radius_is_a_quarter_metre(dist_m, reached):
    tr = one_waypoint(dist_m=dist_m).trials[0]
    assert tr.success is reached


def test_heading_rule_off_counts_any_heading_in_reach():
    assert one_waypoint(heading_deg=90.0, require_heading=False).trials[0].success
    assert not one_waypoint(heading_deg=90.0).trials[0].success


def test_timeout_is_base_plus_per_metre_length():
    """Edge 1 m long with 1 s + 0.5 s/m: it times out 1.5 s after it opened (checked every 0.02 s step)."""
    res = one_waypoint(dist_m=1.0)
    e = res.trials[0].edges[0]
    assert e.status == "timeout" and e.time_s == pytest.approx(1.5, abs=0.02 + 1e-9)


def test_action_is_clipped_to_the_policys_action_clip():
    """A policy asking for ±3 with ``action_clip`` 0.5: the executor applies (and feeds back as the previous
    action, obs[30:42]) ±0.5; without a clip in its meta the ±3 goes through."""
    act = np.where(np.arange(12) % 2 == 0, 3.0, -3.0)
    wp = [(1.0, 2.0, 0.0), (3.0, 2.0, 0.0)]
    cfg = ExecConfig(trials=1, approach=False, edge_timeout_base_s=0.1, edge_timeout_per_m_s=0.0, settle_s=0.1)
    clipped = ConstantPolicy(act, {"action_clip": 0.5})
    execute_plan(maps.flat(5, 4), wp, clipped, cfg)
    assert np.all(clipped.seen[0][0, 30:42] == 0.0)  # no action before the first step
    assert clipped.seen[1][0, 30:42] == pytest.approx(np.where(act > 0, 0.5, -0.5))
    free = ConstantPolicy(act)
    execute_plan(maps.flat(5, 4), wp, free, cfg)
    assert free.seen[1][0, 30:42] == pytest.approx(act)


def test_action_clip_and_scale_set_the_joint_targets():
    """target = default + action_scale · clip(action): with scale 0.5 and clip 0.2 the abduction joints settle
    near default + 0.1 rad; unclipped, 3 · 0.5 = 1.5 rad drives them to their 0.863 rad limit."""
    act = np.zeros(12)
    act[0::3] = 3.0  # hip abduction joints
    wp = [(1.0, 2.0, 0.0), (3.0, 2.0, 0.0)]
    cfg = ExecConfig(trials=1, approach=False, edge_timeout_base_s=1.0, edge_timeout_per_m_s=0.0, settle_s=0.1)
    out = {}
    for clip in (0.2, None):
        steps = []
        meta = {"action_scale": 0.5} | ({"action_clip": clip} if clip is not None else {})
        execute_plan(maps.flat(5, 4), wp, ConstantPolicy(act, meta), cfg, on_step=steps.append)
        out[clip] = (steps[-1].qpos[0, 7:] - C.Q_STAND)[0::3]  # abduction angles after 1 s, from default
    # the legs share the load unevenly: each within 0.1 rad of the 0.1 rad target, their mean within 0.03
    assert float(np.mean(out[0.2])) == pytest.approx(0.1, abs=0.03) and np.all(np.abs(out[0.2] - 0.1) < 0.1)
    assert np.all(out[None] + C.Q_STAND[0::3] > 0.75)  # at the joint range's end


def test_an_approach_that_never_reaches_waypoint_0_fails_as_the_approach():
    """Trial 1 starts more than 0.25 m from waypoint 0 and the standing policy never gets there: the approach
    (edge −1) times out after 1 s + 0.5 s/m × its offset, no edge is charged and every edge is not_started.
    Trial 0 starts on waypoint 0 and fails later, on edge 0."""
    # x != y and waypoint 1 off waypoint 0's y, so a mix-up of coordinates or waypoints changes the approach's
    # length; the last edge is 2 m, so timing the approach by an edge's length would show
    wp = np.array([(2.0, 2.5, 0.0), (3.5, 2.8, 0.0), (5.5, 2.8, 0.0)])
    cfg = ExecConfig(trials=2, seed=1, start_offset_m=0.5, approach=True, **FAST)
    offset = float(np.hypot(*(start_poses(wp, cfg)[1, :2] - wp[0, :2])))
    assert offset > REACH_M + 0.1  # precondition of this seed
    events = []
    res = execute_plan(maps.flat(6, 4), wp, ZeroPolicy(), cfg, on_event=events.append)
    t1 = res.trials[1]
    assert t1.status == "timeout" and t1.failed_edge == -1 and not t1.success
    assert [e.status for e in t1.edges] == ["not_started", "not_started"]
    assert t1.energy_j == 0.0 and t1.time_s == 0.0 and t1.waypoints_reached == 0
    last = [e for e in events if e.trial == 1][-1]
    assert last.kind == "timeout" and last.edge is None and last.waypoint == 0
    assert last.time_s == pytest.approx(1.0 + 0.5 * offset, abs=0.02 + 1e-9)
    t0 = res.trials[0]
    assert t0.failed_edge == 0 and [e.status for e in t0.edges] == ["timeout", "not_started"]
    assert res.edges[0].attempts == 1 and res.edges[1].attempts == 0 and res.edges[1].success_rate == 0.0


def test_summary_of_mixed_successes_and_failures():
    """Six trials, no approach, the one waypoint 0.1 m ahead: a trial succeeds exactly when its random start lies
    within 0.25 m of it. Means and stds are over the successful trials only; rates count every attempt."""
    wp = np.array([(2.0, 2.0, 0.0), (2.1, 2.0, 0.0)])
    cfg = ExecConfig(trials=6, seed=4, start_offset_m=0.5, approach=False, **FAST)
    d = np.hypot(*(start_poses(wp, cfg)[:, :2] - wp[1, :2]).T)
    assert np.all(np.abs(d - REACH_M) > 0.03)  # no start near the boundary (precondition of this seed)
    expect = d < REACH_M
    assert 0 < expect.sum() < 6
    res = execute_plan(maps.flat(4, 4), wp, ZeroPolicy(), cfg)
    assert [tr.success for tr in res.trials] == expect.tolist()
    assert res.n_trials == 6 and res.n_success == int(expect.sum())
    assert res.success_rate == pytest.approx(expect.mean()) and not res.success
    ok = [tr for tr in res.trials if tr.success]
    bad = [tr for tr in res.trials if not tr.success]
    assert all(tr.status == "timeout" and tr.failed_edge == 0 for tr in bad)
    # a successful trial ends at once (one 0.02 s step); a failed one after the 1.05 s timeout
    assert all(tr.time_s == pytest.approx(0.02) for tr in ok)
    assert all(tr.time_s == pytest.approx(1.05, abs=0.021) for tr in bad)
    assert res.time_s_mean == pytest.approx(0.02) and res.time_s_std == pytest.approx(0.0, abs=1e-12)
    assert res.energy_j_mean == pytest.approx(np.mean([tr.energy_j for tr in ok]))
    assert res.energy_j_std == pytest.approx(np.std([tr.energy_j for tr in ok]))
    assert res.energy_j_mean < min(tr.energy_j for tr in bad)  # 1 s of standing costs more than 0.02 s
    assert res.energy_signed_j_mean == pytest.approx(np.mean([tr.energy_signed_j for tr in ok]))
    assert res.cancelled is False and all(tr.fall_reason == "" for tr in res.trials)
    s = res.edges[0]
    assert (s.attempts, s.successes) == (6, int(expect.sum()))
    assert s.success_rate == pytest.approx(expect.mean())
    assert s.time_s_mean == pytest.approx(0.02) and s.energy_j_mean == pytest.approx(res.energy_j_mean)
    d_out = res.to_dict()
    assert d_out["success"] is False and d_out["n_success"] == int(expect.sum())


def test_start_poses_fill_the_disc():
    """Trial 0 on waypoint 0; the others uniform over the 0.5 m disc: every direction, every radius."""
    wp = np.array([(2.0, 3.0, 0.4), (3.0, 3.0, 0.0)])
    st = start_poses(wp, ExecConfig(trials=400, seed=0, start_offset_m=0.5))
    off = st[1:, :2] - wp[0, :2]
    r, ang = np.hypot(*off.T), np.arctan2(off[:, 1], off[:, 0])
    assert st[0].tolist() == [2.0, 3.0, 0.4] and np.all(st[:, 2] == 0.4)
    assert r.max() <= 0.5 and np.histogram(ang, bins=8, range=(-np.pi, np.pi))[0].min() > 25  # all directions
    assert 0.15 < np.mean(r < 0.25) < 0.35  # uniform over the area: a quarter within half the radius
