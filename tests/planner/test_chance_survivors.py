"""chance.py behaviour that mutation testing found unpinned (bench/results/mutate.md, "chance: survivors"): a
successor dominated at push time must not end its state's successor loop, ``total_s`` spans every step of
``plan_chance``, the constrained step keeps the request's ``success_threshold``, a label dominated at its state is
not pushed, and a start that is a goal state is the empty plan."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from s3d_planner.core import chance
from s3d_planner.core.chance import constrained_search, plan_chance
from s3d_planner.core.planner import PlanQuery, PlanResult, plan
from s3d_planner.core.search import goal_states
from s3d_shared.maps import BUILTIN_TASKS, builtin_maps

from .bruteforce import simple_plans, small_graph
from .test_chance import Synthetic


def prod(res: PlanResult) -> float:
    return float(np.prod(res.success_p))


@pytest.fixture(scope="module")
def flat(cap):
    return builtin_maps(cap)["flat"]


def flat_query(**kw) -> PlanQuery:
    s, g = BUILTIN_TASKS["flat"]
    return PlanQuery(start=s, goal=g, samples=300, seed=0, **{"objective": "energy", **kw})


#: A seeded small graph (3 points besides the start and goal, 16 edges) on which some state's successor loop meets
#: a successor whose (g, −log p) an earlier label at that successor already dominates before a successor the
#: optimum needs: stopping the loop there instead of skipping just that successor loses the optimum.
PTS = [(2.9, 2.5), (2.8, 1.7), (1.5, 2.2)]
SEED = 375


def test_a_dominated_successor_skips_only_itself():
    """Unconstrained and with a budget, the constrained optimum equals the brute force over every simple plan."""
    rm, start, goal = small_graph(PTS)
    costs = Synthetic(rm, SEED, 5)
    ref = simple_plans(rm, start, 0.0, goal, lambda s, e: costs.vector(s, e)[0], 2)
    assert rm.n_edges == 16 and len(ref) >= 3
    for budget in (math.inf, float(np.median(ref[:, 1]))):
        res = constrained_search(rm, start, 0.0, goal_states(rm, goal), np.zeros(rm.n_nodes), None, costs, budget)
        feasible = ref[ref[:, 1] <= budget]
        assert res is not None
        assert res.cost == pytest.approx(feasible[:, 0].min(), rel=1e-12)
        assert res.risk <= budget


def test_a_label_dominated_at_its_state_is_never_pushed():
    """The per-state staircase: on the same graph (unconstrained) the search creates 11 labels; pushing the
    dominated successor of the test above as well would make 12."""
    rm, start, goal = small_graph(PTS)
    res = constrained_search(rm, start, 0.0, goal_states(rm, goal), np.zeros(rm.n_nodes), None,
                             Synthetic(rm, SEED, 5), math.inf)
    assert res is not None and res.stats.expansions == 5
    assert res.stats.labels == 11


def test_total_s_spans_every_step(flat, cap, analytical, monkeypatch):
    """A binding ``min_success`` runs two plans; ``total_s`` is plan_chance's own clock, so it is at least the sum
    of both plans' ``total_s`` (not the last plan's alone) and at most the caller's wall time."""
    plain = plan(flat, cap, analytical, flat_query())
    likely = plan(flat, cap, analytical, flat_query(objective="success"))
    target = 0.5 * (prod(plain) + prod(likely))
    inner: list[float] = []

    def spy(*a, **kw) -> PlanResult:
        r = plan(*a, **kw)
        inner.append(r.stats["total_s"])
        return r

    monkeypatch.setattr(chance, "plan", spy)
    t0 = time.perf_counter()
    res = plan_chance(flat, cap, analytical, flat_query(min_success=target))
    wall = time.perf_counter() - t0
    assert res.stats["chance"]["steps"] == ["plan", "constrained"] and len(inner) == 2
    assert sum(inner) <= res.stats["total_s"] <= wall


def test_the_constrained_step_keeps_the_success_threshold(flat, cap, analytical):
    """A threshold just above the weakest edge of the unthresholded constrained plan, where the thresholded plain
    plan still misses ``min_success``: the constrained step must search under the threshold too, so its plan has
    no edge below it (and still meets ``min_success``)."""
    plain = plan(flat, cap, analytical, flat_query())
    likely = plan(flat, cap, analytical, flat_query(objective="success"))
    target = 0.5 * (prod(plain) + prod(likely))
    free = plan_chance(flat, cap, analytical, flat_query(min_success=target))
    thr = min(free.success_p) + 1e-9
    assert prod(plan(flat, cap, analytical, flat_query(success_threshold=thr))) < target  # step 1 cannot answer
    res = plan_chance(flat, cap, analytical, flat_query(min_success=target, success_threshold=thr))
    assert res.stats["chance"]["steps"] == ["plan", "constrained"] and res.stats["chance"]["binding"] is True
    assert min(res.success_p) >= thr
    assert prod(res) >= target
    assert res.waypoints != free.waypoints


def test_a_start_that_is_a_goal_state_is_the_empty_plan():
    """``goal_ok`` covers the virtual start too (``goal_states`` never sets it, a caller may): then the plan is the
    start alone, costing nothing, with no transitions."""
    rm, start, goal = small_graph(PTS)
    goal_ok = replace_last(goal_states(rm, goal), True)
    res = constrained_search(rm, start, 0.0, goal_ok, np.zeros(rm.n_nodes), None, Synthetic(rm, SEED, 5), 1.0)
    assert res is not None
    assert res.states == [-1] and res.cost == 0.0 and res.risk == 0.0
    assert res.steps.shape == (0, 2) and res.stats.expansions == 0


def replace_last(a: np.ndarray, value: bool) -> np.ndarray:
    out = a.copy()
    out[-1] = value
    return out

