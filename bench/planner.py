"""Planner benchmark: the built-in maps × seeds × planner configurations, plus the OMPL PRM* reference.

    .venv/bin/python bench/planner.py [--quick] [--seeds 5] [--out bench/results/planner.md] [--png out/bench]
                                      [--no-ompl] [--note "machine note"]
    .venv/bin/python bench/planner.py --scaling [planner_scaling.py's options]   (issue 14: cold/warm × map
                                      size against the pre-cache planner, with the scaling PNG)

Maps and objectives: ``min_energy`` (10×10 m, 1000 samples, energy), ``min_time`` (10×10 m, 1000 samples, time),
``long_horizon`` (15×20 m, 1400 samples, time), start and goal from ``s3d_shared.maps.BUILTIN_TASKS``.
Configurations: S3D with the analytical model at w = 1 and w = 2, S3D with the predicted (CNN + MLP) model at
w = 1 and w = 2, and the obstacle-avoidance baseline (analytical, w = 1); seeds 0..N-1.
Per configuration: median and max of the stats columns of ``PlanResult.stats`` (sampling, node generation, cost
evaluation, search, total seconds), median expansions, the median total predicted cost in the objective's unit,
the median path length, and the process's peak RSS after the configuration (``resource.getrusage``; the process
peak so far, so an upper bound of that configuration's own peak).

OMPL PRM* (the ``ompl`` PyPI wheel) on the same maps and sample count as the obstacle-avoidance reference: R^2
(x, y) within the map, the validity checker is our free-space mask (``s3d_planner.core.sampling.free_mask``), the
motion validator our baseline's flat-ground segment test (``segment_features`` + ``traversable(baseline=True)``),
objective path length. The roadmap is grown to exactly ``samples`` milestones (``growRoadmap`` with a milestone
count condition), then ``solve`` extracts the roadmap's shortest path. Python callbacks are timed apart.

Heading quantisation: predicted w = 1 on ``min_energy`` with ``heading_bins = 32`` (the default) vs ``0`` (exact
headings); both chosen paths are re-evaluated with exact-heading patches, so the difference is what quantising
costs in path quality.

Timing notes: single-threaded (``torch.set_num_threads(1)``, BLAS threads 1), as the service plans. One untimed
warm-up plan per map fills the map's cached masks (free space, obstacle edges) as a long-running service has them
for its built-in and stored maps; everything else (sampling, roadmap, costs, search) is measured per plan.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime as dt
import math
import platform
import resource
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from s3d_planner.core.planner import PlanError, PlanQuery, PlanResult, plan
from s3d_planner.core.sampling import free_mask
from s3d_shared.capability import CapabilitySpec, load_capability
from s3d_shared.costs.analytical import AnalyticalCostModel
from s3d_shared.costs.base import edge_features
from s3d_shared.costs.predicted import PredictedCostModel
from s3d_shared.geometry import wrap_angle
from s3d_shared.maps import BUILTIN_TASKS, builtin_maps
from s3d_shared.patch import extract_patches
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import segment_features, traversable

ROOT = Path(__file__).resolve().parents[1]
#: (map, samples, objective)
MAPS = (("min_energy", 1000, "energy"), ("min_time", 1000, "time"), ("long_horizon", 1400, "time"))
UNIT = {"energy": "J", "time": "s"}
TIME_COLS = (("sampling_s", "sampling"), ("node_generation_s", "node gen"), ("cost_evaluation_s", "cost eval"),
             ("search_s", "search"), ("total_s", "total"))


@dataclass(frozen=True)
class Config:
    planner: str       # "s3d" | "obstacle_avoidance"
    model: str         # "analytical" | "predicted"
    weight: float
    heading_bins: int = 32

    @property
    def label(self) -> str:
        name = "S3D" if self.planner == "s3d" else "obstacle avoidance"
        return f"{name}, {self.model}, w={self.weight:g}"


CONFIGS = (Config("s3d", "analytical", 1.0), Config("s3d", "analytical", 2.0), Config("s3d", "predicted", 1.0),
           Config("s3d", "predicted", 2.0), Config("obstacle_avoidance", "analytical", 1.0))


@dataclass
class Run:
    """One plan: stats, costs and path length; ``error`` is the PlanError code when it failed."""

    seed: int
    stats: dict[str, Any] = field(default_factory=dict)
    cost: float = math.nan
    energy_j: float = math.nan
    time_s: float = math.nan
    length_m: float = math.nan
    waypoints: list[tuple[float, float, float]] = field(default_factory=list)
    error: str | None = None


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far (MiB; Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def path_length(waypoints: list[tuple[float, float, float]] | np.ndarray) -> float:
    w = np.asarray(waypoints, dtype=np.float64)
    if len(w) < 2:
        return 0.0
    return float(np.hypot(np.diff(w[:, 0]), np.diff(w[:, 1])).sum())


def run_plan(terrain: TerrainMap, cap: CapabilitySpec, model: Any, cfg: Config, name: str, samples: int,
             objective: str, seed: int) -> Run:
    start, goal = BUILTIN_TASKS[name]
    q = PlanQuery(start=start, goal=goal, objective=objective, planner=cfg.planner,
                  heuristic_weight=cfg.weight, samples=samples, seed=seed, heading_bins=cfg.heading_bins,
                  time_budget_s=120.0)
    try:
        res: PlanResult = plan(terrain, cap, model, q)
    except PlanError as exc:
        return Run(seed=seed, error=exc.code)
    t = res.totals
    return Run(seed=seed, stats=dict(res.stats), cost=float(res.objective_cost), energy_j=t["energy_j"],
               time_s=t["time_s"], length_m=path_length(res.waypoints), waypoints=list(res.waypoints))


def exact_path_cost(terrain: TerrainMap, cap: CapabilitySpec, model: Any, waypoints: list[tuple[float, float, float]],
                    objective: str) -> float:
    """The objective cost of a path with every transition's patch at its exact heading (no quantisation)."""
    w = np.asarray(waypoints, dtype=np.float64)
    x0, y0, h0 = w[:-1, 0], w[:-1, 1], w[:-1, 2]
    x1, y1, h1 = w[1:, 0], w[1:, 1], w[1:, 2]
    feats = edge_features(np.hypot(x1 - x0, y1 - y0), wrap_angle(h1 - h0))
    obst = segment_features(terrain, x0, y0, x1, y1, cap.gap_depth_m).as_array()
    c = model.costs(extract_patches(terrain, x0, y0, h0), feats, obst)
    return float(np.sum(c.energy_j if objective == "energy" else c.time_s))


def heading_sensitivity(terrain: TerrainMap, cap: CapabilitySpec, model: Any, n_nodes: int = 200,
                        bins: int = 32, seed: int = 0) -> tuple[float, float]:
    """How much the model's energy of a fixed 1 m straight step changes with the patch heading.

    Over ``n_nodes`` random free points: (median over points of (max − min) / mean across 128 headings,
    median of the largest relative change between a heading and the heading half a bin (π / bins) away).
    Near 0 means the patch hardly matters to the model, so quantising headings cannot change much.
    """
    rng = np.random.default_rng(seed)
    free = free_mask(terrain, cap)
    rr, cc = np.nonzero(free)
    pick = rng.choice(len(rr), size=min(n_nodes, len(rr)), replace=False)
    x, y = terrain.cell_centre(rr[pick], cc[pick])
    k = 128
    heads = -np.pi + np.arange(k) * (2 * np.pi / k)
    half = np.pi / bins
    e = np.zeros((2, k, len(x)))
    for lo in range(0, k, 8):  # 8 headings (× 2 × n_nodes patches) at a time: bounded memory
        hs = heads[lo:lo + 8]
        hx = np.concatenate([np.repeat(hs, len(x)), np.repeat(hs + half, len(x))])
        px, py = np.tile(x, 2 * len(hs)), np.tile(y, 2 * len(hs))
        feats = edge_features(np.ones(len(hx)), np.zeros(len(hx)))
        c = model.costs(extract_patches(terrain, px, py, hx), feats, np.zeros((len(hx), 4), np.float32))
        e[:, lo:lo + len(hs)] = c.energy_j.reshape(2, len(hs), len(x))
    spread = (e[0].max(axis=0) - e[0].min(axis=0)) / e[0].mean(axis=0)
    step = (np.abs(e[1] - e[0]) / e[0]).max(axis=0)
    return float(np.median(spread)), float(np.median(step))


# ---- OMPL PRM* --------------------------------------------------------------------------------------------------
def ompl_available() -> str | None:
    """None when the ompl wheel imports, else the reason it does not."""
    try:
        from ompl import base as _ob  # noqa: F401
        from ompl import geometric as _og  # noqa: F401
    except Exception as exc:  # ImportError or a broken binary wheel
        return f"{type(exc).__name__}: {exc}"
    return None


@dataclass
class OmplRun:
    solved: bool
    plan_s: float
    callback_s: float
    milestones: int
    edges: int
    motion_checks: int
    length_m: float
    waypoints: np.ndarray


def ompl_prmstar(terrain: TerrainMap, cap: CapabilitySpec, samples: int, start: tuple[float, float],
                 goal: tuple[float, float], max_extra_s: float = 20.0) -> OmplRun:
    """PRM* with ``samples`` milestones (plus start and goal) under our baseline's validity and motion tests."""
    from ompl import base as ob
    from ompl import geometric as og

    free = free_mask(terrain, cap)
    rows, cols = free.shape
    res = terrain.resolution
    ox, oy = terrain.origin
    x0, x1, y0, y1 = terrain.extent
    acc = {"t": 0.0, "motions": 0}

    def valid(s) -> bool:  # the free-space mask, nearest cell (as s3d_planner.core.sampling.in_mask)
        t = time.perf_counter()
        c = int(math.floor((s[0] - ox) / res))
        r = rows - 1 - int(math.floor((s[1] - oy) / res))
        ok = 0 <= r < rows and 0 <= c < cols and bool(free[r, c])
        acc["t"] += time.perf_counter() - t
        return ok

    class FlatGroundMotion(ob.MotionValidator):
        """Our obstacle-avoidance baseline's segment test: flat ground within the step tolerance."""

        def checkMotion(self, s1, s2, *rest) -> bool:  # noqa: N802 (OMPL's name)
            t = time.perf_counter()
            acc["motions"] += 1
            f = segment_features(terrain, np.array([s1[0]]), np.array([s1[1]]), np.array([s2[0]]),
                                 np.array([s2[1]]), cap.gap_depth_m)
            ok = bool(traversable(f, cap, baseline=True)[0])
            acc["t"] += time.perf_counter() - t
            return ok

    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, x0)
    bounds.setHigh(0, x1)
    bounds.setLow(1, y0)
    bounds.setHigh(1, y1)
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(valid)
    mv = FlatGroundMotion(si)
    si.setMotionValidator(mv)
    si.setup()
    s, g = si.allocState(), si.allocState()
    s[0], s[1] = start
    g[0], g[1] = goal
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(s, g)
    objective = ob.PathLengthOptimizationObjective(si)
    pdef.setOptimizationObjective(objective)
    planner = og.PRMstar(si)
    planner.setProblemDefinition(pdef)
    planner.setup()

    t0 = time.perf_counter()
    # 1) a solve that terminates at once only adds start and goal to the roadmap; 2) grow the roadmap to
    # `samples` more milestones in this thread (a Python termination condition must not run in PRM's solution
    # thread, which cannot take the GIL while solve() holds it); 3) with any path accepted, solve() extracts the
    # shortest start-goal path of the roadmap (a few milestones may be added while its solution thread looks).
    planner.solve(ob.plannerAlwaysTerminatingCondition())
    target = planner.milestoneCount() + samples
    planner.growRoadmapPtc(ob.PlannerTerminationCondition(lambda: planner.milestoneCount() >= target))
    objective.setCostThreshold(ob.Cost(math.inf))
    planner.solve(ob.timedPlannerTerminationCondition(max_extra_s))
    plan_s = time.perf_counter() - t0
    solved = bool(pdef.hasExactSolution())
    wps = np.zeros((0, 2))
    length = math.nan
    if solved:
        path = pdef.getSolutionPath()
        wps = np.array([[path.getState(i)[0], path.getState(i)[1]] for i in range(path.getStateCount())])
        length = float(path.length())
    out = OmplRun(solved=solved, plan_s=plan_s, callback_s=acc["t"], milestones=planner.milestoneCount(),
                  edges=planner.edgeCount(), motion_checks=acc["motions"], length_m=length, waypoints=wps)
    planner.clear()
    return out


# ---- tables -----------------------------------------------------------------------------------------------------
def med(values: list[float]) -> float:
    v = [x for x in values if not (isinstance(x, float) and math.isnan(x))]
    return float(np.median(v)) if v else math.nan


def fmt(v: float, digits: int = 3) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def machine_note(extra: str | None) -> list[str]:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = "?"
    lines = [f"- date: {dt.datetime.now(dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}, commit {commit}",
             f"- machine: {cpu}, {len(os.sched_getaffinity(0))} cores usable, "
             f"{os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES') / 2**30:.0f} GiB RAM, no GPU",
             f"- load average at start: {' / '.join(f'{x:.2f}' for x in os.getloadavg())} (1 / 5 / 15 min)",
             f"- python {platform.python_version()}, numpy {np.__version__}, torch {torch.__version__} "
             f"({torch.get_num_threads()} thread)"]
    if extra:
        lines.append(f"- note: {extra}")
    return lines


def config_table(name: str, samples: int, objective: str, results: dict[Config, list[Run]],
                 rss: dict[Config, float]) -> list[str]:
    unit = UNIT[objective]
    head = ("| planner | solved | " + " | ".join(f"{c} s (med / max)" for _, c in TIME_COLS)
            + f" | expansions | nodes | cost ({objective}, {unit}) | energy J | time s | length m | peak RSS MiB |")
    out = [f"\n### {name} ({samples} samples, objective {objective})\n", head,
           "|" + "---|" * (head.count("|") - 1)]
    for cfg, runs in results.items():
        ok = [r for r in runs if r.error is None]
        cells = [cfg.label, f"{len(ok)}/{len(runs)}"]
        for key, _ in TIME_COLS:
            vals = [r.stats[key] for r in ok]
            cells.append(f"{fmt(med(vals))} / {fmt(max(vals) if vals else math.nan)}")
        cells += [fmt(med([r.stats["expansions"] for r in ok]), 0), fmt(med([r.stats["nodes"] for r in ok]), 0),
                  fmt(med([r.cost for r in ok]), 2), fmt(med([r.energy_j for r in ok]), 1),
                  fmt(med([r.time_s for r in ok]), 2), fmt(med([r.length_m for r in ok]), 2), fmt(rss[cfg], 0)]
        errors = sorted({r.error for r in runs if r.error})
        if errors:
            cells[1] += f" ({', '.join(errors)})"
        out.append("| " + " | ".join(cells) + " |")
    return out


def write_png(path: Path, terrain: TerrainMap, name: str, runs: dict[str, np.ndarray]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x0, x1, y0, y1 = terrain.extent
    fig, ax = plt.subplots(figsize=(6, 6 * (y1 - y0) / (x1 - x0) + 0.6))
    im = ax.imshow(terrain.heights, extent=(x0, x1, y0, y1), cmap="terrain", origin="upper")
    fig.colorbar(im, ax=ax, label="height (m)", shrink=0.8)
    for label, w in runs.items():
        if len(w):
            ax.plot(w[:, 0], w[:, 1], lw=1.6, label=label)
    (sx, sy, _), (gx, gy) = BUILTIN_TASKS[name]
    ax.plot([sx], [sy], "go", ms=7)
    ax.plot([gx], [gy], "r*", ms=11)
    ax.set_title(f"{name} (seed 0)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---- main -------------------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--scaling" in argv:  # the scaling rows live in their own module (they run planners in subprocesses)
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import planner_scaling

        return planner_scaling.main([v for v in argv if v != "--scaling"])
    ap = argparse.ArgumentParser(description="S3D planner benchmark (prints markdown tables)")
    ap.add_argument("--quick", action="store_true", help="2 seeds (same maps, sample counts and configurations)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 (default 5, --quick 2)")
    ap.add_argument("--out", type=Path, default=None, help="also write the tables to this markdown file")
    ap.add_argument("--png", type=Path, default=None, help="folder for one PNG per map with the seed-0 paths")
    ap.add_argument("--no-ompl", action="store_true", help="skip the OMPL PRM* reference")
    ap.add_argument("--note", default=None, help="machine note for the report (e.g. a background job)")
    a = ap.parse_args(argv)
    seeds = list(range(a.seeds if a.seeds is not None else (2 if a.quick else 5)))
    torch.set_num_threads(1)

    cap = load_capability()
    maps = builtin_maps(cap)
    models = {"analytical": AnalyticalCostModel.load(cap=cap), "predicted": PredictedCostModel.load()}
    lines = ["# Planner benchmark", "", *machine_note(a.note),
             f"- seeds {seeds[0]}..{seeds[-1]} per configuration; times in seconds from `PlanResult.stats`; "
             "single-threaded; one untimed warm-up plan per map (fills the map's cached masks)",
             f"- capability: {'PROVISIONAL' if cap.provisional else 'measured'} ({cap.source})"]
    for k, m in models.items():
        info = m.info()
        lines.append(f"- {k} cost model: {'PROVISIONAL' if info['provisional'] else 'trained'} ({info['source']})")
    print("\n".join(lines), flush=True)

    all_results: dict[str, dict[Config, list[Run]]] = {}
    for name, samples, objective in MAPS:
        terrain = maps[name]
        run_plan(terrain, cap, models["analytical"], CONFIGS[0], name, samples, objective, seed=10_000)  # warm-up
        run_plan(terrain, cap, models["predicted"], CONFIGS[3], name, samples, objective, seed=10_000)
        results: dict[Config, list[Run]] = {}
        rss: dict[Config, float] = {}
        for cfg in CONFIGS:
            results[cfg] = [run_plan(terrain, cap, models[cfg.model], cfg, name, samples, objective, s)
                            for s in seeds]
            rss[cfg] = peak_rss_mib()
        all_results[name] = results
        table = config_table(name, samples, objective, results, rss)
        print("\n".join(table), flush=True)
        lines += table

    # heading quantisation: 32 bins vs exact headings, predicted w=1 on min_energy
    name, samples, objective = MAPS[0]
    terrain, model = maps[name], models["predicted"]
    q_rows = ["\n### Heading quantisation (predicted, w=1, min_energy): 32 heading bins vs exact headings\n",
              "| seed | cost 32 bins (search) J | cost 32 bins, path re-evaluated exactly J | cost exact J | "
              "exact-path re-evaluation check J | difference % | total s 32 bins | total s exact | "
              "patches 32 bins | patches exact |", "|" + "---|" * 10]
    diffs, t32, t0s = [], [], []
    binned = all_results[name][CONFIGS[2]]
    for r32 in binned:
        rx = run_plan(terrain, cap, model, Config("s3d", "predicted", 1.0, heading_bins=0), name, samples,
                      objective, r32.seed)
        if r32.error or rx.error:
            q_rows.append(f"| {r32.seed} | {r32.error or ''} {rx.error or ''} |" + " |" * 9)
            continue
        c32 = exact_path_cost(terrain, cap, model, r32.waypoints, objective)
        cx = exact_path_cost(terrain, cap, model, rx.waypoints, objective)
        d = 100.0 * (c32 - rx.cost) / rx.cost
        diffs.append(d)
        t32.append(r32.stats["total_s"])
        t0s.append(rx.stats["total_s"])
        q_rows.append(f"| {r32.seed} | {r32.cost:.2f} | {c32:.2f} | {rx.cost:.2f} | {cx - rx.cost:+.2e} | {d:+.2f} | "
                      f"{r32.stats['total_s']:.3f} | {rx.stats['total_s']:.3f} | {r32.stats['patches_encoded']} | "
                      f"{rx.stats['patches_encoded']} |")
    if diffs:
        q_rows.append(f"\nMedian: quantised path costs {med(diffs):+.2f} % vs the exact optimum (max "
                      f"{max(diffs):+.2f} %); median total {med(t32):.3f} s with 32 bins vs {med(t0s):.3f} s exact.")
    planner_peak_mib = peak_rss_mib()  # every plan of the benchmark has run by now
    spread, step = heading_sensitivity(terrain, cap, model)
    q_rows.append(f"Patch sensitivity of this predictor (energy of a 1 m straight step at 200 random free points): "
                  f"median spread over headings {100 * spread:.2f} % of its mean, median largest change across "
                  f"half a bin (π/32) {100 * step:.3f} %. A small spread means the comparison cannot show much"
                  + (": rerun it once the trained predictor is in models/." if model.info().get("provisional")
                     else "."))
    print("\n".join(q_rows), flush=True)
    lines += q_rows

    # OMPL PRM*
    why = None if not a.no_ompl else "skipped (--no-ompl)"
    why = why or ompl_available()
    ompl_paths: dict[str, np.ndarray] = {}
    o_rows = ["\n### OMPL PRM* reference (obstacle-avoidance setting, path length objective)\n"]
    if why:
        o_rows.append(f"OMPL unavailable: {why}")
    else:
        from importlib.metadata import version

        from ompl import util as ou

        ou.setLogLevel(ou.LOG_WARN)
        ou.RNG.setSeed(1)  # once per process: the runs below draw successive seeds from it (reproducible)
        o_rows += [f"ompl {version('ompl')} wheel; the runs draw successive seeds from `RNG.setSeed(1)`. "
                   "Validity: our free-space mask; motion: our "
                   "baseline's flat-ground segment test (Python callbacks); milestones = samples + start + goal. "
                   "Our baseline minimises its objective (not length) with the turn ≤ 120°, 0.5–2.5 m edge and "
                   "local-patch rules; PRM* minimises length with straight edges of any length.\n",
                   "| map | samples | solved | PRM* plan s (med / max) | of which Python callbacks s (med) | "
                   "motion checks (med) | milestones | roadmap edges (med) | PRM* length m (med / max) | "
                   "our baseline length m (med) | S3D analytical w=1 length m (med) | our baseline total s (med) |",
                   "|" + "---|" * 12]
        for name, samples, _ in MAPS:
            (sx, sy, _), goal = BUILTIN_TASKS[name]
            runs = [ompl_prmstar(maps[name], cap, samples, (sx, sy), goal) for _ in seeds]
            ok = [r for r in runs if r.solved]
            if runs and runs[0].solved:
                ompl_paths[name] = runs[0].waypoints
            base = [r for r in all_results[name][CONFIGS[4]] if r.error is None]
            s3d = [r for r in all_results[name][CONFIGS[0]] if r.error is None]
            o_rows.append(
                f"| {name} | {samples} | {len(ok)}/{len(runs)} | {fmt(med([r.plan_s for r in runs]))} / "
                f"{fmt(max(r.plan_s for r in runs))} | {fmt(med([r.callback_s for r in runs]))} | "
                f"{fmt(med([r.motion_checks for r in runs]), 0)} | {fmt(med([r.milestones for r in runs]), 0)} | "
                f"{fmt(med([r.edges for r in runs]), 0)} | {fmt(med([r.length_m for r in ok]), 2)} / "
                f"{fmt(max((r.length_m for r in ok), default=math.nan), 2)} | "
                f"{fmt(med([r.length_m for r in base]), 2)} | {fmt(med([r.length_m for r in s3d]), 2)} | "
                f"{fmt(med([r.stats['total_s'] for r in base]))} |")
    o_rows.append(f"\nPeak RSS: {planner_peak_mib:.0f} MiB after all plans; {peak_rss_mib():.0f} MiB for the whole "
                  "process (incl. the patch-sensitivity probe and OMPL).")
    print("\n".join(o_rows), flush=True)
    lines += o_rows

    # the targets (10×10 m with 1000 samples; 15×20 m with 1400 samples; 2 GB)
    def total_med(name: str, cfg: Config) -> float:
        return med([r.stats["total_s"] for r in all_results[name][cfg] if r.error is None])

    ten = [n for n, _, _ in MAPS if n != "long_horizon"]
    checks = [
        ("predicted w=1, 10×10 m, median total ≤ 1.0 s (aim 0.5 s)", max(total_med(n, CONFIGS[2]) for n in ten), 1.0),
        ("predicted w=2, 10×10 m, median total ≤ 0.3 s", max(total_med(n, CONFIGS[3]) for n in ten), 0.3),
        ("15×20 m, 1400 samples, median total ≤ 3 s (every S3D configuration)",
         max(total_med("long_horizon", c) for c in CONFIGS[:4]), 3.0),
        ("peak memory ≤ 2 GB (process peak after all plans)", planner_peak_mib / 1024.0, 2.0),
    ]
    c_rows = ["\n### Targets (issue 2)\n", "| target | measured (worst map) | |", "|---|---|---|"]
    for label, value, limit in checks:
        unit = "GiB" if "memory" in label else "s"
        c_rows.append(f"| {label} | {value:.3f} {unit} | {'met' if value <= limit else 'MISSED'} |")
    c_rows.append(f"\nLoad average at the end: {' / '.join(f'{x:.2f}' for x in os.getloadavg())}.")
    print("\n".join(c_rows), flush=True)
    lines += c_rows

    if a.png:
        for name, _, _ in MAPS:
            paths = {cfg.label: np.asarray(all_results[name][cfg][0].waypoints)[:, :2]
                     for cfg in (CONFIGS[0], CONFIGS[2], CONFIGS[4]) if all_results[name][cfg][0].error is None}
            if name in ompl_paths:
                paths["OMPL PRM* (length)"] = ompl_paths[name]
            write_png(a.png / f"{name}.png", maps[name], name, paths)
        print(f"\nPNGs in {a.png}", flush=True)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text("\n".join(lines) + "\n")
        print(f"wrote {a.out}", flush=True)
    return 0


if __name__ == "__main__":
    rc = main()
    sys.stdout.flush()
    sys.stderr.flush()
    # The ompl wheel's nanobind bindings print reference-leak reports at interpreter shutdown (its Python
    # subclasses of OMPL classes); everything is written and flushed by now, so skip the finaliser.
    os._exit(rc)
