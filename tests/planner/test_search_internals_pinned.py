"""search.py's parts pinned with literal expectations on small hand-built roadmaps (issue 18): the backward
heuristic, the goal states, what the search reports (path, per-step costs, transitions costed, time in the cost
model) and that a per-state heuristic is the one it uses."""

from __future__ import annotations

import time

import numpy as np
import pytest

from s3d_planner.core.roadmap import Roadmap
from s3d_planner.core.search import NoPath, astar, backward_dijkstra, goal_states


def _roadmap(xy: list[tuple[float, float]], edges: list[tuple[int, int]]) -> Roadmap:
    """Nodes and directed edges (CSR by source; headings and lengths from the geometry)."""
    xy_a = np.array(xy, np.float64)
    e = np.array(sorted(edges), np.int64)
    src, dst = e[:, 0], e[:, 1]
    d = xy_a[dst] - xy_a[src]
    return Roadmap(xy=xy_a, src=src, dst=dst, length=np.hypot(d[:, 0], d[:, 1]),
                   heading=np.arctan2(d[:, 1], d[:, 0]), dx=d[:, 0], dy=d[:, 1],
                   obstacles=np.zeros((len(src), 4)),
                   out_ptr=np.searchsorted(src, np.arange(len(xy_a) + 1)).astype(np.int64))


#: 0 → 1 → 2 → 3 along y = 0 (1 m apart), a detour 1 → 4 → 3 above it (√2 + √2 m), 3 → 0 back, and 5 that nothing
#: leaves toward the goal (5 → 0 only).
LINE = _roadmap([(0, 0), (1, 0), (2, 0), (3, 0), (2, 1), (0, 1)],
                [(0, 1), (1, 2), (2, 3), (1, 4), (4, 3), (3, 0), (5, 0)])


def test_backward_dijkstra_is_the_lower_bound_times_the_directed_distance():
    h = backward_dijkstra(LINE, 3, 2.5)
    assert h.tolist() == pytest.approx([7.5, 5.0, 2.5, 0.0, 2.5 * np.sqrt(2), 10.0])
    assert backward_dijkstra(LINE, 5, 2.5).tolist() == [np.inf] * 5 + [0.0]  # edges are walked one way only


def test_goal_states_are_the_edges_into_the_goal_facing_its_heading():
    e = {(int(s), int(d)): i for i, (s, d) in enumerate(zip(LINE.src, LINE.dst))}
    into3 = np.zeros(LINE.n_edges + 1, bool)
    into3[[e[2, 3], e[4, 3]]] = True
    assert goal_states(LINE, 3).tolist() == into3.tolist()  # and never the virtual start (the last state)
    facing_east = np.zeros(LINE.n_edges + 1, bool)
    facing_east[e[2, 3]] = True
    assert goal_states(LINE, 3, goal_heading=0.0).tolist() == facing_east.tolist()
    # 4 → 3 faces −45°: outside a 15° tolerance of east, inside it of −40°
    into_from_4 = np.zeros(LINE.n_edges + 1, bool)
    into_from_4[e[4, 3]] = True
    assert goal_states(LINE, 3, goal_heading=np.deg2rad(-40.0)).tolist() == into_from_4.tolist()
    assert not goal_states(LINE, 0)[-1] and not goal_states(LINE, 1, 0.0)[-1]


class Counting:
    """Cost = edge length + 1 per transition (+ 0.5 per radian turned); records every row it is asked for and
    sleeps ``pause_s`` per call, so the time the search books to the cost model has a floor."""

    def __init__(self, rm: Roadmap, pause_s: float = 0.002) -> None:
        self.rm, self.pause_s, self.rows, self.calls = rm, pause_s, 0, 0

    def __call__(self, s, e, d):
        self.calls += 1
        self.rows += len(e)
        time.sleep(self.pause_s)
        return self.rm.length[e] + 1.0 + 0.5 * np.abs(d), np.ones(len(e), bool)


def _grid(n: int = 7, step: float = 1.0) -> Roadmap:
    """An n × n grid with edges both ways to the 4- and 8-neighbours."""
    xy = [(i * step, j * step) for j in range(n) for i in range(n)]
    edges = []
    for j in range(n):
        for i in range(n):
            for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
                a, b = i + di, j + dj
                if 0 <= a < n and 0 <= b < n:
                    edges += [(j * n + i, b * n + a), (b * n + a, j * n + i)]
    return _roadmap(xy, edges)


def test_the_result_reports_its_path_step_costs_transitions_and_cost_time():
    rm = _grid()
    goal = rm.n_nodes - 1
    ev = Counting(rm)
    t0 = time.perf_counter()
    r = astar(rm, 0, 0.0, goal, backward_dijkstra(rm, goal, 1.0), 1.0, ev, batch=4, lb_per_m=1.0)
    wall = time.perf_counter() - t0
    assert r.states[0] == -1  # the virtual start
    path = r.states[1:]
    assert [int(rm.src[path[0]])] + [int(rm.dst[s]) for s in path] == [0, 8, 16, 24, 32, 40, 48]  # the diagonal
    assert r.step_costs == pytest.approx([np.sqrt(2) + 1.0 + (0.5 * np.pi / 4 if k == 0 else 0.0)
                                          for k in range(6)])
    assert r.total_cost == pytest.approx(sum(r.step_costs))
    assert r.stats.transitions == ev.rows and ev.calls > 2  # every row costed, summed over several batches
    assert ev.calls * ev.pause_s <= r.stats.cost_eval_s <= wall
    assert r.stats.expansions > 0


def test_a_per_state_heuristic_replaces_the_node_heuristic():
    rm = _grid()
    goal = rm.n_nodes - 1
    h = backward_dijkstra(rm, goal, 1.0)
    plain = astar(rm, 0, 0.0, goal, h, 1.0, Counting(rm, 0.0), batch=1, lb_per_m=1.0)
    node_of = np.append(rm.dst, 0)
    same = astar(rm, 0, 0.0, goal, np.zeros(rm.n_nodes), 1.0, Counting(rm, 0.0), batch=1, lb_per_m=1.0,
                 h_state=h[node_of])
    assert same.states == plain.states and same.stats.expansions == plain.stats.expansions
    # an inadmissible per-state heuristic that makes the diagonal's states look costly sends the search around
    bad = h[node_of].copy()
    bad[plain.states[2:-1]] = 1e6
    around = astar(rm, 0, 0.0, goal, h, 1.0, Counting(rm, 0.0), batch=1, lb_per_m=1.0, h_state=bad)
    assert around.states != plain.states and around.total_cost > plain.total_cost


def test_no_edge_into_the_goal_is_no_path():
    with pytest.raises(NoPath):
        astar(LINE, 0, 0.0, 5, backward_dijkstra(LINE, 5, 1.0), 1.0, Counting(LINE, 0.0))


def test_a_roadmap_holds_the_dtypes_the_kernels_take():
    """Fields given as int32 / float32 become int64 / float64 (the search hands them to numba as they are);
    the obstacle features keep theirs."""
    rm = Roadmap(xy=np.zeros((2, 2), np.float32), src=np.array([0], np.int32), dst=np.array([1], np.int32),
                 length=np.ones(1, np.float32), heading=np.zeros(1, np.float32), dx=np.ones(1, np.float32),
                 dy=np.zeros(1, np.float32), obstacles=np.zeros((1, 4), np.float32),
                 out_ptr=np.array([0, 1, 1], np.int32))
    assert {k: getattr(rm, k).dtype for k in ("src", "dst", "out_ptr")} == dict.fromkeys(("src", "dst", "out_ptr"),
                                                                                        np.dtype(np.int64))
    floats = ("xy", "length", "heading", "dx", "dy")
    assert {k: getattr(rm, k).dtype for k in floats} == dict.fromkeys(floats, np.dtype(np.float64))
    assert rm.obstacles.dtype == np.float32
    assert all(getattr(rm, k).flags.c_contiguous for k in (*floats, "src", "dst", "out_ptr"))


@pytest.mark.parametrize("n", [300, 40_000])
def test_incoming_edges_in_stable_order_beyond_int16_node_ids(n):
    """in_edges sorts by destination with int16 keys when node ids fit (a radix sort): past 32767 nodes it must not."""
    from s3d_planner.core.search import in_edges

    rng = np.random.default_rng(3)
    src = np.sort(rng.integers(0, n, 3 * n))
    dst = rng.integers(0, n, 3 * n)
    rm = Roadmap(xy=np.zeros((n, 2)), src=src, dst=dst, length=np.ones(3 * n), heading=np.zeros(3 * n),
                 dx=np.ones(3 * n), dy=np.zeros(3 * n), obstacles=np.zeros((3 * n, 4), np.float32),
                 out_ptr=np.searchsorted(src, np.arange(n + 1)))
    in_ptr, in_src, order = in_edges(rm)
    ref = sorted(range(3 * n), key=lambda e: (int(dst[e]), e))  # by destination, then edge id (stable)
    assert order.tolist() == ref
    assert in_src.tolist() == src[ref].tolist()
    assert in_ptr.tolist() == [0, *np.cumsum(np.bincount(dst, minlength=n)).tolist()]


def test_the_start_transitions_are_costed_in_the_first_batch_and_never_again():
    """The search costs, in its first evaluation, every transition the rules allow from the virtual start and
    from each start edge it may take (the turn and patch rules written out: tests/planner/bruteforce.py)."""
    from s3d_shared.geometry import to_local, wrap_angle

    from .bruteforce import MAX_TURN_RAD, in_patch

    rm = _grid()
    goal, start, start_state = rm.n_nodes - 1, 8, rm.n_edges  # start at (1, 1), facing +x
    node_of = np.append(rm.dst, start)
    heading_of = np.append(rm.heading, 0.0)

    def allowed(s: int) -> list[int]:
        n, psi = int(node_of[s]), float(heading_of[s])
        x, y = rm.xy[n]
        out = []
        for e in range(rm.out_ptr[n], rm.out_ptr[n + 1]):
            fwd, left = to_local(rm.xy[rm.dst[e], 0], rm.xy[rm.dst[e], 1], x, y, psi)
            if abs(wrap_angle(rm.heading[e] - psi)) <= MAX_TURN_RAD + 1e-12 and in_patch(fwd, left):
                out.append(e)
        return out

    calls: list[set[tuple[int, int]]] = []

    def ev(s, e, d):
        calls.append(set(zip(s.tolist(), e.tolist(), strict=True)))
        return rm.length[e] + 1.0, np.ones(len(e), bool)

    astar(rm, start, 0.0, goal, backward_dijkstra(rm, goal, 1.0), 1.0, ev, lb_per_m=1.0)
    first_hop = allowed(start_state)
    expected = {(start_state, e) for e in first_hop} | {(s, e) for s in first_hop for e in allowed(s)}
    assert len(first_hop) == 5  # east, north-east, north, south-east, south: not the three behind
    assert calls[0] == expected
    assert all(not (c & expected) for c in calls[1:]) and len(calls) > 1


def test_patch_contexts_by_heading_bin_or_by_state():
    """A transition reads the patch of its (node, nearest heading bin) context; with 0 bins, of its own state."""
    from s3d_planner.core.evaluate import context_keys

    rm = LINE  # headings: 0 (0->1, 1->2, 2->3), 45 deg (1->4), -45 deg (4->3), 180 deg (3->0), -90 deg (5->0)
    key, node, heading = context_keys(rm, 5, np.deg2rad(100.0), 4)  # bins at -180, -90, 0, 90 deg
    assert node.tolist() == [n for n in range(6) for _ in range(4)]
    assert np.rad2deg(heading).tolist() == pytest.approx([-180.0, -90.0, 0.0, 90.0] * 6)
    e = {(int(s), int(d)): i for i, (s, d) in enumerate(zip(rm.src, rm.dst, strict=True))}
    # +-45 deg lie halfway between two bins and round up (to 90 and to 0 deg); 180 deg wraps to the -180 bin
    want = {e[0, 1]: 1 * 4 + 2, e[1, 2]: 2 * 4 + 2, e[2, 3]: 3 * 4 + 2, e[1, 4]: 4 * 4 + 3,
            e[4, 3]: 3 * 4 + 2, e[3, 0]: 0 * 4 + 0, e[5, 0]: 0 * 4 + 1}
    assert [int(key[i]) for i in range(rm.n_edges)] == [want[i] for i in range(rm.n_edges)]
    assert int(key[-1]) == 5 * 4 + 3  # the virtual start at node 5, 100 deg: the 90 deg bin
    key0, node0, heading0 = context_keys(rm, 5, 1.0, 0)
    assert key0.tolist() == list(range(rm.n_edges + 1))
    assert node0.tolist() == [*rm.dst.tolist(), 5] and heading0.tolist() == [*rm.heading.tolist(), 1.0]
