"""``collect --world block|gap|hurdle``: the cost dataset of a policy (thesis 4.0.2, Fig 4.6).

For every generated task (R, S, G) (``waypoints.generate_tasks`` on each layout of ``worlds.make_world``) the shared
executor runs ``trials`` robots (10) dropped within 0.5 m of R; they walk R → S (the alignment leg, not measured) and
S → G (the measured edge). Per sample we store the local patch at S along ψ, the edge features, the obstacle
features of S → G, and per trial the edge's energy (Σ|τ·ω|Δt and signed), time and outcome; the summary is the
thesis's: success rate = successes / trials that started the edge (reached S), means over successful trials.

Storage: ``<out>/<world>/`` holds ``meta.json``, ``layout_<L>.npz`` (the map) and shards
``shard_L<L>_<j>.npz`` (columns below, ``np.load(allow_pickle=False)``). Shards are written atomically and skipped
when present, so an interrupted run resumes where it stopped (``--max-minutes`` stops cleanly between shards).
Shards are processed interleaved over layouts so that a run cut short still covers every layout.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import sys
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from s3d_shared.capability import CapabilitySpec, load_capability
from s3d_shared.costs.base import edge_features
from s3d_shared.patch import extract_patches
from s3d_shared.rules import COLLECT
from s3d_shared.traversal import segment_features

from .policy_id import policy_identity
from .waypoints import Tasks, generate_tasks
from .worlds import WORLD_KINDS, World, make_world

SCHEMA = "s3d.costdata/1"
#: the world of plan-like tasks on course-suite maps (``roadmap_tasks.py``)
COURSES = "courses"
#: Trial outcome codes of ``trial_status``.
STATUS_CODES = {"reached": 0, "fell": 1, "timeout": 2, "not_started": 3, "cancelled": 4}
#: Column descriptions (the datasheet prints them). N samples, K trials.
COLUMNS = {
    "layout": "(N,) int: world layout id (the train/val/test split unit)",
    "arena": "(N,) int: arena index in the layout",
    "size_m": "(N,) float: the arena's obstacle size (m; height of block/hurdle, width of gap; 0 = flat)",
    "cross": "(N,) bool: the task was generated to cross the obstacle",
    "reset": "(N, 2) m: reset point R (robots dropped within 0.5 m)",
    "start": "(N, 3) m, m, rad: start S and heading psi = heading(R -> S)",
    "goal": "(N, 2) m: goal G",
    "features": "(N, 4): edge features [d (m), delta (rad), sin delta, cos delta] of S -> G",
    "obstacles": "(N, 4) m: obstacle features [climb_up, climb_down, gap, hurdle] of S -> G",
    "patch": "(N, 40, 32) m: local patch at S along psi (s3d_shared.patch)",
    "n_trials": "(N,) int: robots run", "n_attempts": "(N,) int: robots that reached S and started the edge",
    "n_success": "(N,) int: robots that reached G",
    "success_rate": "(N,) float: n_success / n_attempts (NaN when no robot reached S)",
    "energy_j": "(N,) J: mean sum|tau*omega|dt of S -> G over successful robots (NaN if none)",
    "energy_j_std": "(N,) J", "energy_signed_j": "(N,) J: mean signed sum tau*omega dt (successful)",
    "time_s": "(N,) s: mean time S -> G over successful robots (NaN if none)", "time_s_std": "(N,) s",
    "trial_energy_j": "(N, K) J per robot (until reach/fall/timeout)", "trial_energy_signed_j": "(N, K) J",
    "trial_time_s": "(N, K) s per robot", "trial_status": f"(N, K) int8 outcome {STATUS_CODES}",
    "trial_yaw_err_rad": "(N, K) rad: robot yaw - psi when it reached S (NaN if it did not)",
}


@dataclass
class CollectConfig:
    """What to collect (units in the names)."""

    world: str
    layouts: int = 5
    tasks_per_arena: int = 10
    trials: int = 10
    seed: int = 0
    cross_fraction: float = 0.8
    require_heading: bool = False
    #: the rulebook's COLLECT preset (s3d_shared.rules); recorded in every shard's meta
    edge_timeout_base_s: float = COLLECT.edge_timeout_base_s
    edge_timeout_per_m_s: float = COLLECT.edge_timeout_per_m_s
    shard_size: int = 10
    sizes: list[float] | None = None
    #: ``world="courses"``: the folder of course JSON files (``bench/courses/generate.py``); one course per layout,
    #: ``tasks_per_arena`` tasks each, drawn from a roadmap (``roadmap_tasks.py``)
    courses_dir: str | None = None


def world_and_tasks(cfg: CollectConfig, layout: int, cap: CapabilitySpec) -> tuple[World, Tasks]:
    """The layout's world and its (deterministic, shuffled) task list."""
    if cfg.world == COURSES:
        from .roadmap_tasks import course_world, roadmap_tasks

        if not cfg.courses_dir:
            raise ValueError("world 'courses' needs courses_dir (--courses-dir)")
        world = course_world(cfg.courses_dir, layout)
        tasks = roadmap_tasks(world.terrain, cap, cfg.tasks_per_arena, seed=cfg.seed * 1000 + layout,
                              cross_fraction=cfg.cross_fraction)
    else:
        world = make_world(cfg.world, layout, cap, sizes=cfg.sizes, seed=cfg.seed)
        tasks = generate_tasks(world, cfg.tasks_per_arena, cap, seed=cfg.seed * 1000 + layout,
                               cross_fraction=cfg.cross_fraction)
    # a seeded shuffle: shards (and a run cut short) mix all arenas / obstacle sizes of the layout
    order = np.random.default_rng(cfg.seed * 1000 + layout + 7).permutation(len(tasks))
    return world, tasks.take(order)


def sample_inputs(world: World, tasks: Tasks, cap: CapabilitySpec) -> dict[str, np.ndarray]:
    """The model inputs of tasks: patches (N, 40, 32), features (N, 4), obstacles (N, 4)."""
    t = world.terrain
    s = tasks.start
    return {
        "patch": extract_patches(t, s[:, 0], s[:, 1], s[:, 2]),
        "features": edge_features(tasks.distance, tasks.delta),
        "obstacles": segment_features(t, s[:, 0], s[:, 1], tasks.goal[:, 0], tasks.goal[:, 1],
                                      cap.gap_depth_m).as_array().astype(np.float32),
    }


# ---- the per-process worker --------------------------------------------------------------------------------------
_CACHE: dict[str, Any] = {}


def _load_policy(path: str | None) -> Any:
    from s3d_shared.policy import MLPPolicy, ZeroPolicy

    if path is None or path == "zero":
        return ZeroPolicy()
    return MLPPolicy.load(path)


def run_task(scene: Any, plan: np.ndarray, policy: Any, cfg: CollectConfig, seed: int) -> dict[str, Any]:
    """Run one task's ``cfg.trials`` robots; returns the per-trial arrays of edge 1 (S -> G)."""
    from s3d_shared.executor import ExecConfig, ExecEvent, StepInfo, execute_plan
    from s3d_shared.geometry import wrap_angle
    from s3d_shared.observation import quat_yaw

    k = cfg.trials
    ec = ExecConfig.of(COLLECT, trials=k, seed=seed, require_heading=cfg.require_heading,
                       edge_timeout_base_s=cfg.edge_timeout_base_s, edge_timeout_per_m_s=cfg.edge_timeout_per_m_s)
    yaw_err = np.full(k, np.nan)
    pending: list[int] = []

    def on_event(ev: ExecEvent) -> None:
        if ev.kind == "waypoint_reached" and ev.waypoint == 1:
            pending.append(ev.trial)

    def on_step(info: StepInfo) -> None:
        if pending:
            yaw = quat_yaw(info.qpos[:, 3:7])
            for i in pending:
                yaw_err[i] = float(wrap_angle(yaw[i] - plan[1, 2]))
            pending.clear()

    res = execute_plan(scene, plan, policy, ec, on_step=on_step, on_event=on_event)
    e = np.array([tr.edges[1].energy_j for tr in res.trials])
    es = np.array([tr.edges[1].energy_signed_j for tr in res.trials])
    ts = np.array([tr.edges[1].time_s for tr in res.trials])
    st = np.array([STATUS_CODES.get(tr.edges[1].status, 4) for tr in res.trials], np.int8)
    return {"e": e, "es": es, "t": ts, "st": st, "yaw": yaw_err, "sim_s": res.sim_time_s}


def _summaries(e: np.ndarray, es: np.ndarray, t: np.ndarray, st: np.ndarray) -> dict[str, np.ndarray]:
    ok = st == STATUS_CODES["reached"]
    att = st != STATUS_CODES["not_started"]
    n_att = att.sum(axis=1)
    n_ok = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(n_att > 0, n_ok / np.maximum(n_att, 1), np.nan)

    def mean(v: np.ndarray) -> np.ndarray:
        s = np.where(ok, v, 0.0).sum(axis=1)
        return np.where(n_ok > 0, s / np.maximum(n_ok, 1), np.nan)

    def std(v: np.ndarray) -> np.ndarray:
        m = mean(v)
        s = np.where(ok, (v - m[:, None]) ** 2, 0.0).sum(axis=1)
        return np.where(n_ok > 0, np.sqrt(s / np.maximum(n_ok, 1)), np.nan)

    return {"n_trials": np.full(len(st), st.shape[1], np.int16), "n_attempts": n_att.astype(np.int16),
            "n_success": n_ok.astype(np.int16), "success_rate": rate.astype(np.float32),
            "energy_j": mean(e).astype(np.float32), "energy_j_std": std(e).astype(np.float32),
            "energy_signed_j": mean(es).astype(np.float32), "time_s": mean(t).astype(np.float32),
            "time_s_std": std(t).astype(np.float32)}


def run_shard(item: dict[str, Any]) -> dict[str, Any] | None:
    """Worker entry: run the tasks ``item["rows"]`` of one layout and write the shard file. None past the deadline."""
    if item.get("deadline") is not None and time.time() > item["deadline"]:
        return None
    cfg = CollectConfig(**item["cfg"])
    cap = CapabilitySpec.model_validate(item["cap"])
    # the world, its tasks and the scene depend on the whole config and spec, not only on the layout: a worker that
    # outlives one collection (a Ray worker does) must not reuse another collection's scene
    key = json.dumps([item["cfg"], item["cap"], item["layout"]], sort_keys=True, default=str)
    if _CACHE.get("key") != key:
        from s3d_shared.scene import build_scene

        world, tasks = world_and_tasks(cfg, item["layout"], cap)
        _CACHE.update(key=key, world=world, tasks=tasks, scene=build_scene(world.terrain, cfg.trials, mode="auto"))
    pkey = (item["policy"], item["policy_sha256"])  # the driver's hash: a file rewritten in place is a new policy
    if _CACHE.get("policy_key", "unset") != pkey:
        _CACHE["policy"] = _load_policy(item["policy"])
        _CACHE["policy_key"] = pkey
    world, tasks, scene, policy = _CACHE["world"], _CACHE["tasks"], _CACHE["scene"], _CACHE["policy"]
    rows = np.asarray(item["rows"], np.int64)
    sub = tasks.take(rows)
    plans = sub.plans()
    t0 = time.time()
    outs = [run_task(scene, plans[i], policy, cfg, seed=cfg.seed * 10_000_000 + item["layout"] * 100_000 + int(r))
            for i, r in enumerate(rows.tolist())]
    wall = time.time() - t0
    e, es, ts, st, yaw = (np.stack([o[k] for o in outs]) for k in ("e", "es", "t", "st", "yaw"))
    cols: dict[str, np.ndarray] = {
        "layout": np.full(len(rows), item["layout"], np.int16), "task": rows.astype(np.int32),
        "arena": sub.arena.astype(np.int16),
        "size_m": np.array([world.arenas[a].size_m for a in sub.arena], np.float32),
        "cross": sub.cross.astype(bool), "reset": sub.reset.astype(np.float32),
        "start": sub.start.astype(np.float32), "goal": sub.goal.astype(np.float32),
        **sample_inputs(world, sub, cap),
        **_summaries(e, es, ts, st),
        "trial_energy_j": e.astype(np.float32), "trial_energy_signed_j": es.astype(np.float32),
        "trial_time_s": ts.astype(np.float32), "trial_status": st, "trial_yaw_err_rad": yaw.astype(np.float32),
    }
    path = Path(item["path"])
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **cols)
    tmp.replace(path)
    return {"path": str(path), "n": len(rows), "wall_s": wall, "sim_s": float(sum(o["sim_s"] for o in outs))}


# ---- the driver --------------------------------------------------------------------------------------------------
class Progress:
    """A one-line progress bar with rate and ETA on stderr."""

    def __init__(self, total: int, label: str, stream: Any = None) -> None:
        self.total, self.label, self.done = total, label, 0
        self.t0 = time.time()
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = 0.0

    def update(self, n: int, force: bool = False) -> None:
        self.done += n
        now = time.time()
        if not force and not self.tty and now - self._last < 10.0 and self.done < self.total:
            return
        self._last = now
        el = now - self.t0
        rate = self.done / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        w = 30
        fill = int(w * self.done / max(self.total, 1))
        eta_s = f"{int(eta // 60)}m{int(eta % 60):02d}s" if np.isfinite(eta) else "?"
        msg = (f"[{self.label}] |{'#' * fill}{'.' * (w - fill)}| {self.done}/{self.total} samples "
               f"{rate:.2f}/s elapsed {int(el // 60)}m{int(el % 60):02d}s ETA {eta_s}")
        self.stream.write(("\r" + msg) if self.tty else (msg + "\n"))
        self.stream.flush()


def _meta_compat(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    keys = ("policy_sha256", "cfg", "capability")

    def norm(m: dict[str, Any], k: str) -> Any:  # where the course files lie is no part of what was collected
        v = m.get(k)
        return {a: b for a, b in v.items() if a != "courses_dir"} if k == "cfg" and isinstance(v, dict) else v

    return [k for k in keys if norm(old, k) != norm(new, k)]


def collect(cfg: CollectConfig, out_dir: str | Path, policy_path: str | Path | None, workers: int = 1,
            max_minutes: float | None = None, cap: CapabilitySpec | None = None, command: str = "",
            progress: bool = True, overwrite: bool = False, ray: str | None = None) -> dict[str, Any]:
    """Collect (or resume) the dataset of ``cfg.world`` under ``out_dir/<world>/``; returns a summary dict.

    ``policy_path`` None or ``"zero"`` uses the zero-action policy. ``workers`` processes run shards in parallel;
    ``ray``: a Ray address (``s3d_trainer.fanout``) runs each shard as a Ray task instead (the tasks write their
    shards to ``out_dir`` and read the policy from ``policy_path``, so a cluster needs them on a shared filesystem;
    ``local`` starts a private instance of ``workers`` CPUs here).
    Refuses to resume a folder made with another policy, config or capability spec unless ``overwrite``.
    """
    if cfg.world not in (*WORLD_KINDS, COURSES):
        raise ValueError(f"unknown world {cfg.world!r}")
    cap = cap or load_capability()
    wdir = Path(out_dir) / cfg.world
    wdir.mkdir(parents=True, exist_ok=True)
    pid = policy_identity(policy_path)
    meta_new = {"schema": SCHEMA, "world": cfg.world, "policy": pid["id"], "policy_sha256": pid["sha256"],
                "policy_info": pid, "cfg": asdict(cfg), "capability": cap.model_dump(), "columns": COLUMNS}
    meta_path = wdir / "meta.json"
    if meta_path.is_file():
        old = json.loads(meta_path.read_text())
        bad = _meta_compat(old, meta_new)
        if bad and not overwrite:
            raise RuntimeError(f"{wdir} was collected with a different {', '.join(bad)}; use --overwrite "
                               "(deletes its shards) or another --out")
        if bad:
            for p in wdir.glob("shard_*.npz"):
                p.unlink()
            old = {}
        meta_new["collection_wall_s"] = float(old.get("collection_wall_s", 0.0))
        meta_new["runs"] = old.get("runs", [])
    else:
        meta_new["collection_wall_s"] = 0.0
        meta_new["runs"] = []
    items: list[dict[str, Any]] = []
    per_layout: list[list[dict[str, Any]]] = []
    layouts_info = []
    for layout in range(cfg.layouts):
        world, tasks = world_and_tasks(cfg, layout, cap)
        np.savez_compressed(wdir / f"layout_{layout}.npz", heights=world.terrain.heights,
                            resolution=np.float64(world.terrain.resolution),
                            origin=np.asarray(world.terrain.origin, np.float64))
        layouts_info.append({"layout": layout, "tasks": len(tasks), "map_file": f"layout_{layout}.npz",
                             "shape": list(world.terrain.shape),
                             "arenas": [{"index": a.index, "size_m": a.size_m, "bounds": [a.x0, a.x1, a.y0, a.y1],
                                         "rect": a.rect, "z_m": a.z_m} for a in world.arenas]})
        mine = []
        for j, lo in enumerate(range(0, len(tasks), cfg.shard_size)):
            path = wdir / f"shard_L{layout}_{j:04d}.npz"
            if path.is_file():
                continue
            mine.append({"cfg": asdict(cfg), "cap": cap.model_dump(), "layout": layout,
                         "rows": list(range(lo, min(lo + cfg.shard_size, len(tasks)))), "path": str(path),
                         "policy": None if policy_path is None else str(policy_path),
                         "policy_sha256": pid["sha256"]})
        per_layout.append(mine)
    # interleave layouts (a run cut short still covers all of them)
    for j in range(max((len(m) for m in per_layout), default=0)):
        for m in per_layout:
            if j < len(m):
                items.append(m[j])
    meta_new["layouts"] = layouts_info
    meta_new["total_tasks"] = int(sum(li["tasks"] for li in layouts_info))
    meta_path.write_text(json.dumps(meta_new, indent=2))
    deadline = time.time() + 60.0 * max_minutes if max_minutes else None
    for it in items:
        it["deadline"] = deadline
    todo = sum(len(it["rows"]) for it in items)
    bar = Progress(todo, f"collect {cfg.world}") if progress else None
    t0 = time.time()
    done_n, sim_s, skipped = 0, 0.0, 0
    for res in _run_items(items, workers, ray):
        if res is None:
            skipped += 1
            continue
        done_n += res["n"]
        sim_s += res["sim_s"]
        if bar:
            bar.update(res["n"])
    if bar:
        bar.update(0, force=True)
        sys.stderr.write("\n")
    wall = time.time() - t0
    meta_new["collection_wall_s"] = float(meta_new["collection_wall_s"] + wall)
    meta_new["runs"].append({"finished_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
                             "samples": done_n, "wall_s": round(wall, 1), "sim_s": round(sim_s, 1),
                             "workers": workers, "ray": ray, "command": command,
                             "stopped_by_deadline_shards": skipped})
    meta_path.write_text(json.dumps(meta_new, indent=2))
    n_have = sum(1 for _ in wdir.glob("shard_*.npz"))
    return {"world": cfg.world, "dir": str(wdir), "new_samples": done_n, "wall_s": wall, "sim_s": sim_s,
            "shards": n_have, "pending_shards": skipped, "policy": pid["id"]}


def _run_items(items: list[dict[str, Any]], workers: int, ray: str | None = None) -> Iterable[dict[str, Any] | None]:
    if ray:
        from s3d_trainer.fanout import ray_map_unordered

        yield from ray_map_unordered(run_shard, items, ray, num_cpus=max(workers, 1))
        return
    if workers <= 1:
        for it in items:
            yield run_shard(it)
        return
    import multiprocessing as mp

    # keep one layout per worker where possible: chunks of consecutive items share scenes less when interleaved,
    # so each worker builds scenes lazily and caches the last one (building is cheap: ~10 ms)
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers, initializer=_worker_init) as pool:
        yield from pool.imap_unordered(run_shard, items)


def _worker_init() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")


# ---- reading ----------------------------------------------------------------------------------------------------
def load_dataset(root: str | Path, worlds: Iterable[str] | None = WORLD_KINDS) -> dict[str, np.ndarray]:
    """All shards under ``root/<world>/`` concatenated, plus a ``world`` column (N,) str; empty worlds skipped.

    ``worlds=None`` reads every sub-folder (the obstacle worlds, ``courses`` and logged executions alike). Only the
    columns every shard has are kept (shards of other sources may carry more)."""
    if worlds is None:
        worlds = sorted(p.name for p in Path(root).iterdir() if p.is_dir()) if Path(root).is_dir() else []
    shards: list[tuple[str, dict[str, np.ndarray]]] = []
    for w in worlds:
        for f in sorted((Path(root) / w).glob("shard_*.npz")):
            with np.load(f, allow_pickle=False) as z:
                shards.append((w, {k: z[k] for k in z.files}))
    if not shards:
        return {}
    common = set.intersection(*(set(c) for _, c in shards))
    out = {k: _concat(k, [c[k] for _, c in shards]) for k in sorted(common)}
    out["world"] = np.concatenate([np.full(len(c["layout"]), w, dtype="<U16") for w, c in shards])
    return out


def load_datasets(roots: Iterable[str | Path]) -> dict[str, np.ndarray]:
    """The union of every root's shards (``load_dataset(root, None)``); a world kind's layouts from different
    roots stay apart (the second root's ids are shifted past the first's), so the split by layout holds."""
    parts = [d for d in (load_dataset(r, None) for r in roots) if d]
    if not parts:
        return {}
    common = set.intersection(*(set(d) for d in parts))
    offset: dict[str, int] = {}
    for d in parts:
        lay = d["layout"].astype(np.int32)
        for w in np.unique(d["world"]):
            m = d["world"] == w
            lay[m] += offset.get(str(w), 0)
            offset[str(w)] = int(lay[m].max()) + 1
        d["layout"] = lay
    return {k: _concat(k, [d[k] for d in parts]) for k in sorted(common)}


def _concat(key: str, arrays: list[np.ndarray]) -> np.ndarray:
    """Concatenate one column; per-trial columns (N, K) of different K are padded to the largest K (status
    ``not_started``, values NaN), which every summary column already counts that way."""
    if key.startswith("trial_") and len({a.shape[1] for a in arrays}) > 1:
        k = max(a.shape[1] for a in arrays)
        fill = STATUS_CODES["not_started"] if key == "trial_status" else np.nan
        arrays = [np.pad(a, ((0, 0), (0, k - a.shape[1])), constant_values=fill) for a in arrays]
    return np.concatenate(arrays)
