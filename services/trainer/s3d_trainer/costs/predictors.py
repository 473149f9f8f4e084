"""``predictors``: train the CNN + MLP energy / time / success predictors (thesis 3.2.2, Fig 3.7) on the datasets.

Data (``collect.load_dataset``): samples whose edge was started by at least ``min_attempts`` robots.

- energy_j, time_s: regressors on samples with success rate ≥ 0.5 (thesis 4.0.2). The planner's form is
  ``y = lb_per_m·Δd + scale·softplus(raw)``, so ``lb_per_m·Δd`` is a lower bound of every prediction by
  construction and the planner's heuristic is admissible for the model whatever ``lb_per_m`` is. Its value trades
  the heuristic's strength (search effort) against fit: ``LB_MARGIN`` × the ``LB_QUANTILE`` quantile of y/Δd over
  the samples used (never above the analytical model's per-metre coefficient). The fastest ``LB_QUANTILE`` of runs
  per metre (a few racing outliers) are then predicted at the bound, i.e. slightly high; the metrics report that
  fraction as ``below_bound_fraction``. ``scale`` = std of the residual ``y − lb·Δd`` on the training split
  (z-normalisation), and the loss is the squared error of ``softplus(raw)`` against the residual / scale, each
  sample weighted by its number of successful robots (its mean's variance ∝ 1/n).
- success_p: a binary classifier of success rate ≥ 0.5, class-balanced (per-class weights N / (2·n_class)).

Training uses left/right mirror augmentation (patch columns flipped, δ and sin δ negated: the Go1 is symmetric),
Adam, and keeps the epoch with the best validation loss. Train / validation / test are split by world layout
(``split_by_layout``), never by sample. Metrics (test and validation): R², MAE, RMSE for energy and time; ROC-AUC,
confusion matrix, accuracy and balanced accuracy for success, also restricted to the edges the planner would keep
(traversable under the capability spec). Plots: predicted vs truth (Figs 4.9, 4.10), confusion matrix and ROC
(Fig 4.11).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from s3d_shared.capability import CapabilitySpec, load_capability
from s3d_shared.costs.calibration import EDGE_FILE, RELIEF_FILE
from s3d_shared.costs.predicted import CostNet, PredictedCostModel, default_config
from s3d_shared.traversal import SegmentFeatures, traversable

LB_MARGIN = 1.0
#: quantile of y/Δd the per-metre bound sits at (0 = the minimum: no sample below the bound)
LB_QUANTILE = 0.02
SUCCESS_THRESHOLD = 0.5
MIN_REGRESSION_SAMPLES = 20


#: with many layouts (one course map each, say) a kind holds out this fraction for validation and for test
HOLDOUT_FRACTION = 0.125


def split_by_layout(world: np.ndarray, layout: np.ndarray, n_val: int = 1, n_test: int = 1) -> np.ndarray:
    """(N,) split labels 'train' / 'val' / 'test': per world kind, its highest layout ids go to test, the next to
    validation, the rest to training (with fewer than 3 layouts, validation then test are left empty). A kind with
    many layouts holds out ``HOLDOUT_FRACTION`` of them for each (the obstacle worlds' 8 layouts: 1 and 1)."""
    out = np.full(len(layout), "train", dtype="<U5")
    for w in np.unique(world):
        m = world == w
        ids = sorted(np.unique(layout[m]).tolist())
        if len(ids) < 2:
            continue
        many = int(round(HOLDOUT_FRACTION * len(ids)))
        nt = max(n_test, many) if len(ids) >= 2 else 0
        nv = max(n_val, many) if len(ids) >= 3 else 0
        test_ids = ids[len(ids) - nt:]
        val_ids = ids[len(ids) - nt - nv:len(ids) - nt]
        out[m & np.isin(layout, test_ids)] = "test"
        out[m & np.isin(layout, val_ids)] = "val"
    return out


# ---- metrics -----------------------------------------------------------------------------------------------------
def regression_metrics(y: np.ndarray, p: np.ndarray) -> dict[str, Any]:
    """n, R², MAE, RMSE, mean relative error."""
    y = np.asarray(y, np.float64)
    p = np.asarray(p, np.float64)
    if len(y) == 0:
        return {"n": 0}
    res = y - p
    ss = float(np.sum((y - y.mean()) ** 2))
    return {"n": int(len(y)), "r2": float(1 - np.sum(res ** 2) / ss) if ss > 0 else None,
            "mae": float(np.mean(np.abs(res))), "rmse": float(np.sqrt(np.mean(res ** 2))),
            "mape": float(np.mean(np.abs(res) / np.maximum(np.abs(y), 1e-9)))}


def roc_auc(y: np.ndarray, score: np.ndarray) -> float | None:
    """ROC-AUC by the rank statistic (ties get average ranks); None with a single class."""
    y = np.asarray(y, bool)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    from scipy.stats import rankdata

    r = rankdata(score)
    return float((r[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def roc_curve(y: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(false positive rate, true positive rate) over all thresholds."""
    order = np.argsort(-np.asarray(score))
    ys = np.asarray(y, bool)[order]
    tp = np.concatenate([[0], np.cumsum(ys)])
    fp = np.concatenate([[0], np.cumsum(~ys)])
    return fp / max(fp[-1], 1), tp / max(tp[-1], 1)


def classification_metrics(y: np.ndarray, p: np.ndarray, threshold: float = 0.5) -> dict[str, Any]:
    """n, positives, ROC-AUC, confusion matrix [[TN, FP], [FN, TP]] at ``threshold``, accuracy, balanced accuracy."""
    y = np.asarray(y, bool)
    yh = np.asarray(p) >= threshold
    tn, fp = int(np.sum(~y & ~yh)), int(np.sum(~y & yh))
    fn, tp = int(np.sum(y & ~yh)), int(np.sum(y & yh))
    n = len(y)
    tpr = tp / (tp + fn) if tp + fn else None
    tnr = tn / (tn + fp) if tn + fp else None
    bal = None if tpr is None or tnr is None else 0.5 * (tpr + tnr)
    return {"n": int(n), "positives": int(y.sum()), "roc_auc": roc_auc(y, p),
            "confusion": {"tn": tn, "fp": fp, "fn": fn, "tp": tp}, "accuracy": (tn + tp) / n if n else None,
            "balanced_accuracy": bal, "tpr": tpr, "tnr": tnr, "threshold": threshold}


# ---- training ----------------------------------------------------------------------------------------------------
def _mirror(patch: torch.Tensor, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    f = feat.clone()
    f[:, 1] = -f[:, 1]
    f[:, 2] = -f[:, 2]
    return torch.flip(patch, dims=[2]), f


def _softplus_inv(y: float) -> float:
    y = max(y, 1e-4)
    return float(y + np.log(-np.expm1(-y)))


class _Task:
    """One output's training data and loss."""

    def __init__(self, kind: str, patches: np.ndarray, feats: np.ndarray, target: np.ndarray,
                 weights: np.ndarray) -> None:
        self.kind = kind  # "regression" | "classification"
        self.p = torch.from_numpy(np.ascontiguousarray(patches, np.float32))
        self.f = torch.from_numpy(np.ascontiguousarray(feats, np.float32))
        self.y = torch.from_numpy(np.asarray(target, np.float32))
        self.w = torch.from_numpy(np.asarray(weights, np.float32))

    def loss(self, raw: torch.Tensor, y: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        if self.kind == "regression":
            return (w * (nn.functional.softplus(raw) - y) ** 2).sum() / w.sum()
        return (w * nn.functional.binary_cross_entropy_with_logits(raw, y, reduction="none")).sum() / w.sum()


def train_net(train: _Task, val: _Task | None, seconds: float, max_epochs: int = 400, batch: int = 128,
              lr: float = 1e-3, seed: int = 0, init_bias: float = 0.0, augment: bool = True,
              log: Any = None, patience: int = 80) -> tuple[CostNet, dict[str, Any]]:
    """Train one CostNet within ``seconds`` / ``max_epochs`` (or ``patience`` epochs without a better validation
    loss); returns the best-validation net and a summary."""
    torch.manual_seed(seed)
    net = CostNet()
    with torch.no_grad():
        net.out.bias.fill_(init_bias)
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=1e-4)
    n = len(train.y)
    g = torch.Generator().manual_seed(seed)
    best = (float("inf"), None, -1)
    hist: list[dict[str, float]] = []
    t0 = time.time()
    epoch = 0
    for epoch in range(max_epochs):
        net.train()
        perm = torch.randperm(n, generator=g)
        tot = 0.0
        for lo in range(0, n, batch):
            idx = perm[lo:lo + batch]
            p, f = train.p[idx], train.f[idx]
            if augment:
                flip = torch.rand(len(idx), generator=g) < 0.5
                if flip.any():
                    pf, ff = _mirror(p[flip], f[flip])
                    p = p.clone()
                    f = f.clone()
                    p[flip], f[flip] = pf, ff
            loss = train.loss(net(p, f), train.y[idx], train.w[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += float(loss.detach()) * len(idx)
        net.eval()
        with torch.no_grad():
            vl = float(val.loss(net(val.p, val.f), val.y, val.w)) if val is not None and len(val.y) else tot / n
        hist.append({"epoch": epoch, "train_loss": tot / n, "val_loss": vl})
        if vl < best[0]:
            best = (vl, {k: v.clone() for k, v in net.state_dict().items()}, epoch)
        if log and (epoch % 10 == 0):
            log(f"  epoch {epoch:4d} train {tot / n:.4f} val {vl:.4f} ({time.time() - t0:.0f}s)")
        if time.time() - t0 > seconds or epoch - best[2] > patience:
            break
    if best[1] is not None:
        net.load_state_dict(best[1])
    net.eval()
    return net, {"epochs": epoch + 1, "best_epoch": best[2], "best_val_loss": best[0], "wall_s": time.time() - t0,
                 "last": hist[-1] if hist else None}


def _obstacle_struct(obst: np.ndarray) -> SegmentFeatures:
    z = np.zeros(len(obst), np.float32)
    return SegmentFeatures(obst[:, 0], obst[:, 1], obst[:, 2], obst[:, 3], z, z)


def train_predictors(data: dict[str, np.ndarray], out_dir: Path, minutes: float = 3.0,
                     cap: CapabilitySpec | None = None, analytical_lb: dict[str, float] | None = None,
                     policy_id: str | None = None,
                     source: str = "", min_attempts: int = 3, seed: int = 0, threads: int = 1,
                     max_epochs: int = 1000, log: Any = print, plots: bool = True, lr: float = 3e-4,
                     patience: int = 150) -> dict[str, Any]:
    """Train the three predictors on ``data`` and save them (``PredictedCostModel.save``) to ``out_dir``.

    ``analytical_lb`` ({"energy_j": J/m, "time_s": s/m}) caps the lower bounds. Returns the config written.
    """
    torch.set_num_threads(max(1, threads))
    cap = cap or load_capability()
    split = split_by_layout(data["world"], data["layout"])
    att = data["n_attempts"] >= min_attempts
    rate = data["success_rate"]
    d = data["features"][:, 0].astype(np.float64)
    cfg = default_config(False, source, 1.0, 1.0, 1.0, 1.0)
    cfg["policy"] = policy_id
    fmean = np.asarray(cfg["feature_mean"], np.float32)
    fstd = np.asarray(cfg["feature_std"], np.float32)
    pscale = float(cfg["patch_scale_m"])
    patches = data["patch"].astype(np.float32) / pscale
    feats = (data["features"].astype(np.float32) - fmean) / fstd
    budget = 60.0 * minutes
    nets: dict[str, CostNet] = {}
    lay = data["layout"]
    info: dict[str, Any] = {"split_unit": "world layout",
                            "layouts": {str(w): {s: sorted(np.unique(lay[(data["world"] == w) & (split == s)]).tolist())
                                                 for s in ("train", "val", "test")} for w in np.unique(data["world"])},
                            "samples_total": int(len(d)), "min_attempts": min_attempts}
    preds: dict[str, dict[str, np.ndarray]] = {}
    provisional = False
    for k, col in (("energy_j", "energy_j"), ("time_s", "time_s")):
        y = data[col].astype(np.float64)
        use = att & (rate >= SUCCESS_THRESHOLD) & np.isfinite(y) & (d > 0)
        out = cfg["outputs"][k]
        tr, va, te = (use & (split == s) for s in ("train", "val", "test"))
        info[f"{k}_samples"] = {"train": int(tr.sum()), "val": int(va.sum()), "test": int(te.sum())}
        if tr.sum() < MIN_REGRESSION_SAMPLES:
            provisional = True
            lb = float((analytical_lb or {}).get(k, 1e-3))
            out.update(lb_per_m=lb, scale=1.0, metrics={"note": f"only {int(tr.sum())} training samples with "
                                                                   "success >= 0.5: untrained (provisional)"})
            nets[k] = CostNet()
            log(f"{k}: not enough samples ({int(tr.sum())}), left untrained")
            continue
        ratio_min = float(np.min(y[use] / d[use]))
        ratio_q = float(np.quantile(y[use] / d[use], LB_QUANTILE))
        lb = LB_MARGIN * ratio_q
        if analytical_lb and k in analytical_lb:
            lb = min(lb, float(analytical_lb[k]))
        resid = y - lb * d
        scale = float(max(np.std(resid[tr]), 1e-6))
        z = resid / scale
        log(f"{k}: {int(tr.sum())} train / {int(va.sum())} val / {int(te.sum())} test, lb {lb:.4g}/m "
            f"(min ratio {ratio_min:.4g}, q{LB_QUANTILE:g} {ratio_q:.4g}), scale {scale:.4g}")
        # a mean over n successful robots has variance ∝ 1/n: weight samples by n_success (weighted least squares)
        w1 = np.maximum(data["n_success"].astype(np.float64), 1.0) if "n_success" in data else np.ones(len(y))
        task_tr = _Task("regression", patches[tr], feats[tr], z[tr], w1[tr])
        task_va = _Task("regression", patches[va], feats[va], z[va], w1[va]) if va.any() else None
        net, hist = train_net(task_tr, task_va, budget / 3, max_epochs=max_epochs, seed=seed, lr=lr,
                              patience=patience, init_bias=_softplus_inv(float(np.mean(z[tr]))), log=log)
        nets[k] = net
        out.update(lb_per_m=lb, scale=scale)
        out["training"] = {**hist, "min_ratio_per_m": ratio_min, "lb_quantile": LB_QUANTILE,
                           "quantile_ratio_per_m": ratio_q, "lb_margin": LB_MARGIN,
                           "analytical_lb_per_m": (analytical_lb or {}).get(k)}
        with torch.no_grad():
            raw = net(torch.from_numpy(patches[use]), torch.from_numpy(feats[use])).numpy().astype(np.float64)
        pred = lb * d[use] + scale * np.logaddexp(0.0, raw)
        preds[k] = {"y": y[use], "p": pred, "split": split[use]}
        out["metrics"] = {s: regression_metrics(y[use][split[use] == s], pred[split[use] == s])
                          for s in ("train", "val", "test")}
        out["metrics"]["lower_bound_violations"] = int(np.sum(pred < lb * d[use] - 1e-9))  # of the model: 0
        out["metrics"]["below_bound_fraction"] = float(np.mean(y[use] < lb * d[use]))  # of the data
        log(f"{k}: test {out['metrics']['test']}")
    # success classifier
    use = att & np.isfinite(rate)
    lab = (rate >= SUCCESS_THRESHOLD).astype(np.float64)
    out = cfg["outputs"]["success_p"]
    tr, va, te = (use & (split == s) for s in ("train", "val", "test"))
    info["success_samples"] = {s: {"n": int(m.sum()), "positives": int(lab[m].sum())}
                               for s, m in (("train", tr), ("val", va), ("test", te))}
    n_pos, n_neg = lab[tr].sum(), (1 - lab[tr]).sum()
    if n_pos == 0 or n_neg == 0:
        provisional = True
        nets["success_p"] = CostNet()
        with torch.no_grad():
            nets["success_p"].out.bias.fill_(3.0 if n_pos > 0 else -3.0)
        out["metrics"] = {"note": f"training split has a single class ({int(n_pos)} positive, {int(n_neg)} negative)"}
        log("success_p: single class, left untrained")
    else:
        wts = np.where(lab == 1, len(lab[tr]) / (2 * n_pos), len(lab[tr]) / (2 * n_neg))
        log(f"success_p: {int(tr.sum())} train ({int(n_pos)} positive) / {int(va.sum())} val / {int(te.sum())} test")
        task_tr = _Task("classification", patches[tr], feats[tr], lab[tr], wts[tr])
        task_va = _Task("classification", patches[va], feats[va], lab[va], wts[va]) if va.any() else None
        net, hist = train_net(task_tr, task_va, budget / 3, max_epochs=max_epochs, seed=seed + 1, lr=lr,
                              patience=patience, log=log)
        nets["success_p"] = net
        out["training"] = {**hist, "class_weights": {"positive": float(len(lab[tr]) / (2 * n_pos)),
                                                    "negative": float(len(lab[tr]) / (2 * n_neg))}}
        with torch.no_grad():
            raw = net(torch.from_numpy(patches[use]), torch.from_numpy(feats[use])).numpy().astype(np.float64)
        p = 1.0 / (1.0 + np.exp(-raw))
        keep = traversable(_obstacle_struct(data["obstacles"][use]), cap)
        sp = split[use]
        out["metrics"] = {s: classification_metrics(lab[use][sp == s] > 0.5, p[sp == s]) for s in ("train", "val",
                                                                                                     "test")}
        out["metrics"]["test_traversable_only"] = classification_metrics(lab[use][(sp == "test") & keep] > 0.5,
                                                                         p[(sp == "test") & keep])
        preds["success_p"] = {"y": lab[use] > 0.5, "p": p, "split": sp, "rate": rate[use]}
        log(f"success_p: test {out['metrics']['test']}")
    cfg["provisional"] = provisional
    cfg["dataset"] = info
    cfg["training"] = {"optimiser": "Adam", "lr": lr, "weight_decay": 1e-4, "batch": 128, "max_epochs": max_epochs,
                       "patience": patience, "augmentation": "left/right mirror", "selection": "best validation loss",
                       "budget_minutes": minutes, "seed": seed}
    model = PredictedCostModel(cfg, nets)
    out_dir.mkdir(parents=True, exist_ok=True)
    if plots:
        cfg["plots"] = plot_predictions(preds, out_dir)
    model.save(out_dir)
    (out_dir / EDGE_FILE).unlink(missing_ok=True)  # fitted to the old nets: `calibrate` refits it
    (out_dir / RELIEF_FILE).unlink(missing_ok=True)  # and the relief map on top (bench/calibration.py refits it)
    (out_dir / "predictors.json").write_text(json.dumps(cfg, indent=2))
    return cfg


def plot_predictions(preds: dict[str, dict[str, np.ndarray]], out_dir: Path) -> list[str]:
    """Predicted vs truth for energy and time (Figs 4.9, 4.10), confusion matrix + ROC for success (Fig 4.11)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    for k, unit in (("energy_j", "J"), ("time_s", "s")):
        if k not in preds:
            continue
        pr = preds[k]
        fig, ax = plt.subplots(figsize=(5.2, 5))
        for s, c in (("train", "0.7"), ("val", "tab:orange"), ("test", "tab:blue")):
            m = pr["split"] == s
            if m.any():
                r2 = regression_metrics(pr["y"][m], pr["p"][m]).get("r2")
                ax.scatter(pr["y"][m], pr["p"][m], s=6, c=c, label=f"{s} (n={int(m.sum())}, R²={r2:.2f})"
                           if r2 is not None else s)
        lo, hi = float(min(pr["y"].min(), pr["p"].min())), float(max(pr["y"].max(), pr["p"].max()))
        ax.plot([lo, hi], [lo, hi], "k--", lw=1)
        ax.set_xlabel(f"ground truth {k} ({unit})")
        ax.set_ylabel(f"predicted {k} ({unit})")
        ax.legend(fontsize=8)
        ax.set_title(f"{k} predictor (success ≥ 0.5 samples)")
        fig.tight_layout()
        name = f"pred_vs_truth_{k}.png"
        fig.savefig(out_dir / name, dpi=90)
        plt.close(fig)
        names.append(name)
    if "success_p" in preds:
        pr = preds["success_p"]
        m = pr["split"] == "test"
        if not m.any():
            m = np.ones(len(pr["y"]), bool)
        cm = classification_metrics(pr["y"][m], pr["p"][m])
        fig, axs = plt.subplots(1, 2, figsize=(10, 4.4))
        c = cm["confusion"]
        mat = np.array([[c["tn"], c["fp"]], [c["fn"], c["tp"]]])
        axs[0].imshow(mat, cmap="Blues")
        for i in range(2):
            for j in range(2):
                axs[0].text(j, i, str(mat[i, j]), ha="center", va="center", fontsize=14)
        axs[0].set_xticks([0, 1], ["pred fail", "pred success"])
        axs[0].set_yticks([0, 1], ["fail (<0.5)", "success (≥0.5)"])
        axs[0].set_title("success classifier, test split")
        fpr, tpr = roc_curve(pr["y"][m], pr["p"][m])
        auc = cm["roc_auc"]
        axs[1].plot(fpr, tpr, label=f"ROC-AUC {auc:.3f}" if auc is not None else "single class")
        axs[1].plot([0, 1], [0, 1], "k--", lw=1)
        axs[1].set_xlabel("false positive rate")
        axs[1].set_ylabel("true positive rate")
        axs[1].legend()
        fig.tight_layout()
        fig.savefig(out_dir / "success_confusion_roc.png", dpi=90)
        plt.close(fig)
        names.append("success_confusion_roc.png")
    return names
