"""Brute force for the label-setting searches (Pareto fronts, chance constraints): every simple plan of a small
roadmap, with the transition rule written out from the thesis (3.3, Fig 3.8) rather than taken from the rulebook
the searches use."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from hypothesis import strategies as st

from s3d_planner.core.roadmap import build_roadmap
from s3d_shared.capability import PROVISIONAL
from s3d_shared.geometry import to_local, wrap_angle
from s3d_shared.maps import MapCanvas

#: Thesis 3.3 and Fig 3.8 as literals: the turn limit, the goal-heading tolerance and the local patch.
MAX_TURN_RAD = np.deg2rad(120.0)
GOAL_TOL_RAD = np.deg2rad(15.0)
FLAT = MapCanvas(4.0, 4.0).build("flat4")

#: 2 to 6 roadmap points inside the flat map, between the start and the goal of ``small_graph``.
points = st.lists(st.tuples(st.floats(0.8, 3.2), st.floats(1.0, 3.0)), min_size=2, max_size=6)


def in_patch(forward: float, left: float) -> bool:
    return (forward >= -0.688) and (forward < 3.44 - 0.688) and (abs(left) < 2.752 / 2)


def small_graph(pts: list[tuple[float, float]]):
    """A roadmap over ``pts`` plus the start (0.4, 2) and the goal (3.6, 2) (the last two nodes: 3.2 m apart, so a
    plan takes two edges or more) on a flat 4 × 4 m map: (roadmap, start, goal)."""
    xy = np.asarray(list(pts) + [(0.4, 2.0), (3.6, 2.0)], float)
    rm = build_roadmap(FLAT, xy, PROVISIONAL)
    return rm, len(xy) - 2, len(xy) - 1


def simple_plans(rm, start: int, start_heading: float, goal: int, step: Callable[[int, int], np.ndarray | None],
                 dim: int, goal_heading: float | None = None) -> np.ndarray:
    """(N, dim) summed cost vectors of every simple path of states from the virtual start to a goal state (an edge
    into the goal, facing ``goal_heading`` within 15° when given; a plan may pass the goal node at another heading
    and come back), by depth-first search. ``step(state, edge)``: the transition's cost vector, None if forbidden."""
    start_state = rm.n_edges
    found = []

    def pose(s):
        return (rm.xy[start], start_heading) if s == start_state else (rm.xy[rm.dst[s]], rm.heading[s])

    def dfs(s, used, g):
        (x, y), psi = pose(s)
        node = start if s == start_state else rm.dst[s]
        for e in range(rm.n_edges):
            if rm.src[e] != node or e in used:
                continue
            delta = wrap_angle(rm.heading[e] - psi)
            fwd, left = to_local(rm.xy[rm.dst[e], 0], rm.xy[rm.dst[e], 1], x, y, psi)
            if abs(delta) > MAX_TURN_RAD + 1e-12 or not in_patch(fwd, left):
                continue
            c = step(s, e)
            if c is None:
                continue
            gn = g + c
            if rm.dst[e] == goal and (goal_heading is None
                                      or abs(wrap_angle(rm.heading[e] - goal_heading)) <= GOAL_TOL_RAD):
                found.append(gn)  # a goal state ends the plan
                continue
            dfs(e, used | {e}, gn)  # on through the goal node too when not facing the goal heading

    dfs(start_state, frozenset(), np.zeros(dim))
    return np.asarray(found, float).reshape(-1, dim)
