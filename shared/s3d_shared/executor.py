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
``edge_timeout_base_s + edge_timeout_per_m_s · length``; with ``deviation_m`` set, also (status ``deviation``)
when the trunk strays farther than that from the open edge's segment.

Closed loop: ``execute_plan(..., data=d)`` continues from a MuJoCo data ``d`` in which the robots already stand
(``start_data`` makes the first one; ``d`` is the state the previous call left): no placement, no settling, each
trial starting where its robot is, so a robot that timed out or strayed can go on along a new plan from where it
stands. The meter restarts at 0 for the new plan.

Measured per edge and trial: ``energy_j`` = Σ|τ·ω|·Δt, ``energy_signed_j`` = Σ τ·ω·Δt (J, 12 joints, every physics
step), ``time_s`` (s, control steps × 0.02), ``success``. Totals and summary statistics follow the thesis: means and
standard deviations over the SUCCESSFUL trials, success rate n/K.

Callbacks (both optional) let a shell publish progress without the core knowing about zenoh:
``on_step(StepInfo)`` once per control step (50 Hz of sim time) and ``on_event(ExecEvent)`` on started,
waypoint_reached, fell, timeout, finished. ``should_stop()`` is polled every control step (returns a cancelled result).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from s3d_shared.go1 import constants as C
from s3d_shared.go1.state import EnergyMeter, fallen, foot_contacts
from s3d_shared.messages import EdgeRecord
from s3d_shared.observation import WaypointTask, build_observation, quat_yaw
from s3d_shared.policy import obs_version_of
from s3d_shared.rules import SERVICE, ExecutionRules
from s3d_shared.scene import Scene, build_scene
from s3d_shared.terrain import TerrainMap

#: The executor's record of one edge of one trial is the wire record (one record from executor to zenoh to HTTP).
EdgeResult = EdgeRecord


@dataclass(frozen=True)
class ExecConfig(ExecutionRules):
    """How to execute a plan: the rulebook's ``ExecutionRules`` (defaults: ``rules.SERVICE``) plus the run's
    ``trials`` (K robots), ``seed`` (start offsets) and ``terrain_mode`` (scene). Build one from a preset with
    ``ExecConfig.of(rules.CAPABILITY, trials=50, seed=1)``."""

    trials: int = 1
    seed: int = 0
    terrain_mode: str = "auto"
    #: a trial ends ``deviation`` when its trunk is farther than this (m) from the open edge's segment (None: off)
    deviation_m: float | None = None

    @classmethod
    def of(cls, rules: ExecutionRules = SERVICE, **kw: Any) -> ExecConfig:
        """``rules`` with run fields (and any rule overrides) from ``kw``."""
        base = {f.name: getattr(rules, f.name) for f in fields(ExecutionRules)}
        return cls(**{**base, **kw})


@dataclass
class TrialResult:
    """One trial. ``status``: finished | fell | timeout | deviation | cancelled; ``failed_edge`` −1 = the approach,
    None = none."""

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
        """JSON-able dict (edge records as plain dicts)."""
        d = asdict(self, dict_factory=_plain_dict)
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
    foot_pos: np.ndarray | None = None  # (K, 4, 3) world foot positions (m), FOOT_NAMES order
    foot_contact: np.ndarray | None = None  # (K, 4) bool, foot touching the terrain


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


def _plain_dict(items: list[tuple[str, Any]]) -> dict[str, Any]:
    """``asdict`` factory: edge records (pydantic models, kept as such by ``asdict``) become plain dicts."""
    def plain(v: Any) -> Any:
        return v.model_dump() if isinstance(v, EdgeRecord) else v

    return {k: [plain(x) for x in v] if isinstance(v, list) else plain(v) for k, v in items}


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


def start_poses(wp: np.ndarray, config: ExecConfig) -> np.ndarray:
    """(K, 3) start (x, y, yaw) of the trials: trial 0 on waypoint 0, others uniform in a disc of
    ``start_offset_m`` around it (seeded), all facing waypoint 0's heading."""
    k = config.trials
    rng = np.random.default_rng(config.seed)
    r = config.start_offset_m * np.sqrt(rng.uniform(0.0, 1.0, k))
    a = rng.uniform(-np.pi, np.pi, k)
    r[0] = 0.0
    return np.stack([wp[0, 0] + r * np.cos(a), wp[0, 1] + r * np.sin(a), np.full(k, wp[0, 2])], axis=1)


class _Trials:
    """Bookkeeping of K trials: where each is in the plan, its open segment, its closed edges and its outcome.

    A trial's next target is plan waypoint ``task.index + first`` (``first`` = 0 with the approach, else 1). A
    segment is the approach (start → waypoint 0, charged to no edge) or an edge; ``seg_*0`` hold the meter and
    clock at its start."""

    def __init__(self, wp: np.ndarray, starts: np.ndarray, config: ExecConfig, meter: EnergyMeter,
                 on_event: Callable[[ExecEvent], None] | None) -> None:
        k = config.trials
        self.config, self.meter, self.on_event, self.wp = config, meter, on_event, wp
        self.first = 0 if config.approach else 1
        targets = wp[self.first:]
        self.task = WaypointTask(
            waypoints=np.repeat(targets[None, :, :2], k, axis=0),
            count=np.full(k, len(targets)),
            start_xy=np.repeat(wp[None, 0, :2], k, axis=0),
            headings=np.repeat(targets[None, :, 2], k, axis=0),
            require_heading=np.full(k, config.require_heading),
            reach_radius_m=config.reach_radius_m,
            heading_tol_rad=config.heading_tol_rad,
        )
        self.lengths = np.hypot(np.diff(wp[:, 0]), np.diff(wp[:, 1]))
        self.approach_len = np.hypot(starts[:, 0] - wp[0, 0], starts[:, 1] - wp[0, 1])
        self.active = np.ones(k, dtype=bool)
        self.status = ["running"] * k
        self.fall_reason = [""] * k
        self.failed_edge: list[int | None] = [None] * k
        self.edges: list[list[EdgeRecord]] = [[] for _ in range(k)]
        self.seg_e0, self.seg_s0, self.seg_t0 = np.zeros(k), np.zeros(k), np.zeros(k)
        self.approach_time = np.zeros(k)
        self.in_approach = np.full(k, config.approach)
        for i in range(k):
            self._emit(ExecEvent("started", i, 0.0, waypoint=self.plan_index(i)))

    def max_steps(self) -> int:
        """Control steps after which every trial is out of time (each segment's timeout, summed, + 1 s)."""
        c = self.config
        total = (c.edge_timeout_base_s * (len(self.lengths) + 1)
                 + c.edge_timeout_per_m_s * (self.lengths.sum() + self.approach_len.max()) + 1.0)
        return int(np.ceil(total / C.CONTROL_DT))

    def plan_index(self, i: int) -> int:
        """Plan index of trial ``i``'s next waypoint."""
        return int(self.task.index[i]) + self.first

    def _emit(self, ev: ExecEvent) -> None:
        if self.on_event is not None:
            self.on_event(ev)

    def _close_edge(self, i: int, edge: int, ok: bool, status: str, t: float) -> EdgeRecord:
        m = self.meter
        e = EdgeRecord(edge=edge, success=ok, status=status, energy_j=float(m.energy_j[i] - self.seg_e0[i]),
                       energy_signed_j=float(m.energy_signed_j[i] - self.seg_s0[i]), time_s=float(t - self.seg_t0[i]))
        self.edges[i].append(e)
        return e

    def advance(self, xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """Move the task on for active trials at pose (K, 2), (K,); returns (K,) bool: reached a waypoint now."""
        was = self.task.index.copy()
        reached = self.task.update(xy, yaw) & self.active
        self.task.index = np.where(self.active, self.task.index, was)
        return reached

    def segment_timed_out(self, i: int, t: float) -> bool:
        """Whether trial ``i``'s open segment (the approach or an edge) has run past its timeout at sim time t."""
        length = self.approach_len[i] if self.in_approach[i] else self.lengths[self.plan_index(i) - 1]
        return t - self.seg_t0[i] > self.config.edge_timeout_s(length)

    def reached(self, i: int, t: float) -> None:
        """Trial ``i`` just reached its target waypoint: close the edge (not the approach), open the next."""
        done_idx = self.plan_index(i) - 1  # plan index of the waypoint just reached
        ev_edge = None
        if self.in_approach[i]:
            self.in_approach[i] = False
            self.approach_time[i] = t
        else:
            ev_edge = self._close_edge(i, done_idx - 1, True, "reached", t)
        self.seg_e0[i], self.seg_s0[i], self.seg_t0[i] = self.meter.energy_j[i], self.meter.energy_signed_j[i], t
        self._emit(ExecEvent("waypoint_reached", i, t, waypoint=done_idx, edge=ev_edge))
        if self.task.finished[i]:
            self.active[i] = False
            self.status[i] = "finished"
            self._emit(ExecEvent("finished", i, t, totals=_totals(self.edges[i])))

    def fail(self, i: int, kind: str, t: float, reason: str = "") -> None:
        """End trial ``i`` with ``kind`` (fell | timeout | cancelled) on its open segment."""
        self.active[i] = False
        self.status[i], self.fall_reason[i] = kind, reason
        self.failed_edge[i] = -1 if self.in_approach[i] else self.plan_index(i) - 1
        ev_edge = None if self.in_approach[i] else self._close_edge(i, self.plan_index(i) - 1, False, kind, t)
        self._emit(ExecEvent(kind, i, t, waypoint=self.plan_index(i), edge=ev_edge, reason=reason,
                             totals=_totals(self.edges[i])))

    def off_edge_m(self, i: int, xy: np.ndarray) -> float:
        """Distance (m) of trial ``i``'s trunk at ``xy`` (2,) from its open edge's segment (0 in the approach)."""
        if self.in_approach[i]:
            return 0.0
        e = self.plan_index(i) - 1
        a, b = self.wp[e, :2], self.wp[e + 1, :2]
        ab = b - a
        u = float(np.clip(np.dot(xy - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
        return float(np.hypot(*(xy - (a + u * ab))))

    def judge(self, reached: np.ndarray, fell: np.ndarray, why: list[str], t: float,
              xy: np.ndarray | None = None) -> None:
        """Apply one control step's outcome to every active trial: reached beats fell, fell beats timeout, timeout
        beats deviation (checked with ``deviation_m`` set and the trunk positions ``xy`` (K, 2) given)."""
        dev = self.config.deviation_m
        for i in np.flatnonzero(self.active).tolist():
            if reached[i]:
                self.reached(i, t)
            elif fell[i]:
                self.fail(i, "fell", t, why[i])
            elif self.segment_timed_out(i, t):
                self.fail(i, "timeout", t)
            elif dev is not None and xy is not None and self.off_edge_m(i, xy[i]) > dev:
                self.fail(i, "deviation", t)


def _settled_start(scene: Scene, wp: np.ndarray, config: ExecConfig):
    """New data with the K robots placed at their start poses and settled ``settle_s`` (not charged).
    Returns (data, starts (K, 3), meter)."""
    d = scene.make_data()
    starts = start_poses(wp, config)
    scene.place(d, np.arange(config.trials), starts[:, 0], starts[:, 1], starts[:, 2])
    meter = EnergyMeter(scene)
    for _ in range(round(config.settle_s / C.SIM_DT)):  # let the feet take the weight
        meter.step(d, 1)
    meter.reset()
    return d, starts, meter


def start_data(scene: Scene, waypoints: Sequence[Any] | np.ndarray, config: ExecConfig) -> Any:
    """MuJoCo data with ``scene``'s robots placed at their start poses for ``waypoints`` and settled: what
    ``execute_plan(..., data=...)`` starts from (and then leaves in the state a continuation goes on from)."""
    return _settled_start(scene, waypoints_array(waypoints), config)[0]


def robot_poses(scene: Scene, data: Any) -> np.ndarray:
    """(K, 3) x, y (m), yaw (rad) of ``scene``'s robots in ``data``."""
    q = data.qpos[scene.qpos_idx]
    return np.column_stack([q[:, 0], q[:, 1], quat_yaw(q[:, 3:7])])


def _policy_action(policy: Any, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(K, 12) action of ``policy`` for ``obs``, clipped to the policy's ``action_clip``; 0 for ended trials."""
    meta = getattr(policy, "meta", {}) or {}
    clip = meta.get("action_clip")
    a = np.asarray(policy.act(obs), dtype=np.float64).reshape(len(active), C.NUM_JOINTS)
    if clip is not None:
        a = np.clip(a, -float(clip), float(clip))
    a[~active] = 0.0
    return a


def execute_plan(
    terrain: TerrainMap | Scene,
    waypoints: Sequence[Any] | np.ndarray,
    policy: Any,
    config: ExecConfig = ExecConfig(),
    on_step: Callable[[StepInfo], None] | None = None,
    on_event: Callable[[ExecEvent], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    data: Any | None = None,
) -> ExecutionResult:
    """Execute ``waypoints`` ((M, 3) x, y, heading; M ≥ 2) with ``policy`` for ``config.trials`` trials.

    ``terrain`` is a map (a scene with ``trials`` robots is built) or a prebuilt ``Scene`` with exactly ``trials``
    robots (reuse it across calls on the same map; it is reset here, unless ``data`` is given: then the robots go on
    from where they stand in ``data``, a ``start_data`` of this scene or the state a previous call left, which this
    call advances in place; see the module docstring). ``policy`` follows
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
    if data is None:
        d, starts, meter = _settled_start(scene, wp, config)
    else:
        d, starts, meter = data, robot_poses(scene, data), EnergyMeter(scene)
    trials = _Trials(wp, starts, config, meter, on_event)
    scale = float((getattr(policy, "meta", {}) or {}).get("action_scale", C.ACTION_SCALE))
    obs_version = obs_version_of(policy)  # the scan layout this policy was trained on (v1 or v2)
    policy.reset(np.ones(k, dtype=bool))
    last_action = np.zeros((k, C.NUM_JOINTS))
    t, cancelled = 0.0, False
    for _ in range(trials.max_steps()):
        if not trials.active.any():
            break
        if should_stop is not None and should_stop():
            cancelled = True
            break
        q, v = d.qpos[scene.qpos_idx], d.qvel[scene.qvel_idx]
        obs = build_observation(q, v, last_action, C.Q_STAND, scene.terrain, trials.task, version=obs_version)
        last_action = _policy_action(policy, obs, trials.active)
        d.ctrl[scene.ctrl_idx] = C.Q_STAND + scale * last_action
        meter.step(d, C.DECIMATION, active=trials.active)
        t += C.CONTROL_DT
        q = d.qpos[scene.qpos_idx]
        reached = trials.advance(q[:, :2], quat_yaw(q[:, 3:7]))
        fell, why = fallen(scene, d, config.fall)
        trials.judge(reached, fell, why, t, q[:, :2])
        if on_step is not None:
            on_step(StepInfo(t, q.copy(), d.qvel[scene.qvel_idx].copy(), d.actuator_force[scene.ctrl_idx].copy(),
                             trials.task.index + trials.first, meter.energy_j.copy(), meter.energy_signed_j.copy(),
                             trials.active.copy(), d.geom_xpos[scene.foot_geom].copy(), foot_contacts(scene, d)))
    for i in np.flatnonzero(trials.active).tolist():  # cancelled (or step budget exhausted: treat as timeout)
        trials.fail(i, "cancelled" if cancelled else "timeout", t)
    return _summarise(wp, starts, trials, t, cancelled)


def _totals(edges: list[EdgeRecord]) -> dict[str, float]:
    return {
        "energy_j": float(sum(e.energy_j for e in edges)),
        "energy_signed_j": float(sum(e.energy_signed_j for e in edges)),
        "time_s": float(sum(e.time_s for e in edges)),
    }


def _trial_results(wp: np.ndarray, starts: np.ndarray, tr: _Trials) -> list[TrialResult]:
    n_edges = len(wp) - 1
    out = []
    for i, st in enumerate(tr.status):
        es = list(tr.edges[i])
        es += [EdgeRecord(edge=e, success=False, status="not_started") for e in range(len(es), n_edges)]
        tot = _totals(tr.edges[i])
        out.append(TrialResult(i, tuple(float(v) for v in starts[i]), st == "finished", st, tr.fall_reason[i],
                               tr.failed_edge[i], len([e for e in es if e.success]), tot["energy_j"],
                               tot["energy_signed_j"], tot["time_s"], float(tr.approach_time[i]), es))
    return out


def _edge_summaries(trials: list[TrialResult], n_edges: int) -> list[EdgeSummary]:
    out = []
    for e in range(n_edges):
        att = [tr.edges[e] for tr in trials if tr.edges[e].status != "not_started"]
        good = [x for x in att if x.success]
        em, es_ = _stats([x.energy_j for x in good])
        tm, ts = _stats([x.time_s for x in good])
        sm, _ = _stats([x.energy_signed_j for x in good])
        out.append(EdgeSummary(e, len(att), len(good), len(good) / len(att) if att else 0.0, em, es_, sm, tm, ts))
    return out


def _summarise(wp: np.ndarray, starts: np.ndarray, tr: _Trials, t: float, cancelled: bool) -> ExecutionResult:
    trials = _trial_results(wp, starts, tr)
    ok = [x for x in trials if x.success]
    e_mean, e_std = _stats([x.energy_j for x in ok])
    t_mean, t_std = _stats([x.time_s for x in ok])
    s_mean, _ = _stats([x.energy_signed_j for x in ok])
    return ExecutionResult(trials, _edge_summaries(trials, len(wp) - 1), len(trials), len(ok), len(ok) / len(trials),
                           e_mean, e_std, s_mean, t_mean, t_std, float(t), cancelled)
