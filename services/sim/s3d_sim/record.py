"""Rerun recordings of executions (``rerun-sdk``, pinned in requirements.lock: the .rrd format changes between
versions). Open one with ``rerun out.rrd`` (the viewer ships with the SDK: ``.venv/bin/rerun out.rrd``).

``RrdRecorder(path, terrain, waypoints)`` hooks the executor's ``on_step`` / ``on_event`` callbacks; ``finish(result)``
writes the totals and closes the file. Entities (world frame, m; timeline ``sim_time`` in s):

- ``world/terrain``            the map as a triangle mesh (static; cells averaged down to at most 160 × 160 vertices)
- ``world/plan``               the waypoints and the path through them, headings as arrows (static)
- ``world/robot/trunk``        trial 0's trunk position per control step (and ``world/robot`` its pose transform)
- ``world/robot/trajectory``   trial 0's trunk path so far
- ``world/robot/feet``         the four feet, green while touching the terrain, grey in the air
- ``edges/energy_j``, ``edges/time_s``   each edge's measured energy and time when it ends (scalars)
- ``events``                   the execution events as text log lines
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from s3d_shared.executor import ExecEvent, ExecutionResult, StepInfo
from s3d_shared.terrain import TerrainMap

MAX_MESH_SIDE = 160
_CONTACT = np.array([40, 200, 60], dtype=np.uint8)
_AIR = np.array([150, 150, 150], dtype=np.uint8)


def terrain_mesh(t: TerrainMap, max_side: int = MAX_MESH_SIDE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (V, 3) m, triangles (T, 3) int, vertex colours (V, 3) uint8) of the height grid, block-averaged to at
    most ``max_side`` vertices per side."""
    h = np.asarray(t.heights, dtype=np.float64)
    rows, cols = h.shape
    k = max(1, int(np.ceil(max(rows, cols) / max_side)))
    r2, c2 = rows // k, cols // k
    hh = h[: r2 * k, : c2 * k].reshape(r2, k, c2, k).mean(axis=(1, 3))
    res = t.resolution * k
    ox, oy = t.origin
    xs = ox + (np.arange(c2) + 0.5) * res
    ys = oy + rows * t.resolution - (np.arange(r2) + 0.5) * res  # row 0 is the top
    X, Y = np.meshgrid(xs, ys)
    verts = np.stack([X.ravel(), Y.ravel(), hh.ravel()], axis=1).astype(np.float32)
    idx = np.arange(r2 * c2).reshape(r2, c2)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    tris = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)]).astype(np.uint32)
    z = hh.ravel()
    u = np.clip((z - z.min()) / max(float(np.ptp(z)), 1e-6), 0.0, 1.0)
    cols_ = np.stack([60 + 160 * u, 110 + 90 * u, 170 - 120 * u], axis=1).astype(np.uint8)
    return verts, tris, cols_


class RrdRecorder:
    """Writes one execution (trial 0) to a .rrd file; see the module docstring for the entities."""

    def __init__(self, path: str | Path, terrain: TerrainMap, waypoints: np.ndarray, application_id: str = "s3d-owns",
                 recording_id: str | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self.rec.save(str(self.path))
        self._trail: list[np.ndarray] = []
        v, tri, col = terrain_mesh(terrain)
        self.rec.log("world/terrain", rr.Mesh3D(vertex_positions=v, triangle_indices=tri, vertex_colors=col),
                     static=True)
        wp = np.asarray(waypoints, dtype=np.float64)
        z = terrain.height_at(wp[:, 0], wp[:, 1]).astype(np.float64) + 0.05
        pts = np.stack([wp[:, 0], wp[:, 1], z], axis=1)
        self.rec.log("world/plan", rr.LineStrips3D([pts], colors=[[230, 60, 40]]), static=True)
        self.rec.log("world/plan/waypoints", rr.Points3D(pts, radii=0.05, colors=[[230, 60, 40]],
                                                         labels=[str(i) for i in range(len(pts))]), static=True)
        heads = 0.3 * np.stack([np.cos(wp[:, 2]), np.sin(wp[:, 2]), np.zeros(len(wp))], axis=1)
        self.rec.log("world/plan/headings", rr.Arrows3D(origins=pts, vectors=heads, colors=[[250, 170, 40]]),
                     static=True)

    def on_step(self, info: StepInfo) -> None:
        """Log trial 0's trunk, trail and feet at ``info.time_s``."""
        self.rec.set_time("sim_time", duration=float(info.time_s))
        q = info.qpos[0]
        self.rec.log("world/robot", rr.Transform3D(translation=q[:3], quaternion=rr.Quaternion(
            xyzw=[q[4], q[5], q[6], q[3]])))
        self.rec.log("world/robot/trunk", rr.Points3D([q[:3]], radii=0.06, colors=[[40, 90, 220]]))
        self._trail.append(np.array(q[:3], dtype=np.float32))
        if len(self._trail) % 5 == 1:  # the trail every 0.1 s of sim time keeps the file small
            self.rec.log("world/robot/trajectory", rr.LineStrips3D([np.array(self._trail)], colors=[[40, 90, 220]]))
        if info.foot_pos is not None:
            contact = info.foot_contact[0] if info.foot_contact is not None else np.zeros(4, bool)
            self.rec.log("world/robot/feet", rr.Points3D(info.foot_pos[0], radii=0.025,
                                                         colors=np.where(contact[:, None], _CONTACT, _AIR)))

    def on_event(self, ev: ExecEvent) -> None:
        """Log trial 0's events; an edge that ended logs its measured energy and time."""
        if ev.trial != 0:
            return
        self.rec.set_time("sim_time", duration=float(ev.time_s))
        text = f"{ev.kind}" + (f" waypoint {ev.waypoint}" if ev.waypoint is not None else "") + (
            f" ({ev.reason})" if ev.reason else "")
        if ev.edge is not None:
            e = ev.edge
            text += f"; edge {e.edge} {e.status}: {e.energy_j:.1f} J, {e.time_s:.2f} s"
            self.rec.log("edges/energy_j", rr.Scalars(e.energy_j))
            self.rec.log("edges/time_s", rr.Scalars(e.time_s))
        level = "INFO" if ev.kind in ("started", "waypoint_reached", "finished") else "WARN"
        self.rec.log("events", rr.TextLog(text, level=level))

    def finish(self, result: ExecutionResult | None = None) -> Path:
        """Log the outcome, flush and close; returns the file's path."""
        if self._trail:
            self.rec.log("world/robot/trajectory", rr.LineStrips3D([np.array(self._trail)], colors=[[40, 90, 220]]))
        if result is not None:
            tr = result.trials[0]
            self.rec.log("events", rr.TextLog(f"outcome {tr.status}: {tr.energy_j:.1f} J, {tr.time_s:.2f} s, "
                                              f"{result.n_success}/{result.n_trials} trials succeeded"))
        self.rec.flush()
        self.rec.disconnect()
        return self.path


def entity_summary(path: str | Path) -> dict[str, int]:
    """Rows per entity path of a .rrd file, read back with the SDK (``rerun.chunk.RrdReader``)."""
    from rerun.chunk import RrdReader

    out: dict[str, int] = {}
    for line in str(RrdReader(str(path)).store().summary()).splitlines():
        parts = line.split()
        if parts and parts[0].startswith("/") and len(parts) > 1 and parts[1].startswith("rows="):
            out[parts[0]] = out.get(parts[0], 0) + int(parts[1].split("=")[1])  # an entity may span chunks
    return out
