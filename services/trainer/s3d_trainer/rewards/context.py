"""What a reward term sees: one control step of the batched env (numpy, N robots, SI units)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class RewardContext:
    """Per-step quantities, each batched over N robots.

    dt: control period (s). lin_vel_b / ang_vel_b (N, 3): base velocity in the body frame (m/s, rad/s).
    gravity_b (N, 3): gravity direction in the body frame. joint_pos / joint_vel / joint_vel_prev (N, 12): rad, rad/s.
    joint_pos_default (12,) rad. action / last_action (N, 12): policy outputs this and the previous step.
    torque (N, 12) N·m (mean over the physics substeps). power_w (N,): Σ|τ·ω| mean over the substeps (W).
    goal_dir_w (N, 2): unit vector to the next waypoint (world). goal_dist (N,) m. vel_w (N, 3) world base velocity.
    yaw_err_goal (N,): wrap(bearing to next waypoint − yaw) rad. yaw_err_target (N,): wrap(target heading − yaw) rad.
    near_goal (N,) bool: within the reach radius. reached (N,) bool: a waypoint was reached this step.
    finished (N,) bool: the last waypoint was reached. fell (N,) bool: terminated by a fall.
    foot_contact (N, 4) bool. foot_force (N, 4, 3): net contact force per foot, world frame (N).
    body_contact (N, 5) bool: trunk, FL/FR/RL/RR thigh touching the terrain. foot_first_contact (N, 4) bool,
    foot_air_time (N, 4) s (air time that just ended at first contact). edge_tile (N,) bool: stage-II edge terrain.
    rough_tile (N,) bool: a rough-ground tile (``env.terrains.ROUGH_KINDS``; None: no such tiles).
    rough_amp_m (N,) m: the roughness amplitude of the episode's tile on rough tiles, 0 elsewhere (None: not tracked).
    time_left_s (N,) s: episode time left after this step (None: not tracked).
    """

    dt: float
    lin_vel_b: np.ndarray
    ang_vel_b: np.ndarray
    gravity_b: np.ndarray
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    joint_vel_prev: np.ndarray
    joint_pos_default: np.ndarray
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    action: np.ndarray
    last_action: np.ndarray
    torque: np.ndarray
    power_w: np.ndarray
    goal_dir_w: np.ndarray
    goal_dist: np.ndarray
    vel_w: np.ndarray
    yaw_err_goal: np.ndarray
    yaw_err_target: np.ndarray
    near_goal: np.ndarray
    reached: np.ndarray
    finished: np.ndarray
    fell: np.ndarray
    foot_contact: np.ndarray
    foot_force: np.ndarray
    body_contact: np.ndarray
    foot_first_contact: np.ndarray
    foot_air_time: np.ndarray
    edge_tile: np.ndarray
    time_left_s: np.ndarray | None = None
    rough_tile: np.ndarray | None = None
    rough_amp_m: np.ndarray | None = None
