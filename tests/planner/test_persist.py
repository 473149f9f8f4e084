"""persist.py on a real SQLite file: lossless maps, the stores' evictions mirrored, retention by age and bytes,
in-progress executions interrupted, unreadable rows skipped."""

from __future__ import annotations

import numpy as np

from s3d_planner.api.schemas import ExecutionOut
from s3d_planner.persist import INTERRUPTED_MESSAGE, Persistence
from s3d_planner.store import MapStore
from s3d_shared.capability import PROVISIONAL
from s3d_shared.terrain import TerrainMap


def _terrain(seed: int = 0, n: int = 40) -> TerrainMap:
    h = np.random.default_rng(seed).uniform(-0.2, 0.2, (n, n)).astype(np.float32)
    h[3, 4] = np.nan
    return TerrainMap(h, 0.05, (1.25, -3.0), f"t{seed}", "a description")


def _exec(eid: str, status: str, created_at: float) -> ExecutionOut:
    return ExecutionOut(execution_id=eid, plan_id="plan-x", robot_id="go1-0", status=status, created_at=created_at,
                        updated_at=created_at, predicted_totals={"energy_j": 1.0})


def test_off_means_in_memory():
    for v in (None, "", "off", "OFF", ":memory:"):
        assert not Persistence.open(v).durable


def test_maps_round_trip_losslessly_and_evictions_are_mirrored(tmp_path):
    p = Persistence.open(str(tmp_path))
    store = MapStore(PROVISIONAL, 2, p)
    ids = [store.add(_terrain(i)).map_id for i in range(3)]
    assert p.counts()["maps"] == 2  # the first one was evicted from memory and from the file
    p.close()
    q = Persistence.open(str(tmp_path))
    restored = MapStore(PROVISIONAL, 2, q)
    assert [m.map_id for m in restored.all() if not m.builtin] == ids[1:]
    a, b = _terrain(2), restored.get(ids[2]).terrain
    assert np.array_equal(a.heights, b.heights) and np.array_equal(a.unknown, b.unknown)
    assert (a.resolution, a.origin, a.name, a.description) == (b.resolution, b.origin, b.name, b.description)
    assert restored.get(ids[2]).detail() == store.get(ids[2]).detail()


def test_inline_maps_come_back_to_the_inline_pool(tmp_path):
    p = Persistence.open(str(tmp_path))
    inline = MapStore(PROVISIONAL, 2, p).add(_terrain(5), inline=True).map_id
    restored = MapStore(PROVISIONAL, 2, Persistence.open(str(tmp_path)))
    assert restored.get(inline).inline and inline not in [m.map_id for m in restored.all()]


def test_in_progress_executions_are_interrupted(tmp_path):
    p = Persistence.open(str(tmp_path))
    for eid, status in (("e-run", "running"), ("e-pend", "pending"), ("e-ok", "succeeded")):
        rec = _exec(eid, status, 100.0)
        p.put_execution(eid, status, rec.model_dump_json(), rec.created_at)
    assert sorted(p.interrupt_running(now=200.0)) == ["e-pend", "e-run"]
    got = {r.execution_id: r for r in p.load_models("executions", ExecutionOut, 10)}
    assert (got["e-run"].status, got["e-run"].outcome, got["e-run"].message) == ("error", "interrupted",
                                                                                  INTERRUPTED_MESSAGE)
    assert got["e-run"].updated_at == 200.0 and got["e-ok"].status == "succeeded"
    assert p.interrupt_running() == []


def test_retention_by_age_then_bytes_and_unreadable_rows(tmp_path):
    p = Persistence(tmp_path / "db.sqlite3", max_bytes=10_000, max_age_s=1000.0)
    for i in range(5):
        rec = _exec(f"e{i}", "succeeded", 10_000.0 + i)
        p.put_execution(rec.execution_id, rec.status, rec.model_dump_json(), rec.created_at)
    p.put_execution("old", "succeeded", _exec("old", "succeeded", 1.0).model_dump_json(), 1.0)
    p.put_execution("junk", "succeeded", '{"not": "an execution"}', 10_010.0)
    p.put_map("map-big", _terrain(0, 60), created_at=9_999.0)  # ~14 KB of heights: over the byte budget
    assert p.prune(now=10_500.0) == 2  # "old" by age, then the map (the oldest) by bytes
    assert p.counts() == {"maps": 0, "plans": 0, "executions": 6}
    assert [r.execution_id for r in p.load_models("executions", ExecutionOut, 10)] == [f"e{i}" for i in range(5)]
    # the newest 3 rows are e3, e4 and the unreadable one, which is skipped
    assert [r.execution_id for r in p.load_models("executions", ExecutionOut, 3)] == ["e3", "e4"]
