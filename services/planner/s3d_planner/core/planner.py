"""The planning pipeline: sample → roadmap (node generation) → lazy batched cost evaluation inside A* → plan.

Cost evaluation design: costs are computed lazily, only for the successors of states A* expands. The learned
model is factored (``PredictedCostModel.encode`` / ``transition_costs``): the CNN runs once per patch context,
a (node, quantised heading) pair, in batches of up to ``ENCODE_BATCH`` contexts (the popped state's plus the
contexts of states pushed since the last batch), and the small per-transition MLP runs in numpy for each
expansion's successors. ``heading_bins = 0`` uses each state's exact heading (the exact reference).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from s3d_shared.capability import CapabilitySpec
from s3d_shared.costs.base import edge_features
from s3d_shared.geometry import wrap_angle
from s3d_shared.patch import extract_patches
from s3d_shared.terrain import TerrainMap
from s3d_planner.core.roadmap import Roadmap, build_roadmap
from s3d_planner.core.sampling import free_mask, in_mask, occupancy, sample_nodes
from s3d_planner.core.search import NoPath, SearchTimeout, astar, backward_dijkstra

ENCODE_BATCH = 2048
OBJECTIVE_OUTPUT = {"energy": "energy_j", "time": "time_s", "success": "success_p"}


class PlanError(Exception):
    """A request that cannot be planned; ``code`` is the stable problem code."""

    def __init__(self, code: str, detail: str, status: int = 422) -> None:
        super().__init__(detail)
        self.code, self.detail, self.status = code, detail, status


@dataclass(frozen=True)
class PlanQuery:
    start: tuple[float, float, float]
    goal: tuple[float, float]
    goal_heading: float | None = None
    objective: str = "energy"
    success_threshold: float | None = None
    planner: str = "s3d"
    heuristic_weight: float = 1.0
    samples: int = 1000
    seed: int = 0
    heading_bins: int = 32
    time_budget_s: float = 30.0


@dataclass
class PlanResult:
    """Waypoints (x, y, heading) from start to goal, per-edge predicted costs and the thesis's stats columns."""

    waypoints: list[tuple[float, float, float]]
    energy_j: list[float]
    time_s: list[float]
    success_p: list[float]
    objective_cost: float
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def totals(self) -> dict[str, float]:
        return {"energy_j": float(sum(self.energy_j)), "time_s": float(sum(self.time_s)),
                "success_p": float(np.prod(self.success_p)) if self.success_p else 1.0}


def check_endpoint(terrain: TerrainMap, cap: CapabilitySpec, x: float, y: float, which: str) -> None:
    """Raise ``PlanError`` (``{which}_outside_map`` / ``{which}_occupied``) for a bad start or goal."""
    if not bool(terrain.contains(x, y)):
        raise PlanError(f"{which}_outside_map", f"{which} ({x:.3f}, {y:.3f}) lies outside the map extent "
                        f"{tuple(round(v, 3) for v in terrain.extent)}")
    occupied, _ = occupancy(terrain, cap)
    if bool(in_mask(terrain, occupied, np.array([x]), np.array([y]))[0]):
        raise PlanError(f"{which}_occupied", f"{which} ({x:.3f}, {y:.3f}) is on a wall or in a gap")


class _CostEvaluator:
    """Lazily evaluates the objective cost of candidate transitions (see the module docstring)."""

    def __init__(self, terrain: TerrainMap, rm: Roadmap, model: Any, objective: str, threshold: float | None,
                 heading_bins: int, start_heading: float) -> None:
        self.terrain, self.rm, self.model = terrain, rm, model
        out = OBJECTIVE_OUTPUT[objective]
        self.objective = objective
        self.threshold = threshold
        which = {out}
        if threshold is not None:
            which.add("success_p")
        self.which = tuple(sorted(which))
        self.out = out
        self.bins = heading_bins
        self.start_heading = start_heading
        self.ctx_row: dict[int, int] = {}
        self.ctx = np.zeros((0, 0), np.float32)
        self.pending: dict[int, tuple[int, float]] = {}
        self.encode_s = 0.0
        self.patches = 0

    def _key(self, state: int, node: int, heading: float) -> tuple[int, float]:
        if self.bins <= 0:
            return state, heading
        b = int(np.floor((heading + np.pi) / (2 * np.pi) * self.bins + 0.5)) % self.bins
        return node * self.bins + b, -np.pi + b * 2 * np.pi / self.bins

    def _encode(self, keys: list[int], poses: list[tuple[int, float]]) -> None:
        t0 = time.perf_counter()
        nodes = np.array([p[0] for p in poses])
        heads = np.array([p[1] for p in poses])
        patches = extract_patches(self.terrain, self.rm.xy[nodes, 0], self.rm.xy[nodes, 1], heads)
        new = self.model.encode(patches)
        base = len(self.ctx_row)
        self.ctx = new if base == 0 else np.concatenate([self.ctx, new])
        for i, k in enumerate(keys):
            self.ctx_row[k] = base + i
            self.pending.pop(k, None)
        self.patches += len(keys)
        self.encode_s += time.perf_counter() - t0

    def context(self, state: int, node: int, heading: float) -> np.ndarray:
        """(1, C) patch context of the robot at ``node`` facing ``heading``."""
        if not self.model.needs_patches:
            return np.zeros((1, 0), np.float32)
        key, qh = self._key(state, node, heading)
        row = self.ctx_row.get(key)
        if row is None:
            keys = [key] + [k for k in list(self.pending)[-(ENCODE_BATCH - 1):] if k != key]
            poses = [(node, qh)] + [self.pending[k] for k in keys[1:]]
            self._encode(keys, poses)
            row = self.ctx_row[key]
        return self.ctx[row:row + 1]

    def note_pushed(self, states: np.ndarray) -> None:
        """Remember contexts of newly pushed states so they are encoded in the next batch."""
        if not self.model.needs_patches:
            return
        for s in states.tolist():
            node, heading = int(self.rm.dst[s]), float(self.rm.heading[s])
            key, qh = self._key(s, node, heading)
            if key not in self.ctx_row and key not in self.pending:
                self.pending[key] = (node, qh)

    def outputs(self, state: int, node: int, heading: float, es: np.ndarray, delta: np.ndarray,
                which: tuple[str, ...]) -> dict[str, np.ndarray]:
        ctx = self.context(state, node, heading)
        feats = edge_features(self.rm.length[es], delta)
        if ctx.shape[1]:
            ctx = np.broadcast_to(ctx, (len(es), ctx.shape[1]))
        return self.model.transition_costs(ctx, feats, self.rm.obstacles[es], which)

    def __call__(self, state: int, node: int, heading: float, es: np.ndarray,
                 delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o = self.outputs(state, node, heading, es, delta, self.which)
        keep = np.ones(len(es), bool)
        if self.threshold is not None:
            keep = o["success_p"] >= self.threshold
        cost = -np.log(o["success_p"]) if self.out == "success_p" else o[self.out]
        self.note_pushed(es[keep])
        return cost, keep


def plan(terrain: TerrainMap, cap: CapabilitySpec, model: Any, q: PlanQuery) -> PlanResult:
    """Plan from ``q.start`` to ``q.goal``; raises ``PlanError`` with a stable code on failure."""
    t_begin = time.perf_counter()
    deadline = t_begin + q.time_budget_s
    sx, sy, sh = q.start
    gx, gy = q.goal
    check_endpoint(terrain, cap, sx, sy, "start")
    check_endpoint(terrain, cap, gx, gy, "goal")
    if np.hypot(gx - sx, gy - sy) < 1e-6:
        raise PlanError("start_is_goal", "start and goal coincide")

    t0 = time.perf_counter()
    samples, n_cross = sample_nodes(terrain, cap, q.samples, q.seed)
    t_sampling = time.perf_counter() - t0

    t0 = time.perf_counter()
    xy = np.concatenate([samples, [[sx, sy], [gx, gy]]])
    start, goal = len(xy) - 2, len(xy) - 1
    rm = build_roadmap(terrain, xy, cap, baseline=(q.planner == "obstacle_avoidance"))
    lb = {"energy": model.lb_energy_per_m, "time": model.lb_time_per_m, "success": 0.0}[q.objective]
    h = backward_dijkstra(rm, goal, lb)
    t_nodegen = time.perf_counter() - t0
    if not np.isfinite(h[start]):
        raise PlanError("no_valid_path", "the goal is not connected to the start on the roadmap "
                        "(walls, untraversable obstacles, or too few samples)")

    evaluator = _CostEvaluator(terrain, rm, model, q.objective, q.success_threshold, q.heading_bins, sh)
    t0 = time.perf_counter()
    try:
        res = astar(rm, start, float(wrap_angle(sh)), goal, h, q.heuristic_weight, evaluator,
                    goal_heading=q.goal_heading, deadline=deadline)
    except SearchTimeout:
        raise PlanError("timeout", f"planning exceeded its time budget of {q.time_budget_s:.1f} s",
                        status=504) from None
    except NoPath:
        raise PlanError("no_valid_path", "no sequence of allowed transitions reaches the goal "
                        "(turn, patch, traversability or success-threshold limits)") from None
    t_search_total = time.perf_counter() - t0

    # report all three predicted costs of the chosen transitions
    waypoints = [(float(sx), float(sy), float(wrap_angle(sh)))]
    energy, tsec, succ = [], [], []
    prev_state, prev_node, prev_heading = rm.n_edges, start, float(wrap_angle(sh))
    for s in res.states[1:]:
        delta = np.array([float(wrap_angle(rm.heading[s] - prev_heading))])
        o = evaluator.outputs(prev_state, prev_node, prev_heading, np.array([s]), delta,
                              ("energy_j", "success_p", "time_s"))
        energy.append(float(o["energy_j"][0]))
        tsec.append(float(o["time_s"][0]))
        succ.append(float(o["success_p"][0]))
        prev_state, prev_node, prev_heading = s, int(rm.dst[s]), float(rm.heading[s])
        waypoints.append((float(rm.xy[prev_node, 0]), float(rm.xy[prev_node, 1]), prev_heading))

    cost_eval = res.stats.cost_eval_s
    stats = {
        "sampling_s": t_sampling,
        "node_generation_s": t_nodegen,
        "cost_evaluation_s": cost_eval,
        "search_s": t_search_total - cost_eval,
        "total_s": time.perf_counter() - t_begin,
        "patch_encoding_s": evaluator.encode_s,
        "nodes": rm.n_nodes,
        "crossing_samples": n_cross,
        "edges": rm.n_edges,
        "states": rm.n_edges + 1,
        "expansions": res.stats.expansions,
        "transitions_evaluated": res.stats.transitions,
        "patches_encoded": evaluator.patches,
        "heading_bins": q.heading_bins,
        "free_fraction": float(free_mask(terrain, cap).mean()),
    }
    return PlanResult(waypoints=waypoints, energy_j=energy, time_s=tsec, success_p=succ,
                      objective_cost=res.total_cost, stats=stats)
