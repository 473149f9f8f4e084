"""Our own Go1 model for MuJoCo: constants, MJCF generator and state helpers (fall detection, energy).

Quick use::

    import mujoco
    from s3d_shared.go1 import standalone_xml, constants as C
    m = mujoco.MjModel.from_xml_string(standalone_xml())
"""

from . import constants
from .model import (
    DEFAULT_OPTIONS,
    PhysicsOptions,
    actuator_xml,
    defaults_xml,
    keyframe_qpos,
    options_xml,
    robot_xml,
    standalone_xml,
)

__all__ = [
    "DEFAULT_OPTIONS",
    "PhysicsOptions",
    "actuator_xml",
    "constants",
    "defaults_xml",
    "keyframe_qpos",
    "options_xml",
    "robot_xml",
    "standalone_xml",
]
