"""In-memory stores of maps and plans (bounded; oldest user entries are evicted first). Thread-safe. With a
``Persistence`` they restore what it holds at start-up and mirror every add and eviction into it.

User maps are bounded by their total cells (``max_user_cells``) as well as their count; maps sent inline with a
plan request live in a pool of their own (``max_inline_cells``), so they never evict registered maps. Each
stored map carries its planning caches (``core.cache.MapCache``); their sum over all maps is kept under
``max_cache_bytes`` by clearing the least recently planned maps' caches."""

from __future__ import annotations

import threading
import time
import uuid
from collections import OrderedDict
from dataclasses import dataclass, field

from s3d_planner.api.schemas import Goal, MapDetail, MapSummary, PlanOut, Pose2D
from s3d_planner.core.cache import DEFAULT_MAX_BYTES, MapCache
from s3d_planner.core.sampling import free_mask, occupancy
from s3d_planner.persist import Persistence
from s3d_shared.capability import CapabilitySpec
from s3d_shared.maps import BUILTIN_TASKS, builtin_maps
from s3d_shared.terrain import MapError, TerrainMap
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
    cache: MapCache = field(default_factory=MapCache, compare=False)
    inline: bool = False

    @property
    def cells(self) -> int:
        return int(self.terrain.heights.size)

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
            cells=self.cells, inline=self.inline, cache=self.cache.report(),
        )

    def detail(self) -> MapDetail:
        """The summary with the height rows (row 0 = top), as ``GET /v1/maps/{map_id}`` answers."""
        return MapDetail(**self.summary().model_dump(), heights=self.terrain.to_json()["heights"])


class MapStore:
    def __init__(self, cap: CapabilitySpec, max_user_maps: int, persist: Persistence | None = None,
                 max_user_cells: int = 50_000_000, max_inline_cells: int = 8_000_000,
                 max_cache_bytes: int = 4 * DEFAULT_MAX_BYTES, map_cache_bytes: int = DEFAULT_MAX_BYTES) -> None:
        self.cap = cap
        self.max_user = max_user_maps
        self.max_cells = {False: max_user_cells, True: max_inline_cells}
        self.max_cache_bytes, self.map_cache_bytes = max_cache_bytes, map_cache_bytes
        self.persist = persist  # write-through mirror (persist.py); the maps it holds are restored here
        self._lock = threading.Lock()
        self._builtin = {k: StoredMap(k, warm(v, cap), True) for k, v in builtin_maps(cap).items()}
        self._user: OrderedDict[str, StoredMap] = OrderedDict()
        self._inline: OrderedDict[str, StoredMap] = OrderedDict()
        self._used: dict[str, float] = {}  # map id → when it was last planned on (cache trimming)
        if persist is not None:
            self._restore(persist)

    def _restore(self, persist: Persistence) -> None:
        """Put back the maps ``persist`` holds, each in its pool, then trim the pools to their bounds (what is
        evicted leaves the file too)."""
        for map_id, _, terrain, inline in persist.load_maps():
            pool = self._inline if inline else self._user
            pool[map_id] = StoredMap(map_id, warm(terrain, self.cap), False, MapCache(self.map_cache_bytes), inline)
        for inline, pool in ((False, self._user), (True, self._inline)):
            for map_id in self._trim(pool, inline):
                persist.delete("maps", map_id)

    def _trim(self, pool: OrderedDict[str, StoredMap], inline: bool) -> list[str]:
        """Evict the oldest maps of ``pool`` until it fits its bounds (caller holds the lock or owns the store);
        returns their ids."""
        evicted = []
        cells = sum(m.cells for m in pool.values())
        while len(pool) > 1 and (cells > self.max_cells[inline] or (not inline and len(pool) > self.max_user)):
            old = pool.popitem(last=False)[1]
            cells -= old.cells
            self._used.pop(old.map_id, None)
            evicted.append(old.map_id)
        return evicted

    def add(self, terrain: TerrainMap, inline: bool = False) -> StoredMap:
        """Store a map (``inline``: in the inline pool); the oldest maps of the same pool are evicted until the
        pool fits its count (registered maps) and cell bounds. A map larger than its pool's cell bound alone is
        refused (``MapError`` ``map_too_large``)."""
        if terrain.heights.size > self.max_cells[inline]:
            raise MapError(f"the map has {terrain.heights.size} cells; the planner keeps at most "
                           f"{self.max_cells[inline]} cells of {'inline' if inline else 'registered'} maps",
                           "map_too_large")
        warm(terrain, self.cap)
        entry = StoredMap(f"map-{uuid.uuid4().hex[:12]}", terrain, False, MapCache(self.map_cache_bytes), inline)
        pool = self._inline if inline else self._user
        with self._lock:
            pool[entry.map_id] = entry
            evicted = self._trim(pool, inline)
        if self.persist is not None:
            self.persist.put_map(entry.map_id, terrain, inline=inline)
            for map_id in evicted:
                self.persist.delete("maps", map_id)
        return entry

    def get(self, map_id: str) -> StoredMap | None:
        with self._lock:
            return self._builtin.get(map_id) or self._user.get(map_id) or self._inline.get(map_id)

    def all(self) -> list[StoredMap]:
        """Built-in and registered maps (not the inline pool)."""
        with self._lock:
            return list(self._builtin.values()) + list(self._user.values())

    def cells(self) -> dict[str, int]:
        with self._lock:
            return {"registered": sum(m.cells for m in self._user.values()),
                    "inline": sum(m.cells for m in self._inline.values())}

    def planned_on(self, entry: StoredMap) -> None:
        """Note a plan on ``entry``; then clear the caches of the least recently planned maps until the caches
        of all maps fit ``max_cache_bytes`` (never ``entry``'s own)."""
        with self._lock:
            self._used[entry.map_id] = time.monotonic()
            maps = {m.map_id: m for m in (*self._builtin.values(), *self._user.values(), *self._inline.values())}
            order = sorted((t, k) for k, t in self._used.items() if k in maps and k != entry.map_id)
        total = sum(m.cache.nbytes for m in maps.values())
        for _, k in order:
            if total <= self.max_cache_bytes:
                break
            total -= maps[k].cache.nbytes
            maps[k].cache.clear()


class PlanStore:
    def __init__(self, max_plans: int, persist: Persistence | None = None) -> None:
        self.max = max_plans
        self.persist = persist  # write-through mirror (persist.py); the plans it holds are restored here
        self._lock = threading.Lock()
        self._plans: OrderedDict[str, PlanOut] = OrderedDict()
        for plan in persist.load_models("plans", PlanOut, max_plans) if persist is not None else ():
            self._plans[plan.plan_id] = plan

    def add(self, plan: PlanOut) -> None:
        with self._lock:
            self._plans[plan.plan_id] = plan
            evicted = [self._plans.popitem(last=False)[0] for _ in range(len(self._plans) - self.max)]
        if self.persist is not None:
            self.persist.put_plan(plan.plan_id, plan.model_dump_json(), plan.created_at)
            for plan_id in evicted:
                self.persist.delete("plans", plan_id)

    def get(self, plan_id: str) -> PlanOut | None:
        with self._lock:
            return self._plans.get(plan_id)
