"""Policies the sim can run: ``StandPolicy`` (zero actions: holds the standing pose) and the trained policy.

``resolve_policy(name, default)``: ``"stand"`` → ``StandPolicy``; ``"trot"`` → ``TrotPolicy`` (scripted flat-ground
walker, a new instance each call); ``"default"`` → the committed policy (``models/policy/policy.npz`` via
``s3d_shared.policy.load_policy``); any other NAME (letters, digits, ``_``, ``-``) → ``models/NAME/policy.npz``.
A plan message can only name policies (never a host path), and every failure gives the same message, so it cannot
probe the host's files. Only the operator's ``default`` (``S3D_SIM_POLICY``) may be a path to a ``.npz``.
Loaded policies are cached per name (they are stateless MLPs, safe to share between robots/threads).
"""

from __future__ import annotations

import re
import threading
from pathlib import PurePath
from typing import Any

import numpy as np

from s3d_shared.capability import models_dir
from s3d_shared.go1 import constants as C
from s3d_shared.observation import OBS_DIM
from s3d_shared.policy import MLPPolicy, load_policy


class StandPolicy:
    """Outputs zero actions, so the joint targets stay at the standing pose ``Q_STAND``. It never walks: plans
    executed with it fail by timeout (honestly), which is what tests of the machinery expect."""

    def __init__(self, obs_dim: int = OBS_DIM) -> None:
        self.obs_dim = obs_dim
        self.action_dim = C.NUM_JOINTS
        self.meta: dict[str, Any] = {"kind": "stand", "action_scale": C.ACTION_SCALE}

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Zeros (N, 12) for observations (N, obs_dim)."""
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"observation must be (N, {self.obs_dim}), got {obs.shape}")
        return np.zeros((obs.shape[0], self.action_dim), dtype=np.float32)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """No internal state."""


class TrotPolicy:
    """A SCRIPTED trot that walks to the waypoints on flat ground, for demos of the machinery when no trained
    policy exists (not the thesis's learned policy: it ignores the height scan and cannot climb or jump).

    From the goal features of the observation (bearing and distance to the next waypoint, target-heading error) it
    picks a forward speed and a yaw rate — turn in place when the waypoint is more than 0.6 rad off, walk when it
    is ahead, align the heading near the waypoint, stand still once within 0.18 m and 2.5° — and turns them into a
    trot (diagonal pairs, period ``period_s``, foot lift ``lift_m``) through leg inverse kinematics. The speed map
    ``v_cmd = (v + 0.36) / 0.66`` compensates the gait's measured backward drift on flat ground with these PD gains.
    """

    def __init__(self, period_s: float = 0.4, lift_m: float = 0.14, height_m: float = 0.27) -> None:
        self.obs_dim = OBS_DIM
        self.action_dim = C.NUM_JOINTS
        self.meta: dict[str, Any] = {"kind": "trot (scripted)", "action_scale": C.ACTION_SCALE}
        self.period_s, self.lift_m, self.height_m = period_s, lift_m, height_m
        self.phase = np.zeros(0)
        legs = C.LEGS
        self._hip = np.array([[C.LEG_FRONT[g] * C.HIP_OFFSET[0], C.LEG_SIDE[g] * (C.HIP_OFFSET[1] + C.THIGH_OFFSET_Y)]
                              for g in legs])  # (4, 2) m, foot neutral points in the body frame
        self._offset = np.array([0.0 if g in ("FL", "RR") else 0.5 for g in legs])  # diagonal pairs

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Restart the gait of the robots in ``mask`` (all when None)."""
        if mask is None or self.phase.size != np.size(mask):
            self.phase = np.zeros(0 if mask is None else np.size(mask))
        else:
            self.phase[np.asarray(mask, dtype=bool)] = 0.0

    def _command(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        bearing = np.arctan2(obs[:, 43], obs[:, 42])
        dist = obs[:, 44]
        dh = np.arctan2(obs[:, 46], obs[:, 45])
        far = dist > 0.18
        turn_first = far & (np.abs(bearing) > 0.6)
        v = np.where(far & ~turn_first, np.clip(0.6 * dist, 0.1, 0.35) * np.cos(bearing), 0.0)
        v = np.where(far, v, 0.5 * dist * np.cos(bearing))
        w = np.where(far, np.clip(1.5 * bearing, -1.0, 1.0), np.clip(1.5 * dh, -0.8, 0.8))
        stop = ~far & (np.abs(dh) < np.deg2rad(2.5))
        return v, w, stop

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions (N, 12) for observations (N, OBS_DIM)."""
        obs = np.asarray(obs, dtype=np.float64)
        n = obs.shape[0]
        if self.phase.size != n:
            self.phase = np.zeros(n)
        v, w, stop = self._command(obs)
        v_cmd = (v + 0.36) / 0.66
        period = self.period_s
        p = (self.phase[:, None] + self._offset[None, :]) % 1.0  # (N, 4)
        # stance foot velocity in the body frame: -(v + w × r)
        vfx = -(v_cmd[:, None] - w[:, None] * self._hip[None, :, 1])
        vfy = -(w[:, None] * self._hip[None, :, 0])
        dx, dy = vfx * period / 2, vfy * period / 2
        stance = p < 0.5
        u = np.where(stance, p / 0.5, (p - 0.5) / 0.5)
        s_curve = 0.5 - 0.5 * np.cos(np.pi * u)
        ox = np.where(stance, -dx / 2 + dx * u, dx / 2 - dx * s_curve)
        oy = np.where(stance, -dy / 2 + dy * u, dy / 2 - dy * s_curve)
        lift = np.where(stance, 0.0, self.lift_m * np.sin(np.pi * u))
        pz = -self.height_m + lift
        abd = np.arcsin(np.clip(oy / self.height_m, -0.5, 0.5))
        t1, t2 = _leg_ik(ox, pz)
        q = np.stack([abd, t1, t2], axis=-1).reshape(n, 12)
        a = (q - C.Q_STAND) / C.ACTION_SCALE
        a[stop] = 0.0
        self.phase = np.where(stop, 0.0, (self.phase + C.CONTROL_DT / period) % 1.0)
        return a.astype(np.float32)


def _leg_ik(px: np.ndarray, pz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Thigh and knee angles (rad) putting the foot at (px, pz) m from the thigh joint in the leg plane (knee back)."""
    l1, l2 = C.THIGH_LENGTH, C.CALF_LENGTH
    r = np.clip(np.hypot(px, pz), 0.05, l1 + l2 - 1e-3)
    t2 = -np.arccos(np.clip((r * r - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1.0, 1.0))
    t1 = np.arctan2(-px, -pz) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    return t1, t2


_cache: dict[tuple[str, bool], Any] = {}
_lock = threading.Lock()


class PolicyError(ValueError):
    """The requested policy cannot be loaded."""


_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")


def _unavailable(key: str) -> PolicyError:
    shown = key if _NAME.match(key) else "(not a policy name)"
    return PolicyError(f"policy {shown} is not available: name 'default', 'stand', 'trot' or a folder under "
                       "models/ that holds a policy.npz")


def _load(key: str, from_operator: bool) -> Any:
    if key == "stand":
        return StandPolicy()
    if key == "default":
        return load_policy()
    if _NAME.match(key):
        return MLPPolicy.load(models_dir() / key / "policy.npz")
    if from_operator:  # S3D_SIM_POLICY may be a path
        return MLPPolicy.load(key)
    raise FileNotFoundError(key)


def policy_label(name: str) -> str:
    """A short label for an operator's policy name, as benches print it beside others: ``default``, ``trot``, a
    folder under ``models/`` as given, and for a ``.npz`` path its folder (``models/policy-next/policy.npz`` →
    ``policy-next``) or, for any other file name, its stem (``/tmp/policy-next-60M.npz`` → ``policy-next-60M``)."""
    if name.endswith(".npz"):
        path = PurePath(name)
        return path.parent.name if path.stem == "policy" and path.parent.name else path.stem
    return name


def resolve_policy(name: str | None, default: str = "default") -> Any:
    """A policy object for ``name`` (a plan message's policy NAME; None → the operator's ``default``, which may be
    a path). Raises ``PolicyError`` with one uniform message for any name that cannot be served."""
    key = name or default
    from_operator = name is None
    if key == "trot":
        return TrotPolicy()  # stateful (gait phase): one per execution, never shared
    with _lock:
        cache_key = (key, from_operator)
        if cache_key in _cache:
            return _cache[cache_key]
        try:
            pol = _load(key, from_operator)
        except (OSError, ValueError, KeyError) as exc:
            if from_operator:
                raise PolicyError(f"the sim's default policy {key!r} cannot be loaded: {exc}") from None
            raise _unavailable(key) from None
        _cache[cache_key] = pol
        return pol
