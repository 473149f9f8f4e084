"""Go1 constants: joint names and order, standing pose, limits, PD gains, timing, action scaling.

Everything here comes from the robot's public facts (issue 3). Arrays are in ``JOINT_NAMES`` order:
legs FL, FR, RL, RR, each (hip abduction, hip flexion "thigh", knee "calf").

Control: the policy acts at ``CONTROL_DT`` (50 Hz); each action is held for ``DECIMATION`` physics steps of
``SIM_DT``. The position target is ``q_target = Q_STAND + ACTION_SCALE * action`` (rad), tracked by torque-limited
PD position actuators (``KP`` N·m/rad, ``KD`` N·m·s/rad).
"""

from __future__ import annotations

import numpy as np

LEGS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
#: Sign of the leg's lateral (y) offset: left legs +y, right legs -y.
LEG_SIDE: dict[str, int] = {"FL": 1, "FR": -1, "RL": 1, "RR": -1}
#: Sign of the leg's longitudinal (x) offset: front +x, rear -x.
LEG_FRONT: dict[str, int] = {"FL": 1, "FR": 1, "RL": -1, "RR": -1}
JOINT_KINDS: tuple[str, ...] = ("hip", "thigh", "calf")
#: 12 joint names in actuator / observation order.
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{k}_joint" for leg in LEGS for k in JOINT_KINDS)
FOOT_NAMES: tuple[str, ...] = tuple(f"{leg}_foot" for leg in LEGS)
NUM_JOINTS = 12

# ---- masses (kg) and geometry (m) -------------------------------------------------------------------------------
TRUNK_MASS = 5.204
TRUNK_COM = (0.0223, 0.002, -0.0005)
TRUNK_BOX = (0.376, 0.094, 0.114)  # full extents x, y, z
HIP_MASS = 0.68
THIGH_MASS = 1.009
CALF_MASS = 0.196  # calf + foot
TOTAL_MASS = TRUNK_MASS + 4 * (HIP_MASS + THIGH_MASS + CALF_MASS)  # 12.744 kg
HIP_OFFSET = (0.1881, 0.04675)  # |x|, |y| of the abduction joint from the trunk origin
THIGH_OFFSET_Y = 0.08  # thigh (hip flexion) joint further out in y from the abduction joint
THIGH_LENGTH = 0.213
CALF_LENGTH = 0.213
FOOT_RADIUS = 0.023

# ---- joint limits ------------------------------------------------------------------------------------------------
_RANGE = {"hip": (-0.863, 0.863), "thigh": (-0.686, 4.501), "calf": (-2.818, -0.888)}
_TORQUE = {"hip": 23.7, "thigh": 23.7, "calf": 35.55}
_VEL = {"hip": 30.1, "thigh": 30.1, "calf": 20.06}
JOINT_LOWER = np.array([_RANGE[k][0] for _ in LEGS for k in JOINT_KINDS])  # rad, (12,)
JOINT_UPPER = np.array([_RANGE[k][1] for _ in LEGS for k in JOINT_KINDS])  # rad, (12,)
TORQUE_LIMIT = np.array([_TORQUE[k] for _ in LEGS for k in JOINT_KINDS])  # N·m, (12,)
VELOCITY_LIMIT = np.array([_VEL[k] for _ in LEGS for k in JOINT_KINDS])  # rad/s, (12,)

# ---- standing pose -----------------------------------------------------------------------------------------------
STAND_LEG = (0.0, 0.9, -1.8)
Q_STAND = np.array([STAND_LEG[i] for _ in LEGS for i in range(3)])  # rad, (12,)
#: Trunk origin height above the ground in the standing pose with the feet just touching (m).
STAND_HEIGHT = float(2 * THIGH_LENGTH * np.cos(0.9) + FOOT_RADIUS)  # ≈ 0.288 (legs ⟂ ground, no penetration)

# ---- actuation and timing ----------------------------------------------------------------------------------------
KP = 35.0  # N·m/rad (35 stands at 0.245 m, pitch -5°; 20 sags to 0.205 m, -10°)
KD = 1.0  # N·m·s/rad
ARMATURE = 0.005  # kg·m², reflected rotor inertia (stabilises the joint dynamics)
SIM_DT = 0.005  # s, physics step
DECIMATION = 4  # physics steps per control step
CONTROL_DT = SIM_DT * DECIMATION  # 0.02 s → 50 Hz
ACTION_SCALE = 0.25  # rad per unit action


def action_to_target(action: np.ndarray) -> np.ndarray:
    """Joint position targets (rad) ``Q_STAND + ACTION_SCALE * action`` for actions of shape (..., 12)."""
    return Q_STAND + ACTION_SCALE * np.asarray(action, dtype=np.float64)
