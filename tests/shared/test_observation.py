"""The shared policy observation and waypoint task rule (s3d_shared.observation)."""

import numpy as np

from s3d_shared import observation as O
from s3d_shared.go1 import constants as C
from s3d_shared.maps import MapCanvas
from s3d_shared.terrain import TerrainMap


def _qpos(x, y, z, yaw, n=1):
    q = np.zeros((n, 19))
    q[:, 0], q[:, 1], q[:, 2] = x, y, z
    q[:, 3], q[:, 6] = np.cos(yaw / 2), np.sin(yaw / 2)
    q[:, 7:] = C.Q_STAND
    return q


def test_layout_constants():
    assert O.SCAN_X_M.size == 12 and O.SCAN_Y_M.size == 11
    assert np.isclose(O.SCAN_X_M[-1] - O.SCAN_X_M[0], 1.65) and np.isclose(O.SCAN_Y_M[-1] - O.SCAN_Y_M[0], 1.5)
    assert O.SCAN_X_M[0] < 0 < O.SCAN_X_M[-1] and abs(O.SCAN_X_M[-1]) > abs(O.SCAN_X_M[0])  # offset to the front
    assert O.OBS_DIM == O.PROPRIO_DIM + O.GOAL_DIM + O.SCAN_DIM == 181


def test_quaternion_helpers_match_mujoco_convention():
    yaw = np.array([0.3, -2.0, 3.0])
    q = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    assert np.allclose(O.quat_yaw(q), yaw)
    assert np.allclose(O.projected_gravity(q), [0, 0, -1])
    v = O.quat_rotate_inverse(q, np.tile([1.0, 0.0, 0.0], (3, 1)))
    assert np.allclose(v[:, 0], np.cos(yaw)) and np.allclose(v[:, 1], -np.sin(yaw))
    # pitched nose-down by 0.2 rad about +y: gravity points forward (+x) in the body frame, by sin(0.2)
    qp = np.array([[np.cos(0.1), 0.0, np.sin(0.1), 0.0]])
    assert np.isclose(O.projected_gravity(qp)[0, 0], np.sin(0.2))
    assert np.allclose(O.projected_gravity(qp), O.quat_rotate_inverse(qp, np.array([[0.0, 0.0, -1.0]])))


def test_goal_features_known_geometry():
    # robot at origin facing +y; next waypoint 2 m along +x (bearing -90 deg relative to yaw)
    g = O.goal_features(np.zeros((1, 2)), np.array([np.pi / 2]), np.array([[2.0, 0.0]]),
                        np.array([[2.0, 2.0]]), np.array([0.0]))
    assert np.allclose(g[0, :2], [0.0, -1.0], atol=1e-9)
    assert np.isclose(g[0, 2], 2.0)
    assert np.allclose(g[0, 3:5], [0.0, -1.0], atol=1e-9)  # target heading 0 = -90 deg from yaw
    assert np.allclose(g[0, 5:7], [np.cos(-np.pi / 4), np.sin(-np.pi / 4)])
    far = O.goal_features(np.zeros((1, 2)), np.zeros(1), np.array([[100.0, 0.0]]), np.array([[100.0, 0.0]]),
                          np.zeros(1))
    assert far[0, 2] == O.MAX_GOAL_DIST_M


def test_height_scan_sees_a_block_in_front_only():
    can = MapCanvas(6.0, 4.0)
    can.rect(3.5, 6.0, 0.0, 4.0, 0.3)
    t = can.build("b")
    base = np.array([[3.0, 2.0, 0.3]])
    ahead = O.height_scan(t, base, np.array([0.0]))[0].reshape(12, 11)
    behind = O.height_scan(t, base, np.array([np.pi]))[0].reshape(12, 11)
    # facing the block: points with body x >= 0.6 lie on it (0.3 m higher -> value 0.3 lower)
    assert np.allclose(ahead[O.SCAN_X_M >= 0.6], -0.3, atol=1e-6)
    assert np.allclose(ahead[O.SCAN_X_M <= 0.45], 0.0, atol=1e-6)
    # facing away, only the rear rows (x <= -0.6 m in body frame) could see it; the scan reaches -0.45 m only
    assert np.allclose(behind, 0.0, atol=1e-6)


def test_build_observation_shape_and_blocks():
    t = TerrainMap(np.zeros((80, 80), np.float32), 0.05)
    task = O.WaypointTask.single([[3.0, 2.0], [3.0, 3.5]], [1.0, 2.0])
    q = _qpos(1.0, 2.0, 0.3, 0.0)
    v = np.zeros((1, 18))
    v[0, 3:6] = [1.0, 2.0, 3.0]
    la = np.full((1, 12), 0.5)
    o = O.build_observation(q, v, la, C.Q_STAND, t, task)
    assert o.shape == (1, O.OBS_DIM) and o.dtype == np.float32
    assert np.allclose(o[0, 0:3], np.array([1.0, 2.0, 3.0]) * O.ANG_VEL_SCALE)
    assert np.allclose(o[0, 3:6], [0, 0, -1])
    assert np.allclose(o[0, 6:18], 0.0)
    assert np.allclose(o[0, O.LAST_ACTION_SLICE], 0.5)
    assert np.allclose(o[0, O.GOAL_SLICE][:3], [1.0, 0.0, 2.0])
    assert np.allclose(o[0, O.SCAN_SLICE], 0.0, atol=1e-6)  # 0.3 m above flat ground


def test_waypoint_rule_radius_and_heading():
    xy = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    wp = np.array([[0.2, 0.0]] * 4)
    yaw = np.array([0.0, np.deg2rad(4.0), np.deg2rad(8.0), 0.0])
    tgt = np.zeros(4)
    assert O.waypoint_reached(xy, yaw, wp, tgt, True).tolist() == [True, True, False, False]
    assert O.waypoint_reached(xy, yaw, wp, tgt, False).tolist() == [True, True, True, False]
    # angle wrapping: yaw just below +pi vs target just above -pi is a 2-degree error
    assert O.waypoint_reached(np.zeros((1, 2)), np.array([np.pi - 0.01]), np.zeros((1, 2)),
                              np.array([-np.pi + 0.02]), True)[0]


def test_waypoint_task_headings_and_progress():
    task = O.WaypointTask.single([[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], [0.0, 0.0], require_heading=True)
    assert np.allclose(task.headings[0], [0.0, np.pi / 2, np.pi])
    assert np.allclose(task.after_xy(), [[1.0, 1.0]])
    # at waypoint 0 but facing the wrong way: not reached
    assert not task.update(np.array([[1.0, 0.0]]), np.array([1.0]))[0]
    assert task.update(np.array([[1.0, 0.0]]), np.array([0.0]))[0]
    assert task.index[0] == 1 and np.allclose(task.current_xy(), [[1.0, 0.0]])
    task.update(np.array([[1.0, 1.0]]), np.array([np.pi / 2]))
    assert np.allclose(task.after_xy(), task.next_xy())  # last waypoint: "after" is the waypoint itself
    task.update(np.array([[0.0, 1.0]]), np.array([np.pi]))
    assert task.finished[0]
    assert not task.update(np.array([[0.0, 1.0]]), np.array([np.pi]))[0]  # finished tasks do not advance
