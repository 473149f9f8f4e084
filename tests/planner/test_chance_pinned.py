"""chance.py pinned with literal expectations (issue 18): the constrained search on a hand-drawn roadmap whose
only two plans are known (a cheap risky route and a dear safe one), at budgets on either side of and exactly at
each plan's −log p, with the objective's upper bound, the −log p bound ``h_risk``, forbidden transitions, the
``check()`` cadence, the label limit, the open-list view and the successor cache; ``model_costs``' threshold; and
``plan_chance``'s validation, report and errors."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from s3d_planner.core import chance
from s3d_planner.core.cache import MapCache
from s3d_planner.core.chance import (
    ChanceInfeasible,
    LabelLimit,
    NoFeasible,
    budget_of,
    chance_search,
    constrained_search,
    infeasible,
    model_costs,
    neg_log_success,
    plan_chance,
)
from s3d_planner.core.pareto import EVAL_BATCH
from s3d_planner.core.planner import PlanError, PlanQuery, PlanResult, plan
from s3d_planner.core.roadmap import build_roadmap
from s3d_planner.core.search import goal_states
from s3d_shared.capability import PROVISIONAL
from s3d_shared.maps import MapCanvas
from tests.planner.test_chance import query

# ---- a hand-drawn roadmap ----------------------------------------------------------------------------------------
#: P (2, 2) on the straight line from the start S (0.4, 2) to the goal G (3.6, 2), Q (2, 2.5) beside it. The turn
#: limit (120°) and the patch (Fig 3.8) allow exactly two plans from S facing +x: S→P→G and S→Q→G (every detour
#: through the other of P, Q ends with G outside the patch, 1.6 m to the side; every plan back through S turns
#: back); the brute force below confirms it.
P, Q, S, G = 0, 1, 2, 3
RM = build_roadmap(MapCanvas(4.0, 4.0).build("flat4"), np.array([(2.0, 2.0), (2.0, 2.5), (0.4, 2.0), (3.6, 2.0)]),
                   PROVISIONAL)
#: (objective, −log p) by (from node, to node), binary fractions so the sums are exact: via P 4 + 6 = 10 with −log p
#: 0.25 + 0.75 = 1, via Q 9 + 11 = 20 with 0.0625 + 0.125 = 0.1875; every other edge 100 and 5.
COST = {(S, P): (4.0, 0.25), (P, G): (6.0, 0.75), (S, Q): (9.0, 0.0625), (Q, G): (11.0, 0.125), (P, Q): (1.0, 0.0),
        (Q, P): (1.0, 0.0)}
GOAL_OK = goal_states(RM, G, None)
H0 = np.zeros(RM.n_nodes)


def edge(a: int, b: int) -> int:
    return int(np.flatnonzero((RM.src == a) & (RM.dst == b))[0])


VIA_P = [-1, edge(S, P), edge(P, G)]
VIA_Q = [-1, edge(S, Q), edge(Q, G)]


class Costs:
    """The ``COST`` table as an ``Evaluator2``; ``forbid``: (from, to) pairs kept False. Records each call's states."""

    def __init__(self, forbid: tuple[tuple[int, int], ...] = ()) -> None:
        self.forbid, self.calls = set(forbid), []

    def __call__(self, states, es, delta):
        self.calls.append(np.asarray(states).tolist())
        pairs = [(int(RM.src[e]), int(RM.dst[e])) for e in es]
        return (np.array([COST.get(p, (100.0, 5.0)) for p in pairs], float).reshape(-1, 2),
                np.array([p not in self.forbid for p in pairs], bool))


def search(budget: float, costs: Costs | None = None, **kw):
    return constrained_search(RM, S, 0.0, GOAL_OK, kw.pop("h_obj", H0), kw.pop("h_risk", None), costs or Costs(),
                              budget, **kw)


def test_the_hand_drawn_roadmap_has_exactly_the_two_plans():
    from .bruteforce import simple_plans

    def step(s, e):
        return np.array(COST.get((int(RM.src[e]), int(RM.dst[e])), (100.0, 5.0)))

    plans = simple_plans(RM, S, 0.0, G, step, 2)
    assert sorted(map(tuple, plans.tolist())) == [(10.0, 1.0), (20.0, 0.1875)]


@pytest.mark.parametrize("budget, states, cost, risk", [
    (math.inf, VIA_P, 10.0, 1.0),
    (1.0, VIA_P, 10.0, 1.0),          # exactly the risky plan's −log p: within the budget
    (0.999, VIA_Q, 20.0, 0.1875),
    (0.1875, VIA_Q, 20.0, 0.1875),    # exactly the safe plan's
])
def test_the_least_objective_plan_within_the_budget(budget, states, cost, risk):
    res = search(budget)
    assert res.states == states
    assert res.cost == cost and res.risk == risk
    steps = [[4.0, 0.25], [6.0, 0.75]] if states == VIA_P else [[9.0, 0.0625], [11.0, 0.125]]
    assert res.steps.tolist() == steps  # (objective, −log p) per transition, in order
    assert res.stats.expansions >= 1 and res.stats.labels >= 3 and res.stats.transitions >= 2


def test_no_plan_below_the_safest_plans_risk_or_the_objectives_upper_bound():
    assert search(0.18) is None
    assert search(0.5, upper=20.0).states == VIA_Q  # f = 20 is not above the upper bound 20
    assert search(0.5, upper=19.99) is None
    assert search(math.inf, upper=10.0).states == VIA_P
    assert search(math.inf, h_obj=np.full(RM.n_nodes, np.inf)) is None  # the goal unreachable by h


def test_the_risk_bound_prunes_labels_that_cannot_meet_the_budget():
    h = np.zeros(RM.n_nodes)
    h[Q] = 0.4375  # at Q: 0.0625 paid + 0.4375 still to pay = 0.5, exactly the budget: kept
    assert search(0.5, h_risk=h).states == VIA_Q
    h[Q] = 0.45  # 0.5125: pruned, and the risky route is over the budget anyway
    assert search(0.5, h_risk=h) is None
    h = np.zeros(RM.n_nodes)
    h[S] = 0.6  # the start itself cannot meet 0.5
    assert search(0.5, h_risk=h) is None
    h[S] = 0.5
    assert search(0.5, h_risk=h).states == VIA_Q


def test_forbidden_transitions_are_never_taken():
    assert search(math.inf, Costs(forbid=((P, G),))).states == VIA_Q
    assert search(math.inf, Costs(forbid=((P, G), (Q, G)))) is None


@pytest.mark.parametrize("weight", [0.0, 2.0])
def test_the_weight_keeps_the_answer_when_h_is_zero(weight):
    assert search(0.5, weight=weight).states == VIA_Q
    assert search(math.inf, weight=weight).states == VIA_P


def test_a_heuristic_times_the_weight_orders_the_labels():
    """h = 17 at P (over-estimating its 6 still to pay) and 0 elsewhere: with weight 1 the search pops Q's goal
    label (f = 20) before P's (4 + 17) and returns Q's route; weight 0 ignores h."""
    h = np.zeros(RM.n_nodes)
    h[P] = 17.0
    assert search(math.inf, h_obj=h).states == VIA_Q
    assert search(math.inf, h_obj=h, weight=0.0).states == VIA_P
    h[P] = 7.0  # f = 11 < 20 at weight 1, 18 < 20 at weight 2, 25 > 20 at weight 3
    assert search(math.inf, h_obj=h, weight=2.0).states == VIA_P
    assert search(math.inf, h_obj=h, weight=3.0).states == VIA_Q
    h[P] = 9.0  # 13 at weight 1, 22 at weight 2
    assert search(math.inf, h_obj=h).states == VIA_P
    assert search(math.inf, h_obj=h, weight=2.0).states == VIA_Q


def test_a_successor_over_the_bound_skips_only_itself():
    """S's successors in edge order: S→P first. Pruning it (f above the upper bound, or h = inf) must still
    consider S→Q."""
    h = np.zeros(RM.n_nodes)
    h[P] = 100.0
    assert search(math.inf, h_obj=h, upper=30.0).states == VIA_Q
    h[P] = np.inf
    assert search(math.inf, h_obj=h).states == VIA_Q
    assert search(0.5).states == VIA_Q  # S→P's 0.25 + P→G's 0.75 over the budget, S→Q's route within it


def test_check_is_called_on_the_first_expansion_and_every_64th_after_it():
    calls = []
    res = search(math.inf, check=lambda: calls.append(1))
    assert res.stats.expansions < 64 and len(calls) == 1

    class Stop(Exception):
        pass

    def stop():
        raise Stop

    costs = Costs()
    with pytest.raises(Stop):
        search(math.inf, costs, check=stop)
    assert costs.calls == []  # checked before the first expansion costs anything
    # a 6 x 6 grid of nodes 0.6 m apart: many more than 64 expansions
    xy = np.array([(0.4 + 0.6 * i, 0.4 + 0.6 * j) for i in range(6) for j in range(6)])
    rm = build_roadmap(MapCanvas(4.0, 4.0).build("flat4"), xy, PROVISIONAL)
    calls = []

    def ones(states, es, delta):
        return np.stack([rm.length[es], np.full(len(es), 0.01)], 1), np.ones(len(es), bool)

    res = constrained_search(rm, 0, 3.0, goal_states(rm, 35, None), np.zeros(rm.n_nodes), None, ones, math.inf,
                             check=lambda: calls.append(1))
    assert res is not None and res.stats.expansions > 128  # (450 here: 8 checks, where every 65th would be 7)
    assert len(calls) == (res.stats.expansions - 1) // 64 + 1  # on expansions 1, 65, 129, ...


def test_the_label_limit_is_checked_with_the_deadline():
    assert search(math.inf, max_labels=1).states == VIA_P  # 1 label (the start's) when first checked: not past it
    with pytest.raises(LabelLimit):
        search(math.inf, max_labels=0)


def test_the_open_list_view_and_each_states_successors_costed_once():
    seen = []

    def on_open(view):
        states, f = view()
        seen.append((states.tolist(), f.tolist(), states.dtype, f.dtype))

    h = np.full(RM.n_nodes, 3.0)
    costs = Costs()
    succ = [None] * (RM.n_edges + 1)
    res = search(math.inf, costs, h_obj=h, on_open=on_open, succ=succ)
    assert res.states == VIA_P
    assert seen == [([RM.n_edges], [3.0], np.int64, np.float64)]  # the start label, f = h(S)
    per_call = [sorted(set(call)) for call in costs.calls]  # (a call's states: one per transition)
    flat = [s for call in per_call for s in call]
    assert len(flat) == len(set(flat)) >= 3  # every state's transitions are costed in one call only
    again = Costs()
    assert search(math.inf, again, succ=succ).states == VIA_P
    assert again.calls == []  # the shared successor cache answered


# ---- model_costs -------------------------------------------------------------------------------------------------


class FakeEvaluator:
    def __init__(self, out: str, p) -> None:
        self.out, self.p = out, np.asarray(p, float)

    def outputs(self, states, es, delta):
        return {"success_p": self.p, "energy_j": 10.0 * np.arange(1, len(self.p) + 1)}


def test_model_costs_are_the_objective_and_minus_log_p_kept_by_the_threshold():
    ev = model_costs(FakeEvaluator("energy_j", [0.5, 0.4, 1.0, 0.0]), 0.5)
    c, keep = ev(np.zeros(4, np.int64), np.arange(4), np.zeros(4))
    assert keep.tolist() == [True, False, True, False]  # p ≥ 0.5
    assert c[:, 0].tolist() == [10.0, 20.0, 30.0, 40.0]
    assert c[:3, 1] == pytest.approx([math.log(2.0), -math.log(0.4), 0.0])
    assert c[3, 1] == pytest.approx(-math.log(1e-300))  # p = 0: clipped, finite
    c, keep = model_costs(FakeEvaluator("success_p", [0.5, 0.25]), None)(np.zeros(2), np.arange(2), np.zeros(2))
    assert keep.tolist() == [True, True]
    assert c.tolist() == [[pytest.approx(math.log(2.0))] * 2, [pytest.approx(math.log(4.0))] * 2]


def test_budget_and_report_helpers():
    assert budget_of(1.0) == -chance.BUDGET_SLACK
    assert budget_of(math.exp(-2.0)) == pytest.approx(2.0 - 1e-9, abs=1e-15)
    assert budget_of(-0.5) == math.inf
    r = PlanResult(waypoints=[], energy_j=[], time_s=[], success_p=[0.5, 0.25], objective_cost=0.0)
    assert neg_log_success(r) == pytest.approx(math.log(8.0))


# ---- plan_chance -------------------------------------------------------------------------------------------------



def test_min_success_0_and_1_are_valid(min_energy, cap, analytical):
    assert plan(min_energy, cap, analytical, query(min_success=0.0)).stats["chance"]["binding"] is False
    with pytest.raises(ChanceInfeasible):  # valid, and impossible
        plan(min_energy, cap, analytical, query(min_success=1.0))


@pytest.mark.parametrize("ms", [-0.1, 1.5, math.nan])
def test_min_success_outside_0_1_is_a_validation_error(min_energy, cap, analytical, ms):
    with pytest.raises(PlanError) as e:
        plan(min_energy, cap, analytical, query(min_success=ms))
    assert (e.value.code, e.value.status) == ("validation_error", 422)
    assert e.value.detail == f"min_success must lie in [0, 1], got {ms!r}"


def test_a_binding_min_success_reports_its_steps_and_counts(min_energy, cap, analytical):
    plain = plan(min_energy, cap, analytical, query(objective="energy"))
    likely = plan(min_energy, cap, analytical, query(objective="success"))
    p0, p1 = float(np.prod(plain.success_p)), float(np.prod(likely.success_p))
    target = 0.5 * (p0 + p1)
    res = plan(min_energy, cap, analytical, query(objective="energy", min_success=target, heuristic_weight=2.0))
    c = res.stats["chance"]
    assert set(c) == {"min_success", "binding", "steps", "predicted_success", "best_success", "labels",
                      "expansions", "weight"}
    assert c["min_success"] == target and c["binding"] is True and c["steps"] == ["plan", "constrained"]
    assert c["predicted_success"] == pytest.approx(float(np.prod(res.success_p))) and c["predicted_success"] >= target
    assert c["best_success"] is None and c["weight"] == 2.0
    assert c["labels"] >= c["expansions"] >= 1
    assert res.stats["total_s"] >= res.stats["search_s"]
    # the success threshold is passed on: none of the plan's edges below it
    thr = min(res.success_p) + 1e-6
    res2 = plan(min_energy, cap, analytical, query(objective="energy", min_success=target, success_threshold=thr))
    assert min(res2.success_p) >= thr and float(np.prod(res2.success_p)) >= target


def test_the_infeasible_answer_names_the_most_likely_plan(min_energy, cap, analytical):
    likely = plan(min_energy, cap, analytical, query(objective="success"))
    best = float(np.prod(likely.success_p))
    ms = min(1.0, best + 0.5 * (1.0 - best))
    want = (f"no plan is predicted to succeed with min_success {ms:g}: the most likely plan "
            f"({len(likely.success_p)} edges) is predicted to succeed with p = {best:.4g}")
    for objective in ("energy", "success"):
        with pytest.raises(ChanceInfeasible) as e:
            plan(min_energy, cap, analytical, query(objective=objective, min_success=ms))
        assert (e.value.code, e.value.status) == ("no_valid_path", 422)
        assert e.value.detail == want
        assert e.value.extra == {"best_success": pytest.approx(best, rel=1e-9), "min_success": ms}


def test_a_feasible_success_objective_is_the_plain_plan(min_energy, cap, analytical):
    likely = plan(min_energy, cap, analytical, query(objective="success"))
    res = plan(min_energy, cap, analytical, query(objective="success", min_success=0.5 * np.prod(likely.success_p)))
    assert res.waypoints == likely.waypoints
    assert res.stats["chance"]["steps"] == ["plan"] and res.stats["chance"]["binding"] is False


def test_infeasible_without_the_most_likely_plan_when_time_runs_out():
    def late(q):
        assert q.objective == "success" and q.heuristic_weight == 1.0 and q.min_success is None
        raise PlanError("timeout", "late", status=504)

    steps = ["plan", "constrained"]
    with pytest.raises(ChanceInfeasible) as e:
        infeasible(late, query(objective="time", heuristic_weight=2.0), 0.9, steps)
    assert e.value.extra == {"best_success": None, "min_success": 0.9}
    assert e.value.detail == ("no plan is predicted to succeed with min_success 0.9; the most likely plan was not "
                              "found within the time budget (a larger time_budget_s states it)")
    assert steps == ["plan", "constrained"]

    def broken(q):
        raise PlanError("internal_error", "boom", status=500)

    with pytest.raises(PlanError) as e:
        infeasible(broken, query(), 0.9, steps)
    assert e.value.code == "internal_error"


def test_the_label_limit_is_front_too_large(min_energy, cap, analytical, monkeypatch):
    plain = plan(min_energy, cap, analytical, query(objective="energy"))
    likely = plan(min_energy, cap, analytical, query(objective="success"))
    target = 0.5 * (float(np.prod(plain.success_p)) + float(np.prod(likely.success_p)))

    def too_many(*a, **kw):
        raise LabelLimit

    monkeypatch.setattr(chance, "constrained_search", too_many)
    with pytest.raises(PlanError) as e:
        plan(min_energy, cap, analytical, query(objective="energy", min_success=target))
    assert (e.value.code, e.value.status) == ("front_too_large", 422)
    assert e.value.detail == (f"the min_success search passed {chance.MAX_LABELS} labels: use fewer samples, a "
                              "looser min_success or heuristic_weight > 1")


def test_the_deadline_given_caps_every_step(min_energy, cap, analytical):
    with pytest.raises(PlanError) as e:
        plan_chance(min_energy, cap, analytical, query(min_success=0.5), deadline=time.perf_counter() - 1.0)
    assert e.value.code == "timeout"
    with pytest.raises(PlanError) as e:
        plan_chance(min_energy, cap, analytical, query(min_success=0.5, time_budget_s=1e-9))
    assert e.value.code == "timeout"


def test_successors_are_costed_once_per_state_in_batches_and_never_for_goal_states():
    xy = np.array([(0.4 + 0.6 * i, 0.4 + 0.6 * j) for i in range(6) for j in range(6)])
    rm = build_roadmap(MapCanvas(4.0, 4.0).build("flat4"), xy, PROVISIONAL)
    calls = []

    def costs(states, es, delta):
        calls.append(list(zip(np.asarray(states).tolist(), np.asarray(es).tolist())))
        return np.stack([rm.length[es], np.full(len(es), 0.01)], 1), np.ones(len(es), bool)

    goal_ok = goal_states(rm, 35, None)
    res = constrained_search(rm, 0, 3.0, goal_ok, np.zeros(rm.n_nodes), None, costs, math.inf)
    assert res is not None and rm.dst[res.states[-1]] == 35
    pairs = [p for c in calls for p in c]
    assert len(pairs) == len(set(pairs))  # each transition costed once
    per_call = [{s for s, _ in c} for c in calls]
    assert sum(map(len, per_call)) == len(set().union(*per_call))  # each state in one call
    assert not any(goal_ok[s] for c in per_call for s in c)  # a goal label ends its plan: nothing to cost
    assert max(map(len, per_call)) == EVAL_BATCH  # batches of up to EVAL_BATCH states, and full ones happen
    assert res.stats.transitions == len(pairs)


def plan_through(search_fn):
    """``plan`` on the flat one-edge query (``Q``) with ``search_fn`` as its search step, and the SearchResult."""
    got = {}

    def spy(*a, **kw):
        got["res"] = search_fn(*a, **kw)
        return got["res"]

    return spy, got


def test_the_chance_search_step_returns_the_plan_its_costs_and_counts(cap, analytical):
    from .test_plan_pinned import FLAT, Q

    info: dict = {}
    spy, got = plan_through(chance_search(math.inf, None, 1.0, info))
    r = plan(FLAT, cap, analytical, PlanQuery(**Q, success_threshold=0.0), search=spy)
    res = got["res"]
    assert r.waypoints == [(1.0, 2.0, 0.0), (3.0, 2.0, 0.0)] and r.objective_cost == pytest.approx(120.0)
    assert len(res.states) == 2 and res.states[0] == -1
    assert res.step_costs == [pytest.approx(120.0)] and res.total_cost == pytest.approx(120.0)  # energy, not −log p
    assert set(info) == {"labels", "expansions", "transitions"}
    assert info["expansions"] == res.stats.expansions == r.stats["expansions"] >= 1
    assert info["transitions"] == res.stats.transitions == r.stats["transitions_evaluated"] >= 1
    assert info["labels"] >= 2 and res.stats.cost_eval_s > 0.0 and r.stats["cost_evaluation_s"] == res.stats.cost_eval_s
    # the goal heading holds: facing +y at (3, 2) takes a detour
    spy, got = plan_through(chance_search(math.inf, None, 1.0, {}))
    q = PlanQuery(**{**Q, "samples": 100}, success_threshold=0.0, goal_heading=math.pi / 2)
    r = plan(FLAT, cap, analytical, q, search=spy)
    assert abs(r.waypoints[-1][2] - math.pi / 2) <= math.radians(15.0) + 1e-9 and len(r.waypoints) > 2


def test_the_chance_search_step_passes_its_threshold_and_budget(cap, analytical):
    from .test_plan_pinned import FLAT, Q

    q = PlanQuery(**Q, success_threshold=0.0)
    with pytest.raises(NoFeasible) as e:  # every analytical p is below 1: a threshold of 1 drops every transition
        plan(FLAT, cap, analytical, q, search=chance_search(math.inf, 1.0, 1.0, {}))
    assert (e.value.code, e.value.detail) == ("no_valid_path", "no plan meets min_success")
    with pytest.raises(NoFeasible):  # no plan has −log p 0
        plan(FLAT, cap, analytical, q, search=chance_search(0.0, None, 1.0, {}))
    assert plan(FLAT, cap, analytical, q, search=chance_search(0.5, 0.5, 1.0, {})).objective_cost == \
        pytest.approx(120.0)
    nf = NoFeasible("why")
    assert (nf.code, nf.detail, nf.status, str(nf)) == ("no_valid_path", "why", 422, "why")


def test_infeasible_names_the_most_likely_plan_and_records_the_step():
    def likely(q):
        assert q.objective == "success" and q.heuristic_weight == 1.0
        return PlanResult(waypoints=[], energy_j=[], time_s=[], success_p=[0.5, 0.5, 0.8], objective_cost=0.0)

    steps = ["plan", "constrained"]
    with pytest.raises(ChanceInfeasible) as e:
        infeasible(likely, query(objective="energy"), 0.9, steps)
    assert steps == ["plan", "constrained", "most_likely"]
    assert e.value.extra == {"best_success": pytest.approx(0.2), "min_success": 0.9}
    assert e.value.detail == ("no plan is predicted to succeed with min_success 0.9: the most likely plan (3 edges) "
                              "is predicted to succeed with p = 0.2")


def test_the_steps_share_one_cache_and_honour_cancel(min_energy, cap, analytical):
    plain = plan(min_energy, cap, analytical, query(objective="energy"))
    likely = plan(min_energy, cap, analytical, query(objective="success"))
    target = 0.5 * (float(np.prod(plain.success_p)) + float(np.prod(likely.success_p)))
    t0 = time.perf_counter()
    res = plan(min_energy, cap, analytical, query(objective="energy", min_success=target))
    wall = time.perf_counter() - t0
    assert res.stats["chance"]["steps"] == ["plan", "constrained"]
    assert res.stats["cache"]["roadmap"] == "hit"  # the constrained step plans on the first step's roadmap
    assert res.stats["search_s"] <= res.stats["total_s"] <= wall  # the whole of plan_chance, both steps
    cache = MapCache()
    res = plan(min_energy, cap, analytical, query(objective="energy", min_success=target), cache=cache)
    assert res.stats["cache"]["roadmap"] == "hit"
    assert (cache.misses["roadmap"], cache.hits["roadmap"]) == (1, 1)  # the caller's cache, shared by the steps
    ev = threading.Event()
    ev.set()
    with pytest.raises(PlanError) as e:
        plan(min_energy, cap, analytical, query(objective="energy", min_success=target), cancel=ev)
    assert (e.value.code, e.value.status) == ("cancelled", 499)
