"""Reward terms, one module per term (MuJoCo Playground style), combined by a ``RewardConfig``.

Each module has ``compute(ctx: RewardContext, **params) -> (N,)``; modules with ``SPARSE = True`` are added as is,
the others are multiplied by the control period dt (legged_gym convention), so a dense weight is "per second".
Dense modules with ``UNCLIPPED = True`` are added after the ``only_positive`` clip, so that a penalty larger than
the positive terms still has a gradient (clipped, sprinting cost at most the lost tracking reward).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np

from . import (
    action_rate,
    ang_vel_xy,
    collision,
    dof_acc,
    dof_pos_limits,
    energy,
    feet_air_time,
    finish,
    heading_alignment,
    hip_pos,
    lin_vel_z,
    orientation,
    overspeed,
    rough_overspeed,
    sideways,
    stumble,
    termination,
    torques,
    tracking_goal_vel,
    tracking_yaw,
    turn_accel,
    waypoint,
)
from .context import RewardContext

TERMS: dict[str, ModuleType] = {
    m.__name__.rsplit(".", 1)[-1]: m
    for m in (
        tracking_goal_vel,
        tracking_yaw,
        heading_alignment,
        waypoint,
        finish,
        termination,
        overspeed,
        rough_overspeed,
        turn_accel,
        lin_vel_z,
        ang_vel_xy,
        orientation,
        torques,
        energy,
        dof_acc,
        action_rate,
        collision,
        stumble,
        sideways,
        hip_pos,
        dof_pos_limits,
        feet_air_time,
    )
}


@dataclass(frozen=True)
class RewardConfig:
    """Weights per term (0 or absent = off) and keyword parameters per term.

    ``only_positive``: clip the dense sum at 0 before adding the sparse terms (legged_gym), so that ending an
    episode early never pays off against a stream of penalties.
    """

    weights: dict[str, float] = field(default_factory=dict)
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    only_positive: bool = True

    def __post_init__(self) -> None:
        unknown = set(self.weights) - set(TERMS)
        if unknown:
            raise ValueError(f"unknown reward terms: {sorted(unknown)}")

    def compute(self, ctx: RewardContext) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Total reward (N,) and each weighted term (N,) by name."""
        dense = np.zeros(ctx.lin_vel_b.shape[0])
        after_clip = np.zeros(ctx.lin_vel_b.shape[0])  # sparse and UNCLIPPED terms
        parts: dict[str, np.ndarray] = {}
        for name, w in self.weights.items():
            if w == 0.0:
                continue
            mod = TERMS[name]
            v = mod.compute(ctx, **self.params.get(name, {})) * w
            sparse = getattr(mod, "SPARSE", False)
            if not sparse:
                v = v * ctx.dt
            if sparse or getattr(mod, "UNCLIPPED", False):
                after_clip += v
            else:
                dense += v
            parts[name] = v
        if self.only_positive:
            dense = np.maximum(dense, 0.0)
        return dense + after_clip, parts


__all__ = ["TERMS", "RewardConfig", "RewardContext"]
