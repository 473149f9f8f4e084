"""The planner's durable state: user maps, plans and execution records in one SQLite file (stdlib ``sqlite3``).

The in-memory stores (``store.py``, ``executions.py``) stay the source every request reads; this module is their
write-through mirror, so that what answered 200 answers 200 with the same content after a restart:
- ``put_map`` / ``put_plan`` / ``put_execution`` when an entry is added or changes, ``delete_*`` when a store
  evicts it; the file therefore never holds more than the stores' own bounds (``S3D_MAX_USER_MAPS``,
  ``S3D_MAX_PLANS``, ``S3D_MAX_EXECUTIONS`` and any further bound a store applies).
- ``load_*`` at start-up, oldest first, after the retention pass (``prune``): rows older than
  ``max_age_s`` go, then the oldest rows (of any kind) until the payloads fit in ``max_bytes``.
- ``interrupt_running`` at start-up: an execution that was pending or running when the planner stopped can no
  longer be followed (its events went to the old process), so it becomes ``error`` / outcome ``interrupted``.

Maps are stored losslessly (heights float32 and the unknown mask as ``.npy`` bytes, read back with
``allow_pickle=False``), plans and executions as their JSON resources. Nothing is ever unpickled.
``Persistence.open(data_dir)``: ``None``, ``""``, ``off`` or ``:memory:`` → no file (an in-memory database, the test
default). Thread-safe (one connection, one lock; WAL journal).
"""

from __future__ import annotations

import io
import json
import logging
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from pydantic import BaseModel

from s3d_shared.terrain import TerrainMap

log = logging.getLogger("s3d.planner.persist")
M = TypeVar("M", bound=BaseModel)
FILE_NAME = "planner.sqlite3"
OFF = frozenset({"", "off", "none", ":memory:"})
KINDS = ("maps", "plans", "executions")
_SCHEMA = """
CREATE TABLE IF NOT EXISTS maps (id TEXT PRIMARY KEY, created_at REAL NOT NULL, bytes INTEGER NOT NULL,
    meta TEXT NOT NULL, heights BLOB NOT NULL, unknown BLOB);
CREATE TABLE IF NOT EXISTS plans (id TEXT PRIMARY KEY, created_at REAL NOT NULL, bytes INTEGER NOT NULL,
    body TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS executions (id TEXT PRIMARY KEY, created_at REAL NOT NULL, bytes INTEGER NOT NULL,
    status TEXT NOT NULL, body TEXT NOT NULL);
"""
INTERRUPTED_MESSAGE = "the planner stopped while this execution was in progress; its result was not received"


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def _from_npy(b: bytes) -> np.ndarray:
    return np.load(io.BytesIO(b), allow_pickle=False)


class Persistence:
    """See the module docstring. ``path``: the SQLite file, or None for an in-memory database."""

    def __init__(self, path: Path | None, max_bytes: int = 2 * 1024**3, max_age_s: float | None = None) -> None:
        self.path = path
        self.max_bytes, self.max_age_s = max_bytes, max_age_s
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(str(path) if path is not None else ":memory:", check_same_thread=False,
                                   isolation_level=None)
        if path is not None:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(_SCHEMA)

    @classmethod
    def open(cls, data_dir: str | None, max_bytes: int = 2 * 1024**3, max_age_s: float | None = None) -> Persistence:
        off = data_dir is None or data_dir.strip().lower() in OFF
        return cls(None if off else Path(data_dir).expanduser() / FILE_NAME, max_bytes, max_age_s)

    @property
    def durable(self) -> bool:
        return self.path is not None

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _run(self, sql: str, args: tuple = ()) -> list[tuple]:
        with self._lock:
            try:
                return self._db.execute(sql, args).fetchall()
            except sqlite3.Error:  # a full disk or a broken file must not fail the request that wrote
                log.exception("persistence: %s failed", sql.split("(")[0].strip())
                return []

    # ---- writes ----
    def put_map(self, map_id: str, terrain: TerrainMap, created_at: float | None = None, inline: bool = False) -> None:
        meta = json.dumps({"resolution": terrain.resolution, "origin": list(terrain.origin), "name": terrain.name,
                           "description": terrain.description, "inline": inline})
        heights = _npy(terrain.heights)
        unknown = _npy(terrain.unknown) if terrain.unknown is not None else None
        size = len(meta) + len(heights) + len(unknown or b"")
        self._run("INSERT OR REPLACE INTO maps VALUES (?, ?, ?, ?, ?, ?)",
                  (map_id, time.time() if created_at is None else created_at, size, meta, heights, unknown))

    def put_plan(self, plan_id: str, body: str, created_at: float) -> None:
        self._run("INSERT OR REPLACE INTO plans VALUES (?, ?, ?, ?)", (plan_id, created_at, len(body), body))

    def put_execution(self, execution_id: str, status: str, body: str, created_at: float) -> None:
        self._run("INSERT OR REPLACE INTO executions VALUES (?, ?, ?, ?, ?)",
                  (execution_id, created_at, len(body), status, body))

    def delete(self, kind: str, key: str) -> None:
        assert kind in KINDS
        self._run(f"DELETE FROM {kind} WHERE id = ?", (key,))

    # ---- start-up ----
    def prune(self, now: float | None = None) -> int:
        """Apply retention: rows older than ``max_age_s``, then the oldest rows until the payloads fit in
        ``max_bytes``. Returns how many rows went."""
        now = time.time() if now is None else now
        gone = 0
        if self.max_age_s is not None:
            for kind in KINDS:
                gone += len(self._run(f"DELETE FROM {kind} WHERE created_at < ? RETURNING id",
                                      (now - self.max_age_s,)))
        rows = sorted((r for kind in KINDS for r in self._run(f"SELECT created_at, bytes, '{kind}', id FROM {kind}")),
                      reverse=True)
        total = 0
        for _, size, kind, key in rows:  # newest first: keep while they fit
            total += size
            if total > self.max_bytes:
                self.delete(kind, key)
                gone += 1
        if gone:
            log.info("persistence: retention removed %d rows", gone)
        return gone

    def interrupt_running(self, now: float | None = None) -> list[str]:
        """Mark every pending or running execution ``error`` / ``interrupted``; returns their ids."""
        now = time.time() if now is None else now
        done = []
        for key, created_at, body in self._run(
                "SELECT id, created_at, body FROM executions WHERE status IN ('pending', 'running')"):
            rec = json.loads(body)
            rec.update(status="error", outcome="interrupted", message=INTERRUPTED_MESSAGE, updated_at=now)
            self.put_execution(key, "error", json.dumps(rec), created_at)
            done.append(key)
        if done:
            log.warning("persistence: %d executions were in progress when the planner stopped: now interrupted",
                        len(done))
        return done

    def load_maps(self, limit: int = -1) -> list[tuple[str, float, TerrainMap, bool]]:
        """The newest ``limit`` (-1: all) user maps, oldest first: (map_id, created_at, terrain, inline)."""
        out = []
        rows = self._run("SELECT id, created_at, meta, heights, unknown FROM maps ORDER BY created_at DESC LIMIT ?",
                         (limit,))
        for key, created_at, meta, heights, unknown in reversed(rows):
            m: dict[str, Any] = json.loads(meta)
            try:
                t = TerrainMap(_from_npy(heights), m["resolution"], tuple(m["origin"]), m["name"], m["description"],
                               unknown=_from_npy(unknown) if unknown is not None else None)
            except Exception:  # a row this version cannot read is skipped, not fatal
                log.exception("persistence: map %s could not be restored", key)
                continue
            out.append((key, created_at, t, bool(m.get("inline", False))))
        return out

    def load_models(self, kind: str, model: type[M], limit: int) -> list[M]:
        """The newest ``limit`` rows of ``plans`` or ``executions`` as ``model``s, oldest first (a row this version
        cannot read is logged and skipped, never fatal)."""
        assert kind in ("plans", "executions")
        out = []
        for key, body in reversed(self._run(f"SELECT id, body FROM {kind} ORDER BY created_at DESC LIMIT ?",
                                            (limit,))):
            try:
                out.append(model.model_validate_json(body))
            except ValueError:
                log.exception("persistence: %s %s could not be restored", kind, key)
        return out

    def counts(self) -> dict[str, int]:
        return {kind: self._run(f"SELECT COUNT(*) FROM {kind}")[0][0] for kind in KINDS}
