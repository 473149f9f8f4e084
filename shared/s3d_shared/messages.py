"""Zenoh wire schemas (docs/architecture.md §3.4): JSON payloads, each with a ``schema`` version field.

Keys (helpers in ``s3d_shared.zenoh_io``): ``s3d/robots/{robot_id}/plan`` ← ``PlanMessage``;
``s3d/robots/{robot_id}/state`` → ``RobotState`` (50 Hz of sim time while executing, 2 Hz idle);
``s3d/robots/{robot_id}/events`` → ``RobotEvent``; liveliness token ``s3d/robots/{robot_id}/alive``.

Protocol of one execution (``execution_id`` chosen by the sender of the plan):
1. ``started`` (one per trial), then ``waypoint_reached`` for every waypoint reached (plan index in ``waypoint``;
   the ``edge`` that just ended with its measured energy/time, none for waypoint 0 which is the start).
2. Each trial ends with ``finished`` | ``fell`` | ``timeout`` | ``cancelled``.
3. Exactly one event has ``final: true``; it closes the execution and carries the outcome: ``success``, ``edges``
   (per-edge measurements of trial 0), ``totals`` and ``summary`` (all trials: mean/std over successful ones, n/K).
   With one trial (the default) the final event is that trial's terminal event; with K > 1 trials a last
   ``finished`` event with ``trial: null`` follows the trials. A plan that cannot be parsed or executed yields one
   ``error`` event with ``final: true`` and a ``message`` (``execution_id`` as sent if it could be read, else "").
A new plan for a busy robot preempts the running one (its final event is ``cancelled``).
Closed loop (one trial only): with ``replan_on`` in the plan, a trial that ends with one of those kinds
(``timeout``, ``deviation``) is *held*: its terminal event has ``final: false``, ``held: true`` and the robot's
``pose`` [x, y, yaw]; the robot stays where it stands (the sim keeps its state) and waits up to the sim's
``S3D_SIM_REPLAN_WAIT_S`` for a plan message with the same ``execution_id`` and ``continues: true``, which it then
executes from there (waypoint indices restart at 0; events go on under the same execution). Anything else, or no
message in time, ends the execution with the held event as the final one.
With ``event_key`` in the plan, every event of that execution carries ``zenoh_io.event_tag(event_key, payload)``
as its zenoh attachment; the planner ignores events of its executions without the right tag (forged ones).

Python: ``PlanMessage.model_validate_json(payload)``, ``msg.model_dump_json(by_alias=True)`` (or ``to_json()``).
"""

from __future__ import annotations

import time
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from s3d_shared.rules import SERVICE

PLAN_SCHEMA = "s3d.plan/1"
STATE_SCHEMA = "s3d.state/1"
EVENT_SCHEMA = "s3d.event/1"

EventKind = Literal["started", "waypoint_reached", "fell", "timeout", "deviation", "finished", "cancelled", "error"]
TERMINAL_KINDS = ("fell", "timeout", "deviation", "finished", "cancelled", "error")


#: Plan messages (the sim's untrusted input) are strict: no "0.1" → 0.1 or false → 0 coercion, and only finite
#: numbers (no NaN/Infinity).
_WIRE = ConfigDict(strict=True, allow_inf_nan=False)


class _Msg(BaseModel):
    """Base: field ``schema`` on the wire (``schema_`` in Python); unknown fields are ignored (forward compatible)."""

    model_config = ConfigDict(populate_by_name=True, extra="ignore")

    def to_json(self) -> bytes:
        """UTF-8 JSON with the wire field names."""
        return self.model_dump_json(by_alias=True).encode()


class Waypoint(BaseModel):
    """A plan waypoint: world x, y (m) and the heading (rad, from +x CCW) to hold on reaching it; None = along the
    path."""

    x: float
    y: float
    heading: float | None = None

    model_config = _WIRE


class PlanMessage(_Msg):
    """A plan for one robot to execute.

    ``map``: TerrainMap JSON (``{"resolution", "origin", "heights", "name"}``, docs/architecture.md §3.2) — always
    inline, so the sim needs no map store; ``map_id`` is a label for logs. ``waypoints[0]`` is the start pose (the
    robot is placed there); edges run between consecutive waypoints. ``policy``: ``"default"`` (the committed
    trained policy), ``"stand"`` (hold the standing pose; for tests of the machinery), ``"trot"`` (a scripted
    flat-ground walker for demos) or the name of a folder under ``models/`` holding a ``policy.npz`` (e.g.
    ``"policy-next"``), never a path; None = the service's configured default. The remaining fields override
    executor settings (None = defaults).
    """

    model_config = ConfigDict(populate_by_name=True, extra="ignore", **_WIRE)

    schema_: Literal["s3d.plan/1"] = Field(PLAN_SCHEMA, alias="schema")
    execution_id: str = Field(min_length=1, max_length=200)
    plan_id: str | None = None
    robot_id: str = Field(min_length=1, max_length=100)
    map_id: str | None = None
    map: dict[str, Any]
    waypoints: list[Waypoint] = Field(min_length=2, max_length=10_000)
    policy: str | None = Field(None, max_length=64)
    trials: int = Field(1, ge=1, le=50)
    start_offset_m: float = Field(SERVICE.start_offset_m, ge=0.0, le=2.0)
    seed: int = Field(0, ge=0, le=2**32 - 1)
    #: write a Rerun .rrd of trial 0 into the sim's recordings folder (named in the final event's summary)
    record: bool = False
    require_heading: bool | None = None
    edge_timeout_base_s: float | None = Field(None, gt=0.0, le=600.0)
    edge_timeout_per_m_s: float | None = Field(None, ge=0.0, le=600.0)
    #: a per-execution secret chosen by the sender: the sim signs every event of this execution with it
    #: (``zenoh_io.event_tag``: HMAC-SHA256 of the event payload, in the sample's attachment), so the sender
    #: accepts only events from the sim it sent the plan to. None = unsigned events.
    event_key: str | None = Field(None, min_length=16, max_length=128, pattern=r"^[0-9a-f]+$")
    #: closed loop (trials = 1): hold the robot when its trial ends with one of these kinds (module docstring)
    replan_on: list[Literal["timeout", "deviation"]] = Field(default_factory=list, max_length=2)
    #: a trial strays (``deviation``) farther than this (m) from its edge's segment; None = not checked
    deviation_m: float | None = Field(None, gt=0.0, le=10.0)
    #: this message continues the held execution of the same ``execution_id`` from where the robot stands
    continues: bool = False


class RobotState(_Msg):
    """One robot's state (with K > 1 trials: trial 0's robot). Pose in the world frame; ``twist_linear`` world
    (m/s), ``twist_angular`` body (rad/s); joints in ``s3d_shared.go1.constants.JOINT_NAMES`` order (rad, rad/s,
    N·m). ``energy_j`` / ``energy_signed_j`` cumulative since the execution started (J). ``seq`` increases by 1 per
    message of this robot (gaps = drops)."""

    schema_: Literal["s3d.state/1"] = Field(STATE_SCHEMA, alias="schema")
    robot_id: str
    seq: int
    execution_id: str | None = None
    status: Literal["idle", "executing"] = "idle"
    sim_time_s: float
    stamp: float = Field(default_factory=time.time, description="wall clock, unix seconds")
    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    quat_wxyz: list[float]
    twist_linear: list[float]
    twist_angular: list[float]
    joint_q: list[float]
    joint_dq: list[float]
    joint_tau: list[float]
    waypoint_index: int | None = None
    energy_j: float = 0.0
    energy_signed_j: float = 0.0


class EdgeRecord(BaseModel):
    """Measured cost of one edge (waypoint ``edge`` → ``edge + 1``) of one trial: the one record the executor
    returns, the sim publishes in events and the planner serves in ``GET /v1/executions/{id}``. ``status``:
    reached | fell | timeout | cancelled | not_started; energies in J (Σ|τω|Δt and Στω Δt), ``time_s`` in s."""

    edge: int
    success: bool
    status: str
    energy_j: float = 0.0
    energy_signed_j: float = 0.0
    time_s: float = 0.0


class Totals(BaseModel):
    """Sums over the edges of a trial (J, J, s)."""

    energy_j: float = 0.0
    energy_signed_j: float = 0.0
    time_s: float = 0.0


class RobotEvent(_Msg):
    """An execution event (module docstring for the protocol). ``time_s``: sim time since the policy started."""

    schema_: Literal["s3d.event/1"] = Field(EVENT_SCHEMA, alias="schema")
    robot_id: str
    execution_id: str
    plan_id: str | None = None
    kind: EventKind
    final: bool = False
    seq: int = 0
    trial: int | None = 0
    time_s: float = 0.0
    stamp: float = Field(default_factory=time.time)
    waypoint: int | None = None
    edge: EdgeRecord | None = None
    edges: list[EdgeRecord] = Field(default_factory=list)
    totals: Totals | None = None
    success: bool | None = None
    reason: str = ""
    message: str = ""
    summary: dict[str, Any] | None = None
    #: closed loop: the robot is held (waits for a continuation plan, see the module docstring) at ``pose``
    held: bool = False
    pose: list[float] | None = Field(None, description="[x, y, yaw] (m, m, rad) of trial 0's robot when held")
