"""Chance-constrained search (core/chance.py): against every simple path of small random graphs, and the
planner-level contract of ``min_success``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from s3d_planner.core.chance import ChanceInfeasible, LabelLimit, budget_of, constrained_search
from s3d_planner.core.planner import PlanError, PlanQuery, plan
from s3d_planner.core.search import backward_dijkstra, goal_states
from s3d_shared.maps import BUILTIN_TASKS

from .bruteforce import points, simple_plans, small_graph

LB_OBJ, LB_RISK = 50.0, 0.05  # the synthetic costs' lower bounds per metre


class Synthetic:
    """(objective, −log p) per (state, edge): lb · length plus a seeded random part (integers: ties happen); some
    transitions are forbidden (keep False) when ``drop`` > 0."""

    def __init__(self, rm, seed: int, levels: int, drop: float = 0.0) -> None:
        self.rm, self.seed, self.levels, self.drop = rm, seed, levels, drop

    def vector(self, s: int, e: int) -> tuple[np.ndarray, bool]:
        rng = np.random.default_rng([self.seed, s, e])
        r = rng.integers(0, self.levels, 2).astype(float)
        c = np.array([LB_OBJ, LB_RISK]) * self.rm.length[e] + r * np.array([40.0, 0.3]) + np.array([0.0, 0.01])
        return c, bool(rng.random() >= self.drop)

    def __call__(self, states, es, delta):
        out = [self.vector(int(s), int(e)) for s, e in zip(states, es)]
        return (np.array([c for c, _ in out]).reshape(-1, 2), np.array([k for _, k in out], bool))


def all_paths(rm, start, heading, goal, costs: Synthetic, goal_heading=None):
    """(objective, −log p) of every simple plan (``bruteforce.simple_plans``), forbidden transitions left out."""
    def step(s, e):
        c, keep = costs.vector(s, e)
        return c if keep else None

    return simple_plans(rm, start, heading, goal, step, 2, goal_heading)




@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pts=points, seed=st.integers(0, 10_000), levels=st.sampled_from([2, 5, 1000]), heading=st.floats(-3.1, 3.1),
       goal_heading=st.one_of(st.none(), st.floats(-3.1, 3.1)), frac=st.floats(-0.2, 1.2),
       risk_bound=st.booleans(), drop=st.sampled_from([0.0, 0.2]))
def test_constrained_optimum_equals_brute_force(pts, seed, levels, heading, goal_heading, frac, risk_bound, drop):
    rm, start, goal = small_graph(pts)
    costs = Synthetic(rm, seed, levels, drop)
    ref = all_paths(rm, start, heading, goal, costs, goal_heading)
    if len(ref):  # a budget between the least and the largest −log p of any plan (or outside that range)
        lo, hi = ref[:, 1].min(), ref[:, 1].max()
        budget = lo + frac * (hi - lo)
    else:
        budget = 1.0
    h_obj = backward_dijkstra(rm, goal, LB_OBJ)
    h_risk = backward_dijkstra(rm, goal, LB_RISK) if risk_bound else None
    res = constrained_search(rm, start, heading, goal_states(rm, goal, goal_heading), h_obj, h_risk, costs, budget)
    feasible = ref[ref[:, 1] <= budget] if len(ref) else ref
    if not len(feasible):
        assert res is None
        return
    assert res is not None
    assert math.isclose(res.cost, feasible[:, 0].min(), rel_tol=1e-12, abs_tol=1e-9)  # the constrained optimum
    assert res.risk <= budget
    # the path really costs what it says, follows the rules and ends at the goal
    total = sum((costs.vector(s, e)[0] for s, e in zip([rm.n_edges] + res.states[1:-1], res.states[1:])),
                np.zeros(2))
    assert np.allclose(total, [res.cost, res.risk])
    assert rm.dst[res.states[-1]] == goal
    assert len(set(res.states)) == len(res.states)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pts=points, seed=st.integers(0, 10_000), frac=st.floats(0.0, 1.0), weight=st.sampled_from([0.0, 1.5, 3.0]))
def test_weighted_search_is_bounded_suboptimal(pts, seed, frac, weight):
    """weight 0 (Dijkstra) is exact; weight w > 1 costs at most w × the constrained optimum."""
    rm, start, goal = small_graph(pts)
    costs = Synthetic(rm, seed, 1000)
    ref = all_paths(rm, start, 0.0, goal, costs)
    if not len(ref):
        return
    budget = ref[:, 1].min() + frac * (ref[:, 1].max() - ref[:, 1].min())
    best = ref[ref[:, 1] <= budget][:, 0].min()
    res = constrained_search(rm, start, 0.0, goal_states(rm, goal), backward_dijkstra(rm, goal, LB_OBJ), None,
                             costs, budget, weight=weight)
    assert res is not None and res.risk <= budget
    assert res.cost <= max(weight, 1.0) * best + 1e-9
    if weight == 0.0:
        assert math.isclose(res.cost, best, rel_tol=1e-12)


def test_seeded_graphs_bind():
    """The random graphs are not trivial: on seeded ones the constraint often changes the answer."""
    rng = np.random.default_rng(1)
    changed = 0
    for i in range(15):
        rm, start, goal = small_graph([tuple(p) for p in rng.uniform([0.8, 1.0], [3.2, 3.0], (6, 2))])
        costs = Synthetic(rm, i, 1000)
        ref = all_paths(rm, start, 0.0, goal, costs)
        if len(ref) < 3:
            continue
        free = constrained_search(rm, start, 0.0, goal_states(rm, goal), backward_dijkstra(rm, goal, LB_OBJ), None,
                                  costs, math.inf)
        budget = 0.5 * (free.risk + ref[:, 1].min())  # below the unconstrained optimum's −log p, above the least
        tight = constrained_search(rm, start, 0.0, goal_states(rm, goal), backward_dijkstra(rm, goal, LB_OBJ), None,
                                   costs, budget)
        assert math.isclose(free.cost, ref[:, 0].min())
        assert math.isclose(tight.cost, ref[ref[:, 1] <= budget][:, 0].min())
        changed += tight.cost > free.cost
    assert changed >= 5


def test_label_limit():
    rm, start, goal = small_graph([(1.0, 2.5), (2.0, 2.0), (3.0, 1.5), (2.0, 1.2), (1.5, 1.8), (2.6, 2.6)])
    with pytest.raises(LabelLimit):
        constrained_search(rm, start, 0.0, goal_states(rm, goal), np.zeros(rm.n_nodes), None,
                           Synthetic(rm, 0, 1000), math.inf, max_labels=0)


def test_budget_of():
    assert budget_of(0.0) == math.inf
    assert budget_of(0.9) < -math.log(0.9) and budget_of(0.9) > -math.log(0.9) - 1e-6


# ---- the planner: min_success on a built-in map ------------------------------------------------------------------
def query(**kw) -> PlanQuery:
    s, g = BUILTIN_TASKS["min_energy"]
    return PlanQuery(start=s, goal=g, samples=kw.pop("samples", 300), seed=kw.pop("seed", 0), **kw)


def prod(res) -> float:
    return float(np.prod(res.success_p))


@pytest.mark.parametrize("objective", ["energy", "time"])
def test_min_success_zero_is_the_plain_plan(min_energy, cap, predicted, objective):
    plain = plan(min_energy, cap, predicted, query(objective=objective))
    zero = plan(min_energy, cap, predicted, query(objective=objective, min_success=0.0))
    assert zero.waypoints == plain.waypoints
    assert zero.objective_cost == plain.objective_cost
    assert zero.stats["chance"] == {"min_success": 0.0, "binding": False, "steps": ["plan"],
                                    "predicted_success": pytest.approx(prod(plain)), "best_success": None}


def test_tight_min_success_meets_it(min_energy, cap, analytical):
    """A min_success between the plain plan's and the most likely plan's success: the returned plan meets it, costs
    at least the plain plan and at most the most likely plan (the analytical model: over the block is likelier to
    fail than round the wall)."""
    plain = plan(min_energy, cap, analytical, query(objective="energy"))
    likely = plan(min_energy, cap, analytical, query(objective="success"))
    p0, p1 = prod(plain), prod(likely)
    assert p1 > p0 + 0.01, "the test map must bind the constraint"
    target = p0 + 0.6 * (p1 - p0)
    res = plan(min_energy, cap, analytical, query(objective="energy", min_success=target))
    assert prod(res) >= target
    assert res.stats["chance"]["binding"] is True
    assert plain.objective_cost - 1e-6 <= res.objective_cost
    assert res.objective_cost <= float(np.sum(likely.energy_j)) + 1e-6
    assert math.isclose(res.objective_cost, float(np.sum(res.energy_j)), rel_tol=1e-9)
    # w = 2: bounded suboptimal, still feasible
    fast = plan(min_energy, cap, analytical, query(objective="energy", min_success=target, heuristic_weight=2.0))
    assert prod(fast) >= target and fast.objective_cost <= 2.0 * res.objective_cost + 1e-6


def test_impossible_min_success_states_the_best(min_energy, cap, predicted):
    likely = plan(min_energy, cap, predicted, query(objective="success"))
    best = prod(likely)
    ms = min(1.0, best * 1.5 + 0.01)
    for objective in ("energy", "success"):
        with pytest.raises(ChanceInfeasible) as ei:
            plan(min_energy, cap, predicted, query(objective=objective, min_success=ms))
        assert ei.value.code == "no_valid_path"
        assert ei.value.extra["best_success"] == pytest.approx(best, rel=1e-6)
        assert ei.value.extra["min_success"] == ms
        assert f"{best:.4g}" in ei.value.detail


def test_min_success_one_is_impossible(min_energy, cap, analytical):
    with pytest.raises(PlanError) as ei:
        plan(min_energy, cap, analytical, query(objective="time", min_success=1.0))
    assert ei.value.code == "no_valid_path"


def test_learned_costs_min_success(min_energy, cap, predicted):
    """The same through the learned model's patch contexts (CostEvaluator): the plan meets a binding target."""
    plain = plan(min_energy, cap, predicted, query(objective="time"))
    likely = plan(min_energy, cap, predicted, query(objective="success"))
    p0, p1 = prod(plain), prod(likely)
    assert p1 > p0
    target = 0.5 * (p0 + p1)
    res = plan(min_energy, cap, predicted, query(objective="time", min_success=target))
    assert prod(res) >= target and res.stats["chance"]["binding"] is True
    assert res.objective_cost >= plain.objective_cost - 1e-9


def test_min_success_applies_to_the_plan_calibration(min_energy, cap, analytical):
    """With ``success_map`` (a, b) min_success constrains σ(a + b·logit Π p): the plan is the one a raw target at the
    inverted Π p threshold gives, and the stated successes (the plan's, the best achievable) are mapped ones."""
    from s3d_shared.costs.calibration import PlanCalibration

    smap = (-0.5, 0.8)
    pc = PlanCalibration((), product_map=smap)
    plain = plan(min_energy, cap, analytical, query(objective="energy"))
    likely = plan(min_energy, cap, analytical, query(objective="success"))
    p0, p1 = prod(plain), prod(likely)
    raw_target = p0 + 0.6 * (p1 - p0)
    ms = pc.success_of_product(raw_target)
    assert ms < raw_target  # this map is stricter: a raw min_success of ms would not bind the same way
    res = plan(min_energy, cap, analytical, query(objective="energy", min_success=ms, success_map=smap))
    ref = plan(min_energy, cap, analytical, query(objective="energy", min_success=raw_target))
    assert res.waypoints == ref.waypoints and res.stats["chance"]["binding"] is True
    ch = res.stats["chance"]
    assert ch["edge_product"] == pytest.approx(prod(res)) and ch["success_map"] == list(smap)
    assert ch["predicted_success"] == pytest.approx(pc.success_of_product(prod(res))) and ch["predicted_success"] >= ms
    too_much = pc.success_of_product(p1) + 0.01
    with pytest.raises(ChanceInfeasible) as ei:
        plan(min_energy, cap, analytical, query(objective="energy", min_success=too_much, success_map=smap))
    assert ei.value.extra["best_success"] == pytest.approx(pc.success_of_product(p1), rel=1e-6)
