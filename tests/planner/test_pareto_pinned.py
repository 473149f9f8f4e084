"""Pareto plan sets (core/pareto.py) pinned to literal expectations: the label search traced by hand on a 4-node
graph (front, paths, steps, labels and expansions, exact and ε), the learned-model cost path (``TripleCosts``:
patch contexts per pose, the encode batches, −log p, the threshold), the spread subset against a reference
written from the spec, and ``plan_pareto``'s wiring, errors, members and stats (docs/architecture.md 2.2 step 7).

The hand graph (``small_graph`` over P = (2, 2.3) and Q = (2, 1.7), start S = (0.4, 2), goal G = (3.6, 2)):
S–G is 3.2 m, too long for an edge, so a plan is S→P→G or S→Q→G. From the virtual start (heading 0) both S→P
and S→Q are allowed; after S→P (heading 10.6°) P→Q (turn −100.6°, Q 0.11 m behind, 0.59 m right: inside the
patch) and P→G; after S→Q, Q→P and Q→G. P→Q (heading −90°) is a dead end: G lies 1.6 m to its left and S
1.6 m to its right, outside the patch's ±1.376 m, and Q→P turns 180°; Q→P likewise. Edge ids: P→Q 0, P→G 2,
Q→P 3, Q→G 5, S→P 6, S→Q 7; the virtual start is state 10.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

import s3d_planner.core.pareto as pareto
from s3d_planner.core.pareto import (
    Staircase,
    TripleCosts,
    pareto_filter,
    pareto_search,
    plan_pareto,
    select_spread,
)
from s3d_planner.core.planner import PlanError, PlanQuery
from s3d_planner.core.roadmap import RoadmapTooLarge
from s3d_planner.core.search import SearchTimeout, backward_dijkstra, goal_states
from s3d_shared.costs.base import OUTPUTS
from s3d_shared.maps import MapCanvas

from .bruteforce import FLAT, simple_plans, small_graph

PQ, PG, QP, QG, SP, SQ, START = 0, 2, 3, 5, 6, 7, 10
#: node indices of the hand graph
P, Q, S, G = 0, 1, 2, 3


def hand_graph():
    rm, start, goal = small_graph([(2.0, 2.3), (2.0, 1.7)])
    # the edge ids the docstring names (a change in the roadmap builder's order would show here first)
    assert [(int(rm.src[e]), int(rm.dst[e])) for e in (PQ, PG, QP, QG, SP, SQ)] == \
        [(P, Q), (P, G), (Q, P), (Q, G), (S, P), (S, Q)]
    assert (start, goal, rm.n_edges) == (S, G, 10)
    return rm, start, goal


class Table:
    """``Evaluator3`` from a literal table {(state, edge): (energy, time, −log p)}; it records each call's
    transitions and can sleep per call (for the timing stats)."""

    def __init__(self, table, sleep_s: float = 0.0, drop=()):
        self.table, self.sleep_s, self.drop = table, sleep_s, set(drop)
        self.calls: list[list[tuple[int, int]]] = []

    def __call__(self, states, es, delta):
        self.calls.append(list(zip(states.tolist(), es.tolist())))
        if self.sleep_s:
            time.sleep(self.sleep_s)
        cost = np.array([self.table[(s, e)] for s, e in zip(states.tolist(), es.tolist())], float).reshape(-1, 3)
        keep = np.array([(s, e) not in self.drop for s, e in zip(states.tolist(), es.tolist())], bool)
        return cost, keep


#: A = S→P→G (10, 10, 0.5) and B = S→Q→G (12, 8, 0.2); the dead-end branches P→Q and Q→P cost little.
TABLE = {(START, SP): (5, 5, 0.25), (SP, PG): (5, 5, 0.25), (START, SQ): (6, 4, 0.1), (SQ, QG): (6, 4, 0.1),
         (SP, PQ): (1, 2, 0.2), (SQ, QP): (1, 4, 0.4)}
#: Consistent lower bounds per node for TABLE (h(n) ≤ c + h(n') on every transition), rows P, Q, S, G.
H = np.array([[4, 4, 0.2], [5, 3, 0.05], [9, 7, 0.15], [0, 0, 0]], float)


def test_hand_graph_exact_front_with_heuristic():
    """The trace (f = g + h, lexicographic pops): the start pushes S→P f (9, 9, .45) and S→Q f (11, 7, .15); S→P
    is expanded (its batch takes S→Q too: 4 transitions) and pushes P→Q g (6, 7, .45) f (11, 10, .5) and P→G
    g = f (10, 10, .5), which pops next: plan A. S→Q is expanded: Q→P g (7, 8, .5) f (11, 12, .7) is pruned at
    push (A's (10, .5) dominates (12, .7)), Q→G g (12, 8, .2) is pushed. P→Q pops with f (11, 10, .5), dominated
    by A: pruned. Q→G pops: plan B. 6 labels, 3 expansions (start, S→P, S→Q), 3 states evaluated in 2 calls."""
    rm, start, goal = hand_graph()
    ev = Table(TABLE)
    res = pareto_search(rm, start, 0.0, goal_states(rm, goal), H, ev)
    assert res.costs.tolist() == [[10.0, 10.0, 0.5], [12.0, 8.0, pytest.approx(0.2)]]
    assert res.costs.dtype == np.float64 and res.costs.shape == (2, 3)
    assert res.paths == [[-1, SP, PG], [-1, SQ, QG]]
    assert [s.tolist() for s in res.steps] == [[[5, 5, 0.25], [5, 5, 0.25]], [[6, 4, 0.1], [6, 4, 0.1]]]
    assert all(s.dtype == np.float64 and s.shape == (2, 3) for s in res.steps)
    st = res.stats
    assert (st.labels, st.expansions, st.states_expanded, st.transitions) == (6, 3, 3, 6)
    assert ev.calls == [[(START, SP), (START, SQ)], [(SP, PQ), (SP, PG), (SQ, QP), (SQ, QG)]]


def test_hand_graph_exact_front_without_heuristic():
    """h = 0 (f = g): S→P (5) pops before S→Q (6) and evaluates both; then S→Q pushes Q→P (7, 8, .5) and Q→G;
    P→Q (6, 7, .45) and Q→P (7, 8, .5) are expanded before any plan pops (their batch: 0 transitions, no call);
    A pops at 10, B at 12. 7 labels, 5 expansions, 5 states evaluated, 6 transitions."""
    rm, start, goal = hand_graph()
    ev = Table(TABLE)
    res = pareto_search(rm, start, 0.0, goal_states(rm, goal), np.zeros((4, 3)), ev)
    assert res.paths == [[-1, SP, PG], [-1, SQ, QG]]
    assert res.costs.tolist() == [[10.0, 10.0, 0.5], [12.0, 8.0, pytest.approx(0.2)]]
    st = res.stats
    assert (st.labels, st.expansions, st.states_expanded, st.transitions) == (7, 5, 5, 6)
    assert len(ev.calls) == 2


def test_hand_graph_pruned_transition_and_timing():
    """A transition the evaluator drops (``keep`` False: the success threshold) is never taken: without S→Q→G
    only A is left; every evaluate call is timed into ``cost_eval_s`` (2 calls of 20 ms)."""
    rm, start, goal = hand_graph()
    ev = Table(TABLE, sleep_s=0.02, drop=[(SQ, QG)])
    t0 = time.perf_counter()
    res = pareto_search(rm, start, 0.0, goal_states(rm, goal), H, ev)
    wall = time.perf_counter() - t0
    assert res.paths == [[-1, SP, PG]] and res.costs.tolist() == [[10.0, 10.0, 0.5]]
    assert len(ev.calls) == 2
    assert 0.04 <= res.stats.cost_eval_s <= wall
    assert res.stats.transitions == 6  # dropped transitions were evaluated all the same


def test_hand_graph_goal_heading_and_unreachable():
    """With a goal heading of 10.6° (P→G's −10.6° is 21.2° off: beyond 15°) only B arrives right; with no goal
    state at all the front is empty (costs (0, 3))."""
    rm, start, goal = hand_graph()
    res = pareto_search(rm, start, 0.0, goal_states(rm, goal, float(np.deg2rad(10.6))), H, Table(TABLE))
    assert res.paths == [[-1, SQ, QG]]
    none = pareto_search(rm, start, 0.0, np.zeros(rm.n_edges + 1, bool), H, Table(TABLE))
    assert none.paths == [] and none.steps == [] and none.costs.shape == (0, 3)


def test_no_label_where_the_goal_is_unreachable():
    """h = inf at a node says the goal cannot be reached from it: no label is created there, and the other
    successors of the same expansion still are (P marked unreachable: S→P is skipped, the plan via Q found)."""
    rm, start, goal = hand_graph()
    h = H.copy()
    h[P] = np.inf
    ev = Table(TABLE)
    res = pareto_search(rm, start, 0.0, goal_states(rm, goal), h, ev)
    assert res.paths == [[-1, SQ, QG]] and res.costs.tolist() == [[12.0, 8.0, pytest.approx(0.2)]]
    assert res.stats.labels == 3  # the start, S→Q, Q→G (Q→P ends at P too)
    assert ev.calls == [[(START, SP), (START, SQ)], [(SQ, QP), (SQ, QG)]]


#: For ε = 0.1 with h = 0: A (10, 10, .5) as before; B = S→Q→G (10.5, 9.95, .55) is not dominated by A (less
#: time) but ε-dominated (10.5 ≤ 11, 10 ≤ 10.945, .5 ≤ .65). Dead ends expensive.
EPS_POP = {(START, SP): (5, 5, 0.25), (SP, PG): (5, 5, 0.25), (START, SQ): (4, 5, 0.3), (SQ, QG): (6.5, 4.95, 0.25),
           (SP, PQ): (20, 20, 2), (SQ, QP): (20, 20, 2)}
EPS_PUSH = {(START, SP): (5, 5, 0.25), (SP, PG): (5, 5, 0.25), (START, SQ): (10.2, 4, 0.3),
            (SQ, QG): (0.3, 5.95, 0.25), (SP, PQ): (20, 20, 2), (SQ, QP): (20, 20, 2)}


def test_epsilon_prunes_at_pop():
    """EPS_POP: S→Q (4) pops first and pushes Q→G (10.5, 9.95, .55) before A is found; A pops at 10; Q→G pops
    next and is ε-dominated by A: dropped there. Exact: both plans."""
    rm, start, goal = hand_graph()
    z = np.zeros((4, 3))
    exact = pareto_search(rm, start, 0.0, goal_states(rm, goal), z, Table(EPS_POP))
    assert exact.paths == [[-1, SP, PG], [-1, SQ, QG]]
    assert exact.costs[1].tolist() == [10.5, pytest.approx(9.95), pytest.approx(0.55)]
    assert exact.steps[1].tolist() == [[4, 5, 0.3], [6.5, pytest.approx(4.95), pytest.approx(0.25)]]  # in order
    approx = pareto_search(rm, start, 0.0, goal_states(rm, goal), z, Table(EPS_POP), epsilon=0.1)
    assert approx.paths == [[-1, SP, PG]] and approx.costs.tolist() == [[10.0, 10.0, 0.5]]
    assert approx.stats.labels == exact.stats.labels == 7  # every label was pushed before A was found


def test_epsilon_prunes_at_push():
    """EPS_PUSH: S→P (5) pops first, A is found at 10 before S→Q (10.2) is expanded; then Q→P (30.2, 24, 2.3) is
    dominated and Q→G (10.5, 9.95, .55) ε-dominated at push: 5 labels (start, S→P, S→Q, P→Q, P→G). Exact: Q→G
    is pushed and returned (6 labels)."""
    rm, start, goal = hand_graph()
    z = np.zeros((4, 3))
    exact = pareto_search(rm, start, 0.0, goal_states(rm, goal), z, Table(EPS_PUSH))
    assert exact.paths == [[-1, SP, PG], [-1, SQ, QG]] and exact.stats.labels == 6
    approx = pareto_search(rm, start, 0.0, goal_states(rm, goal), z, Table(EPS_PUSH), epsilon=0.1)
    assert approx.paths == [[-1, SP, PG]] and approx.stats.labels == 5
    assert approx.stats.expansions == 3  # start, S→P, S→Q; P→Q is pruned when it pops


def test_evaluation_batches(monkeypatch):
    """A state's successors are evaluated with up to EVAL_BATCH − 1 unevaluated open states: with 1, S→P and
    S→Q are evaluated in calls of their own (the trace of the first test otherwise); with 2, together."""
    rm, start, goal = hand_graph()
    monkeypatch.setattr(pareto, "EVAL_BATCH", 1)
    ev = Table(TABLE)
    res = pareto_search(rm, start, 0.0, goal_states(rm, goal), H, ev)
    assert ev.calls == [[(START, SP), (START, SQ)], [(SP, PQ), (SP, PG)], [(SQ, QP), (SQ, QG)]]
    assert res.paths == [[-1, SP, PG], [-1, SQ, QG]] and res.stats.states_expanded == 3
    monkeypatch.setattr(pareto, "EVAL_BATCH", 2)
    ev = Table(TABLE)
    pareto_search(rm, start, 0.0, goal_states(rm, goal), H, ev)
    assert ev.calls == [[(START, SP), (START, SQ)], [(SP, PQ), (SP, PG), (SQ, QP), (SQ, QG)]]


def test_limits_are_checked_from_the_first_expansion():
    """The deadline and the label limit are checked on the first expansion (and every 64th after): a search of
    one expansion (start → goal, 1.2 m: one edge) past its deadline raises; a limit equal to the labels at that
    check does not (more than ``max_labels`` raises)."""
    from s3d_planner.core.roadmap import build_roadmap
    from s3d_shared.capability import PROVISIONAL

    rm = build_roadmap(FLAT, np.array([[0.4, 2.0], [1.6, 2.0]]), PROVISIONAL)
    assert rm.n_edges == 2
    ev = Table({(2, 0): (1.0, 1.0, 0.1)})
    with pytest.raises(SearchTimeout):
        pareto_search(rm, 0, 0.0, goal_states(rm, 1), np.zeros((2, 3)), ev, deadline=0.0)
    res = pareto_search(rm, 0, 0.0, goal_states(rm, 1), np.zeros((2, 3)), ev, deadline=time.perf_counter() + 60)
    assert res.paths == [[-1, 0]] and res.stats.expansions == 1
    hand = hand_graph()
    res = pareto_search(*hand[:2], 0.0, goal_states(hand[0], hand[2]), H, Table(TABLE), max_labels=1)
    assert len(res.paths) == 2  # 1 label at the first check: not more than 1
    with pytest.raises(pareto.LabelLimit):
        pareto_search(*hand[:2], 0.0, goal_states(hand[0], hand[2]), H, Table(TABLE), max_labels=0)


def test_each_transition_is_evaluated_once():
    """Seeded 6-point graphs with random integer costs (fronts of several plans, so states hold several labels):
    every state's successors are evaluated in one call, once, however many of its labels are expanded."""
    rng = np.random.default_rng(0)
    multi = 0
    for seed in range(8):
        pts = [tuple(p) for p in np.c_[rng.uniform(0.8, 3.2, 6), rng.uniform(1.0, 3.0, 6)]]
        rm, start, goal = small_graph(pts)
        r = np.random.default_rng(seed)
        table = {(s, e): tuple(r.integers(0, 4, 3) * [40.0, 1.0, 0.3] + [50 * rm.length[e], 1.5 * rm.length[e], 0.01])
                 for s in range(rm.n_edges + 1) for e in range(rm.n_edges)}
        ev = Table(table)
        res = pareto_search(rm, start, 0.0, goal_states(rm, goal), np.zeros((rm.n_nodes, 3)), ev)
        flat = [t for c in ev.calls for t in c]
        assert len(flat) == len(set(flat)) == res.stats.transitions
        srcs = [s for c in ev.calls for s in dict.fromkeys(s for s, _ in c)]
        assert len(srcs) == len(set(srcs)) <= res.stats.states_expanded
        plans = simple_plans(rm, start, 0.0, goal, lambda s, e, t=table: np.asarray(t[(s, e)]), 3)
        front = {tuple(np.round(c, 6)) for c in plans
                 if not any(np.all(o <= c) and np.any(o < c) for o in plans)}  # the brute-force front
        assert {tuple(np.round(c, 6)) for c in res.costs} == front and len(res.costs) == len(front)
        multi += res.stats.expansions > res.stats.states_expanded
    assert multi >= 4  # states expanded with more than one label


def test_staircase_add_literals():
    s = Staircase()
    s.add(2.0, 2.0)
    s.add(1.0, 2.0)  # same b, smaller a: replaces (2, 2)
    assert (s.a, s.b) == ([1.0], [2.0])
    s = Staircase()
    for p in [(1.0, 3.0), (2.0, 2.0), (3.0, 1.0)]:
        s.add(*p)
    s.add(1.5, 1.5)  # dominates (2, 2) only
    assert (s.a, s.b) == ([1.0, 1.5, 3.0], [3.0, 1.5, 1.0])
    s.add(0.5, 1.0)  # dominates all but none of a < 0.5: (3, 1) has b = 1 ≥ 1, dropped too
    assert (s.a, s.b) == ([0.5], [1.0])
    s = Staircase()
    for p in [(1.0, 3.0), (2.0, 2.0), (3.0, 1.0)]:
        s.add(*p)
    assert s.dominates(2.5, 2.0) and not s.dominates(2.5, 1.9) and s.dominates(1.0, 3.0)
    assert not s.dominates(0.9, 9.0) and s.dominates(9.0, 1.0)


def test_pareto_filter_empty_and_index_dtype():
    idx = pareto_filter(np.zeros((0, 3)))
    assert idx.dtype == np.int64 and idx.shape == (0,)
    assert pareto_filter(np.array([[1.0, 2.0]])).dtype == np.int64


# ---- select_spread against a reference written from the spec -----------------------------------------------------
def spread_reference(costs: np.ndarray, k: int) -> list[int]:
    """docs/architecture.md: each objective's best (lowest index on ties) first, then greedily the row farthest
    (max-min Euclidean distance) from those kept, costs normalised by the front's range (a constant objective
    counts 0); sorted."""
    n, m = costs.shape
    if n <= k:
        return list(range(n))
    z = np.zeros_like(costs)
    for j in range(m):
        lo, hi = min(costs[:, j]), max(costs[:, j])
        z[:, j] = [(c - lo) / (hi - lo) if hi > lo else 0.0 for c in costs[:, j]]
    chosen: list[int] = []
    for j in range(m):
        best = min(range(n), key=lambda i: (costs[i, j], i))
        if best not in chosen and len(chosen) < k:
            chosen.append(best)
    while len(chosen) < k:
        far = max(range(n), key=lambda i: (min(float(np.sqrt(((z[i] - z[c]) ** 2).sum())) for c in chosen), -i))
        chosen.append(far)
    return sorted(chosen)


def test_select_spread_matches_the_reference():
    rng = np.random.default_rng(7)
    checked = 0
    for trial in range(60):
        n = int(rng.integers(4, 30))
        # objectives on the scales and offsets of real fronts: J, s, −log p
        pts = np.c_[rng.uniform(1000, 3000, n), rng.uniform(3, 9, n), rng.uniform(0, 1.5, n)]
        if trial % 5 == 0:
            pts[:, 1] = 4.0  # one objective constant over the front
        front = pts[pareto_filter(pts)]
        for k in (1, 2, 3, 4, 6):
            assert select_spread(front, k).tolist() == spread_reference(front, k), (trial, k)
            checked += len(front) > k
    assert checked > 100


def test_select_spread_literals():
    # z (range-normalised): p0 (0, 1, .667), p1 (1, 0, 1), p2 (1, 1, 0), p3 (.5, .5, .333), p4 (.1, .9, .6);
    # after the three extremes p3 is 0.782 from the nearest, p4 0.156
    c = np.array([[0, 100, 10], [10, 0, 10.5], [10, 100, 9], [5, 50, 9.5], [1, 90, 9.9]], float)
    assert select_spread(c, 1).tolist() == [0]
    assert select_spread(c, 2).tolist() == [0, 1]
    assert select_spread(c, 4).tolist() == [0, 1, 2, 3]
    assert select_spread(c, 5).tolist() == [0, 1, 2, 3, 4] and select_spread(c, 9).tolist() == [0, 1, 2, 3, 4]
    assert select_spread(c, 4).dtype == np.int64


# ---- TripleCosts: the learned-model path -------------------------------------------------------------------------
def fake_patches(terrain, x, y, heading):
    """Stands in for ``extract_patches``: a 'patch' that is the pose itself, (N, 1, 3) [x, y, heading]."""
    return np.stack([np.asarray(x, float), np.asarray(y, float), np.asarray(heading, float)], axis=1)[:, None, :]


class PoseModel:
    """A model needing patches whose context row is the pose it was encoded at (float64 on purpose: the planner
    keeps contexts float32) and whose costs are literal functions of the features and that row."""

    needs_patches = True
    lb_energy_per_m = 10.0
    lb_time_per_m = 1.0

    def __init__(self, p=None, sleep_s: float = 0.0):
        self.p, self.sleep_s = p, sleep_s
        self.encoded: list[list[tuple[float, float, float]]] = []
        self.seen: list[dict] = []

    def encode(self, patches, which=OUTPUTS):
        assert which == OUTPUTS
        if self.sleep_s:
            time.sleep(self.sleep_s)
        rows = np.asarray(patches, float).reshape(len(patches), 3)
        self.encoded.append([tuple(np.round(r, 5)) for r in rows.tolist()])
        return rows

    def transition_costs(self, ctx, features, obstacles, which=OUTPUTS):
        self.seen.append(dict(ctx=np.array(ctx), features=np.array(features), obstacles=np.array(obstacles),
                              which=which))
        n = len(features)
        p = np.full(n, 0.9) if self.p is None else np.asarray(self.p, float)
        return {"energy_j": 10.0 * features[:, 0] + 1.0, "time_s": 1.0 * features[:, 0] + 0.5, "success_p": p}


def pose(rm, start, sh, s):
    """The pose of state ``s`` (heading_bins = 0): the end of its edge facing along it; the start for the
    virtual start state."""
    if s == rm.n_edges:
        return (round(float(rm.xy[start, 0]), 5), round(float(rm.xy[start, 1]), 5), round(sh, 5))
    return (round(float(rm.xy[rm.dst[s], 0]), 5), round(float(rm.xy[rm.dst[s], 1]), 5),
            round(float(rm.heading[s]), 5))


def test_triple_costs_contexts_are_the_state_poses(monkeypatch):
    monkeypatch.setattr(pareto, "extract_patches", fake_patches)
    rm, start, goal = hand_graph()
    m = PoseModel()
    tc = TripleCosts(FLAT, rm, m, None, 0, start, 0.3)
    ctx = tc.contexts(np.array([START, SP, QG, SP]))
    assert ctx.dtype == np.float32 and ctx.shape == (4, 3)
    want = [pose(rm, start, 0.3, s) for s in (START, SP, QG, SP)]
    assert np.allclose(ctx, np.array(want), atol=1e-6)
    assert sorted(m.encoded[0]) == sorted(want[:3]) and len(m.encoded) == 1  # one batch, each context once
    assert tc.n_ctx == 3
    again = tc.contexts(np.array([SP, START]))  # all encoded: no second batch
    assert len(m.encoded) == 1 and tc.n_ctx == 3 and np.allclose(again, [want[1], want[0]], atol=1e-6)
    more = tc.contexts(np.array([PQ, START]))  # one new context in a second batch, the rows stay right
    assert m.encoded[1] == [pose(rm, start, 0.3, PQ)] and tc.n_ctx == 4
    assert np.allclose(more, [pose(rm, start, 0.3, PQ), want[0]], atol=1e-6)
    assert np.allclose(tc.contexts(np.array([START, SP, QG, PQ])), want[:3] + [pose(rm, start, 0.3, PQ)],
                       atol=1e-6)


def test_triple_costs_encode_batches_take_the_lowest_pending(monkeypatch):
    """With ENCODE_BATCH = 4 a batch is the missing contexts plus the pending ones (pushed, not yet encoded) with
    the lowest f, up to 4; an encoded context is never pending again."""
    monkeypatch.setattr(pareto, "extract_patches", fake_patches)
    monkeypatch.setattr(pareto, "ENCODE_BATCH", 4)
    rm, start, goal = hand_graph()
    m = PoseModel()
    tc = TripleCosts(FLAT, rm, m, None, 0, start, 0.0)

    def poses(states):
        return sorted(pose(rm, start, 0.0, s) for s in states)

    tc.on_push(np.array([0, 1, 2, 3, 4], np.int64), np.array([5.0, 1.0, 3.0, 2.0, 4.0]))
    tc.contexts(np.array([START]))  # missing: start; pending by f: 1 (1), 3 (2), 2 (3), 4 (4), 0 (5)
    assert sorted(m.encoded[-1]) == poses([START, 1, 3, 2]) and tc.n_ctx == 4
    tc.on_push(np.array([START, 1], np.int64), np.array([0.0, 0.0]))  # encoded already: not pending
    tc.on_push(np.array([5, 6], np.int64), np.array([0.5, 9.0]))
    tc.on_push(np.array([6], np.int64), np.array([0.2]))  # the lowest f of a context counts
    tc.contexts(np.array([0]))  # missing 0 (its pending entry is spent); pending 6 (.2), 5 (.5), 4 (4)
    assert sorted(m.encoded[-1]) == poses([0, 6, 5, 4]) and tc.n_ctx == 8
    tc.contexts(np.array([7]))  # nothing pending: the missing one alone
    assert m.encoded[-1] == [pose(rm, start, 0.0, 7)] and tc.n_ctx == 9
    tc.on_push(np.array([8, 9], np.int64), np.array([3.0, 1.0]))
    tc.contexts(np.array([0, 1, 2, 3, 4, 5, 6, 7]))  # all encoded: no batch
    assert len(m.encoded) == 3


def test_triple_costs_full_batches_take_no_pending(monkeypatch):
    monkeypatch.setattr(pareto, "extract_patches", fake_patches)
    monkeypatch.setattr(pareto, "ENCODE_BATCH", 4)
    rm, start, goal = hand_graph()
    m = PoseModel()
    tc = TripleCosts(FLAT, rm, m, None, 0, start, 0.0)
    tc.on_push(np.array([8, 9], np.int64), np.array([3.0, 1.0]))
    tc.contexts(np.array([0, 1, 2, 3]))  # 4 missing: a full batch
    assert sorted(m.encoded[-1]) == poses_of(rm, start, [0, 1, 2, 3]) and tc.n_ctx == 4
    tc.contexts(np.array([4, 5, 6, 7, 0]))  # 4 missing again
    assert sorted(m.encoded[-1]) == poses_of(rm, start, [4, 5, 6, 7]) and tc.n_ctx == 8
    tc.on_push(np.array([START], np.int64), np.array([2.0]))
    tc.contexts(np.array([0, 1, 2]))  # nothing missing
    tc.contexts(np.array([1, 2, 3, 4, 5, 6, 7, 9]))  # 9 missing; pending: start (2), 8 (3): 3 may join
    assert sorted(m.encoded[-1]) == poses_of(rm, start, [9, START, 8]) and tc.n_ctx == 11
    tc = TripleCosts(FLAT, rm, PoseModel(), None, 0, start, 0.0)
    tc.on_push(np.array([4, 5, 6], np.int64), np.array([3.0, 1.0, 2.0]))
    tc.contexts(np.array([0, 1, 2]))  # 3 missing: room for exactly the lowest pending one
    assert sorted(tc.model.encoded[-1]) == poses_of(rm, start, [0, 1, 2, 5]) and tc.n_ctx == 4


@pytest.mark.parametrize("seed", [47, 133])
def test_triple_costs_batch_tops_up_with_the_lowest_f(monkeypatch, seed):
    """ENCODE_BATCH = 384 over 1500 pending contexts with distinct f (a seeded permutation): the batch for one
    missing context is it plus exactly the 383 pending ones of least f."""
    from s3d_planner.core.roadmap import build_roadmap
    from s3d_shared.capability import PROVISIONAL

    monkeypatch.setattr(pareto, "extract_patches", fake_patches)
    big = MapCanvas(8.0, 8.0).build("flat8")
    rm = build_roadmap(big, np.random.default_rng(3).uniform(0.5, 7.5, (120, 2)), PROVISIONAL)
    assert rm.n_edges > 1600
    m = PoseModel()
    tc = TripleCosts(big, rm, m, None, 0, 0, 0.0)
    f = np.random.default_rng(seed).permutation(1500).astype(float)
    tc.on_push(np.arange(700), f[:700])
    tc.on_push(np.arange(700, 1500), f[700:])
    tc.contexts(np.array([1600]))
    want = [1600] + np.argsort(f)[:383].tolist()
    assert len(m.encoded) == 1 and sorted(m.encoded[0]) == sorted(pose(rm, 0, 0.0, s) for s in want)
    assert tc.n_ctx == 384


def poses_of(rm, start, states):
    return sorted(pose(rm, start, 0.0, s) for s in states)


def test_triple_costs_without_patches():
    class Flat(PoseModel):
        needs_patches = False

        def encode(self, patches, which=OUTPUTS):
            raise AssertionError("a model without patches is never asked to encode")

    rm, start, goal = hand_graph()
    tc = TripleCosts(FLAT, rm, Flat(), None, 0, start, 0.0)
    tc.on_push(np.array([0, 1], np.int64), np.array([1.0, 2.0]))
    ctx = tc.contexts(np.array([0, 1, 2]))
    assert ctx.shape == (1, 0) and ctx.dtype == np.float32 and tc.n_ctx == 0 and tc.encode_s == 0.0


def test_triple_costs_costs_keep_and_model_inputs(monkeypatch):
    """(energy J, time s, −log p) per transition, −log p with p clipped to [1e-300, 1]; ``keep`` p ≥ threshold
    (equality kept); the model gets the contexts of the source states, the features [Δd, δ, sin δ, cos δ], the
    edges' obstacle sizes and every output."""
    monkeypatch.setattr(pareto, "extract_patches", fake_patches)
    rm, start, goal = hand_graph()
    p = [0.5, 0.49, 1.0, 0.0, 1.5]
    m = PoseModel(p=p)
    tc = TripleCosts(FLAT, rm, m, 0.5, 0, start, 0.0)
    states, es, delta = np.array([START, START, SP, SP, SQ]), np.array([SP, SQ, PQ, PG, QG]), \
        np.array([0.1, -0.2, -1.2, -0.3, 0.4])
    cost, keep = tc(states, es, delta)
    assert keep.tolist() == [True, False, True, False, True]
    length = rm.length[es]
    assert np.allclose(cost[:, 0], 10.0 * length.astype(np.float32) + 1.0)
    assert np.allclose(cost[:, 1], length.astype(np.float32) + 0.5)
    assert cost[:, 2].tolist() == pytest.approx([0.6931471805599453, 0.7133498878774648, 0.0, 690.7755278982137,
                                                 0.0])
    assert cost.dtype == np.float64 and cost.shape == (5, 3)
    seen = m.seen[-1]
    assert seen["which"] == OUTPUTS
    assert np.allclose(seen["ctx"], [pose(rm, start, 0.0, s) for s in states.tolist()], atol=1e-6)
    assert np.allclose(seen["features"], np.c_[length, delta, np.sin(delta), np.cos(delta)], atol=1e-6)
    assert np.array_equal(seen["obstacles"], rm.obstacles[es])
    _, keep_all = TripleCosts(FLAT, rm, PoseModel(p=p), None, 0, start, 0.0)(states, es, delta)
    assert keep_all.tolist() == [True] * 5


def test_triple_costs_encode_time(monkeypatch):
    monkeypatch.setattr(pareto, "extract_patches", fake_patches)
    rm, start, goal = hand_graph()
    tc = TripleCosts(FLAT, rm, PoseModel(sleep_s=0.02), None, 0, start, 0.0)
    t0 = time.perf_counter()
    tc.contexts(np.array([0]))
    tc.contexts(np.array([1]))
    wall = time.perf_counter() - t0
    assert 0.04 <= tc.encode_s <= wall


# ---- plan_pareto ---------------------------------------------------------------------------------------------------
def _map():
    """5 × 5 m: a 0.12 m block across x ∈ [2, 2.6] for y < 3.6, a 0.9 m wall above it (test_pareto's map)."""
    c = MapCanvas(5.0, 5.0).rect(2.0, 2.6, 0.0, 3.6, 0.12).rect(2.0, 2.6, 3.6, 5.0, 0.9)
    return c.build("wall_block")


Q0 = dict(start=(0.5, 2.5, 7.0), goal=(4.5, 2.5), samples=60, seed=1, heading_bins=0)

STATS_KEYS = {"sampling_s", "node_generation_s", "cost_evaluation_s", "search_s", "total_s", "patch_encoding_s",
              "nodes", "crossing_samples", "edges", "states", "expansions", "transitions_evaluated",
              "patches_encoded", "heading_bins", "free_fraction", "unknown_cells", "labels", "front_size",
              "pareto_epsilon"}


class Counting:
    """Wraps a cost model: counts encoded rows and evaluated transitions, sleeps per call."""

    def __init__(self, model, sleep_s: float):
        self.m, self.sleep_s = model, sleep_s
        self.needs_patches, self.lb_energy_per_m, self.lb_time_per_m = \
            model.needs_patches, model.lb_energy_per_m, model.lb_time_per_m
        self.rows = self.encodes = self.transitions = self.calls = 0

    def encode(self, patches, which=OUTPUTS):
        self.rows += len(patches)
        self.encodes += 1
        time.sleep(self.sleep_s)
        return self.m.encode(patches, which)

    def transition_costs(self, ctx, features, obstacles, which=OUTPUTS):
        self.transitions += len(features)
        self.calls += 1
        time.sleep(self.sleep_s)
        return self.m.transition_costs(ctx, features, obstacles, which)

    def info(self):
        return self.m.info()


@pytest.fixture(scope="module")
def spy_run(predicted, cap):
    """One learned-model plan_pareto run (the random provisional net) with the search call recorded."""
    mp = pytest.MonkeyPatch()
    calls = []
    real = pareto.pareto_search

    def spy(rm, start, sh, goal_ok, h, evaluate, epsilon=0.0, deadline=None, on_push=None, max_labels=0):
        calls.append(dict(rm=rm, start=start, sh=sh, goal_ok=goal_ok, h=h, evaluate=evaluate, epsilon=epsilon,
                          deadline=deadline, on_push=on_push, max_labels=max_labels, t=time.perf_counter()))
        return real(rm, start, sh, goal_ok, h, evaluate, epsilon, deadline, on_push=on_push, max_labels=max_labels)

    mp.setattr(pareto, "pareto_search", spy)
    model = Counting(predicted, 0.002)
    t0 = time.perf_counter()
    q = PlanQuery(**Q0, goal_heading=0.0, time_budget_s=20.0)
    res = plan_pareto(_map(), cap, model, q, max_plans=4, epsilon=0.02)
    wall = time.perf_counter() - t0
    mp.undo()
    return res, calls[0], model, q, t0, wall


def test_plan_pareto_learned_wiring(spy_run, predicted):
    res, call, model, q, t0, wall = spy_run
    rm, goal = call["rm"], call["rm"].n_nodes - 1
    assert call["start"] == rm.n_nodes - 2 and call["sh"] == pytest.approx(7.0 - 2 * np.pi)
    assert np.array_equal(call["goal_ok"], goal_states(rm, goal, 0.0))
    h = call["h"]
    assert np.array_equal(h[:, 0], backward_dijkstra(rm, goal, predicted.lb_energy_per_m))
    assert np.array_equal(h[:, 1], backward_dijkstra(rm, goal, predicted.lb_time_per_m))
    assert np.array_equal(h[:, 2], backward_dijkstra(rm, goal, 0.0))  # −log success: no bound but 0
    assert call["epsilon"] == 0.02 and call["max_labels"] == 3_000_000
    assert call["deadline"] == pytest.approx(t0 + 20.0, abs=1.0)
    assert call["on_push"] is not None and call["on_push"].__self__ is call["evaluate"]
    assert isinstance(call["evaluate"], TripleCosts)


def test_plan_pareto_learned_members(spy_run):
    res, call, model, q, t0, wall = spy_run
    rm = call["rm"]
    assert 1 <= len(res.plans) <= 4 and res.front_size >= len(res.plans)
    for p in res.plans:
        assert p.stats is res.stats
        wp = p.waypoints
        assert wp[0] == (0.5, 2.5, pytest.approx(7.0 - 2 * np.pi))
        assert wp[-1][:2] == (4.5, 2.5)  # the goal node
        assert abs(wp[-1][2]) <= np.deg2rad(15.0) + 1e-9  # arrives facing the goal heading 0
        assert len(wp) == len(p.energy_j) + 1 == len(p.time_s) + 1 == len(p.success_p) + 1 >= 3
        for (x0, y0, _), (x1, y1, psi) in zip(wp[:-1], wp[1:]):  # each waypoint the end of an edge, facing along it
            assert psi == pytest.approx(np.arctan2(y1 - y0, x1 - x0), abs=1e-9)
            d = np.hypot(x1 - x0, y1 - y0)
            assert 0.5 - 1e-9 <= d <= 2.5 + 1e-9
            assert np.any((np.abs(rm.xy[:, 0] - x1) < 1e-12) & (np.abs(rm.xy[:, 1] - y1) < 1e-12))
        assert p.objective_cost == pytest.approx(sum(p.energy_j)) and p.objective_cost != pytest.approx(
            sum(p.time_s))
        assert all(0.0 < s <= 1.0 for s in p.success_p)
    e = [p.objective_cost for p in res.plans]
    assert e == sorted(e)


def test_plan_pareto_learned_stats(spy_run):
    res, call, model, q, t0, wall = spy_run
    st, rm = res.stats, call["rm"]
    assert set(st) == STATS_KEYS
    assert st["nodes"] == rm.n_nodes and st["edges"] == rm.n_edges and st["states"] == rm.n_edges + 1
    assert st["heading_bins"] == 0 and st["pareto_epsilon"] == 0.02 and st["unknown_cells"] == 0
    assert st["front_size"] == res.front_size and st["labels"] >= st["expansions"] > 0
    assert st["patches_encoded"] == model.rows > 0 and model.encodes >= 2
    assert st["transitions_evaluated"] == model.transitions
    assert isinstance(st["crossing_samples"], int) and 0.0 < st["free_fraction"] < 1.0
    for k in ("sampling_s", "node_generation_s", "cost_evaluation_s", "search_s", "patch_encoding_s"):
        assert isinstance(st[k], float) and st[k] >= 0.0, k
    assert st["patch_encoding_s"] >= 0.002 * model.encodes
    assert st["cost_evaluation_s"] >= 0.002 * model.calls + st["patch_encoding_s"]
    assert st["sampling_s"] + st["node_generation_s"] + st["cost_evaluation_s"] + st["search_s"] <= st["total_s"]
    assert st["total_s"] <= wall


def test_plan_pareto_default_max_plans(cap, analytical, monkeypatch):
    """max_plans defaults to 10 (the API's default): the spread subset is asked for 10 of the front."""
    asked = []
    real = pareto.select_spread
    monkeypatch.setattr(pareto, "select_spread", lambda costs, k: asked.append(k) or real(costs, k))
    res = plan_pareto(_map(), cap, analytical, PlanQuery(**Q0))
    assert asked == [10] and len(res.plans) == min(10, res.front_size) >= 1
    assert res.stats["unknown_cells"] == 0 and res.stats["pareto_epsilon"] == 0.0


def test_plan_pareto_unknown_cells_counted(cap, analytical):
    from s3d_shared.terrain import TerrainMap

    t = _map()
    h = np.array(t.heights, float)
    h[:3, :3] = np.nan  # 9 unknown cells in a corner, away from start and goal
    res = plan_pareto(TerrainMap(h, t.resolution, t.origin, name="corner"), cap, analytical, PlanQuery(**Q0),
                      max_plans=1)
    assert res.stats["unknown_cells"] == 9 and len(res.plans) == 1


def test_plan_pareto_obstacle_avoidance_has_no_way_round(cap, analytical):
    """The baseline planner may not cross any obstacle; the block and the wall close the map: no path."""
    with pytest.raises(PlanError) as e:
        plan_pareto(_map(), cap, analytical, PlanQuery(**Q0, planner="obstacle_avoidance"))
    assert e.value.code == "no_valid_path" and e.value.status == 422
    assert e.value.detail == ("the goal is not connected to the start on the roadmap (walls, untraversable "
                              "obstacles, or too few samples)")


def test_plan_pareto_error_translations(cap, analytical, monkeypatch):
    q = PlanQuery(**Q0)
    with pytest.raises(PlanError) as e:  # a success threshold nothing meets
        plan_pareto(_map(), cap, analytical, PlanQuery(**Q0, success_threshold=1.0))
    assert (e.value.code, e.value.status) == ("no_valid_path", 422)
    assert e.value.detail == ("no sequence of allowed transitions reaches the goal (turn, patch, traversability "
                              "or success-threshold limits)")
    with pytest.raises(PlanError) as e:
        plan_pareto(_map(), cap, analytical, PlanQuery(**{**Q0, "time_budget_s": 1e-9}))
    assert (e.value.code, e.value.status) == ("timeout", 504)
    assert e.value.detail == "node generation exceeded the time budget of 0.0 s"

    def raised(attr: str, exc: Exception, query: PlanQuery) -> PlanError:
        """The PlanError plan_pareto raises when ``pareto.<attr>`` raises ``exc``."""
        def boom(*a, **k):
            raise exc

        with monkeypatch.context() as mp:
            mp.setattr(pareto, attr, boom)
            with pytest.raises(PlanError) as e:
                plan_pareto(_map(), cap, analytical, query)
        return e.value

    err = raised("build_roadmap", RoadmapTooLarge("2000000 candidate pairs"), q)
    assert (err.code, err.status) == ("roadmap_too_large", 422)
    assert err.detail == "2000000 candidate pairs: use fewer samples for this map"
    err = raised("pareto_search", SearchTimeout(), PlanQuery(**{**Q0, "time_budget_s": 12.0}))
    assert (err.code, err.status) == ("timeout", 504)
    assert err.detail == "the Pareto search exceeded its time budget of 12.0 s"
    err = raised("pareto_search", pareto.LabelLimit(), q)
    assert (err.code, err.status) == ("front_too_large", 422)
    assert err.detail == "the Pareto search passed 3000000 labels: use fewer samples or pareto_epsilon > 0"
