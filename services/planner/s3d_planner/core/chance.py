"""Chance-constrained plans (issue 15): the least-objective plan whose predicted success is at least ``min_success``.

Predicted plan success is the product of the (calibrated) edge probabilities, so the constraint is a budget on a
second additive cost: Σ −log p ≤ B = −log(min_success). With a plan-level calibration (``PlanQuery.success_map``:
P(plan) = σ(a + b·logit Π p), b > 0, monotone in Π p) the constraint is on P(plan), so the budget is
B = −log(Π p threshold) for the threshold the map inverts ``min_success`` to, and the successes stated (the plan's,
the best achievable) are mapped too. ``plan_chance`` answers in up to three steps, each an ordinary ``planner.plan``
on the same per-map caches:

1. the plan of the query itself (its objective, heuristic weight): when it meets the budget it is the answer
   (so ``min_success = 0`` returns exactly the unconstrained plan);
2. otherwise the resource-constrained search (``constrained_search``, passed to ``plan`` as its search step) on
   the same heading-implicit edge-state graph, roadmap, heuristic, patch contexts and transition rules as A*;
3. when no plan meets the budget, the most likely plan (objective ``success``: a Dijkstra on Σ −log p) and
   ``no_valid_path`` (``ChanceInfeasible``) stating its success, or null when the time budget ran out first.
   With objective ``success`` step 1's plan is the most likely one already: step 3 follows it directly.

``constrained_search`` is a label-setting search over (objective g, −log p r). Labels are popped in lexicographic
order of (f = g + h, r) with h the objective's consistent backward-Dijkstra bound, so at one state labels come
out with non-decreasing g: a label is dominated there exactly when a label already expanded there had r ≤ its r
(one number per state, the least r expanded); a label is not pushed either when one pushed at its state before
is no worse in both (a 2-D staircase per state). A label whose r plus an admissible bound of the −log p still to
pay (``h_risk``; 0 in the planner: the cost models promise only −log p ≥ 0) exceeds B is never pushed, nor one
whose f exceeds the upper bound. The first goal label popped is then an optimal feasible plan (tested against
every simple path of small random graphs). Each state's successors are costed once, with the objective's and
the success net, in batches of up to ``EVAL_BATCH`` states. The request's ``heuristic_weight`` w applies to
both searches: with w = 1 the search is exact, with w > 1 it pops by g + w·h and its plan costs at most w × the
constrained optimum (tested too).
"""

from __future__ import annotations

import heapq
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from s3d_planner.core.cache import MapCache
from s3d_planner.core.evaluate import CostEvaluator
from s3d_planner.core.pareto import EVAL_BATCH, ParetoStats, Staircase, _evaluate_states
from s3d_planner.core.planner import PlanError, PlanQuery, PlanResult, plan
from s3d_planner.core.roadmap import Roadmap
from s3d_planner.core.search import SearchResult, SearchStats, TransitionTable, goal_states
from s3d_shared.capability import CapabilitySpec
from s3d_shared.costs.base import EdgeCostModel, neg_log_p
from s3d_shared.costs.calibration import PlanCalibration
from s3d_shared.terrain import TerrainMap

#: Most labels one constrained search may create (≈ 100 B each): past it, ``front_too_large``.
MAX_LABELS = 3_000_000
#: The budget is tightened by this much (in −log p) so that the plan's re-evaluated Π p, equal to the searched
#: one up to rounding, still meets ``min_success``.
BUDGET_SLACK = 1e-9

#: ``evaluate(src_states, edge_ids, delta) -> (costs (n, 2): objective, −log p; keep (n,) bool)``.
Evaluator2 = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


class ChanceInfeasible(PlanError):
    """``no_valid_path`` because no plan reaches ``min_success``; ``extra`` goes into the problem document
    (``best_success``: the most likely plan's predicted success, ``min_success``)."""

    def __init__(self, detail: str, best_success: float | None, min_success: float) -> None:
        super().__init__("no_valid_path", detail, extra={"best_success": best_success, "min_success": min_success})


class NoFeasible(PlanError):
    """The constrained search found no plan within the budget (``plan_chance`` then finds the most likely one)."""

    def __init__(self, detail: str) -> None:
        super().__init__("no_valid_path", detail)


class LabelLimit(Exception):
    """The search created more than its ``max_labels`` labels."""


@dataclass
class ConstrainedResult:
    """The optimal feasible plan: states (the virtual start first as −1, then edge ids), its objective and −log p
    totals, the per-transition (objective, −log p) rows, and the search's counts."""

    states: list[int]
    cost: float
    risk: float
    steps: np.ndarray
    stats: ParetoStats = field(default_factory=ParetoStats)


def budget_of(min_success: float) -> float:
    """B = −log(min_success) (inf for 0), less ``BUDGET_SLACK``."""
    return math.inf if min_success <= 0.0 else -math.log(min_success) - BUDGET_SLACK


def constrained_search(rm: Roadmap, start: int, start_heading: float, goal_ok: np.ndarray, h_obj: np.ndarray,
                       h_risk: np.ndarray | None, evaluate: Evaluator2, budget: float, upper: float = math.inf,
                       check: Callable[[], None] | None = None, max_labels: int = MAX_LABELS,
                       weight: float = 1.0, succ: list[Any] | None = None,
                       on_open: Callable[[Callable[[], tuple[np.ndarray, np.ndarray]]], None] | None = None,
                       ) -> ConstrainedResult | None:
    """The least-objective path from the virtual start state to a goal state ``goal_ok`` ((E + 1,) bool) whose
    −log p total is at most ``budget`` (and whose objective is at most ``upper``), or None when there is none.

    ``h_obj``, ``h_risk``: (M,) consistent / admissible lower bounds of the objective and of −log p still to pay
    from each node (inf: goal unreachable; ``h_risk`` None = 0). ``check()`` is called every 64 expansions (the
    planner's deadline and cancel check). Raises ``LabelLimit`` past ``max_labels`` labels.
    ``weight``: f = g + weight·h_obj; above 1 the plan costs at most ``weight`` × the optimum (at one state all
    labels share h, so the dominance test stays exact), 0 is Dijkstra. ``succ``: the per-state successor cache
    ((E + 1) list, None = not evaluated), shared between searches on one graph with one ``evaluate``.
    ``on_open(view)``: given a ``view() -> (states, f)`` of the open list's top (the evaluator prefetches from it).
    """
    n_states = rm.n_edges + 1
    start_state = rm.n_edges
    node_of = np.append(rm.dst, start).tolist()
    heading_of = np.append(rm.heading, start_heading)
    ho = (np.asarray(h_obj, float) * weight if weight != 1.0 else np.asarray(h_obj, float)).tolist()
    hr = [0.0] * rm.n_nodes if h_risk is None else np.asarray(h_risk, float).tolist()
    goal = goal_ok.tolist()
    stats = ParetoStats()
    lab_g, lab_r, lab_s, lab_p = [0.0], [0.0], [start_state], [-1]
    best_r = [math.inf] * n_states  # the least −log p of a label expanded at each state
    seen: list[Staircase | None] = [None] * n_states  # the (g, r) of the labels pushed at each state, non-dominated
    if succ is None:
        succ = [None] * n_states
    if ho[start] == math.inf or hr[start] > budget:
        return None
    heap: list[tuple[float, float, int]] = [(ho[start], 0.0, 0)]
    if on_open is not None:
        def view() -> tuple[np.ndarray, np.ndarray]:
            top = heap[:4 * EVAL_BATCH * 4]
            return (np.fromiter((lab_s[e[2]] for e in top), np.int64, len(top)),
                    np.fromiter((e[0] for e in top), np.float64, len(top)))
        on_open(view)
    found = -1
    while heap:
        f, r, lid = heapq.heappop(heap)
        s = lab_s[lid]
        if goal[s]:
            found = lid
            break
        if best_r[s] <= r:
            continue
        best_r[s] = r
        stats.expansions += 1
        if stats.expansions % 64 == 1:
            if check is not None:
                check()
            if len(lab_s) > max_labels:
                raise LabelLimit
        sx = succ[s]
        if sx is None:  # this state and up to EVAL_BATCH - 1 others near the top of the open list, in one call
            batch = [s] + list(dict.fromkeys(lab_s[e[2]] for e in heap[:4 * EVAL_BATCH]
                                             if succ[lab_s[e[2]]] is None and not goal[lab_s[e[2]]]
                                             and lab_s[e[2]] != s))[:EVAL_BATCH - 1]
            _evaluate_states(rm, batch, node_of, heading_of, evaluate, succ, stats)
            sx = succ[s]
        g = lab_g[lid]
        for t, (c, cr) in zip(*sx):
            nr = r + cr
            nt = node_of[t]
            if nr + hr[nt] > budget or best_r[t] <= nr:
                continue
            ng = g + c
            nf = ng + ho[nt]
            if nf > upper or nf == math.inf:  # (with weight != 1, upper bounds f = g + weight·h)
                continue
            sc = seen[t]
            if sc is None:
                sc = seen[t] = Staircase()
            elif sc.dominates(ng, nr):  # a label pushed there already is no worse in both
                continue
            sc.add(ng, nr)
            lab_g.append(ng)
            lab_r.append(nr)
            lab_s.append(t)
            lab_p.append(lid)
            heapq.heappush(heap, (nf, nr, len(lab_s) - 1))
    stats.labels = len(lab_s)
    if found < 0:
        return None
    path, steps = [], []
    lid = found
    while lid > 0:
        parent = lab_p[lid]
        path.append(lab_s[lid])
        steps.append((lab_g[lid] - lab_g[parent], lab_r[lid] - lab_r[parent]))
        lid = parent
    return ConstrainedResult(states=[-1] + path[::-1], cost=lab_g[found], risk=lab_r[found],
                             steps=np.asarray(steps[::-1], float).reshape(-1, 2), stats=stats)


def model_costs(evaluator: CostEvaluator, threshold: float | None) -> Evaluator2:
    """``Evaluator2`` over the planner's ``CostEvaluator`` (its patch contexts, stores and deadline check; it must
    have been made with the success net among its outputs): (objective, −log p) of each transition, ``keep`` by
    the request's ``threshold``."""
    def evaluate(states: np.ndarray, es: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o = evaluator.outputs(states, es, delta)
        p = np.asarray(o["success_p"], np.float64)
        risk = neg_log_p(p)
        obj = risk if evaluator.out == "success_p" else np.asarray(o[evaluator.out], np.float64)
        keep = p >= threshold if threshold is not None else np.ones(len(es), bool)
        return np.stack([obj, risk], axis=1), keep

    return evaluate


def chance_search(budget: float, threshold: float | None, weight: float,
                  info: dict[str, Any]) -> Callable[..., SearchResult]:
    """The search step for ``planner.plan`` (its ``search`` argument): ``constrained_search`` with budget
    ``budget`` and weight ``weight``; ``NoFeasible`` when no plan meets the budget. Counts go into ``info``."""

    def search(rm: Roadmap, start: int, start_heading: float, goal: int, h: np.ndarray, lb: float,
               evaluator: CostEvaluator, q: PlanQuery, deadline: float, table: TransitionTable,
               cancel: threading.Event | None) -> SearchResult:
        costs = model_costs(evaluator, threshold)
        succ: list[Any] = [None] * (rm.n_edges + 1)
        goal_ok = goal_states(rm, goal, q.goal_heading)
        try:
            res = constrained_search(rm, start, start_heading, goal_ok, h, None, costs, budget, check=evaluator.check,
                                     weight=weight, succ=succ, on_open=evaluator.set_open)
        except LabelLimit:
            raise PlanError("front_too_large", f"the min_success search passed {MAX_LABELS} labels: use fewer "
                            "samples, a looser min_success or heuristic_weight > 1") from None
        if res is None:
            raise NoFeasible("no plan meets min_success")
        info.update(labels=res.stats.labels, expansions=res.stats.expansions, transitions=res.stats.transitions)
        st = SearchStats(expansions=res.stats.expansions, transitions=res.stats.transitions,
                         cost_eval_s=res.stats.cost_eval_s)
        return SearchResult(states=res.states, step_costs=res.steps[:, 0].tolist(), total_cost=res.cost, stats=st)

    return search


def neg_log_success(res: PlanResult) -> float:
    """Σ −log p of a plan's reported edge success."""
    return float(np.sum(neg_log_p(res.success_p)))


def plan_chance(terrain: TerrainMap, cap: CapabilitySpec, model: EdgeCostModel, q: PlanQuery,
                cache: MapCache | None = None, deadline: float | None = None,
                cancel: threading.Event | None = None) -> PlanResult:
    """``planner.plan`` for a query with ``min_success`` (see the module docstring); raises ``PlanError`` like it,
    and ``ChanceInfeasible`` (``no_valid_path``) when no plan is predicted to succeed with ``min_success``."""
    ms = float(q.min_success or 0.0)
    if not 0.0 <= ms <= 1.0:
        raise PlanError("validation_error", f"min_success must lie in [0, 1], got {ms!r}")
    t_begin = time.perf_counter()
    deadline = min(deadline if deadline is not None else math.inf, t_begin + q.time_budget_s)
    cache = cache if cache is not None else MapCache()  # the steps share it (roadmap, contexts, costs)
    base = replace(q, min_success=None, success_map=None)
    pmap = PlanCalibration((), product_map=q.success_map) if q.success_map is not None else None
    budget = budget_of(ms if pmap is None else pmap.product_threshold(ms))
    steps: list[str] = []

    def success_of(prod_p: float) -> float:
        return prod_p if pmap is None else pmap.success_of_product(prod_p)

    def run(query: PlanQuery, **kw: Any) -> PlanResult:
        return plan(terrain, cap, model, query, cache=cache, deadline=deadline, cancel=cancel, **kw)

    def done(res: PlanResult, binding: bool, best: float | None, extra: dict[str, Any] | None = None) -> PlanResult:
        prod_p = float(np.exp(-neg_log_success(res)))
        mapped = {} if pmap is None else {"edge_product": prod_p, "success_map": list(q.success_map or ())}
        res.stats = {**res.stats, "total_s": time.perf_counter() - t_begin,
                     "chance": {"min_success": ms, "binding": binding, "steps": steps,
                                "predicted_success": success_of(prod_p),
                                "best_success": best, **mapped, **(extra or {})}}
        return res

    first = run(base)
    steps.append("plan")
    if neg_log_success(first) <= budget:
        return done(first, False, None)
    if q.objective == "success":  # the plan is the most likely one already (h = 0: exact whatever the weight)
        best = success_of(float(np.exp(-neg_log_success(first))))
        raise ChanceInfeasible(f"no plan is predicted to succeed with min_success {ms:g}: the most likely plan "
                               f"({len(first.success_p)} edges) is predicted to succeed with p = {best:.4g}", best, ms)
    info: dict[str, Any] = {}
    # the success net must be among the evaluator's outputs: a threshold of 0 keeps every transition
    cq = replace(base, success_threshold=0.0 if q.success_threshold is None else q.success_threshold)
    try:
        res = run(cq, search=chance_search(budget, q.success_threshold, q.heuristic_weight, info))
    except NoFeasible:
        steps.append("constrained")
        infeasible(run, base, ms, steps, success_of)
    steps.append("constrained")
    return done(res, True, None, {"labels": info.get("labels"), "expansions": info.get("expansions"),
                                  "weight": q.heuristic_weight})


def infeasible(run: Callable[..., PlanResult], base: PlanQuery, ms: float, steps: list[str],
               success_of: Callable[[float], float] = float) -> None:
    """Raise ``ChanceInfeasible`` with the most likely plan's success (objective ``success``: an exact Dijkstra on
    Σ −log p, the map's transition cache kept for the next such query; ``success_of`` maps its Π p to the stated
    success), or without it when the time budget runs out first."""
    try:
        likely = run(replace(base, objective="success", heuristic_weight=1.0))
    except PlanError as exc:
        if exc.code != "timeout":
            raise
        raise ChanceInfeasible(f"no plan is predicted to succeed with min_success {ms:g}; the most likely plan was "
                               "not found within the time budget (a larger time_budget_s states it)",
                               None, ms) from None
    steps.append("most_likely")
    best = success_of(float(np.exp(-neg_log_success(likely))))
    raise ChanceInfeasible(f"no plan is predicted to succeed with min_success {ms:g}: the most likely plan "
                           f"({len(likely.success_p)} edges) is predicted to succeed with p = {best:.4g}", best, ms)
