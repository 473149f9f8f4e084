"""Lazy, batched cost evaluation of A* transitions, optionally backed by a per-map context cache.

Costs are computed only for the successors of states A* expands. The learned model is factored
(``PredictedCostModel.encode`` / ``transition_costs``): the CNN runs once per patch context, a (node, quantised
heading) pair, in batches of ``ENCODE_BATCH`` contexts (the missing ones plus the not-yet-encoded contexts of
the open states with the lowest f, the ones A* will expand next), and the small per-transition MLP runs in numpy.
``heading_bins = 0`` uses each state's exact heading (the exact reference; never cached across plans).

Batch invariance: torch's convolutions and BLAS give a row results that depend (in the last bits) on the batch it
is computed in. So the CNN runs in fixed chunks of ``CHUNK`` patches (zero-padded) and the MLP on arrays padded
to a multiple of ``CHUNK`` rows: a context or a transition cost is then the same number whatever else shares its
batch, and a plan from warm caches equals the plan from cold ones bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from s3d_planner.core import kernels
from s3d_planner.core.roadmap import Roadmap
from s3d_shared.costs.base import OUTPUTS, EdgeCostModel, edge_features
from s3d_shared.geometry import wrap_angle
from s3d_shared.patch import FORWARD_OFFSETS, LEFT_OFFSETS
from s3d_shared.terrain import TerrainMap

CHUNK = 64
#: Contexts encoded per CNN batch: the missing ones topped up with the open states' lowest-f ones, one padded
#: chunk (larger batches encoded 40-85 % contexts the search never read: 2328 for 322 used, 10 m; 14602 for 8721,
#: 50 m; at 64, 551 and 9326).
ENCODE_BATCH = CHUNK
OBJECTIVE_OUTPUT = {"energy": "energy_j", "time": "time_s", "success": "success_p"}
#: The context a model that ``needs_patches`` is False gets: one empty row, shared by every transition.
NO_CONTEXT = np.zeros((1, 0), np.float32)


class Deadline(Exception):
    """The plan's deadline passed (or it was cancelled) inside cost evaluation."""


def encode_fixed(model: EdgeCostModel, patches: np.ndarray, which: tuple[str, ...]) -> np.ndarray:
    """``model.encode`` in zero-padded chunks of ``CHUNK`` patches (batch-invariant results): (N, C) float32."""
    out = []
    for lo in range(0, len(patches), CHUNK):
        part = patches[lo:lo + CHUNK]
        if len(part) < CHUNK:
            part = np.concatenate([part, np.zeros((CHUNK - len(part),) + patches.shape[1:], patches.dtype)])
        out.append(model.encode(part, which)[:min(CHUNK, len(patches) - lo)])
    return np.concatenate(out) if out else np.zeros((0, 0), np.float32)


def transition_fixed(model: EdgeCostModel, ctx: np.ndarray, feats: np.ndarray, obstacles: np.ndarray,
                     which: tuple[str, ...]) -> dict[str, np.ndarray]:
    """``model.transition_costs`` on rows padded to a multiple of ``CHUNK`` (batch-invariant results)."""
    n = len(feats)
    pad = -n % CHUNK
    if pad and model.needs_patches:
        feats = np.concatenate([feats, np.zeros((pad, feats.shape[1]), feats.dtype)])
        obstacles = np.concatenate([obstacles, np.zeros((pad, obstacles.shape[1]), obstacles.dtype)])
        if len(ctx) == n and n > 1:  # (contexts already padded with zero rows, see ``CostEvaluator``, are kept)
            ctx = np.concatenate([ctx, np.zeros((pad, ctx.shape[1]), ctx.dtype)])
    o = model.transition_costs(ctx, feats, obstacles, which)
    return {k: v[:n] for k, v in o.items()}


class ContextStore:
    """Patch contexts of one (roadmap, model, objective nets, heading bins), keyed by base key (node · bins + bin).

    Only nodes of the cached roadmap (not a query's start and goal) are stored. ``row[key]`` is −1 until stored.
    """

    def __init__(self, n_keys: int) -> None:
        self.row = np.full(n_keys, -1, np.int64)
        self.ctx = np.zeros((0, 0), np.float32)
        self.n = 0
        #: the columns [lo, hi) that may be nonzero in ``ctx`` (``nonzero_span``; the others are zero bits)
        self.span = (0, 0)

    @property
    def nbytes(self) -> int:
        return int(self.row.nbytes + self.ctx.nbytes)

    def add(self, keys: np.ndarray, ctx: np.ndarray) -> None:
        fresh = self.row[keys] < 0
        keys, ctx = keys[fresh], ctx[fresh]
        if not len(keys):
            return
        need = self.n + len(keys)
        if need > len(self.ctx):
            grown = np.zeros((max(need, 2 * len(self.ctx), 1024), ctx.shape[1]), np.float32)
            if self.n:
                grown[:self.n] = self.ctx[:self.n]
            self.ctx = grown
        self.ctx[self.n:need] = ctx
        self.row[keys] = np.arange(self.n, need)
        self.n = need
        self.span = nonzero_span(ctx, self.span)


def nonzero_span(rows: np.ndarray, span: tuple[int, int]) -> tuple[int, int]:
    """``span`` (columns [lo, hi), empty when lo ≥ hi) widened to every column of the float32 ``rows`` with a bit
    set (−0.0 included): outside it the rows are +0.0."""
    if not rows.size:
        return span
    nz = np.flatnonzero((rows.view(np.uint32) != 0).any(axis=0))
    if not len(nz):
        return span
    lo, hi = int(nz[0]), int(nz[-1]) + 1
    return (lo, hi) if span[0] >= span[1] else (min(span[0], lo), max(span[1], hi))


def context_keys(rm: Roadmap, start: int, start_heading: float, heading_bins: int,
                 base: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which patch context each search state's transitions read: (edge_key (E + 1,) the context of each state,
    the virtual start last; key_node (K,); key_heading (K,) rad). With ``heading_bins`` > 0 a context is a (node,
    heading bin) pair, K = M · bins, bin b centred on −π + b · 2π / bins (a state takes its nearest); with 0 every
    state has its own context at its exact heading, K = E + 1.

    ``base`` (bins > 0): ``rm`` is a base roadmap with nodes inserted (``roadmap.insert_nodes``), given as (the
    base's edge keys (``edge_key_of``), the inserted edges from base nodes (``cache.inserted_edges``), the base's
    ``out_ptr``): the base edges' keys are then copied in blocks (``kernels.merge_insert``) and only the inserted
    edges' computed, the same keys."""
    if heading_bins > 0:
        sbin = int(np.floor((start_heading + np.pi) / (2 * np.pi) * heading_bins + 0.5)) % heading_bins
        keys = np.arange(rm.n_nodes * heading_bins)
        if base is None:
            edge_key = np.append(edge_key_of(rm.dst, rm.heading, heading_bins), start * heading_bins + sbin)
        else:
            base_key, inserted, base_ptr = base
            m = len(base_ptr) - 1
            tail = np.arange(int(rm.out_ptr[m]), rm.n_edges)
            edge_key = np.empty((rm.n_edges + 1, 1), np.int64)
            kernels.merge_insert(base_key[:, None], edge_key_of(rm.dst[inserted], rm.heading[inserted],
                                                                heading_bins)[:, None],
                                 edge_key_of(rm.dst[tail], rm.heading[tail], heading_bins)[:, None],
                                 base_ptr[rm.src[inserted] + 1], edge_key[:-1])
            edge_key = edge_key[:, 0]
            edge_key[-1] = start * heading_bins + sbin
        return edge_key, keys // heading_bins, -np.pi + (keys % heading_bins) * (2 * np.pi / heading_bins)
    return np.arange(rm.n_edges + 1), np.append(rm.dst, start), np.append(rm.heading, start_heading)


def edge_key_of(dst: np.ndarray, heading: np.ndarray, heading_bins: int) -> np.ndarray:
    """The context key of edge states (``context_keys``): the end node · bins + the nearest heading bin."""
    ebin = np.floor((heading + np.pi) / (2 * np.pi) * heading_bins + 0.5).astype(np.int64) % heading_bins
    return dst * heading_bins + ebin


class CostEvaluator:
    """The search's ``Evaluator`` (see the module docstring).

    Patch contexts are keyed by (node, heading bin) — or by state with ``heading_bins = 0`` — in flat arrays:
    ``row[key]`` (−1 until encoded). ``store`` (optional) holds the contexts of the first ``n_base`` nodes across
    plans. ``check()`` raises ``Deadline`` once the plan's deadline passed or it was cancelled. ``base_keys``:
    ``context_keys``' ``base`` (the keys of a cached roadmap's edges, which ``rm`` inserts nodes into).
    """

    def __init__(self, terrain: TerrainMap, rm: Roadmap, model: EdgeCostModel, objective: str,
                 threshold: float | None, heading_bins: int, start: int, start_heading: float,
                 store: ContextStore | None = None, n_base: int = 0,
                 check: Callable[[], None] | None = None,
                 base_keys: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        self.terrain, self.rm, self.model = terrain, rm, model
        self.out = OBJECTIVE_OUTPUT[objective]
        self.threshold = threshold
        self.which = tuple(sorted({self.out} | ({"success_p"} if threshold is not None else set())))
        self.start_state, self.start_heading = rm.n_edges, start_heading
        self.check = check or (lambda: None)
        self.store = store if heading_bins > 0 else None
        self.n_base_keys = n_base * heading_bins
        self.edge_key, self.key_node, self.key_heading = context_keys(rm, start, start_heading, heading_bins,
                                                                      base_keys if heading_bins > 0 else None)
        #: per key, its row in ``ctx`` (the plan's own contexts), or for a base key with a store, in the store's
        #: ``ctx`` (read there, not copied); −1 until the plan reads it
        self.row = np.full(len(self.key_node), -1, np.int64)
        self.ctx = np.zeros((0, 0), np.float32)
        self._n_own = 0
        self._span = (0, 0)  # ``nonzero_span`` of ``ctx``
        self.encode_s = 0.0
        self.encoded = 0
        self._pad_buf = np.zeros((0, 0), np.float32)
        self._feat_buf = np.zeros((0, 4), np.float32)
        self._obst_buf = np.zeros((0, rm.obstacles.shape[1]), rm.obstacles.dtype)
        self._open: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None
        self._seen = np.zeros(0, np.bool_)  # ``_prefetch``'s scratch
        self._fresh_k, self._fresh_f = np.zeros(0, np.int64), np.zeros(0)

    def set_open(self, view: Callable[[], tuple[np.ndarray, np.ndarray]]) -> None:
        """The search's open list, (states, f), for prefetching."""
        self._open = view

    @property
    def n_ctx(self) -> int:
        """The contexts this plan has read (encoded, or found in the store)."""
        return int(np.count_nonzero(self.row >= 0))

    def _append(self, keys: np.ndarray, new: np.ndarray) -> None:
        if not len(keys):
            return
        need = self._n_own + len(keys)
        if need > len(self.ctx):
            grown = np.zeros((max(need, 2 * len(self.ctx), 1024), new.shape[1]), np.float32)
            if self._n_own:
                grown[:self._n_own] = self.ctx[:self._n_own]
            self.ctx = grown
        self.ctx[self._n_own:need] = new
        self.row[keys] = np.arange(self._n_own, need)
        self._n_own = need
        self._span = nonzero_span(new, self._span)

    def _encode(self, keys: np.ndarray) -> None:
        t0 = time.perf_counter()
        for lo in range(0, len(keys), ENCODE_BATCH):
            self.check()
            part = keys[lo:lo + ENCODE_BATCH]
            nodes = self.key_node[part]
            patches = fast_patches(self.terrain, self.rm.xy[nodes, 0], self.rm.xy[nodes, 1],
                                      self.key_heading[part])
            new = encode_fixed(self.model, patches, self.which)
            self.encoded += len(part)
            if self.store is None:
                self._append(part, new)
                continue
            base = part < self.n_base_keys
            self.store.add(part[base], new[base])  # read from the store from now on
            self.row[part[base]] = self.store.row[part[base]]
            self._append(part[~base], new[~base])
        self.encode_s += time.perf_counter() - t0

    def _prefetch(self, take: int) -> np.ndarray:
        """Up to ``take`` not-yet-encoded keys of the open states with the lowest f."""
        if self._open is None or take <= 0:
            return np.zeros(0, np.int64)
        states, f = self._open()
        if len(self._seen) != len(self.row):
            self._seen = np.zeros(len(self.row), np.bool_)
        if len(self._fresh_k) < len(states):
            self._fresh_k, self._fresh_f = np.empty(2 * len(states), np.int64), np.empty(2 * len(states))
        store_row, n_store = (self.store.row, self.n_base_keys) if self.store is not None else (self.row, 0)
        n = kernels.fresh_keys(np.asarray(states, np.int64), np.asarray(f, np.float64), self.edge_key, self.row,
                               store_row, n_store, self._seen, self._fresh_k, self._fresh_f)
        keys, f = self._fresh_k[:n], self._fresh_f[:n]  # each key once, with the f of its first state
        if n > take:
            keys = keys[np.argpartition(f, take - 1)[:take]]
        return keys.copy()

    def _ensure(self, keys: np.ndarray, rows: np.ndarray) -> bool:
        """Make every context of ``keys`` (their ``row`` entries ``rows``) readable: the stored ones read in
        place, the missing ones encoded with the open list's next ones (``_prefetch``); whether any was absent."""
        absent = rows < 0
        if not absent.any():
            return False
        missing = keys[absent]
        if self.store is not None:  # the store's contexts are read where they are
            base = missing[missing < self.n_base_keys]
            self.row[base] = self.store.row[base]
            missing = missing[self.row[missing] < 0]
        if len(missing):
            missing = np.unique(missing)
            extra = self._prefetch(-len(missing) % ENCODE_BATCH)  # fill the last padded chunk
            self._encode(np.unique(np.concatenate([missing, extra])).astype(np.int64))
        return True

    def contexts(self, states: np.ndarray, pad_to: int | None = None) -> np.ndarray:
        """(n, C) patch contexts of the robot poses of ``states`` (from the store, else encoding a batch); with
        ``pad_to`` (≥ n), (pad_to, C) with zero rows after the n."""
        if not self.model.needs_patches:
            return NO_CONTEXT
        keys = self.edge_key[states]
        rows = self.row[keys]
        if self._ensure(keys, rows):  # (most calls find every context already here)
            rows = self.row[keys]
        stored = None
        if self.store is not None and self.store.n:
            stored = keys < self.n_base_keys
            if stored.all():
                stored = True
        width = self.store.ctx.shape[1] if stored is not None else self.ctx.shape[1]
        n = len(keys)
        if pad_to is None or pad_to == n:
            out = np.empty((n, width), np.float32)
        else:
            # one buffer reused across calls (its rows are read before the next call): a fresh (pad_to, C) array
            # each call page-faulted
            buf = self._pad_buf
            if buf.shape[0] < pad_to or buf.shape[1] != width:  # (zeros: see ``outputs``)
                buf = self._pad_buf = np.zeros((max(pad_to, 2 * buf.shape[0]), width), np.float32)
            out = buf[:pad_to]
            out[n:] = 0.0
        # ``mode="clip"`` (rows are in range) lets ``take`` write ``out`` unbuffered
        if stored is None:
            np.take(self.ctx, rows, axis=0, out=out[:n], mode="clip")
        elif stored is True:
            np.take(self.store.ctx, rows, axis=0, out=out[:n], mode="clip")
        else:
            out[:n][stored] = self.store.ctx[rows[stored]]
            out[:n][~stored] = self.ctx[rows[~stored]]
        return out

    def report(self, states: list[int]) -> dict[str, list[float]]:
        """All three predicted costs of a path's transitions. The outputs of the search's nets (``which``) read
        the contexts the search read (``contexts``: stored or encoded, batch-invariant, so the same rows as a
        fresh encoding); only the other nets encode the path's patches (one net fewer per chunk)."""
        rm = self.rm
        if len(states) < 2:
            return {k: [] for k in OUTPUTS}
        prev = np.array(states[:-1])
        nxt = np.array(states[1:])
        prev_heading = np.where(prev == self.start_state, self.start_heading,
                                rm.heading[np.minimum(prev, rm.n_edges - 1)])
        delta = wrap_angle(rm.heading[nxt] - prev_heading)
        feats = edge_features(rm.length[nxt], delta)
        obst = rm.obstacles[nxt]
        if not self.model.needs_patches:
            o = transition_fixed(self.model, NO_CONTEXT, feats, obst, OUTPUTS)
            return {k: [float(v) for v in o[k]] for k in OUTPUTS}
        self._open = None  # (the search is over: no prefetch from its open list)
        o = transition_fixed(self.model, self.contexts(prev), feats, obst, self.which)
        others = tuple(k for k in OUTPUTS if k not in self.which)
        if others:
            keys = self.edge_key[prev]
            nodes = self.key_node[keys]
            patches = fast_patches(self.terrain, rm.xy[nodes, 0], rm.xy[nodes, 1], self.key_heading[keys])
            o.update(transition_fixed(self.model, encode_fixed(self.model, patches, others), feats, obst, others))
        return {k: [float(v) for v in o[k]] for k in OUTPUTS}

    def outputs(self, states: np.ndarray, es: np.ndarray, delta: np.ndarray) -> dict[str, np.ndarray]:
        """The model's ``which`` outputs (each (n,)) for the transitions leaving ``states`` (n,) along edges ``es``
        (n,) with turns ``delta`` (n,) rad; checks the deadline first."""
        self.check()
        if not self.model.needs_patches:
            return transition_fixed(self.model, NO_CONTEXT, edge_features(self.rm.length[es], delta),
                                    self.rm.obstacles[es], self.which)
        n = len(es)
        pad = n + (-n % CHUNK)
        # ``transition_fixed``'s padded rows, written into buffers reused across calls (as the contexts are) by
        # one compiled pass (``kernels.eval_inputs``: the same values as ``edge_features_into``, the obstacle
        # rows and ``contexts``' gather, tested equal)
        if len(self._feat_buf) < pad:
            size = max(pad, 2 * len(self._feat_buf))
            self._feat_buf = np.zeros((size, 4), np.float32)
            self._obst_buf = np.zeros((size, self.rm.obstacles.shape[1]), self.rm.obstacles.dtype)
        feats, obst = self._feat_buf[:pad], self._obst_buf[:pad]
        states = np.asarray(states, np.int64)
        es, delta = np.asarray(es, np.int64), np.asarray(delta, np.float64)
        for _ in range(2):  # (a second pass once the missing contexts are encoded)
            store = self.store
            stored, store_row, n_store = (store.ctx, store.row, self.n_base_keys) if store is not None else \
                (self.ctx, self.row, 0)
            width = max(self.ctx.shape[1], stored.shape[1])
            buf = self._pad_buf
            if buf.shape[0] < pad or buf.shape[1] != width:  # (zeros: only the columns in the span are written)
                buf = self._pad_buf = np.zeros((max(pad, 2 * buf.shape[0]), width), np.float32)
            ctx = buf[:pad]
            lo, hi = self._span if store is None else _union(self._span, store.span)
            missing = kernels.eval_inputs(states, es, delta, self.rm.length, self.rm.obstacles, self.edge_key,
                                          self.row, store_row, n_store, self.ctx, stored, feats, obst, ctx, pad,
                                          lo, hi)
            if not missing:
                break
            keys = self.edge_key[states]
            self._ensure(keys, self.row[keys])  # then again, with the encoded contexts
        else:
            raise AssertionError("contexts still missing after encoding them")
        np.sin(delta, out=feats[:n, 2], casting="same_kind")
        np.cos(delta, out=feats[:n, 3], casting="same_kind")
        o = self.model.transition_costs(ctx, feats, obst, self.which)
        return {k: v[:n] for k, v in o.items()}

    def __call__(self, states: np.ndarray, es: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(objective cost (n,), kept by the success threshold (n,)) of the transitions (``outputs``' arguments)."""
        o = self.outputs(states, es, delta)
        keep = np.ones(len(es), bool)
        if self.threshold is not None:
            keep = o["success_p"] >= self.threshold
        cost = -np.log(o["success_p"]) if self.out == "success_p" else o[self.out]
        return cost, keep


def _union(a: tuple[int, int], b: tuple[int, int]) -> tuple[int, int]:
    """The smallest column span holding spans ``a`` and ``b`` (``nonzero_span``'s; empty when lo ≥ hi)."""
    if a[0] >= a[1]:
        return b
    if b[0] >= b[1]:
        return a
    return min(a[0], b[0]), max(a[1], b[1])


def edge_features_into(out: np.ndarray, d: np.ndarray, delta: np.ndarray) -> None:
    """``costs.base.edge_features(d, delta)`` written into the first ``len(d)`` rows of ``out`` ((≥ n, 4)
    float32): the same casts and ufunc calls, so the same floats."""
    n = len(d)
    out[:n, 0] = d
    out[:n, 1] = delta
    np.sin(delta, out=out[:n, 2], casting="same_kind")
    np.cos(delta, out=out[:n, 3], casting="same_kind")


def fast_patches(terrain: TerrainMap, x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """``extract_patches`` with its per-cell loop compiled (``kernels.patches_nn``): the same (N, ROWS, COLS)
    float32 values (tested equal), several times faster."""
    x = np.atleast_1d(np.asarray(x, dtype=np.float64))
    y = np.atleast_1d(np.asarray(y, dtype=np.float64))
    heading = np.broadcast_to(np.asarray(heading, dtype=np.float64), x.shape)
    rows, cols = terrain.shape
    res = terrain.resolution
    return kernels.patches_nn(terrain.padded(), rows, cols, ((x - terrain.origin[0]) / res).astype(np.float32),
                              ((y - terrain.origin[1]) / res).astype(np.float32),
                              (np.cos(heading) / res).astype(np.float32), (np.sin(heading) / res).astype(np.float32),
                              FORWARD_OFFSETS.astype(np.float32), LEFT_OFFSETS.astype(np.float32),
                              terrain.height_at(x, y).astype(np.float32))
