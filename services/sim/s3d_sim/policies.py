"""Policies the sim can run: ``StandPolicy`` (zero actions: holds the standing pose) and the trained policy.

``resolve_policy(name)``: ``"stand"`` → ``StandPolicy``; ``"default"`` → the committed policy
(``models/policy/policy.npz`` via ``s3d_shared.policy.load_policy``); anything else → a path to a policy ``.npz``.
Loaded policies are cached per name (they are stateless MLPs, safe to share between robots/threads).
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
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


_cache: dict[str, Any] = {}
_lock = threading.Lock()


class PolicyError(ValueError):
    """The requested policy cannot be loaded."""


def resolve_policy(name: str | None, default: str = "default") -> Any:
    """A policy object for ``name`` (None → ``default``); raises ``PolicyError`` with the reason."""
    key = name or default
    with _lock:
        if key in _cache:
            return _cache[key]
        try:
            if key == "stand":
                pol: Any = StandPolicy()
            elif key == "default":
                pol = load_policy()
            else:
                pol = MLPPolicy.load(key)
        except FileNotFoundError as exc:
            raise PolicyError(f"policy {key!r} not found ({exc.filename or exc})") from None
        except (OSError, ValueError, KeyError) as exc:
            raise PolicyError(f"policy {key!r} cannot be loaded: {exc}") from None
        _cache[key] = pol
        return pol
