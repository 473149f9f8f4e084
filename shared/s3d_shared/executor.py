"""The waypoint executor (pure core): run a plan with a policy on a map in MuJoCo and measure what it costs.

Shared because the sim service, the trainer's policy evaluation and the cost-dataset collection all run it.

A plan is a sequence of waypoints ``(x, y, heading)`` (m, m, rad), the first being the start pose. Edge ``e`` goes
from waypoint ``e`` to ``e + 1``. ``execute_plan`` runs K trials together (K robots in one MuJoCo model, which do not
collide with each other): trial 0 starts exactly on waypoint 0, the others at a random offset of up to
``start_offset_m`` (thesis 4.0.2), facing waypoint 0's heading. After ``settle_s`` holding the standing pose, the
policy is stepped at 50 Hz with the shared observation (``s3d_shared.observation``). With ``approach=True`` (the
thesis's "first aligned itself at the starting waypoint") the robot must first reach waypoint 0 (radius and ±5°);
that approach is not charged to any edge. A waypoint is reached when the trunk is within ``reach_radius_m`` and, with
``require_heading``, its yaw within ``heading_tol_rad`` of the waypoint's heading (thesis stage IV). A trial fails on
a fall (``s3d_shared.go1.state.fallen``) or when an edge (or the approach) exceeds its timeout
``edge_timeout_base_s + edge_timeout_per_m_s · length``.

Measured per edge and trial: ``energy_j`` = Σ|τ·ω|·Δt, ``energy_signed_j`` = Σ τ·ω·Δt (J, 12 joints, every physics
step), ``time_s`` (s, control steps × 0.02), ``success``. Totals and summary statistics follow the thesis: means and
standard deviations over the SUCCESSFUL trials, success rate n/K.

Callbacks (both optional) let a shell publish progress without the core knowing about zenoh:
``on_step(StepInfo)`` once per control step (50 Hz of sim time) and ``on_event(ExecEvent)`` on started,
waypoint_reached, fell, timeout, finished. ``should_stop()`` is polled every control step (returns a cancelled result).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from s3d_shared.go1 import constants as C
from s3d_shared.go1.state import DEFAULT_FALL, EnergyMeter, FallLimits, fallen
from s3d_shared.observation import (
    HEADING_TOL_RAD,
    REACH_RADIUS_M,
    WaypointTask,
    build_observation,
    quat_yaw,
)
from s3d_shared.scene import Scene, build_scene
from s3d_shared.terrain import TerrainMap


@dataclass(frozen=True)
class ExecConfig:
    """How to execute a plan (units in the names)."""

    trials: int = 1
    start_offset_m: float = 0.5
    seed: int = 0
    approach: bool = True
    require_heading: bool = True
    reach_radius_m: float = REACH_RADIUS_M
    heading_tol_rad: float = HEADING_TOL_RAD
    edge_timeout_base_s: float = 5.0
    edge_timeout_per_m_s: float = 3.0
    settle_s: float = 0.3
    fall: FallLimits = DEFAULT_FALL
    terrain_mode: str = "auto"


@dataclass
class EdgeResult:
    """One edge of one trial. ``status``: reached | fell | timeout | cancelled | not_started."""

    edge: int
    success: bool
    status: str
    energy_j: float = 0.0
    energy_signed_j: float = 0.0
    time_s: float = 0.0


@dataclass
class TrialResult:
    """One trial. ``status``: finished | fell | timeout | cancelled; ``failed_edge`` −1 = the approach, None = none."""

    trial: int
    start: tuple[float, float, float]
    success: bool
    status: str
    fall_reason: str
    failed_edge: int | None
    waypoints_reached: int
    energy_j: float
    energy_signed_j: float
    time_s: float
    approach_time_s: float
    edges: list[EdgeResult]


@dataclass
class EdgeSummary:
    """An edge over the trials that attempted it: success rate, and mean/std cost of those that reached it."""

    edge: int
    attempts: int
    successes: int
    success_rate: float
    energy_j_mean: float | None
    energy_j_std: float | None
    energy_signed_j_mean: float | None
    time_s_mean: float | None
    time_s_std: float | None


@dataclass
class ExecutionResult:
    """All trials and the thesis summary (means/stds over successful trials; None when no trial succeeded)."""

    trials: list[TrialResult]
    edges: list[EdgeSummary]
    n_trials: int
    n_success: int
    success_rate: float
    energy_j_mean: float | None
    energy_j_std: float | None
    energy_signed_j_mean: float | None
    time_s_mean: float | None
    time_s_std: float | None
    sim_time_s: float
    cancelled: bool = False

    @property
    def success(self) -> bool:
        """All trials succeeded."""
        return self.n_success == self.n_trials

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        d = asdict(self)
        d["success"] = self.success
        return d


@dataclass
class StepInfo:
    """State of all K trial robots after a control step (arrays indexed by trial)."""

    time_s: float  # sim time since the policy started (s)
    qpos: np.ndarray  # (K, 19) [x y z qw qx qy qz q1..q12]
    qvel: np.ndarray  # (K, 18) [world lin vel, body ang vel, dq]
    tau: np.ndarray  # (K, 12) applied joint torques (N·m), last physics step
    waypoint_index: np.ndarray  # (K,) next waypoint to reach (plan index)
    energy_j: np.ndarray  # (K,) cumulative Σ|τω|Δt since the policy started
    energy_signed_j: np.ndarray  # (K,)
    active: np.ndarray  # (K,) bool, trial still running


@dataclass
class ExecEvent:
    """A trial event. ``kind``: started | waypoint_reached | fell | timeout | finished | cancelled."""

    kind: str
    trial: int
    time_s: float
    waypoint: int | None = None  # plan index of the waypoint reached / being approached
    edge: EdgeResult | None = None  # the edge that just ended (reached, fell, timeout)
    reason: str = ""
    totals: dict[str, float] = field(default_factory=dict)


def waypoints_array(waypoints: Sequence[Any] | np.ndarray) -> np.ndarray:
    """(M, 3) float array from an array or a list of (x, y, heading) tuples / dicts / objects with x, y, heading.

    A missing heading (None/NaN) becomes the direction from the previous waypoint (the next one for the first)."""
    rows = []
    for w in waypoints:
        if isinstance(w, dict):
            x, y, h = w["x"], w["y"], w.get("heading")
        elif hasattr(w, "x"):
            x, y, h = w.x, w.y, getattr(w, "heading", None)
        else:
            x, y, h = w[0], w[1], (w[2] if len(w) > 2 else None)
        rows.append((float(x), float(y), np.nan if h is None else float(h)))
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 3)
    if len(a) < 2:
        raise ValueError("a plan needs at least two waypoints (the start and one more)")
    for i in range(len(a)):
        if np.isnan(a[i, 2]):
            j0, j1 = (i, i + 1) if i == 0 else (i - 1, i)
            a[i, 2] = np.arctan2(a[j1, 1] - a[j0, 1], a[j1, 0] - a[j0, 0])
    return a


def _stats(v: list[float]) -> tuple[float | None, float | None]:
    if not v:
        return None, None
    return float(np.mean(v)), float(np.std(v))


def _action_params(policy: Any) -> tuple[float, float | None]:
    meta = getattr(policy, "meta", {}) or {}
    return float(meta.get("action_scale", C.ACTION_SCALE)), meta.get("action_clip")


def start_poses(wp: np.ndarray, config: ExecConfig) -> np.ndarray:
    """(K, 3) start (x, y, yaw) of the trials: trial 0 on waypoint 0, others uniform in a disc of
    ``start_offset_m`` around it (seeded), all facing waypoint 0's heading."""
    k = config.trials
    rng = np.random.default_rng(config.seed)
    r = config.start_offset_m * np.sqrt(rng.uniform(0.0, 1.0, k))
    a = rng.uniform(-np.pi, np.pi, k)
    r[0] = 0.0
    return np.stack([wp[0, 0] + r * np.cos(a), wp[0, 1] + r * np.sin(a), np.full(k, wp[0, 2])], axis=1)


def execute_plan(
    terrain: TerrainMap | Scene,
    waypoints: Sequence[Any] | np.ndarray,
    policy: Any,
    config: ExecConfig = ExecConfig(),
    on_step: Callable[[StepInfo], None] | None = None,
    on_event: Callable[[ExecEvent], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> ExecutionResult:
    """Execute ``waypoints`` ((M, 3) x, y, heading; M ≥ 2) with ``policy`` for ``config.trials`` trials.

    ``terrain`` is a map (a scene with ``trials`` robots is built) or a prebuilt ``Scene`` with exactly ``trials``
    robots (reuse it across calls on the same map; it is reset here). ``policy`` follows
    ``s3d_shared.policy.Policy``: ``act(obs (K, 181)) -> (K, 12)``, ``reset(mask)``; optional ``meta`` with
    ``action_scale`` / ``action_clip``. Returns an ``ExecutionResult``.
    """
    wp = waypoints_array(waypoints)
    k = config.trials
    if k < 1:
        raise ValueError("trials must be >= 1")
    scene = terrain if isinstance(terrain, Scene) else build_scene(terrain, k, mode=config.terrain_mode)
    if scene.n_robots != k:
        raise ValueError(f"scene has {scene.n_robots} robots, config asks for {k} trials")
    tmap = scene.terrain
    d = scene.make_data()
    starts = start_poses(wp, config)
    scene.place(d, np.arange(k), starts[:, 0], starts[:, 1], starts[:, 2])
    meter = EnergyMeter(scene)
    for _ in range(round(config.settle_s / C.SIM_DT)):  # let the feet take the weight (not charged)
        meter.step(d, 1)
    meter.reset()

    n_edges = len(wp) - 1
    first = 0 if config.approach else 1  # plan index of the first target waypoint
    targets = wp[first:]
    task = WaypointTask(
        waypoints=np.repeat(targets[None, :, :2], k, axis=0),
        count=np.full(k, len(targets)),
        start_xy=np.repeat(wp[None, 0, :2], k, axis=0),
        headings=np.repeat(targets[None, :, 2], k, axis=0),
        require_heading=np.full(k, config.require_heading),
        reach_radius_m=config.reach_radius_m,
        heading_tol_rad=config.heading_tol_rad,
    )
    lengths = np.hypot(np.diff(wp[:, 0]), np.diff(wp[:, 1]))
    approach_len = np.hypot(starts[:, 0] - wp[0, 0], starts[:, 1] - wp[0, 1])
    scale, clip = _action_params(policy)
    policy.reset(np.ones(k, dtype=bool))
    last_action = np.zeros((k, C.NUM_JOINTS))

    active = np.ones(k, dtype=bool)
    status = ["running"] * k
    fall_reason = [""] * k
    failed_edge: list[int | None] = [None] * k
    edges: list[list[EdgeResult]] = [[] for _ in range(k)]
    seg_e0 = np.zeros(k)  # energy at the start of the current segment
    seg_s0 = np.zeros(k)
    seg_t0 = np.zeros(k)  # time at the start of the current segment
    approach_time = np.zeros(k)
    in_approach = np.full(k, config.approach)
    t = 0.0
    cancelled = False

    def plan_index(i: int) -> int:
        return int(task.index[i]) + first  # plan index of robot i's next waypoint

    def seg_timeout(i: int) -> float:
        length = approach_len[i] if in_approach[i] else lengths[plan_index(i) - 1]
        return config.edge_timeout_base_s + config.edge_timeout_per_m_s * float(length)

    def close_edge(i: int, edge: int, ok: bool, st: str) -> EdgeResult:
        e = EdgeResult(edge, ok, st, float(meter.energy_j[i] - seg_e0[i]),
                       float(meter.energy_signed_j[i] - seg_s0[i]), float(t - seg_t0[i]))
        edges[i].append(e)
        return e

    def emit(ev: ExecEvent) -> None:
        if on_event is not None:
            on_event(ev)

    for i in range(k):
        emit(ExecEvent("started", i, 0.0, waypoint=plan_index(i)))
    max_steps = int(np.ceil((config.edge_timeout_base_s * (n_edges + 1) + config.edge_timeout_per_m_s
                             * (lengths.sum() + approach_len.max()) + 1.0) / C.CONTROL_DT))
    for _ in range(max_steps):
        if not active.any():
            break
        if should_stop is not None and should_stop():
            cancelled = True
            break
        q, v = d.qpos[scene.qpos_idx], d.qvel[scene.qvel_idx]
        obs = build_observation(q, v, last_action, C.Q_STAND, tmap, task)
        a = np.asarray(policy.act(obs), dtype=np.float64).reshape(k, C.NUM_JOINTS)
        if clip is not None:
            a = np.clip(a, -float(clip), float(clip))
        a[~active] = 0.0
        d.ctrl[scene.ctrl_idx] = C.Q_STAND + scale * a
        last_action = a
        meter.step(d, C.DECIMATION, active=active)
        t += C.CONTROL_DT
        q = d.qpos[scene.qpos_idx]
        yaw = quat_yaw(q[:, 3:7])
        was = task.index.copy()
        reached = task.update(q[:, :2], yaw) & active
        task.index = np.where(active, task.index, was)
        fell, why = fallen(scene, d, config.fall)
        for i in np.flatnonzero(active).tolist():
            if reached[i]:
                done_idx = plan_index(i) - 1  # plan index of the waypoint just reached
                ev_edge = None
                if in_approach[i]:
                    in_approach[i] = False
                    approach_time[i] = t
                else:
                    ev_edge = close_edge(i, done_idx - 1, True, "reached")
                seg_e0[i], seg_s0[i], seg_t0[i] = meter.energy_j[i], meter.energy_signed_j[i], t
                emit(ExecEvent("waypoint_reached", i, t, waypoint=done_idx, edge=ev_edge))
                if task.finished[i]:
                    active[i] = False
                    status[i] = "finished"
                    emit(ExecEvent("finished", i, t, totals=_totals(edges[i])))
                continue
            if fell[i] or t - seg_t0[i] > seg_timeout(i):
                kind = "fell" if fell[i] else "timeout"
                active[i] = False
                status[i], fall_reason[i] = kind, (why[i] if fell[i] else "")
                failed_edge[i] = -1 if in_approach[i] else plan_index(i) - 1
                ev_edge = None if in_approach[i] else close_edge(i, plan_index(i) - 1, False, kind)
                emit(ExecEvent(kind, i, t, waypoint=plan_index(i), edge=ev_edge, reason=fall_reason[i],
                               totals=_totals(edges[i])))
        if on_step is not None:
            on_step(StepInfo(t, q.copy(), d.qvel[scene.qvel_idx].copy(), d.actuator_force[scene.ctrl_idx].copy(),
                             task.index + first, meter.energy_j.copy(), meter.energy_signed_j.copy(), active.copy()))
    for i in np.flatnonzero(active).tolist():  # cancelled (or step budget exhausted: treat as timeout)
        kind = "cancelled" if cancelled else "timeout"
        status[i] = kind
        failed_edge[i] = -1 if in_approach[i] else plan_index(i) - 1
        ev_edge = None if in_approach[i] else close_edge(i, plan_index(i) - 1, False, kind)
        emit(ExecEvent(kind, i, t, waypoint=plan_index(i), edge=ev_edge, totals=_totals(edges[i])))
    return _summarise(wp, starts, status, fall_reason, failed_edge, edges, approach_time, t, cancelled)


def _totals(edges: list[EdgeResult]) -> dict[str, float]:
    return {
        "energy_j": float(sum(e.energy_j for e in edges)),
        "energy_signed_j": float(sum(e.energy_signed_j for e in edges)),
        "time_s": float(sum(e.time_s for e in edges)),
    }


def _summarise(wp, starts, status, fall_reason, failed_edge, edges, approach_time, t, cancelled) -> ExecutionResult:
    n_edges = len(wp) - 1
    trials = []
    for i, st in enumerate(status):
        es = list(edges[i])
        for e in range(len(es), n_edges):
            es.append(EdgeResult(e, False, "not_started"))
        tot = _totals(edges[i])
        trials.append(TrialResult(i, tuple(float(v) for v in starts[i]), st == "finished", st, fall_reason[i],
                                  failed_edge[i], len([e for e in es if e.success]), tot["energy_j"],
                                  tot["energy_signed_j"], tot["time_s"], float(approach_time[i]), es))
    ok = [tr for tr in trials if tr.success]
    e_mean, e_std = _stats([tr.energy_j for tr in ok])
    t_mean, t_std = _stats([tr.time_s for tr in ok])
    s_mean, _ = _stats([tr.energy_signed_j for tr in ok])
    summaries = []
    for e in range(n_edges):
        att = [tr.edges[e] for tr in trials if tr.edges[e].status != "not_started"]
        good = [x for x in att if x.success]
        em, es_ = _stats([x.energy_j for x in good])
        tm, ts = _stats([x.time_s for x in good])
        sm, _ = _stats([x.energy_signed_j for x in good])
        summaries.append(EdgeSummary(e, len(att), len(good), len(good) / len(att) if att else 0.0, em, es_, sm, tm, ts))
    return ExecutionResult(trials, summaries, len(trials), len(ok), len(ok) / len(trials), e_mean, e_std, s_mean,
                           t_mean, t_std, float(t), cancelled)
