"""``fit-analytical``: controlled 3-waypoint experiments and the analytical cost fits (thesis 4.0.1, Figs 4.1–4.3).

One variable at a time, ``trials`` robots per setting (dropped within 0.5 m of the reset point, aligned at S, then
the measured edge S → G): distance Δd ∈ [0.5, 2.5] m on flat ground; turning angle δ up to ±120° at Δd = 1 and 2 m;
block height up and down; gap width; hurdle height (the world sizes of ``worlds.obstacle_sizes``). Energy and time
of the SUCCESSFUL trials are fitted by non-negative least squares on ``s3d_shared.costs.analytical.BASIS``
(features and obstacle sizes computed exactly as the planner does, from the map), so every coefficient is ≥ 0 and
``cost ≥ coef["d"]·Δd`` stays the model's true lower bound. Success: logistic limits/widths fitted to the success
rates of the turn series and each obstacle series. Writes ``models/analytical.json`` (schema
``s3d.analytical/1``) and the raw experiments + PNGs to ``models/datasets/analytical/``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from s3d_shared.capability import CapabilitySpec, load_capability
from s3d_shared.costs.analytical import BASIS, basis_matrix, provisional_spec
from s3d_shared.costs.base import edge_features
from s3d_shared.maps import MapCanvas
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import OBSTACLE_FEATURES, segment_features

from .collect import STATUS_CODES, CollectConfig, Progress, _load_policy, run_task
from .policy_id import policy_identity
from .worlds import GAP_DEPTH_M, obstacle_sizes

SERIES = ("distance", "turn", "climb_up", "climb_down", "gap", "hurdle")
#: Obstacle feature each obstacle series varies.
SERIES_FEATURE = {"climb_up": "climb_up_m", "climb_down": "climb_down_m", "gap": "gap_m", "hurdle": "hurdle_m"}
DISTANCES_M = (0.5, 1.0, 1.5, 2.0, 2.5)
TURNS_DEG = (-120.0, -90.0, -60.0, -30.0, 30.0, 60.0, 90.0, 120.0)
TURN_DISTANCES_M = (1.0, 2.0)
HURDLE_THICK_M = 0.15


@dataclass(frozen=True)
class Experiment:
    """One setting: its series, the varied value, the map and the plan (3, 3) [[R, ψ], [S, ψ], [G, heading]]."""

    series: str
    value: float
    terrain: TerrainMap
    plan: np.ndarray
    turn_d_m: float = 0.0


def _plan(r: tuple[float, float], s: tuple[float, float], g: tuple[float, float]) -> np.ndarray:
    psi = float(np.arctan2(s[1] - r[1], s[0] - r[0]))
    hg = float(np.arctan2(g[1] - s[1], g[0] - s[0]))
    return np.array([[r[0], r[1], psi], [s[0], s[1], psi], [g[0], g[1], hg]])


def experiments(cap: CapabilitySpec, sizes: dict[str, list[float]] | None = None) -> list[Experiment]:
    """The controlled settings (thesis Fig 4.1); obstacle sizes per world kind from ``sizes`` (default
    ``obstacle_sizes(kind, cap)``)."""
    sizes = {k: (sizes or {}).get(k) or obstacle_sizes(k, cap) for k in ("block", "gap", "hurdle")}
    out = []
    y = 2.0
    flat = MapCanvas(6.0, 4.0).build("exp_flat")
    for d in DISTANCES_M:
        out.append(Experiment("distance", d, flat, _plan((0.8, y), (1.8, y), (1.8 + d, y))))
    big = MapCanvas(8.0, 8.0).build("exp_turn")
    for d in TURN_DISTANCES_M:
        for deg in TURNS_DEG:
            a = np.deg2rad(deg)
            s = (3.5, 4.0)
            out.append(Experiment("turn", deg, big, _plan((2.5, 4.0), s, (s[0] + d * np.cos(a), s[1] + d * np.sin(a))),
                                  turn_d_m=d))
    for h in [v for v in sizes["block"] if v > 0]:
        up = MapCanvas(6.0, 4.0).rect(3.0, 6.0, 0.0, 4.0, h).build(f"exp_up_{h:g}")
        out.append(Experiment("climb_up", h, up, _plan((1.2, y), (2.2, y), (3.8, y))))
        down = MapCanvas(6.0, 4.0).rect(0.0, 3.0, 0.0, 4.0, h).build(f"exp_down_{h:g}")
        out.append(Experiment("climb_down", h, down, _plan((1.2, y), (2.2, y), (3.8, y))))
    for w in [v for v in sizes["gap"] if v > 0]:
        gap = MapCanvas(6.0, 4.0).rect(3.0, 3.0 + w, 0.0, 4.0, GAP_DEPTH_M).build(f"exp_gap_{w:g}")
        out.append(Experiment("gap", w, gap, _plan((1.4, y), (2.4, y), (3.0 + w + 0.6, y))))
    for h in [v for v in sizes["hurdle"] if v > 0]:
        hur = MapCanvas(6.0, 4.0).rect(3.0, 3.0 + HURDLE_THICK_M, 0.0, 4.0, h).build(f"exp_hurdle_{h:g}")
        out.append(Experiment("hurdle", h, hur, _plan((1.2, y), (2.2, y), (3.95, y))))
    return out


def experiment_inputs(ex: Experiment, cap: CapabilitySpec) -> tuple[np.ndarray, np.ndarray]:
    """(4,) edge features and (4,) obstacle features of the experiment's measured edge, as the planner computes."""
    s, g = ex.plan[1], ex.plan[2]
    d = float(np.hypot(g[0] - s[0], g[1] - s[1]))
    delta = float(np.angle(np.exp(1j * (g[2] - s[2]))))
    obs = segment_features(ex.terrain, np.array([s[0]]), np.array([s[1]]), np.array([g[0]]), np.array([g[1]]),
                           cap.gap_depth_m).as_array()[0]
    return edge_features(np.array([d]), np.array([delta]))[0], obs.astype(np.float32)


def run_experiments(policy_path: str | None, cap: CapabilitySpec, trials: int = 10, seed: int = 0,
                    cfg: CollectConfig | None = None, progress: bool = True,
                    only: list[Experiment] | None = None,
                    sizes: dict[str, list[float]] | None = None) -> dict[str, np.ndarray]:
    """Run every experiment; returns columns (M settings): series, value, turn_d_m, features, obstacles and per-trial
    energy_j / energy_signed_j / time_s / status (M, K)."""
    from s3d_shared.scene import build_scene

    cfg = cfg or CollectConfig(world="block", trials=trials)
    policy = _load_policy(policy_path)
    exps = only if only is not None else experiments(cap, sizes)
    bar = Progress(len(exps), "fit-analytical experiments") if progress else None
    cols: dict[str, list[Any]] = {k: [] for k in ("series", "value", "turn_d_m", "features", "obstacles", "e", "es",
                                                  "t", "st")}
    scenes: dict[int, Any] = {}
    for i, ex in enumerate(exps):
        key = id(ex.terrain)
        if key not in scenes:
            scenes[key] = build_scene(ex.terrain, cfg.trials, mode="auto")
        o = run_task(scenes[key], ex.plan, policy, cfg, seed=seed * 100_000 + i)
        f, ob = experiment_inputs(ex, cap)
        for k, v in (("series", ex.series), ("value", ex.value), ("turn_d_m", ex.turn_d_m), ("features", f),
                     ("obstacles", ob), ("e", o["e"]), ("es", o["es"]), ("t", o["t"]), ("st", o["st"])):
            cols[k].append(v)
        if bar:
            bar.update(1)
    if bar:
        bar.update(0, force=True)
    return {"series": np.array(cols["series"], dtype="<U12"), "value": np.array(cols["value"], np.float64),
            "turn_d_m": np.array(cols["turn_d_m"], np.float64), "features": np.stack(cols["features"]),
            "obstacles": np.stack(cols["obstacles"]), "trial_energy_j": np.stack(cols["e"]),
            "trial_energy_signed_j": np.stack(cols["es"]), "trial_time_s": np.stack(cols["t"]),
            "trial_status": np.stack(cols["st"])}


# ---- fitting -----------------------------------------------------------------------------------------------------
def fit_nnls(features: np.ndarray, obstacles: np.ndarray, y: np.ndarray,
             weights: np.ndarray | None = None) -> tuple[dict[str, float], dict[str, float]]:
    """Non-negative least squares of ``y ≈ basis_matrix(features, obstacles) @ c``, c ≥ 0.

    Columns are scaled to unit norm for conditioning (the scaling keeps signs, so c ≥ 0 still). Returns
    (coefficients by basis name, metrics {n, rmse, mae, r2}).
    """
    from scipy.optimize import nnls

    a = basis_matrix(features, obstacles)
    w = np.ones(len(y)) if weights is None else np.asarray(weights, np.float64)
    sw = np.sqrt(w)[:, None]
    norms = np.linalg.norm(a * sw, axis=0)
    live = norms > 1e-12
    c = np.zeros(a.shape[1])
    if live.any():
        sol, _ = nnls((a * sw)[:, live] / norms[live], np.asarray(y, np.float64) * sw[:, 0], maxiter=50 * a.shape[1])
        c[live] = sol / norms[live]
    pred = a @ c
    res = np.asarray(y, np.float64) - pred
    ss_tot = float(np.sum(w * (y - np.average(y, weights=w)) ** 2))
    metrics = {"n": int(len(y)), "rmse": float(np.sqrt(np.average(res ** 2, weights=w))),
               "mae": float(np.average(np.abs(res), weights=w)),
               "r2": float(1.0 - np.sum(w * res ** 2) / ss_tot) if ss_tot > 0 else None}
    return {b: float(v) for b, v in zip(BASIS, c, strict=True)}, metrics


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def fit_logistic_limit(sizes: np.ndarray, rates: np.ndarray, weights: np.ndarray | None = None,
                       width_bounds: tuple[float, float] = (0.01, 0.2)) -> tuple[float, float, str]:
    """Fit ``p = σ((limit − s)/width)`` to success rates by weighted least squares over a grid.

    Returns (limit, width, note). All rates ≥ 0.9 → limit one step beyond the largest size (not bounded by the data);
    all ≤ 0.1 → limit below the smallest size.
    """
    s = np.asarray(sizes, np.float64)
    r = np.asarray(rates, np.float64)
    w = np.ones_like(r) if weights is None else np.asarray(weights, np.float64)
    if len(s) == 0:
        return 0.0, width_bounds[0], "no data"
    step = float(np.min(np.diff(np.unique(s)))) if len(np.unique(s)) > 1 else max(float(s[0]), 0.05)
    if np.all(r >= 0.9):
        return float(s.max() + step), float(max(width_bounds[0], step / 4)), "all succeeded: limit beyond the data"
    if np.all(r <= 0.1):
        return float(max(s.min() - step, 0.0)), float(max(width_bounds[0], step / 4)), "all failed: below the data"
    limits = np.linspace(0.0, s.max() + 2 * step, 400)
    widths = np.geomspace(*width_bounds, 30)
    p = _sigmoid((limits[:, None, None] - s[None, None, :]) / widths[None, :, None])
    err = (w[None, None, :] * (p - r[None, None, :]) ** 2).sum(axis=2)
    i, j = np.unravel_index(np.argmin(err), err.shape)
    return float(limits[i]), float(widths[j]), "least squares"


def series_rates(data: dict[str, np.ndarray], series: str,
                 measured: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(values, success rates over robots that started the edge, attempts) of one series. ``measured``: for an
    obstacle series, the obstacle feature as the planner measures it on the map instead of the nominal size."""
    m = data["series"] == series
    st = data["trial_status"][m]
    att = (st != STATUS_CODES["not_started"]).sum(axis=1)
    ok = (st == STATUS_CODES["reached"]).sum(axis=1)
    vals = data["value"][m]
    if measured and series in SERIES_FEATURE:
        vals = data["obstacles"][m, OBSTACLE_FEATURES.index(SERIES_FEATURE[series])].astype(np.float64)
    return vals, ok / np.maximum(att, 1), att


def fit_spec(data: dict[str, np.ndarray], cap: CapabilitySpec, policy_id: str | None,
             command: str) -> dict[str, Any]:
    """The ``s3d.analytical/1`` spec from experiment columns (see ``run_experiments``)."""
    st = data["trial_status"]
    ok = st == STATUS_CODES["reached"]
    ri, ti = np.nonzero(ok)
    feats = data["features"][ri]
    obst = data["obstacles"][ri]
    spec = provisional_spec(cap)
    spec.update(provisional=False, source=command, policy=policy_id)
    metrics: dict[str, Any] = {"settings": int(len(st)), "trials": int(st.size), "successful_trials": int(ok.sum())}
    for target, col in (("energy_j", "trial_energy_j"), ("time_s", "trial_time_s")):
        if len(ri) < 3:
            spec["provisional"] = True
            metrics[target] = {"note": f"only {len(ri)} successful trials: provisional coefficients kept"}
            continue
        y = data[col][ri, ti]
        coef, m = fit_nnls(feats, obst, y)
        if coef["d"] <= 0:  # the lower bound needs a positive per-metre term; refit with a tiny floor on d
            floor = 1e-3 * float(np.median(y / np.maximum(feats[:, 0], 1e-6)))
            coef, m = fit_nnls(feats, obst, y - floor * feats[:, 0])
            coef["d"] += floor
            m["note"] = f"d floored at {floor:.4g}"
        spec[target] = {"coef": coef, "rmse": m["rmse"]}
        metrics[target] = m
    succ: dict[str, Any] = {"obstacles": {}}
    vals, rates, att = series_rates(data, "turn")
    use = att > 0
    lim, wid, note = fit_logistic_limit(np.abs(np.deg2rad(vals[use])), rates[use], att[use], (0.05, 1.0))
    succ["turn_limit_rad"], succ["turn_width_rad"] = lim, wid
    metrics["success_turn"] = {"note": note, "rates": dict(zip([f"{v:g}" for v in vals], rates.round(3).tolist(),
                                                               strict=True))}
    for series, feat in SERIES_FEATURE.items():
        vals, rates, att = series_rates(data, series, measured=True)
        use = att > 0
        lim, wid, note = fit_logistic_limit(vals[use], rates[use], att[use])
        succ["obstacles"][feat] = {"limit": lim, "width": wid}
        metrics[f"success_{feat}"] = {"note": note, "rates": dict(zip([f"{v:g}" for v in vals],
                                                                     rates.round(3).tolist(), strict=True))}
    for k in OBSTACLE_FEATURES:
        succ["obstacles"].setdefault(k, spec["success"]["obstacles"][k])
    spec["success"] = succ
    spec["metrics"] = metrics
    return spec


# ---- plots -------------------------------------------------------------------------------------------------------
def plot_experiments(data: dict[str, np.ndarray], spec: dict[str, Any], out_dir: Path) -> list[str]:
    """Figs 4.2 / 4.3 (energy, time vs each variable: measured mean ± std of successful trials and the fit) and the
    success rates with the fitted logistic. Returns the PNG file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from s3d_shared.costs.analytical import AnalyticalCostModel

    model = AnalyticalCostModel(spec)
    ok = data["trial_status"] == STATUS_CODES["reached"]
    names = []
    for target, col, unit in (("energy_j", "trial_energy_j", "J"), ("time_s", "trial_time_s", "s")):
        fig, axs = plt.subplots(2, 3, figsize=(13, 7.5))
        for ax, series in zip(axs.ravel(), SERIES, strict=True):
            m = np.flatnonzero(data["series"] == series)
            groups = [(m, "")] if series != "turn" else [
                (m[data["turn_d_m"][m] == d], f" Δd={d:g} m") for d in TURN_DISTANCES_M]
            for idx, lab in groups:
                if len(idx) == 0:
                    continue
                x = data["value"][idx]
                v = np.where(ok[idx], data[col][idx], np.nan)
                n_ok = ok[idx].sum(axis=1)
                mean = np.array([np.nanmean(r) if c else np.nan for r, c in zip(v, n_ok, strict=True)])
                std = np.array([np.nanstd(r) if c else np.nan for r, c in zip(v, n_ok, strict=True)])
                ax.errorbar(x, mean, yerr=std, fmt="o", capsize=3, label="measured" + lab)
                pred = model.transition_costs(None, data["features"][idx], data["obstacles"][idx], (target,))[target]
                order = np.argsort(x)
                ax.plot(x[order], pred[order], "-", label="fit" + lab)
            ax.set_title(series.replace("_", " "))
            ax.set_xlabel({"distance": "Δd (m)", "turn": "δ (deg)"}.get(series, "size (m)"))
            ax.set_ylabel(f"{target} ({unit})")
            ax.legend(fontsize=7)
        fig.suptitle(f"Analytical {target} (successful trials; fit: NNLS on {len(BASIS)} non-negative terms)")
        fig.tight_layout()
        name = f"analytical_{target}.png"
        fig.savefig(out_dir / name, dpi=90)
        plt.close(fig)
        names.append(name)
    fig, axs = plt.subplots(1, 5, figsize=(17, 3.4))
    for ax, series in zip(axs, ["turn", "climb_up", "climb_down", "gap", "hurdle"], strict=True):
        vals, rates, _ = series_rates(data, series, measured=True)
        x = np.abs(np.deg2rad(vals)) if series == "turn" else vals
        ax.plot(x, rates, "o", label="measured")
        xs = np.linspace(0, max(float(x.max()) * 1.2, 0.1), 200)
        if series == "turn":
            p = _sigmoid((spec["success"]["turn_limit_rad"] - xs) / spec["success"]["turn_width_rad"])
        else:
            o = spec["success"]["obstacles"][SERIES_FEATURE[series]]
            p = _sigmoid((o["limit"] - xs) / o["width"])
        ax.plot(xs, p, "-", label="logistic fit")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(series)
        ax.set_xlabel("|δ| (rad)" if series == "turn" else "measured obstacle feature (m)")
        ax.legend(fontsize=7)
    axs[0].set_ylabel("success rate")
    fig.tight_layout()
    fig.savefig(out_dir / "analytical_success.png", dpi=90)
    plt.close(fig)
    names.append("analytical_success.png")
    return names


def _rel(p: Path, base: Path) -> str:
    try:
        return str(p.resolve().relative_to(base.resolve()))
    except ValueError:
        return str(p)


def fit_analytical(policy_path: str | None, out_path: Path, data_dir: Path, trials: int = 10, seed: int = 0,
                   cap: CapabilitySpec | None = None, command: str = "", require_heading: bool = False,
                   progress: bool = True, sizes: dict[str, list[float]] | None = None) -> dict[str, Any]:
    """Run the experiments, fit, write ``out_path`` (analytical.json) and ``data_dir`` (experiments + PNGs)."""
    cap = cap or load_capability()
    pid = policy_identity(policy_path)
    t0 = time.time()
    cfg = CollectConfig(world="block", trials=trials, require_heading=require_heading)
    data = run_experiments(policy_path, cap, trials, seed, cfg, progress, sizes=sizes)
    wall = time.time() - t0
    spec = fit_spec(data, cap, pid["id"], command)
    spec["metrics"]["experiment_wall_s"] = round(wall, 1)
    spec["metrics"]["capability"] = {"provisional": cap.provisional, "source": cap.source}
    data_dir.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(data_dir / "experiments.npz", **data)
    spec["metrics"]["plots"] = [_rel(data_dir / n, out_path.parent) for n in plot_experiments(data, spec, data_dir)]
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(spec, indent=2))
    return {"path": str(out_path), "policy": pid["id"], "wall_s": wall, "metrics": spec["metrics"],
            "provisional": spec["provisional"]}
