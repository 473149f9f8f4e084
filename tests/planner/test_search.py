"""Heading-implicit A*: transition rules, optimality against Dijkstra and a brute-force reference, baseline."""

import heapq

import numpy as np
import pytest

from s3d_planner.core.planner import PlanError, PlanQuery, plan
from s3d_planner.core.roadmap import build_roadmap
from s3d_planner.core.sampling import sample_nodes
from s3d_planner.core.search import NoPath, astar, backward_dijkstra
from s3d_shared.geometry import to_local, wrap_angle
from s3d_shared.maps import MapCanvas, min_energy, min_time

from .bruteforce import MAX_TURN_RAD, in_patch  # thesis 3.3 and Fig 3.8 as literals, not the rulebook


def random_map(seed: int):
    rng = np.random.default_rng(seed)
    c = MapCanvas(5.0, 5.0)
    for _ in range(4):
        x, y = rng.uniform(1.0, 3.5, 2)
        c.rect(x, x + rng.uniform(0.3, 1.0), y, y + rng.uniform(0.3, 1.0), rng.choice([0.1, 0.15, 0.8, -1.0]))
    return c.build(f"r{seed}")


def check_transitions(res):
    wps = res.waypoints
    for i in range(1, len(wps)):
        (x0, y0, h0), (x1, y1, h1) = wps[i - 1], wps[i]
        d = np.hypot(x1 - x0, y1 - y0)
        assert 0.5 - 1e-9 <= d <= 2.5 + 1e-9
        assert abs(float(wrap_angle(h1 - h0))) <= MAX_TURN_RAD + 1e-9
        assert abs(float(wrap_angle(np.arctan2(y1 - y0, x1 - x0) - h1))) < 1e-9  # heading along the edge
        f, lft = to_local(x1, y1, x0, y0, h0)
        assert in_patch(f, lft)


@pytest.mark.parametrize("seed", range(6))
def test_astar_equals_dijkstra_and_weighted_within_bound(seed, cap, analytical):
    m = random_map(seed)
    q = dict(start=(0.4, 0.4, 0.3), goal=(4.6, 4.6), samples=120, seed=seed, objective="energy")
    dij = plan(m, cap, analytical, PlanQuery(**q, heuristic_weight=0.0))  # every seed's map is solvable
    opt = plan(m, cap, analytical, PlanQuery(**q, heuristic_weight=1.0))
    fast = plan(m, cap, analytical, PlanQuery(**q, heuristic_weight=2.0))
    assert opt.objective_cost == pytest.approx(dij.objective_cost, rel=1e-9)
    assert dij.objective_cost - 1e-9 <= fast.objective_cost <= 2.0 * dij.objective_cost + 1e-9
    assert opt.stats["expansions"] <= dij.stats["expansions"]
    for r in (dij, opt, fast):
        check_transitions(r)


def brute_force_cost(rm, start, start_heading, goal, cost_fn):
    """Dijkstra over explicitly enumerated transitions, written independently of the A* successor filter."""
    best = {("s",): 0.0}
    heap = [(0.0, ("s",))]
    while heap:
        g, st = heapq.heappop(heap)
        if g > best.get(st, np.inf):
            continue
        node, heading = (start, start_heading) if st == ("s",) else (rm.dst[st[0]], rm.heading[st[0]])
        if st != ("s",) and node == goal:
            return g
        for e in range(rm.n_edges):
            if rm.src[e] != node:
                continue
            delta = float(wrap_angle(rm.heading[e] - heading))
            x1, y1 = rm.xy[rm.dst[e]]
            f, lft = to_local(x1, y1, *rm.xy[node], heading)
            if abs(delta) > MAX_TURN_RAD or not in_patch(f, lft):
                continue
            ng = g + cost_fn(e, delta)
            if ng < best.get((e,), np.inf):
                best[(e,)] = ng
                heapq.heappush(heap, (ng, (e,)))
    return np.inf


@pytest.mark.parametrize("seed", range(4))
def test_astar_agrees_with_brute_force_on_tiny_graphs(seed, cap):
    m = random_map(seed + 10)
    xy, _ = sample_nodes(m, cap, 25, seed)
    xy = np.concatenate([xy, [[0.4, 0.4], [4.6, 4.6]]])
    start, goal = len(xy) - 2, len(xy) - 1
    rm = build_roadmap(m, xy, cap)
    w = np.random.default_rng(seed).uniform(1.0, 3.0, rm.n_edges)

    def cost_fn(e, delta):
        return w[e] * rm.length[e] + 0.7 * abs(delta)

    def evaluate(states, es, delta):
        return w[es] * rm.length[es] + 0.7 * np.abs(delta), np.ones(len(es), bool)

    ref = brute_force_cost(rm, start, 0.0, goal, cost_fn)
    h = backward_dijkstra(rm, goal, 1.0)  # w >= 1: a lower bound
    for weight, batch in ((0.0, 1), (1.0, 1), (1.0, 16), (0.0, 64)):
        if not np.isfinite(ref):
            with pytest.raises(NoPath):
                astar(rm, start, 0.0, goal, h, weight, evaluate, batch=batch)
            continue
        res = astar(rm, start, 0.0, goal, h, weight, evaluate, batch=batch, lb_per_m=1.0)
        assert res.total_cost == pytest.approx(ref, rel=1e-9)
        # the returned path really costs that: re-price its transitions with the reference cost function
        heading, node, total = 0.0, start, 0.0
        for e in res.states[1:]:
            assert rm.src[e] == node
            total += cost_fn(e, float(wrap_angle(rm.heading[e] - heading)))
            heading, node = rm.heading[e], rm.dst[e]
        assert node == goal and total == pytest.approx(ref, rel=1e-9)
        assert h[start] <= ref + 1e-9  # admissible


def test_baseline_roadmap_is_a_subgraph_and_never_better(cap, analytical):
    for m, start, goal in ((min_energy(cap), (1, 5, 0), (9, 5)), (min_time(cap), (1, 5, 0), (9, 5))):
        xy, _ = sample_nodes(m, cap, 400, 0)
        xy = np.concatenate([xy, [start[:2], goal]])
        s3d = build_roadmap(m, xy, cap)
        base = build_roadmap(m, xy, cap, baseline=True)
        assert set(zip(base.src.tolist(), base.dst.tolist())) <= set(zip(s3d.src.tolist(), s3d.dst.tolist()))
        assert base.n_edges < s3d.n_edges
        q = dict(start=start, goal=goal, samples=400, seed=0, objective="energy")
        a = plan(m, cap, analytical, PlanQuery(**q))
        b = plan(m, cap, analytical, PlanQuery(**q, planner="obstacle_avoidance"))
        assert a.objective_cost <= b.objective_cost + 1e-9


def test_min_energy_skilled_path_climbs_the_block(cap, analytical):
    m = min_energy(cap)
    q = dict(start=(1, 5, 0), goal=(9, 5), samples=600, seed=0, objective="energy")
    a = plan(m, cap, analytical, PlanQuery(**q))
    b = plan(m, cap, analytical, PlanQuery(**q, planner="obstacle_avoidance"))
    assert max(float(m.height_at(x, y)) for x, y, _ in a.waypoints) > 0.1  # a waypoint on top of the block
    assert min(y for _, y, _ in b.waypoints) < 2.0  # the baseline walks around the wall's end
    assert a.totals["energy_j"] < b.totals["energy_j"]


def test_objectives_threshold_and_goal_heading(cap, analytical, predicted):
    m = min_time(cap)
    base = dict(start=(1, 5, 0), goal=(9, 5), samples=400, seed=0)
    r = plan(m, cap, analytical, PlanQuery(**base, objective="success"))
    assert r.objective_cost == pytest.approx(-np.log(np.prod(r.success_p)), rel=1e-6)
    thr = plan(m, cap, analytical, PlanQuery(**base, objective="time", success_threshold=0.95))
    assert min(thr.success_p) >= 0.95
    gh = plan(m, cap, predicted, PlanQuery(**base, objective="energy", goal_heading=np.pi / 2))
    assert abs(float(wrap_angle(gh.waypoints[-1][2] - np.pi / 2))) <= np.deg2rad(15) + 1e-9
    check_transitions(gh)


def test_exact_and_quantised_patch_headings_agree_closely(cap, predicted):
    m = min_energy(cap)
    q = dict(start=(1, 5, 0), goal=(9, 5), samples=300, seed=0, objective="energy")
    exact = plan(m, cap, predicted, PlanQuery(**q, heading_bins=0))
    quant = plan(m, cap, predicted, PlanQuery(**q, heading_bins=32))
    assert abs(quant.objective_cost - exact.objective_cost) / exact.objective_cost < 0.05


@pytest.mark.parametrize("start,goal,code", [
    ((50, 5, 0), (9, 5), "start_outside_map"),
    ((1, 5, 0), (9, -1), "goal_outside_map"),
    ((5, 8, 0), (9, 5), "start_occupied"),   # on the 1 m wall
    ((1, 5, 0), (5, 3), "goal_occupied"),
])
def test_endpoint_errors(start, goal, code, cap, analytical):
    with pytest.raises(PlanError) as e:
        plan(min_energy(cap), cap, analytical, PlanQuery(start=start, goal=goal, samples=100))
    assert e.value.code == code


def test_goal_in_a_walled_pit_is_occupied(cap, analytical):
    """A 1.2 m courtyard inside 1 m walls: a pit (walls higher than the 0.2 m climb on every side within 1 m)."""
    m = MapCanvas(6, 6).rect(3.0, 5.0, 3.0, 5.0, 1.0).rect(3.4, 4.6, 3.4, 4.6, 0.0).build("box")
    with pytest.raises(PlanError) as e:
        plan(m, cap, analytical, PlanQuery(start=(1, 1, 0), goal=(4.0, 4.0), samples=200))
    assert e.value.code == "goal_occupied" and "pit" in e.value.detail


def test_enclosed_goal_has_no_valid_path(cap, analytical):
    """A 3 m courtyard inside 1 m walls: standable and no pit by the 1 m rule, but no way in."""
    m = MapCanvas(8, 8).rect(2.5, 7.5, 2.5, 7.5, 1.0).rect(3.0, 7.0, 3.0, 7.0, 0.0).build("box")
    with pytest.raises(PlanError) as e:
        plan(m, cap, analytical, PlanQuery(start=(1, 1, 0), goal=(5.0, 5.0), samples=300))
    assert e.value.code == "no_valid_path"
