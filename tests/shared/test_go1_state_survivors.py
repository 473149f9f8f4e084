"""Rules of ``s3d_shared.go1.state`` that mutation testing showed no test pinned (bench/results/mutate.md, "state").

Real MuJoCo scenes, posed by hand (no stepping) or swung in the air with gravity off. Expected values come from the
Go1 facts (torque limits 23.7 / 35.55 N·m, PD gains kp 35, kd 1 N·m·s/rad) and from physics (Σ τω dt = ΔKE), not
from the module under test.
"""

import mujoco
import numpy as np
import pytest

from s3d_shared import maps
from s3d_shared.go1 import constants as C
from s3d_shared.go1.state import EnergyMeter, energy_increment, fallen, foot_contacts
from s3d_shared.maps import MapCanvas
from s3d_shared.rules import FallLimits
from s3d_shared.scene import build_scene, finish_scene, scene_xml

PEN = 0.002  # m, how far a posed foot is pushed into the surface under it
AIR_Z = 1.0  # m, trunk height of a robot hanging in the air
LIMIT = np.array([23.7, 23.7, 35.55] * 4)  # N·m, hip / thigh / calf torque limits, FR FL RR RL
KP, KD = 35.0, 1.0  # the PD gains of the position actuators


def _pose(sc, d, i: int, xyz, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    q = d.qpos[sc.qpos_idx[i]].copy()
    q[0:3], q[3:7], q[7:] = xyz, quat, C.Q_STAND
    d.qpos[sc.qpos_idx[i]] = q


def _foot_offsets() -> tuple[np.ndarray, float]:
    """Foot centres minus trunk position (4, 3) m at the nominal stand pose, level trunk, and the foot radius (m)."""
    sc = build_scene(maps.flat(3, 3), 1)
    d = sc.make_data()
    _pose(sc, d, 0, (1.5, 1.5, AIR_Z))
    mujoco.mj_forward(sc.model, d)
    return d.geom_xpos[sc.foot_geom[0]] - np.array([1.5, 1.5, AIR_Z]), float(sc.model.geom_size[sc.foot_geom[0, 0], 0])


# ---- foot contacts: the first foot of the first robot (flat index 0) counts like any other ---------------------
def test_first_foot_of_the_first_robot_on_a_pillar():
    feet, r = _foot_offsets()
    fx, fy = 2.0 + feet[0, 0], 2.0 + feet[0, 1]
    c = MapCanvas(4.0, 4.0).rect(fx - 0.05, fx + 0.05, fy - 0.05, fy + 0.05, AIR_Z + feet[0, 2] - r + PEN)
    sc = build_scene(c.build("pillar_under_foot_0"), 1, mode="boxes")
    d = sc.make_data()
    _pose(sc, d, 0, (2.0, 2.0, AIR_Z))
    mujoco.mj_forward(sc.model, d)
    assert d.ncon == 1
    assert foot_contacts(sc, d).tolist() == [[True, False, False, False]]


def test_a_single_robot_standing_touches_with_all_four_feet():
    feet, r = _foot_offsets()
    sc = build_scene(maps.flat(3, 3), 1)
    d = sc.make_data()
    _pose(sc, d, 0, (1.5, 1.5, -feet[:, 2].min() + r - PEN))
    mujoco.mj_forward(sc.model, d)
    assert foot_contacts(sc, d).tolist() == [[True, True, True, True]]


# ---- fallen: the limits passed in are the ones applied ---------------------------------------------------------
def _quat_roll(a: float):
    return (np.cos(a / 2), np.sin(a / 2), 0.0, 0.0)


def _quat_pitch(a: float):
    return (np.cos(a / 2), 0.0, np.sin(a / 2), 0.0)


def test_fallen_uses_the_limits_it_is_given():
    """Roll 0.3 rad, pitch 0.3 rad and a trunk 0.3 m above flat ground: none falls under the default limits
    (1 rad, 1 rad, 0.12 m), each falls under tighter ones (0.25 rad, 0.25 rad, 0.35 m)."""
    sc = build_scene(maps.flat(8, 3), 3)
    d = sc.make_data()
    _pose(sc, d, 0, (1.0, 1.5, AIR_Z), _quat_roll(0.3))
    _pose(sc, d, 1, (3.5, 1.5, AIR_Z), _quat_pitch(0.3))
    _pose(sc, d, 2, (6.0, 1.5, 0.3))
    d.qvel[:] = 0.0
    mujoco.mj_forward(sc.model, d)
    fell, why = fallen(sc, d)
    assert fell.tolist() == [False, False, False] and why == ["", "", ""]
    tight = FallLimits(max_roll_rad=0.25, max_pitch_rad=0.25, min_height_m=0.35)
    fell, why = fallen(sc, d, tight)
    assert fell.tolist() == [True, True, True]
    assert why == ["roll", "pitch", "height"]
    # a looser height limit alone: only the 0.3 m robot is judged differently from the defaults
    fell, why = fallen(sc, d, FallLimits(min_height_m=0.31))
    assert why == ["", "", "height"]


# ---- energy_increment sums over the joint (last) axis ----------------------------------------------------------
def test_energy_increment_of_one_robot_without_a_batch_axis():
    tau = np.array([2.0, -3.0] + [0.0] * 10)
    omega = np.array([1.5, 2.0] + [0.0] * 10)
    e_abs, e_sig = energy_increment(tau, omega, 0.01)
    assert np.shape(e_abs) == () and np.shape(e_sig) == ()
    assert float(e_abs) == pytest.approx(0.09) and float(e_sig) == pytest.approx(-0.03)


# ---- EnergyMeter ------------------------------------------------------------------------------------------------
def _swing_energy(sc) -> tuple[float, float]:
    """Gravity off, robot 0 hanging 2 m up, 12 control steps of a joint-target swing: (Σ|τω|dt, Στω dt) in J."""
    sc.model.opt.gravity[:] = 0.0
    d = sc.make_data()
    d.qpos[sc.qpos_idx[0, 2]] = 2.0
    mujoco.mj_forward(sc.model, d)
    meter = EnergyMeter(sc)
    for k in range(12):
        d.ctrl[sc.ctrl_idx[0]] = C.Q_STAND + 0.3 * np.sin(2 * np.pi * 2.0 * k * C.CONTROL_DT + np.arange(12))
        meter.step(d, C.DECIMATION)
    return float(meter.energy_j[0]), float(meter.energy_signed_j[0])


def test_energy_meter_on_a_scene_with_an_extra_free_body():
    """A scene edited through MjSpec (as ``build_scene`` documents) with a free-floating box after the robot: 24
    velocity dofs, not 18 per robot, so the back-to-back fast path does not apply; the robot's energy is the same as
    in the plain scene."""
    terrain = maps.flat(3, 3)
    xml, mode, n_tg = scene_xml(terrain, 1)
    spec = mujoco.MjSpec.from_string(xml)
    box = spec.worldbody.add_body(name="loose_box", pos=[20.0, 20.0, 1.0])
    box.add_freejoint()
    box.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.05, 0.05], contype=0, conaffinity=0)
    sc = finish_scene(spec.compile(), terrain, 1, mode, n_tg)
    assert sc.model.nv == 24 and sc.model.nu == 12
    assert not EnergyMeter(sc)._contiguous
    got = _swing_energy(sc)
    want = _swing_energy(build_scene(terrain, 1))
    assert want[0] > 0.05
    assert got == pytest.approx(want, rel=1e-6)


def test_torques_just_below_the_limit_get_the_damping_correction():
    """Targets set each physics step so that the PD torque is 0.5 N·m inside its limit (not saturated): MuJoCo
    still applies the implicit damping there, so only the corrected torque balances ΔKE (gravity off, no contact).
    Treating torques within 1 N·m of the limit as saturated gives the wrong sign here (measured −1.3 J vs +2.9 J)."""
    sc = build_scene(maps.flat(3, 3), 1)
    sc.model.opt.gravity[:] = 0.0
    sc.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = sc.make_data()
    d.qpos[sc.qpos_idx[0, 2]] = 2.0
    mujoco.mj_forward(sc.model, d)
    ke0 = d.energy[1]
    meter = EnergyMeter(sc)
    qi, vi, ci = sc.qpos_idx[0, 7:], sc.qvel_idx[0, 6:], sc.ctrl_idx[0]
    near = 0
    for k in range(8):
        f = (LIMIT - 0.5) * np.where((np.arange(12) + k // 2) % 2 == 0, 1.0, -1.0)
        d.ctrl[ci] = d.qpos[qi] + (f + KD * d.qvel[vi]) / KP  # kp (target − q) − kd ω = f
        meter.step(d, 1)
        near += int(np.sum(np.abs(np.abs(d.actuator_force[ci]) - (LIMIT - 0.5)) < 1e-6))
    mujoco.mj_forward(sc.model, d)
    assert near / (8 * 12) > 0.6  # most torques sat 0.5 N·m inside the limit
    dke = d.energy[1] - ke0
    assert dke > 1.0
    assert meter.energy_signed_j[0] == pytest.approx(dke, rel=0.05)
