"""The executor pinned where mutation testing left it loose (``bench/results/mutate.md``, executor survivors): the
distance a deviation is measured by (before, beside, on and past the open edge, which is not the first one), the
approach's length (from where the robot stands to waypoint 0), strict "exceeds" for timeouts and deviations, the
per-execution step budget and what happens when it runs out, the settling time, per-trial headings, the policy's
reset mask, the config's terrain mode and waypoint objects without a heading.

Real MuJoCo, the standing (zero-action) policy on flat ground: it stays within ~7 mm of where it is placed, so what
is reached and how far the trunk is from an edge follow from where the waypoints are put. Expected values are the
geometry's and the rulebook's (timeout = base + per-metre · length), written out as literals."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from s3d_shared import maps
from s3d_shared.executor import ExecConfig, _Trials, execute_plan, start_data
from s3d_shared.go1.state import EnergyMeter
from s3d_shared.policy import ZeroPolicy
from s3d_shared.scene import build_scene

DT = 0.02  # control step (s), 50 Hz
P = (2.0, 3.0)  # where trial 0 stands (waypoint 0), facing +x
NINETY = math.radians(90.0)  # a waypoint heading the standing robot never matches: in reach, never reached


def run(wp, trials=1, policy=None, data=None, terrain=None, **cfg):
    events = []
    base = {"approach": False, "edge_timeout_base_s": 0.3, "edge_timeout_per_m_s": 0.0, "settle_s": 0.1}
    res = execute_plan(terrain if terrain is not None else maps.flat(6, 5), wp, policy or ZeroPolicy(),
                       ExecConfig(trials=trials, **{**base, **cfg}), on_event=events.append, data=data)
    return res, events


# ---- deviation: the distance from the open edge's segment ----------------------------------------------------------
# Waypoint 1 is in reach with the robot's heading, so it is reached on the first step and edge 1 (waypoint 1 -> 2) is
# open from then on; waypoint 2 is out of reach or turned 90°, so it never is. The distance is the trunk's (at P) to
# the SEGMENT from waypoint 1 to waypoint 2: to its nearer end when P lies before or past it, else perpendicular.
SEGMENTS = [
    # P 0.2 m before the segment's start, on its line: 0.2 m (the line is 0 m away, edge 0 too)
    ("before", (2.2, 3.0), (3.2, 3.0, 0.0), 0.2),
    # P beside the middle of a 0.2 m segment, 0.1 m off it
    ("beside", (1.9, 3.1), (2.1, 3.1, NINETY), 0.1),
    # P on the middle of a 0.4 m segment
    ("on", (1.8, 3.0), (2.2, 3.0, NINETY), 0.0),
    # the segment runs from 2.2 back to 2.15: P lies 0.15 m past its end (the line runs through P; 2 segment
    # lengths past the end is 0.05 m from P)
    ("past", (2.2, 3.0), (2.15, 3.0, NINETY), 0.15),
]


@pytest.mark.parametrize("name,wp1,wp2,dist_m,margin_m", [
    (*case, m) for case in SEGMENTS for m in (-0.02, 0.02) if case[3] + m > 0.0])
def test_deviation_is_the_distance_to_the_open_edges_segment(name, wp1, wp2, dist_m, margin_m):
    """``deviation_m`` 2 cm under the distance: the trial ends ``deviation`` on edge 1 on the step after waypoint 1;
    2 cm over it: edge 1 runs to its 0.3 s timeout."""
    wp = [(*P, 0.0), (*wp1, 0.0), wp2]
    res, _ = run(wp, deviation_m=dist_m + margin_m)
    tr = res.trials[0]
    assert tr.waypoints_reached == 1 and tr.edges[0].status == "reached" and tr.failed_edge == 1
    if margin_m < 0:
        assert tr.status == "deviation" and tr.edges[1].status == "deviation"
        assert tr.edges[1].time_s == pytest.approx(DT)
    else:
        assert tr.status == "timeout" and tr.edges[1].status == "timeout"
        assert tr.edges[1].time_s == pytest.approx(0.3, abs=DT + 1e-9)


# ---- the approach ---------------------------------------------------------------------------------------------------
def test_the_approach_is_timed_by_the_distance_from_the_robot_to_waypoint_0():
    """The robot stands at (2, 2.5) (a settled start of another plan); the new plan's waypoint 0 is 0.4 m north of it
    and waypoint 1 far off in x and y. Standing, it never gets there: the approach fails (edge −1, status timeout,
    no edge charged) after 1 s + 0.5 s/m × 0.4 m = 1.2 s. No deviation is measured in the approach, even with a
    0.3 m limit and the robot 0.4 m from waypoint 0."""
    terrain = maps.flat(6, 6)
    scene = build_scene(terrain, 1)
    cfg = {"edge_timeout_base_s": 1.0, "edge_timeout_per_m_s": 0.5}
    d = start_data(scene, [(2.0, 2.5, 0.0), (3.0, 2.5, 0.0)], ExecConfig(trials=1, settle_s=0.1, **cfg))
    res, ev = run([(2.0, 2.9, 0.0), (4.0, 4.9, 0.0)], data=d, terrain=scene, approach=True, deviation_m=0.3, **cfg)
    tr = res.trials[0]
    assert tr.status == "timeout" and tr.failed_edge == -1 and tr.waypoints_reached == 0
    assert [e.status for e in tr.edges] == ["not_started"] and tr.time_s == 0.0
    assert ev[-1].kind == "timeout" and ev[-1].edge is None and ev[-1].waypoint == 0
    assert ev[-1].time_s == pytest.approx(1.2, abs=DT + 0.005)
    assert res.sim_time_s == pytest.approx(1.2, abs=DT + 0.005)


def test_each_trial_gets_every_waypoints_heading():
    """Two trials, both on waypoint 0 (no start offset): waypoints 0 and 1 (0.1 m ahead) face +x, waypoint 2 (0.2 m
    ahead) is turned 20°. Both trials reach 0 and 1 and time out on edge 1, alike (the headings of one trial's
    waypoints are not another's)."""
    wp = [(*P, 0.0), (2.1, 3.0, 0.0), (2.2, 3.0, math.radians(20.0))]
    res, _ = run(wp, trials=2, approach=True, start_offset_m=0.0)
    for tr in res.trials:
        assert tr.status == "timeout" and tr.failed_edge == 1 and tr.waypoints_reached == 1
        assert [e.status for e in tr.edges] == ["reached", "timeout"]


# ---- timeouts: strictly past, and the step budget --------------------------------------------------------------------
def test_an_edge_fails_on_the_first_step_past_its_timeout():
    """A 0.1 s edge timeout (base 0.1 s, 0 s/m): at the fifth step the edge has run exactly 0.1 s (0.02 added five
    times is 0.1 in floating point), which does not exceed it; it fails on the sixth, after 0.12 s."""
    res, _ = run([(*P, 0.0), (4.0, 3.0, 0.0)], edge_timeout_base_s=0.1)
    e = res.trials[0].edges[0]
    assert e.status == "timeout" and e.time_s == pytest.approx(0.12, abs=1e-9)


def test_running_out_of_the_step_budget_ends_the_trial_as_a_timeout():
    """Zero-second edge timeouts (base 0, 0 s/m): the step budget is the segments' timeouts summed + 1 s = 1 s, 50
    steps. 61 waypoints around the standing robot, all facing +x: one is reached per step (reached beats timeout),
    so after 50 steps waypoints 1-50 are reached and edge 50 is open when the budget ends: the trial ends
    ``timeout`` on edge 50, which ran 0 s."""
    wp = [(2.0 + 0.01 * (i % 2), 3.0, 0.0) for i in range(61)]
    res, ev = run(wp, edge_timeout_base_s=0.0, edge_timeout_per_m_s=0.0)
    tr = res.trials[0]
    assert tr.status == "timeout" and not tr.success and tr.failed_edge == 50 and tr.waypoints_reached == 50
    assert tr.edges[50].status == "timeout" and tr.edges[50].time_s == 0.0
    assert len(tr.edges) == 60 and [e.status for e in tr.edges[51:]] == ["not_started"] * 9
    assert res.sim_time_s == pytest.approx(1.0) and not res.cancelled
    assert ev[-1].kind == "timeout" and ev[-1].time_s == pytest.approx(1.0) and ev[-1].waypoint == 51


@pytest.fixture(scope="module")
def meter2():
    return EnergyMeter(build_scene(maps.flat(6, 14), 2))


def test_the_step_budget_is_every_segments_timeout_plus_one_second(meter2):
    """Edges 5 m (3-4-5) and 6 m, trial 1 starting 0.5 m (0.3, 0.4) from waypoint 0, 3 s + 2 s/m: the approach and
    the two edges may take 3 × 3 s + 2 s/m × (5 + 6 + 0.5) m = 32 s; + 1 s = 33 s = 1650 control steps."""
    wp = np.array([(1.0, 1.0, 0.0), (4.0, 5.0, 0.0), (4.0, 11.0, 0.0)])
    starts = np.array([(1.0, 1.0, 0.0), (1.3, 1.4, 0.0)])
    cfg = ExecConfig(trials=2, approach=True, edge_timeout_base_s=3.0, edge_timeout_per_m_s=2.0)
    tr = _Trials(wp, starts, cfg, meter2, None)
    assert tr.approach_len.tolist() == pytest.approx([0.0, 0.5])
    assert tr.max_steps() == 1650


def test_a_deviation_is_strictly_farther_than_the_limit(meter2):
    """Edge 0 from (0, 0) to (2, 0), limit 0.5 m: a trunk at (1, 0.5) is exactly 0.5 m off and goes on; at
    (1, 0.51) it is farther and ends ``deviation``."""
    wp = np.array([(0.0, 0.0, 0.0), (2.0, 0.0, 0.0)])
    starts = np.array([(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)])
    tr = _Trials(wp, starts, ExecConfig(trials=2, approach=False, deviation_m=0.5), meter2, None)
    xy = np.array([(1.0, 0.5), (1.0, 0.51)])
    tr.judge(np.zeros(2, bool), np.zeros(2, bool), ["", ""], DT, xy)
    assert tr.active.tolist() == [True, False]
    assert tr.status[1] == "deviation" and tr.failed_edge[1] == 0


# ---- settling, the policy's reset, the terrain mode, waypoint objects ------------------------------------------------
@pytest.mark.parametrize("settle_s", [0.1, 0.3])
def test_settling_holds_the_stand_for_settle_s_of_sim_time(settle_s):
    scene = build_scene(maps.flat(5, 5), 1)
    d = start_data(scene, [(*P, 0.0), (3.0, 3.0, 0.0)], ExecConfig(trials=1, settle_s=settle_s))
    assert d.time == pytest.approx(settle_s, abs=1e-9)


class CountingPolicy:
    """A stateful policy (per-robot count of actions since its last reset), resetting the robots in a bool mask."""

    def __init__(self, k) -> None:
        self.count = np.full(k, 99)
        self.resets: list[np.ndarray | None] = []
        self.meta: dict = {}

    def act(self, obs):
        self.count += 1
        return np.zeros((obs.shape[0], 12), dtype=np.float32)

    def reset(self, mask=None) -> None:
        self.resets.append(mask)
        self.count[slice(None) if mask is None else mask] = 0


def test_the_policy_state_of_every_robot_is_reset_before_the_first_step():
    pol = CountingPolicy(2)
    res, _ = run([(*P, 0.0), (4.0, 3.0, 0.0)], trials=2, policy=pol, edge_timeout_base_s=0.1)
    assert len(pol.resets) == 1
    steps = round(res.sim_time_s / DT)
    assert steps == 6 and pol.count.tolist() == [steps, steps]


def test_the_configs_terrain_mode_builds_the_scene():
    with pytest.raises(ValueError, match="mode"):
        run([(*P, 0.0), (4.0, 3.0, 0.0)], terrain_mode="voxels")


def test_waypoint_objects_without_a_heading_face_along_the_plan():
    """Objects with x and y only (no heading attribute): headings from the direction of travel."""
    res, _ = run([SimpleNamespace(x=2.0, y=3.0), SimpleNamespace(x=2.1, y=3.0)])
    assert res.trials[0].status == "finished"  # waypoint 1 0.1 m ahead, heading 0 = the robot's
