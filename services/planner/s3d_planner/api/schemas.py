"""HTTP wire schemas of the planner API v1 (docs/architecture.md §3.3). Units: m, rad, J, s.

Only the planner's HTTP API (and its stores) use these models, so they live with it; the zenoh wire schemas the
planner shares with the sim are ``s3d_shared.messages``. Request models are strict (``_REQUEST``): no "0.1" → 0.1
or false → 0 coercion, finite numbers only, unknown fields refused; angles within ±``MAX_ANGLE_RAD``.
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from s3d_shared.messages import EdgeRecord
from s3d_shared.rules import SERVICE

#: What every request body model is: strict types, finite numbers, no unknown fields.
_REQUEST = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
#: Headings beyond this are refused (any angle is wrapped, but 1e308 rad has lost its meaning).
MAX_ANGLE_RAD = 100.0

Objective = Literal["energy", "time", "success", "pareto"]
PlannerKind = Literal["s3d", "obstacle_avoidance"]
CostModelKind = Literal["predicted", "analytical"]


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be a finite number")
    return v


class Pose2D(BaseModel):
    """World pose: x, y (m), heading (rad, from +x counter-clockwise)."""

    model_config = _REQUEST
    x: float
    y: float
    heading: float = Field(0.0, ge=-MAX_ANGLE_RAD, le=MAX_ANGLE_RAD)

    _fin = field_validator("x", "y", "heading")(_finite)


class Goal(BaseModel):
    """Goal position (m); ``heading`` (rad) optional: when given, the final approach must face it (±15°)."""

    model_config = _REQUEST
    x: float
    y: float
    heading: float | None = Field(None, ge=-MAX_ANGLE_RAD, le=MAX_ANGLE_RAD)

    _fin = field_validator("x", "y")(_finite)


class MapIn(BaseModel):
    """A map as JSON (``heights`` rows, row 0 = top) or as a base64 PNG with ``z_min``/``z_max``."""

    model_config = _REQUEST
    name: str = Field("", max_length=100)
    resolution: float = Field(ge=0.005, le=1.0, description="m per cell")
    origin: tuple[float, float] = (0.0, 0.0)
    heights: list[list[float | None]] | None = Field(None, description="rows of heights (m), row 0 = top; null = "
                                                     "unknown")
    png_base64: str | None = None
    z_min: float | None = None
    z_max: float | None = None

    @model_validator(mode="after")
    def _one_source(self) -> MapIn:
        if (self.heights is None) == (self.png_base64 is None):
            raise ValueError("give exactly one of heights or png_base64")
        if self.png_base64 is not None and (self.z_min is None or self.z_max is None):
            raise ValueError("a PNG map needs z_min and z_max")
        return self


class MapSummary(BaseModel):
    map_id: str
    name: str
    builtin: bool
    resolution: float
    origin: tuple[float, float]
    shape: tuple[int, int] = Field(description="(rows, cols)")
    extent: tuple[float, float, float, float] = Field(description="(x0, x1, y0, y1) m")
    z_range: tuple[float, float]
    description: str = ""
    unknown_cells: int = Field(0, description="cells with no height (null in heights)")
    suggested_start: Pose2D | None = None
    suggested_goal: Goal | None = None
    cells: int = Field(0, description="height cells (rows × cols); the store is bounded by their total")
    inline: bool = Field(False, description="sent inline with a plan request (kept in the inline pool)")
    cache: dict[str, Any] | None = Field(None, description="the map's planning caches (core/cache.py): bytes, "
                                         "max_bytes, one entry per cached roadmap, hits and misses")


class MapDetail(MapSummary):
    heights: list[list[float | None]]


class MapCreated(BaseModel):
    map_id: str
    summary: MapSummary


class PlanRequest(BaseModel):
    """``POST /v1/plans``. Give ``map_id`` or an inline ``map``."""

    model_config = _REQUEST
    map_id: str | None = None
    map: MapIn | None = None
    start: Pose2D
    goal: Goal
    objective: Objective = "energy"
    success_threshold: float | None = Field(None, ge=0.0, le=1.0)
    planner: PlannerKind = "s3d"
    cost_model: CostModelKind = "predicted"
    heuristic_weight: float = Field(1.0, ge=0.0, le=10.0)
    samples: int = Field(1000, ge=10, le=5000)
    seed: int = Field(0, ge=0, le=2**31 - 1)
    heading_bins: int = Field(32, ge=0, le=360, description="patch-encoder heading quantisation; 0 = exact")
    time_budget_s: float | None = Field(None, gt=0.0, le=300.0)
    unknown: Literal["avoid", "traversable"] = Field(
        "avoid", description="what unknown map cells mean: walls (never stood on or crossed) or the filled ground")
    max_plans: int = Field(10, ge=1, le=50, description="objective pareto: the most plans of the front returned; "
                           "a larger front keeps each objective's best, then the most spread (core/pareto.py)")
    pareto_epsilon: float = Field(0.0, ge=0.0, le=1.0, description="objective pareto: 0 = the exact front; ε > 0 "
                                  "prunes plans within a factor 1 + ε in energy and time and e^-ε in success of "
                                  "one found (every exact front member is ε-dominated by a returned plan)")
    min_success: float | None = Field(None, ge=0.0, le=1.0, description="chance constraint: the plan minimising "
                                      "the objective among those whose predicted success is at least this: "
                                      "σ(a + b·logit Π p) of the calibrated edges with the served plan "
                                      "calibration's min_success_map (GET /v1/models), else Π p; reported as "
                                      "stats.chance.predicted_success (success.p, a model with more features, can "
                                      "differ); none → 422 no_valid_path with best_success (core/chance.py). Exact "
                                      "with heuristic_weight 1, at most w × the optimum above")

    @model_validator(mode="after")
    def _one_map(self) -> PlanRequest:
        if (self.map_id is None) == (self.map is None):
            raise ValueError("give exactly one of map_id or map")
        if self.min_success is not None and self.objective == "pareto":
            raise ValueError("min_success does not apply to objective pareto (every front member carries its "
                             "costs.neg_log_success)")
        return self


class WaypointOut(BaseModel):
    x: float
    y: float
    heading: float


class EdgeCostOut(BaseModel):
    """Predicted cost of the edge from waypoint ``index`` to ``index + 1``."""

    index: int
    length_m: float
    turn_rad: float
    energy_j: float
    time_s: float
    success_p: float


class PlanStats(BaseModel):
    """The thesis's columns (s) and counts."""

    sampling_s: float
    node_generation_s: float
    cost_evaluation_s: float
    search_s: float
    total_s: float
    nodes: int
    states: int
    expansions: int
    edges: int
    transitions_evaluated: int
    patches_encoded: int
    crossing_samples: int
    heading_bins: int
    unknown_cells: int = Field(0, description="cells of the map with no height (planned per the request's unknown)")
    contexts_used: int | None = Field(None, description="patch contexts the search read (encoded or cached)")
    cache: dict[str, Any] | None = Field(None, description="what the map's caches gave this plan: roadmap and "
                                         "heuristic hit or miss, transitions reused, routes (earlier plans to this "
                                         "goal that bounded the search), the caches' bytes")
    labels: int | None = Field(None, description="objective pareto: labels (cost vectors at states) generated")
    front_size: int | None = Field(None, description="objective pareto: plans on the front found (before "
                                   "max_plans)")
    pareto_epsilon: float | None = Field(None, description="objective pareto: the ε the front was searched with")
    chance: dict[str, Any] | None = Field(None, description="min_success: the constraint, whether it changed the plan "
                                          "(binding), the steps run (plan, constrained, most_likely), labels")


class PlanSuccess(BaseModel):
    """The plan's predicted success as served (``s3d_shared.costs.calibration.plan_success``): ``p`` with an
    interval ``low``–``high``. ``method`` ``learned_aggregation``: the plan-level model fitted on executed plans
    (``models/predictors/plan_calibration.json``); the interval is the 95 % Wilson interval of the measured success
    rate of the executed plans predicted in the same bin (``bin``; counting plans). ``edge_product``: Π p of the
    edges; the interval is the range of the plan's success under any dependence between its edges (Fréchet–Hoeffding
    bounds: max(0, 1 − Σ (1 − p_i)) to min p_i). ``edge_product`` is Π p either way. ``min_success`` constrains
    σ(a + b·logit Π p) (the plan calibration's ``product_map``, one feature, so the search stays a budget on
    Σ −log p), reported in ``stats.chance.predicted_success``; the learned aggregation's ``p`` also reads the edge
    count and the weakest edge, so for a plan of many edges it can be lower than that."""

    p: float
    low: float
    high: float
    method: Literal["learned_aggregation", "edge_product"]
    edge_product: float
    bin: dict[str, float] | None = None


class ParetoMember(BaseModel):
    """One plan of a Pareto front: its own ``plan_id`` (stored, so it can be fetched and executed), path, predicted
    per-edge and total costs, and ``costs``, the search's objective vector (``energy_j``, ``time_s``,
    ``neg_log_success`` = −log Π success_p)."""

    plan_id: str
    waypoints: list[WaypointOut]
    edges: list[EdgeCostOut]
    totals: dict[str, float]
    costs: dict[str, float]
    success: PlanSuccess | None = None


class PlanOut(BaseModel):
    """A plan. With ``objective: "pareto"`` the plan is the front's least-energy member and ``front`` lists every
    returned member (sorted by energy, the first being this plan), each a plan of its own."""

    plan_id: str
    map_id: str
    created_at: float
    request: dict[str, Any]
    waypoints: list[WaypointOut]
    edges: list[EdgeCostOut]
    energy_j: list[float]
    time_s: list[float]
    success_p: list[float]
    totals: dict[str, float]
    objective_cost: float
    stats: PlanStats
    cost_model: dict[str, Any]
    capability: dict[str, Any]
    front: list[ParetoMember] | None = None
    success: PlanSuccess | None = Field(None, description="predicted plan success with an interval (PlanSuccess); "
                                        "absent on plans stored before it existed")


class ReplanOptions(BaseModel):
    """Closed-loop execution: when trial 0's edge times out or its trunk strays more than ``deviation_m`` from the
    edge, the robot is held where it stands and the planner replans from that pose (same map, objective and
    options; the transition that failed avoided), up to ``max_replans`` times. Needs ``trials: 1``."""

    model_config = _REQUEST
    max_replans: int = Field(3, ge=0, le=20)
    on: list[Literal["timeout", "deviation"]] = Field(default_factory=lambda: ["timeout", "deviation"],
                                                      min_length=1, max_length=2)
    deviation_m: float = Field(1.0, gt=0.0, le=10.0, description="m from the edge's segment (with on: deviation)")


class ReplanRecord(BaseModel):
    """One replan of a closed-loop execution: what failed (``cause``: timeout | deviation, on edge ``edge`` of plan
    ``failed_plan_id``, robot at ``pose`` [x, y, yaw]) and the plan that continued (``plan_id``; None with
    ``error`` when replanning failed), ``planning_s`` wall seconds."""

    cause: str
    edge: int | None = None
    failed_plan_id: str
    pose: list[float]
    plan_id: str | None = None
    planning_s: float = 0.0
    error: str = ""


class ExecutionRequest(BaseModel):
    """``POST /v1/plans/{id}/executions``: the robot, the policy NAME (``default``, ``stand``, ``trot`` or a folder
    under the sim's ``models/``; None = the sim's default), K trials (trial 0 on the start, the others within
    ``start_offset_m``; default: the service rules' 0.5 m), the seed of those offsets, and ``record`` (the sim writes
    a Rerun .rrd of trial 0 into its recordings folder and names it in the execution's ``summary.recording``)."""

    model_config = _REQUEST
    robot_id: str = Field("go1-0", min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.-]+$")
    policy: str | None = Field(None, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_-]*$")
    trials: int = Field(1, ge=1, le=50)
    start_offset_m: float = Field(SERVICE.start_offset_m, ge=0.0, le=2.0)
    seed: int = Field(0, ge=0, le=2**32 - 1)
    record: bool = False
    preempt: bool = Field(False, description="when the robot is executing already: cancel that execution and run "
                          "this one (false: 409 robot_busy)")
    replan: ReplanOptions | None = Field(None, description="closed loop (default off: open loop, as the thesis)")

    @model_validator(mode="after")
    def _replan_one_trial(self) -> ExecutionRequest:
        if self.replan is not None and self.replan.max_replans > 0 and self.trials != 1:
            raise ValueError("replan needs trials: 1 (the robot is held and replanned where it stands)")
        return self


class ExecutionOut(BaseModel):
    """``status``: pending → running → succeeded | failed | error (``outcome`` says how: finished, fell, timeout,
    cancelled, robot_lost, ...)."""

    execution_id: str
    plan_id: str
    robot_id: str
    status: Literal["pending", "running", "succeeded", "failed", "error"]
    outcome: str | None = None
    created_at: float
    updated_at: float
    waypoints_reached: int = 0
    #: trial 0's measured edges: the executor's and the sim's own record (``s3d_shared.messages.EdgeRecord``)
    edges: list[EdgeRecord] = Field(default_factory=list)
    totals: dict[str, float] | None = None
    predicted_totals: dict[str, float]
    summary: dict[str, Any] | None = None
    message: str = ""
    events: int = 0
    #: seconds after creation by which the execution ends; past it, with no final event, it ends error/timeout
    deadline_s: float = 0.0
    #: closed loop: every plan the execution used (the first is ``plan_id``) and the replans with their causes;
    #: ``edges`` and ``totals`` then run over the whole execution (each edge's index is within its own plan)
    plans: list[str] = Field(default_factory=list)
    replans: list[ReplanRecord] = Field(default_factory=list)
