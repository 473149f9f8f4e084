"""Compiled inner loops of the planner (numba): the backward Dijkstra and the A* expansion step.

``jit`` compiles with ``cache=True`` (to ``__pycache__`` beside this file, or numba's user-wide cache dir) when a
cache location is writable, and without a disk cache otherwise; either way the first call in a process compiles
(about 1–3 s per kernel) unless a disk cache holds it. The plain Python bodies stay reachable as ``.py_func`` (the
tests run them too, so both forms are exercised and compared).

The A* step works on flat arrays (see ``search.astar`` for the driver): it pops a batch of open states, computes
their allowed, not-pruned successors, and looks every transition's cost up in the per-query transition table
``tcost`` (NaN = not evaluated yet). If any is missing it returns ``NEED_COSTS`` with the missing transitions,
the driver evaluates them in one batch and calls again with the same batch (``resume``), which relaxes the
successors the first call listed without scanning them again; otherwise it relaxes them and pushes, and continues
with the next batch, up to ``max_batches`` batches per call.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

#: ``astar_step`` status codes.
DONE, CONTINUE, NEED_SLOTS, NEED_COSTS, NEED_HEAP = 0, 1, 2, 3, 4


def jit(fn: Callable[..., Any]) -> Any:
    """``numba.njit(cache=True)`` where a cache dir is usable, else ``njit`` without a disk cache."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a NumbaWarning about an unusable cache dir → compile without one
            return njit(cache=True)(fn)
    except Exception:  # noqa: BLE001 (numba raises RuntimeError or a warning subclass here)
        return njit(cache=False)(fn)


@jit
def heap_push(hf: np.ndarray, hs: np.ndarray, n: int, f: float, s: int) -> int:
    """Push (f, s) onto the binary min-heap ``hf``/``hs`` of size ``n`` (ordered by f, then s); the new size."""
    i = n
    hf[i] = f
    hs[i] = s
    while i > 0:
        p = (i - 1) // 2
        if hf[p] < hf[i] or (hf[p] == hf[i] and hs[p] <= hs[i]):
            break
        hf[p], hf[i] = hf[i], hf[p]
        hs[p], hs[i] = hs[i], hs[p]
        i = p
    return n + 1


@jit
def heap_pop(hf: np.ndarray, hs: np.ndarray, n: int) -> int:
    """Remove the top of the heap of size ``n`` (read it first at ``hf[0], hs[0]``); the new size."""
    n -= 1
    hf[0] = hf[n]
    hs[0] = hs[n]
    i = 0
    while True:
        lo = 2 * i + 1
        if lo >= n:
            break
        c = lo
        r = lo + 1
        if r < n and (hf[r] < hf[lo] or (hf[r] == hf[lo] and hs[r] < hs[lo])):
            c = r
        if hf[i] < hf[c] or (hf[i] == hf[c] and hs[i] <= hs[c]):
            break
        hf[c], hf[i] = hf[i], hf[c]
        hs[c], hs[i] = hs[i], hs[c]
        i = c
    return n


@jit
def dijkstra_in(in_ptr: np.ndarray, in_src: np.ndarray, in_w: np.ndarray, goal: int, n: int) -> np.ndarray:
    """(n,) shortest distance to ``goal`` over incoming-edge CSR (``in_ptr`` (n+1,), ``in_src``, ``in_w`` ≥ 0)."""
    dist = np.full(n, np.inf)
    done = np.zeros(n, np.bool_)
    hf = np.empty(len(in_src) + 1)
    hs = np.empty(len(in_src) + 1, np.int64)
    dist[goal] = 0.0
    size = heap_push(hf, hs, 0, 0.0, goal)
    while size > 0:
        d = hf[0]
        u = hs[0]
        size = heap_pop(hf, hs, size)
        if done[u]:
            continue
        done[u] = True
        for k in range(in_ptr[u], in_ptr[u + 1]):
            v = in_src[k]
            nd = d + in_w[k]
            if nd < dist[v]:
                dist[v] = nd
                size = heap_push(hf, hs, size, nd, v)
    return dist


@jit
def dijkstra_repair(in_ptr: np.ndarray, in_src: np.ndarray, in_len: np.ndarray, lb: float, dist: np.ndarray,
                    seeds: np.ndarray) -> None:
    """Lower ``dist`` (distances to a goal) from the nodes ``seeds`` whose distance just dropped, over the
    incoming-edge CSR (``in_ptr``, ``in_src``, edge lengths ``in_len`` weighted ``lb``), as ``dijkstra_in``
    relaxes (``dist[u] + w``)."""
    hf = np.empty(len(in_src) + len(seeds) + 1)
    hs = np.empty(len(in_src) + len(seeds) + 1, np.int64)
    size = 0
    for v in seeds:
        size = heap_push(hf, hs, size, dist[v], v)
    while size > 0:
        d = hf[0]
        u = hs[0]
        size = heap_pop(hf, hs, size)
        if d > dist[u]:
            continue
        for k in range(in_ptr[u], in_ptr[u + 1]):
            v = in_src[k]
            nd = d + in_len[k] * lb
            if nd < dist[v]:
                dist[v] = nd
                size = heap_push(hf, hs, size, nd, v)


@jit
def successor_ok(dx_e: float, dy_e: float, len_e: float, g_e: float, h_e: float, c: float, sn: float, gs: float,
                 incumbent: float, weight: float, lb: float, cos_turn: float, back: float, front: float,
                 half_w: float) -> bool:
    """Whether a state at g ``gs`` facing (``c``, ``sn``) = (cos, sin) of its heading may take edge e (offset
    ``dx_e``, ``dy_e``, length ``len_e``, its state's g ``g_e``, the heuristic ``h_e`` at its end): the turn and
    patch rules allow it and its lower bound could improve ``g_e`` and beat the ``incumbent``. ``weight`` …
    ``half_w``: ``astar_step``'s ``params``. Scalars only: array arguments would cost reference counting on every
    call (the A* step ran 2.5x slower with them)."""
    fwd = dx_e * c + dy_e * sn
    lat = dy_e * c - dx_e * sn
    if fwd < cos_turn * len_e or fwd < -back or fwd >= front or abs(lat) >= half_w:
        return False
    g_lb = gs + lb * len_e
    return g_lb < g_e and g_lb + weight * h_e < incumbent


@jit
def alloc_slots(states: np.ndarray, n: int, out_ptr: np.ndarray, node_of: np.ndarray, tptr: np.ndarray,
                tcost: np.ndarray, base_of: np.ndarray, kptr: np.ndarray, kcost: np.ndarray, bptr: np.ndarray,
                bdst: np.ndarray, gslot: np.ndarray, gcost: np.ndarray, ints: np.ndarray) -> bool:
    """Transition slots in ``tcost`` for those of ``states[:n]`` new to the table (``tptr`` −1), one per out edge
    of the state's node, NaN, then prefilled from the kept costs (``astar_step``'s arguments of those names);
    ``ints[6]``: slots used, ``ints[7]``: kept costs reused. False once ``tcost`` has no room for the next state
    (those before it keep their slots)."""
    for b in range(n):
        s = states[b]
        if tptr[s] >= 0:
            continue
        node = node_of[s]
        deg = out_ptr[node + 1] - out_ptr[node]
        if ints[6] + deg > len(tcost):
            return False
        off = ints[6]
        tptr[s] = off
        ints[6] += deg
        for k in range(deg):
            tcost[off + k] = np.nan
        sb = base_of[s]
        if sb >= 0 and kptr[sb] >= 0:
            bnode = bdst[sb]
            for k in range(bptr[bnode + 1] - bptr[bnode]):
                v = kcost[kptr[sb] + k]
                tcost[off + k] = v
                if not np.isnan(v):
                    ints[7] += 1
        if sb >= 0 and gslot[node] >= 0 and not np.isnan(gcost[sb]):
            tcost[off + gslot[node]] = gcost[sb]
            ints[7] += 1
    return True


@jit
def _lookahead(look: int, out_ptr: np.ndarray, dx: np.ndarray, dy: np.ndarray, length: np.ndarray,
               heading_of: np.ndarray, node_of: np.ndarray, h: np.ndarray, g: np.ndarray, expanded_g: np.ndarray,
               hf: np.ndarray, hs: np.ndarray, ints: np.ndarray, best: np.ndarray, tptr: np.ndarray,
               tcost: np.ndarray, base_of: np.ndarray, kptr: np.ndarray, kcost: np.ndarray, bptr: np.ndarray,
               bdst: np.ndarray, gslot: np.ndarray, gcost: np.ndarray, miss_s: np.ndarray, miss_e: np.ndarray,
               miss_d: np.ndarray, n_miss: int, params: np.ndarray) -> int:
    """``astar_step``'s lookahead: the missing transitions of up to ``look`` open states (live heap entries
    among the first ``4 · look``: the heap's top levels, the lowest f) that pass the same tests as a batch's
    would now, appended to ``miss_*`` after ``n_miss``; their slots marked −inf until the driver stores their
    costs (so a state met twice lists them once). The costs are the same whenever they are evaluated, so this
    changes which calls evaluate a transition, never a result. The new missing count."""
    weight, lb, cos_turn = params[0], params[1], params[2]
    back, front, half_w = params[3], params[4], params[5]
    taken = 0
    top = min(ints[0], 4 * look)
    for i in range(top):
        if taken >= look:
            break
        s = hs[i]
        f = hf[i]
        if f >= best[0] or g[s] >= expanded_g[s] or f > g[s] + weight * h[s] + 1e-9:
            continue  # stale, or past the incumbent
        if tptr[s] < 0 and not alloc_slots(hs[i:i + 1], 1, out_ptr, node_of, tptr, tcost, base_of, kptr, kcost,
                                           bptr, bdst, gslot, gcost, ints):
            break  # the table is full: no lookahead this time
        taken += 1
        node = node_of[s]
        c = np.cos(heading_of[s])
        sn = np.sin(heading_of[s])
        gs = g[s]
        for e in range(out_ptr[node], out_ptr[node + 1]):
            if not successor_ok(dx[e], dy[e], length[e], g[e], h[e], c, sn, gs, best[0], weight, lb, cos_turn,
                                back, front, half_w):
                continue
            slot = tptr[s] + e - out_ptr[node]
            if np.isnan(tcost[slot]):
                miss_s[n_miss] = s
                miss_e[n_miss] = e
                miss_d[n_miss] = np.arctan2(dy[e] * c - dx[e] * sn, dx[e] * c + dy[e] * sn)
                n_miss += 1
                tcost[slot] = -np.inf
    return n_miss


@jit
def astar_step(out_ptr: np.ndarray, dst: np.ndarray, dx: np.ndarray, dy: np.ndarray, length: np.ndarray,
               heading_of: np.ndarray, node_of: np.ndarray, h: np.ndarray, goal_ok: np.ndarray,
               g: np.ndarray, expanded_g: np.ndarray, parent: np.ndarray, step: np.ndarray,
               hf: np.ndarray, hs: np.ndarray, ints: np.ndarray, best: np.ndarray,
               tptr: np.ndarray, tcost: np.ndarray, base_of: np.ndarray, kptr: np.ndarray, kcost: np.ndarray,
               bptr: np.ndarray, bdst: np.ndarray, gslot: np.ndarray, gcost: np.ndarray, to_go: np.ndarray,
               batch_buf: np.ndarray,
               miss_s: np.ndarray, miss_e: np.ndarray, miss_d: np.ndarray, pass_b: np.ndarray, pass_e: np.ndarray,
               cand_g: np.ndarray, cand_p: np.ndarray, cand_c: np.ndarray, touch: np.ndarray, params: np.ndarray,
               max_batches: int) -> int:
    """Run A* batches until done, ``max_batches`` ran, or the driver must act; the status code.

    ``ints``: [heap size, batch size held in ``batch_buf``, resume flag, missing count, expansions, pushes,
    slots used in ``tcost``, transition costs reused from the kept ones, the held batch's successor count in
    ``pass_b``/``pass_e`` (−1: not scanned yet)].
    ``h`` (E+1,): the heuristic per state (``search.astar``: the node heuristic at each state's node, or a
    sharper admissible one). ``best``: [incumbent cost, incumbent state]. ``params``: [weight, lb per metre,
    cos(max turn), patch back, patch front, patch half width, batch, lookahead (open states whose missing
    transitions a ``NEED_COSTS`` of fewer than 4 × that many lists too, ``_lookahead``; 0: none)].
    ``tptr[s]``: offset of state s's transitions (one per out edge of its node, in CSR order) in ``tcost``, −1
    until allocated here (``NEED_SLOTS``: ``tcost`` is full, grow it).
    ``base_of`` (E+1,): a state's edge id in a kept (cached) roadmap or −1; ``kptr``/``kcost``: the kept costs
    per kept state (one slot per out edge of its node in the kept roadmap's CSR ``bptr``, ``bdst``), which
    prefill a new state's first slots; ``gslot`` (M,): the slot of each node's edge to the goal among its out
    edges, or −1, and ``gcost``: the kept cost of each kept state's transition along it (NaN: none), which
    prefills that slot (``alloc_slots``). ``to_go`` (E+1,): a known cost from each state on to the goal (+inf:
    none; ``search.astar``'s ``routes``, only with weight ≤ 1): a state reached at g lowers the incumbent cost
    ``best[0]`` to g + to_go (a hair above) without an incumbent state, a bound that prunes and changes no plan.
    ``cand_g``, ``cand_p``, ``cand_c``, ``touch``: (E+1,) scratch (``cand_g`` all +inf between calls);
    ``miss_*``, ``pass_*``: room for every transition of one batch.
    """
    weight, lb, cos_turn = params[0], params[1], params[2]
    back, front, half_w = params[3], params[4], params[5]
    batch = int(params[6])
    for _ in range(max_batches):
        if ints[2] == 0:  # pop a fresh batch
            nb = 0
            while ints[0] > 0 and nb < batch and hf[0] < best[0]:
                f = hf[0]
                s = hs[0]
                ints[0] = heap_pop(hf, hs, ints[0])
                if g[s] >= expanded_g[s] or f > g[s] + weight * h[s] + 1e-9:
                    continue  # stale entry, or already expanded with this g
                expanded_g[s] = g[s]
                batch_buf[nb] = s
                nb += 1
            ints[1] = nb
            ints[4] += nb
            if nb == 0:
                return DONE
        nb = ints[1]
        ints[2] = 1  # until relaxed, a return resumes this batch
        if ints[8] < 0:  # not scanned yet: slots, then the successors
            if not alloc_slots(batch_buf, nb, out_ptr, node_of, tptr, tcost, base_of, kptr, kcost, bptr, bdst,
                               gslot, gcost, ints):
                return NEED_SLOTS
            # successors: allowed by the turn and patch rules, not pruned by the lower bound; kept in
            # ``pass_b``/``pass_e`` (batch index, edge) for the relax below, which nothing before it changes
            n_miss = 0
            n_pass = 0
            for b in range(nb):
                s = batch_buf[b]
                node = node_of[s]
                c = np.cos(heading_of[s])
                sn = np.sin(heading_of[s])
                gs = g[s]
                for e in range(out_ptr[node], out_ptr[node + 1]):
                    if not successor_ok(dx[e], dy[e], length[e], g[e], h[e], c, sn, gs, best[0], weight, lb,
                                        cos_turn, back, front, half_w):
                        continue
                    pass_b[n_pass] = b
                    pass_e[n_pass] = e
                    n_pass += 1
                    if np.isnan(tcost[tptr[s] + e - out_ptr[node]]):
                        miss_s[n_miss] = s
                        miss_e[n_miss] = e
                        miss_d[n_miss] = np.arctan2(dy[e] * c - dx[e] * sn, dx[e] * c + dy[e] * sn)
                        n_miss += 1
            ints[8] = n_pass
            if n_miss > 0:
                look = int(params[7])
                if 0 < n_miss < 4 * look:  # a small evaluation: add the next open states' missing transitions
                    n_miss = _lookahead(look, out_ptr, dx, dy, length, heading_of, node_of, h, g, expanded_g, hf,
                                        hs, ints, best, tptr, tcost, base_of, kptr, kcost, bptr, bdst, gslot, gcost,
                                        miss_s, miss_e, miss_d, n_miss, params)
                ints[3] = n_miss
                return NEED_COSTS  # the driver stores every missing cost: the resume relaxes at once
        n_pass = ints[8]
        if ints[0] + n_pass >= len(hf):
            return NEED_HEAP
        # relax: the cheapest way into each successor among this batch's transitions (first one on ties)
        n_touch = 0
        for i in range(n_pass):
            s = batch_buf[pass_b[i]]
            e = pass_e[i]
            node = node_of[s]
            cost = tcost[tptr[s] + e - out_ptr[node]]
            gn = g[s] + cost
            if gn < cand_g[e]:
                if cand_g[e] == np.inf:
                    touch[n_touch] = e
                    n_touch += 1
                cand_g[e] = gn
                cand_p[e] = s
                cand_c[e] = cost
        touched = np.sort(touch[:n_touch])
        best_new = np.inf
        best_new_state = -1
        bound_new = np.inf
        for i in range(n_touch):
            e = touched[i]
            gn = cand_g[e]
            cand_g[e] = np.inf
            if not gn < g[e]:
                continue
            g[e] = gn
            parent[e] = cand_p[e]
            step[e] = cand_c[e]
            if to_go[e] < np.inf:  # a known way on to the goal from e: g + its cost bounds the optimum
                ub = gn + to_go[e]
                ub += 1e-9 * abs(ub) + 1e-12
                if ub < bound_new:
                    bound_new = ub
            if goal_ok[e]:
                if gn < best_new:
                    best_new = gn
                    best_new_state = e
                continue
            hv = h[e]
            if np.isfinite(hv):
                ints[0] = heap_push(hf, hs, ints[0], gn + weight * hv, e)
                ints[5] += 1
        if best_new < best[0]:
            best[0] = best_new
            best[1] = best_new_state
        if bound_new < best[0]:  # a bound, not an incumbent: best[1] stays
            best[0] = bound_new
        ints[2] = 0
        ints[8] = -1
    return CONTINUE


@jit
def kept_to_go(seeds: np.ndarray, in_ptr: np.ndarray, in_edge: np.ndarray, bsrc: np.ndarray, bptr: np.ndarray,
               kptr: np.ndarray, kcost: np.ndarray, depth: int, to_go: np.ndarray) -> None:
    """Lower ``to_go`` (a known cost from each base state on to the goal, +inf: none) over the kept transition
    costs (``kptr``/``kcost``, see ``astar_step``), ``depth`` steps back from the states ``seeds``: a state s
    whose kept transition into a state r costs c can reach the goal at c + to_go[r]. ``in_ptr``/``in_edge``:
    the base roadmap's incoming edges per node; ``bsrc``, ``bptr``: its edges' sources and CSR offsets."""
    front = seeds.copy()
    nxt = np.empty(len(to_go), np.int64)
    mark = np.zeros(len(to_go), np.bool_)
    for _ in range(depth):
        n = 0
        for r in front:
            u = bsrc[r]
            slot = r - bptr[u]
            for k in range(in_ptr[u], in_ptr[u + 1]):
                s = in_edge[k]
                p = kptr[s]
                if p < 0:
                    continue
                c = kcost[p + slot]
                if not c < np.inf:  # NaN (not evaluated) or +inf (dropped)
                    continue
                v = c + to_go[r]
                if v < to_go[s]:
                    to_go[s] = v
                    if not mark[s]:
                        mark[s] = True
                        nxt[n] = s
                        n += 1
        front = nxt[:n].copy()
        for i in range(n):
            mark[front[i]] = False


@jit
def fresh_keys(states: np.ndarray, f: np.ndarray, edge_key: np.ndarray, row: np.ndarray, store_row: np.ndarray,
               n_store: int, seen: np.ndarray, out_k: np.ndarray, out_f: np.ndarray) -> int:
    """The context keys of ``states`` (``edge_key``) not read yet (``row`` −1) nor stored (a key below
    ``n_store`` with ``store_row`` ≥ 0), each once, with the ``f`` of its first state, in ``out_k``/``out_f``;
    their number. ``seen`` (keys,): all False, and so again on return."""
    n = 0
    for i in range(len(states)):
        k = edge_key[states[i]]
        if row[k] >= 0 or seen[k] or (k < n_store and store_row[k] >= 0):
            continue
        seen[k] = True
        out_k[n] = k
        out_f[n] = f[i]
        n += 1
    for i in range(n):
        seen[out_k[i]] = False
    return n


@jit
def allowed_successors(states: np.ndarray, out_ptr: np.ndarray, dx: np.ndarray, dy: np.ndarray,
                       length: np.ndarray, heading_of: np.ndarray, node_of: np.ndarray, params: np.ndarray,
                       out_s: np.ndarray, out_e: np.ndarray, out_d: np.ndarray) -> int:
    """Every transition of ``states`` the turn and patch rules allow (``successor_ok`` with no bound to beat), in
    ``astar_step``'s order, with its turn as ``astar_step`` computes it: (state, edge, turn) rows written to
    ``out_*``; their number."""
    weight, lb, cos_turn = params[0], params[1], params[2]
    back, front, half_w = params[3], params[4], params[5]
    n = 0
    for b in range(len(states)):
        s = states[b]
        node = node_of[s]
        c = np.cos(heading_of[s])
        sn = np.sin(heading_of[s])
        for e in range(out_ptr[node], out_ptr[node + 1]):
            if not successor_ok(dx[e], dy[e], length[e], np.inf, 0.0, c, sn, 0.0, np.inf, weight, lb, cos_turn,
                                back, front, half_w):
                continue
            out_s[n] = s
            out_e[n] = e
            out_d[n] = np.arctan2(dy[e] * c - dx[e] * sn, dx[e] * c + dy[e] * sn)
            n += 1
    return n


@jit
def store_costs(states: np.ndarray, es: np.ndarray, cost: np.ndarray, tptr: np.ndarray, tcost: np.ndarray,
                out_ptr: np.ndarray, node_of: np.ndarray, base_of: np.ndarray, kptr: np.ndarray, kcost: np.ndarray,
                bptr: np.ndarray, bdst: np.ndarray, gslot: np.ndarray, gcost: np.ndarray, used: int,
                keep: bool) -> int:
    """Record evaluated transitions ``states[i]`` → ``es[i]`` costing ``cost[i]`` in a search's table (``tptr``,
    ``tcost``: slots per state in CSR ``out_ptr`` order at its node ``node_of``) and, with ``keep``, those between
    base states (``base_of`` ≥ 0) in the kept table (``kptr``, ``kcost``: slots per base state in the base CSR
    ``bptr`` at its node ``bdst``, NaN-filled on allocation from ``used``; the caller reserves the room), and
    those from a base state along its node's edge to the goal (``gslot``, see ``astar_step``) in ``gcost``. The
    slots used in ``kcost`` afterwards."""
    for i in range(len(states)):
        s = states[i]
        e = es[i]
        tcost[tptr[s] + e - out_ptr[node_of[s]]] = cost[i]
        if not keep:
            continue
        sb = base_of[s]
        eb = base_of[e]
        if sb < 0:
            continue
        if eb < 0:
            nd = node_of[s]
            if gslot[nd] == e - out_ptr[nd]:
                gcost[sb] = cost[i]
            continue
        node = bdst[sb]
        if kptr[sb] < 0:
            kptr[sb] = used
            for k in range(bptr[node + 1] - bptr[node]):
                kcost[used + k] = np.nan
            used += bptr[node + 1] - bptr[node]
        kcost[kptr[sb] + eb - bptr[node]] = cost[i]
    return used


@jit
def merge_insert(base: np.ndarray, ins: np.ndarray, tail: np.ndarray, pos: np.ndarray, out: np.ndarray) -> None:
    """``out`` = ``np.insert(base, pos, ins, axis=0)`` (each ``ins[k]`` before base row ``pos[k]``, ``pos`` sorted)
    followed by ``tail``, all 2-D (rows, columns): the rows of a roadmap field with a query's nodes inserted."""
    o = 0
    prev = 0
    for k in range(len(pos)):
        n = pos[k] - prev
        out[o:o + n] = base[prev:pos[k]]
        o += n
        prev = pos[k]
        out[o] = ins[k]
        o += 1
    n = base.shape[0] - prev
    out[o:o + n] = base[prev:]
    o += n
    out[o:o + tail.shape[0]] = tail


@jit
def eval_inputs(states: np.ndarray, es: np.ndarray, delta: np.ndarray, length: np.ndarray, obstacles: np.ndarray,
                edge_key: np.ndarray, row: np.ndarray, store_row: np.ndarray, n_store: int, own: np.ndarray,
                stored: np.ndarray, feats: np.ndarray, obst: np.ndarray, ctx: np.ndarray, pad: int, lo: int,
                hi: int) -> int:
    """The padded inputs of ``CostEvaluator.outputs`` in one pass: for the n transitions ``states[i]`` →
    ``es[i]`` turning ``delta[i]``, ``feats`` rows [length[es], delta] (columns 0-1, float32 casts; the caller
    writes sin and cos), ``obst`` rows ``obstacles[es]`` and ``ctx`` rows the context of each state's key
    (``edge_key``): ``stored[row]`` for a key below ``n_store`` (a stored context, read in place: ``row`` takes
    ``store_row``'s entry on first use), ``own[row]`` otherwise; rows n..pad−1 zero. Of ``ctx`` only columns
    [``lo``, ``hi``) are written: the caller's span of columns that may be nonzero in ``own`` and ``stored`` (the
    others are zero there and in ``ctx``). Returns the number of states whose context is missing (``row`` −1 and
    not stored), writing nothing else then."""
    n = len(es)
    missing = 0
    for i in range(n):
        k = edge_key[states[i]]
        if row[k] < 0:
            if k < n_store and store_row[k] >= 0:
                row[k] = store_row[k]
            else:
                missing += 1
    if missing:
        return missing
    for i in range(n):
        e = es[i]
        feats[i, 0] = length[e]
        feats[i, 1] = delta[i]
        obst[i, :] = obstacles[e]
        k = edge_key[states[i]]
        if k < n_store:
            ctx[i, lo:hi] = stored[row[k], lo:hi]
        else:
            ctx[i, lo:hi] = own[row[k], lo:hi]
    for i in range(n, pad):
        feats[i, :] = 0.0
        obst[i, :] = 0.0
        ctx[i, lo:hi] = 0.0
    return 0


@jit
def patches_nn(padded: np.ndarray, rows: int, cols: int, cx: np.ndarray, cy: np.ndarray, cs: np.ndarray,
               sn: np.ndarray, fwd: np.ndarray, left: np.ndarray, ground: np.ndarray) -> np.ndarray:
    """``s3d_shared.patch.extract_patches``'s nearest-cell lookup, the same float32 operations in one pass:
    (N, ROWS, COLS) float32. ``cx``, ``cy``: fractional column / row-from-bottom of each robot; ``cs``, ``sn``:
    cos, sin of its heading over the resolution; ``fwd``, ``left``: the patch's cell-centre offsets; ``ground``:
    the map height under each robot (all float32)."""
    n, nr, nc = len(cx), len(fwd), len(left)
    out = np.empty((n, nr, nc), np.float32)
    top = np.float32(rows - 1)
    for i in range(n):
        for r in range(nr):
            a_c = cx[i] + cs[i] * fwd[r]
            a_r = cy[i] + sn[i] * fwd[r]
            for c in range(nc):
                col = np.floor(a_c - sn[i] * left[c])
                rb = np.floor(a_r + cs[i] * left[c])
                ci = int(min(max(col, np.float32(-1.0)), np.float32(cols))) + 1
                ri = int(min(max(top - rb, np.float32(-1.0)), np.float32(rows))) + 1
                h = padded[ri, ci]
                out[i, r, c] = np.float32(0.0) if np.isnan(h) else h - ground[i]
    return out


@jit
def _cell(x: float, y: float, ox: float, oy: float, res: float, rows: int, cols: int) -> int:
    """``TerrainMap.lookup_index`` of one float32 point: its flat index into ``padded().ravel()`` (``ox``, ``oy``,
    ``res``: the map's origin and resolution, float32)."""
    c = np.floor((x - ox) / res)
    rb = np.floor((y - oy) / res)
    ci = int(min(max(c, np.float32(-1.0)), np.float32(cols))) + 1
    ri = int(min(max(np.float32(rows - 1) - rb, np.float32(-1.0)), np.float32(rows))) + 1
    return ri * (cols + 2) + ci


@jit
def _mx(cur: float, v: float) -> float:
    """numpy's ``max`` step (a NaN, once met, wins)."""
    return v if (v > cur or v != v) else cur


@jit
def _mn(cur: float, v: float) -> float:
    """numpy's ``min`` step (a NaN, once met, wins)."""
    return v if (v < cur or v != v) else cur


@jit
def _run_risers(d: np.ndarray, n: int, tan_steep: np.ndarray, sign: float, step: float, riser_min: float,
                stair_spacing: float, run_out: float, fcell: np.ndarray, s_gx: np.ndarray, s_gy: np.ndarray,
                ux: float, uy: float, cos2_tol: float,
                cos2_steep: float) -> tuple[float, float, float, float, float, float]:
    """The risers of one sign along a clamped profile's steps ``d[:n]`` (``traversal._risers_m`` for one row), a step
    steep where above ``tan_steep[:n]``: (largest riser, largest riser in a flight, shortest tread in a flight (inf
    without one), largest riser whose top lies less than ``run_out`` m before the end (up) or after the start
    (down), largest riser crossed off square: the surface gradient ``s_gx``, ``s_gy`` at the riser's middle sample
    ``fcell`` against (``ux``, ``uy``), cos² below ``cos2_tol``; the same below ``cos2_steep``)."""
    best, sb, tb, close, skew, skew2 = 0.0, 0.0, np.inf, 0.0, 0.0, 0.0
    in_run, pos, hgt = False, 0, 0.0
    have_prev, prev_pos, prev_h = False, 0, 0.0
    for j in range(n + 1):
        on = j < n and abs(d[j]) > tan_steep[j] and np.sign(d[j]) == sign
        if on:
            if not in_run:
                in_run, pos, hgt = True, j, 0.0
            hgt += abs(d[j])
            continue
        if not in_run:
            continue
        in_run = False
        if hgt < riser_min:
            continue
        best = max(best, hgt)
        dist = (n - j) * step if sign > 0 else pos * step
        if dist < run_out - step:
            close = max(close, hgt)
        k = fcell[pos + (j - pos) // 2]
        gx, gy = np.float64(s_gx[k]), np.float64(s_gy[k])
        dot = gx * ux + gy * uy
        if dot * dot < cos2_tol * (gx * gx + gy * gy):
            skew = max(skew, hgt)
        if dot * dot < cos2_steep * (gx * gx + gy * gy):
            skew2 = max(skew2, hgt)
        if have_prev:
            spacing = (pos - prev_pos) * step
            if spacing < stair_spacing:
                sb = max(sb, max(hgt, prev_h))
                tb = min(tb, spacing)
        have_prev, prev_pos, prev_h = True, pos, hgt
    return best, sb, tb, close, skew, skew2


@jit
def segment_nn(x0: np.ndarray, y0: np.ndarray, dx: np.ndarray, dy: np.ndarray, length: np.ndarray,
               zs: np.ndarray, ze: np.ndarray, mc: np.ndarray, mf: np.ndarray, tt: np.ndarray,
               flat_h: np.ndarray, fp_max: np.ndarray, fp_min: np.ndarray, fpw_max: np.ndarray, fpw_min: np.ndarray,
               s_gx: np.ndarray, s_gy: np.ndarray, s_mag: np.ndarray, s_rough: np.ndarray, geo: np.ndarray,
               rows: int, cols: int,
               c32: np.ndarray, c64: np.ndarray, out: np.ndarray, slopes: np.ndarray, nonflat: np.ndarray) -> None:
    """``traversal.segment_features``'s per-segment work, the same float32/float64 operations, one segment at a
    time (the numpy version does them in length-sorted chunks; a segment's features never depend on its chunk).

    ``x0``, ``y0``, ``length`` float64 (N,); ``dx``, ``dy`` (x1 − x0, y1 − y0 as float32), ``zs``, ``ze`` (heights
    under the ends) float32; ``mc``, ``mf``: coarse and fine sample counts; ``tt[m, :m]``: ``np.linspace(0, 1, m)``
    in float32; ``fp_*``: the footprint extrema (``fpw_*``: widened), ``s_*``: the surface grids (gx, gy, |g|,
    roughness), all flat over ``padded()``; ``c32``: gap depth, half width, flat span;
    ``c64``: tan(steep) , riser min, stair spacing, foot radius + resolution, resolution, climb run-out,
    cos²(oblique tolerance), cos²(steep oblique angle), the edge lines' offset beyond which a gap is oblique (m).
    Writes ``out`` (19, N) float32: climb up, climb down, gap, hurdle, deviation, deviation from the end, clear
    rise, riser up, riser down, stair up, stair down, min tread, riser up near the end, riser down near the start,
    riser up and riser down crossed off square, and far off square, gap crossed off square; ``slopes`` (5, N)
    float32: the maxima of along, −along, across, |g| and roughness away from risers (before arctan), and
    ``nonflat`` (N,) (where those and
    the risers were measured)."""
    gap_depth, half_w, flat_span = c32[0], c32[1], c32[2]
    ox, oy, res = geo[0], geo[1], geo[2]
    tan35, riser_min, stair_spacing, reach_m = c64[0], c64[1], c64[2], c64[3]
    n_seg = len(x0)
    cidx = np.empty(tt.shape[0], np.int64)
    near = np.zeros(tt.shape[0], np.bool_)
    raw = np.empty(tt.shape[0])
    d = np.empty(tt.shape[0])
    thr = np.empty(tt.shape[0])
    fcell = np.empty(tt.shape[0], np.int64)
    res64, width, run_out, cos2_tol, cos2_steep, gap_skew = c64[4], cols + 2, c64[5], c64[6], c64[7], c64[8]
    zero = np.float32(0.0)
    for i in range(n_seg):
        m = mc[i]
        a = np.float32(x0[i])
        b = np.float32(y0[i])
        ddx, ddy = dx[i], dy[i]
        z0, z1 = zs[i], ze[i]
        zlo = min(z0, z1) - gap_depth
        top = wtop = np.float32(-np.inf)
        hmin = wlow = np.float32(np.inf)
        pit = False
        for j in range(m):
            t = tt[m, j]
            k = _cell(a + ddx * t, b + ddy * t, ox, oy, res, rows, cols)
            cidx[j] = k
            lo = fp_min[k]
            top = _mx(top, fp_max[k])
            hmin = _mn(hmin, lo)
            wtop = _mx(wtop, fpw_max[k])
            wlow = _mn(wlow, fpw_min[k])
            if lo < zlo:
                pit = True
        zmax = max(z0, z1)
        v = z1 - z0
        out[0, i] = v if v > zero else zero
        v = z0 - z1
        out[1, i] = v if v > zero else zero
        v = top - zmax
        out[3, i] = v if v > zero else zero
        out[4, i] = max(wtop - z0, z0 - wlow)
        out[5, i] = max(wtop - z1, z1 - wlow)
        v = wtop - zmax
        out[6, i] = v if v > zero else zero
        nonflat[i] = (top - hmin) > flat_span
        nf = mf[i]
        if nonflat[i]:
            zfloor = min(z0, z1)
            step = length[i] / (nf - 1)
            hit = False
            for j in range(nf):
                t = tt[nf, j]
                k = _cell(a + ddx * t, b + ddy * t, ox, oy, res, rows, cols)
                fcell[j] = k
                h = flat_h[k]
                raw[j] = np.float64(zfloor if np.isnan(h) else h)
            for j in range(nf - 1):  # traversal._cell_distance: the rise is judged over the cells' distance
                dr = fcell[j + 1] // width - fcell[j] // width
                dc = fcell[j + 1] % width - fcell[j] % width
                thr[j] = tan35 * (res64 * np.hypot(np.float64(dr), np.float64(dc)))
            for j in range(m):
                near[j] = False
            reach = reach_m / max(length[i], 1e-9)
            for j in range(nf - 1):
                if abs(raw[j + 1] - raw[j]) > thr[j]:
                    hit = True
                    tj = j / (nf - 1)
                    lo_j = min(max(np.floor((tj - reach) * (m - 1)), 0.0), m - 1.0)
                    hi_j = min(max(np.ceil((tj + reach) * (m - 1)), 0.0), m - 1.0)
                    for q in range(int(lo_j), int(hi_j) + 1):
                        near[q] = True
            riser_up = riser_down = stair_up = stair_down = up_end = down_start = up_skew = down_skew = zero
            up_steep = down_steep = zero
            tread = np.float32(np.inf)
            ln = max(length[i], 1e-9)
            ux = np.float64(ddx) / ln
            uy = np.float64(ddy) / ln
            if hit:
                zf = np.float64(zfloor)
                for j in range(nf - 1):
                    d[j] = max(raw[j + 1], zf) - max(raw[j], zf)
                bu, su, tu, cu, ku, vu = _run_risers(d, nf - 1, thr, 1.0, step, riser_min, stair_spacing, run_out,
                                                     fcell, s_gx, s_gy, ux, uy, cos2_tol, cos2_steep)
                bd, sd, td, cd, kd, vd = _run_risers(d, nf - 1, thr, -1.0, step, riser_min, stair_spacing,
                                                     run_out, fcell, s_gx, s_gy, ux, uy, cos2_tol, cos2_steep)
                up_steep, down_steep = np.float32(vu), np.float32(vd)
                riser_up, stair_up, up_end, up_skew = np.float32(bu), np.float32(su), np.float32(cu), np.float32(ku)
                riser_down, stair_down = np.float32(bd), np.float32(sd)
                down_start, down_skew = np.float32(cd), np.float32(kd)
                tread = min(np.float32(tu), np.float32(td))
            out[7, i], out[8, i], out[9, i], out[10, i], out[11, i] = riser_up, riser_down, stair_up, stair_down, \
                tread
            out[12, i], out[13, i], out[14, i], out[15, i] = up_end, down_start, up_skew, down_skew
            out[16, i], out[17, i] = up_steep, down_steep
            m_up, m_down, m_across = -np.inf, -np.inf, -np.inf
            m_mag = m_rough = np.float32(-np.inf)
            for j in range(m):
                if near[j]:
                    m_up = _mx(m_up, 0.0)
                    m_down = _mx(m_down, 0.0)
                    m_across = _mx(m_across, 0.0)
                    m_mag = _mx(m_mag, zero)
                    m_rough = _mx(m_rough, zero)
                    continue
                k = cidx[j]
                gx = np.float64(s_gx[k])
                gy = np.float64(s_gy[k])
                along = gx * ux + gy * uy
                m_up = _mx(m_up, along)
                m_down = _mx(m_down, -along)
                m_across = _mx(m_across, abs(-gx * uy + gy * ux))
                m_mag = _mx(m_mag, s_mag[k])
                m_rough = _mx(m_rough, s_rough[k])
            slopes[0, i] = np.float32(m_up)
            slopes[1, i] = np.float32(m_down)
            slopes[2, i] = np.float32(m_across)
            slopes[3, i] = m_mag
            slopes[4, i] = m_rough
        else:
            out[7, i] = out[8, i] = out[9, i] = out[10, i] = out[12, i] = out[13, i] = out[14, i] = out[15, i] = zero
            out[16, i] = out[17, i] = zero
            out[11, i] = np.float32(np.inf)
        if pit:
            ln32 = np.float32(max(length[i], 1e-9))
            ux32 = ddx / ln32
            uy32 = ddy / ln32
            longest = 0
            first_l = first_r = -1
            for side in (-half_w, zero, half_w):
                run = 0
                for j in range(nf):
                    t = tt[nf, j]
                    px = a + ddx * t
                    py = b + ddy * t
                    h = flat_h[_cell(px - uy32 * side, py + ux32 * side, ox, oy, res, rows, cols)]
                    if np.isnan(h):
                        h = z0
                    if h < zlo:
                        run += 1
                        longest = max(longest, run)
                        if side < zero and first_l < 0:
                            first_l = j
                        elif side > zero and first_r < 0:
                            first_r = j
                    else:
                        run = 0
            step_g = length[i] / (nf - 1)
            out[2, i] = np.float32(longest * step_g)
            out[18, i] = zero
            if first_l >= 0 and first_r >= 0 and abs(first_l - first_r) * step_g > gap_skew:
                out[18, i] = out[2, i]
        else:
            out[2, i] = zero
            out[18, i] = zero
