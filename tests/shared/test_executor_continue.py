"""The executor's closed-loop primitives on real MuJoCo: a trial ends ``deviation`` when it strays from its edge,
and ``execute_plan(data=...)`` goes on from where the robots stand (no placement, no settling, no reset)."""

import numpy as np
import pytest

from s3d_shared import maps
from s3d_shared.capability import models_dir
from s3d_shared.executor import ExecConfig, execute_plan, robot_poses, start_data
from s3d_shared.policy import ZeroPolicy, load_policy
from s3d_shared.scene import build_scene

FAST = {"edge_timeout_base_s": 1.0, "edge_timeout_per_m_s": 0.5, "settle_s": 0.1}


@pytest.fixture(scope="module")
def walker():
    return load_policy(models_dir() / "policy" / "policy.npz")


def test_a_timed_out_robot_goes_on_from_where_it_stands(walker):
    terrain = maps.flat(6, 4)
    scene = build_scene(terrain, 1)
    cfg = ExecConfig(trials=1, **FAST)
    wp = [(1.0, 2.0, 0.0), (3.0, 2.0, 0.0)]
    d = start_data(scene, wp, cfg)
    first = execute_plan(scene, wp, ZeroPolicy(), cfg, data=d)  # standing still: edge 0 times out
    assert first.trials[0].status == "timeout" and first.trials[0].failed_edge == 0
    pose, t_end = robot_poses(scene, d)[0], float(d.time)
    assert np.hypot(pose[0] - 1.0, pose[1] - 2.0) < 0.1  # it stood where it was placed
    # a new plan from that pose, walked by the policy, on the same data: no reset, no settling
    events = []
    cont = [(float(pose[0]), float(pose[1]), float(pose[2])), (3.0, 2.0, 0.0)]
    second = execute_plan(scene, cont, walker, ExecConfig(trials=1, require_heading=False), data=d,
                          on_event=events.append)
    tr = second.trials[0]
    assert tr.status == "finished" and tr.success, tr
    assert tr.start == pytest.approx(tuple(pose))  # the trial starts where the robot stood
    assert float(d.time) == pytest.approx(t_end + tr.time_s, abs=0.05)  # sim time went on from the first run
    assert events[0].kind == "started" and tr.energy_j > 10.0  # the meter restarted for the new plan
    assert np.hypot(*(robot_poses(scene, d)[0, :2] - [3.0, 2.0])) < 0.3


def test_straying_from_the_edge_ends_the_trial_as_deviation(walker):
    terrain = maps.flat(6, 4)
    wp = [(1.0, 2.0, 0.0), (3.0, 2.0, 0.0)]
    strict = execute_plan(terrain, wp, walker, ExecConfig(trials=1, require_heading=False, deviation_m=1e-4))
    tr = strict.trials[0]
    assert tr.status == "deviation" and not tr.success and tr.failed_edge == 0
    assert tr.edges[0].status == "deviation" and not tr.edges[0].success
    loose = execute_plan(terrain, wp, walker, ExecConfig(trials=1, require_heading=False, deviation_m=0.5))
    assert loose.trials[0].status == "finished"
