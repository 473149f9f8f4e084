"""Go1 state helpers shared by the sim executor and the trainer: fall detection and energy accounting.

All functions are batched over N robots of a ``s3d_shared.scene.Scene`` (numpy arrays, SI units).

Energy (docs/architecture.md §3.1): per physics step of ``dt`` seconds, ``energy_j += Σ_j |τ_j ω_j| dt`` (mechanical
work the 12 motors do, positive) and ``energy_signed_j += Σ_j τ_j ω_j dt`` (the thesis's Σ τ·ω Δt, negative work
counted negative). τ is the torque the actuator really applied during the step and ω the mean of the joint
velocities at the start and end of the step (trapezoid rule). With the implicit(fast) integrator MuJoCo applies the
PD damping at the END velocity, so the applied torque is ``actuator_force − kv·(ω₁ − ω₀)`` (unless saturated at its
limit). With both corrections the signed sum equals the kinetic-energy change to ~1 % (tests/shared/test_go1.py);
the naive ``actuator_force · ω₀`` is off by >100 % when targets jump. ``EnergyMeter`` does this around ``mj_step``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from s3d_shared.rules import DEFAULT_FALL, FallLimits

__all__ = ["DEFAULT_FALL", "FallLimits", "FALL_REASONS", "fall_check", "fallen", "roll_pitch",
           "local_min_ground", "trunk_contacts", "foot_contacts", "energy_increment", "EnergyMeter"]




def roll_pitch(quat_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad, ZYX Euler) of quaternions (..., 4) in MuJoCo (w, x, y, z) order."""
    w, x, y, z = (quat_wxyz[..., i] for i in range(4))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def trunk_contacts(scene, d: mujoco.MjData) -> np.ndarray:
    """(N,) bool: robot's trunk box is in contact with the terrain (``scene``: a ``Scene``)."""
    out = np.zeros(scene.n_robots, dtype=bool)
    if d.ncon == 0:
        return out
    g = d.contact.geom[: d.ncon]  # (ncon, 2)
    is_trunk = getattr(scene, "_is_trunk", None)
    if is_trunk is None:
        is_trunk = np.zeros(scene.model.ngeom, dtype=bool)
        is_trunk[scene.trunk_geom] = True
        scene._is_trunk = is_trunk
    hit = is_trunk[g[:, 0]] | is_trunk[g[:, 1]]
    if np.any(hit):
        gg = np.where(is_trunk[g[hit, 0]], g[hit, 0], g[hit, 1])
        out[scene.geom_robot[gg]] = True
    return out


def foot_contacts(scene, d: mujoco.MjData) -> np.ndarray:
    """(N, 4) bool: each robot's feet (``FOOT_NAMES`` order) touching the terrain."""
    out = np.zeros((scene.n_robots, 4), dtype=bool)
    if d.ncon == 0:
        return out
    lut = getattr(scene, "_foot_lut", None)
    if lut is None:  # geom id -> flat (robot * 4 + foot) index, -1 for other geoms
        lut = np.full(scene.model.ngeom, -1, dtype=np.int64)
        lut[scene.foot_geom.ravel()] = np.arange(scene.foot_geom.size)
        scene._foot_lut = lut
    g = d.contact.geom[: d.ncon]
    terrain = scene.geom_robot[g] < 0  # (ncon, 2)
    for a, b in ((0, 1), (1, 0)):
        idx = lut[g[:, a]]
        hit = (idx >= 0) & terrain[:, b]
        out.reshape(-1)[idx[hit]] = True
    return out


def local_min_ground(terrain, x: np.ndarray, y: np.ndarray, window_m: float) -> np.ndarray:
    """Lowest terrain height (m) at the 9 points of a ±``window_m`` square around each (x, y) (0 off the map)."""
    hx = np.asarray(x, dtype=np.float64)[:, None] + window_m * _WINDOW[None, :, 0]
    hy = np.asarray(y, dtype=np.float64)[:, None] + window_m * _WINDOW[None, :, 1]
    return terrain.height_at(hx, hy, outside=0.0).min(axis=1).astype(np.float64)


_WINDOW = np.array([(i, j) for i in (-1.0, 0.0, 1.0) for j in (-1.0, 0.0, 1.0)])  # (9, 2) unit offsets


def fallen(scene, d: mujoco.MjData, limits: FallLimits = DEFAULT_FALL) -> tuple[np.ndarray, list[str]]:
    """(N,) bool fallen, and per robot the reason: ``""``, ``"trunk_contact"``, ``"roll"``, ``"pitch"``, ``"height"``.
    """
    q = d.qpos[scene.qpos_idx]
    roll, pitch = roll_pitch(q[:, 3:7])
    top = getattr(scene, "_terrain_top", None)
    if top is None:
        top = scene._terrain_top = max(float(scene.terrain.heights.max()), 0.0)
    if np.all(q[:, 2] - top >= limits.min_height_m):  # above every cell: no lookup needed
        ground = np.full(scene.n_robots, -np.inf)
    else:
        ground = local_min_ground(scene.terrain, q[:, 0], q[:, 1], limits.ground_window_m)
    tc = trunk_contacts(scene, d) if limits.trunk_contact else np.zeros(scene.n_robots, bool)
    fell, code = fall_check(tc, roll, pitch, q[:, 2] - ground, limits)
    return fell, [FALL_REASONS[c] for c in code]


#: Fall reason per code of ``fall_check`` (0 = not fallen); the first rule that holds names the fall.
FALL_REASONS = ("", "trunk_contact", "roll", "pitch", "height")


def fall_check(
    trunk_contact: np.ndarray, roll: np.ndarray, pitch: np.ndarray, height_m: np.ndarray,
    limits: FallLimits = DEFAULT_FALL,
) -> tuple[np.ndarray, np.ndarray]:
    """The fall rule on arrays of N robots: trunk box touching the terrain (bool), roll and pitch (rad), trunk
    height above the local minimum ground (m). Returns (fell (N,) bool, code (N,) int8 indexing ``FALL_REASONS``)."""
    checks = (
        np.asarray(trunk_contact, dtype=bool) & limits.trunk_contact,
        np.abs(roll) > limits.max_roll_rad,
        np.abs(pitch) > limits.max_pitch_rad,
        np.asarray(height_m) < limits.min_height_m,
    )
    code = np.zeros(np.shape(roll), dtype=np.int8)
    for k in range(len(checks), 0, -1):  # the first rule that holds wins
        code = np.where(checks[k - 1], k, code).astype(np.int8)
    return code > 0, code


def energy_increment(tau: np.ndarray, omega: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Energy of one step: (Σ|τ·ω|·dt, Σ τ·ω·dt) in J, each (N,), for ``tau``, ``omega`` (N, 12) N·m, rad/s."""
    p = np.asarray(tau, dtype=np.float64) * np.asarray(omega, dtype=np.float64)
    return np.abs(p).sum(axis=-1) * dt, p.sum(axis=-1) * dt


class EnergyMeter:
    """Steps a scene and accumulates per-robot energy.

    ``meter.step(d, nstep)`` runs ``nstep`` ``mj_step`` calls and adds each step's Σ|τω|dt and Στωdt to
    ``energy_j`` and ``energy_signed_j`` (both (N,) J); ``reset(mask)`` zeroes robots in ``mask``.
    """

    def __init__(self, scene) -> None:
        self.scene = scene
        self.dt = float(scene.model.opt.timestep)
        self.energy_j = np.zeros(scene.n_robots)
        self.energy_signed_j = np.zeros(scene.n_robots)
        self._dof = scene.qvel_idx[:, 6:]
        self._act = scene.ctrl_idx
        m = scene.model
        implicit = m.opt.integrator in (mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
        self._kv = -m.actuator_biasprm[self._act, 2] if implicit else np.zeros(self._act.shape)  # (N, 12)
        self._fmax = m.actuator_forcerange[self._act, 1]  # (N, 12) N·m
        n = scene.n_robots
        # fast path: robots laid out back to back (as s3d_shared.scene builds them) -> reshaped views, no gathers
        self._contiguous = (
            m.nv == 18 * n and m.nu == 12 * n
            and np.array_equal(scene.qvel_idx.ravel(), np.arange(18 * n))
            and np.array_equal(self._act.ravel(), np.arange(12 * n))
        )

    def _omega(self, d: mujoco.MjData) -> np.ndarray:
        if self._contiguous:
            return d.qvel.reshape(-1, 18)[:, 6:].copy()
        return d.qvel[self._dof]

    def _tau(self, d: mujoco.MjData) -> np.ndarray:
        return d.actuator_force.reshape(-1, 12) if self._contiguous else d.actuator_force[self._act]

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Zero the accumulators of robots in ``mask`` (N,) bool (all when None)."""
        m = slice(None) if mask is None else mask
        self.energy_j[m] = 0.0
        self.energy_signed_j[m] = 0.0

    def step(self, d: mujoco.MjData, nstep: int = 1, active: np.ndarray | None = None) -> None:
        """Advance ``nstep`` physics steps; only robots in ``active`` (N,) bool (all when None) accumulate."""
        m = self.scene.model
        for _ in range(nstep):
            omega0 = self._omega(d)
            mujoco.mj_step(m, d)
            omega1 = self._omega(d)
            tau = self._tau(d)
            tau = np.where(np.abs(tau) >= self._fmax - 1e-9, tau, tau - self._kv * (omega1 - omega0))
            e_abs, e_sig = energy_increment(tau, 0.5 * (omega0 + omega1), self.dt)
            if active is not None:
                e_abs, e_sig = e_abs * active, e_sig * active
            self.energy_j += e_abs
            self.energy_signed_j += e_sig
