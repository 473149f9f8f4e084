"""Headless rendering of executions: a PNG overview (map, waypoints, the robots' traces) or an MP4 that follows
robot 0. Needs an OpenGL backend: set ``MUJOCO_GL=egl`` (Debian: libegl1 + libgl1-mesa-dri) or ``osmesa``
(libosmesa6) BEFORE mujoco is imported (the CLI does this). MP4 needs an ffmpeg binary: ``imageio-ffmpeg``'s
bundled one, or ``ffmpeg`` on PATH.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import mujoco
import numpy as np

from s3d_shared.executor import StepInfo
from s3d_shared.scene import Scene

WAYPOINT_RGBA = np.array([0.1, 0.4, 1.0, 0.9], dtype=np.float32)
START_RGBA = np.array([1.0, 0.55, 0.0, 0.9], dtype=np.float32)
TRACE_RGBA = np.array([0.9, 0.1, 0.1, 0.8], dtype=np.float32)


def ffmpeg_exe() -> str | None:
    """Path of an ffmpeg binary, or None."""
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        return shutil.which("ffmpeg")


class Recorder:
    """Collects frames while the executor runs (pass ``recorder.on_step`` as the executor's ``on_step``).

    ``path`` ending in ``.png``: one overview image of the map at the end; ``.mp4``: a video at ``fps`` following
    robot 0. Waypoints are drawn as blue markers (start orange) with a heading tick; traces as red dots.
    """

    def __init__(self, scene: Scene, waypoints: np.ndarray, path: str | Path, width: int = 960, height: int = 640,
                 fps: int = 25) -> None:
        self.scene, self.path = scene, Path(path)
        if self.path.suffix.lower() not in (".png", ".mp4"):
            raise ValueError("render path must end in .png or .mp4")
        self.video = self.path.suffix.lower() == ".mp4"
        if self.video and ffmpeg_exe() is None:
            raise RuntimeError("MP4 needs ffmpeg: pip install imageio-ffmpeg, or apt-get install ffmpeg")
        self.wp = np.asarray(waypoints, dtype=np.float64)
        self.d = scene.make_data()
        self.renderer = mujoco.Renderer(scene.model, height, width)
        self.every = max(1, round(1.0 / (fps * 0.02)))
        self.fps = fps
        self.frames: list[np.ndarray] = []
        self.trace: list[np.ndarray] = []
        self._n = 0
        self._yaw: float | None = None
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.opt = mujoco.MjvOption()
        self.opt.geomgroup[3] = 0  # hide collision-only geoms
        self.opt.geomgroup[4] = 0

    def on_step(self, s: StepInfo) -> None:
        """Executor callback: copy the robots' state; grab a frame every ``1/fps`` s (video)."""
        self._n += 1
        self.d.qpos[self.scene.qpos_idx] = s.qpos
        if self._n % 5 == 0:
            self.trace.append(s.qpos[:, :3].copy())
        if self.video and self._n % self.every == 0:
            self.frames.append(self._frame(follow=True))

    def _markers(self) -> None:
        scn = self.renderer.scene
        ground = self.scene.terrain.height_at(self.wp[:, 0], self.wp[:, 1])
        for i, (x, y, h) in enumerate(self.wp):
            if scn.ngeom + 2 >= scn.maxgeom:
                return
            z = float(ground[i]) + 0.05
            rgba = START_RGBA if i == 0 else WAYPOINT_RGBA
            mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.08, 0, 0]),
                                np.array([x, y, z]), np.eye(3).ravel(), rgba)
            scn.ngeom += 1
            tip = np.array([x + 0.35 * np.cos(h), y + 0.35 * np.sin(h), z])
            mujoco.mjv_connector(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_CAPSULE, 0.02, np.array([x, y, z]), tip)
            scn.geoms[scn.ngeom].rgba[:] = rgba
            scn.ngeom += 1
        for pts in self.trace[::2]:
            for p in pts:
                if scn.ngeom >= scn.maxgeom:
                    return
                mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.025, 0, 0]),
                                    p.astype(np.float64), np.eye(3).ravel(), TRACE_RGBA)
                scn.ngeom += 1

    def _frame(self, follow: bool) -> np.ndarray:
        mujoco.mj_forward(self.scene.model, self.d)
        if follow:  # behind robot 0 and a little to its left, yaw smoothed
            q = self.d.qpos[self.scene.qpos_idx[0]]
            yaw = float(np.arctan2(2 * (q[3] * q[6] + q[4] * q[5]), 1 - 2 * (q[5] ** 2 + q[6] ** 2)))
            if self._yaw is None:
                self._yaw = yaw
            self._yaw += 0.1 * float(np.angle(np.exp(1j * (yaw - self._yaw))))
            self.cam.lookat[:] = q[:3]
            self.cam.distance, self.cam.elevation = 2.8, -22.0
            self.cam.azimuth = float(np.degrees(self._yaw)) + 35.0
        else:
            x0, x1, y0, y1 = self.scene.terrain.extent
            self.cam.lookat[:] = [(x0 + x1) / 2, y0 + 0.42 * (y1 - y0), 0.0]
            self.cam.distance = 0.85 * max(x1 - x0, y1 - y0) + 1.0
            self.cam.elevation, self.cam.azimuth = -65.0, 90.0  # looking north: +x right, +y up
        self.renderer.update_scene(self.d, self.cam, self.opt)
        self._markers()
        return self.renderer.render().copy()

    def finish(self) -> Path:
        """Write the PNG / MP4; returns its path."""
        from PIL import Image

        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not self.video:
            Image.fromarray(self._frame(follow=False)).save(self.path)
        else:
            if not self.frames:
                self.frames.append(self._frame(follow=True))
            h, w, _ = self.frames[0].shape
            cmd = [ffmpeg_exe(), "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
                   "-r", str(self.fps), "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", str(self.path)]
            subprocess.run(cmd, input=b"".join(f.tobytes() for f in self.frames), check=True)
        self.renderer.close()
        return self.path
