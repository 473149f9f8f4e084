"""``eval-policy``: measure the committed policy in the shared sim executor and write the capability report.

Cells (each run with ``trials`` robots through ``s3d_shared.executor.execute_plan``, starts jittered by up to
``START_OFFSET_M``): block up / block down heights, gap widths, hurdle heights on 6 × 3 m maps crossed along +x,
and turning angles on flat ground (a 1.5 m leg then a 1.5 m leg turned by the angle). Measured per cell: success
rate, mean energy (J) and time (s) over successful trials; for turns also the heading error at the waypoints
(|wrap(yaw − target heading)| when the waypoint was reached, without the ±5° rule) and the success rate WITH the
±5° rule (stage IV).

``models/capability.json`` keeps the four top-level keys the planner reads (``s3d_shared.capability``):
``max_climb_up_m``, ``max_climb_down_m``, ``max_gap_m``, ``max_hurdle_m`` = the largest tested size such that it and
every smaller tested size reach ``SUCCESS_THRESHOLD``; 0.0 when even the smallest does not. Plus the curves.
"""

from __future__ import annotations

import datetime as dt
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from s3d_shared.capability import models_dir
from s3d_shared.executor import ExecConfig, ExecEvent, StepInfo, execute_plan
from s3d_shared.maps import MapCanvas
from s3d_shared.observation import quat_yaw, wrap_angle
from s3d_shared.policy import MLPPolicy, load_policy
from s3d_shared.rules import CAPABILITY
from s3d_shared.terrain import TerrainMap

SUCCESS_THRESHOLD = 0.8
GAP_DEPTH_M = -1.0

SIZES: dict[str, list[float]] = {
    "block_up": [0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6],
    "block_down": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
    "gap": [0.1, 0.2, 0.3, 0.4, 0.5, 0.7, 0.9],
    "hurdle": [0.05, 0.1, 0.2, 0.3, 0.4],
    "turn_deg": [0.0, 45.0, 90.0, 135.0],
}
HEADING_RULE_TURNS_DEG = [0.0, 90.0]
#: A curve stops after this many consecutive sizes below ``STOP_BELOW`` success (larger ones are not run).
STOP_AFTER = 2
STOP_BELOW = 0.05
#: Trials run together in one MuJoCo model (several batches make a cell).
BATCH = 50
QUICK_SIZES: dict[str, list[float]] = {
    "block_up": [0.1, 0.3],
    "block_down": [0.1],
    "gap": [0.2],
    "hurdle": [0.1],
    "turn_deg": [0.0, 90.0],
}
QUICK_HEADING_TURNS_DEG = [0.0]


def cell_map_and_plan(kind: str, size: float) -> tuple[TerrainMap, np.ndarray]:
    """A 6 × 3 m map with one obstacle and the plan (M, 3) (x, y, heading) crossing it along +x."""
    can = MapCanvas(6.0, 3.0)
    y = 1.5
    if kind == "block_up":
        can.rect(3.0, 6.0, 0.0, 3.0, size)
        pts = [(1.0, y), (4.2, y), (5.4, y)]
    elif kind == "block_down":
        can.rect(0.0, 2.6, 0.0, 3.0, size)
        pts = [(1.0, y), (3.8, y), (5.3, y)]
    elif kind == "gap":
        can.rect(2.8, 2.8 + size, 0.0, 3.0, GAP_DEPTH_M)
        pts = [(1.0, y), (min(2.8 + size + 0.8, 5.0), y), (5.6, y)]
    elif kind == "hurdle":
        can.rect(3.0, 3.15, 0.0, 3.0, size)
        pts = [(1.0, y), (4.3, y), (5.4, y)]
    elif kind == "turn_deg":
        can = MapCanvas(8.0, 8.0)
        a = np.deg2rad(size)
        p1 = (3.0, 4.0)
        pts = [(1.5, 4.0), p1, (p1[0] + 1.5 * np.cos(a), p1[1] + 1.5 * np.sin(a))]
    else:
        raise ValueError(kind)
    p = np.asarray(pts, dtype=np.float64)
    d = np.diff(p, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    heads = np.concatenate([[h[0]], h])
    return can.build(f"eval_{kind}_{size:g}"), np.column_stack([p, heads])


def run_cell(policy: Any, kind: str, size: float, trials: int, seed: int, require_heading: bool) -> dict[str, Any]:
    """One cell: success rate, energy/time means, and heading errors (rad) at reached waypoints."""
    tmap, plan = cell_map_and_plan(kind, size)
    pending: list[tuple[int, int]] = []
    head_err: list[float] = []

    def on_event(ev: ExecEvent) -> None:
        if ev.kind == "waypoint_reached" and ev.waypoint is not None:
            pending.append((ev.trial, ev.waypoint))

    def on_step(info: StepInfo) -> None:
        if pending:
            yaw = quat_yaw(info.qpos[:, 3:7])
            for tr, w in pending:
                head_err.append(float(abs(wrap_angle(yaw[tr] - plan[w, 2]))))
            pending.clear()

    t0 = time.time()
    trials_out = []
    done = 0
    b = 0
    while done < trials:
        k = min(BATCH, trials - done)
        cfg = ExecConfig.of(CAPABILITY, trials=k, seed=seed * 1000 + b, require_heading=require_heading)
        res = execute_plan(tmap, plan, policy, cfg, on_step=on_step, on_event=on_event)
        trials_out.extend(res.trials)
        done += k
        b += 1
    reasons: dict[str, int] = {}
    for tr in trials_out:
        if not tr.success:
            key = tr.fall_reason or tr.status
            reasons[key] = reasons.get(key, 0) + 1
    ok = [t for t in trials_out if t.success]
    return {
        "size": size,
        "trials": len(trials_out),
        "success_rate": len(ok) / max(len(trials_out), 1),
        "energy_j_mean": float(np.mean([t.energy_j for t in ok])) if ok else None,
        "time_s_mean": float(np.mean([t.time_s for t in ok])) if ok else None,
        "heading_error_deg_mean": float(np.rad2deg(np.mean(head_err))) if head_err else None,
        "heading_error_deg_p90": float(np.rad2deg(np.percentile(head_err, 90))) if head_err else None,
        "within_5deg_rate": float(np.mean(np.asarray(head_err) <= np.deg2rad(5.0))) if head_err else None,
        "failures": reasons,
        "wall_s": round(time.time() - t0, 1),
    }


def max_passing(curve: list[dict[str, Any]], threshold: float = SUCCESS_THRESHOLD) -> float:
    """Largest size whose success (and that of every smaller size) is ≥ threshold; 0.0 if none."""
    best = 0.0
    for c in sorted(curve, key=lambda c: c["size"]):
        if c["success_rate"] >= threshold:
            best = float(c["size"])
        else:
            break
    return best


def plot(report: dict[str, Any], path: Path) -> Path:
    """Success curves and heading error as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    titles = {"block_up": "block up height (m)", "block_down": "block down height (m)",
              "gap": "gap width (m)", "hurdle": "hurdle height (m)", "turn_deg": "turn angle (deg)"}
    curves = report["curves"]
    for ax, kind in zip(axes.ravel()[:5], ["block_up", "block_down", "gap", "hurdle", "turn_deg"], strict=True):
        c = curves.get(kind, [])
        xs = [p["size"] for p in c]
        ax.plot(xs, [p["success_rate"] for p in c], "o-", label="success")
        if kind == "turn_deg" and "turn_deg_heading_rule" in curves:
            ch = curves["turn_deg_heading_rule"]
            ax.plot([p["size"] for p in ch], [p["success_rate"] for p in ch], "s--", label="success with ±5° rule")
        ax.axhline(SUCCESS_THRESHOLD, color="grey", lw=0.8, ls=":")
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel(titles[kind])
        ax.set_ylabel("success rate")
        ax.legend(loc="lower left", fontsize=8)
        ax.grid(alpha=0.3)
    ax = axes.ravel()[5]
    c = curves.get("turn_deg", [])
    ax.plot([p["size"] for p in c], [p["heading_error_deg_mean"] or np.nan for p in c], "o-", label="mean")
    ax.plot([p["size"] for p in c], [p["heading_error_deg_p90"] or np.nan for p in c], "s--", label="p90")
    ax.axhline(5.0, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("turn angle (deg)")
    ax.set_ylabel("heading error at waypoints (deg)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.suptitle(f"Go1 policy capability ({report['policy'].get('stage_name', '')}, stage "
                 f"{report['policy'].get('stage')}, {report['trials_per_cell']} trials/cell)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def run_eval(
    trials: int = 200,
    policy_path: str | Path | None = None,
    out_path: str | Path | None = None,
    quick: bool = False,
    log=print,
) -> dict[str, Any]:
    """Evaluate and write capability.json (+ capability.png beside it). Returns the report."""
    policy = MLPPolicy.load(policy_path) if policy_path else load_policy()
    out = Path(out_path) if out_path else models_dir() / "capability.json"
    sizes = QUICK_SIZES if quick else SIZES
    curves: dict[str, list[dict[str, Any]]] = {}
    t0 = time.time()
    seed = 0
    for kind, vals in sizes.items():
        curves[kind] = []
        low = 0
        for v in vals:
            seed += 1
            if low >= STOP_AFTER:
                log(f"[eval] {kind} {v:g}: not run (curve stopped after {STOP_AFTER} sizes below {STOP_BELOW})")
                continue
            c = run_cell(policy, kind, v, trials, seed, require_heading=False)
            curves[kind].append(c)
            _write_partial(curves, policy, trials, quick, t0, out)
            low = low + 1 if c["success_rate"] < STOP_BELOW else 0
            log(f"[eval] {kind} {v:g}: success {c['success_rate']:.2f} energy {c['energy_j_mean']} "
                f"time {c['time_s_mean']} ({c['wall_s']} s) {time.time() - t0:.0f} s total")
    curves["turn_deg_heading_rule"] = []
    for v in QUICK_HEADING_TURNS_DEG if quick else HEADING_RULE_TURNS_DEG:
        seed += 1
        c = run_cell(policy, "turn_deg", v, trials, seed, require_heading=True)
        curves["turn_deg_heading_rule"].append(c)
        log(f"[eval] turn {v:g} with ±5° rule: success {c['success_rate']:.2f}")
    report = _report(curves, policy, trials, quick, t0, complete=True)
    out.with_name(out.stem + ".partial.json").unlink(missing_ok=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    png = plot(report, out.with_suffix(".png"))
    log(f"[eval] wrote {out} and {png}")
    if policy_path is None:
        _update_card(report, out)
    return report


def _report(curves: dict[str, list[dict[str, Any]]], policy: Any, trials: int, quick: bool, t0: float,
            complete: bool) -> dict[str, Any]:
    """The capability report from the curves measured so far (``complete`` False while eval is running)."""
    curves.setdefault("turn_deg", [])
    for k in ("block_up", "block_down", "gap", "hurdle"):
        curves.setdefault(k, [])
    flat = curves["turn_deg"][0] if curves["turn_deg"] and curves["turn_deg"][0]["size"] == 0.0 else None
    report = {
        "max_climb_up_m": max_passing(curves["block_up"]),
        "max_climb_down_m": max_passing(curves["block_down"]),
        "max_gap_m": max_passing(curves["gap"]),
        "max_hurdle_m": max_passing(curves["hurdle"]),
        "provisional": False,
        "source": "python -m s3d_trainer eval-policy" + (" --quick" if quick else "") + f" --trials {trials}",
        "success_threshold": SUCCESS_THRESHOLD,
        "trials_per_cell": trials,
        "flat_success_rate": flat["success_rate"] if flat else None,
        "heading_within_5deg_rate_flat": flat["within_5deg_rate"] if flat else None,
        "curves": curves,
        "policy": {k: policy.meta.get(k) for k in ("stage", "stage_name", "iterations", "total_steps",
                                                    "exported_utc", "obs_version")},
        "executor": {"rules": "capability", "start_offset_m": CAPABILITY.start_offset_m,
                     "approach": CAPABILITY.approach, "gap_depth_m": -GAP_DEPTH_M,
                     "edge_timeout_base_s": CAPABILITY.edge_timeout_base_s,
                     "edge_timeout_per_m_s": CAPABILITY.edge_timeout_per_m_s,
                     "curve_stop": f"after {STOP_AFTER} consecutive sizes below {STOP_BELOW} success"},
        "created_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "wall_s": round(time.time() - t0, 1),
    }
    report["complete"] = complete
    return report


def _write_partial(curves, policy, trials, quick, t0, out: Path) -> None:
    rep = _report({k: list(v) for k, v in curves.items()}, policy, trials, quick, t0, complete=False)
    p = out.with_name(out.stem + ".partial.json")  # the planner reads only the complete file
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(rep, indent=2) + "\n")


def _update_card(report: dict[str, Any], cap_path: Path) -> None:
    """Copy the headline numbers into models/policy/card.json (the card says what the policy can do, measured)."""
    card_p = models_dir() / "policy" / "card.json"
    if not card_p.is_file():
        return
    card = json.loads(card_p.read_text())
    turns = {c["size"]: c["success_rate"] for c in report["curves"].get("turn_deg", [])}
    rule = {c["size"]: c["success_rate"] for c in report["curves"].get("turn_deg_heading_rule", [])}
    card["evaluation"] = {
        "report": str(cap_path.name),
        "command": report["source"],
        "created_utc": report["created_utc"],
        "trials_per_cell": report["trials_per_cell"],
        "policy_stage": report["policy"].get("stage"),
        "flat_success_rate": report["flat_success_rate"],
        "turn_success_rate_by_deg": turns,
        "turn_success_rate_with_5deg_rule_by_deg": rule,
        "heading_within_5deg_rate_flat": report["heading_within_5deg_rate_flat"],
        "max_climb_up_m": report["max_climb_up_m"],
        "max_climb_down_m": report["max_climb_down_m"],
        "max_gap_m": report["max_gap_m"],
        "max_hurdle_m": report["max_hurdle_m"],
        "success_threshold": report["success_threshold"],
    }
    card_p.write_text(json.dumps(card, indent=2, sort_keys=True) + "\n")
