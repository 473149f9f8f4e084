"""Where and how policies fall on the rough-ground target cell (issue 11: ±5 cm, 8 m of waypoints with 45° turns).

    python bench/rough_falls.py --policy default models/policy-next/policy.npz [--seeds 100 101 102] [--trials 30]

For each policy, the cell's map (``evaluate.real_cell_map_and_plan``) at each seed, executed ``--trials`` times
under the CAPABILITY-like executor defaults; for every fall or time-out: the waypoint being approached, the
distance past the last reached waypoint (m), and the trunk's mean speed (m/s) and |yaw rate| (rad/s) over the
0.5 s before it, and its peak speed (m/s) and peak |pitch| (deg) over the 1 s before it. The summary gives the
share of falls within 1 m past a waypoint (the turns), the median speed before a fall against the median speed over
all running steps (and the same for |yaw rate|), the 90th percentile of the speed over all running steps, the share
of those steps above 2 m/s, and the median peak speed and |pitch| before a fall (a nose-first trip at a sprint reads
as a high peak speed with a pitch well under the 57° fall limit, the fall being the trunk box touching the ground).
The plan's legs are 1.6 m, so 1 m past a waypoint covers 62 % of the path after waypoint 0. Deterministic for a
seed on one machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import collections
import datetime as dt
import json
from pathlib import Path

import numpy as np

from s3d_shared.executor import ExecConfig, execute_plan
from s3d_shared.go1.state import roll_pitch
from s3d_sim.policies import policy_label, resolve_policy
from s3d_trainer.evaluate import real_cell_map_and_plan

WINDOW_STEPS = 25  # 0.5 s at the 50 Hz control rate
PEAK_STEPS = 50  # 1 s: the window of the peak speed and pitch before a fall
SPRINT_MPS = 2.0


def run_policy(name: str, seeds: list[int], trials: int, amp: float) -> dict:
    """Falls and speeds of one policy over the seeds' maps."""
    policy = resolve_policy(None, default=name)
    falls: list[dict] = []
    speeds: list[float] = []
    yaw_rates: list[float] = []
    n = ok = 0
    for seed in seeds:
        tmap, plan = real_cell_map_and_plan("rough_m", amp, seed)
        hist: dict[int, collections.deque] = collections.defaultdict(lambda: collections.deque(maxlen=PEAK_STEPS))

        def on_step(s, hist=hist) -> None:
            sp = np.hypot(s.qvel[:, 0], s.qvel[:, 1])
            pitch = np.abs(roll_pitch(s.qpos[:, 3:7])[1])
            for k in np.flatnonzero(s.active):
                hist[k].append((sp[k], abs(s.qvel[k, 5]), s.qpos[k, 0], s.qpos[k, 1], int(s.waypoint_index[k]),
                                pitch[k]))
            speeds.extend(sp[s.active].tolist())
            yaw_rates.extend(np.abs(s.qvel[s.active, 5]).tolist())

        events: list = []
        res = execute_plan(tmap, plan, policy, ExecConfig(trials=trials, seed=seed), on_step=on_step,
                           on_event=events.append)
        n += res.n_trials
        ok += res.n_success
        for e in events:
            if e.kind not in ("fell", "timeout") or not hist[e.trial]:
                continue
            peak = np.array(hist[e.trial], dtype=np.float64)
            h = peak[-WINDOW_STEPS:]
            wi = int(h[-1, 4])
            prev = plan[max(wi - 1, 0)]
            falls.append({"seed": seed, "trial": e.trial, "kind": e.kind, "reason": e.reason, "time_s": e.time_s,
                          "waypoint": wi, "past_waypoint_m": float(np.hypot(h[-1, 2] - prev[0], h[-1, 3] - prev[1])),
                          "speed_mps": float(h[:, 0].mean()), "yaw_rate_rps": float(h[:, 1].mean()),
                          "peak_speed_mps": float(peak[:, 0].max()),
                          "peak_pitch_deg": float(np.rad2deg(peak[:, 5].max()))})
    fell = [f for f in falls if f["kind"] == "fell"]
    return {
        "policy": name, "label": policy_label(name), "runs": n, "success": ok, "falls": falls,
        "fell": len(fell), "timeouts": len(falls) - len(fell),
        "fell_within_1m_past_waypoint": sum(f["past_waypoint_m"] <= 1.0 and f["waypoint"] > 0 for f in fell),
        "median_speed_before_fall_mps": float(np.median([f["speed_mps"] for f in fell])) if fell else None,
        "median_speed_mps": float(np.median(speeds)) if speeds else None,
        "median_yaw_rate_before_fall_rps": float(np.median([f["yaw_rate_rps"] for f in fell])) if fell else None,
        "median_yaw_rate_rps": float(np.median(yaw_rates)) if yaw_rates else None,
        "p90_speed_mps": float(np.percentile(speeds, 90)) if speeds else None,
        "share_above_2mps": float(np.mean(np.asarray(speeds) > SPRINT_MPS)) if speeds else None,
        "median_peak_speed_before_fall_mps": float(np.median([f["peak_speed_mps"] for f in fell])) if fell else None,
        "median_peak_pitch_before_fall_deg": float(np.median([f["peak_pitch_deg"] for f in fell])) if fell else None,
    }


def fmt(v: float | None, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", nargs="+", default=["default"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[100, 101, 102])
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--amp", type=float, default=0.05, help="roughness amplitude (m)")
    ap.add_argument("--out", type=Path, default=None, help="write the table here (markdown) and beside it .json")
    a = ap.parse_args()
    rows = [run_policy(p, a.seeds, a.trials, a.amp) for p in a.policy]
    lines = [f"# Falls on rough ground ±{a.amp:g} m ({dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC)", "",
             f"`python bench/rough_falls.py --policy {' '.join(a.policy)} --seeds {' '.join(map(str, a.seeds))} "
             f"--trials {a.trials}`", "",
             "| policy | success | falls | of them ≤ 1 m past a waypoint | time-outs | median speed before a fall "
             "(m/s) | median speed, all steps (m/s) | median \\|yaw rate\\| before a fall / all steps (rad/s) "
             "| p90 speed, all steps (m/s) | steps above 2 m/s | median peak speed / \\|pitch\\| in the 1 s before a "
             "fall (m/s / deg) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['label']} | {r['success']}/{r['runs']} | {r['fell']} | {r['fell_within_1m_past_waypoint']} "
                     f"| {r['timeouts']} | {fmt(r['median_speed_before_fall_mps'])} | {fmt(r['median_speed_mps'])} "
                     f"| {fmt(r['median_yaw_rate_before_fall_rps'])} / {fmt(r['median_yaw_rate_rps'])} "
                     f"| {fmt(r['p90_speed_mps'])} | {fmt(r['share_above_2mps'], '.3f')} "
                     f"| {fmt(r['median_peak_speed_before_fall_mps'])} "
                     f"/ {fmt(r['median_peak_pitch_before_fall_deg'], '.0f')} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)
        a.out.with_suffix(".json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
