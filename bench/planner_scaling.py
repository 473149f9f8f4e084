"""Planner scaling (issue 14): cold and warm plans × map size, against the planner as it was before the caches.

    .venv/bin/python bench/planner_scaling.py [--sizes 10 20 30 50] [--seeds 2] [--replans 3]
                                              [--reference 1274a2f] [--out bench/results/planner_scaling.md]
    (also ``bench/planner.py --scaling``)

Maps: the course suite's ``clutter`` family, level 1 (walls and boxes), 0.05 m cells, generator seed 0, at each
size; start and goal its first pair; samples 1000 (10 m), 2000 (20 m), 3000 (30 m), 5000 (50 m). Learned cost
model (``models/predictors``), objective energy, w = 1, 32 heading bins; one torch / BLAS thread.
Rows per size, medians over planner seeds 0..N-1:

- **reference cold**: the planner at ``--reference`` (default 1274a2f, the last commit before issue 14), run
  from a ``git archive`` of that commit in a subprocess of its own, on the same maps;
- **cold**: today's planner, first plan on the map (a fresh ``MapCache``: roadmap, contexts, transitions all
  built);
- **warm replan**: the same map and cache after one plan, a new start 0.3–1.0 m from the previous one (random
  direction, same heading and goal), ``--replans`` of them, each on the cache the previous ones left; each is
  then planned again, untimed, on a fresh cache (``warm = uncached``: the same waypoints, and the same cost to
  float32 rounding, 1e-6 relative: on some CPUs BLAS and oneDNN round a row differently in another batch size).

Times are wall clock and, beside them, the process's CPU time (``time.process_time``; one torch / BLAS thread,
numba single-threaded), which a loaded machine inflates much less than the wall clock.

Both planners get the map's derived grids (masks, footprint extrema) precomputed, as a registered map has them.
Each (planner, size) runs in a fresh process, which first plans once on a small map untimed (numba loads the
compiled kernels from its disk cache, or compiles them: ``jit_s``); ``peak_mib`` is that process's peak RSS.
``cost Δ`` is the cold plan's objective cost against the reference's on the same seed: the roadmaps differ only
where the start and goal edges are measured in a batch of their own (``roadmap.insert_nodes``), so the costs
are close, not equal (equality with caches is what ``tests/planner/test_cache.py`` proves).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import math
import platform
import resource
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = {10: 1000, 20: 2000, 30: 3000, 40: 4000, 50: 5000}
REFERENCE = "1274a2f"


def write_map(size: int, path: Path) -> None:
    sys.path.insert(0, str(ROOT / "bench"))
    from courses.families import make_course

    c = make_course("clutter", 1, float(size), 0, 2)
    s, g = c.pairs[0]
    np.savez(path, heights=c.heights, start=np.array(s), goal=np.array(g))


def worker(map_path: str, samples: int, seeds: int, replans: int, cached: bool) -> dict[str, Any]:
    """Plan in this process (the reference tree or today's, per ``sys.path``); the measurements as a dict."""
    import torch

    torch.set_num_threads(1)
    from s3d_planner.core.planner import PlanQuery, plan
    from s3d_planner.store import warm
    from s3d_shared.capability import load_capability
    from s3d_shared.costs.predicted import PredictedCostModel
    from s3d_shared.maps import MapCanvas
    from s3d_shared.terrain import TerrainMap

    cap = load_capability()
    model = PredictedCostModel.load()
    t0 = time.perf_counter()
    tiny = warm(MapCanvas(4.0, 4.0).build("tiny"), cap)
    plan(tiny, cap, model, PlanQuery(start=(0.5, 0.5, 0.0), goal=(3.5, 3.5), samples=60))
    jit_s = time.perf_counter() - t0
    d = np.load(map_path)
    terrain = warm(TerrainMap(d["heights"], 0.05, name="clutter"), cap)
    start, goal = tuple(float(v) for v in d["start"]), tuple(float(v) for v in d["goal"])
    out: dict[str, Any] = {"jit_s": jit_s, "cold": [], "warm": [], "cold_cpu": [], "warm_cpu": [], "cost": [],
                           "cold_stats": [], "warm_costs": []}
    for seed in range(seeds):
        q = PlanQuery(start=start, goal=goal, samples=samples, seed=seed, time_budget_s=300.0)
        if cached:
            from s3d_planner.core.cache import MapCache

            cache = MapCache()
            t0, c0 = time.perf_counter(), time.process_time()
            r = plan(terrain, cap, model, q, cache=cache)
            out["cold"].append(time.perf_counter() - t0)
            out["cold_cpu"].append(time.process_time() - c0)
            rng = np.random.default_rng(seed)
            sx, sy, sh = start
            for _ in range(replans):
                a, dist = rng.uniform(0, 2 * np.pi), rng.uniform(0.3, 1.0)
                nx, ny = sx + dist * np.cos(a), sy + dist * np.sin(a)
                q2 = PlanQuery(start=(nx, ny, sh), goal=goal, samples=samples, seed=seed, time_budget_s=300.0)
                t0, c0 = time.perf_counter(), time.process_time()
                try:
                    r2 = plan(terrain, cap, model, q2, cache=cache)
                except Exception as exc:  # noqa: BLE001 (a moved start may be occupied: try another)
                    out.setdefault("replan_errors", []).append(str(exc)[:80])
                    continue
                out["warm"].append(time.perf_counter() - t0)
                out["warm_cpu"].append(time.process_time() - c0)
                out["warm_costs"].append(r2.objective_cost)
                fresh = plan(terrain, cap, model, q2)  # untimed: the same query on a fresh cache
                out.setdefault("warm_equal", []).append(fresh.waypoints == r2.waypoints
                                                        and math.isclose(fresh.objective_cost, r2.objective_cost,
                                                                         rel_tol=1e-6))
                sx, sy = nx, ny
            out["cache_mib"] = cache.nbytes / 2**20
        else:
            t0, c0 = time.perf_counter(), time.process_time()
            r = plan(terrain, cap, model, q)
            out["cold"].append(time.perf_counter() - t0)
            out["cold_cpu"].append(time.process_time() - c0)
        out["cost"].append(r.objective_cost)
        out["cold_stats"].append({k: r.stats[k] for k in ("sampling_s", "node_generation_s", "cost_evaluation_s",
                                                          "search_s", "expansions", "edges")})
    out["peak_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def reference_tree(rev: str, where: Path) -> Path:
    """``git archive`` of ``rev``'s services/planner and shared into ``where``; the folder."""
    tar = where / "ref.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(tar), rev, "services/planner", "shared"], check=True)
    with tarfile.open(tar) as t:
        t.extractall(where / "ref", filter="data")
    return where / "ref"


def run_worker(map_path: Path, samples: int, seeds: int, replans: int, cached: bool,
               pythonpath: list[Path] | None) -> dict[str, Any]:
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join(str(p) for p in pythonpath)
        env["S3D_MODELS_DIR"] = str(ROOT / "models")
    cmd = [sys.executable, __file__, "--worker", str(map_path), str(samples), str(seeds), str(replans),
           "1" if cached else "0"]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=str(ROOT))
    if res.returncode != 0:
        raise RuntimeError(res.stderr[-3000:])
    return json.loads(res.stdout.strip().splitlines()[-1])


def med(v: list[float]) -> float:
    return statistics.median(v) if v else float("nan")


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| map | samples | edges | reference cold (s) | cold (s) | warm replan (s) | CPU: reference cold / cold / "
             "warm (s) | cold / reference | cost Δ vs reference | warm = uncached | peak MiB (ref / new) | "
             "caches MiB | jit load (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ref, new = r["reference"], r["new"]
        dc = [abs(a - b) / b for a, b in zip(new["cost"], ref["cost"])]
        eq = new.get("warm_equal", [])
        lines.append(
            f"| {r['size']}×{r['size']} m | {r['samples']} | {int(med([s['edges'] for s in new['cold_stats']]))} | "
            f"{med(ref['cold']):.3f} | {med(new['cold']):.3f} | {med(new['warm']):.3f} "
            f"({min(new['warm']):.3f}–{max(new['warm']):.3f}) | "
            f"{med(ref.get('cold_cpu', [])):.3f} / {med(new.get('cold_cpu', [])):.3f} / "
            f"{med(new.get('warm_cpu', [])):.3f} | "
            f"{med(new['cold']) / med(ref['cold']):.2f} | {100 * max(dc):.1g} % | {sum(eq)}/{len(eq)} | "
            f"{ref['peak_mib']:.0f} / {new['peak_mib']:.0f} | {new.get('cache_mib', 0):.0f} | {new['jit_s']:.2f} |")
    return "\n".join(lines)


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    area = [r["size"] ** 2 for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for label, key, which in (("reference, cold", "reference", "cold"), ("cached planner, cold", "new", "cold"),
                              ("cached planner, warm replan", "new", "warm")):
        ys = [med(r[key][which]) for r in rows]
        lo = [min(r[key][which]) for r in rows]
        hi = [max(r[key][which]) for r in rows]
        ax.errorbar(area, ys, yerr=[np.subtract(ys, lo), np.subtract(hi, ys)], marker="o", capsize=3, label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("map area (m²)")
    ax.set_ylabel("plan time (s)")
    ax.set_title("S3D planner: time against map area (clutter, learned costs, w = 1)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="planner scaling: cold/warm x map size vs the pre-cache planner")
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 30, 50])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--replans", type=int, default=3)
    ap.add_argument("--reference", default=REFERENCE)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "planner_scaling.md")
    ap.add_argument("--note", default=None, help="machine note for the report")
    ap.add_argument("--worker", nargs=5, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        mp, samples, seeds, replans, cached = a.worker
        print(json.dumps(worker(mp, int(samples), int(seeds), int(replans), cached == "1")))
        return 0
    rows = []
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        ref = reference_tree(a.reference, Path(tmp))
        for size in a.sizes:
            mp = Path(tmp) / f"clutter{size}.npz"
            write_map(size, mp)
            samples = SAMPLES.get(size, 1000 * size // 10)
            r_ref = run_worker(mp, samples, a.seeds, 0, False, [ref / "services/planner", ref / "shared"])
            r_new = run_worker(mp, samples, a.seeds, a.replans, True, None)
            rows.append({"size": size, "samples": samples, "reference": r_ref, "new": r_new})
            print(table(rows).splitlines()[-1], flush=True)
    load = os.getloadavg()
    head = [f"# Planner scaling (issue 14) — {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}", "",
            f"`.venv/bin/python bench/planner_scaling.py --sizes {' '.join(map(str, a.sizes))} --seeds {a.seeds} "
            f"--replans {a.replans} --reference {a.reference}`", "",
            f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load average at the start "
            f"{load0[0]:.1f} / {load0[1]:.1f} / {load0[2]:.1f}, at the end "
            f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}." + (f" {a.note}" if a.note else ""),
            "Medians over seeds (warm: over seeds × replans, with min–max). Method: `bench/planner_scaling.py`'s "
            "docstring.", ""]
    text = "\n".join(head) + table(rows) + "\n"
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(text)
    a.out.with_suffix(".json").write_text(json.dumps(rows, indent=1))
    plot(rows, a.out.with_suffix(".png"))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
