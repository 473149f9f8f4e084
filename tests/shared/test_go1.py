"""The Go1 model compiles, matches the public facts, stands, and its energy accounting is right."""

import mujoco
import numpy as np
import pytest

from s3d_shared import maps
from s3d_shared.go1 import constants as C
from s3d_shared.go1 import standalone_xml
from s3d_shared.go1.state import EnergyMeter, energy_increment, fallen, roll_pitch
from s3d_shared.scene import build_scene


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(standalone_xml())


def test_masses_match_facts(model):
    assert model.body("trunk").mass[0] == pytest.approx(5.204)
    for leg in C.LEGS:
        assert model.body(f"{leg}_hip").mass[0] == pytest.approx(0.68)
        assert model.body(f"{leg}_thigh").mass[0] == pytest.approx(1.009)
        assert model.body(f"{leg}_calf").mass[0] == pytest.approx(0.196)
    total = model.body_subtreemass[model.body("trunk").id]
    assert 12.7 <= total <= 12.8


def test_joint_limits_and_actuators(model):
    for name in C.JOINT_NAMES:
        j = model.joint(name)
        kind = name.split("_")[1]
        lo, hi = {"hip": (-0.863, 0.863), "thigh": (-0.686, 4.501), "calf": (-2.818, -0.888)}[kind]
        assert j.range == pytest.approx([lo, hi])
        a = model.actuator(name)
        tmax = 35.55 if kind == "calf" else 23.7
        assert a.forcerange == pytest.approx([-tmax, tmax])
        assert a.gainprm[0] == pytest.approx(C.KP)
        assert a.trnid[0] == j.id
    assert 20 <= C.KP <= 35 and 0.5 <= C.KD <= 1.0
    assert C.VELOCITY_LIMIT[:3] == pytest.approx([30.1, 30.1, 20.06])


def test_leg_geometry(model):
    d = mujoco.MjData(model)
    d.qpos[:] = 0.0
    d.qpos[3] = 1.0
    mujoco.mj_forward(model, d)
    fl_hip = d.xpos[model.body("FL_hip").id]
    assert fl_hip == pytest.approx([0.1881, 0.04675, 0.0])
    assert d.xpos[model.body("FL_thigh").id] == pytest.approx([0.1881, 0.12675, 0.0])
    assert d.xpos[model.body("RR_calf").id] == pytest.approx([-0.1881, -0.12675, -0.213])
    assert d.geom_xpos[model.geom("FR_foot").id] == pytest.approx([0.1881, -0.12675, -0.426])
    assert model.geom("FR_foot").size[0] == pytest.approx(0.023)


def test_stands_10s_on_plane_with_zero_action(model):
    d = mujoco.MjData(model)
    d.qpos[:] = np.concatenate([[0, 0, C.STAND_HEIGHT, 1, 0, 0, 0], C.Q_STAND])
    d.ctrl[:] = C.action_to_target(np.zeros(12))
    for _ in range(int(10.0 / C.SIM_DT)):
        mujoco.mj_step(model, d)
    assert np.all(np.isfinite(d.qpos))
    assert all(w.number == 0 for w in d.warning)
    assert 0.22 < d.qpos[2] < 0.29
    roll, pitch = roll_pitch(d.qpos[3:7])
    assert abs(roll) < 0.05 and abs(pitch) < 0.15
    assert np.abs(d.qvel).max() < 0.01  # at rest
    feet_z = [d.geom_xpos[model.geom(f).id][2] for f in C.FOOT_NAMES]
    assert min(feet_z) > C.FOOT_RADIUS - 0.004  # feet don't sink


def test_energy_increment_by_hand():
    tau = np.array([[2.0, -3.0] + [0.0] * 10])
    omega = np.array([[1.5, 2.0] + [0.0] * 10])
    e_abs, e_sig = energy_increment(tau, omega, 0.01)
    assert e_abs[0] == pytest.approx((3.0 + 6.0) * 0.01)
    assert e_sig[0] == pytest.approx((3.0 - 6.0) * 0.01)


def test_actuator_work_equals_kinetic_energy_change():
    """Gravity off, no contacts, no joint damping: the signed motor work equals the change in kinetic energy."""
    sc = build_scene(maps.flat(4, 4), 1)
    m = sc.model
    m.opt.gravity[:] = 0.0
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = sc.make_data()
    d.qpos[sc.qpos_idx[0, 2]] = 2.0  # in the air
    mujoco.mj_forward(m, d)
    ke0 = d.energy[1]
    meter = EnergyMeter(sc)
    for k in range(15):  # 0.3 s of sinusoidal joint targets, still moving at the end
        d.ctrl[sc.ctrl_idx[0]] = C.Q_STAND + 0.4 * np.sin(2 * np.pi * 2.0 * k * C.CONTROL_DT + np.arange(12))
        meter.step(d, C.DECIMATION)
    mujoco.mj_forward(m, d)
    ke1 = d.energy[1]
    assert ke1 - ke0 > 0.05  # a real amount of motion happened
    assert meter.energy_signed_j[0] == pytest.approx(ke1 - ke0, rel=0.02)
    assert meter.energy_j[0] >= abs(meter.energy_signed_j[0])


def test_saturated_work_equals_kinetic_energy_change():
    """Same, with targets far enough to saturate the torque limits (no implicit damping correction there)."""
    sc = build_scene(maps.flat(4, 4), 1)
    m = sc.model
    m.opt.gravity[:] = 0.0
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = sc.make_data()
    d.qpos[sc.qpos_idx[0, 2]] = 2.0
    mujoco.mj_forward(m, d)
    ke0 = d.energy[1]
    meter = EnergyMeter(sc)
    saturated = 0
    for k in range(10):
        tgt = C.Q_STAND + 1.2 * np.sin(2 * np.pi * 3.0 * k * C.CONTROL_DT + np.arange(12))
        d.ctrl[sc.ctrl_idx[0]] = np.clip(tgt, C.JOINT_LOWER + 0.1, C.JOINT_UPPER - 0.1)
        for _ in range(C.DECIMATION):
            meter.step(d, 1)
            saturated += int(np.sum(np.abs(d.actuator_force) >= C.TORQUE_LIMIT - 1e-9))
    mujoco.mj_forward(m, d)
    assert saturated > 0
    assert meter.energy_signed_j[0] == pytest.approx(d.energy[1] - ke0, rel=0.03)


def test_fall_detection_upside_down():
    sc = build_scene(maps.flat(4, 4), 2)
    d = sc.make_data()
    sc.place(d, [0, 1], [1.0, 3.0], [1.0, 3.0], [0.0, 0.0])
    q = d.qpos[sc.qpos_idx[1]]
    q[3:7] = [0.0, 1.0, 0.0, 0.0]  # rolled 180°
    q[2] = 0.2
    d.qpos[sc.qpos_idx[1]] = q
    for _ in range(40):
        mujoco.mj_step(sc.model, d)
    fell, why = fallen(sc, d)
    assert fell.tolist() == [False, True]
    assert why[1] in ("roll", "trunk_contact", "height")


def test_drop_from_60cm_is_stable():
    """Impact: dropped 0.6 m onto flat ground with the stand targets, the robot lands, no NaN/warnings, bounded
    penetration, and ends standing at rest."""
    sc = build_scene(maps.flat(4, 4), 1)
    d = sc.make_data()
    sc.place(d, [0], [2.0], [2.0], [0.3], z_clear=0.6)
    max_pen = 0.0
    for _ in range(int(4.0 / C.SIM_DT)):
        mujoco.mj_step(sc.model, d)
        if d.ncon:
            max_pen = max(max_pen, float(-d.contact.dist[: d.ncon].min()))
    assert all(w.number == 0 for w in d.warning) and np.all(np.isfinite(d.qpos))
    assert 0.0 < max_pen < 0.05
    q = d.qpos[sc.qpos_idx[0]]
    assert 0.22 < q[2] < 0.27 and np.abs(d.qvel).max() < 0.05
    assert not fallen(sc, d)[0][0]
