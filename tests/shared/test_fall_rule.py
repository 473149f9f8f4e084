"""The fall rule, pinned to the spec's literals: |roll| > 1.0 rad, |pitch| > 1.0 rad, trunk origin < 0.12 m above
the lowest ground within 0.3 m, or the trunk box touching the terrain. Each rule on its own, just past and just
inside its limit, through the array function ``fall_check`` and through ``fallen`` on a real MuJoCo scene.

Expected values are literals from the spec, never the module's constants."""

import mujoco
import numpy as np
import pytest

from s3d_shared.go1.state import FALL_REASONS, fall_check, fallen
from s3d_shared.maps import MapCanvas
from s3d_shared.scene import build_scene

REASONS = ("", "trunk_contact", "roll", "pitch", "height")


def test_reason_codes_are_the_spec_order():
    assert tuple(FALL_REASONS) == REASONS


@pytest.mark.parametrize("roll,pitch,height,contact,reason", [
    (0.0, 0.0, 0.27, False, ""),            # standing
    (0.99, 0.0, 0.27, False, ""),           # just inside the roll limit
    (-0.99, 0.0, 0.27, False, ""),
    (1.01, 0.0, 0.27, False, "roll"),       # just past it, either side
    (-1.01, 0.0, 0.27, False, "roll"),
    (0.0, 0.99, 0.27, False, ""),
    (0.0, -0.99, 0.27, False, ""),
    (0.0, 1.01, 0.27, False, "pitch"),
    (0.0, -1.01, 0.27, False, "pitch"),
    (0.0, 0.0, 0.121, False, ""),           # just above the 0.12 m minimum height
    (0.0, 0.0, 0.119, False, "height"),
    (0.0, 0.0, -0.5, False, "height"),
    (0.0, 0.0, 0.27, True, "trunk_contact"),
    # exactly at a limit is not past it: |roll| and |pitch| must EXCEED 1.0, the height be BELOW 0.12
    (1.0, 0.0, 0.27, False, ""),
    (0.0, -1.0, 0.27, False, ""),
    (0.0, 0.0, 0.12, False, ""),
    # the first rule that holds names the fall: contact, roll, pitch, height
    (1.2, 1.2, 0.05, True, "trunk_contact"),
    (1.2, 1.2, 0.05, False, "roll"),
    (0.5, 1.2, 0.05, False, "pitch"),
])
def test_fall_check_one_rule_at_a_time(roll, pitch, height, contact, reason):
    fell, code = fall_check(np.array([contact]), np.array([roll]), np.array([pitch]), np.array([height]))
    assert bool(fell[0]) == (reason != "")
    assert REASONS[int(code[0])] == reason


def test_fall_check_is_elementwise_over_robots():
    roll = np.array([0.0, 1.01, 0.0, 0.0, 0.0])
    pitch = np.array([0.0, 0.0, -1.01, 0.0, 0.0])
    height = np.array([0.3, 0.3, 0.3, 0.11, 0.3])
    contact = np.array([False, False, False, False, True])
    fell, code = fall_check(contact, roll, pitch, height)
    assert fell.tolist() == [False, True, True, True, True]
    assert [REASONS[c] for c in code] == ["", "roll", "pitch", "height", "trunk_contact"]


# ---- the same rule on a real scene -----------------------------------------------------------------------------
#: A 0.5 m high 2 x 2 m block (ground for robots standing on it) and a 0.3 x 0.3 m, 0.3 m pillar (too narrow to be
#: the local ground: the lowest terrain within 0.3 m of it is the floor).
BLOCK = (5.0, 7.0, 1.0, 3.0, 0.5)
PILLAR = (2.0, 2.3, 5.0, 5.3, 0.3)
#: a second 0.5 m block with a 0.1 m notch down to the floor 0.3 m east of a robot (inside its ±0.3 m window, on an
#: axis, not a diagonal), and a third in the map's corner (its window reaches off the map, where the ground is 0)
NOTCHED = (5.0, 7.0, 4.0, 6.0, 0.5)
NOTCH = (6.25, 6.35, 4.95, 5.05, 0.0)
CORNER = (7.0, 8.0, 6.5, 8.0, 0.5)


def _terrain():
    c = MapCanvas(8.0, 8.0)
    for r in (BLOCK, PILLAR, NOTCHED, NOTCH, CORNER):
        c.rect(*r)
    return c.build("fall_poses")


def _quat(roll: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    qr = np.array([np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0])
    qp = np.array([np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0])
    w1, x1, y1, z1 = qp
    w2, x2, y2, z2 = qr  # q = qp * qr (ZYX: pitch applied after roll in the body frame)
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


# (x, y, trunk z, roll, pitch, expected reason). Robots posed in the air touch nothing; heights are of the trunk
# origin above the lowest terrain within 0.3 m (the floor at 0, or the block top at 0.5).
POSES = [
    (1.0, 1.0, 1.0, 0.0, 0.0, ""),
    (1.0, 3.0, 1.0, 1.05, 0.0, "roll"),
    (1.0, 4.5, 1.0, 0.95, 0.0, ""),
    (1.0, 6.0, 1.0, -1.05, 0.0, "roll"),
    (3.0, 1.0, 1.0, 0.0, 1.05, "pitch"),
    (3.0, 2.5, 1.0, 0.0, 0.95, ""),
    (3.0, 7.0, 1.0, 0.0, -1.05, "pitch"),
    (4.0, 4.0, 0.11, 0.0, 0.0, "height"),     # over the floor, trunk box clear of it (half height 0.057 m)
    (4.0, 6.0, 0.13, 0.0, 0.0, ""),
    (6.0, 2.0, 0.5 + 0.11, 0.0, 0.0, "height"),  # on the block: height is above ITS top, not above z = 0
    (6.0, 1.6, 0.5 + 0.13, 0.0, 0.0, ""),
    (2.15, 5.15, 0.3 + 0.05, 0.0, 0.0, "trunk_contact"),  # trunk box resting on the pillar, 0.35 m above the floor
    (6.0, 5.0, 0.5 + 0.11, 0.0, 0.0, ""),   # 0.11 m above the block, but 0.61 m above the notch: the lowest ground
    (6.0, 4.4, 0.5 + 0.11, 0.0, 0.0, "height"),  # the same block, the notch out of reach
    (7.85, 7.85, 0.5 + 0.11, 0.0, 0.0, ""),  # on the corner block: off the map (0 m) is the lowest ground
]


@pytest.fixture(scope="module")
def posed():
    sc = build_scene(_terrain(), len(POSES))
    d = sc.make_data()
    for i, (x, y, z, roll, pitch, _) in enumerate(POSES):
        q = d.qpos[sc.qpos_idx[i]].copy()
        q[0:3] = (x, y, z)
        q[3:7] = _quat(roll, pitch)
        d.qpos[sc.qpos_idx[i]] = q
    d.qvel[:] = 0.0
    mujoco.mj_forward(sc.model, d)
    return sc, d


def test_fallen_on_a_posed_scene_names_each_reason(posed):
    sc, d = posed
    fell, why = fallen(sc, d)
    assert list(why) == [p[-1] for p in POSES]
    assert fell.tolist() == [p[-1] != "" for p in POSES]


def test_posed_quaternions_have_the_intended_roll_and_pitch(posed):
    from s3d_shared.go1.state import roll_pitch

    sc, d = posed
    roll, pitch = roll_pitch(d.qpos[sc.qpos_idx][:, 3:7])
    assert roll == pytest.approx([p[3] for p in POSES], abs=1e-9)
    assert pitch == pytest.approx([p[4] for p in POSES], abs=1e-9)


def test_roll_pitch_of_combined_rotations():
    """Roll and pitch (ZYX Euler) of rotations that combine yaw, pitch and roll, against scipy's conversion."""
    from scipy.spatial.transform import Rotation

    from s3d_shared.go1.state import roll_pitch

    rng = np.random.default_rng(0)
    ypr = np.column_stack([rng.uniform(-np.pi, np.pi, 50), rng.uniform(-1.4, 1.4, 50), rng.uniform(-3.0, 3.0, 50)])
    xyzw = Rotation.from_euler("ZYX", ypr).as_quat()
    roll, pitch = roll_pitch(np.column_stack([xyzw[:, 3], xyzw[:, :3]]))  # MuJoCo order (w, x, y, z)
    assert roll == pytest.approx(ypr[:, 2], abs=1e-9)
    assert pitch == pytest.approx(ypr[:, 1], abs=1e-9)


def test_pitch_of_a_vertical_trunk_is_finite():
    """Pitched by exactly ±90°, rounding puts 2(wy − zx) a hair past ±1: the pitch is still ±π/2, not NaN."""
    from s3d_shared.go1.state import roll_pitch

    h = np.sqrt(0.5) * (1 + 1e-12)  # a slightly unnormalised quaternion, as integration leaves them
    _, pitch = roll_pitch(np.array([[h, 0.0, h, 0.0], [h, 0.0, -h, 0.0]]))
    assert pitch == pytest.approx([np.pi / 2, -np.pi / 2])
