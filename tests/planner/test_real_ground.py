"""Local terrain semantics on real ground (issue 12), with literal expectations: stairs are risers, ramps are
slopes, starts are judged where they stand, unknown cells are avoided or trusted as asked, and a multi-level course
plans from the lower level to the upper one."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from s3d_planner.core.planner import PlanError, PlanQuery, plan
from s3d_planner.core.roadmap import build_roadmap
from s3d_shared.capability import PROVISIONAL
from s3d_shared.costs.analytical import AnalyticalCostModel, provisional_spec
from s3d_shared.maps import MapCanvas
from s3d_shared.semantics import standable, surface
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import segment_features, traversable

#: A spec that allows 0.15 m stair risers, 15 deg slopes and 3 cm roughness (the provisional real-ground values
#: except the risers), the measured blocks and gaps.
CAP = PROVISIONAL.model_copy(update={"max_climb_up_m": 0.6, "max_climb_down_m": 0.6, "max_gap_m": 0.9,
                                     "max_hurdle_m": 0.4, "max_stair_riser_up_m": 0.15,
                                     "max_stair_riser_down_m": 0.15})
RES = 0.05


def corridor() -> TerrainMap:
    """The issue's corridor: flat ground, four 0.12 m risers (0.3 m treads) up to a 0.48 m landing at y in [0, 3);
    a 12 deg ramp up to a 0.4 m platform at y in [4, 7); a 1 m wall between and around them."""
    c = MapCanvas(12.0, 7.0, RES)
    for k in range(4):  # stairs from x = 4.0
        c.rect(4.0 + 0.3 * k, 12.0, 0.0, 3.0, 0.12 * (k + 1))
    g = c.heights
    xc = (np.arange(g.shape[1]) + 0.5) * RES
    yc = (g.shape[0] - np.arange(g.shape[0]) - 0.5) * RES
    run = 0.4 / np.tan(np.radians(12.0))
    ramp = np.clip((xc - 4.0) / run, 0.0, 1.0) * 0.4
    rows = (yc >= 4.0) & (yc < 7.0)
    g[np.ix_(rows, xc >= 4.0)] = ramp[xc >= 4.0][None, :]
    c.rect(3.5, 12.0, 3.0, 4.0, 1.0)  # the wall between the stairs and the ramp
    return c.build("corridor")


def feats(t: TerrainMap, a, b):
    f = segment_features(t, np.array([a[0]]), np.array([a[1]]), np.array([b[0]]), np.array([b[1]]), 0.15)
    return f, f.ground


def test_stairs_are_risers_not_one_climb():
    t = corridor()
    f, g = feats(t, (3.0, 1.5), (5.4, 1.5))  # up the four steps onto the landing
    assert f.climb_up_m[0] == pytest.approx(0.48)  # the net change, what the cost models were trained on
    assert g.riser_up_m[0] == pytest.approx(0.12, abs=0.005) and g.stair_up_m[0] == pytest.approx(0.12, abs=0.005)
    assert g.min_tread_m[0] == pytest.approx(0.30, abs=0.06)
    assert traversable(f, CAP)[0]  # each riser within 0.15 m, treads within 0.25 m
    assert not traversable(f, CAP.model_copy(update={"max_stair_riser_up_m": 0.10}))[0]
    assert not traversable(f, CAP.model_copy(update={"min_stair_tread_m": 0.35}))[0]
    gr = f.reversed().ground
    assert gr.stair_down_m[0] == pytest.approx(0.12, abs=0.005) and gr.stair_up_m[0] == 0.0


def test_a_ramp_is_a_slope_and_a_block_is_one_riser():
    t = corridor()
    f, g = feats(t, (3.0, 5.5), (5.3, 5.5))  # up the 12 deg ramp
    assert g.riser_up_m[0] == 0.0 and g.stair_up_m[0] == 0.0
    assert g.slope_up_deg[0] == pytest.approx(12.0, abs=1.5) and g.slope_across_deg[0] < 1.0
    assert traversable(f, CAP)[0]
    assert not traversable(f, CAP.model_copy(update={"max_slope_up_deg": 10.0}))[0]
    assert traversable(f.reversed(), CAP)[0]  # 12 deg down is within 15
    block = MapCanvas(6, 3, RES).rect(2.5, 3.5, 0.0, 3.0, 0.45).build("block")
    fb, gb = feats(block, (1.5, 1.5), (3.0, 1.5))
    assert gb.riser_up_m[0] == pytest.approx(0.45) and gb.stair_up_m[0] == 0.0
    fb2, gb2 = feats(block, (1.5, 1.5), (4.5, 1.5))  # up and over: one riser each way, not a flight
    assert gb2.riser_up_m[0] == pytest.approx(0.45) and gb2.riser_down_m[0] == pytest.approx(0.45)
    assert gb2.stair_up_m[0] == 0.0 and gb2.stair_down_m[0] == 0.0


def test_a_gap_is_a_gap_not_a_climb():
    gap = MapCanvas(6, 3, RES).rect(2.8, 3.4, 0.0, 3.0, -1.0).build("gap")
    f, g = feats(gap, (2.0, 1.5), (4.2, 1.5))
    assert f.gap_m[0] == pytest.approx(0.6, abs=0.06)
    assert g.riser_down_m[0] == 0.0 and g.riser_up_m[0] == 0.0 and g.slope_up_deg[0] == 0.0
    assert traversable(f, CAP)[0] and not traversable(f, CAP.model_copy(update={"max_gap_m": 0.5}))[0]


def test_the_corridor_plans_from_flat_ground_onto_the_landing_and_the_platform():
    """Today's refusal: start_occupied on flat ground 2 m from anything (the global median was the landing's)."""
    t = corridor()
    model = AnalyticalCostModel(provisional_spec(CAP))
    for goal in ((9.0, 1.5), (9.0, 5.5)):
        r = plan(t, CAP, model, PlanQuery(start=(1.0, 1.5 if goal[1] < 3 else 5.5, 0.0), goal=goal, samples=800))
        assert r.waypoints[-1][:2] == goal
        z = t.height_at(np.array(goal[0]), np.array(goal[1]))
        assert float(z) == pytest.approx(0.48 if goal[1] < 3 else 0.4, abs=0.01)


def test_starts_say_why_they_are_not_standable():
    model = AnalyticalCostModel(provisional_spec(CAP))
    c = MapCanvas(10, 6, RES)
    g = c.heights
    xc = (np.arange(g.shape[1]) + 0.5) * RES
    g[:, (xc >= 6.0) & (xc < 8.0)] = (np.tan(np.radians(31.0)) * (xc[(xc >= 6.0) & (xc < 8.0)] - 6.0))[None, :]
    g[:, xc >= 8.0] = np.tan(np.radians(31.0)) * 2.0
    c.rect(2.0, 3.2, 2.0, 4.0, 1.0)  # a 1.2 m thick 1 m wall
    c.rect(4.0, 5.0, 2.5, 3.5, -1.0)  # a 1 m pit
    t = c.build("why")
    cases = {(7.0, 3.0): "too steep: slope 31", (2.6, 3.0): "on a wall or ledge", (4.5, 3.0): "inside a pit",
             (3.2, 3.0): "on a wall, a step or an edge"}
    for (x, y), why in cases.items():
        with pytest.raises(PlanError) as e:
            plan(t, CAP, model, PlanQuery(start=(x, y, 0.0), goal=(1.0, 1.0), samples=100))
        assert e.value.code == "start_occupied" and why in e.value.detail, (x, y, e.value.detail)
    s = surface(t)
    r, cc = t.world_to_cell(np.array([1.0]), np.array([1.0]))
    assert s["slope_deg"][r[0], cc[0]] < 0.5 and s["roughness_m"][r[0], cc[0]] < 1e-6


def test_unknown_cells_are_avoided_or_trusted():
    h = np.zeros((60, 120), np.float32)  # 6 x 3 m at 0.05
    h[:, 50:70] = np.nan  # a 1 m unknown band across the map
    t = TerrainMap(h, RES)
    model = AnalyticalCostModel(provisional_spec(CAP))
    q = dict(start=(1.0, 1.5, 0.0), goal=(5.0, 1.5), samples=300)
    with pytest.raises(PlanError) as e:
        plan(t, CAP, model, PlanQuery(**q))  # avoid: the band is a wall across the map
    assert e.value.code == "no_valid_path"
    r = plan(t, CAP, model, PlanQuery(**q, unknown="traversable"))
    assert r.waypoints[-1][:2] == (5.0, 1.5) and r.stats["unknown_cells"] == 60 * 20
    with pytest.raises(PlanError) as e:
        plan(t, CAP, model, PlanQuery(start=(3.0, 1.5, 0.0), goal=(5.0, 1.5), samples=100))
    assert e.value.code == "start_occupied" and "unknown" in e.value.detail
    assert not standable(t.with_unknown_as_walls(), CAP)[:, 46:74].any()  # the band and 0.2 m around it


def test_baseline_roadmap_is_a_subgraph_of_s3d_on_real_ground():
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from courses.families import make_course

    rng = np.random.default_rng(0)
    for fam in ("stairs", "ramps", "rough", "multilevel"):
        t = make_course(fam, 0, 10.0, 0, 1).terrain
        xy = rng.uniform(0.5, 9.5, (250, 2))
        s3d = build_roadmap(t, xy, CAP)
        base = build_roadmap(t, xy, CAP, baseline=True)
        assert set(zip(base.src.tolist(), base.dst.tolist(), strict=True)) <= set(
            zip(s3d.src.tolist(), s3d.dst.tolist(), strict=True)), fam


def test_a_multilevel_course_plans_from_the_lower_to_the_upper_level():
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from courses.families import make_course

    c = make_course("multilevel", 0, 10.0, 0, 2)
    t = c.terrain
    model = AnalyticalCostModel(provisional_spec(CAP))
    (sx, sy, sh), (gx, gy) = c.pairs[0]
    r = plan(t, CAP, model, PlanQuery(start=(sx, sy, sh), goal=(gx, gy), samples=1000))
    z = t.height_at(np.array([w[0] for w in r.waypoints]), np.array([w[1] for w in r.waypoints]))
    assert z[0] == 0.0 and z[-1] == pytest.approx(c.params["platform_m"]) and r.waypoints[-1][:2] == (gx, gy)


def test_a_diagonal_walk_up_a_steep_ramp_is_still_steep():
    """20 deg ramp, walked at 45 deg: 14 deg along and 14 deg across, but the ground is 20 deg: not with 15."""
    c = MapCanvas(8, 8, RES)
    g = c.heights
    xc = (np.arange(g.shape[1]) + 0.5) * RES
    g[:, :] = (np.clip(xc - 2.0, 0.0, 4.0) * np.tan(np.radians(20.0)))[None, :]
    t = c.build("ramp20")
    f, gr = feats(t, (3.0, 3.0), (4.5, 4.5))
    assert gr.slope_up_deg[0] == pytest.approx(14.4, abs=1.0) and gr.slope_max_deg[0] == pytest.approx(20.0, abs=1.0)
    assert not traversable(f, CAP)[0]
    assert traversable(f, CAP.model_copy(update={"max_slope_up_deg": 21.0, "max_slope_down_deg": 21.0}))[0]
