"""Contacts, local ground and energy accounting of ``s3d_shared.go1.state``, pinned on posed real MuJoCo scenes.

Each robot is posed by hand (no stepping) so that exactly the contacts named in the test exist: a robot in the air
touches nothing, one stands with every foot 2 mm into the floor, one hangs in the air with pillars under two of its
feet, one lies on its back, one hangs with a post under its trunk only. Expected values are written out per robot,
so an index mix-up between robots, feet, or the two geoms of a contact shows as a wrong robot or foot.
"""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from s3d_shared import maps
from s3d_shared.go1 import constants as C
from s3d_shared.go1.state import (
    EnergyMeter,
    energy_increment,
    fallen,
    foot_contacts,
    local_min_ground,
    trunk_contacts,
)
from s3d_shared.maps import MapCanvas
from s3d_shared.rules import FallLimits
from s3d_shared.scene import build_scene

PEN = 0.002  # m, how far a posed geom is pushed into the surface under it
AIR_Z = 1.0  # m, trunk height of robots hanging in the air (feet ~0.68 m above the floor)
#: robot -> (x, y) of its trunk; robot 2 hangs over pillars under feet 0 and 3, robot 4 over a post under its trunk
XY = [(1.0, 1.0), (3.0, 1.0), (5.0, 1.0), (1.0, 4.0), (3.0, 4.0)]
PILLAR_FEET = (0, 3)


def _foot_offsets() -> tuple[np.ndarray, float]:
    """World foot centres minus trunk position (4, 3) m at the nominal stand pose, and the foot radius (m)."""
    sc = build_scene(maps.flat(3, 3), 1)
    d = sc.make_data()
    q = d.qpos[sc.qpos_idx[0]].copy()
    q[0:3], q[3:7], q[7:] = (1.5, 1.5, AIR_Z), (1.0, 0.0, 0.0, 0.0), C.Q_STAND
    d.qpos[sc.qpos_idx[0]] = q
    mujoco.mj_forward(sc.model, d)
    feet = d.geom_xpos[sc.foot_geom[0]] - np.array([1.5, 1.5, AIR_Z])
    return feet, float(sc.model.geom_size[sc.foot_geom[0, 0], 0])


@pytest.fixture(scope="module")
def posed():
    feet, r = _foot_offsets()
    c = MapCanvas(6.0, 6.0)
    x2, y2 = XY[2]
    pillar_top = AIR_Z + feet[:, 2].min() - r + PEN  # just above the lowest point of a hanging foot
    for f in PILLAR_FEET:
        fx, fy = x2 + feet[f, 0], y2 + feet[f, 1]
        c.rect(fx - 0.05, fx + 0.05, fy - 0.05, fy + 0.05, pillar_top)
    x4, y4 = XY[4]
    post_top = AIR_Z - C.TRUNK_BOX[2] / 2 + PEN  # under the trunk box, between the legs
    c.rect(x4 - 0.05, x4 + 0.05, y4 - 0.05, y4 + 0.05, post_top)
    terrain = c.build("contact_poses")
    sc = build_scene(terrain, len(XY), mode="boxes")
    d = sc.make_data()
    stand_z = -feet[:, 2].min() + r - PEN  # every foot 2 mm into the floor
    poses = [
        (AIR_Z, (1.0, 0.0, 0.0, 0.0)),
        (stand_z, (1.0, 0.0, 0.0, 0.0)),
        (AIR_Z, (1.0, 0.0, 0.0, 0.0)),
        (C.TRUNK_BOX[2] / 2 - PEN, (0.0, 1.0, 0.0, 0.0)),  # on its back, legs up
        (AIR_Z, (1.0, 0.0, 0.0, 0.0)),
    ]
    for i, ((x, y), (z, quat)) in enumerate(zip(XY, poses)):
        q = d.qpos[sc.qpos_idx[i]].copy()
        q[0:3], q[3:7], q[7:] = (x, y, z), quat, C.Q_STAND
        d.qpos[sc.qpos_idx[i]] = q
    d.qvel[:] = 0.0
    mujoco.mj_forward(sc.model, d)
    return sc, d


def test_feet_touching_the_terrain_per_robot_and_foot(posed):
    sc, d = posed
    assert foot_contacts(sc, d).tolist() == [
        [False, False, False, False],  # in the air
        [True, True, True, True],  # standing
        [True, False, False, True],  # pillars under feet 0 and 3 only
        [False, False, False, False],  # on its back
        [False, False, False, False],  # a post under the trunk, feet in the air
    ]


def test_trunk_touching_the_terrain_per_robot(posed):
    sc, d = posed
    assert trunk_contacts(sc, d).tolist() == [False, False, False, True, True]


def test_contacts_do_not_depend_on_the_order_of_a_contact_pair(posed):
    """MuJoCo may list (terrain, robot geom) or (robot geom, terrain): both orders name the same robot and foot."""
    sc, d = posed
    before = foot_contacts(sc, d).copy(), trunk_contacts(sc, d).copy()
    d2 = mujoco.MjData(sc.model)
    d2.qpos[:] = d.qpos
    mujoco.mj_forward(sc.model, d2)
    g = d2.contact.geom[: d2.ncon].copy()
    assert np.any(sc.geom_robot[g[:, 0]] < 0) and d2.ncon >= 8
    d2.contact.geom[: d2.ncon] = g[:, ::-1]
    assert foot_contacts(sc, d2).tolist() == before[0].tolist()
    assert trunk_contacts(sc, d2).tolist() == before[1].tolist()


def test_no_contact_and_exactly_one_contact():
    feet, r = _foot_offsets()
    c = MapCanvas(4.0, 4.0)
    fx, fy = 2.0 + feet[1, 0], 2.0 + feet[1, 1]
    c.rect(fx - 0.05, fx + 0.05, fy - 0.05, fy + 0.05, AIR_Z + feet[:, 2].min() - r + PEN)
    sc = build_scene(c.build("one_pillar"), 1, mode="boxes")
    d = sc.make_data()
    q = d.qpos[sc.qpos_idx[0]].copy()
    q[0:3], q[3:7], q[7:] = (2.0, 2.0, AIR_Z), (1.0, 0.0, 0.0, 0.0), C.Q_STAND
    d.qpos[sc.qpos_idx[0]] = q
    mujoco.mj_forward(sc.model, d)
    assert d.ncon == 1
    assert foot_contacts(sc, d).tolist() == [[False, True, False, False]]
    assert trunk_contacts(sc, d).tolist() == [False]
    d.qpos[sc.qpos_idx[0, 2]] = AIR_Z + 0.5  # lifted clear
    mujoco.mj_forward(sc.model, d)
    assert d.ncon == 0
    assert foot_contacts(sc, d).dtype == bool and not foot_contacts(sc, d).any()
    assert trunk_contacts(sc, d).dtype == bool and trunk_contacts(sc, d).tolist() == [False]


def test_local_min_ground_reads_the_nine_window_points():
    """A 0.5 m plateau with two 0.1 m low cells: one exactly on a window corner, one between window points."""
    c = MapCanvas(4.0, 4.0).rect(0.0, 4.0, 0.0, 4.0, 0.5)
    c.rect(2.25, 2.35, 1.65, 1.75, 0.1)  # centre (2.3, 1.7): corner (+0.3, -0.3) of a window at (2, 2)
    c.rect(3.0, 3.1, 3.0, 3.1, 0.2)  # centre (3.05, 3.05): inside the window at (2.9, 2.9), on no window point
    t = c.build("pits")
    got = local_min_ground(t, np.array([2.0, 2.0, 2.9, 3.85]), np.array([2.0, 3.0, 2.9, 0.5]), 0.3)
    # (2, 3): the corner cell is out of reach; (3.85, 0.5): its window reaches past x = 4, off the map (0 m)
    assert got.dtype == np.float64 and got.shape == (4,)
    assert got.tolist() == pytest.approx([0.1, 0.5, 0.5, 0.0], abs=1e-6)
    # a 0.15 m window from (2.15, 1.85) reaches the low cell's corner point (2.3, 1.7), a 0.1 m one does not
    assert local_min_ground(t, np.array([2.15]), np.array([1.85]), 0.15)[0] == pytest.approx(0.1, abs=1e-6)
    assert local_min_ground(t, np.array([2.15]), np.array([1.85]), 0.1)[0] == pytest.approx(0.5, abs=1e-6)


def test_energy_increment_is_per_robot():
    tau = np.array([[1.0, -2.0] + [0.0] * 10, [0.0] * 11 + [4.0]])
    omega = np.array([[3.0, 1.0] + [0.0] * 10, [0.0] * 11 + [-0.5]])
    e_abs, e_sig = energy_increment(tau, omega, 0.5)
    assert e_abs.shape == (2,) and e_sig.shape == (2,)
    assert e_abs.tolist() == pytest.approx([(3.0 + 2.0) * 0.5, 2.0 * 0.5])
    assert e_sig.tolist() == pytest.approx([(3.0 - 2.0) * 0.5, -2.0 * 0.5])


def _swinging_scene(n: int):
    """``n`` robots hanging in the air, gravity off, each with its own joint-target swing."""
    sc = build_scene(maps.flat(3.0 * n, 3), n)
    sc.model.opt.gravity[:] = 0.0
    sc.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = sc.make_data()
    for i in range(n):
        d.qpos[sc.qpos_idx[i, 2]] = 2.0
    mujoco.mj_forward(sc.model, d)
    return sc, d


def _swing(sc, d, meter: EnergyMeter, steps: int = 12, active=None) -> None:
    for k in range(steps):
        for i in range(sc.n_robots):
            amp = 0.2 + 0.2 * i
            d.ctrl[sc.ctrl_idx[i]] = C.Q_STAND + amp * np.sin(2 * np.pi * 2.0 * k * C.CONTROL_DT + np.arange(12))
        meter.step(d, C.DECIMATION, active=active)


def test_energy_meter_gathers_robots_stored_in_any_order():
    """A scene whose index arrays list the robots in reverse is metered through the gather path, robot by robot."""
    sc, d = _swinging_scene(2)
    rev = replace(sc, qvel_idx=sc.qvel_idx[::-1].copy(), ctrl_idx=sc.ctrl_idx[::-1].copy())
    d_rev = mujoco.MjData(sc.model)
    d_rev.qpos[:], d_rev.qvel[:] = d.qpos, d.qvel
    mujoco.mj_forward(sc.model, d_rev)
    fwd, back = EnergyMeter(sc), EnergyMeter(rev)
    assert fwd._contiguous and not back._contiguous
    _swing(sc, d, fwd)
    # the same physical swing (robot i gets amplitude 0.2 + 0.2 i) on the reversed view
    for k in range(12):
        for i in range(2):
            amp = 0.2 + 0.2 * i
            d_rev.ctrl[sc.ctrl_idx[i]] = C.Q_STAND + amp * np.sin(2 * np.pi * 2.0 * k * C.CONTROL_DT + np.arange(12))
        back.step(d_rev, C.DECIMATION)
    assert fwd.energy_j[1] > fwd.energy_j[0] > 0.05
    assert back.energy_j.tolist() == pytest.approx(fwd.energy_j[::-1].tolist(), rel=1e-9)
    assert back.energy_signed_j.tolist() == pytest.approx(fwd.energy_signed_j[::-1].tolist(), rel=1e-9)


def test_energy_meter_active_mask_and_reset():
    sc, d = _swinging_scene(2)
    meter = EnergyMeter(sc)
    _swing(sc, d, meter, active=np.array([True, False]))
    assert meter.energy_j[0] > 0.05 and meter.energy_j[1] == 0.0 and meter.energy_signed_j[1] == 0.0
    _swing(sc, d, meter)
    e = meter.energy_j.copy()
    assert e[1] > 0.05
    meter.reset(np.array([False, True]))
    assert meter.energy_j.tolist() == [e[0], 0.0] and meter.energy_signed_j[1] == 0.0
    assert meter.energy_signed_j[0] != 0.0
    meter.reset()
    assert meter.energy_j.tolist() == [0.0, 0.0] and meter.energy_signed_j.tolist() == [0.0, 0.0]


@pytest.mark.parametrize("integrator", ["IMPLICITFAST", "IMPLICIT", "EULER"])
def test_energy_meter_matches_kinetic_energy_for_each_integrator(integrator):
    """Gravity off, no contacts: Σ τω dt = ΔKE under every integrator. Only the implicit ones apply the PD damping
    at the end velocity, so only they need the torque correction; applying it under Euler (or omitting it under
    the implicit ones) breaks the balance."""
    sc, d = _swinging_scene(1)
    sc.model.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator}")
    ke0 = d.energy[1]
    meter = EnergyMeter(sc)
    implicit = integrator != "EULER"
    assert np.all(meter._kv > 0) == implicit and np.all(meter._kv == 0) == (not implicit)
    _swing(sc, d, meter, steps=15)
    mujoco.mj_forward(sc.model, d)
    dke = d.energy[1] - ke0
    assert dke > 0.05
    assert meter.energy_signed_j[0] == pytest.approx(dke, rel=0.02)
    assert meter.energy_j[0] >= abs(meter.energy_signed_j[0])


def test_trunk_contact_as_the_only_contact():
    """A post under a slightly rolled and pitched trunk, lowered until something touches: the one contact there is
    (a post corner against the trunk's tilted bottom face) is the trunk's."""
    top = AIR_Z - C.TRUNK_BOX[2] / 2
    sc = build_scene(MapCanvas(4.0, 4.0).rect(1.95, 2.05, 1.95, 2.05, top).build("one_post"), 1, mode="boxes")
    d = sc.make_data()
    q = d.qpos[sc.qpos_idx[0]].copy()
    r, p = 0.03, 0.04
    q[3:7] = (np.cos(r / 2) * np.cos(p / 2), np.sin(r / 2) * np.cos(p / 2), np.cos(r / 2) * np.sin(p / 2),
              -np.sin(r / 2) * np.sin(p / 2))
    q[0:2], q[7:] = (2.0, 2.0), C.Q_STAND
    for z in AIR_Z + 0.02 - 0.0005 * np.arange(80):
        q[2] = z
        d.qpos[sc.qpos_idx[0]] = q
        mujoco.mj_forward(sc.model, d)
        if d.ncon:
            break
    assert d.ncon == 1
    assert trunk_contacts(sc, d).tolist() == [True]
    assert foot_contacts(sc, d).tolist() == [[False] * 4]


def test_fallen_with_the_trunk_contact_rule_off(posed):
    """``FallLimits(trunk_contact=False)``: the robot on its back still falls (roll π > 1 rad), the one hanging on a
    post under its trunk no longer does."""
    sc, d = posed
    fell, why = fallen(sc, d, FallLimits(trunk_contact=False))
    assert fell.tolist() == [False, False, False, True, False]
    assert why == ["", "", "", "roll", ""]
    fell, why = fallen(sc, d)
    assert why[3:] == ["trunk_contact", "trunk_contact"]


def test_energy_meter_step_defaults_to_one_physics_step():
    sc, d = _swinging_scene(1)
    meter = EnergyMeter(sc)
    t0 = d.time
    meter.step(d)
    assert d.time == pytest.approx(t0 + sc.model.opt.timestep)
    meter.step(d, 3)
    assert d.time == pytest.approx(t0 + 4 * sc.model.opt.timestep)


def test_saturated_torques_get_no_damping_correction():
    """Bang-bang targets keep ~70 % of the torques at their limit. There MuJoCo applies no implicit damping, so the
    meter must not correct them: it stays within 15 % of ΔKE (correcting saturated torques too overshoots by ~280 %,
    measured)."""
    sc, d = _swinging_scene(1)
    ke0 = d.energy[1]
    meter = EnergyMeter(sc)
    sat = 0
    for k in range(20):
        d.ctrl[sc.ctrl_idx[0]] = np.where((np.arange(12) + k) % 2 == 0, C.JOINT_UPPER - 0.1, C.JOINT_LOWER + 0.1)
        for _ in range(C.DECIMATION):
            meter.step(d, 1)
            sat += int(np.sum(np.abs(d.actuator_force) >= C.TORQUE_LIMIT - 1e-9))
    mujoco.mj_forward(sc.model, d)
    assert sat / (20 * C.DECIMATION * 12) > 0.5
    assert meter.energy_signed_j[0] == pytest.approx(d.energy[1] - ke0, rel=0.15)
