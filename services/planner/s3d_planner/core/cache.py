"""Per-map planning caches (issue 14): what a stored map keeps between plans, and what invalidates it.

One ``MapCache`` lives with one stored map (``store.StoredMap``); a map's heights never change under its id, so
the map itself is part of every key by construction, and evicting the map drops its caches. Inside it, one
``RoadmapEntry`` per roadmap key, least recently used first out when ``max_bytes`` is exceeded:

- **roadmap**, keyed by capability spec, ``unknown``, planner kind, samples, seed: the samples, their roadmap
  (without start and goal) and its incoming-edge CSR;
- **contexts**, + model fingerprint, the objective's nets, heading bins (> 0): CNN patch contexts per
  (sample node, heading bin);
- **transitions**, + model fingerprint, objective, success threshold, heading bins: the objective cost of every
  evaluated transition between sample-node edges;
- **heuristic**, + goal, objective lower bound: the backward-Dijkstra cost-to-go over the samples and the goal,
  which a query's start then only repairs (``RoadmapEntry.heuristic``: the start's own cost-to-go, and the nodes
  its edges bring closer to the goal), so a replan from a new start runs no full Dijkstra (the same h, tested);
- **goal transitions**, + transitions' key, goal position: the cost of each sample-node edge state's transition
  along its node's edge to the goal (inserted per query, the same edge for the same goal), so a replan to the
  same goal from a new start does not evaluate them again (81 of a 10 m replan's 86 kernel returns were for them);
- **routes**, + transitions' key, goal position and heading: the ends of the last ``MAX_ROUTES`` plans there
  (their sample-node edge states up to the goal, with the cost to go from each), from which a replan's search
  takes an upper bound of its optimum (``search.astar``'s ``routes``: it then evaluates fewer transitions and
  returns the same plan; a bound that proves wrong is dropped and the search reruns without it).

A query's start and goal are inserted into the cached roadmap per plan (``roadmap.insert_nodes``); contexts and
transitions that touch them are not kept, but for the goal transitions above. A model's fingerprint hashes its
``info()`` and its weights, so a retrained or reloaded model never reads another's contexts or costs. A plan holds
its entry's lock while it runs (plans on the same roadmap run one at a time; others run in parallel).
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from s3d_planner.core import kernels
from s3d_planner.core.evaluate import ContextStore, edge_key_of
from s3d_planner.core.roadmap import Roadmap, build_roadmap
from s3d_planner.core.search import TransitionTable, grown, in_edges
from s3d_shared.capability import CapabilitySpec
from s3d_shared.costs.base import EdgeCostModel
from s3d_shared.terrain import TerrainMap

#: Default memory bound of one map's caches (bytes).
DEFAULT_MAX_BYTES = 256 * 1024 * 1024
#: Heuristics kept per roadmap entry (a robot replanning to one goal needs one per start).
MAX_HEURISTICS = 8
#: Goal-transition sets kept per roadmap entry (one per transitions' key and goal).
MAX_GOALS = 4
#: Routes kept per transitions' key, goal and goal heading (the ends of the last plans there).
MAX_ROUTES = 8
#: Kept transitions followed back from the routes' states for more known costs to the goal (``routes_to``).
ROUTE_STEPS = 2


def model_fingerprint(model: EdgeCostModel) -> str:
    """A short hash of the model's ``info()`` and (for torch models) its weights; memoised on the model."""
    fp = getattr(model, "_s3d_fingerprint", None)
    if fp is None:
        h = hashlib.sha1(json.dumps(model.info(), sort_keys=True, default=str).encode())
        for name, net in sorted(getattr(model, "nets", {}).items()):
            for k, v in net.state_dict().items():
                h.update(f"{name}.{k}".encode())
                h.update(v.detach().cpu().numpy().tobytes())
        fp = h.hexdigest()[:16]
        try:
            model._s3d_fingerprint = fp  # type: ignore[attr-defined]
        except AttributeError:  # a model that refuses attributes is hashed each time
            pass
    return fp


def roadmap_key(cap: CapabilitySpec, unknown: str, planner: str, samples: int, seed: int) -> tuple:
    return (hashlib.sha1(cap.model_dump_json().encode()).hexdigest()[:16], unknown, planner, samples, seed)


class CachedTransitions:
    """Objective costs of transitions between sample-node edges (base edge ids), per base state: one slot per
    out edge of its node in the base roadmap, NaN until evaluated, +inf where the threshold drops it."""

    def __init__(self, base: Roadmap) -> None:
        self.base = base
        self.ptr = np.full(base.n_edges, -1, np.int64)
        self.cost = np.empty(0)
        self.used = 0
        self.max_deg = int(np.diff(base.out_ptr).max()) if base.n_nodes else 0
        #: the last search table's slot buffer, which the next one on this entry starts from (plans on an entry
        #: run one at a time): a fresh one grew by doubling, and page-faulted, in every plan
        self.scratch = np.empty(0)

    def reserve(self, extra: int, may_grow: Callable[[], bool]) -> bool:
        """Room for ``extra`` more slots (``search.grown``: doubling), if it is there or ``may_grow()`` allows
        the buffer to grow; whether there is."""
        need = self.used + extra
        if need <= len(self.cost):
            return True
        if not may_grow():
            return False
        self.cost = grown(self.cost, self.used, need)
        return True

    @property
    def nbytes(self) -> int:
        return int(self.ptr.nbytes + self.cost.nbytes + self.scratch.nbytes)


class _Table(TransitionTable):
    """A search's transition table that starts from, and adds to, a ``CachedTransitions``."""

    def __init__(self, rm: Roadmap, node_of: np.ndarray, base_of: np.ndarray, kept: CachedTransitions,
                 may_grow: Callable[[], bool], goal_cost: np.ndarray, into_goal: np.ndarray) -> None:
        super().__init__(rm, node_of)
        if len(kept.scratch) > len(self.cost):
            self.cost = kept.scratch
        kept.scratch = self.cost
        self.base_of, self.keep, self.may_grow = np.append(base_of, -1), kept, may_grow
        self.bptr, self.bdst = kept.base.out_ptr, kept.base.dst  # int64 (Roadmap), read by the kernel only
        nodes = rm.src[into_goal]  # the sample nodes' edges to the goal (``inserted_edges``)
        self.gslot[nodes] = into_goal - rm.out_ptr[nodes]
        self.gcost = goal_cost

    def grow(self, used: int, need: int | None = None) -> None:
        super().grow(used, need)
        self.keep.scratch = self.cost

    def kept(self) -> tuple[np.ndarray, ...]:
        return self.base_of, self.keep.ptr, self.keep.cost if len(self.keep.cost) else np.zeros(1), \
            self.bptr, self.bdst, self.gslot, self.gcost

    def store(self, states: np.ndarray, es: np.ndarray, cost: np.ndarray) -> None:
        """The search's table as ``TransitionTable.store``, and the kept one for transitions between base states
        (slots allocated on first use) where there is room, or the cache's budget lets it grow (``may_grow``,
        asked only then); one compiled pass (``kernels.store_costs``)."""
        keep = False
        if len(states):  # at most one new slot run per run of equal states (transitions come grouped)
            runs = 1 + int(np.count_nonzero(states[1:] != states[:-1]))
            keep = self.keep.reserve(runs * self.keep.max_deg, self.may_grow)
        self.keep.used = kernels.store_costs(states, es, np.asarray(cost, np.float64), self.ptr, self.cost,
                                             self.rm.out_ptr, self.node_of, self.base_of, self.keep.ptr,
                                             self.keep.cost, self.bptr, self.bdst, self.gslot, self.gcost,
                                             self.keep.used, keep)


def inserted_edges(base: Roadmap, rm: Roadmap) -> np.ndarray:
    """The edges ``roadmap.insert_nodes`` added to ``base``'s sample nodes (into the inserted nodes), found from
    the two CSR offsets (each sample node's extra edges close its run), without a pass over every edge."""
    m = base.n_nodes
    extra = np.diff(rm.out_ptr[:m + 1]) - np.diff(base.out_ptr)
    nodes = np.flatnonzero(extra)
    cnt = extra[nodes]
    first = rm.out_ptr[nodes + 1] - cnt
    return np.repeat(first - (np.cumsum(cnt) - cnt), cnt) + np.arange(int(cnt.sum()))


@dataclass
class RoadmapEntry:
    """The cached roadmap of one key and everything keyed below it (module docstring)."""

    key: tuple
    samples: np.ndarray
    n_cross: int
    base: Roadmap
    in_ptr: np.ndarray
    in_src: np.ndarray
    in_len: np.ndarray
    build_s: float
    lock: threading.Lock = field(default_factory=threading.Lock)
    contexts: dict[tuple, ContextStore] = field(default_factory=dict)
    transitions: dict[tuple, CachedTransitions] = field(default_factory=dict)
    heuristics: OrderedDict[tuple, np.ndarray] = field(default_factory=OrderedDict)
    goal_costs: OrderedDict[tuple, np.ndarray] = field(default_factory=OrderedDict)
    goal_h: OrderedDict[tuple, np.ndarray] = field(default_factory=OrderedDict)
    routes: OrderedDict[tuple, list[tuple[np.ndarray, int, np.ndarray]]] = field(default_factory=OrderedDict)
    #: the base's in-edge ids per node, in ``in_ptr``'s order (``in_edges``' third array: kept from the build, or
    #: computed on first use)
    in_edge: np.ndarray | None = None
    #: the base edges' context keys per heading bins (``edge_keys``)
    base_keys: dict[int, np.ndarray] = field(default_factory=dict)

    @property
    def nbytes(self) -> int:
        return int(self.samples.nbytes + self.base.nbytes + self.in_ptr.nbytes + self.in_src.nbytes
                   + self.in_len.nbytes + sum(c.nbytes for c in self.contexts.values())
                   + sum(t.nbytes for t in self.transitions.values())
                   + sum(h.nbytes for h in self.heuristics.values())
                   + sum(c.nbytes for c in self.goal_costs.values())
                   + sum(h.nbytes for h in self.goal_h.values())
                   + sum(b.nbytes + t.nbytes for r in self.routes.values() for b, _, t in r)
                   + (self.in_edge.nbytes if self.in_edge is not None else 0)
                   + sum(k.nbytes for k in self.base_keys.values()))

    def edge_keys(self, heading_bins: int) -> np.ndarray:
        """The base edges' context keys for ``heading_bins`` (``evaluate.edge_key_of``), kept."""
        if heading_bins not in self.base_keys:
            self.base_keys[heading_bins] = edge_key_of(self.base.dst, self.base.heading, heading_bins)
        return self.base_keys[heading_bins]

    def context_store(self, fp: str, which: tuple[str, ...], heading_bins: int) -> ContextStore | None:
        if heading_bins <= 0:
            return None
        k = (fp, which, heading_bins)
        if k not in self.contexts:
            self.contexts[k] = ContextStore(self.base.n_nodes * heading_bins)
        return self.contexts[k]

    def table(self, rm: Roadmap, start: int, goal: int, base_of: np.ndarray, inserted: np.ndarray, key: tuple,
              may_grow: Callable[[], bool]) -> _Table:
        """The search's transition table for transitions' ``key`` on ``rm`` (the base with ``start`` and
        ``goal`` inserted; ``base_of`` and ``inserted`` as ``insert_nodes`` and ``inserted_edges`` give them)."""
        if key not in self.transitions:
            self.transitions[key] = CachedTransitions(self.base)
        node_of = np.append(rm.dst, start)
        gk = key + (tuple(rm.xy[goal]),)
        if gk not in self.goal_costs:
            self.goal_costs[gk] = np.full(self.base.n_edges, np.nan)
        self.goal_costs.move_to_end(gk)
        goal_cost = self.goal_costs[gk]
        while len(self.goal_costs) > MAX_GOALS:
            self.goal_costs.popitem(last=False)
        return _Table(rm, node_of, base_of, self.transitions[key], may_grow, goal_cost,
                      inserted[rm.dst[inserted] == goal])

    def routes_to(self, rm: Roadmap, goal: int, key: tuple) -> list[tuple[np.ndarray, np.ndarray]]:
        """What is known of the ways to ``goal`` under ``key`` (transitions' key, goal position, goal heading), as
        ``search.astar``'s ``routes`` takes it, (states of ``rm``, a cost at which each reaches the goal): the kept
        routes (``remember_route``; one whose edge into the goal ``rm`` lacks is left out), then the states up to
        ``ROUTE_STEPS`` kept transitions before their states."""
        out = []
        base = self.base
        seeds = np.full(base.n_edges, np.inf)
        for b_states, x, to_go in self.routes.get(key, ()):
            lo, hi = int(rm.out_ptr[x]), int(rm.out_ptr[x + 1])
            j = lo + int(np.searchsorted(rm.dst[lo:hi], goal))
            if j < hi and rm.dst[j] == goal:
                src = base.src[b_states]
                states = b_states + (rm.out_ptr[src] - base.out_ptr[src])  # inserted edges close each run
                out.append((np.append(states, j), to_go))
                np.minimum.at(seeds, b_states, to_go[:-1])
        kept = self.transitions.get(key[:-2])
        if not out or kept is None:
            return out
        self.routes.move_to_end(key)
        to_go = seeds.copy()
        if self.in_edge is None:
            self.in_edge = in_edges(base)[2]
        kernels.kept_to_go(np.flatnonzero(np.isfinite(seeds)), self.in_ptr, self.in_edge, base.src, base.out_ptr,
                           kept.ptr, kept.cost if len(kept.cost) else np.zeros(1), ROUTE_STEPS, to_go)
        more = np.flatnonzero(to_go < seeds)
        src = base.src[more]
        out.append((more + (rm.out_ptr[src] - base.out_ptr[src]), to_go[more]))
        return out

    def remember_route(self, rm: Roadmap, key: tuple, base_of: np.ndarray, states: list[int],
                       step_costs: list[float]) -> None:
        """Keep the end of a plan (``states`` after the virtual start, each with the ``step_costs`` paid into it)
        under ``key``: its longest run of sample-node edges before the goal state, and that state's source, with
        the cost to go from each. A later plan to the same goal with the same transitions' key bounds its
        optimum with it (``search.astar``'s ``routes``)."""
        if not states:
            return
        x = int(rm.src[states[-1]])
        b = base_of[np.asarray(states[:-1], np.int64)]
        first = len(b)
        while first > 0 and b[first - 1] >= 0:
            first -= 1
        if x >= self.base.n_nodes:
            return
        after = np.cumsum(np.asarray(step_costs, np.float64)[::-1])[::-1]  # cost paid into each state and later
        to_go = np.append(after[first + 1:], 0.0)
        route = (b[first:].copy(), x, to_go)
        kept = [r for r in self.routes.get(key, []) if not (r[1] == x and np.array_equal(r[0], route[0]))]
        self.routes[key] = [route] + kept[:MAX_ROUTES - 1]
        self.routes.move_to_end(key)
        while len(self.routes) > MAX_GOALS:
            self.routes.popitem(last=False)

    def heuristic(self, rm: Roadmap, goal: int, lb_per_m: float, key: tuple,
                  inserted: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Backward Dijkstra to ``goal`` on ``rm`` (the base plus the query's nodes), memoised by ``key``:
        (h (M,), whether no full Dijkstra ran). With one inserted node besides the goal (the start), the
        Dijkstra over the base and the goal is kept per goal and lower bound and repaired for the start
        (``start_repair``). ``inserted``: ``inserted_edges(base, rm)`` (computed here without it)."""
        if key in self.heuristics:
            self.heuristics.move_to_end(key)
            return self.heuristics[key], True
        inserted = inserted_edges(self.base, rm) if inserted is None else inserted
        m = self.base.n_nodes
        others = [v for v in range(m, rm.n_nodes) if v != goal]
        reused = False
        if len(others) == 1 and goal >= m:
            gk = (tuple(rm.xy[goal]), lb_per_m)
            hg = self.goal_h.get(gk)
            reused = hg is not None
            if hg is None:
                hg = dijkstra_inserted(self, rm, goal, lb_per_m, others[0], inserted)
                self.goal_h[gk] = hg
                while len(self.goal_h) > MAX_GOALS:
                    self.goal_h.popitem(last=False)
            self.goal_h.move_to_end(gk)
            h = start_repair(self, rm, hg, others[0], lb_per_m, inserted)
        else:
            h = dijkstra_inserted(self, rm, goal, lb_per_m, None, inserted)
        self.heuristics[key] = h
        while len(self.heuristics) > MAX_HEURISTICS:
            self.heuristics.popitem(last=False)
        return h, reused


def start_repair(entry: RoadmapEntry, rm: Roadmap, hg: np.ndarray, start: int, lb_per_m: float,
                 inserted: np.ndarray) -> np.ndarray:
    """The backward Dijkstra of ``rm`` from the one of ``rm`` without ``start``'s edges (``hg``): the start's
    cost-to-go over its out edges, then the nodes its in edges bring closer, propagated over the base's in-edge
    CSR (a path that improves through the start never returns to it, nor to the goal). The same sums as the full
    Dijkstra, so the same h (tested). ``inserted``: ``inserted_edges(entry.base, rm)``."""
    h = hg.copy()
    lo, hi = rm.out_ptr[start], rm.out_ptr[start + 1]
    if hi > lo:
        h[start] = np.min(h[rm.dst[lo:hi]] + rm.length[lo:hi] * lb_per_m)
    into = inserted[rm.dst[inserted] == start]  # the start's in edges are from sample nodes, or from the goal's
    into = np.concatenate([into, _tail_into(entry, rm, start)])
    cand = h[start] + rm.length[into] * lb_per_m
    better = cand < h[rm.src[into]]
    seeds = rm.src[into][better]
    h[seeds] = cand[better]
    seeds = seeds[seeds < entry.base.n_nodes]  # (the goal's 0 never improves)
    if len(seeds):
        kernels.dijkstra_repair(entry.in_ptr, entry.in_src, entry.in_len, lb_per_m, h, seeds.astype(np.int64))
    return h


def _tail_into(entry: RoadmapEntry, rm: Roadmap, node: int) -> np.ndarray:
    """The edges into ``node`` that leave an inserted node (the roadmap's tail, after the sample nodes' runs)."""
    lo = int(rm.out_ptr[entry.base.n_nodes])
    return lo + np.flatnonzero(rm.dst[lo:] == node)


def dijkstra_inserted(entry: RoadmapEntry, rm: Roadmap, goal: int, lb_per_m: float, skip: int | None = None,
                      inserted: np.ndarray | None = None) -> np.ndarray:
    """``search.backward_dijkstra`` on ``rm`` (the entry's base plus inserted nodes), reusing the base's
    incoming-edge CSR: only the inserted edges (``inserted``: ``inserted_edges(entry.base, rm)``, found here
    without it, and the inserted nodes' own) are sorted per query. ``skip``: an inserted node whose edges are
    left out (its distance is then inf)."""
    m = entry.base.n_nodes
    inserted = inserted_edges(entry.base, rm) if inserted is None else inserted
    new = np.concatenate([inserted, np.arange(int(rm.out_ptr[m]), rm.n_edges)])
    n = rm.n_nodes
    src_n, dst_n, len_n = rm.src[new], rm.dst[new], rm.length[new]
    order = np.argsort(dst_n, kind="stable")
    cnt_new = np.bincount(dst_n, minlength=n)
    cnt_old = np.zeros(n, np.int64)
    cnt_old[:m] = np.diff(entry.in_ptr)
    in_ptr = np.concatenate([[0], np.cumsum(cnt_old + cnt_new)]).astype(np.int64)
    in_src = np.empty(int(in_ptr[-1]), np.int64)
    in_w = np.empty(int(in_ptr[-1]))
    # per node: its base in-edges, then its inserted in-edges (order does not change Dijkstra's distances)
    owner = np.repeat(np.arange(m), np.diff(entry.in_ptr))
    old_pos = in_ptr[owner] + np.arange(len(owner)) - entry.in_ptr[owner]
    in_src[old_pos] = entry.in_src
    in_w[old_pos] = entry.in_len * lb_per_m
    ds = dst_n[order]
    new_pos = in_ptr[ds] + cnt_old[ds] + np.arange(len(ds)) - (np.cumsum(cnt_new) - cnt_new)[ds]
    in_src[new_pos] = src_n[order]
    in_w[new_pos] = len_n[order] * lb_per_m
    if skip is not None:
        in_w[new_pos[(src_n[order] == skip) | (ds == skip)]] = np.inf
    return kernels.dijkstra_in(in_ptr, in_src, in_w, int(goal), n)


class MapCache:
    """The planning caches of one stored map, bounded by ``max_bytes`` (module docstring)."""

    def __init__(self, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        self.max_bytes = max_bytes
        self._lock = threading.Lock()
        self._entries: OrderedDict[tuple, RoadmapEntry] = OrderedDict()
        self.hits = {"roadmap": 0, "heuristic": 0}
        self.misses = {"roadmap": 0, "heuristic": 0}

    @property
    def nbytes(self) -> int:
        with self._lock:
            return sum(e.nbytes for e in self._entries.values())

    def under_budget(self) -> bool:
        return self.nbytes < self.max_bytes

    def entry(self, key: tuple, terrain: TerrainMap, cap: CapabilitySpec, baseline: bool,
              sample: Callable[[], tuple[np.ndarray, int]], check: Callable[[], None] | None = None
              ) -> tuple[RoadmapEntry, bool]:
        """The roadmap entry for ``key``, built (``sample()`` then ``build_roadmap``) on a miss: (entry, hit)."""
        with self._lock:
            e = self._entries.get(key)
            if e is not None:
                self._entries.move_to_end(key)
                self.hits["roadmap"] += 1
                return e, True
        t0 = time.perf_counter()
        samples, n_cross = sample()
        base = build_roadmap(terrain, samples, cap, baseline=baseline, check=check)
        in_ptr, in_src, order = in_edges(base)
        e = RoadmapEntry(key, samples, n_cross, base, in_ptr, in_src, base.length[order],
                         time.perf_counter() - t0, in_edge=order)  # (a replan's ``routes_to`` sorted them again)
        with self._lock:
            self.misses["roadmap"] += 1
            e = self._entries.setdefault(key, e)
        self.trim()
        return e, False

    def trim(self) -> None:
        """Drop least recently used entries (never the newest) until within ``max_bytes``."""
        with self._lock:
            while len(self._entries) > 1 and sum(e.nbytes for e in self._entries.values()) > self.max_bytes:
                self._entries.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()

    def report(self) -> dict[str, Any]:
        """What ``GET /v1/maps/{id}`` shows under ``cache``: bytes used and allowed, entries, hits and misses."""
        with self._lock:
            entries = [{"samples": e.key[3], "seed": e.key[4], "planner": e.key[2], "unknown": e.key[1],
                        "nodes": e.base.n_nodes, "edges": e.base.n_edges, "bytes": e.nbytes,
                        "build_s": round(e.build_s, 4),
                        "context_sets": len(e.contexts),
                        "contexts": int(sum(c.n for c in e.contexts.values())),
                        "transition_sets": len(e.transitions),
                        "transitions": int(sum(t.used for t in e.transitions.values())),
                        "heuristics": len(e.heuristics), "goal_sets": len(e.goal_costs),
                        "goal_heuristics": len(e.goal_h)}
                       for e in self._entries.values()]
            return {"bytes": int(sum(x["bytes"] for x in entries)), "max_bytes": self.max_bytes,
                    "roadmaps": entries, "hits": dict(self.hits), "misses": dict(self.misses)}
