"""Pareto plan sets (core/pareto.py): the label search against brute force on small graphs, the ε guarantee, the
spread subset, and the planner pipeline against single-objective A*."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from s3d_planner.core.pareto import (
    LabelLimit,
    Staircase,
    pareto_filter,
    pareto_search,
    plan_pareto,
    select_spread,
)
from s3d_planner.core.planner import PlanError, PlanQuery, plan
from s3d_planner.core.search import backward_dijkstra, goal_states
from s3d_shared.maps import MapCanvas

from .bruteforce import points, simple_plans, small_graph

LB = (50.0, 1.5, 0.0)  # J/m, s/m, 1/m: the synthetic costs' lower bounds per metre


class SyntheticCosts:
    """Cost vectors per (state, edge): lb · length plus a seeded random part (integers, so ties happen)."""

    def __init__(self, rm, seed: int, levels: int) -> None:
        self.rm, self.seed, self.levels = rm, seed, levels

    def vector(self, s: int, e: int) -> np.ndarray:
        r = np.random.default_rng([self.seed, s, e]).integers(0, self.levels, 3).astype(float)
        return np.asarray(LB) * self.rm.length[e] + r * np.array([40.0, 1.0, 0.3]) + np.array([0.0, 0.0, 0.01])

    def __call__(self, states, es, delta):
        return np.array([self.vector(int(s), int(e)) for s, e in zip(states, es)]).reshape(-1, 3), \
            np.ones(len(es), bool)


def brute_front(rm, start, start_heading, goal, costs: SyntheticCosts, goal_heading=None):
    """The Pareto filter of the cost vectors of every simple plan (``bruteforce.simple_plans``)."""
    arr = simple_plans(rm, start, start_heading, goal, costs.vector, 3, goal_heading)
    return arr[pareto_filter(arr)] if len(arr) else arr


def heuristics(rm, goal):
    return np.stack([backward_dijkstra(rm, goal, lb) for lb in LB], axis=1)


def as_set(a: np.ndarray) -> set[tuple[float, ...]]:
    return {tuple(np.round(r, 6)) for r in a}




@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pts=points, seed=st.integers(0, 10_000), levels=st.sampled_from([2, 5, 1000]),
       heading=st.floats(-3.1, 3.1), goal_heading=st.one_of(st.none(), st.floats(-3.1, 3.1)))
# found by hypothesis: the only plan passes the goal node facing away from the goal heading and comes back
@example(pts=[(1.0, 2.5), (3.0, 1.0), (3.0, 2.5), (1.5, 1.5)], seed=0, levels=2, heading=2.0, goal_heading=0.0)
def test_exact_front_equals_brute_force(pts, seed, levels, heading, goal_heading):
    rm, start, goal = small_graph(pts)
    costs = SyntheticCosts(rm, seed, levels)
    res = pareto_search(rm, start, heading, goal_states(rm, goal, goal_heading), heuristics(rm, goal), costs)
    ref = brute_front(rm, start, heading, goal, costs, goal_heading)
    assert as_set(res.costs) == as_set(ref)  # none of the brute-force front is missing, nothing else is returned
    assert len(res.costs) == len(ref)  # one plan per distinct non-dominated vector
    if len(res.costs):
        assert list(pareto_filter(res.costs)) == list(range(len(res.costs)))  # none returned is dominated
    for path, c in zip(res.paths, res.costs):  # each path really costs its vector, ends at the goal
        total = sum((costs.vector(s, e) for s, e in zip([rm.n_edges] + path[1:-1], path[1:])), np.zeros(3))
        assert np.allclose(total, c)
        assert rm.dst[path[-1]] == goal


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pts=points, seed=st.integers(0, 10_000), eps=st.sampled_from([0.01, 0.1, 0.5]))
def test_epsilon_front_covers_the_exact_front(pts, seed, eps):
    rm, start, goal = small_graph(pts)
    costs = SyntheticCosts(rm, seed, 1000)
    res = pareto_search(rm, start, 0.0, goal_states(rm, goal), heuristics(rm, goal), costs, epsilon=eps)
    ref = brute_front(rm, start, 0.0, goal, costs)
    assert len(res.costs) <= len(ref)
    if len(res.costs):
        assert list(pareto_filter(res.costs)) == list(range(len(res.costs)))
    for p in ref:  # every exact front member is ε-dominated by a returned plan
        assert any(c[0] <= (1 + eps) * p[0] + 1e-9 and c[1] <= (1 + eps) * p[1] + 1e-9 and c[2] <= p[2] + eps + 1e-9
                   for c in res.costs)


def test_seeded_graphs_have_real_fronts():
    """The hypothesis graphs are not all trivial: 12 seeded ones hold fronts of several plans, all exact."""
    rng = np.random.default_rng(0)
    sizes = []
    for seed in range(12):
        pts = [tuple(p) for p in np.c_[rng.uniform(0.8, 3.2, 6), rng.uniform(1.0, 3.0, 6)]]
        rm, start, goal = small_graph(pts)
        costs = SyntheticCosts(rm, seed, 1000)
        res = pareto_search(rm, start, 0.0, goal_states(rm, goal), heuristics(rm, goal), costs)
        assert as_set(res.costs) == as_set(brute_front(rm, start, 0.0, goal, costs))
        sizes.append(len(res.costs))
    assert max(sizes) >= 5 and sum(sizes) >= 30, sizes


def test_search_timeout():
    rng = np.random.default_rng(1)
    rm, start, goal = small_graph([tuple(p) for p in np.c_[rng.uniform(0.8, 3.2, 6), rng.uniform(1.0, 3.0, 6)]])
    from s3d_planner.core.search import SearchTimeout

    with pytest.raises(SearchTimeout):
        pareto_search(rm, start, 0.0, goal_states(rm, goal), np.zeros((rm.n_nodes, 3)), SyntheticCosts(rm, 0, 9),
                      deadline=0.0)
    with pytest.raises(LabelLimit):
        pareto_search(rm, start, 0.0, goal_states(rm, goal), np.zeros((rm.n_nodes, 3)), SyntheticCosts(rm, 0, 9),
                      max_labels=0)


def test_label_limit_is_front_too_large(cap, analytical, monkeypatch):
    import s3d_planner.core.pareto as pareto

    monkeypatch.setattr(pareto, "MAX_LABELS", 0)
    with pytest.raises(PlanError) as e:
        plan_pareto(_map(), cap, analytical, PlanQuery(start=(0.5, 2.5, 0.0), goal=(4.5, 2.5), samples=120))
    assert e.value.code == "front_too_large" and e.value.status == 422


def test_staircase():
    s = Staircase()
    assert not s.dominates(1.0, 1.0)
    s.add(2.0, 2.0)
    s.add(1.0, 3.0)
    s.add(3.0, 1.0)
    assert s.dominates(2.0, 2.0) and s.dominates(5.0, 1.0) and not s.dominates(1.5, 2.5)
    s.add(0.5, 0.5)  # dominates everything
    assert s.a == [0.5] and s.b == [0.5]


@settings(max_examples=50, deadline=None)
@given(n=st.integers(1, 40), k=st.integers(3, 12), seed=st.integers(0, 1000))
def test_select_spread_keeps_the_extremes(n, k, seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 1, (n, 3))
    front = pts[pareto_filter(pts)]
    idx = select_spread(front, k)
    assert len(idx) == min(k, len(front)) and len(set(idx.tolist())) == len(idx)
    assert list(idx) == sorted(idx)
    for j in range(3):
        assert int(np.argmin(front[:, j])) in idx


def test_pareto_filter_drops_duplicates_and_dominated():
    a = np.array([[1, 2, 3], [1, 2, 3], [2, 2, 3], [0, 5, 5]], float)
    assert pareto_filter(a).tolist() == [0, 3]


def _map():
    c = MapCanvas(5.0, 5.0).rect(2.0, 2.6, 0.0, 3.6, 0.12).rect(2.0, 2.6, 3.6, 5.0, 0.9)
    return c.build("wall_block")


@pytest.mark.parametrize("model", ["analytical", "predicted"])
def test_front_extremes_are_the_single_objective_optima(model, cap, request):
    m = request.getfixturevalue(model)
    terrain = _map()
    # a generous budget: under `make mutate` this may be the first test of a fresh copy (numba compiles there)
    q = dict(start=(0.5, 2.5, 0.0), goal=(4.5, 2.5), samples=120, seed=1, heading_bins=0, time_budget_s=600.0)
    res = plan_pareto(terrain, cap, m, PlanQuery(**q), max_plans=50)
    totals = np.array([[p.totals["energy_j"], p.totals["time_s"], -np.log(p.totals["success_p"])]
                       for p in res.plans])
    assert res.front_size == len(res.plans) >= 1
    assert list(pareto_filter(totals)) == list(range(len(totals)))
    assert np.all(np.diff(totals[:, 0]) >= -1e-6)  # sorted by energy
    for j, obj in enumerate(["energy", "time", "success"]):
        best = plan(terrain, cap, m, PlanQuery(**q, objective=obj))
        assert totals[:, j].min() == pytest.approx(best.objective_cost, rel=1e-5, abs=1e-6)
    assert res.stats["front_size"] == res.front_size and res.stats["labels"] >= res.stats["expansions"]
    small = plan_pareto(terrain, cap, m, PlanQuery(**q), max_plans=3)
    assert len(small.plans) == min(3, res.front_size) and small.front_size == res.front_size


def test_errors(cap, analytical):
    walled = MapCanvas(5.0, 5.0).rect(2.0, 2.6, 0.0, 5.0, 1.5).build("walled")
    with pytest.raises(PlanError) as e:
        plan_pareto(walled, cap, analytical, PlanQuery(start=(0.5, 2.5, 0.0), goal=(4.5, 2.5), samples=60))
    assert e.value.code == "no_valid_path"
    with pytest.raises(PlanError) as e:
        plan_pareto(_map(), cap, analytical, PlanQuery(start=(0.5, 2.5, 0.0), goal=(4.5, 2.5), samples=120,
                                                       time_budget_s=1e-6))
    assert e.value.code == "timeout" and e.value.status == 504
    with pytest.raises(PlanError) as e:  # a success threshold nothing meets
        plan_pareto(_map(), cap, analytical, PlanQuery(start=(0.5, 2.5, 0.0), goal=(4.5, 2.5), samples=120,
                                                       success_threshold=1.0))
    assert e.value.code == "no_valid_path"


def test_plot_front_writes_a_png(cap, analytical, tmp_path):
    from s3d_planner.plot import plot_front

    res = plan_pareto(_map(), cap, analytical, PlanQuery(start=(0.5, 2.5, 0.0), goal=(4.5, 2.5), samples=120,
                                                         seed=1), max_plans=5)
    out = plot_front(_map(), [(p.waypoints, p.totals) for p in res.plans], tmp_path / "front.png", "front")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
