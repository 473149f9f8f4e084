"""The datasheet of the cost datasets: ``DATASHEET.md`` + PNGs (counts, Fig 4.7 success histogram, Fig 4.8 cost
distributions, success by obstacle size, cost vs distance and turn)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .collect import COLUMNS, STATUS_CODES, load_dataset
from .worlds import WORLD_KINDS


def nominal_sizes(meta: dict[str, Any]) -> list[float]:
    """The world's nominal obstacle sizes (m): layout 0 has them exactly (other layouts jitter heights ±1 cm)."""
    for li in meta.get("layouts", []):
        if li.get("layout") == 0:
            return sorted({round(float(a["size_m"]), 3) for a in li["arenas"]})
    return []


def _to_nominal(sizes: np.ndarray, nominal: list[float]) -> np.ndarray:
    if not nominal:
        return np.round(sizes, 2)
    nom = np.asarray(nominal)
    return nom[np.argmin(np.abs(sizes[:, None] - nom[None, :]), axis=1)]


def _yaw_stats(yaw: np.ndarray) -> dict[str, float] | None:
    """Median and 90th percentile of |robot yaw − ψ| (deg) when the robots reached S (how well they aligned)."""
    v = np.abs(yaw[np.isfinite(yaw)])
    if len(v) == 0:
        return None
    return {"median": round(float(np.rad2deg(np.median(v))), 1), "p90": round(float(np.rad2deg(np.percentile(v, 90))),
                                                                             1)}


def dataset_summary(root: Path, min_attempts: int = 3) -> dict[str, Any]:
    """Counts per world (and the metadata of each world folder)."""
    out: dict[str, Any] = {}
    for w in WORLD_KINDS:
        mp = root / w / "meta.json"
        if not mp.is_file():
            continue
        meta = json.loads(mp.read_text())
        d = load_dataset(root, [w])
        if not d:
            out[w] = {"samples": 0, "policy": meta.get("policy")}
            continue
        att = d["n_attempts"] >= min_attempts
        rate = d["success_rate"]
        st = d["trial_status"]
        out[w] = {
            "samples": int(len(rate)), "planned_tasks": int(meta.get("total_tasks", 0)),
            "layouts": sorted(np.unique(d["layout"]).tolist()), "trials": int(st.size),
            "crossing_tasks": int(d["cross"].sum()),
            "samples_min_attempts": int(att.sum()),
            "samples_success_ge_0.5": int(np.sum(att & (rate >= 0.5))),
            "mean_success_rate": float(np.nanmean(np.where(att, rate, np.nan))) if att.any() else None,
            "trial_outcomes": {k: int(np.sum(st == v)) for k, v in STATUS_CODES.items()},
            "yaw_error_at_start_deg": _yaw_stats(d["trial_yaw_err_rad"]),
            "sizes_m": nominal_sizes(meta) or sorted({round(float(s), 2) for s in d["size_m"]}),
            "collection_wall_s": float(meta.get("collection_wall_s", 0.0)),
            "policy": meta.get("policy"), "cfg": meta.get("cfg"),
            "capability_provisional": meta.get("capability", {}).get("provisional"),
            "disk_bytes": int(sum(p.stat().st_size for p in (root / w).glob("*.npz"))),
        }
    return out


def write_datasheet(root: str | Path, min_attempts: int = 3) -> Path:
    """Write ``root/DATASHEET.md`` and its PNGs; returns the markdown path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = Path(root)
    summ = dataset_summary(root, min_attempts)
    worlds = [w for w in WORLD_KINDS if summ.get(w, {}).get("samples")]
    data = {w: load_dataset(root, [w]) for w in worlds}
    pngs = []
    if worlds:
        # Fig 4.7: success rate histogram
        fig, axs = plt.subplots(1, len(worlds), figsize=(4.5 * len(worlds), 3.6), squeeze=False)
        for ax, w in zip(axs[0], worlds, strict=True):
            d = data[w]
            r = d["success_rate"][(d["n_attempts"] >= min_attempts)]
            ax.hist(r[np.isfinite(r)], bins=np.linspace(0, 1, 12), color="tab:blue", edgecolor="k")
            ax.set_title(f"{w} world (n={len(r)})")
            ax.set_xlabel("success rate")
        axs[0][0].set_ylabel("samples")
        fig.tight_layout()
        fig.savefig(root / "success_histogram.png", dpi=90)
        plt.close(fig)
        pngs.append(("Success rate vs number of samples (thesis Fig 4.7)", "success_histogram.png"))
        # Fig 4.8: cost distributions (success >= 0.5)
        fig, axs = plt.subplots(2, len(worlds), figsize=(4.5 * len(worlds), 6.4), squeeze=False)
        for j, w in enumerate(worlds):
            d = data[w]
            m = (d["n_attempts"] >= min_attempts) & (d["success_rate"] >= 0.5)
            for i, (k, unit) in enumerate((("energy_j", "J"), ("time_s", "s"))):
                v = d[k][m]
                v = v[np.isfinite(v)]
                axs[i][j].hist(v, bins=30, color="tab:green" if i == 0 else "tab:purple", edgecolor="k")
                axs[i][j].set_xlabel(f"{k} ({unit})")
                axs[i][j].set_title(f"{w}: {k}, success ≥ 0.5 (n={len(v)})", fontsize=9)
        fig.tight_layout()
        fig.savefig(root / "cost_distributions.png", dpi=90)
        plt.close(fig)
        pngs.append(("Energy and time distributions, success ≥ 0.5 (thesis Fig 4.8)", "cost_distributions.png"))
        # success by obstacle size (crossing tasks)
        fig, ax = plt.subplots(figsize=(6, 4))
        for w in worlds:
            d = data[w]
            m = (d["n_attempts"] >= min_attempts) & (d["cross"] | (d["size_m"] == 0))
            sizes = _to_nominal(d["size_m"][m], summ[w]["sizes_m"])
            us = np.unique(sizes)
            ax.plot(us, [np.nanmean(d["success_rate"][m][sizes == s]) for s in us], "o-", label=w)
        ax.set_xlabel("obstacle size (m; 0 = flat arena)")
        ax.set_ylabel("mean success rate (crossing tasks)")
        ax.set_ylim(-0.05, 1.05)
        ax.legend()
        fig.tight_layout()
        fig.savefig(root / "success_by_size.png", dpi=90)
        plt.close(fig)
        pngs.append(("Mean success rate by obstacle size (crossing tasks; 0 = flat arenas)", "success_by_size.png"))
        # cost vs distance / turn (thesis Figs A.1-A.26 in one view)
        fig, axs = plt.subplots(2, len(worlds), figsize=(4.5 * len(worlds), 6.4), squeeze=False)
        for j, w in enumerate(worlds):
            d = data[w]
            m = (d["n_attempts"] >= min_attempts) & (d["success_rate"] >= 0.5) & np.isfinite(d["energy_j"])
            for i, (k, unit) in enumerate((("energy_j", "J"), ("time_s", "s"))):
                sc = axs[i][j].scatter(d["features"][m, 0], np.rad2deg(d["features"][m, 1]), c=d[k][m], s=4 + 60 *
                                       d["size_m"][m], cmap="viridis")
                fig.colorbar(sc, ax=axs[i][j], label=f"{k} ({unit})")
                axs[i][j].set_xlabel("Δd (m)")
                axs[i][j].set_ylabel("δ (deg)")
                axs[i][j].set_title(f"{w}: {k} (dot size = obstacle size)", fontsize=9)
        fig.tight_layout()
        fig.savefig(root / "cost_vs_distance_turn.png", dpi=90)
        plt.close(fig)
        pngs.append(("Cost vs distance and turn, success ≥ 0.5 (thesis Figs A.1–A.26 in one view)",
                     "cost_vs_distance_turn.png"))
    lines = ["# Cost datasets (thesis 4.0.2)", "",
             "Local motion costs of the committed policy, collected with `python -m s3d_trainer collect --world "
             "block|gap|hurdle` (`services/trainer/s3d_trainer/costs/collect.py`). Each sample is one (reset, start, "
             "goal) task run by 10 robots dropped within 0.5 m of the reset point; they align at the start S (heading "
             "ψ = heading(R → S)), and the edge S → G is measured. Success rate = robots reaching G / robots that "
             "started the edge; energy and time are means over successful robots. Train/val/test are split by world "
             "layout (the highest layout id of each world is test, the next validation).", "",
             "## Counts", "",
             "| world | samples | layouts | crossing tasks | trials | samples with ≥ "
             f"{min_attempts} attempts | success ≥ 0.5 | mean success | nominal sizes (m) | collection wall (s) "
             "| disk |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for w in WORLD_KINDS:
        s = summ.get(w)
        if not s or not s.get("samples"):
            continue
        ms = f"{s['mean_success_rate']:.3f}" if s["mean_success_rate"] is not None else "n/a"
        lines.append(f"| {w} | {s['samples']} / {s['planned_tasks']} planned | {len(s['layouts'])} | "
                     f"{s['crossing_tasks']} | {s['trials']} | {s['samples_min_attempts']} | "
                     f"{s['samples_success_ge_0.5']} | {ms} | {s['sizes_m']} | {s['collection_wall_s']:.0f} | "
                     f"{s['disk_bytes'] / 1e6:.2f} MB |")
    lines += ["", "Trial outcomes on the measured edge (`not_started` = the robot never reached S):", ""]
    for w in worlds:
        lines.append(f"- {w}: {summ[w]['trial_outcomes']}; |yaw − ψ| on reaching S (deg): "
                     f"{summ[w]['yaw_error_at_start_deg']}")
    pol = sorted({str(s.get("policy")) for s in summ.values()})
    caps = sorted({str(s.get("capability_provisional")) for s in summ.values()})
    lines += ["", f"Policy: {', '.join(pol)}. Capability spec provisional: {', '.join(caps)}.", ""]
    if (root / "policy" / "policy.npz").is_file():
        lines += ["A byte-identical copy of that policy (and its card) is kept in `policy/` so the data stay "
                  "reproducible after `models/policy/` moves on.", ""]
    if worlds:
        c = summ[worlds[0]]["cfg"] or {}
        lines += [f"Execution: {c.get('trials')} robots per task, heading rule at waypoints: "
                  f"{c.get('require_heading')}, edge timeout {c.get('edge_timeout_base_s')} s + "
                  f"{c.get('edge_timeout_per_m_s')} s/m; {c.get('tasks_per_arena')} tasks per arena, "
                  f"{c.get('layouts')} layouts per world, crossing fraction {c.get('cross_fraction')}.", ""]
    for title, name in pngs:
        lines += [f"## {title}", "", f"![{title}]({name})", ""]
    lines += ["## Columns (`shard_*.npz`, `np.load(allow_pickle=False)`)", ""]
    lines += [f"- `{k}`: {v}" for k, v in COLUMNS.items()]
    lines += ["- `task`: (N,) int: task index within its layout", "",
              "Maps: `layout_<L>.npz` (`heights` (H, W) m, `resolution`, `origin`); arenas and sizes in `meta.json`.",
              ""]
    md = root / "DATASHEET.md"
    md.write_text("\n".join(lines))
    (root / "summary.json").write_text(json.dumps(summ, indent=2))
    return md
