"""eval-policy pieces: cell maps/plans, the capability threshold rule, one executor cell with a real policy file."""

import numpy as np

from s3d_shared.policy import ZeroPolicy
from s3d_trainer.evaluate import cell_map_and_plan, max_passing, run_cell


def test_cell_maps_put_the_obstacle_between_the_waypoints():
    for kind, size in [("block_up", 0.2), ("block_down", 0.2), ("gap", 0.4), ("hurdle", 0.1)]:
        t, plan = cell_map_and_plan(kind, size)
        xs = np.linspace(plan[0, 0], plan[1, 0], 200)
        h = t.height_at(xs, np.full_like(xs, plan[0, 1]))
        assert np.ptp(h) >= min(size, 0.99) - 1e-6, kind
        assert np.allclose(plan[1:, 2], 0.0)  # headings along +x
    t, plan = cell_map_and_plan("turn_deg", 90.0)
    assert np.isclose(plan[2, 2], np.pi / 2) and np.allclose(t.heights, 0.0)


def test_max_passing_needs_every_smaller_size():
    curve = [{"size": s, "success_rate": r} for s, r in [(0.1, 0.95), (0.2, 0.85), (0.3, 0.5), (0.4, 0.9)]]
    assert max_passing(curve, 0.8) == 0.2
    assert max_passing([{"size": 0.1, "success_rate": 0.1}], 0.8) == 0.0


def test_one_cell_runs_in_the_executor():
    c = run_cell(ZeroPolicy(), "turn_deg", 0.0, trials=2, seed=0, require_heading=False)
    assert c["trials"] == 2 and 0.0 <= c["success_rate"] <= 1.0
    assert c["success_rate"] == 0.0  # a robot holding its pose never reaches a waypoint 1.5 m away
    assert sum(c["failures"].values()) == 2


def test_run_eval_quick_writes_a_capability_file_the_planner_reads(tmp_path):
    from s3d_shared.capability import load_capability
    from s3d_shared.observation import OBS_DIM
    from s3d_shared.policy import MLPPolicy
    from s3d_trainer.evaluate import run_eval

    rng = np.random.default_rng(0)
    pol = MLPPolicy([rng.standard_normal((12, OBS_DIM)) * 0.01], [np.zeros(12)], np.zeros(OBS_DIM),
                    np.ones(OBS_DIM), {"stage": 0})
    p = pol.save(tmp_path / "p.npz")
    out = tmp_path / "capability.json"
    rep = run_eval(trials=1, policy_path=p, out_path=out, quick=True, log=lambda s: None)
    cap = load_capability(out)
    assert cap.provisional is False
    for k in ("max_climb_up_m", "max_climb_down_m", "max_gap_m", "max_hurdle_m"):
        assert getattr(cap, k) == rep[k] == 0.0  # a near-zero policy stands still: nothing is traversed
    assert (tmp_path / "capability.png").stat().st_size > 1000
    assert not (tmp_path / "capability.partial.json").exists() and rep["complete"]
