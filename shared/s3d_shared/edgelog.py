"""Executed plans as cost data (issue 15's data flywheel): every edge of an execution becomes one labelled sample.

``EdgeLogger`` rides on ``executor.execute_plan``'s callbacks and, once the execution ends, writes one shard in the
cost-dataset format (schema ``s3d.costdata/1``, ``s3d_trainer.costs.collect``) under ``<root>/<world>/``:
``shard_L<layout>_<id>.npz``, plus ``layout_<layout>.npz`` (the map) and ``meta.json``. Sample e is edge
e → e+1 of the plan: the local patch at waypoint e along its heading ψ_e (the heading the robot must arrive
with), the edge features (Δd, δ = heading(e → e+1) − ψ_e), the obstacle features of the segment, and per trial its
status, energy and time on that edge, plus the arrival state at waypoint e (yaw − ψ_e and ground speed when it was
reached; NaN where it never was, or where the trial started on it). ``reset`` is waypoint e−1 (waypoint 0 for
edge 0). The layout id is a hash of the map, so a predictor split by layout keeps each map on one side. Rules are
the executor config's (the rulebook preset the caller used); ``meta.json`` records the first run's.

The sim service logs every execution when ``S3D_SIM_LOG_EDGES`` names a folder; ``bench/calibration.py
--log-edges DIR`` logs its executions; ``python -m s3d_trainer predictors --datasets models/datasets/costs DIR``
trains on the union.
"""

from __future__ import annotations

import hashlib
import json
import uuid
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from s3d_shared.costs.base import edge_features
from s3d_shared.executor import ExecConfig, ExecEvent, ExecutionResult, StepInfo
from s3d_shared.geometry import wrap_angle
from s3d_shared.observation import quat_yaw
from s3d_shared.patch import extract_patches
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import segment_features

SCHEMA = "s3d.costdata/1"
#: the collect shard's trial outcome codes (``s3d_trainer.costs.collect.STATUS_CODES``)
STATUS_CODES = {"reached": 0, "fell": 1, "timeout": 2, "not_started": 3, "cancelled": 4}


def layout_id(terrain: TerrainMap) -> int:
    """A stable int16 id of a map (its heights, resolution and origin)."""
    h = hashlib.sha1(np.ascontiguousarray(terrain.heights, np.float64).tobytes())
    h.update(repr((terrain.resolution, tuple(terrain.origin))).encode())
    return int.from_bytes(h.digest()[:4], "little") % 32000


def path_inputs(terrain: TerrainMap, waypoints: np.ndarray, gap_depth_m: float) -> dict[str, np.ndarray]:
    """Model inputs of a plan's edges: patches (E, ROWS, COLS) at waypoint e along ψ_e, features (E, 4) and
    obstacle features (E, 4) of e → e+1."""
    w = np.asarray(waypoints, np.float64)
    a, b = w[:-1], w[1:]
    d = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    delta = wrap_angle(np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0]) - a[:, 2])
    return {"patch": extract_patches(terrain, a[:, 0], a[:, 1], a[:, 2]),
            "features": edge_features(d, delta),
            "obstacles": segment_features(terrain, a[:, 0], a[:, 1], b[:, 0], b[:, 1],
                                          gap_depth_m).as_array().astype(np.float32)}


class EdgeLogger:
    """Collects arrival states through ``on_event`` / ``on_step`` and writes the shard in ``finish``."""

    def __init__(self, root: str | Path, terrain: TerrainMap, waypoints: Any, config: ExecConfig,
                 world: str = "executions", policy: str = "", source: str = "", gap_depth_m: float | None = None,
                 name: str | None = None) -> None:
        from s3d_shared.executor import waypoints_array

        self.dir = Path(root) / world
        self.world, self.terrain, self.config = world, terrain, config
        self.wp = waypoints_array(waypoints)
        self.policy, self.source = policy, source
        if gap_depth_m is None:
            from s3d_shared.capability import load_capability

            gap_depth_m = load_capability().gap_depth_m
        self.gap_depth_m = float(gap_depth_m)
        self.name = "".join(c for c in (name or uuid.uuid4().hex[:12]) if c.isalnum() or c in "-_")[:64]
        k, m = config.trials, len(self.wp)
        self.yaw_err = np.full((k, m), np.nan)
        self.speed = np.full((k, m), np.nan)
        self._pending: list[tuple[int, int]] = []

    def on_event(self, ev: ExecEvent) -> None:
        if ev.kind == "waypoint_reached" and ev.waypoint is not None:
            self._pending.append((ev.trial, int(ev.waypoint)))

    def on_step(self, info: StepInfo) -> None:
        if not self._pending:
            return
        yaw = quat_yaw(info.qpos[:, 3:7])
        for i, j in self._pending:
            self.yaw_err[i, j] = float(wrap_angle(yaw[i] - self.wp[j, 2]))
            self.speed[i, j] = float(np.hypot(info.qvel[i, 0], info.qvel[i, 1]))
        self._pending.clear()

    def columns(self, res: ExecutionResult) -> dict[str, np.ndarray]:
        """The shard's columns (``s3d_trainer.costs.collect.COLUMNS`` plus ``edge`` and
        ``trial_arrival_speed_mps``)."""
        wp, n = self.wp, len(self.wp) - 1
        st = np.array([[STATUS_CODES.get(tr.edges[e].status, 4) for e in range(n)] for tr in res.trials], np.int8).T
        e = np.array([[tr.edges[i].energy_j for i in range(n)] for tr in res.trials], np.float64).T
        es = np.array([[tr.edges[i].energy_signed_j for i in range(n)] for tr in res.trials], np.float64).T
        t = np.array([[tr.edges[i].time_s for i in range(n)] for tr in res.trials], np.float64).T
        ok, att = st == STATUS_CODES["reached"], (st != STATUS_CODES["not_started"]) & (st != STATUS_CODES["cancelled"])
        n_ok, n_att = ok.sum(axis=1), att.sum(axis=1)

        def mean(v: np.ndarray) -> np.ndarray:
            return np.where(n_ok > 0, np.where(ok, v, 0).sum(axis=1) / np.maximum(n_ok, 1), np.nan)

        def std(v: np.ndarray) -> np.ndarray:
            mu = mean(v)
            return np.where(n_ok > 0, np.sqrt(np.where(ok, (v - mu[:, None]) ** 2, 0).sum(axis=1)
                                              / np.maximum(n_ok, 1)), np.nan)

        inp = path_inputs(self.terrain, wp, self.gap_depth_m)
        reset = np.concatenate([wp[:1, :2], wp[:-2, :2]]) if n > 1 else wp[:1, :2]
        with np.errstate(invalid="ignore", divide="ignore"):
            rate = np.where(n_att > 0, n_ok / np.maximum(n_att, 1), np.nan)
        return {
            "layout": np.full(n, layout_id(self.terrain), np.int16), "task": np.arange(n, dtype=np.int32),
            "edge": np.arange(n, dtype=np.int32), "arena": np.zeros(n, np.int16),
            "size_m": inp["obstacles"].max(axis=1).astype(np.float32),
            "cross": inp["obstacles"].max(axis=1) > 1e-6, "reset": reset.astype(np.float32),
            "start": wp[:-1].astype(np.float32), "goal": wp[1:, :2].astype(np.float32), **inp,
            "n_trials": np.full(n, len(res.trials), np.int16), "n_attempts": n_att.astype(np.int16),
            "n_success": n_ok.astype(np.int16), "success_rate": rate.astype(np.float32),
            "energy_j": mean(e).astype(np.float32), "energy_j_std": std(e).astype(np.float32),
            "energy_signed_j": mean(es).astype(np.float32), "time_s": mean(t).astype(np.float32),
            "time_s_std": std(t).astype(np.float32), "trial_energy_j": e.astype(np.float32),
            "trial_energy_signed_j": es.astype(np.float32), "trial_time_s": t.astype(np.float32),
            "trial_status": st, "trial_yaw_err_rad": self.yaw_err[:, :-1].T.astype(np.float32),
            "trial_arrival_speed_mps": self.speed[:, :-1].T.astype(np.float32),
        }

    def finish(self, res: ExecutionResult) -> Path | None:
        """Write the shard (atomically); None for a cancelled execution (its labels are not outcomes)."""
        if res.cancelled:
            return None
        cols = self.columns(res)
        self.dir.mkdir(parents=True, exist_ok=True)
        lay = int(cols["layout"][0])
        tm = self.dir / f"layout_{lay}.npz"
        if not tm.is_file():
            _atomic_npz(tm, heights=self.terrain.heights, resolution=np.float64(self.terrain.resolution),
                        origin=np.asarray(self.terrain.origin, np.float64))
        meta = self.dir / "meta.json"
        if not meta.is_file():
            meta.write_text(json.dumps({"schema": SCHEMA, "world": self.world, "policy": self.policy,
                                        "source": self.source or "executions logged by s3d_shared.edgelog",
                                        "rules": asdict(self.config), "gap_depth_m": self.gap_depth_m,
                                        "columns_extra": {"edge": "(N,) int: edge index in the plan",
                                                          "trial_arrival_speed_mps": "(N, K) m/s at the edge's "
                                                          "start waypoint"}}, indent=1, default=str))
        path = self.dir / f"shard_L{lay}_{self.name}.npz"
        _atomic_npz(path, **cols)
        return path


def _atomic_npz(path: Path, **arrays: Any) -> None:
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)
