"""Plan-like climb limits (issue 11), with literal geometry: a block whose face is at x = 3.0 m.

The promoted policy climbs 0.6 m 0.995 from a standing start 2 m before the riser with the edge ending 1.2 m past
it (eval-policy's block_up cell), 0.705 with the edge ending 0.4 m past (``max_climb_short_m``) and 0.30 reached
walking (``max_climb_running_m``), as every climb in a plan is."""

from __future__ import annotations

import json

import numpy as np
import pytest

from s3d_planner.core.diagnose import limit_violations
from s3d_planner.core.planner import PlanError, PlanQuery, plan
from s3d_planner.core.roadmap import fast_segment_features
from s3d_shared.capability import PROVISIONAL, load_capability
from s3d_shared.costs.analytical import AnalyticalCostModel, provisional_spec
from s3d_shared.maps import MapCanvas
from s3d_shared.rules import CLIMB_RUN_OUT_M
from s3d_shared.traversal import (
    GAP_OBLIQUE_TOL_DEG,
    OBLIQUE_TOL_DEG,
    STEEP_OBLIQUE_DEG,
    segment_features,
    traversable,
)

CAP = PROVISIONAL.model_copy(update={"max_climb_up_m": 0.6, "max_climb_down_m": 0.6, "max_gap_m": 0.9,
                                     "max_hurdle_m": 0.4})
SHORT = CAP.model_copy(update={"max_climb_short_m": 0.5})
RES = 0.05


def block(h: float = 0.6):
    return MapCanvas(8.0, 3.0, RES).rect(3.0, 8.0, 0.0, 3.0, h).build(f"block{h:g}")


def feats(t, a, b):
    return segment_features(t, np.array([a[0]]), np.array([a[1]]), np.array([b[0]]), np.array([b[1]]), 0.15)


def test_the_eval_cells_geometry_is_never_close_by_sampling_luck():
    """eval-policy's block_up cell ends its climb CLIMB_RUN_OUT_M past the face: that is the measured geometry, so it
    is not "close" from any start (the face lies between two samples; half a sample either side is allowed)."""
    t = block()
    for x0 in np.linspace(0.8, 2.6, 37):
        for end in (3.0 + CLIMB_RUN_OUT_M, 3.0 + CLIMB_RUN_OUT_M + 0.05):
            assert feats(t, (x0, 1.5), (end, 1.5)).ground.riser_up_end_m[0] == 0.0, (x0, end)
    assert feats(t, (2.0, 1.5), (3.0 + CLIMB_RUN_OUT_M - 0.1, 1.5)).ground.riser_up_end_m[0] == pytest.approx(0.6)
    assert OBLIQUE_TOL_DEG == 20.0  # the largest angle off square climbed like square on (bench/climb_contexts.py)


def test_the_plan_climb_limit_is_the_lower_of_the_climb_and_the_running_limit():
    assert CAP.plan_climb_up_m == 0.6
    assert CAP.model_copy(update={"max_climb_running_m": 0.5}).plan_climb_up_m == 0.5
    assert CAP.model_copy(update={"max_climb_running_m": 0.8}).plan_climb_up_m == 0.6


@pytest.mark.parametrize(("end_x", "near"), [(3.5, True), (4.0, True), (4.1, True), (4.2, False), (4.25, False),
                                             (4.4, False), (5.0, False)])
def test_riser_up_near_the_end_is_measured_from_the_top_of_the_riser(end_x, near):
    t = block()
    f = feats(t, (2.0, 1.5), (end_x, 1.5))
    g = f.ground
    assert g.riser_up_m[0] == pytest.approx(0.6)
    assert g.riser_up_end_m[0] == (pytest.approx(0.6) if near else 0.0)
    assert g.riser_down_start_m[0] == 0.0
    # walked back, the same riser is a riser down near the start, and the reversed features say so
    fb = feats(t, (end_x, 1.5), (2.0, 1.5))
    assert fb.ground.riser_down_start_m[0] == g.riser_up_end_m[0]
    assert fb.ground.riser_up_end_m[0] == 0.0
    assert fb.reversed().ground.riser_up_end_m[0] == g.riser_up_end_m[0]


@pytest.mark.parametrize(("deg", "oblique"), [(0.0, False), (10.0, False), (17.0, False), (24.0, True), (35.0, True)])
def test_a_riser_crossed_off_square_is_an_oblique_climb(deg, oblique):
    t = MapCanvas(8.0, 5.0, RES).rect(3.0, 8.0, 0.0, 5.0, 0.45).build("face")
    tn = np.tan(np.radians(deg))
    a, b = (1.5, 1.0), (4.5, 1.0 + 3.0 * tn)  # across the face at x = 3 m, deg off square
    f = feats(t, a, b)
    assert f.ground.riser_up_m[0] == pytest.approx(0.45)
    assert f.ground.riser_up_oblique_m[0] == (pytest.approx(0.45) if oblique else 0.0)
    back = feats(t, b, a)  # the same riser walked down: oblique down, not up
    assert back.ground.riser_down_oblique_m[0] == f.ground.riser_up_oblique_m[0]
    assert back.ground.riser_up_oblique_m[0] == 0.0
    skew = CAP.model_copy(update={"max_climb_oblique_m": 0.3})
    assert traversable(f, skew)[0] == (not oblique) and traversable(f, CAP)[0]
    assert traversable(back, skew)[0]  # stepping down off square is not held to the climb's limit
    down = CAP.model_copy(update={"max_climb_down_oblique_m": 0.2})
    assert traversable(back, down)[0] == (not oblique) and traversable(f, down)[0]
    if oblique:
        assert limit_violations(f, skew)["riser up crossed more than 20° off square"][0][0]
        assert limit_violations(back, down)["riser down crossed more than 20° off square"][0][0]


@pytest.mark.parametrize(("deg", "steep"), [(0.0, False), (24.0, False), (31.0, False), (39.0, True), (45.0, True),
                                           (52.0, True)])
def test_a_riser_crossed_far_off_square_is_a_steep_oblique_climb(deg, steep):
    """A DEM terrace crossed diagonally: 0.15 m at 52° off square failed 0/7 in a held-out plan; the steep band holds
    such climbs to ``max_climb_steep_m`` (eval-policy's 55° cell) on top of the oblique limit."""
    assert STEEP_OBLIQUE_DEG == 35.0
    t = MapCanvas(8.0, 8.0, RES).rect(3.0, 8.0, 0.0, 8.0, 0.15).build("terrace")
    c, s_ = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    a, b = (3.0 - 1.2 * c, 1.0), (3.0 + 1.2 * c, 1.0 + 2.4 * s_)  # across the face at x = 3 m, deg off square
    f = feats(t, a, b)
    assert f.ground.riser_up_m[0] == pytest.approx(0.15)
    assert f.ground.riser_up_oblique_m[0] == (pytest.approx(0.15) if deg > OBLIQUE_TOL_DEG else 0.0)
    assert f.ground.riser_up_steep_m[0] == (pytest.approx(0.15) if steep else 0.0)
    back = feats(t, b, a)  # walked down: a steep step down, not a climb
    assert back.ground.riser_down_steep_m[0] == f.ground.riser_up_steep_m[0]
    assert back.ground.riser_up_steep_m[0] == 0.0
    assert back.reversed().ground.riser_up_steep_m[0] == back.ground.riser_down_steep_m[0]
    capped = CAP.model_copy(update={"max_climb_oblique_m": 0.3, "max_climb_steep_m": 0.12})
    assert traversable(f, capped)[0] == (not steep)
    assert traversable(f, CAP.model_copy(update={"max_climb_oblique_m": 0.3}))[0]  # not measured: not held
    assert traversable(back, capped)[0]  # stepping down is not held to the climb's limit
    down_capped = CAP.model_copy(update={"max_climb_down_steep_m": 0.12})
    assert traversable(back, down_capped)[0] == (not steep) and traversable(f, down_capped)[0]
    if steep:
        assert limit_violations(back, down_capped)["riser down crossed more than 35° off square"][0][0]
    fast = fast_segment_features(t, np.array([a[0]]), np.array([a[1]]), np.array([b[0]]), np.array([b[1]]), 0.15)
    assert fast.ground.riser_up_steep_m[0] == f.ground.riser_up_steep_m[0]
    viol = limit_violations(f, capped)
    assert viol["riser up crossed more than 35° off square"][0][0] == steep
    low = feats(MapCanvas(8.0, 8.0, RES).rect(3.0, 8.0, 0.0, 8.0, 0.1).build("low"), a, b)
    assert traversable(low, capped)[0]  # within the steep limit at any angle


@pytest.mark.parametrize(("deg", "oblique"), [(0.0, False), (3.0, False), (5.0, False), (21.0, True), (25.0, True),
                                             (35.0, True), (55.0, True)])
def test_a_gap_crossed_off_square_is_an_oblique_gap(deg, oblique):
    """A 0.2 m trench crossed 37° off square failed 9 of 10 robots in a held-out plan (issue 15): the footprint's
    edge lines drop into it 0.3·tan(angle) m apart along the edge, read to a sample (one cell), so the 15° line is
    sharp to about ±5° (5° and below always square, beyond 20°, where the policy fails, always oblique)."""
    assert GAP_OBLIQUE_TOL_DEG == 15.0
    t = MapCanvas(9.0, 9.0, RES).rect(3.0, 3.2, 0.0, 9.0, -1.0).build("trench")
    c, s_ = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    a, b = (3.0 - 1.2 * c, 2.0), (3.0 + 1.2 * c, 2.0 + 2.4 * s_)
    f = feats(t, a, b)
    assert f.gap_m[0] == pytest.approx(0.2 / c, abs=0.06)
    assert f.ground.gap_oblique_m[0] == (f.gap_m[0] if oblique else 0.0)
    assert feats(t, b, a).ground.gap_oblique_m[0] == f.ground.gap_oblique_m[0]  # either way
    fast = fast_segment_features(t, np.array([a[0]]), np.array([a[1]]), np.array([b[0]]), np.array([b[1]]), 0.15)
    assert fast.ground.gap_oblique_m[0] == f.ground.gap_oblique_m[0] and fast.gap_m[0] == f.gap_m[0]
    capped = CAP.model_copy(update={"max_gap_oblique_m": 0.1})
    assert traversable(f, CAP)[0] and traversable(f, capped)[0] == (not oblique)
    if oblique:
        assert limit_violations(f, capped)["gap crossed more than 15° off square"][0][0]
    pit = feats(MapCanvas(9.0, 9.0, RES).rect(3.0, 3.1, 2.9, 3.1, -1.0).build("hole"), (2.0, 3.0), (4.0, 3.0))
    assert pit.gap_m[0] > 0 and pit.ground.gap_oblique_m[0] == 0.0  # a hole narrower than the footprint


def test_the_compiled_features_equal_the_numpy_ones_on_run_outs():
    t = MapCanvas(8.0, 4.0, RES).rect(3.0, 8.0, 0.0, 4.0, 0.6).rect(5.0, 8.0, 0.0, 2.0, 0.9).build("two")
    rng = np.random.default_rng(0)
    x0, y0 = rng.uniform(0.5, 7.5, 400), rng.uniform(0.5, 3.5, 400)
    a = rng.uniform(-np.pi, np.pi, 400)
    ln = rng.uniform(0.5, 2.5, 400)
    x1, y1 = np.clip(x0 + ln * np.cos(a), 0.1, 7.9), np.clip(y0 + ln * np.sin(a), 0.1, 3.9)
    slow = segment_features(t, x0, y0, x1, y1, 0.15).ground
    fast = fast_segment_features(t, x0, y0, x1, y1, 0.15).ground
    assert (slow.riser_up_end_m > 0).sum() > 20 and (slow.riser_down_start_m > 0).sum() > 20
    assert np.array_equal(slow.riser_up_end_m, fast.riser_up_end_m)
    assert np.array_equal(slow.riser_down_start_m, fast.riser_down_start_m)
    assert (slow.riser_up_oblique_m > 0).sum() > 20 and (slow.riser_down_oblique_m > 0).sum() > 20
    assert np.array_equal(slow.riser_up_oblique_m, fast.riser_up_oblique_m)
    assert np.array_equal(slow.riser_down_oblique_m, fast.riser_down_oblique_m)
    assert (slow.riser_up_steep_m > 0).sum() > 20 and (slow.riser_down_steep_m > 0).sum() > 20
    assert np.array_equal(slow.riser_up_steep_m, fast.riser_up_steep_m)
    assert np.array_equal(slow.riser_down_steep_m, fast.riser_down_steep_m)


def test_the_compiled_oblique_gaps_equal_the_numpy_ones():
    c = MapCanvas(8.0, 8.0, RES).rect(2.0, 2.3, 0.0, 8.0, -1.0).rect(4.5, 5.5, 4.0, 5.0, -0.8)
    t = c.rect(6.0, 6.6, 0.0, 3.0, -1.0).build("trenches_and_pits")
    rng = np.random.default_rng(5)
    x0, y0 = rng.uniform(0.3, 7.7, 600), rng.uniform(0.3, 7.7, 600)
    a, ln = rng.uniform(-np.pi, np.pi, 600), rng.uniform(0.5, 2.5, 600)
    x1, y1 = np.clip(x0 + ln * np.cos(a), 0.1, 7.9), np.clip(y0 + ln * np.sin(a), 0.1, 7.9)
    slow = segment_features(t, x0, y0, x1, y1, 0.15)
    fast = fast_segment_features(t, x0, y0, x1, y1, 0.15)
    square = (slow.gap_m > 0) & (slow.ground.gap_oblique_m == 0)
    assert (slow.ground.gap_oblique_m > 0).sum() > 30 and square.sum() > 5
    assert np.array_equal(slow.ground.gap_oblique_m, fast.ground.gap_oblique_m)
    assert np.array_equal(slow.gap_m, fast.gap_m)


def test_traversable_holds_a_short_run_out_climb_to_the_short_limit():
    t = block()
    short, long_ = feats(t, (2.0, 1.5), (3.5, 1.5)), feats(t, (2.0, 1.5), (4.4, 1.5))
    assert traversable(short, CAP)[0] and traversable(long_, CAP)[0]  # not measured: the climb limit alone
    assert not traversable(short, SHORT)[0] and traversable(long_, SHORT)[0]
    low = feats(block(0.45), (2.0, 1.5), (3.5, 1.5))
    assert traversable(low, SHORT)[0]  # within the short limit
    down = feats(t, (3.5, 1.5), (2.0, 1.5))  # stepping down off it: not a climb
    assert traversable(down, SHORT)[0]
    viol = limit_violations(short, SHORT)
    hit = [k for k, (m, _, _, _) in viol.items() if m[0]]
    assert hit == ["riser up less than 1.2 m before the edge's end"]
    assert viol[hit[0]][2] == 0.5


def test_a_climb_reached_walking_is_held_to_the_running_limit():
    """Every climb in a plan is reached walking; the running limit applies wherever the riser lies on the edge."""
    running = CAP.model_copy(update={"max_climb_running_m": 0.5})
    for h, ok in ((0.45, True), (0.5, True), (0.6, False)):
        f = feats(block(h), (1.0, 1.5), (5.0, 1.5))  # a 2 m run-up and 2 m run-out: only the running limit binds
        assert traversable(f, CAP)[0]
        assert traversable(f, running)[0] == ok
        viol = limit_violations(f, running)
        assert viol["riser up reached walking"][0][0] == (not ok)
    down = feats(block(0.6), (5.0, 1.5), (1.0, 1.5))
    assert traversable(down, running)[0]  # stepping down is not a climb
    t = block(0.6)
    with pytest.raises(PlanError) as e:
        plan(t, running, AnalyticalCostModel(provisional_spec(running)),
             PlanQuery(start=(1.0, 1.5, 0.0), goal=(6.5, 1.5), samples=400, seed=1))
    assert e.value.code == "no_valid_path" and "riser up reached walking" in e.value.detail


@pytest.mark.parametrize("goal_x", [6.5, 3.7])
def test_a_plan_onto_the_block_ends_its_climb_far_enough_past_the_riser(goal_x):
    """Without the short limit this plan's climb ends 0.38 m (goal 6.5) or 0.7 m (goal 3.7) past the face; with it,
    the climb ends past 1.2 m and a goal just past the face is reached by turning back on the block."""
    t = block()
    model = AnalyticalCostModel(provisional_spec(SHORT))
    r = plan(t, SHORT, model, PlanQuery(start=(1.0, 1.5, 0.0), goal=(goal_x, 1.5), samples=600, seed=1))
    wp = np.asarray(r.waypoints)
    climbs = [i for i in range(len(wp) - 1) if wp[i, 0] < 3.0 <= wp[i + 1, 0]]
    assert climbs, wp
    for i in climbs:  # each edge up the 0.6 m face ends at least 1.2 m past it
        assert wp[i + 1, 0] - 3.0 >= CLIMB_RUN_OUT_M - RES, wp


def test_the_spec_reads_the_short_limit_from_the_real_ground_block(tmp_path):
    p = tmp_path / "capability.json"
    p.write_text(json.dumps({"max_climb_up_m": 0.6, "max_climb_down_m": 0.6, "max_gap_m": 0.9, "max_hurdle_m": 0.4,
                             "real_ground": {"max_climb_short_m": 0.5, "max_roughness_m": 0.05}}))
    assert load_capability(p).max_climb_short_m == 0.5
    p.write_text(json.dumps({"max_climb_up_m": 0.6, "max_climb_down_m": 0.6, "max_gap_m": 0.9, "max_hurdle_m": 0.4,
                             "real_ground": {"max_climb_short_m": None}}))
    assert load_capability(p).max_climb_short_m == 0.0  # not even the smallest size: every close climb is held
    p.write_text(json.dumps({"max_climb_up_m": 0.6, "max_climb_down_m": 0.6, "max_gap_m": 0.9, "max_hurdle_m": 0.4,
                             "real_ground": {"max_climb_running_m": 0.5}}))
    assert load_capability(p).max_climb_running_m == 0.5 and load_capability(p).max_climb_short_m is None
    p.write_text(json.dumps({"max_climb_up_m": 0.6, "max_climb_down_m": 0.6, "max_gap_m": 0.9, "max_hurdle_m": 0.4,
                             "real_ground": {"max_climb_steep_m": 0.12}}))
    assert load_capability(p).max_climb_steep_m == 0.12 and "max_climb_steep_m" in load_capability(p).measured_limits
    p.write_text(json.dumps({"max_climb_up_m": 0.6, "max_climb_down_m": 0.6, "max_gap_m": 0.9, "max_hurdle_m": 0.4}))
    assert load_capability(p).max_climb_short_m is None and load_capability(p).max_climb_running_m is None
    assert load_capability(p).max_climb_oblique_m is None and load_capability(p).max_climb_down_oblique_m is None
    assert load_capability(p).max_climb_steep_m is None and load_capability(p).max_gap_oblique_m is None
    assert "max_climb_short_m" not in load_capability(p).provisional_limits


def test_without_plan_limits_unsets_every_plan_like_limit():
    from s3d_shared.capability import PLAN_LIMIT_FIELDS

    full = CAP.model_copy(update=dict.fromkeys(PLAN_LIMIT_FIELDS, 0.25))
    bare = full.without_plan_limits()
    assert all(getattr(bare, k) is None for k in PLAN_LIMIT_FIELDS)
    assert bare.model_dump(exclude=set(PLAN_LIMIT_FIELDS)) == full.model_dump(exclude=set(PLAN_LIMIT_FIELDS))
    assert not traversable(feats(block(0.45), (1.0, 1.5), (5.0, 1.5)), full)[0]
    assert traversable(feats(block(0.45), (1.0, 1.5), (5.0, 1.5)), bare)[0]


def test_every_plan_like_spec_limit_has_one_rule_and_a_ground_feature():
    from dataclasses import fields

    from s3d_shared.capability import PLAN_LIMIT_FIELDS
    from s3d_shared.traversal import PLAN_LIMIT_RULES, GroundFeatures

    assert sorted(field for _, _, field in PLAN_LIMIT_RULES) == sorted(PLAN_LIMIT_FIELDS)
    assert {feature for _, feature, _ in PLAN_LIMIT_RULES} <= {f.name for f in fields(GroundFeatures)}
