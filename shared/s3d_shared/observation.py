"""The policy observation and the waypoint task rule — ONE implementation, used by the trainer env (batched over
N robots) and by the sim executor (N = 1).

Observation vector (float32, shape (N, OBS_DIM) = (N, 181)), in this order:

==========  =====  ===========================================================================================
slice       size   content (units before scaling)
==========  =====  ===========================================================================================
[0:3]       3      base angular velocity in the body frame (rad/s) × ``ANG_VEL_SCALE``
[3:6]       3      gravity direction in the body frame (unit vector; (0, 0, -1) when level)
[6:18]      12     joint angles − default standing angles (rad), actuator order of ``s3d_shared.go1``
[18:30]     12     joint velocities (rad/s) × ``JOINT_VEL_SCALE``
[30:42]     12     the previous action (policy output, dimensionless; see ``s3d_shared.go1`` for its scale)
[42:44]     2      go-to direction: (cos, sin) of the bearing of the next waypoint relative to the robot yaw
[44:45]     1      go-to distance to the next waypoint (m), clipped to ``MAX_GOAL_DIST_M``
[45:47]     2      target heading: (cos, sin) of (target heading − yaw); the target heading is the direction
                   from the current (last reached) waypoint to the next one (thesis eq. 3.2)
[47:49]     2      subsequent waypoint: (cos, sin) of the bearing of the waypoint after next relative to yaw
                   (the next waypoint itself when it is the last one)
[49:181]    132    scandots: ``clip(base_z − terrain_z − SCAN_Z_OFFSET_M, −1, 1)`` (m) at a 12 × 11 grid
                   of points in the yaw-aligned body frame, x ∈ [−0.45, 1.2] m (1.65 m, offset to the front),
                   y ∈ [−0.75, 0.75] m (1.5 m), spacing 0.15 m; index = ix · 11 + iy. ``terrain_z``: in
                   ``s3d-obs-v1`` the height of the cell under the point; in ``s3d-obs-v2`` the highest cell
                   within ``scan_pool_cells`` of it (a square at least one scan spacing wide, ``scan_surface``)
==========  =====  ===========================================================================================

Why v2: point samples 0.15 m apart miss a 0.1 m bar at a third of the robot's positions (two 0.05 m cells of
every three), so a thin hurdle flickers in and out of the scan as the robot walks up to it. The same policy
(policy-next at 94.7 M steps, 120 trials) crossed a 0.3 × 0.1 m hurdle 104 times with its own scan and 120 times
when only the scan showed the bar 0.15 m thick (the physics unchanged). The layout and size are v1's.

Robot state comes from MuJoCo generalised coordinates of a floating-base Go1 whose free joint is the first joint:
``qpos`` (N, 19) = [x, y, z, qw, qx, qy, qz, 12 joint angles], ``qvel`` (N, 18) = [world linear velocity (3),
body-frame angular velocity (3), 12 joint velocities] (MuJoCo's free-joint convention).

The task rule (``WaypointTask``): a waypoint is reached when the robot's (x, y) is within ``REACH_RADIUS_M`` of it
AND, when heading control is required (stage IV and deployment), ``|wrap(yaw − target)| ≤ HEADING_TOL_RAD`` (5°).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from s3d_shared.rules import HEADING_TOL_RAD, REACH_RADIUS_M
from s3d_shared.terrain import TerrainMap

# ---- layout ---------------------------------------------------------------------------------------------------
NUM_JOINTS = 12
PROPRIO_DIM = 3 + 3 + NUM_JOINTS * 3  # 42
GOAL_DIM = 7
SCAN_X_M = np.round(np.arange(-0.45, 1.2 + 1e-6, 0.15), 4)  # 12 points, forward axis
SCAN_Y_M = np.round(np.arange(-0.75, 0.75 + 1e-6, 0.15), 4)  # 11 points, left axis
SCAN_DIM = SCAN_X_M.size * SCAN_Y_M.size  # 132
OBS_DIM = PROPRIO_DIM + GOAL_DIM + SCAN_DIM  # 181

PROPRIO_SLICE = slice(0, PROPRIO_DIM)
GOAL_SLICE = slice(PROPRIO_DIM, PROPRIO_DIM + GOAL_DIM)
SCAN_SLICE = slice(PROPRIO_DIM + GOAL_DIM, OBS_DIM)
LAST_ACTION_SLICE = slice(30, 42)

#: Version of this layout; stored in exported policies and checked when they are loaded. v1: point-sampled
#: scandots (stages I–IV); v2: each scandot the highest cell around it (``scan_surface``), the same size and order.
OBS_VERSION = "s3d-obs-v1"
OBS_VERSION_POOLED = "s3d-obs-v2"
OBS_VERSIONS = (OBS_VERSION, OBS_VERSION_POOLED)
SCAN_SPACING_M = 0.15

# ---- scales ---------------------------------------------------------------------------------------------------
ANG_VEL_SCALE = 0.25
JOINT_VEL_SCALE = 0.05
MAX_GOAL_DIST_M = 5.0
SCAN_Z_OFFSET_M = 0.3
SCAN_CLIP_M = 1.0

# ---- task rule ------------------------------------------------------------------------------------------------
# REACH_RADIUS_M and HEADING_TOL_RAD: s3d_shared.rules (the rulebook)

# Scan grid in the yaw frame, flattened ix-major: (SCAN_DIM,) each.
_GX, _GY = np.meshgrid(SCAN_X_M, SCAN_Y_M, indexing="ij")
SCAN_POINTS_BODY = np.stack([_GX.ravel(), _GY.ravel()], axis=-1)  # (132, 2) m


# ---- small geometry -------------------------------------------------------------------------------------------
def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles (rad) to (-pi, pi]."""
    a = np.asarray(a, dtype=np.float64)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def quat_yaw(quat_wxyz: np.ndarray) -> np.ndarray:
    """Yaw (rad, from +x CCW) of quaternions (..., 4) in MuJoCo's (w, x, y, z) order."""
    w, x, y, z = (quat_wxyz[..., i] for i in range(4))
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_rotate_inverse(quat_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Express world vectors ``v`` (..., 3) in the body frame of ``quat_wxyz`` (..., 4): R^T v."""
    w = quat_wxyz[..., :1]
    u = -quat_wxyz[..., 1:4]  # conjugate
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def projected_gravity(quat_wxyz: np.ndarray) -> np.ndarray:
    """Unit gravity direction (0, 0, -1) expressed in the body frame, (..., 3)."""
    w, x, y, z = (quat_wxyz[..., i] for i in range(4))
    return -np.stack([2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)], axis=-1)


# ---- observation parts ----------------------------------------------------------------------------------------
def proprioception(
    qpos: np.ndarray, qvel: np.ndarray, last_action: np.ndarray, default_joint_pos: np.ndarray
) -> np.ndarray:
    """Proprioceptive block (N, 42) from ``qpos`` (N, 19), ``qvel`` (N, 18), ``last_action`` (N, 12) and the
    default standing joint angles ``default_joint_pos`` (12,) rad."""
    quat = qpos[:, 3:7]
    return np.concatenate(
        [
            qvel[:, 3:6] * ANG_VEL_SCALE,
            projected_gravity(quat),
            qpos[:, 7:19] - default_joint_pos,
            qvel[:, 6:18] * JOINT_VEL_SCALE,
            last_action,
        ],
        axis=1,
    )


def scan_points_world(base_xy: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) of the scandots, each (N, 132), for base positions (N, 2) m and yaws (N,) rad."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    px, py = SCAN_POINTS_BODY[None, :, 0], SCAN_POINTS_BODY[None, :, 1]
    return base_xy[:, :1] + c * px - s * py, base_xy[:, 1:2] + s * px + c * py


def scan_pool_cells(res: float) -> int:
    """Half-width r (cells) of the v2 scan's square: the smallest with (2r + 1) · ``res`` ≥ ``SCAN_SPACING_M`` (1 at
    0.05 m cells), so the squares of neighbouring scandots leave no cell between them on an axis-aligned walk."""
    return max(0, int(np.ceil((SCAN_SPACING_M / res - 1.0) / 2.0 - 1e-9)))


def scan_surface(terrain: TerrainMap) -> TerrainMap:
    """The map the v2 scan reads (cached on ``terrain``): each cell the highest cell within ``scan_pool_cells`` of
    it (the window cut at the border); the same grid, origin and resolution."""
    key = "scan_surface_v2"
    if key not in terrain.cache:
        # "nearest" repeats the edge cells, which leaves a max over the window cut at the border unchanged
        size = 2 * scan_pool_cells(terrain.resolution) + 1
        out = ndimage.maximum_filter(terrain.heights, size=size, mode="nearest")
        terrain.cache[key] = TerrainMap(out, terrain.resolution, terrain.origin, name=f"{terrain.name}_scan")
    return terrain.cache[key]


def height_scan(terrain: TerrainMap, base_pos: np.ndarray, yaw: np.ndarray, outside: float = 0.0,
                version: str = OBS_VERSION) -> np.ndarray:
    """Scandots (N, 132): ``clip(base_z − terrain_z − SCAN_Z_OFFSET_M, ±1)`` m; ``base_pos`` (N, 3) m, ``yaw`` (N,);
    ``version`` v1 reads the cell under each point, v2 the highest cell around it (``scan_surface``)."""
    if version not in OBS_VERSIONS:
        raise ValueError(f"unknown observation version {version!r} (known: {', '.join(OBS_VERSIONS)})")
    x, y = scan_points_world(base_pos[:, :2], yaw)
    src = scan_surface(terrain) if version == OBS_VERSION_POOLED else terrain
    h = src.height_at(x, y, outside=outside)
    return np.clip(base_pos[:, 2:3] - h - SCAN_Z_OFFSET_M, -SCAN_CLIP_M, SCAN_CLIP_M)


def goal_features(
    base_xy: np.ndarray, yaw: np.ndarray, next_xy: np.ndarray, after_xy: np.ndarray, target_heading: np.ndarray
) -> np.ndarray:
    """Goal block (N, 7): go-to direction (cos, sin), go-to distance (m, clipped), target heading (cos, sin) and
    subsequent-waypoint direction (cos, sin), all angles relative to the robot yaw (rad).

    ``base_xy`` (N, 2) m, ``yaw`` (N,) rad, ``next_xy``/``after_xy`` (N, 2) m, ``target_heading`` (N,) rad."""
    d = next_xy - base_xy
    bearing = np.arctan2(d[:, 1], d[:, 0]) - yaw
    dist = np.minimum(np.hypot(d[:, 0], d[:, 1]), MAX_GOAL_DIST_M)
    dh = target_heading - yaw
    d2 = after_xy - base_xy
    bearing2 = np.arctan2(d2[:, 1], d2[:, 0]) - yaw
    return np.stack(
        [np.cos(bearing), np.sin(bearing), dist, np.cos(dh), np.sin(dh), np.cos(bearing2), np.sin(bearing2)], axis=1
    )


def build_observation(
    qpos: np.ndarray,
    qvel: np.ndarray,
    last_action: np.ndarray,
    default_joint_pos: np.ndarray,
    terrain: TerrainMap,
    task: WaypointTask,
    version: str = OBS_VERSION,
) -> np.ndarray:
    """The full policy observation (N, OBS_DIM) float32 in layout ``version``. See the module docstring."""
    yaw = quat_yaw(qpos[:, 3:7])
    obs = np.concatenate(
        [
            proprioception(qpos, qvel, last_action, default_joint_pos),
            goal_features(qpos[:, :2], yaw, task.next_xy(), task.after_xy(), task.target_heading()),
            height_scan(terrain, qpos[:, :3], yaw, version=version),
        ],
        axis=1,
    )
    return obs.astype(np.float32)


# ---- the waypoint task ----------------------------------------------------------------------------------------
def waypoint_reached(
    base_xy: np.ndarray,
    yaw: np.ndarray,
    wp_xy: np.ndarray,
    target_heading: np.ndarray,
    require_heading: np.ndarray | bool,
    reach_radius_m: float = REACH_RADIUS_M,
    heading_tol_rad: float = HEADING_TOL_RAD,
) -> np.ndarray:
    """The task rule, (N,) bool: within ``reach_radius_m`` of ``wp_xy`` (N, 2) AND, where ``require_heading``
    (bool or (N,) bool), ``|wrap(yaw − target_heading)| ≤ heading_tol_rad``."""
    near = np.hypot(wp_xy[:, 0] - base_xy[:, 0], wp_xy[:, 1] - base_xy[:, 1]) <= reach_radius_m
    aligned = np.abs(wrap_angle(yaw - target_heading)) <= heading_tol_rad
    return near & (aligned | ~np.asarray(require_heading, dtype=bool))


@dataclass
class WaypointTask:
    """Batched waypoint sequences and progress through them.

    Attributes:
        waypoints: (N, K, 2) m, world (x, y); rows beyond ``count`` are padding (repeat the last waypoint).
        count: (N,) int, number of valid waypoints per robot (>= 1).
        start_xy: (N, 2) m, where each robot started; the "current waypoint" before the first one is reached.
        headings: (N, K) rad target headings at each waypoint. Default (None): the direction from the previous
            waypoint (or the start) to that waypoint, thesis eq. 3.2.
        require_heading: (N,) bool, whether reaching also needs |yaw − target| ≤ 5° (stage IV rule).
        index: (N,) int, index of the next waypoint to reach; ``index == count`` means finished.
    """

    waypoints: np.ndarray
    count: np.ndarray
    start_xy: np.ndarray
    headings: np.ndarray | None = None
    require_heading: np.ndarray | None = None
    index: np.ndarray | None = None
    reach_radius_m: float = REACH_RADIUS_M
    heading_tol_rad: float = HEADING_TOL_RAD

    def __post_init__(self) -> None:
        self.waypoints = np.asarray(self.waypoints, dtype=np.float64)
        n, k, _ = self.waypoints.shape
        self.count = np.asarray(self.count, dtype=np.int64).reshape(n)
        self.start_xy = np.asarray(self.start_xy, dtype=np.float64).reshape(n, 2)
        if self.headings is None:
            self.headings = self.path_headings(self.start_xy, self.waypoints)
        self.headings = np.asarray(self.headings, dtype=np.float64).reshape(n, k)
        if self.require_heading is None:
            self.require_heading = np.zeros(n, dtype=bool)
        self.require_heading = np.broadcast_to(np.asarray(self.require_heading, dtype=bool), (n,)).copy()
        if self.index is None:
            self.index = np.zeros(n, dtype=np.int64)
        self.index = np.asarray(self.index, dtype=np.int64).reshape(n)

    @staticmethod
    def path_headings(start_xy: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
        """(N, K) rad: direction from waypoint k-1 (the start for k = 0) to waypoint k (thesis eq. 3.2)."""
        prev = np.concatenate([start_xy[:, None, :], waypoints[:, :-1, :]], axis=1)
        d = waypoints - prev
        return np.arctan2(d[..., 1], d[..., 0])

    @property
    def num(self) -> int:
        """Number of robots N."""
        return int(self.waypoints.shape[0])

    @property
    def finished(self) -> np.ndarray:
        """(N,) bool: every waypoint reached."""
        return self.index >= self.count

    def _at(self, idx: np.ndarray) -> np.ndarray:
        i = np.clip(idx, 0, self.count - 1)
        return self.waypoints[np.arange(self.num), i]

    def next_xy(self) -> np.ndarray:
        """(N, 2) m: the next waypoint (the last one once finished)."""
        return self._at(self.index)

    def after_xy(self) -> np.ndarray:
        """(N, 2) m: the waypoint after the next (the next itself when it is the last)."""
        return self._at(self.index + 1)

    def target_heading(self) -> np.ndarray:
        """(N,) rad: target heading at the next waypoint."""
        i = np.clip(self.index, 0, self.count - 1)
        return self.headings[np.arange(self.num), i]

    def current_xy(self) -> np.ndarray:
        """(N, 2) m: the last reached waypoint (the start before the first)."""
        prev = self._at(self.index - 1)
        return np.where((self.index == 0)[:, None], self.start_xy, prev)

    def update(self, base_xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """Apply the task rule once; advance robots that reached their next waypoint. Returns (N,) bool reached."""
        reached = waypoint_reached(
            base_xy,
            yaw,
            self.next_xy(),
            self.target_heading(),
            self.require_heading,
            self.reach_radius_m,
            self.heading_tol_rad,
        )
        reached &= ~self.finished
        self.index = self.index + reached
        return reached

    def reset(
        self,
        mask: np.ndarray,
        waypoints: np.ndarray,
        count: np.ndarray,
        start_xy: np.ndarray,
        headings: np.ndarray | None = None,
    ) -> None:
        """Give the robots in ``mask`` (N,) bool new sequences: ``waypoints`` (M, K, 2), ``count`` (M,),
        ``start_xy`` (M, 2), M = mask.sum(); headings (M, K) rad where given and finite, else eq. 3.2."""
        self.waypoints[mask] = waypoints
        self.count[mask] = count
        self.start_xy[mask] = start_xy
        h = self.path_headings(np.asarray(start_xy, dtype=np.float64), np.asarray(waypoints, dtype=np.float64))
        if headings is not None:
            given = np.asarray(headings, dtype=np.float64)
            h = np.where(np.isfinite(given), given, h)
        self.headings[mask] = h
        self.index[mask] = 0

    @classmethod
    def single(
        cls,
        waypoints_xy: np.ndarray,
        start_xy: np.ndarray,
        headings: np.ndarray | None = None,
        require_heading: bool = True,
    ) -> WaypointTask:
        """A task for one robot (N = 1): ``waypoints_xy`` (K, 2), ``start_xy`` (2,), optional ``headings`` (K,)."""
        wp = np.asarray(waypoints_xy, dtype=np.float64).reshape(1, -1, 2)
        h = None if headings is None else np.asarray(headings, dtype=np.float64).reshape(1, -1)
        return cls(wp, np.array([wp.shape[1]]), np.asarray(start_xy, dtype=np.float64).reshape(1, 2), h,
                   np.array([require_heading]))
