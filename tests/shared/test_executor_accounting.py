"""The executor's records pinned where mutation testing found them loose: the event stream (kind, trial, time,
waypoint, the edge record and totals), the edge and trial indices, signed energy per edge, the 50 Hz step stream
(next waypoint, active flags, energy frozen once a trial ends), the config's own reach radius, heading tolerance
and fall limits, timeouts of edges along y, prebuilt scenes, ``to_dict`` and ``ExecConfig.of``.

The standing (zero-action) policy on flat ground: what is reached follows from where waypoints are placed."""

import json
import math

import numpy as np
import pytest

from s3d_shared import maps
from s3d_shared.executor import ExecConfig, execute_plan, waypoints_array
from s3d_shared.policy import ZeroPolicy
from s3d_shared.rules import ExecutionRules, FallLimits
from s3d_shared.scene import build_scene

FAST = {"edge_timeout_base_s": 1.0, "edge_timeout_per_m_s": 0.5, "settle_s": 0.1}
DT = 0.02


def run(wp, trials=1, terrain=None, **cfg):
    events, steps = [], []
    res = execute_plan(terrain if terrain is not None else maps.flat(6, 5), wp, ZeroPolicy(),
                       ExecConfig(trials=trials, **{**FAST, **cfg}), on_event=events.append, on_step=steps.append)
    return res, events, steps


#: waypoint 0 is the start (the approach is reached on the first step), waypoint 1 0.1 m ahead (reached on the
#: second), waypoint 2 0.2 m ahead but 20° off (never: edge 1 times out after 1 s + 0.5 s/m x 0.1 m).
PLAN = [(2.0, 3.0, 0.0), (2.1, 3.0, 0.0), (2.2, 3.0, math.radians(20.0))]


def test_event_stream_of_one_trial():
    res, ev, steps = run(PLAN)
    assert [(e.kind, e.trial, e.waypoint) for e in ev] == [
        ("started", 0, 0), ("waypoint_reached", 0, 0), ("waypoint_reached", 0, 1), ("timeout", 0, 2)]
    assert [e.time_s for e in ev[:3]] == pytest.approx([0.0, DT, 2 * DT])
    assert ev[3].time_s == pytest.approx(2 * DT + 1.05, abs=DT + 1e-9)
    assert ev[1].edge is None  # the approach is charged to no edge
    e0, e1 = ev[2].edge, ev[3].edge
    assert (e0.edge, e0.status, e0.success) == (0, "reached", True)
    assert (e1.edge, e1.status, e1.success) == (1, "timeout", False)
    assert ev[3].reason == "" and ev[3].totals["time_s"] == pytest.approx(e0.time_s + e1.time_s)
    assert ev[3].totals["energy_j"] == pytest.approx(e0.energy_j + e1.energy_j)
    tr = res.trials[0]
    assert tr.trial == 0 and tr.fall_reason == "" and tr.failed_edge == 1 and tr.waypoints_reached == 1
    assert [e.edge for e in tr.edges] == [0, 1] and tr.edges == [e0, e1]
    # signed energy per edge from the 50 Hz stream, like the absolute one
    cs = [s.energy_signed_j[0] for s in steps]
    assert e0.energy_signed_j == pytest.approx(cs[1] - cs[0], abs=1e-9)
    assert e1.energy_signed_j == pytest.approx(cs[-1] - cs[1], abs=1e-9)
    assert tr.energy_signed_j == pytest.approx(cs[-1] - cs[0], abs=1e-9)
    assert res.sim_time_s == pytest.approx(steps[-1].time_s) == pytest.approx(ev[3].time_s)
    s = res.edges
    assert [x.edge for x in s] == [0, 1] and s[0].energy_signed_j_mean == pytest.approx(e0.energy_signed_j)
    assert s[0].time_s_std == 0.0 and s[0].energy_j_std == 0.0


def test_step_stream_reports_the_next_waypoint_and_freezes_ended_trials():
    """Two trials: trial 0 finishes at once (waypoint 1 in reach), trial 1 starts 0.4 m away and times out."""
    wp = [(2.0, 3.0, 0.0), (2.1, 3.0, 0.0)]
    cfg = dict(approach=False, start_offset_m=0.4)
    for seed in range(20):  # a seed whose trial 1 starts out of reach of waypoint 1
        from s3d_shared.executor import start_poses

        st = start_poses(np.array(wp), ExecConfig(trials=2, seed=seed, **cfg))
        if math.hypot(st[1, 0] - 2.1, st[1, 1] - 3.0) > 0.35:
            break
    res, ev, steps = run(wp, trials=2, seed=seed, **cfg)
    assert [t.status for t in res.trials] == ["finished", "timeout"]
    assert [t.trial for t in res.trials] == [0, 1]
    fin = next(e for e in ev if e.kind == "finished")
    assert fin.trial == 0 and fin.time_s == pytest.approx(DT) and fin.totals["time_s"] == pytest.approx(DT)
    assert steps[0].active.tolist() == [False, True] and steps[-1].active.tolist() == [False, False]
    assert steps[0].waypoint_index.tolist() == [2, 1]  # trial 0 is past its last waypoint, trial 1 heads for 1
    assert steps[0].qvel.shape == (2, 18) and steps[0].tau.shape == (2, 12)
    # feet: world positions on the ground (radius 0.023 m) and all four in contact while standing
    assert steps[-1].foot_pos.shape == (2, 4, 3) and np.all(np.abs(steps[-1].foot_pos[..., 2] - 0.023) < 0.01)
    assert steps[-1].foot_contact.dtype == bool and steps[-1].foot_contact.all()
    assert not res.cancelled
    e_done = steps[0].energy_j[0]
    assert all(s.energy_j[0] == e_done for s in steps)  # an ended trial accumulates no more energy
    assert all(s.energy_signed_j[0] == steps[0].energy_signed_j[0] for s in steps)
    assert steps[-1].energy_j[1] > steps[0].energy_j[1]  # the running one does


def test_the_configs_reach_radius_and_heading_tolerance_are_used():
    wide = [(2.0, 3.0, 0.0), (2.4, 3.0, 0.0)]  # 0.4 m away
    assert not run(wide)[0].trials[0].success
    assert run(wide, reach_radius_m=0.5)[0].trials[0].success
    turned = [(2.0, 3.0, 0.0), (2.1, 3.0, math.radians(8.0))]
    assert not run(turned)[0].trials[0].success
    assert run(turned, heading_tol_rad=math.radians(10.0))[0].trials[0].success


def test_the_configs_fall_limits_are_used():
    """With a 0.5 m minimum height, a robot standing at ~0.27 m has fallen on the first step, reason 'height'."""
    res, ev, _ = run([(2.0, 3.0, 0.0), (3.0, 3.0, 0.0)], fall=FallLimits(min_height_m=0.5))
    tr = res.trials[0]
    assert tr.status == "fell" and tr.fall_reason == "height" and tr.failed_edge == 0
    assert ev[-1].kind == "fell" and ev[-1].reason == "height" and ev[-1].edge.status == "fell"
    assert tr.edges[0].time_s == pytest.approx(DT)


@pytest.mark.parametrize("dx,dy", [(0.0, 1.0), (0.0, -1.0), (0.6, 0.8)])
def test_edge_timeout_uses_the_edge_length_in_any_direction(dx, dy):
    res, _, _ = run([(2.0, 2.5, 0.0), (2.0 + dx, 2.5 + dy, math.atan2(dy, dx))], approach=False)
    e = res.trials[0].edges[0]
    assert e.status == "timeout" and e.time_s == pytest.approx(1.0 + 0.5 * 1.0, abs=DT + 1e-9)


def test_a_prebuilt_scene_is_reused_and_must_match_the_trials():
    terrain = maps.flat(6, 5)
    sc = build_scene(terrain, 2)
    a = run(PLAN, trials=2, terrain=sc)[0]
    b = run(PLAN, trials=2, terrain=sc)[0]  # reset between calls: the same result again
    c = run(PLAN, trials=2, terrain=terrain)[0]
    for x, y, z in zip(a.trials, b.trials, c.trials):
        assert x.status == y.status == z.status and x.energy_j == y.energy_j == pytest.approx(z.energy_j)
    with pytest.raises(ValueError, match="2 robots"):
        execute_plan(sc, PLAN, ZeroPolicy(), ExecConfig(trials=3, **FAST))
    with pytest.raises(ValueError, match="trials"):
        execute_plan(terrain, PLAN, ZeroPolicy(), ExecConfig(trials=0, **FAST))
    with pytest.raises(ValueError, match="two waypoints"):
        execute_plan(terrain, PLAN[:1], ZeroPolicy(), ExecConfig(trials=1, **FAST))


def test_to_dict_is_plain_json():
    res = run(PLAN, trials=2)[0]
    d = json.loads(json.dumps(res.to_dict()))
    assert d["success"] is False and d["n_trials"] == 2 and len(d["trials"]) == 2
    assert d["trials"][0]["edges"][0] == {"edge": 0, "success": True, "status": "reached",
                                          "energy_j": pytest.approx(res.trials[0].edges[0].energy_j),
                                          "energy_signed_j": pytest.approx(res.trials[0].edges[0].energy_signed_j),
                                          "time_s": pytest.approx(DT)}
    assert [e["edge"] for e in d["edges"]] == [0, 1]


def test_exec_config_of_carries_the_rules_and_the_run_fields():
    rules = ExecutionRules(start_offset_m=0.2, approach=False, require_heading=False, reach_radius_m=0.4,
                           heading_tol_rad=0.1, edge_timeout_base_s=7.0, edge_timeout_per_m_s=1.5, settle_s=0.2,
                           fall=FallLimits(max_roll_rad=0.7))
    c = ExecConfig.of(rules, trials=3, seed=9, reach_radius_m=0.3)
    assert (c.trials, c.seed) == (3, 9)
    assert c.reach_radius_m == 0.3  # an override beats the rules
    assert (c.start_offset_m, c.approach, c.require_heading, c.heading_tol_rad) == (0.2, False, False, 0.1)
    assert (c.edge_timeout_base_s, c.edge_timeout_per_m_s, c.settle_s) == (7.0, 1.5, 0.2)
    assert c.fall.max_roll_rad == 0.7 and c.edge_timeout_s(2.0) == pytest.approx(10.0)


def test_waypoints_array_headings():
    a = waypoints_array([{"x": 1.0, "y": 2.0}, {"x": 4.0, "y": 3.0, "heading": 0.7}, (4.0, 7.0), (1.0, 3.0, None)])
    assert a[:, :2].tolist() == [[1.0, 2.0], [4.0, 3.0], [4.0, 7.0], [1.0, 3.0]]
    assert a[0, 2] == pytest.approx(math.atan2(1.0, 3.0))  # the start: towards the next waypoint
    assert a[1, 2] == pytest.approx(0.7)  # given in a dict
    assert a[2, 2] == pytest.approx(math.atan2(4.0, 0.0))  # from the previous waypoint
    assert a[3, 2] == pytest.approx(math.atan2(-4.0, -3.0))
