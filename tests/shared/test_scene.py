"""TerrainMap → MuJoCo scene: both terrain modes reproduce the map heights, robots stand on flat and on a block."""

import mujoco
import numpy as np
import pytest

from s3d_shared import maps
from s3d_shared.go1 import constants as C
from s3d_shared.scene import build_scene, finish_scene, scene_xml, terrain_rectangles
from s3d_shared.terrain import TerrainMap


def _ray_height(m, d, x, y):
    """Height of the terrain surface at (x, y) by casting a ray down (robots excluded via geom group 3 filter)."""
    geomid = np.zeros(1, dtype=np.int32)
    groups = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # terrain geoms are in group 0 by default
    groups[0] = 1
    dist = mujoco.mj_ray(m, d, np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0]), groups, 1, -1, geomid)
    return 5.0 - dist


def _asymmetric_map():
    h = np.zeros((40, 60), dtype=np.float32)
    h[5:15, 10:20] = 0.4  # a block near the TOP of the map (large y)
    h[30:35, 40:55] = -0.5  # a pit near the bottom
    return TerrainMap(h, 0.05, origin=(1.0, -2.0), name="asym")


@pytest.mark.parametrize("mode", ["boxes", "hfield"])
def test_terrain_heights_match_map(mode):
    t = _asymmetric_map()
    sc = build_scene(t, 1, mode=mode)
    assert sc.terrain_mode == mode
    d = sc.make_data()
    sc.place(d, [0], [0.0], [0.0], [0.0])  # robot off the map, out of the way
    mujoco.mj_forward(sc.model, d)
    rng = np.random.default_rng(0)
    rows, cols = t.shape
    checked = 0
    for r, c in zip(rng.integers(1, rows - 1, 200), rng.integers(1, cols - 1, 200), strict=True):
        if np.ptp(t.heights[r - 1 : r + 2, c - 1 : c + 2]) > 0:
            continue  # hfield slopes between cells of different height
        x, y = t.cell_centre(r, c)
        assert _ray_height(sc.model, d, float(x), float(y)) == pytest.approx(float(t.heights[r, c]), abs=2e-3)
        checked += 1
    assert checked > 100
    # explicit orientation check: block is at the top rows = large y
    bx, by = t.cell_centre(10, 15)
    assert _ray_height(sc.model, d, float(bx), float(by)) == pytest.approx(0.4, abs=2e-3)
    # off the map: the 0 m border
    _, x1, y0, _ = t.extent
    assert _ray_height(sc.model, d, x1 + 1.0, y0 + 0.5) == pytest.approx(0.0, abs=1e-3)


def test_rectangles_cover_grid_exactly():
    t = _asymmetric_map()
    rects = terrain_rectangles(t.heights)
    cover = np.zeros(t.shape, dtype=int)
    for r0, c0, r1, c1, z in rects:
        cover[r0:r1, c0:c1] += 1
        assert np.allclose(t.heights[r0:r1, c0:c1], z, atol=1e-3)
    assert np.all(cover == 1)
    assert len(rects) <= 10


def test_auto_mode_picks_boxes_for_blocks_and_hfield_for_noise():
    assert build_scene(maps.with_block(0.3)).terrain_mode == "boxes"
    noisy = TerrainMap(np.random.default_rng(1).uniform(0, 0.05, (60, 60)).astype(np.float32), 0.05)
    assert build_scene(noisy).terrain_mode == "hfield"


@pytest.mark.parametrize("mode", ["boxes", "hfield"])
def test_several_robots_stand_10s_on_block_map(mode):
    t = maps.with_block(0.3)  # block spans x in [2.5, 3.5)
    sc = build_scene(t, 3, mode=mode)
    d = sc.make_data()
    sc.place(d, [0, 1, 2], [1.0, 3.0, 5.0], [3.0, 3.0, 3.0], [0.0, 1.0, -2.0])
    for _ in range(int(10.0 / C.SIM_DT)):
        mujoco.mj_step(sc.model, d)
    assert all(w.number == 0 for w in d.warning)
    q = d.qpos[sc.qpos_idx]
    ground = np.array([0.0, 0.3, 0.0])
    assert np.all(np.abs(q[:, 2] - ground - 0.245) < 0.03)
    assert np.abs(q[:, :2] - [[1.0, 3.0], [3.0, 3.0], [5.0, 3.0]]).max() < 0.15
    feet_z = d.geom_xpos[sc.foot_geom][..., 2] - ground[:, None]
    assert feet_z.min() > C.FOOT_RADIUS - 0.005
    assert np.abs(d.qvel[sc.qvel_idx]).max() < 0.02


def test_index_arrays_address_each_robot():
    sc = build_scene(maps.flat(6, 6), 4)
    m = sc.model
    for i in range(4):
        assert m.joint(f"r{i}/FL_hip_joint").dofadr[0] == sc.qvel_idx[i, 6]
        assert m.actuator(int(sc.ctrl_idx[i, 11])).name == f"r{i}/RR_calf_joint"
        assert m.geom(int(sc.foot_geom[i, 0])).name == f"r{i}/FL_foot"
        assert sc.geom_robot[sc.trunk_geom[i]] == i
    assert len(set(sc.qpos_idx.ravel().tolist())) == 4 * 19
    assert sc.geom_robot[m.geom("border_0").id] == -1


def test_single_robot_scene_has_plain_names_and_free_joint_first():
    sc = build_scene(maps.flat(4, 4), 1)
    m = sc.model
    assert m.joint(0).name == "root" and sc.qpos_idx[0].tolist() == list(range(19))
    assert m.geom("FL_foot").id == sc.foot_geom[0, 0] and m.body("trunk").id == sc.trunk_body[0]
    assert [m.actuator(i).name for i in range(12)] == list(C.JOINT_NAMES)


def test_spec_edit_then_finish_scene():
    t = _asymmetric_map()
    xml, mode, n = scene_xml(t, 1, mode="hfield")
    spec = mujoco.MjSpec.from_string(xml)
    spec.add_sensor(type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_GEOM, objname="FL_foot")
    sc = finish_scene(spec.compile(), t, 1, mode, n)
    assert sc.model.nsensor == 1
    assert sc.model.hfield_data.max() == pytest.approx(1.0)
    r = sc.model.hfield_nrow[0]
    # MuJoCo hfield row 0 = lowest y = our last row (which holds the pit at rows 30..34 → flipped rows 5..9)
    assert sc.model.hfield_data.reshape(r, -1)[5:10, 40:55].max() == pytest.approx(0.0)


def test_no_cracks_between_boxes_far_from_the_origin():
    """A map 120 m from the origin (a big user map, the curriculum's last column) built of one box per cell: rays at
    1 mm steps across the cell boundaries all hit a top, none falls through a crack to the floor (box positions
    written with 5 significant digits kept 1 cm there and left cracks up to 1 cm wide)."""
    h = np.full((4, 40), 0.5, dtype=np.float32)
    h[:, 1::2] = 0.52  # alternate heights: every cell its own box, a boundary every 0.05 m
    t = TerrainMap(h, 0.05, origin=(120.0, 0.0), name="far")
    sc = build_scene(t, 1, mode="boxes")
    d = sc.make_data()
    sc.place(d, [0], [0.0], [0.0], [0.0])
    mujoco.mj_forward(sc.model, d)
    zs = np.array([_ray_height(sc.model, d, x, 0.1) for x in np.arange(120.1, 121.9, 0.001)])
    assert np.all((zs > 0.49) & (zs < 0.53))  # a ray through a crack hits nothing (mj_ray -1: 6 m)
