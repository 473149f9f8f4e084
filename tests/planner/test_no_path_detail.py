"""no_valid_path says which limits cut the roadmap between start and goal (issue 12), truthfully."""

import numpy as np
import pytest

from s3d_planner.core.diagnose import limit_violations
from s3d_planner.core.planner import PlanError, PlanQuery, plan
from s3d_shared.maps import MapCanvas
from s3d_shared.traversal import segment_features, traversable


def split_by(z: float, width: float = 0.4):
    """A 6 x 4 m map cut across by a full-height band of height ``z`` (negative: a trench) at x = 2.8..."""
    return MapCanvas(6.0, 4.0).rect(2.8, 2.8 + width, 0.0, 4.0, z).build(f"split{z}")


def refusal(m, cap, model, **kw):
    with pytest.raises(PlanError) as e:
        plan(m, cap, model, PlanQuery(start=(1.0, 2.0, 0.0), goal=(5.0, 2.0), samples=300, seed=0, **kw))
    assert e.value.code == "no_valid_path"
    return e.value.detail


def test_a_step_too_high_is_named_with_its_height(cap, analytical):
    detail = refusal(split_by(0.5), cap, analytical)  # 0.5 m > the provisional 0.2 m climb
    assert "does not connect start and goal" in detail
    assert "riser up" in detail or "wall within the clearance" in detail
    assert f"vs the limit {cap.max_climb_up_m:.3g} m" in detail or \
        f"vs the limit {max(cap.max_climb_up_m, cap.max_hurdle_m):.3g} m" in detail


def test_a_trench_too_wide_is_a_gap(cap, analytical):
    detail = refusal(split_by(-1.0, width=0.8), cap, analytical)  # 0.8 m > the provisional 0.3 m gap
    assert "gap on" in detail and f"vs the limit {cap.max_gap_m:.3g} m" in detail
    largest = float(detail.split("gap on")[1].split("largest ")[1].split(" m")[0])
    assert 0.8 - 0.1 <= largest <= 2.5  # crossing a 0.8 m trench, square or slanting


def test_the_baseline_names_its_flat_ground_rule(cap, analytical):
    detail = refusal(split_by(0.15), cap, analytical, planner="obstacle_avoidance")  # S3D would climb it
    assert "flat-ground deviation" in detail


def test_violations_are_exactly_the_traversable_test(cap):
    """A segment fails ``traversable`` iff it breaks one of ``limit_violations`` (S3D and the baseline)."""
    rng = np.random.default_rng(0)
    c = MapCanvas(8.0, 8.0)
    for _ in range(25):
        x, y = rng.uniform(0.5, 7.0, 2)
        c.rect(x, x + rng.uniform(0.2, 1.2), y, y + rng.uniform(0.2, 1.2), rng.choice([0.08, 0.15, 0.3, 0.7, -0.8]))
    m = c.build("bumps")
    p = rng.uniform(0.3, 7.7, (4000, 2))
    q = p + rng.uniform(-2.5, 2.5, (4000, 2))
    q = np.clip(q, 0.1, 7.9)
    f = segment_features(m, p[:, 0], p[:, 1], q[:, 0], q[:, 1], cap.gap_depth_m)
    for baseline in (False, True):
        viol = limit_violations(f, cap, baseline)
        any_v = np.zeros(len(p), bool)
        for mask, _, _, _ in viol.values():
            any_v |= mask
        ok = traversable(f, cap, baseline)
        assert np.array_equal(any_v, ~ok)
        assert 0.05 < ok.mean() < 0.95  # both kinds present
