"""The rulebook: how an edge is executed and judged, and the planner ↔ trainer contract. Defined once, here.

Every place that executes a plan (the sim service, ``eval-policy``'s capability report, ``collect``'s cost
datasets, the benches) takes an ``ExecutionRules`` preset from this module, and every place that makes or checks
planner edges (``core/sampling.py``, ``core/roadmap.py``, ``core/search.py``, the trainer's cost-data tasks and
capability eval) takes the contract constants from here. Tests check these values against the thesis/spec
literals, not against this module.

Units are in the names (m, s, rad).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from s3d_shared.patch import BACK_M as PATCH_BACK_M
from s3d_shared.patch import LENGTH_M as PATCH_LENGTH_M
from s3d_shared.patch import WIDTH_M as PATCH_WIDTH_M
from s3d_shared.patch import in_patch

__all__ = [
    "EDGE_CLEARANCE_M", "MIN_EDGE_M", "MAX_EDGE_M", "MAX_TURN_RAD", "GOAL_HEADING_TOL_RAD",
    "CLIMB_RUN_OUT_M", "CLIMB_SHORT_RUN_OUT_M",
    "PATCH_LENGTH_M", "PATCH_WIDTH_M", "PATCH_BACK_M", "in_patch",
    "REACH_RADIUS_M", "HEADING_TOL_RAD", "FallLimits", "DEFAULT_FALL", "ExecutionRules",
    "SERVICE", "CAPABILITY", "COLLECT", "PRESETS", "preset",
]

# ---- planner <-> trainer contract --------------------------------------------------------------------------------
#: Nodes (waypoints) keep this distance from any obstacle edge (the planner's free mask, the cost-data S/G draw).
EDGE_CLEARANCE_M = 0.3
#: Edge (one policy skill execution) length range, thesis 3.3: 0.5 m ≤ |e| ≤ 2.5 m.
MIN_EDGE_M = 0.5
MAX_EDGE_M = 2.5
#: Largest turn between consecutive edges, |δ| ≤ 120° (the cost models are trained and fitted on this range).
MAX_TURN_RAD = float(np.deg2rad(120.0))
#: A plan with an explicit goal heading must arrive facing it within this (the final approach).
GOAL_HEADING_TOL_RAD = float(np.deg2rad(15.0))
#: The capability's climb limits are measured with the edge ending this far past the riser (eval-policy's block_up
#: cell). A climb that ends nearer its riser, as multi-level plans put one, is held to the spec's
#: ``max_climb_short_m``, measured with the edge ending ``CLIMB_SHORT_RUN_OUT_M`` past it (``traversal``).
CLIMB_RUN_OUT_M = 1.2
CLIMB_SHORT_RUN_OUT_M = 0.4
# The local patch an edge's cost is predicted from (thesis Fig 3.8) is s3d_shared.patch's: PATCH_LENGTH_M ×
# PATCH_WIDTH_M, PATCH_BACK_M behind the robot; an edge's end must lie inside it (``in_patch``).

# ---- task rule: when a waypoint is reached ------------------------------------------------------------------------
#: A waypoint is reached when the trunk is within this radius of it...
REACH_RADIUS_M = 0.25
#: ...and, when the heading is required (stage IV, the executor), its yaw within ±5° of the waypoint's heading.
HEADING_TOL_RAD = float(np.deg2rad(5.0))


# ---- the fall rule ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FallLimits:
    """A robot has fallen when its trunk box touches the terrain, |roll| or |pitch| exceed the limits, or its trunk
    origin is less than ``min_height_m`` above the lowest terrain within ``ground_window_m`` of it. Applied by
    ``s3d_shared.go1.state.fall_check`` (arrays) and ``fallen`` (a scene), in the executor and the trainer's env."""

    max_roll_rad: float = 1.0
    max_pitch_rad: float = 1.0
    min_height_m: float = 0.12
    ground_window_m: float = 0.3
    trunk_contact: bool = True


DEFAULT_FALL = FallLimits()


# ---- execution presets ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ExecutionRules:
    """How a plan's edges are executed and judged.

    start_offset_m: trials after the first start uniformly within this radius of waypoint 0 (thesis 4.0.2).
    approach: the robot first walks to waypoint 0 (radius and heading), not charged to any edge.
    require_heading: a waypoint counts only with |yaw − heading| ≤ ``heading_tol_rad``.
    edge_timeout_base_s + edge_timeout_per_m_s · length: an edge (or the approach) fails past this.
    settle_s: the standing pose is held this long before the policy runs.
    """

    start_offset_m: float = 0.5
    approach: bool = True
    require_heading: bool = True
    reach_radius_m: float = REACH_RADIUS_M
    heading_tol_rad: float = HEADING_TOL_RAD
    edge_timeout_base_s: float = 3.0
    edge_timeout_per_m_s: float = 2.0
    settle_s: float = 0.3
    fall: FallLimits = field(default_factory=FallLimits)

    def edge_timeout_s(self, length_m: float) -> float:
        """Timeout of an edge (or the approach) of ``length_m`` (s)."""
        return self.edge_timeout_base_s + self.edge_timeout_per_m_s * float(length_m)


#: The sim service, HTTP executions and the benches: the robot is placed within 0.5 m of the start and first
#: aligns itself there (thesis "first aligned itself at the starting waypoint"). The edge timeout 3 s + 2 s/m is
#: the one the capability report and the cost datasets were measured under (the service used 5 s + 3 s/m before
#: the rules were unified, so a slow edge the models counted as a failure could still succeed in the service).
SERVICE = ExecutionRules()
#: eval-policy (the capability report). Deliberate differences: the robot is placed aligned with the course
#: (approach off, start offset 0.3 m so it still starts 0.7–1.3 m before the obstacle the cell sizes): the report
#: measures one skill, not the alignment walk. Timeouts, reach radius, heading rule and fall rule are SERVICE's.
CAPABILITY = replace(SERVICE, start_offset_m=0.3, approach=False)
#: collect (the cost datasets). Deliberate difference: approach off, because the reset leg before each measured
#: edge already brings the robot to S (its start lies on the 0.5 m reset disc around R). Else SERVICE's rules.
COLLECT = replace(SERVICE, start_offset_m=0.5, approach=False)

PRESETS: dict[str, ExecutionRules] = {"service": SERVICE, "capability": CAPABILITY, "collect": COLLECT}


def preset(name: str) -> ExecutionRules:
    """The preset called ``name`` (service | capability | collect)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown execution preset {name!r}; one of {sorted(PRESETS)}") from None
