"""The scripted trot walks a plan on flat ground through the real executor: the success path, measured honestly."""

import numpy as np
import pytest

from s3d_shared import maps
from s3d_shared.executor import ExecConfig, execute_plan
from s3d_sim.policies import TrotPolicy, resolve_policy


def test_trot_completes_a_turning_plan():
    wp = [(1.0, 2.0, 0.0), (2.5, 2.0, 0.0), (3.0, 3.0, np.pi / 2)]
    steps = []
    res = execute_plan(maps.flat(5, 5), wp, TrotPolicy(), ExecConfig(trials=1), on_step=steps.append)
    tr = res.trials[0]
    assert tr.success and tr.status == "finished" and res.success_rate == 1.0
    assert [e.status for e in tr.edges] == ["reached", "reached"]
    q = steps[-1].qpos[0]
    assert np.hypot(q[0] - 3.0, q[1] - 3.0) <= 0.25  # ended on the last waypoint...
    yaw = np.arctan2(2 * (q[3] * q[6] + q[4] * q[5]), 1 - 2 * (q[5] ** 2 + q[6] ** 2))
    assert abs(yaw - np.pi / 2) <= np.deg2rad(5.0)  # ...facing its heading (stage IV rule)
    e0 = tr.edges[0]
    assert 1.5 / 1.0 < e0.time_s < 15.0  # 1.5 m at well under 1 m/s
    assert e0.energy_j > 10.0 and abs(e0.energy_signed_j) < e0.energy_j
    # each edge is charged the meter's energy between its two waypoint times (the 50 Hz stream), not the approach
    cum = {round(s.time_s, 6): s.energy_j[0] for s in steps}
    t_wp = [tr.approach_time_s, tr.approach_time_s + tr.edges[0].time_s, tr.approach_time_s + tr.time_s]
    e_at = [cum[round(t, 6)] for t in t_wp]
    assert [e.energy_j for e in tr.edges] == pytest.approx([e_at[1] - e_at[0], e_at[2] - e_at[1]], rel=1e-6)
    assert tr.energy_j == pytest.approx(steps[-1].energy_j[0] - e_at[0], rel=1e-6)
    assert res.energy_j_mean == pytest.approx(tr.energy_j) and res.energy_j_std == 0.0


def test_trot_is_a_fresh_stateful_instance_per_resolve():
    a, b = resolve_policy("trot"), resolve_policy("trot")
    assert isinstance(a, TrotPolicy) and a is not b
