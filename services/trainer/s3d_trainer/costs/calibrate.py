"""``calibrate``: fit the success predictor's per-edge calibration and write its report (issue 15).

Data: the cost datasets (``collect.load_dataset``, the union of every ``--data`` root), samples whose edge was started
by at least one robot; each sample is n_attempts trials with n_success successes. The predictor's raw σ(raw) is
evaluated on every sample (``PredictedCostModel.forward_reference`` with no calibration). Splits are the
predictors' (``split_by_layout``): the **validation** layouts are the calibration split (the fit), the **test**
layouts the evaluation (nothing of them is fitted; the predictors never trained on either, though validation
picked their best epoch).

Methods: ``isotonic`` (PAV), ``platt``, or ``auto`` (the one with the lower ECE in a 2-fold cross-validation over
the calibration split's layouts' samples). The report, per world kind and overall, before and after, on the test
split: ECE, Brier, ROC-AUC, and for each kind a leave-that-kind-out fit (calibrated on the other kinds only).

Writes ``<predictors>/success_calibration.json`` (``s3d_shared.costs.calibration``), ``calibration.md`` and
``calibration_reliability.png``.
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Any

import numpy as np

from s3d_shared.costs.calibration import EDGE_FILE, RELIEF_FILE, EdgeCalibration, calibration_metrics

from .predictors import roc_auc, split_by_layout

METHODS = ("isotonic", "platt")


def raw_success(model: Any, data: dict[str, np.ndarray], batch: int = 2048) -> np.ndarray:
    """(N,) the success net's uncalibrated σ(raw) on the dataset's samples."""
    saved = getattr(model, "calibration", None)
    model.calibration = None
    try:
        out = [model.forward_reference(data["patch"][lo:lo + batch], data["features"][lo:lo + batch])["success_p"]
               for lo in range(0, len(data["patch"]), batch)]
    finally:
        model.calibration = saved
    return np.concatenate(out) if out else np.zeros(0)


def _cv_ece(method: str, p: np.ndarray, rate: np.ndarray, w: np.ndarray, seed: int = 0) -> float:
    fold = np.random.default_rng(seed).permutation(len(p)) % 2
    errs = []
    for f in (0, 1):
        fit, ev = fold != f, fold == f
        cal = EdgeCalibration.fit(method, p[fit], rate[fit], w[fit])
        errs.append(calibration_metrics(cal.apply(p[ev]), rate[ev], w[ev])["ece"] * w[ev].sum())
    return float(sum(errs) / w.sum())


def _block(p: np.ndarray, rate: np.ndarray, w: np.ndarray) -> dict[str, Any]:
    m = calibration_metrics(p, rate, w)
    # ROC-AUC of the per-sample label the predictor was trained on (rate ≥ 0.5), as predictors.json reports it
    m["roc_auc"] = roc_auc(rate >= 0.5, p) if len(p) else None
    return m


def calibrate(data: dict[str, np.ndarray], model: Any, method: str = "auto", source: str = "") -> dict[str, Any]:
    """Fit the calibration on the validation layouts; metrics on the test layouts. Returns
    {"calibration": EdgeCalibration, "report": dict, "arrays": per-sample arrays for the plots}."""
    att = data["n_attempts"].astype(np.float64)
    use = att > 0
    d = {k: v[use] for k, v in data.items()}
    w = att[use]
    rate = d["n_success"].astype(np.float64) / w
    p = raw_success(model, d)
    split = split_by_layout(d["world"], d["layout"])
    cal_m, test_m = split == "val", split == "test"
    if not cal_m.any() or not test_m.any():
        raise ValueError("calibration needs a validation and a test layout per world (3 layouts or more)")
    cv = {m: _cv_ece(m, p[cal_m], rate[cal_m], w[cal_m]) for m in METHODS}
    chosen = min(cv, key=cv.get) if method == "auto" else method
    cal = EdgeCalibration.fit(chosen, p[cal_m], rate[cal_m], w[cal_m], source=source)
    pc = cal.apply(p)
    kinds = sorted(set(d["world"].tolist()))
    report: dict[str, Any] = {"method": chosen, "method_requested": method, "cv_ece_on_calibration_split": cv,
                              "split": "fit on validation layouts, evaluated on test layouts (per world kind)",
                              "samples": {"calibration": int(cal_m.sum()), "test": int(test_m.sum())},
                              "trials": {"calibration": float(w[cal_m].sum()), "test": float(w[test_m].sum())},
                              "per_kind": {}, "created_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")}
    for k in [*kinds, "overall"]:
        m = test_m & ((d["world"] == k) if k != "overall" else True)
        entry = {"before": _block(p[m], rate[m], w[m]), "after": _block(pc[m], rate[m], w[m])}
        if k != "overall" and len(kinds) > 1:  # calibrated without this kind at all
            other = cal_m & (d["world"] != k)
            c2 = EdgeCalibration.fit(chosen, p[other], rate[other], w[other])
            entry["after_without_this_kind"] = _block(c2.apply(p[m]), rate[m], w[m])
        report["per_kind"][k] = entry
    ov = report["per_kind"]["overall"]
    cal = EdgeCalibration(cal.method, cal.knots_logit, cal.knots_p, cal.a, cal.b,
                          {"split": report["split"], "test_before": _slim(ov["before"]),
                           "test_after": _slim(ov["after"]),
                           "per_kind": {k: {"before": _slim(v["before"]), "after": _slim(v["after"])}
                                        for k, v in report["per_kind"].items()}}, source)
    return {"calibration": cal, "report": report,
            "arrays": {"p": p, "pc": pc, "rate": rate, "w": w, "world": d["world"], "test": test_m}}


def _slim(m: dict[str, Any]) -> dict[str, Any]:
    return {k: m[k] for k in ("n", "trials", "ece", "brier", "roc_auc", "p_mean", "rate")}


def plot_reliability(arrays: dict[str, np.ndarray], path: Path, bins: int = 10) -> None:
    """One panel per world kind and overall (test split): observed rate against mean p per bin, before/after."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from s3d_shared.costs.calibration import reliability

    kinds = [*sorted(set(arrays["world"].tolist())), "overall"]
    fig, axes = plt.subplots(1, len(kinds), figsize=(3.6 * len(kinds), 3.8), squeeze=False)
    for ax, k in zip(axes[0], kinds, strict=True):
        m = arrays["test"] & ((arrays["world"] == k) if k != "overall" else True)
        for key, col, lab in (("p", "tab:red", "raw"), ("pc", "tab:blue", "calibrated")):
            rel = reliability(arrays[key][m], arrays["rate"][m], arrays["w"][m], bins)
            e = calibration_metrics(arrays[key][m], arrays["rate"][m], arrays["w"][m], bins)["ece"]
            xs, ys = [r["p_mean"] for r in rel], [r["rate"] for r in rel]
            ax.plot(xs, ys, "o-", color=col, ms=3, label=f"{lab} (ECE {e:.3f})")
        ax.plot([0, 1], [0, 1], "k--", lw=0.8)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_title(f"{k}: {int(arrays['w'][m].sum())} trials", fontsize=9)
        ax.set_xlabel("predicted edge success p")
        ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel("observed success rate (test layouts)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def report_markdown(report: dict[str, Any], command: str) -> str:
    rows = ["| kind | samples | trials | ECE before | ECE after | ECE after, kind left out | Brier before | "
            "Brier after | ROC-AUC before | ROC-AUC after |", "|---|---|---|---|---|---|---|---|---|---|"]

    def f(v: Any) -> str:
        return "-" if v is None else f"{v:.3f}"

    for k, e in report["per_kind"].items():
        b, a = e["before"], e["after"]
        lo = e.get("after_without_this_kind", {}).get("ece")
        rows.append(f"| {k} | {b['n']} | {b['trials']:.0f} | {f(b['ece'])} | {f(a['ece'])} | {f(lo)} | "
                    f"{f(b['brier'])} | {f(a['brier'])} | {f(b['roc_auc'])} | {f(a['roc_auc'])} |")
    cv = ", ".join(f"{m} {v:.3f}" for m, v in report["cv_ece_on_calibration_split"].items())
    return "\n".join([
        f"# Edge success calibration ({report['created_utc']})", "",
        f"`{command}`", "",
        f"Method **{report['method']}** (requested {report['method_requested']}; 2-fold CV ECE on the calibration "
        f"split: {cv}). {report['split']}: {report['samples']['calibration']} calibration samples "
        f"({report['trials']['calibration']:.0f} trials), {report['samples']['test']} test samples "
        f"({report['trials']['test']:.0f} trials). ECE: 10 equal-width bins, weighted by trials; Brier: per trial; "
        "ROC-AUC: of the label success rate >= 0.5 (isotonic ties can lower it).", "",
        *rows, "", "![reliability](calibration_reliability.png)", ""])


def run_calibrate(data: dict[str, np.ndarray], predictors_dir: Path, method: str = "auto",
                  command: str = "") -> dict[str, Any]:
    """Fit, write ``success_calibration.json`` + report + PNG into ``predictors_dir``; returns the report."""
    from s3d_shared.costs.predicted import PredictedCostModel

    model = PredictedCostModel.load(predictors_dir)
    if "training" not in model.config["outputs"]["success_p"]:
        raise ValueError(f"{predictors_dir} holds no trained success predictor: run predictors first")
    res = calibrate(data, model, method=method, source=command)
    predictors_dir.mkdir(parents=True, exist_ok=True)
    text = json.dumps(res["calibration"].to_json(), indent=1) + "\n"
    old = predictors_dir / EDGE_FILE
    if not old.is_file() or old.read_text() != text:  # the relief map was fitted on top of the old edge calibration
        (predictors_dir / RELIEF_FILE).unlink(missing_ok=True)
    old.write_text(text)
    plot_reliability(res["arrays"], predictors_dir / "calibration_reliability.png")
    (predictors_dir / "calibration.md").write_text(report_markdown(res["report"], command))
    return res["report"]
