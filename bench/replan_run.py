"""Closed-loop replanning against open loop, K trials per plan (issue 16), in process (executor + planner core).

    .venv/bin/python bench/replan_run.py [--maps long_horizon] [--trials 20] [--seed 5] [--max-replans 3]
                                         [--on timeout] [--deviation-m 1.0] [--out FILE]

Per map: the plan ``bench/execute_plans.py`` makes (S3D, predicted costs, w = 1, the map's objective and samples,
``--seed``). Trial k starts where trial k of a K-trial execution starts (``executor.start_poses``: trial 0 on the
start, the others up to 0.5 m off it, facing the start heading, each first approaching the start), but runs as
its own one-robot execution, so it can be held and continued: when its edge ends with a kind in ``--on``
(``timeout``; ``deviation`` with ``--deviation-m``), the planner core replans from the robot's pose (same map,
objective, samples and seed; a plan whose first waypoint repeats the one not reached, within 0.3 m, is planned
again with the next seed, up to 3 seeds; a pose the robot cannot stand on is replanned from the nearest free cell
within 0.75 m: ``s3d_planner.replan``'s rules) and the executor goes on from the robot's
MuJoCo state without a reset (``execute_plan(data=...)``), up to ``--max-replans`` times. A fall ends the trial.

Reported per map: the open-loop success of the usual K-robot batch (``bench/execute_plans.py``'s protocol: K
robots in one MuJoCo model), open loop = the one-robot trials whose first plan finished (the same physics as the
closed-loop trial up to its first failure), closed loop = the trials that finished after replanning, the replans
and their causes, planning time per replan, and the failures left. The service does the same over zenoh
(``ExecutionRequest.replan``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import collections  # noqa: E402
import dataclasses  # noqa: E402
import datetime as dt  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from s3d_planner.core.cache import MapCache  # noqa: E402
from s3d_planner.core.planner import PlanError, PlanQuery, plan  # noqa: E402
from s3d_planner.replan import nearest_free  # noqa: E402
from s3d_shared.capability import load_capability  # noqa: E402
from s3d_shared.costs.predicted import PredictedCostModel  # noqa: E402
from s3d_shared.executor import ExecConfig, execute_plan, robot_poses, start_data, start_poses  # noqa: E402
from s3d_shared.maps import BUILTIN_TASKS, builtin_maps  # noqa: E402
from s3d_shared.policy import load_policy  # noqa: E402
from s3d_shared.scene import build_scene  # noqa: E402

OBJECTIVE = {"min_energy": ("energy", 1000), "min_time": ("time", 1000), "long_horizon": ("time", 1400)}
AVOID_M, TRIES = 0.3, 3


def replan_from(terrain, cap, model, cache, q: PlanQuery, pose, avoid):
    """The plan from ``pose`` that does not go first to ``avoid`` (x, y) within AVOID_M (up to TRIES seeds); from
    the nearest free cell within ``replan.SNAP_M`` when the robot cannot stand at ``pose`` (``start_occupied``)."""
    r, start = None, tuple(float(v) for v in pose)
    for k in range(TRIES):
        try:
            r = plan(terrain, cap, model, dataclasses.replace(q, start=start, seed=q.seed + k), cache=cache)
        except PlanError as exc:
            snap = nearest_free(terrain, cap, start[0], start[1]) if exc.code == "start_occupied" else None
            if snap is None or start[:2] != tuple(float(v) for v in pose[:2]):
                raise
            start = (snap[0], snap[1], start[2])
            r = plan(terrain, cap, model, dataclasses.replace(q, start=start, seed=q.seed + k), cache=cache)
        w = r.waypoints[1]
        if avoid is None or math.hypot(w[0] - avoid[0], w[1] - avoid[1]) >= AVOID_M:
            break
    return r


def run_trial(terrain, scene, cap, model, cache, policy, q, wps, start, cfg, on, max_replans):
    """One trial, closed loop: [(status, failed edge)] per segment, the replan planning times (s)."""
    d = start_data(scene, [tuple(start)] + [tuple(w) for w in wps[1:]], cfg)
    segments, plan_s = [], []
    cur = wps
    while True:
        res = execute_plan(scene, cur, policy, cfg, data=d)
        tr = res.trials[0]
        segments.append((tr.status, tr.failed_edge))
        if tr.status not in on or len(segments) > max_replans:
            return segments, plan_s
        pose = robot_poses(scene, d)[0]
        nxt = cur[tr.failed_edge + 1] if tr.failed_edge is not None and tr.failed_edge >= 0 else None
        t0 = time.perf_counter()
        try:
            r = replan_from(terrain, cap, model, cache, q, pose, nxt)
        except PlanError as exc:
            segments.append((f"replan {exc.code}", None))
            return segments, plan_s
        plan_s.append(time.perf_counter() - t0)
        cur = r.waypoints


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", nargs="+", default=["long_horizon"], choices=list(OBJECTIVE))
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--max-replans", type=int, default=3)
    ap.add_argument("--on", nargs="+", default=["timeout"], choices=["timeout", "deviation"])
    ap.add_argument("--deviation-m", type=float, default=1.0)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    cap = load_capability()
    maps = builtin_maps(cap)
    model = PredictedCostModel.load()
    policy = load_policy()
    rows = [f"Closed-loop replanning vs open loop ({dt.date.today()}; K = {a.trials} trials per plan, seed {a.seed}, "
            f"replan on {' + '.join(a.on)}"
            + (f" (deviation > {a.deviation_m:g} m)" if "deviation" in a.on else "")
            + f", at most {a.max_replans} replans; predicted costs, committed policy)", "",
            "| map | plan waypoints | open loop, K-robot batch | open loop | closed loop | replans (causes) | "
            "trials replanned | "
            "planning s per replan (median) | failures left | wall s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name in a.maps:
        t_map = time.perf_counter()
        objective, samples = OBJECTIVE[name]
        start, goal = BUILTIN_TASKS[name]
        q = PlanQuery(start=start, goal=goal, objective=objective, samples=samples, seed=a.seed, time_budget_s=120.0)
        cache = MapCache()
        first = plan(maps[name], cap, model, q, cache=cache)
        wps = first.waypoints
        cfg = ExecConfig(trials=1, seed=a.seed, deviation_m=a.deviation_m if "deviation" in a.on else None)
        starts = start_poses(np.asarray(wps), ExecConfig(trials=a.trials, seed=a.seed))
        batch = execute_plan(maps[name], wps, policy, ExecConfig(trials=a.trials, seed=a.seed))
        scene = build_scene(maps[name], 1)
        n_open = n_closed = 0
        causes, left, times, replanned = collections.Counter(), collections.Counter(), [], 0
        for k in range(a.trials):
            segs, ps = run_trial(maps[name], scene, cap, model, cache, policy, q, wps, starts[k], cfg, set(a.on),
                                 a.max_replans)
            n_open += segs[0][0] == "finished"
            n_closed += segs[-1][0] == "finished"
            replanned += len(segs) > 1
            causes.update(s for s, _ in segs[:-1])
            times += ps
            if segs[-1][0] != "finished":
                left[f"{segs[-1][0]}@e{segs[-1][1]}" if segs[-1][1] is not None else segs[-1][0]] += 1
            print(f"{name} trial {k}: {segs} plan_s={[round(x, 2) for x in ps]}", flush=True)
        med = sorted(times)[len(times) // 2] if times else None
        rows.append(f"| {name} | {len(wps)} | {batch.n_success}/{a.trials} | {n_open}/{a.trials} | "
                    f"{n_closed}/{a.trials} | {sum(causes.values())} "
                    f"({', '.join(f'{n} {c}' for c, n in causes.items()) or '-'}) | {replanned} | "
                    f"{'-' if med is None else f'{med:.2f}'} | "
                    f"{', '.join(f'{n} {c}' for c, n in left.most_common()) or '-'} | "
                    f"{time.perf_counter() - t_map:.0f} |")
        print(rows[-1], flush=True)
    table = "\n".join(rows) + "\n"
    print(table)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
