"""Our own Go1 MJCF, generated from the public facts in ``constants`` (no copied model files).

``robot_xml(prefix, pos)`` gives one robot's ``<body>`` tree and ``actuator_xml(prefix)`` its 12 position actuators;
``defaults_xml()`` the shared classes and ``options_xml()`` the physics options. ``standalone_xml()`` wraps one
robot over a ground plane (handy for tests); terrain scenes come from ``s3d_shared.scene``.

Frames: trunk origin at the body centre, x forward, y left, z up. Each leg: abduction joint about x at
(±0.1881, ±0.04675), hip-flexion ("thigh") joint about y 0.08 m further out in y, knee ("calf") joint about y
0.213 m below, foot sphere 0.213 m below the knee. Positive thigh angle swings the foot backwards/under the body.

Collision: robot geoms have ``contype=0, conaffinity=1`` and terrain geoms ``contype=1, conaffinity=0``, so
robots collide with terrain only (no self- or robot-robot contacts; several robots can share one model).
``collision="legs"`` gives the trunk box, thigh and calf capsules and foot spheres collision; ``"feet"`` only the
trunk box and feet (faster, but knees pass through block edges).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import constants as C


#: Contact / solver settings, chosen by measurement (bench/sim.py; see /tmp/go1_ready.md and the report).
@dataclass(frozen=True)
class PhysicsOptions:
    """MuJoCo ``<option>`` values used for every scene."""

    timestep: float = C.SIM_DT
    integrator: str = "implicitfast"
    cone: str = "pyramidal"
    impratio: float = 1.0
    solver: str = "Newton"
    iterations: int = 20
    ls_iterations: int = 10
    foot_friction: float = 1.0
    condim: int = 3
    solref: tuple[float, float] = (0.02, 1.0)
    solimp: tuple[float, float, float] = (0.9, 0.95, 0.001)


DEFAULT_OPTIONS = PhysicsOptions()


def _f(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.atleast_1d(v))


def _box_inertia(m: float, a: float, b: float, c: float) -> tuple[float, float, float]:
    return (m / 12 * (b * b + c * c), m / 12 * (a * a + c * c), m / 12 * (a * a + b * b))


def _rod_inertia(m: float, length: float, r: float) -> tuple[float, float, float]:
    """Solid cylinder along z."""
    ixx = m * (3 * r * r + length * length) / 12
    return (ixx, ixx, m * r * r / 2)


def options_xml(opt: PhysicsOptions = DEFAULT_OPTIONS) -> str:
    """``<option>`` element (gravity -9.81 z)."""
    return (
        f'<option timestep="{opt.timestep}" integrator="{opt.integrator}" cone="{opt.cone}" '
        f'impratio="{opt.impratio}" solver="{opt.solver}" iterations="{opt.iterations}" '
        f'ls_iterations="{opt.ls_iterations}" gravity="0 0 -9.81"/>'
    )


def defaults_xml(opt: PhysicsOptions = DEFAULT_OPTIONS, collision: str = "legs") -> str:
    """``<default>`` classes: ``go1`` (joints), ``go1_col`` (robot collision), ``go1_vis`` (visual only),
    ``terrain`` (terrain collision)."""
    if collision not in ("legs", "feet"):
        raise ValueError("collision must be 'legs' or 'feet'")
    leg_aff = 1 if collision == "legs" else 0
    contact = f'condim="{opt.condim}" solref="{_f(opt.solref)}" solimp="{_f(opt.solimp)}"'
    return f"""
  <default>
    <default class="go1">
      <joint type="hinge" armature="{C.ARMATURE}" damping="0.0" limited="true"/>
      <position kp="{C.KP}" kv="{C.KD}" forcelimited="true"/>
      <default class="go1_col">
        <geom contype="0" conaffinity="1" group="3" friction="{opt.foot_friction} 0.005 0.0001" {contact}
              rgba="0.8 0.3 0.3 0.4"/>
      </default>
      <default class="go1_leg">
        <geom contype="0" conaffinity="{leg_aff}" group="2" friction="0.8 0.005 0.0001"
              {contact} rgba="0.25 0.25 0.3 1"/>
      </default>
      <default class="go1_vis">
        <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.15 0.15 0.18 1"/>
      </default>
    </default>
    <default class="terrain">
      <geom contype="1" conaffinity="0" friction="1.0 0.005 0.0001" {contact} rgba="0.55 0.6 0.55 1"/>
    </default>
  </default>"""


def _leg_xml(prefix: str, leg: str) -> str:
    sx, sy = C.LEG_FRONT[leg], C.LEG_SIDE[leg]
    hx, hy = C.HIP_OFFSET
    lo, hi = C.JOINT_LOWER, C.JOINT_UPPER
    j0 = C.JOINT_NAMES.index(f"{leg}_hip_joint")
    hip_i = _rod_inertia(C.HIP_MASS, 0.04, 0.046)  # motor can along y → swap axes below
    thigh_i = _rod_inertia(C.THIGH_MASS, C.THIGH_LENGTH, 0.03)
    calf_i = _rod_inertia(C.CALF_MASS, C.CALF_LENGTH, 0.012)
    p = prefix
    L1, L2, r = C.THIGH_LENGTH, C.CALF_LENGTH, C.FOOT_RADIUS
    return f"""
      <body name="{p}{leg}_hip" pos="{_f((sx * hx, sy * hy, 0))}">
        <inertial pos="{_f((0, sy * 0.01, 0))}" mass="{C.HIP_MASS}" diaginertia="{_f((hip_i[0], hip_i[2], hip_i[1]))}"/>
        <joint name="{p}{leg}_hip_joint" class="go1" axis="1 0 0" range="{_f((lo[j0], hi[j0]))}"/>
        <geom class="go1_vis" type="cylinder" size="0.046 0.02" pos="{_f((0, sy * 0.02, 0))}" quat="0.7071 0.7071 0 0"/>
        <body name="{p}{leg}_thigh" pos="{_f((0, sy * C.THIGH_OFFSET_Y, 0))}">
          <inertial pos="0 0 -0.03" mass="{C.THIGH_MASS}" diaginertia="{_f(thigh_i)}"/>
          <joint name="{p}{leg}_thigh_joint" class="go1" axis="0 1 0" range="{_f((lo[j0 + 1], hi[j0 + 1]))}"/>
          <geom class="go1_vis" type="cylinder" size="0.045 0.02" quat="0.7071 0.7071 0 0"/>
          <geom class="go1_leg" type="capsule" size="0.018" fromto="0 0 -0.03 0 0 {-L1 + 0.02:.4f}"/>
          <body name="{p}{leg}_calf" pos="0 0 {-L1}">
            <inertial pos="0 0 -0.1" mass="{C.CALF_MASS}" diaginertia="{_f(calf_i)}"/>
            <joint name="{p}{leg}_calf_joint" class="go1" axis="0 1 0" range="{_f((lo[j0 + 2], hi[j0 + 2]))}"/>
            <geom class="go1_leg" type="capsule" size="0.012" fromto="0 0 -0.02 0 0 {-L2 + 0.04:.4f}"/>
            <geom name="{p}{leg}_foot" class="go1_col" type="sphere" size="{r}" pos="0 0 {-L2}"
                  rgba="0.1 0.1 0.1 1" group="2"/>
          </body>
        </body>
      </body>"""


def robot_xml(prefix: str = "", pos: tuple[float, float, float] = (0.0, 0.0, 0.32), yaw: float = 0.0) -> str:
    """One Go1 ``<body>`` tree named ``{prefix}trunk`` with a free joint ``{prefix}root``.

    Joints are named ``{prefix}{JOINT_NAMES[i]}``, feet ``{prefix}{FOOT_NAMES[i]}``, trunk box ``{prefix}trunk_col``.
    """
    bx, by, bz = C.TRUNK_BOX
    ti = _box_inertia(C.TRUNK_MASS, bx, by, bz)
    quat = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    legs = "".join(_leg_xml(prefix, leg) for leg in C.LEGS)
    return f"""
    <body name="{prefix}trunk" pos="{_f(pos)}" quat="{_f(quat)}">
      <freejoint name="{prefix}root"/>
      <inertial pos="{_f(C.TRUNK_COM)}" mass="{C.TRUNK_MASS}" diaginertia="{_f(ti)}"/>
      <geom name="{prefix}trunk_col" class="go1_col" type="box" size="{_f((bx / 2, by / 2, bz / 2))}"
            rgba="0.2 0.2 0.25 1" group="2"/>
      <site name="{prefix}imu" pos="0 0 0" size="0.01"/>{legs}
    </body>"""


def actuator_xml(prefix: str = "") -> str:
    """12 torque-limited position actuators ``{prefix}{joint}`` (kp=KP, kv=KD), in ``JOINT_NAMES`` order."""
    lines = []
    for i, j in enumerate(C.JOINT_NAMES):
        t = C.TORQUE_LIMIT[i]
        lines.append(
            f'    <position class="go1" name="{prefix}{j}" joint="{prefix}{j}" forcerange="{-t:.4g} {t:.4g}" '
            f'ctrlrange="{C.JOINT_LOWER[i]:.4f} {C.JOINT_UPPER[i]:.4f}" ctrllimited="true"/>'
        )
    return "\n".join(lines)


def keyframe_qpos(pos: tuple[float, float, float] = (0.0, 0.0, C.STAND_HEIGHT), yaw: float = 0.0) -> np.ndarray:
    """(19,) qpos of one robot standing: root position, root quaternion (w, x, y, z), Q_STAND."""
    quat = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    return np.concatenate([np.asarray(pos, float), quat, C.Q_STAND])


def standalone_xml(opt: PhysicsOptions = DEFAULT_OPTIONS, collision: str = "legs") -> str:
    """One Go1 (no prefix) standing over a ground plane at z = 0."""
    return f"""<mujoco model="go1_s3d">
  <compiler angle="radian" autolimits="true"/>
  {options_xml(opt)}
  {defaults_xml(opt, collision)}
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="ground" class="terrain" type="plane" size="0 0 0.05"/>
    {robot_xml("", (0.0, 0.0, C.STAND_HEIGHT))}
  </worldbody>
  <actuator>
{actuator_xml("")}
  </actuator>
</mujoco>"""
