"""In-memory stores of maps and plans (bounded; oldest user entries are evicted first). Thread-safe."""

from __future__ import annotations

import threading
import uuid
from collections import OrderedDict
from dataclasses import dataclass

from s3d_planner.api.schemas import Goal, MapDetail, MapSummary, PlanOut, Pose2D
from s3d_planner.core.sampling import free_mask, occupancy
from s3d_shared.capability import CapabilitySpec
from s3d_shared.maps import BUILTIN_TASKS, builtin_maps
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import footprint_extrema


def warm(terrain: TerrainMap, cap: CapabilitySpec) -> TerrainMap:
    """Compute every derived grid a plan reads (cached on the map), so that concurrent plans only read it."""
    terrain.padded()
    occupancy(terrain, cap)
    free_mask(terrain, cap)
    footprint_extrema(terrain)
    footprint_extrema(terrain, widened=True)
    return terrain


@dataclass(frozen=True)
class StoredMap:
    map_id: str
    terrain: TerrainMap
    builtin: bool

    def summary(self) -> MapSummary:
        t = self.terrain
        task = BUILTIN_TASKS.get(self.map_id) if self.builtin else None
        return MapSummary(
            map_id=self.map_id, name=t.name or self.map_id, builtin=self.builtin, resolution=t.resolution,
            origin=t.origin, shape=t.shape, extent=t.extent,
            z_range=(float(t.heights.min()), float(t.heights.max())), description=t.description,
            unknown_cells=t.unknown_cells,
            suggested_start=Pose2D(x=task[0][0], y=task[0][1], heading=task[0][2]) if task else None,
            suggested_goal=Goal(x=task[1][0], y=task[1][1]) if task else None,
        )

    def detail(self) -> MapDetail:
        """The summary with the height rows (row 0 = top), as ``GET /v1/maps/{map_id}`` answers."""
        return MapDetail(**self.summary().model_dump(), heights=self.terrain.to_json()["heights"])


class MapStore:
    def __init__(self, cap: CapabilitySpec, max_user_maps: int) -> None:
        self.cap = cap
        self.max_user = max_user_maps
        self._lock = threading.Lock()
        self._builtin = {k: StoredMap(k, warm(v, cap), True) for k, v in builtin_maps(cap).items()}
        self._user: OrderedDict[str, StoredMap] = OrderedDict()

    def add(self, terrain: TerrainMap) -> StoredMap:
        warm(terrain, self.cap)
        entry = StoredMap(f"map-{uuid.uuid4().hex[:12]}", terrain, False)
        with self._lock:
            self._user[entry.map_id] = entry
            while len(self._user) > self.max_user:
                self._user.popitem(last=False)
        return entry

    def get(self, map_id: str) -> StoredMap | None:
        with self._lock:
            return self._builtin.get(map_id) or self._user.get(map_id)

    def all(self) -> list[StoredMap]:
        with self._lock:
            return list(self._builtin.values()) + list(self._user.values())


class PlanStore:
    def __init__(self, max_plans: int) -> None:
        self.max = max_plans
        self._lock = threading.Lock()
        self._plans: OrderedDict[str, PlanOut] = OrderedDict()

    def add(self, plan: PlanOut) -> None:
        with self._lock:
            self._plans[plan.plan_id] = plan
            while len(self._plans) > self.max:
                self._plans.popitem(last=False)

    def get(self, plan_id: str) -> PlanOut | None:
        with self._lock:
            return self._plans.get(plan_id)
