"""Domain randomisation of the batched Go1 env (stage 5): every range named once, in ``DRRanges``.

Per-robot physics parameters (friction, trunk mass and CoM, motor strength, Kp, Kd) live in the MuJoCo model, and
tile models are shared by many robots. So each tile gets a *pool* of ``pool_size`` model copies
(``copy.deepcopy`` of the compiled tile model, same size signature, so one ``mujoco.rollout`` call still steps all
robots); each copy holds one draw of the parameters, and a robot is assigned a random copy of its tile at every
reset. The draws are stored as unit samples ``u`` so that the ramp (``strength`` s ∈ [0, 1], a curriculum on DR
strength) rescales them without redrawing: a range (lo, hi) around the nominal value v becomes
(v + s·(lo − v), v + s·(hi − v)).

Per-robot, per-episode (no model needed): action latency (0–``latency_s``, applied as physics sub-steps that still
hold the previous target), observation noise (actor observation only — the critic and the exported policy's
deployment input stay clean), missing scan points, pushes (a random horizontal velocity added to the base every
``push_interval_s``).
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from s3d_shared.go1 import constants as C
from s3d_shared.observation import OBS_DIM


@dataclass(frozen=True)
class DRRanges:
    """The randomisation ranges at full strength (s = 1); nominal values are friction 1, mass/CoM 0, scales 1."""

    #: contact friction coefficient (feet and terrain), nominal 1.0. Down to 0.15, not the issue's 0.3: trained
    #: on 0.3-1.25, segment 2 fell from 0.92 to 0.04 success on the 0.15 friction cell the stage-IV policy held
    friction: tuple[float, float] = (0.15, 1.25)
    added_mass_kg: tuple[float, float] = (-1.0, 3.0)  # added to the trunk
    com_shift_m: float = 0.05  # trunk CoM shift, uniform ±x, ±y (±half that in z)
    motor_strength: tuple[float, float] = (0.9, 1.1)  # scales kp, kd and the torque limit
    kp_scale: tuple[float, float] = (0.9, 1.1)
    kd_scale: tuple[float, float] = (0.9, 1.1)
    latency_s: float = 0.02  # action latency U(0, latency_s), whole physics sub-steps (0.005 s)
    push_mps: float = 0.6  # horizontal velocity kick, magnitude U(0, push_mps), random direction
    push_interval_s: tuple[float, float] = (5.0, 10.0)
    #: Gaussian observation noise std in observation units (after the obs scales), per channel group
    noise_ang_vel: float = 0.05  # = 0.2 rad/s × ANG_VEL_SCALE
    noise_gravity: float = 0.05
    noise_joint_pos: float = 0.01  # rad
    noise_joint_vel: float = 0.075  # = 1.5 rad/s × JOINT_VEL_SCALE
    noise_scan_m: float = 0.03
    scan_missing_prob: float = 0.02  # a scan point reads 0 (nominal ground) with this probability
    pool_size: int = 8  # model copies per tile
    #: env steps (all robots) over which the strength ramps 0 → 1 (0: full strength at once)
    ramp_steps: float = 20e6
    #: strength at step 0
    start_strength: float = 0.2

    def to_dict(self) -> dict:
        return asdict(self)


def _lerp_range(rng: tuple[float, float], nominal: float, s: float) -> tuple[float, float]:
    return nominal + s * (rng[0] - nominal), nominal + s * (rng[1] - nominal)


def noise_std_vector(r: DRRanges) -> np.ndarray:
    """(OBS_DIM,) noise std per observation channel (0 on the last action and the goal channels)."""
    std = np.zeros(OBS_DIM, dtype=np.float32)
    std[0:3] = r.noise_ang_vel
    std[3:6] = r.noise_gravity
    std[6:18] = r.noise_joint_pos
    std[18:30] = r.noise_joint_vel
    std[49:OBS_DIM] = r.noise_scan_m
    return std


@dataclass
class ModelParams:
    """Physics parameters of one model copy (for tests and the card)."""

    friction: float
    added_mass_kg: float
    com_shift_m: np.ndarray
    motor_strength: float
    kp_scale: float
    kd_scale: float


class ModelPool:
    """``pool_size`` randomised copies of each tile model; ``apply(strength)`` rewrites their parameters."""

    def __init__(self, tile_models: list[list[mujoco.MjModel]], ranges: DRRanges, rng: np.random.Generator) -> None:
        self.ranges = ranges
        self.m = max(1, ranges.pool_size)
        self.copies = [[[copy.deepcopy(tm) for _ in range(self.m)] for tm in row] for row in tile_models]
        m0 = tile_models[0][0]
        self.trunk = m0.body("trunk").id
        self.base_friction = m0.geom_friction[:, 0].copy()
        self.base_mass = float(m0.body_mass[self.trunk])
        self.base_ipos = m0.body_ipos[self.trunk].copy()
        self.base_force = m0.actuator_forcerange.copy()
        nl, nc = len(tile_models), len(tile_models[0])
        self.u = rng.random((nl, nc, self.m, 6))  # friction, mass, strength, kp, kd, (spare)
        self.u_com = rng.uniform(-1.0, 1.0, (nl, nc, self.m, 3))
        self.strength = -1.0

    def params(self, lv: int, c: int, k: int, s: float | None = None) -> ModelParams:
        r = self.ranges
        s = self.strength if s is None else s
        u = self.u[lv, c, k]

        def pick(rr: tuple[float, float], nom: float, x: float) -> float:
            lo, hi = _lerp_range(rr, nom, s)
            return float(lo + x * (hi - lo))

        return ModelParams(
            friction=pick(r.friction, 1.0, u[0]),
            added_mass_kg=pick(r.added_mass_kg, 0.0, u[1]),
            com_shift_m=s * r.com_shift_m * self.u_com[lv, c, k] * np.array([1.0, 1.0, 0.5]),
            motor_strength=pick(r.motor_strength, 1.0, u[2]),
            kp_scale=pick(r.kp_scale, 1.0, u[3]),
            kd_scale=pick(r.kd_scale, 1.0, u[4]),
        )

    def apply(self, strength: float) -> None:
        """Write every copy's parameters at ``strength`` (no-op when unchanged)."""
        strength = float(np.clip(strength, 0.0, 1.0))
        if abs(strength - self.strength) < 1e-9:
            return
        self.strength = strength
        for lv, row in enumerate(self.copies):
            for c, cps in enumerate(row):
                for k, m in enumerate(cps):
                    p = self.params(lv, c, k)
                    m.geom_friction[:, 0] = self.base_friction * p.friction
                    m.body_mass[self.trunk] = self.base_mass + p.added_mass_kg
                    m.body_ipos[self.trunk] = self.base_ipos + p.com_shift_m
                    kp = C.KP * p.kp_scale * p.motor_strength
                    kd = C.KD * p.kd_scale * p.motor_strength
                    m.actuator_gainprm[:, 0] = kp
                    m.actuator_biasprm[:, 1] = -kp
                    m.actuator_biasprm[:, 2] = -kd
                    m.actuator_forcerange[:] = self.base_force * p.motor_strength

    def pick(self, lv: int, c: int, rng: np.random.Generator) -> tuple[mujoco.MjModel, int]:
        k = int(rng.integers(self.m))
        return self.copies[lv][c][k], k


class EpisodeDR:
    """Per-robot, per-episode randomisation state: latency sub-steps, push timers; obs noise."""

    def __init__(self, n: int, ranges: DRRanges, control_dt: float, physics_dt: float, decimation: int) -> None:
        self.r = ranges
        self.n = n
        self.control_dt = control_dt
        self.physics_dt = physics_dt
        self.decimation = decimation
        self.latency_sub = np.zeros(n, dtype=np.int64)  # physics sub-steps that still hold the previous target
        self.push_timer = np.full(n, np.inf)
        self.noise_std = noise_std_vector(ranges)
        self.strength = 0.0

    def reset(self, idx: np.ndarray, rng: np.random.Generator) -> None:
        s = self.strength
        max_sub = int(round(s * self.r.latency_s / self.physics_dt))
        self.latency_sub[idx] = rng.integers(0, min(max_sub, self.decimation) + 1, size=idx.size)
        self.push_timer[idx] = rng.uniform(*self.r.push_interval_s, size=idx.size) if s > 0 else np.inf

    def pushes(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Advance the push timers by one control step; returns (robots pushed (N,) bool, dv_xy (N, 2) m/s)."""
        self.push_timer -= self.control_dt
        due = self.push_timer <= 0.0
        dv = np.zeros((self.n, 2))
        k = int(due.sum())
        if k:
            mag = rng.uniform(0.0, self.strength * self.r.push_mps, k)
            ang = rng.uniform(-np.pi, np.pi, k)
            dv[due] = np.stack([mag * np.cos(ang), mag * np.sin(ang)], axis=1)
            self.push_timer[due] = rng.uniform(*self.r.push_interval_s, size=k)
        return due, dv

    def noisy(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The actor observation with noise and missing scan points (a new array; ``obs`` is untouched)."""
        s = self.strength
        if s <= 0.0:
            return obs
        out = obs + (rng.standard_normal(obs.shape).astype(np.float32) * (s * self.noise_std)[None, :])
        miss = rng.random((obs.shape[0], OBS_DIM - 49)) < s * self.r.scan_missing_prob
        out[:, 49:][miss] = 0.0
        return out.astype(np.float32)
