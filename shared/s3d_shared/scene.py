"""TerrainMap → MuJoCo scene with one or several Go1 robots (shared by the sim executor and the trainer).

``build_scene(terrain, n_robots)`` returns a ``Scene``: the compiled ``MjModel`` plus index arrays so that the state of
all robots is read/written with numpy fancy indexing, e.g. ``d.qpos[scene.qpos_idx]`` → (N, 19) and
``d.ctrl[scene.ctrl_idx] = targets`` with targets (N, 12). Robots collide with the terrain only (not with each other),
so N robots in one model are N independent trials on the same map, stepped with one ``mj_step`` call.

Terrain modes:
- ``"boxes"``: the grid is split into maximal rectangles of equal height (1 mm quantisation), one box each, from
  ``base_z`` up to the cell height. Exact vertical walls and gap edges; fast for blocky maps (few boxes).
- ``"hfield"``: a MuJoCo height field with one vertex per cell centre (edges become slopes one cell wide).
  MuJoCo's hfield row 0 is the LOWEST y, our map row 0 is the TOP, so rows are flipped.
- ``"auto"`` (default): boxes when the rectangle count is ≤ ``max_boxes``, else hfield.
Around the map a 0 m floor extends ``border_m`` (matching ``TerrainMap.height_at(outside=0.0)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import mujoco
import numpy as np

from s3d_shared.go1 import constants as C
from s3d_shared.go1.model import (
    DEFAULT_OPTIONS,
    PhysicsOptions,
    actuator_xml,
    defaults_xml,
    options_xml,
    robot_xml,
)
from s3d_shared.terrain import TerrainMap

NQ_ROBOT = 19  # free joint 7 + 12 hinges
NV_ROBOT = 18  # free joint 6 + 12 hinges
MAX_BOXES = 1500


def robot_prefix(i: int, n_robots: int = 2) -> str:
    """Name prefix of robot ``i`` in a scene of ``n_robots``: ``"r{i}/"``, or ``""`` when the scene has one robot
    (then names are exactly those of ``s3d_shared.go1.model``: ``trunk``, ``FL_foot``, ``FL_hip_joint``, ...)."""
    return "" if n_robots == 1 else f"r{i}/"


def terrain_rectangles(
    heights: np.ndarray, quantum_m: float = 1e-3, limit: int | None = None
) -> list[tuple[int, int, int, int, float]] | None:
    """Greedy split of a height grid into rectangles of equal (quantised) height.

    Returns ``(r0, c0, r1, c1, z)`` with rows r0..r1-1 and columns c0..c1-1 (image convention, row 0 = top), z in m;
    or None as soon as more than ``limit`` rectangles would be needed.
    """
    q = np.round(np.asarray(heights, dtype=np.float64) / quantum_m).astype(np.int64)
    rows, cols = q.shape
    used = np.zeros_like(q, dtype=bool)
    rects: list[tuple[int, int, int, int, float]] = []
    for r in range(rows):
        c = 0
        while c < cols:
            if used[r, c]:
                c += 1
                continue
            v = q[r, c]
            c1 = c + 1
            while c1 < cols and q[r, c1] == v and not used[r, c1]:
                c1 += 1
            r1 = r + 1
            while r1 < rows and np.all(q[r1, c:c1] == v) and not np.any(used[r1, c:c1]):
                r1 += 1
            used[r:r1, c:c1] = True
            rects.append((r, c, r1, c1, float(v * quantum_m)))
            if limit is not None and len(rects) > limit:
                return None
            c = c1
    return rects


def _height_rgba(z: float) -> str:
    """Display colour by height: ground grey-green, blocks towards brown with height, pits dark."""
    if z < -1e-3:
        return "0.25 0.27 0.32 1"
    a = min(max(z, 0.0) / 1.0, 1.0)
    g, b = np.array([0.55, 0.6, 0.55]), np.array([0.75, 0.45, 0.2])
    return " ".join(f"{v:.3f}" for v in (1 - a) * g + a * b) + " 1"


#: significant digits of box positions and sizes in the scene XML: with 5, coordinates past 100 m kept 1 cm, so the
#: centres of boxes on 0.05 m cells moved 5 mm and left cracks down to the floor between neighbours (up to 1 cm wide on
#: the curriculum's last column, x 96-102 m); 9 keep 1 µm up to 1 km
_SIG = 9


def _nums(*values: float) -> str:
    """Values for an MJCF attribute (a box's pos or size, m), ``_SIG`` significant digits each."""
    return " ".join(f"{v:.{_SIG}g}" for v in values)


def _terrain_boxes_xml(t: TerrainMap, base_z: float, limit: int | None = None) -> tuple[str, int] | None:
    res, (ox, oy), rows = t.resolution, t.origin, t.shape[0]
    rects = terrain_rectangles(t.heights, limit=limit)
    if rects is None:
        return None
    parts = []
    for k, (r0, c0, r1, c1, z) in enumerate(rects):
        x0, x1 = ox + c0 * res, ox + c1 * res
        y1, y0 = oy + (rows - r0) * res, oy + (rows - r1) * res
        hz = max((z - base_z) / 2, 1e-3)
        parts.append(
            f'    <geom name="terrain_{k}" class="terrain" type="box" '
            f'pos="{_nums((x0 + x1) / 2, (y0 + y1) / 2, base_z + hz)}" '
            f'size="{_nums((x1 - x0) / 2, (y1 - y0) / 2, hz)}" rgba="{_height_rgba(z)}"/>'
        )
    return "\n".join(parts), len(parts)


def _border_xml(t: TerrainMap, border_m: float, base_z: float) -> str:
    """Four 0 m slabs around the map (top surface at z = 0)."""
    x0, x1, y0, y1 = t.extent
    b = border_m
    hz = max(-base_z / 2, 0.05) if base_z < 0 else 0.05
    cz = -hz
    slabs = [
        ((x0 - b + x1 + b) / 2, y1 + b / 2, (x1 - x0) / 2 + b, b / 2),  # north
        ((x0 - b + x1 + b) / 2, y0 - b / 2, (x1 - x0) / 2 + b, b / 2),  # south
        (x0 - b / 2, (y0 + y1) / 2, b / 2, (y1 - y0) / 2),  # west
        (x1 + b / 2, (y0 + y1) / 2, b / 2, (y1 - y0) / 2),  # east
    ]
    return "\n".join(
        f'    <geom name="border_{i}" class="terrain" type="box" pos="{_nums(cx, cy, cz)}" '
        f'size="{_nums(sx, sy, hz)}" rgba="0.45 0.5 0.45 1"/>'
        for i, (cx, cy, sx, sy) in enumerate(slabs)
    )


@lru_cache(maxsize=1)
def settled_stand() -> tuple[float, np.ndarray, np.ndarray]:
    """The zero-action standing equilibrium on flat ground: (trunk height above ground m, trunk quaternion (w,x,y,z)
    at yaw 0, joint angles (12,) rad), found once by simulating 3 s from the nominal pose. ``Scene.place`` spawns
    robots in it so that trials start at rest instead of sagging onto their feet."""
    from s3d_shared.go1.model import standalone_xml

    m = mujoco.MjModel.from_xml_string(standalone_xml())
    d = mujoco.MjData(m)
    d.qpos[:] = np.concatenate([[0.0, 0.0, C.STAND_HEIGHT, 1.0, 0.0, 0.0, 0.0], C.Q_STAND])
    d.ctrl[:] = C.Q_STAND
    for _ in range(int(3.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    w, x, y, z = d.qpos[3:7]
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    unyaw = np.array([np.cos(-yaw / 2), 0.0, 0.0, np.sin(-yaw / 2)])
    quat = np.zeros(4)
    mujoco.mju_mulQuat(quat, unyaw, d.qpos[3:7].copy())
    return float(d.qpos[2]) + 0.001, quat, d.qpos[7:19].copy()


@dataclass
class Scene:
    """A compiled scene and where each robot lives in it (all index arrays are numpy int arrays).

    qpos_idx (N, 19), qvel_idx (N, 18): into ``MjData.qpos`` / ``qvel`` ([x y z qw qx qy qz q1..q12] /
    [world lin vel, body ang vel, dq1..dq12]); ctrl_idx (N, 12): actuators in ``JOINT_NAMES`` order;
    trunk_body (N,), trunk_geom (N,), foot_geom (N, 4); geom_robot (ngeom,): owning robot of each geom, −1 for terrain.
    """

    model: mujoco.MjModel
    terrain: TerrainMap
    n_robots: int
    terrain_mode: str
    n_terrain_geoms: int
    qpos_idx: np.ndarray
    qvel_idx: np.ndarray
    ctrl_idx: np.ndarray
    trunk_body: np.ndarray
    trunk_geom: np.ndarray
    foot_geom: np.ndarray
    geom_robot: np.ndarray
    options: PhysicsOptions = field(default=DEFAULT_OPTIONS)

    def make_data(self) -> mujoco.MjData:
        """A fresh ``MjData`` with every robot standing at its compiled spawn pose."""
        d = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, d, 0)
        mujoco.mj_forward(self.model, d)
        return d

    def ground_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Terrain height (m) under world points (0 outside the map)."""
        return self.terrain.height_at(x, y, outside=0.0).astype(np.float64)

    def place(
        self, d: mujoco.MjData, robots: np.ndarray | list[int], x, y, yaw, z_clear: float = 0.0, settled: bool = True
    ) -> None:
        """Put robots (indices) standing at (x, y, yaw) arrays, at rest, position targets at Q_STAND, on the highest
        terrain under their footprint. ``settled``: in the zero-action equilibrium (``settled_stand``), else in the
        nominal pose with the trunk at STAND_HEIGHT (+ ``z_clear``). Call ``mujoco.mj_forward`` before reading
        derived quantities."""
        robots = np.atleast_1d(np.asarray(robots, dtype=np.int64))
        x, y, yaw = (np.broadcast_to(np.asarray(v, dtype=np.float64), robots.shape) for v in (x, y, yaw))
        # stand on the highest cell under the footprint so that feet never start inside a block
        foot = np.array([[sx * 0.19, sy * 0.13] for sx in (-1, 1) for sy in (-1, 1)])
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        fx = x[:, None] + c * foot[None, :, 0] - s * foot[None, :, 1]
        fy = y[:, None] + s * foot[None, :, 0] + c * foot[None, :, 1]
        gz = np.maximum(self.ground_height(x, y), self.ground_height(fx, fy).max(axis=1))
        q = np.zeros((robots.size, NQ_ROBOT))
        yq = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
        if settled:
            hz, q0, joints = settled_stand()
            for i in range(robots.size):
                mujoco.mju_mulQuat(q[i, 3:7], yq[i], q0)
        else:
            hz, joints = C.STAND_HEIGHT, C.Q_STAND
            q[:, 3:7] = yq
        q[:, 0], q[:, 1], q[:, 2] = x, y, gz + hz + z_clear
        q[:, 7:] = joints
        d.qpos[self.qpos_idx[robots]] = q
        d.qvel[self.qvel_idx[robots]] = 0.0
        d.ctrl[self.ctrl_idx[robots]] = C.Q_STAND
        if self.model.na:
            d.act[:] = 0.0


def scene_xml(
    terrain: TerrainMap,
    n_robots: int = 1,
    mode: str = "auto",
    options: PhysicsOptions = DEFAULT_OPTIONS,
    collision: str = "legs",
    spawn: np.ndarray | None = None,
    border_m: float = 3.0,
    max_boxes: int = MAX_BOXES,
) -> tuple[str, str, int]:
    """MJCF text of the scene; returns (xml, terrain_mode, n_terrain_geoms). See ``build_scene``."""
    if mode not in ("auto", "boxes", "hfield"):
        raise ValueError("mode must be auto, boxes or hfield")
    h = terrain.heights.astype(np.float64)
    zmin, zmax = float(h.min()), float(h.max())
    base_z = min(zmin, 0.0) - 0.5
    asset = ""
    if mode != "hfield":
        built = _terrain_boxes_xml(terrain, base_z, limit=max_boxes if mode == "auto" else None)
        if built is None:
            mode = "hfield"
        else:
            mode = "boxes"
            terrain_geoms, n_tg = built
    if mode == "hfield":
        rows, cols = terrain.shape
        res, (ox, oy) = terrain.resolution, terrain.origin
        top = max(zmax - zmin, 1e-3)
        rx, ry = (cols - 1) * res / 2, (rows - 1) * res / 2
        asset = f'<asset><hfield name="terrain" nrow="{rows}" ncol="{cols}" size="{rx:.6g} {ry:.6g} {top:.6g} ' \
                f'{max(zmin - base_z, 0.1):.6g}"/></asset>'
        terrain_geoms = (
            f'    <geom name="terrain_hf" class="terrain" type="hfield" hfield="terrain" '
            f'pos="{ox + res / 2 + rx:.6g} {oy + res / 2 + ry:.6g} {zmin:.6g}"/>'
        )
        n_tg = 1
    if spawn is None:
        x0, _, y0, _ = terrain.extent
        k = np.arange(n_robots)
        spawn = np.stack([x0 + 0.5 + (k % 10) * 0.6, y0 + 0.5 + (k // 10) * 0.6], axis=1)
    spawn = np.asarray(spawn, dtype=np.float64).reshape(n_robots, 2)
    gz = terrain.height_at(spawn[:, 0], spawn[:, 1], outside=0.0)
    robots = "".join(
        robot_xml(robot_prefix(i, n_robots), (spawn[i, 0], spawn[i, 1], float(gz[i]) + C.STAND_HEIGHT))
        for i in range(n_robots)
    )
    acts = "\n".join(actuator_xml(robot_prefix(i, n_robots)) for i in range(n_robots))
    key_q = " ".join(
        f"{spawn[i, 0]:.6g} {spawn[i, 1]:.6g} {float(gz[i]) + C.STAND_HEIGHT:.6g} 1 0 0 0 "
        + " ".join(f"{v:.6g}" for v in C.Q_STAND)
        for i in range(n_robots)
    )
    key_ctrl = " ".join(" ".join(f"{v:.6g}" for v in C.Q_STAND) for _ in range(n_robots))
    xml = f"""<mujoco model="s3d_scene">
  <compiler angle="radian" autolimits="true"/>
  {options_xml(options)}
  <size memory="{max(8, 4 * n_robots)}M"/>
  <visual><global offwidth="1280" offheight="720"/><quality shadowsize="2048"/></visual>
  {defaults_xml(options, collision)}
  {asset}
  <worldbody>
    <light pos="0 0 6" dir="0.3 0.3 -1" directional="true"/>
{terrain_geoms}
{_border_xml(terrain, border_m, base_z)}
{robots}
  </worldbody>
  <actuator>
{acts}
  </actuator>
  <keyframe><key name="stand" qpos="{key_q}" ctrl="{key_ctrl}"/></keyframe>
</mujoco>"""
    return xml, mode, n_tg


def build_scene(
    terrain: TerrainMap,
    n_robots: int = 1,
    mode: str = "auto",
    options: PhysicsOptions = DEFAULT_OPTIONS,
    collision: str = "legs",
    spawn: np.ndarray | None = None,
    border_m: float = 3.0,
    max_boxes: int = MAX_BOXES,
) -> Scene:
    """Compile ``terrain`` with ``n_robots`` Go1s into a ``Scene``.

    To add sensors etc.: ``xml, mode, n = scene_xml(...)``; ``spec = mujoco.MjSpec.from_string(xml)``; edit;
    ``finish_scene(spec.compile(), terrain, n_robots, mode, n)``.

    Args:
        terrain: the map (heights in m, row 0 = top).
        n_robots: robots in the model (they do not collide with each other); names are prefixed ``r{i}/`` when
            there are several, unprefixed when there is one.
        mode: ``"auto"``, ``"boxes"`` or ``"hfield"`` (module docstring).
        options: physics options (``s3d_shared.go1.DEFAULT_OPTIONS``).
        collision: ``"legs"`` (trunk, thighs, calves, feet) or ``"feet"`` (trunk + feet).
        spawn: (N, 2) world x, y of the compiled spawn poses (default: a grid near the lower-left corner).
        border_m: width of the 0 m floor around the map.
        max_boxes: ``auto`` switches to a height field above this many rectangles.
    """
    xml, used_mode, n_tg = scene_xml(terrain, n_robots, mode, options, collision, spawn, border_m, max_boxes)
    m = mujoco.MjModel.from_xml_string(xml)
    return finish_scene(m, terrain, n_robots, used_mode, n_tg, options)


def set_hfield_data(m: mujoco.MjModel, terrain: TerrainMap) -> None:
    """Fill the ``terrain`` hfield of a model compiled from ``scene_xml(mode="hfield")`` (rows flipped: MuJoCo's
    row 0 is the lowest y). Needed after every compile of such XML (also via ``mujoco.MjSpec``)."""
    h = terrain.heights.astype(np.float64)[::-1]
    zmin, zmax = float(h.min()), float(h.max())
    m.hfield_data[:] = ((h - zmin) / (zmax - zmin)).ravel() if zmax > zmin else 0.0


def finish_scene(
    m: mujoco.MjModel,
    terrain: TerrainMap,
    n_robots: int,
    terrain_mode: str,
    n_terrain_geoms: int = 0,
    options: PhysicsOptions = DEFAULT_OPTIONS,
) -> Scene:
    """Wrap a model compiled from ``scene_xml`` (possibly edited through ``mujoco.MjSpec``, e.g. to add sensors)
    into a ``Scene``: fills the hfield when there is one and builds the index arrays."""
    if terrain_mode == "hfield":
        set_hfield_data(m, terrain)
    qpos_idx = np.zeros((n_robots, NQ_ROBOT), dtype=np.int64)
    qvel_idx = np.zeros((n_robots, NV_ROBOT), dtype=np.int64)
    ctrl_idx = np.zeros((n_robots, 12), dtype=np.int64)
    trunk_body = np.zeros(n_robots, dtype=np.int64)
    trunk_geom = np.zeros(n_robots, dtype=np.int64)
    foot_geom = np.zeros((n_robots, 4), dtype=np.int64)
    geom_robot = np.full(m.ngeom, -1, dtype=np.int64)
    for i in range(n_robots):
        p = robot_prefix(i, n_robots)
        root = m.joint(f"{p}root")
        qpos_idx[i, :7] = root.qposadr[0] + np.arange(7)
        qvel_idx[i, :6] = root.dofadr[0] + np.arange(6)
        for j, name in enumerate(C.JOINT_NAMES):
            jj = m.joint(f"{p}{name}")
            qpos_idx[i, 7 + j] = jj.qposadr[0]
            qvel_idx[i, 6 + j] = jj.dofadr[0]
            ctrl_idx[i, j] = m.actuator(f"{p}{name}").id
        trunk_body[i] = m.body(f"{p}trunk").id
        trunk_geom[i] = m.geom(f"{p}trunk_col").id
        foot_geom[i] = [m.geom(f"{p}{f}").id for f in C.FOOT_NAMES]
    body_to_robot = {int(b): i for i, b in enumerate(trunk_body)}
    for g in range(m.ngeom):
        geom_robot[g] = body_to_robot.get(int(m.body_rootid[m.geom_bodyid[g]]), -1)
    return Scene(m, terrain, n_robots, terrain_mode, n_terrain_geoms, qpos_idx, qvel_idx, ctrl_idx, trunk_body,
                 trunk_geom, foot_geom, geom_robot, options)
