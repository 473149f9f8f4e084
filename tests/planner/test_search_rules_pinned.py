"""The planner's transition rules pinned through ``plan()`` with literal spec values (thesis 3.2.3 / 3.3):
a turn between consecutive edges of at most 120°, a goal heading met within 15°, edges of 0.5-2.5 m, an exact
search (w = 1 returns Dijkstra's cost), the heuristic computed backwards from the goal, and bounded work.

Most cases use ``samples=0``: the roadmap is then exactly the start and the goal, so the one edge start → goal and
the one transition onto it are known in advance and every expectation is exact. Nothing here imports the constant
it checks."""

import math
import time

import pytest

from s3d_planner.core.planner import PlanError, PlanQuery, plan
from s3d_shared.capability import CapabilitySpec
from s3d_shared.geometry import wrap_angle
from s3d_shared.maps import MapCanvas, flat, min_energy, min_time

TURN_LIMIT_DEG = 120.0
GOAL_TOL_DEG = 15.0


def one_edge(cap, model, start, goal, **kw):
    """Plan on a flat 6 x 6 m map with no samples: the only possible plan is the single edge start → goal."""
    return plan(flat(6.0, 6.0), cap, model, PlanQuery(start=start, goal=goal, samples=0, **kw))


def polar(origin, heading_rad, dist):
    return (origin[0] + dist * math.cos(heading_rad), origin[1] + dist * math.sin(heading_rad))


def turns_deg(waypoints):
    return [abs(math.degrees(float(wrap_angle(b[2] - a[2])))) for a, b in zip(waypoints, waypoints[1:])]


# ---- the 120° turn limit -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("turn_deg,allowed", [
    (0.0, True), (60.0, True), (-60.0, True), (119.0, True), (-119.0, True),
    (121.0, False), (-121.0, False), (150.0, False), (176.0, False), (-176.0, False),
])
def test_first_turn_from_heading_pi(turn_deg, allowed, cap, analytical):
    """Start facing π (the wrap-around): the edge leaves at π + turn. Its end lies inside the local patch for every
    case (0.6 m away: at most 0.6 m behind, which the patch's 0.688 m back allows), so the turn alone decides."""
    start = (3.0, 3.0, math.pi)
    goal = polar(start, math.pi + math.radians(turn_deg), 0.6 if abs(turn_deg) > 90 else 1.0)
    if allowed:
        r = one_edge(cap, analytical, start, goal)
        assert len(r.waypoints) == 2
        assert turns_deg(r.waypoints) == [pytest.approx(abs(turn_deg), abs=1e-6)]
    else:
        with pytest.raises(PlanError) as e:
            one_edge(cap, analytical, start, goal)
        # the edge exists (roadmap connected): it is A*'s transition rule that leaves no path
        assert e.value.code == "no_valid_path" and e.value.status == 422


def test_a_goal_behind_the_robot_is_reached_by_turns_of_at_most_120_deg(cap, analytical):
    """Facing π with the goal 2 m behind (+x): the plan must swing round; no turn may exceed 120°, the first one
    (from the start heading) included."""
    start, goal = (3.0, 3.0, math.pi), (5.0, 3.0)
    r = plan(flat(8.0, 6.0), cap, analytical, PlanQuery(start=start, goal=goal, samples=150, seed=0))
    assert len(r.waypoints) >= 3  # never the direct (180°) edge
    assert r.waypoints[0] == (3.0, 3.0, pytest.approx(math.pi))
    assert max(turns_deg(r.waypoints)) <= TURN_LIMIT_DEG + 1e-6
    for (x0, y0, _), (x1, y1, h1) in zip(r.waypoints, r.waypoints[1:]):
        assert 0.5 - 1e-9 <= math.hypot(x1 - x0, y1 - y0) <= 2.5 + 1e-9
        assert abs(float(wrap_angle(math.atan2(y1 - y0, x1 - x0) - h1))) < 1e-9


@pytest.mark.parametrize("dist,ok", [(0.49, False), (0.51, True), (2.49, True), (2.51, False)])
def test_edge_length_range(dist, ok, cap, analytical):
    start = (1.0, 3.0, 0.0)
    goal = (1.0 + dist, 3.0)
    if ok:
        assert len(one_edge(cap, analytical, start, goal).waypoints) == 2
    else:
        with pytest.raises(PlanError) as e:
            one_edge(cap, analytical, start, goal)
        assert e.value.code == "no_valid_path"


# ---- the 15° goal heading rule ------------------------------------------------------------------------------------
@pytest.mark.parametrize("start,goal,edge_heading_deg", [
    ((1.0, 1.0, 0.0), (2.0, 1.0), 0.0),
    ((4.0, 1.0, math.pi), (3.0, 1.0), 180.0),  # the wrap-around: ±15° of π spans -165° .. 165°
])
@pytest.mark.parametrize("offset_deg,ok", [
    (0.0, True), (10.0, True), (14.0, True), (-14.0, True),
    (16.0, False), (-16.0, False), (20.0, False), (-20.0, False), (29.0, False),
])
def test_goal_heading_tolerance(start, goal, edge_heading_deg, offset_deg, ok, cap, analytical):
    """The only approach to the goal arrives along the edge heading; a goal heading ``offset_deg`` away from it is
    met only within 15° (a doubled tolerance would accept 16°-29°)."""
    gh = float(wrap_angle(math.radians(edge_heading_deg + offset_deg)))
    if ok:
        r = one_edge(cap, analytical, start, goal, goal_heading=gh)
        assert abs(math.degrees(float(wrap_angle(r.waypoints[-1][2] - gh)))) == pytest.approx(abs(offset_deg),
                                                                                               abs=1e-6)
    else:
        with pytest.raises(PlanError) as e:
            one_edge(cap, analytical, start, goal, goal_heading=gh)
        assert e.value.code == "no_valid_path"


def test_goal_heading_changes_the_final_approach(cap, analytical):
    """On a sampled roadmap the final approach without a goal heading is ~0° (straight east); asking for 90°
    changes it to within 15° of 90°."""
    q = dict(start=(1.0, 3.0, 0.0), goal=(6.0, 3.0), samples=200, seed=1)
    m = flat(8.0, 6.0)
    free = plan(m, cap, analytical, PlanQuery(**q))
    assert abs(math.degrees(free.waypoints[-1][2])) < 30.0
    r = plan(m, cap, analytical, PlanQuery(**q, goal_heading=math.pi / 2))
    assert abs(math.degrees(float(wrap_angle(r.waypoints[-1][2] - math.pi / 2)))) <= GOAL_TOL_DEG + 1e-9
    assert r.objective_cost > free.objective_cost


# ---- exactness, the heuristic's direction, and work bounds -------------------------------------------------------
def ledge_case():
    """A 0.3 m ledge (x < 3.5 high, x >= 3.5 low) with a spec that steps down 0.5 m but climbs only 0.1 m: every
    edge across it is one-way (down), so the roadmap is directed and a heuristic computed on the wrong direction
    sees no way from the goal's side back up."""
    cap = CapabilitySpec(max_climb_up_m=0.1, max_climb_down_m=0.5, max_gap_m=0.3, max_hurdle_m=0.1,
                         gap_depth_m=0.6)
    m = MapCanvas(6.0, 4.0).rect(0.0, 3.5, -1.0, 9.0, 0.3).build("ledge")
    return m, cap


def test_one_way_ledge_down_is_planned_up_is_not(analytical):
    m, cap = ledge_case()
    q = dict(samples=60, seed=0)
    costs = {}
    for w in (0.0, 1.0):
        r = plan(m, cap, analytical, PlanQuery(start=(1.5, 2.0, 0.0), goal=(5.0, 2.0), heuristic_weight=w, **q))
        assert r.waypoints[-1][:2] == (5.0, 2.0)
        assert [m.height_at(x, y) > 0.15 for x, y, _ in r.waypoints].count(True) >= 1  # starts on the ledge
        costs[w] = r.objective_cost
    assert costs[1.0] == pytest.approx(costs[0.0], rel=1e-9)  # w = 1 is exact (the heuristic is a lower bound)
    with pytest.raises(PlanError) as e:
        plan(m, cap, analytical, PlanQuery(start=(5.0, 2.0, math.pi), goal=(1.5, 2.0), **q))
    assert e.value.code == "no_valid_path"


#: (map, start, goal, samples, seed) -> expansions measured at w = 1 (commit 1bae68d). A* ordered by the step cost
#: instead of g returns the same cost with 4-7x as many (1560 / 1982); the bound allows 30 % of slack.
EXPANSIONS = {
    "min_energy": (min_energy, 225),
    "min_time": (min_time, 440),
}


@pytest.mark.parametrize("name", sorted(EXPANSIONS))
def test_astar_is_exact_and_its_work_is_bounded(name, cap, analytical):
    make, measured = EXPANSIONS[name]
    m = make(cap)
    q = dict(start=(1.0, 5.0, 0.0), goal=(9.0, 5.0), samples=300, seed=0, objective="energy")
    dij = plan(m, cap, analytical, PlanQuery(**q, heuristic_weight=0.0))
    opt = plan(m, cap, analytical, PlanQuery(**q, heuristic_weight=1.0))
    assert opt.objective_cost == pytest.approx(dij.objective_cost, rel=1e-9)
    assert opt.objective_cost == pytest.approx(sum(opt.energy_j), rel=1e-6)  # the objective is the energy
    assert opt.stats["expansions"] <= math.ceil(1.3 * measured), opt.stats["expansions"]
    assert opt.stats["expansions"] * 5 < dij.stats["expansions"]  # the heuristic does prune


# ---- errors raised by plan() itself ------------------------------------------------------------------------------
def test_start_is_goal(cap, analytical):
    with pytest.raises(PlanError) as e:
        one_edge(cap, analytical, (2.0, 2.0, 0.3), (2.0, 2.0))
    assert e.value.code == "start_is_goal" and e.value.status == 422


class SlowModel:
    """The analytical model whose transition costs take 0.3 s per batch (a stand-in for a slow cost model)."""

    def __init__(self, inner) -> None:
        self.inner, self.calls = inner, 0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def transition_costs(self, *a, **kw):
        self.calls += 1
        time.sleep(0.3)
        return self.inner.transition_costs(*a, **kw)


def test_timeout_during_the_search(cap, analytical):
    """Node generation fits the 0.2 s budget; the search (whose first cost batch takes 0.3 s) does not: 504."""
    slow = SlowModel(analytical)
    t0 = time.perf_counter()
    with pytest.raises(PlanError) as e:
        plan(flat(6.0, 6.0), cap, slow, PlanQuery(start=(1.0, 1.0, 0.0), goal=(5.0, 5.0), samples=150,
                                                  time_budget_s=0.2))
    assert e.value.code == "timeout" and e.value.status == 504
    assert slow.calls >= 1  # the search had started
    assert time.perf_counter() - t0 < 3.0  # and was stopped, not run to the end at 0.3 s per batch
