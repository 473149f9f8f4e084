"""Sim service settings from environment variables with the ``S3D_`` prefix (pydantic-settings).  ``S3D_SIM_ROBOTS``
(robots in the process, ids ``{S3D_SIM_ROBOT_PREFIX}-{i}``, default ``go1-0``...), ``S3D_SIM_REALTIME`` (pace factor:
1 = real time, 0 = as fast as possible), ``S3D_SIM_POLICY`` (``default`` | ``stand`` | path to a policy ``.npz``),
``S3D_SIM_IDLE_STATE_HZ``, ``S3D_SIM_STATE_EVERY`` (publish every n-th control step while executing; 1 = 50 Hz),
``S3D_SIM_MAX_PAYLOAD_BYTES`` / ``S3D_SIM_MAX_JSON_DEPTH`` (plan message guards), ``S3D_SIM_RECORD_DIR`` (``record:
true`` executions write ``<execution_id>.rrd`` there), ``S3D_SIM_LOG_EDGES`` (a folder: every execution's edges become
cost data there, ``s3d_shared.edgelog``), and zenoh: ``S3D_ZENOH_MODE``, ``S3D_ZENOH_CONNECT``,
``S3D_ZENOH_LISTEN`` (comma-separated), ``S3D_ZENOH_MULTICAST``, ``S3D_ZENOH_OPEN_WAIT_S`` (keep retrying to connect
at start-up).
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from s3d_shared.capability import REPO_ROOT
from s3d_shared.zenoh_io import ZenohSettings


class SimSettings(BaseSettings):
    """Settings of ``sim serve``."""

    model_config = SettingsConfigDict(env_prefix="S3D_", extra="ignore")

    sim_robots: int = Field(1, ge=1, le=64)
    sim_robot_prefix: str = "go1"
    sim_realtime: float = Field(0.0, ge=0.0, le=100.0)
    sim_policy: str = "default"
    sim_idle_state_hz: float = Field(2.0, gt=0.0, le=50.0)
    sim_state_every: int = Field(1, ge=1, le=50)
    #: plan messages over this size or nesting are refused (error event) before any JSON parser sees them
    sim_max_payload_bytes: int = Field(32 * 1024 * 1024, ge=1024)
    sim_max_json_depth: int = Field(32, ge=4, le=1000)
    #: closed loop: how long a held robot waits for the planner's continuation plan (wall s)
    sim_replan_wait_s: float = Field(30.0, gt=0.0, le=600.0)
    #: where executions with ``record: true`` write ``<execution_id>.rrd`` (relative paths: to the repo root)
    sim_record_dir: str = "runs/recordings"
    #: when set, every execution's edges are written there as cost data (``s3d_shared.edgelog``; relative: repo root)
    sim_log_edges: str = ""
    zenoh_mode: str = "peer"
    zenoh_connect: str = ""
    zenoh_listen: str = ""
    zenoh_multicast: bool = False
    zenoh_open_wait_s: float = Field(30.0, ge=0.0, description="retry connecting this long at start-up")

    def record_dir(self) -> Path:
        """``sim_record_dir`` as an absolute path."""
        p = Path(self.sim_record_dir)
        return p if p.is_absolute() else REPO_ROOT / p

    def log_edges_dir(self) -> Path | None:
        """``sim_log_edges`` as an absolute path, None when unset (no logging)."""
        if not self.sim_log_edges:
            return None
        p = Path(self.sim_log_edges)
        return p if p.is_absolute() else REPO_ROOT / p

    def robot_ids(self) -> list[str]:
        """``["go1-0", "go1-1", ...]``."""
        return [f"{self.sim_robot_prefix}-{i}" for i in range(self.sim_robots)]

    def zenoh(self) -> ZenohSettings:
        """The zenoh session settings."""
        return ZenohSettings.from_env(
            {
                "S3D_ZENOH_MODE": self.zenoh_mode,
                "S3D_ZENOH_CONNECT": self.zenoh_connect,
                "S3D_ZENOH_LISTEN": self.zenoh_listen,
                "S3D_ZENOH_MULTICAST": "1" if self.zenoh_multicast else "0",
            }
        )
