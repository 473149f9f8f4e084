"""Batched Go1 waypoint-following env on CPU (numpy core; the rsl-rl adapter is ``vec_env``).

Physics: N independent ``MjData`` states stepped with ``mujoco.rollout`` (``nthread`` threads). Each robot lives on
one curriculum tile and is stepped in that tile's own small model (the tile's boxes from ``s3d_shared.scene``
plus the 0 m border floor, padded to a common size so all tile models share one size signature) — a robot never
sees the broad-phase cost of the whole map. The policy's scandots read the whole curriculum ``TerrainMap``
(identical heights inside the tile); a robot leaving its tile ends its episode.

Control: action (N, 12) → clip ±``action_clip`` → ``C.action_to_target`` held for ``C.DECIMATION`` physics steps
(``C.CONTROL_DT`` = 0.02 s). Observations come from ``s3d_shared.observation.build_observation`` (the same
function the sim executor calls) and the task rule from its ``WaypointTask``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout

from s3d_shared.go1 import constants as C
from s3d_shared.go1.model import DEFAULT_OPTIONS, PhysicsOptions
from s3d_shared.go1.state import DEFAULT_FALL, FallLimits, fall_check, local_min_ground, roll_pitch
from s3d_shared.observation import (
    OBS_DIM,
    OBS_VERSION,
    WaypointTask,
    build_observation,
    quat_rotate_inverse,
    quat_yaw,
    wrap_angle,
)
from s3d_shared.scene import scene_xml
from s3d_shared.terrain import TerrainMap

from ..rewards import RewardConfig, RewardContext
from .randomization import DRRanges, EpisodeDR, ModelPool
from .terrains import (
    RES_M,
    TILE_X_M,
    TILE_Y_M,
    CurriculumTerrain,
    TerrainConfig,
    build_curriculum,
    tile_slices,
)

#: Privileged critic extras appended to the actor observation: body-frame linear velocity × 2 (3), foot contacts (4),
#: base height above the terrain under it (1).
CRITIC_EXTRA_DIM = 8
CRITIC_DIM = OBS_DIM + CRITIC_EXTRA_DIM
CONTACT_BODIES = ("trunk", "FL_thigh", "FR_thigh", "RL_thigh", "RR_thigh")


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an env instance (stage configs fill it)."""

    num_envs: int = 1024
    nthread: int = 2
    episode_length_s: float = 15.0
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    require_heading_prob: float = 0.0
    action_clip: float = 5.0
    init_max_level: int = 2
    #: probability that an episode runs on a uniformly drawn level at or below the robot's curriculum level (keeps
    #: the small sizes in the data; only episodes at the curriculum level move it)
    easy_level_prob: float = 0.0
    #: probability that a robot which solved the top level stays there instead of moving to a random level
    #: (legged_gym's rule, 0): the largest sizes, which the capability limits rest on, get more practice
    top_stay_prob: float = 0.0
    joint_noise_rad: float = 0.1
    #: probability of a running start: the base spawns with a forward speed U(0, ``spawn_speed_mps``) (how a robot
    #: arrives at an obstacle after a long plan edge, not from a standstill)
    spawn_speed_prob: float = 0.0
    spawn_speed_mps: float = 1.5
    spawn_z_clear_m: float = 0.02
    tile_exit_margin_m: float = 0.3
    options: PhysicsOptions = DEFAULT_OPTIONS
    collision: str = "legs"
    fall: FallLimits = DEFAULT_FALL
    seed: int = 0
    #: domain randomisation (stage 5); None = none (stages I–IV)
    dr: DRRanges | None = None
    #: the observation layout (``s3d_shared.observation``): v1 point-sampled scandots, v2 pooled (stage 5 from
    #: 111.6 M steps)
    obs_version: str = OBS_VERSION


def _tile_map(ct: CurriculumTerrain, level: int, col: int) -> TerrainMap:
    res = ct.terrain.resolution
    ny, nx = round(TILE_Y_M / res), round(TILE_X_M / res)
    rows = ct.terrain.shape[0]
    r0 = rows - (level + 1) * ny
    sub = ct.terrain.heights[r0 : r0 + ny, col * nx : (col + 1) * nx]
    return TerrainMap(np.array(sub), res, (col * TILE_X_M, level * TILE_Y_M), name=f"tile_{level}_{col}")


class SensorLayout:
    """Sensors added to every tile model, and where their values sit in ``sensordata``."""

    def __init__(self) -> None:
        self.foot_found = np.array([4 * i for i in range(4)])  # (4,)
        self.foot_force = np.array([[4 * i + 1 + k for k in range(3)] for i in range(4)])  # (4, 3)
        self.foot_pos = 16 + np.arange(12).reshape(4, 3)
        self.body_found = 28 + np.arange(len(CONTACT_BODIES))
        self.torque = 28 + len(CONTACT_BODIES) + np.arange(12)
        self.size = int(self.torque[-1] + 1)

    @staticmethod
    def add_to(spec: mujoco.MjSpec) -> None:
        for f in C.FOOT_NAMES:
            s = spec.add_sensor()
            s.type, s.name = mujoco.mjtSensor.mjSENS_CONTACT, f"{f}_contact"
            s.objtype, s.objname = mujoco.mjtObj.mjOBJ_GEOM, f
            s.intprm[0], s.intprm[1], s.intprm[2] = 1 | 2, 3, 1  # data = found + force, reduce = netforce (world)
        for f in C.FOOT_NAMES:
            s = spec.add_sensor()
            s.type, s.name = mujoco.mjtSensor.mjSENS_FRAMEPOS, f"{f}_pos"
            s.objtype, s.objname = mujoco.mjtObj.mjOBJ_GEOM, f
        for b in CONTACT_BODIES:
            s = spec.add_sensor()
            s.type, s.name = mujoco.mjtSensor.mjSENS_CONTACT, f"{b}_contact"
            s.objtype, s.objname = mujoco.mjtObj.mjOBJ_BODY, b
            s.intprm[0], s.intprm[1], s.intprm[2] = 1, 0, 1
        for j in C.JOINT_NAMES:
            s = spec.add_sensor()
            s.type, s.name = mujoco.mjtSensor.mjSENS_ACTUATORFRC, f"{j}_tau"
            s.objtype, s.objname = mujoco.mjtObj.mjOBJ_ACTUATOR, j


#: top-layer cells without a box on real-ground tiles sit this far below the base layer's lowest point
_BOX_FLOOR_BELOW_M = 0.3
HFIELD_NAME = "tile_hf"


def _box_layer(ct: CurriculumTerrain, level: int, col: int) -> TerrainMap:
    """The map the tile's boxes are built from: the whole tile on old kinds; on real-ground tiles only the top
    layer (stones, steps, bars), empty cells sunk below the height field."""
    t = _tile_map(ct, level, col)
    if ct.hf_tile is None or not ct.hf_tile[level, col]:
        return t
    rs, cs = tile_slices(level, col, ct.terrain.shape[0])
    top = ct.top[rs, cs]
    floor = float(ct.base[rs, cs].min()) - _BOX_FLOOR_BELOW_M
    return TerrainMap(np.where(np.isnan(top), floor, top).astype(np.float32), t.resolution, t.origin, name=t.name)


def _add_hfield(spec: mujoco.MjSpec, ct: CurriculumTerrain, level: int, col: int) -> tuple[np.ndarray, bool]:
    """One height-field geom per tile model (same vertex count everywhere: one per tile cell). Live on real-ground
    tiles (the base layer, vertices at the cell centres like ``scene_xml``'s hfield mode); parked 50 m under the
    floor without collisions elsewhere. Returns the normalised elevation data to write after compiling."""
    ny, nx = round(TILE_Y_M / RES_M), round(TILE_X_M / RES_M)
    live = ct.hf_tile is not None and bool(ct.hf_tile[level, col])
    if live:
        rs, cs = tile_slices(level, col, ct.terrain.shape[0])
        h = ct.base[rs, cs].astype(np.float64)
    else:
        h = np.zeros((ny, nx))
    zmin, zmax = float(h.min()), float(h.max())
    top = max(zmax - zmin, 1e-3)
    rx, ry = (nx - 1) * RES_M / 2, (ny - 1) * RES_M / 2
    data = (h[::-1] - zmin) / top if zmax > zmin else np.zeros_like(h)
    hf = spec.add_hfield()
    hf.name, hf.nrow, hf.ncol, hf.size = HFIELD_NAME, ny, nx, [rx, ry, top, 0.3]
    hf.userdata = data.ravel().tolist()
    g = spec.worldbody.add_geom()
    g.name, g.type, g.hfieldname = "terrain_hf", mujoco.mjtGeom.mjGEOM_HFIELD, HFIELD_NAME
    ox, oy = col * TILE_X_M, level * TILE_Y_M
    g.pos = [ox + RES_M / 2 + rx, oy + RES_M / 2 + ry, zmin if live else -50.0]
    g.friction = [1.0, 0.005, 0.0001]
    if live:
        g.contype, g.conaffinity = 1, 0
        g.condim = 3
    else:
        g.contype, g.conaffinity = 0, 0
    return data.ravel(), live


def build_tile_models(
    ct: CurriculumTerrain, options: PhysicsOptions = DEFAULT_OPTIONS, collision: str = "legs"
) -> list[list[mujoco.MjModel]]:
    """One compiled model per tile ([level][col]), all with the same size signature (padded terrain boxes and one
    height field of the tile's cell count each), so one ``mujoco.rollout`` call steps robots on any tile."""
    xmls = []
    n_max = 0
    for lv in range(ct.n_levels):
        row = []
        for c in range(ct.n_cols):
            xml, _mode, n = scene_xml(_box_layer(ct, lv, c), 1, mode="boxes", options=options, collision=collision)
            row.append((xml, n))
            n_max = max(n_max, n)
        xmls.append(row)
    models = []
    for lv, row in enumerate(xmls):
        mrow = []
        for c, (xml, n) in enumerate(row):
            spec = mujoco.MjSpec.from_string(xml)
            for k in range(n, n_max):
                g = spec.worldbody.add_geom()
                g.name = f"pad_{k}"
                g.type = mujoco.mjtGeom.mjGEOM_BOX
                g.size = [0.01, 0.01, 0.01]
                g.pos = [0.0, 0.0, -50.0]
                g.contype, g.conaffinity = 0, 0
            data, live = _add_hfield(spec, ct, lv, c)
            SensorLayout.add_to(spec)
            m = spec.compile()
            if live:  # same contact parameters as the terrain class
                t0 = m.geom("terrain_0").id
                hid = m.geom("terrain_hf").id
                m.geom_solref[hid], m.geom_solimp[hid] = m.geom_solref[t0], m.geom_solimp[t0]
                m.geom_condim[hid], m.geom_friction[hid] = m.geom_condim[t0], m.geom_friction[t0]
            m.hfield_data[:] = data
            mrow.append(m)
        models.append(mrow)
    return models


class Go1WaypointEnv:
    """The batched env. ``step(actions)`` returns obs (N, OBS_DIM), critic_obs (N, CRITIC_DIM), reward (N,),
    terminated (N,) bool, truncated (N,) bool and an info dict; finished robots are reset inside ``step``."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.cfg = cfg
        self.n = cfg.num_envs
        self.rng = np.random.default_rng(cfg.seed)
        self.curriculum = build_curriculum(cfg.terrain)
        self.terrain = self.curriculum.terrain
        self.tile_models = build_tile_models(self.curriculum, cfg.options, cfg.collision)
        m0 = self.tile_models[0][0]
        self.sens = SensorLayout()
        assert m0.nsensordata == self.sens.size, (m0.nsensordata, self.sens.size)
        assert m0.nq == 19 and m0.nv == 18 and m0.nu == 12
        self.state_spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(m0, self.state_spec)
        d0 = mujoco.MjData(m0)
        self._state0 = np.zeros(self.nstate)
        mujoco.mj_getState(m0, d0, self._state0, self.state_spec)
        self._qp = slice(1, 1 + m0.nq)
        self._qv = slice(1 + m0.nq, 1 + m0.nq + m0.nv)
        self.dt = C.CONTROL_DT
        self.decimation = C.DECIMATION
        self.max_episode_length = round(cfg.episode_length_s / self.dt)
        self.nthread = max(1, cfg.nthread)
        self._datas = [mujoco.MjData(m0) for _ in range(self.nthread)]
        self._pool = rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        self._ctrl = np.zeros((self.n, self.decimation, 12))
        self._sout = np.zeros((self.n, self.decimation, self.nstate))
        self._dout = np.zeros((self.n, self.decimation, self.sens.size))
        # domain randomisation (stage 5): pools of randomised tile-model copies + per-episode state
        self.dr = cfg.dr
        self.steps_done = 0.0  # env steps (all robots) of this stage so far: drives the DR ramp (trainer sets it)
        self.pool = ModelPool(self.tile_models, cfg.dr, self.rng) if cfg.dr is not None else None
        self.ep_dr = EpisodeDR(self.n, cfg.dr, self.dt, float(m0.opt.timestep), self.decimation) \
            if cfg.dr is not None else None
        self.model_copy = np.zeros(self.n, dtype=np.int64)
        self._update_dr_strength()

        n = self.n
        self.state = np.tile(self._state0, (n, 1))
        self.col = np.arange(n) % self.curriculum.n_cols
        self.level = self.rng.integers(0, min(cfg.init_max_level, self.curriculum.n_levels - 1) + 1, size=n)
        self.play_level = self.level.copy()  # the level each robot's current episode runs on
        self.models: list[mujoco.MjModel] = [m0] * n
        self.last_action = np.zeros((n, 12))
        self.joint_vel_prev = np.zeros((n, 12))
        self.air_time = np.zeros((n, 4))
        self.last_contact = np.zeros((n, 4), dtype=bool)
        self.episode_len = np.zeros(n, dtype=np.int64)
        self.tile_lo = np.zeros((n, 2))
        self.task = WaypointTask(
            np.zeros((n, 3, 2)), np.ones(n, dtype=np.int64), np.zeros((n, 2)), require_heading=np.zeros(n, bool)
        )
        self.energy_j = np.zeros(n)
        self._reset(np.ones(n, dtype=bool))
        self._obs, self._critic = self._observe(np.zeros((n, 4), dtype=bool))

    # ---- resets ----------------------------------------------------------------------------------------------
    def _reset(self, mask: np.ndarray) -> None:
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            return
        easy = self.rng.random(idx.size) < self.cfg.easy_level_prob
        lv = np.where(easy, (self.rng.random(idx.size) * (self.level[idx] + 1)).astype(np.int64), self.level[idx])
        self.play_level[idx] = lv
        col = self.col[idx]
        start, yaw, wps, count, headings = self.curriculum.sample_tasks(lv, col, self.rng)
        self.task.reset(mask, wps, count, start, headings)
        self.task.require_heading[idx] = self.rng.random(idx.size) < self.cfg.require_heading_prob
        # stand on the highest cell under the footprint (as Scene.place does)
        foot = np.array([[sx * 0.19, sy * 0.13] for sx in (-1, 1) for sy in (-1, 1)])
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        fx = start[:, :1] + c * foot[None, :, 0] - s * foot[None, :, 1]
        fy = start[:, 1:] + s * foot[None, :, 0] + c * foot[None, :, 1]
        gz = np.maximum(
            self.terrain.height_at(start[:, 0], start[:, 1]), self.terrain.height_at(fx, fy).max(axis=1)
        ).astype(np.float64)
        st = np.tile(self._state0, (idx.size, 1))
        q = st[:, self._qp]
        if self.curriculum.hf_tile is not None:  # hfield surfaces interpolate between cells: a little more room
            gz = gz + 0.04 * self.curriculum.hf_tile[lv, col]
        q[:, 0], q[:, 1], q[:, 2] = start[:, 0], start[:, 1], gz + C.STAND_HEIGHT + self.cfg.spawn_z_clear_m
        q[:, 3:7] = 0.0
        q[:, 3], q[:, 6] = np.cos(yaw / 2), np.sin(yaw / 2)
        q[:, 7:19] = C.Q_STAND + self.rng.uniform(-1, 1, (idx.size, 12)) * self.cfg.joint_noise_rad
        st[:, self._qp] = q
        qv = np.zeros_like(st[:, self._qv])
        if self.cfg.spawn_speed_prob > 0.0:
            run = self.rng.random(idx.size) < self.cfg.spawn_speed_prob
            speed = np.where(run, self.rng.uniform(0.0, self.cfg.spawn_speed_mps, idx.size), 0.0)
            qv[:, 0], qv[:, 1] = speed * np.cos(yaw), speed * np.sin(yaw)  # free joint: world linear velocity first
        st[:, self._qv] = qv
        st[:, 0] = 0.0
        self.state[idx] = st
        for i, a, b in zip(idx, lv, col, strict=True):
            if self.pool is None:
                self.models[i] = self.tile_models[a][b]
            else:
                self.models[i], self.model_copy[i] = self.pool.pick(int(a), int(b), self.rng)
        if self.ep_dr is not None:
            self.ep_dr.reset(idx, self.rng)
        self.tile_lo[idx] = self.curriculum.tile_origin(lv, col)
        self.last_action[idx] = 0.0
        self.joint_vel_prev[idx] = 0.0
        self.air_time[idx] = 0.0
        self.last_contact[idx] = False
        self.episode_len[idx] = 0
        self.energy_j[idx] = 0.0

    def _update_curriculum(self, done: np.ndarray, success: np.ndarray, progressed: np.ndarray) -> None:
        nl = self.curriculum.n_levels
        done = done & (self.play_level == self.level)  # easier replay episodes do not move the curriculum
        up = done & success
        down = done & ~success & ~progressed
        self.level = np.where(up, self.level + 1, self.level)
        self.level = np.where(down, self.level - 1, self.level)
        top = self.level >= nl
        if self.cfg.top_stay_prob > 0.0:
            top &= self.rng.random(top.size) >= self.cfg.top_stay_prob  # the others stay (clipped to nl − 1 below)
        self.level[top] = self.rng.integers(0, nl, size=int(top.sum()))
        self.level = np.clip(self.level, 0, nl - 1)

    # ---- domain randomisation --------------------------------------------------------------------------------
    def dr_strength(self) -> float:
        """Current DR strength in [0, 1] (ramped over ``dr.ramp_steps`` env steps from ``dr.start_strength``)."""
        if self.dr is None:
            return 0.0
        if self.dr.ramp_steps <= 0:
            return 1.0
        s0 = self.dr.start_strength
        return float(min(1.0, s0 + (1.0 - s0) * self.steps_done / self.dr.ramp_steps))

    def _update_dr_strength(self) -> None:
        if self.dr is None:
            return
        s = round(self.dr_strength(), 2)  # model pools are rewritten only when the strength moves by 0.01
        if self.pool is not None and abs(s - self.pool.strength) > 1e-9:
            self.pool.apply(s)
        self.ep_dr.strength = s

    # ---- observation -----------------------------------------------------------------------------------------
    def _observe(self, foot_contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(actor obs, critic obs): the critic gets the clean observation; the actor's carries the DR noise."""
        qpos, qvel = self.state[:, self._qp], self.state[:, self._qv]
        clean = build_observation(qpos, qvel, self.last_action, C.Q_STAND, self.terrain, self.task,
                                  version=self.cfg.obs_version)
        obs = self.ep_dr.noisy(clean, self.rng) if self.ep_dr is not None else clean
        lin_b = quat_rotate_inverse(qpos[:, 3:7], qvel[:, 0:3])
        ground = self.terrain.height_at(qpos[:, 0], qpos[:, 1])
        critic = np.concatenate(
            [clean, lin_b * 2.0, foot_contact.astype(np.float32), (qpos[:, 2:3] - ground[:, None])], axis=1
        ).astype(np.float32)
        return obs, critic

    def observations(self) -> tuple[np.ndarray, np.ndarray]:
        """Current (obs (N, OBS_DIM), critic_obs (N, CRITIC_DIM)) float32."""
        return self._obs, self._critic

    # ---- step ------------------------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Advance one control step. Returns obs, critic_obs, reward, terminated, truncated, info (see class)."""
        a = np.clip(np.asarray(actions, dtype=np.float64), -self.cfg.action_clip, self.cfg.action_clip)
        self._push()
        self._physics(a)
        m = self._measure()
        self._task_update(m)
        fell, left, bad = self._falls(m)
        reward, parts = self._rewards(m, a, fell | left)
        self.last_action = a
        self.joint_vel_prev = m["qvel"][:, 6:18].copy()
        self.episode_len += 1
        info: dict = {"reward_terms": {k: float(v.mean()) for k, v in parts.items()}}
        terminated, truncated, foot_contact = self._episode_ends(m, fell, left, info)
        self._obs, self._critic = self._observe(foot_contact)
        if bad.any():
            self._obs = np.nan_to_num(self._obs)
            self._critic = np.nan_to_num(self._critic)
        self.steps_done += self.n
        self._update_dr_strength()
        return self._obs, self._critic, reward.astype(np.float32), terminated, truncated, info

    def _push(self) -> None:
        """DR pushes: a random horizontal velocity added to the base of robots whose push timer ran out."""
        if self.ep_dr is None:
            return
        due, dv = self.ep_dr.pushes(self.rng)
        if due.any():
            qv = self.state[:, self._qv]
            qv[:, 0:2] += dv
            self.state[:, self._qv] = qv

    def _physics(self, a: np.ndarray) -> None:
        """Targets held for ``decimation`` physics steps (DR latency: the first k sub-steps keep the previous
        target), all robots in one ``mujoco.rollout``."""
        self._ctrl[:] = C.action_to_target(a)[:, None, :]
        if self.ep_dr is not None and self.ep_dr.latency_sub.any():
            prev = C.action_to_target(self.last_action)
            hold = np.arange(self.decimation)[None, :] < self.ep_dr.latency_sub[:, None]  # (N, D)
            self._ctrl[hold] = np.broadcast_to(prev[:, None, :], self._ctrl.shape)[hold]
        self._pool.rollout(
            self.models, self._datas, self.state, self._ctrl, state=self._sout, sensordata=self._dout,
            nstep=self.decimation,
        )
        self.state[:] = self._sout[:, -1]

    def _measure(self) -> dict:
        """Sensors and base kinematics of the step just taken."""
        qpos, qvel = self.state[:, self._qp], self.state[:, self._qv]
        sd = self._dout
        tau_sub = sd[:, :, self.sens.torque]  # (N, D, 12)
        omega_sub = self._sout[:, :, self._qv][:, :, 6:]  # (N, D, 12)
        power = np.abs(tau_sub * omega_sub).sum(axis=2).mean(axis=1)  # (N,) W
        self.energy_j += power * self.dt
        quat = qpos[:, 3:7]
        return {
            "qpos": qpos, "qvel": qvel, "quat": quat, "yaw": quat_yaw(quat), "xy": qpos[:, :2],
            "foot_contact": (sd[:, :, self.sens.foot_found] > 0).any(axis=1),  # (N, 4)
            "foot_force": sd[:, :, self.sens.foot_force].mean(axis=1),  # (N, 4, 3)
            "body_contact": (sd[:, :, self.sens.body_found] > 0).any(axis=1),  # (N, 5)
            "torque": tau_sub.mean(axis=1), "power": power,
            "lin_b": quat_rotate_inverse(quat, qvel[:, 0:3]), "ang_b": qvel[:, 3:6],
            "grav_b": -quat_rotate_inverse(quat, np.broadcast_to(np.array([0.0, 0.0, 1.0]), (self.n, 3))),
        }

    def _task_update(self, m: dict) -> None:
        """Goal quantities of the step just taken (before advancing the task), then advance the task."""
        xy, yaw = m["xy"], m["yaw"]
        d = self.task.next_xy() - xy
        dist = np.hypot(d[:, 0], d[:, 1])
        m["goal_dist"] = dist
        m["goal_dir"] = d / np.maximum(dist, 1e-6)[:, None]
        m["yaw_err_goal"] = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - yaw)
        m["yaw_err_target"] = wrap_angle(self.task.target_heading() - yaw)
        m["near"] = dist <= self.task.reach_radius_m
        m["reached"] = self.task.update(xy, yaw)
        m["finished"] = self.task.finished

    def _falls(self, m: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(fell, left the tile, non-finite state): the fall rule is ``s3d_shared.go1.state.fall_check``."""
        lim = self.cfg.fall
        qpos = m["qpos"]
        roll, pitch = roll_pitch(m["quat"])
        ground = local_min_ground(self.terrain, qpos[:, 0], qpos[:, 1], lim.ground_window_m)
        fell, _code = fall_check(m["body_contact"][:, 0], roll, pitch, qpos[:, 2] - ground, lim)
        rel = m["xy"] - self.tile_lo
        mg = self.cfg.tile_exit_margin_m
        left = (rel[:, 0] < -mg) | (rel[:, 0] > TILE_X_M + mg) | (rel[:, 1] < -mg) | (rel[:, 1] > TILE_Y_M + mg)
        bad = ~np.all(np.isfinite(self.state), axis=1)
        return fell | bad, left, bad

    def _rough_amp(self) -> np.ndarray:
        """(N,) m: the roughness amplitude of each robot's episode tile on rough columns, 0 elsewhere."""
        ct = self.curriculum
        return np.where(ct.rough_column[self.col], ct.params[self.play_level, self.col], 0.0)

    def _rewards(self, m: dict, a: np.ndarray, ended: np.ndarray) -> tuple[np.ndarray, dict]:
        """Feet air time bookkeeping (legged_gym) and the reward terms."""
        foot_contact = m["foot_contact"]
        contact_filt = foot_contact | self.last_contact
        self.last_contact = foot_contact
        first_contact = (self.air_time > 0.0) & contact_filt
        self.air_time += self.dt
        air_time_at_contact = self.air_time * first_contact
        self.air_time *= ~contact_filt
        qpos, qvel = m["qpos"], m["qvel"]
        ctx = RewardContext(
            dt=self.dt, lin_vel_b=m["lin_b"], ang_vel_b=m["ang_b"], gravity_b=m["grav_b"], joint_pos=qpos[:, 7:19],
            joint_vel=qvel[:, 6:18], joint_vel_prev=self.joint_vel_prev, joint_pos_default=C.Q_STAND,
            joint_lower=C.JOINT_LOWER, joint_upper=C.JOINT_UPPER, action=a, last_action=self.last_action,
            torque=m["torque"], power_w=m["power"], goal_dir_w=m["goal_dir"], goal_dist=m["goal_dist"],
            vel_w=qvel[:, 0:3], yaw_err_goal=m["yaw_err_goal"], yaw_err_target=m["yaw_err_target"],
            near_goal=m["near"], reached=m["reached"], finished=m["finished"], fell=ended,
            foot_contact=foot_contact, foot_force=m["foot_force"], body_contact=m["body_contact"],
            foot_first_contact=first_contact, foot_air_time=air_time_at_contact,
            edge_tile=self.curriculum.edge_column[self.col], rough_tile=self.curriculum.rough_column[self.col],
            rough_amp_m=self._rough_amp(),
            time_left_s=(self.max_episode_length - self.episode_len - 1) * self.dt,
        )
        reward, parts = self.cfg.rewards.compute(ctx)
        return np.nan_to_num(reward, nan=0.0, posinf=0.0, neginf=0.0), parts

    def _episode_ends(
        self, m: dict, fell: np.ndarray, left: np.ndarray, info: dict
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Terminations, time-outs, episode records, curriculum moves and resets; returns (terminated, truncated,
        the foot-contact view for the next observation (cleared for reset robots))."""
        finished, foot_contact = m["finished"], m["foot_contact"]
        truncated = (self.episode_len >= self.max_episode_length) & ~finished & ~fell & ~left
        terminated = finished | fell | left
        done = terminated | truncated
        if np.any(done):
            progressed = self.task.index > 0
            info["episodes"] = {
                "success": finished[done].astype(np.float32),
                "fell": fell[done].astype(np.float32),
                "left_tile": (left & ~fell)[done].astype(np.float32),
                "waypoints_reached": self.task.index[done].astype(np.float32),
                "energy_j": self.energy_j[done].astype(np.float32),
                "kind": self.col[done].copy(),
                "level": self.play_level[done].copy(),
            }
            self._update_curriculum(done, finished, progressed)
            self._reset(done)
            foot_contact = np.where(done[:, None], False, foot_contact)  # the reset robots' states are fresh
        return terminated, truncated, foot_contact

    def level_summary(self) -> dict[str, float]:
        """Mean curriculum level per terrain kind."""
        out: dict[str, float] = {}
        for k in sorted(set(self.curriculum.kinds)):
            cols = [i for i, kk in enumerate(self.curriculum.kinds) if kk == k]
            m = np.isin(self.col, cols)
            if m.any():
                out[k] = float(self.level[m].mean())
        return out

    def close(self) -> None:
        """Stop the rollout thread pool."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None
