"""Calibrated success probabilities: the per-edge map and the plan-level aggregation, plus the metrics.

The success classifier (``predicted.py``) is trained class-balanced on "success rate ≥ 0.5" labels, so its σ(raw)
ranks edges well but is no probability that one execution of the edge succeeds. Two maps fix that:

- ``EdgeCalibration`` (``models/predictors/success_calibration.json``, schema ``s3d.calibration/1``): raw p →
  calibrated p, fitted on a held-out calibration split of the cost datasets against the per-robot outcomes
  (each sample weighted by the robots that started its edge). ``isotonic``: the pool-adjacent-violators fit,
  interpolated linearly in logit(raw p) between the blocks' centres (monotone, so edge rankings do not change);
  ``platt``: σ(a·logit(p) + b). ``PredictedCostModel.load`` applies it at the success output, so the planner's
  ``success`` objective (Σ −log p) and ``success_threshold`` read calibrated probabilities.
- ``ReliefCalibration`` (``models/predictors/relief_calibration.json``, schema ``s3d.relief_calibration/1``): the
  cost datasets' edges are isolated obstacles, a plan's are not (a riser reached walking, crossed off square,
  terraces in series): on executed plans, edges that cross relief (an obstacle feature ≥ ``RELIEF_MIN_M``: net
  climb up or down, gap or hurdle) succeed less often than ``EdgeCalibration`` says (on 547 executed plans, ECE
  0.073 on their 668 relief edges against 0.010 on the flat ones: ``bench/results/calibration.md``). A second
  isotonic map, fitted on executed plans' relief edges (``bench/calibration.py --write-plan-model``), takes their
  calibrated p to what plans measured; flat edges keep theirs. It is per edge and increasing in p, so
  ``min_success`` stays a Σ −log p budget.
- ``PlanCalibration`` (``models/predictors/plan_calibration.json``, schema ``s3d.plan_calibration/1``): Π p of
  calibrated edges assumes independent edges; executed plans fail in correlated ways (one hard obstacle decides
  the run, or a policy that is bad on the whole course). A logistic model over plan features
  (``PLAN_FEATURES``: logit Π p, edge count, logit min p) fitted on executed plans (``bench/calibration.py``).
  Its optional ``product_map`` (a, b) is a monotone map of Π p alone, P(plan) = σ(a + b·logit Π p) with b > 0,
  fitted on the same plans: ``min_success`` is enforced on it (``product_threshold``), which keeps the chance
  constraint a budget on Σ −log p.

Metrics (weighted by trials): ``ece`` (expected calibration error over ``bins`` equal-width bins of the predicted
p: Σ_b w_b |mean p_b − observed rate_b| / Σ w), ``brier`` (mean squared error of p against each trial's 0/1
outcome), ``reliability`` (per bin: mean p, observed rate, weight). Only numpy; JSON in, JSON out.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

EDGE_SCHEMA = "s3d.calibration/1"
PLAN_SCHEMA = "s3d.plan_calibration/1"
EDGE_FILE = "success_calibration.json"
PLAN_FILE = "plan_calibration.json"
RELIEF_SCHEMA = "s3d.relief_calibration/1"
RELIEF_FILE = "relief_calibration.json"
#: an edge whose largest obstacle feature (climb up, climb down, gap, hurdle; m) reaches this crosses relief
RELIEF_MIN_M = 0.05
#: calibrated probabilities stay inside this range (no edge is certain; −log p stays finite and ≥ 0)
P_MIN, P_MAX = 1e-6, 1.0 - 1e-6
PLAN_FEATURES = ("logit_prod_p", "n_edges", "logit_min_p")


def logit(p: np.ndarray | float) -> np.ndarray:
    q = np.clip(np.asarray(p, np.float64), 1e-12, 1.0 - 1e-12)
    return np.log(q) - np.log1p(-q)


def sigmoid(x: np.ndarray | float) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(x, np.float64)))


# ---- metrics ------------------------------------------------------------------------------------------------------
def reliability(p: np.ndarray, rate: np.ndarray, weight: np.ndarray | None = None,
                bins: int = 10) -> list[dict[str, float]]:
    """Per non-empty bin of predicted p (equal width on [0, 1]): lo, hi, mean p, observed rate, weight, n."""
    p, rate = np.asarray(p, np.float64), np.asarray(rate, np.float64)
    w = np.ones_like(p) if weight is None else np.asarray(weight, np.float64)
    idx = np.minimum((p * bins).astype(int), bins - 1)
    out = []
    for b in range(bins):
        m = (idx == b) & (w > 0)
        if not m.any():
            continue
        ws = float(w[m].sum())
        out.append({"lo": b / bins, "hi": (b + 1) / bins, "p_mean": float(np.sum(w[m] * p[m]) / ws),
                    "rate": float(np.sum(w[m] * rate[m]) / ws), "weight": ws, "n": int(m.sum())})
    return out


def ece(p: np.ndarray, rate: np.ndarray, weight: np.ndarray | None = None, bins: int = 10) -> float:
    """Expected calibration error (see the module docstring)."""
    rel = reliability(p, rate, weight, bins)
    tot = sum(r["weight"] for r in rel)
    return float(sum(r["weight"] * abs(r["p_mean"] - r["rate"]) for r in rel) / tot) if tot > 0 else float("nan")


def brier(p: np.ndarray, rate: np.ndarray, weight: np.ndarray | None = None) -> float:
    """Mean over trials of (p − outcome)²: with success rate r of a sample's trials, (p − r)² + r(1 − r)."""
    p, rate = np.asarray(p, np.float64), np.asarray(rate, np.float64)
    w = np.ones_like(p) if weight is None else np.asarray(weight, np.float64)
    return float(np.sum(w * ((p - rate) ** 2 + rate * (1 - rate))) / np.sum(w)) if w.sum() > 0 else float("nan")


def calibration_metrics(p: np.ndarray, rate: np.ndarray, weight: np.ndarray | None = None,
                        bins: int = 10) -> dict[str, Any]:
    """n, trials, ECE, Brier, mean p, observed rate and the reliability bins."""
    p, rate = np.asarray(p, np.float64), np.asarray(rate, np.float64)
    w = np.ones_like(p) if weight is None else np.asarray(weight, np.float64)
    tot = float(w.sum())
    return {"n": int(len(p)), "trials": tot, "ece": ece(p, rate, w, bins), "brier": brier(p, rate, w),
            "p_mean": float(np.sum(w * p) / tot) if tot else None,
            "rate": float(np.sum(w * rate) / tot) if tot else None, "bins": reliability(p, rate, w, bins)}


# ---- fitting ------------------------------------------------------------------------------------------------------
def pav(y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pool adjacent violators on values ``y`` (already sorted by x) with weights ``w``: the non-decreasing fit.

    Returns (block value, block weight, block end index (exclusive)) per block."""
    vals: list[float] = []
    wts: list[float] = []
    ends: list[int] = []
    for i, (yi, wi) in enumerate(zip(np.asarray(y, np.float64), np.asarray(w, np.float64), strict=True)):
        vals.append(float(yi))
        wts.append(float(wi))
        ends.append(i + 1)
        while len(vals) > 1 and vals[-2] >= vals[-1]:
            wsum = wts[-2] + wts[-1]
            v = (vals[-2] * wts[-2] + vals[-1] * wts[-1]) / wsum if wsum > 0 else 0.5 * (vals[-2] + vals[-1])
            vals[-2:], wts[-2:], ends[-2:] = [v], [wsum], [ends[-1]]
    return np.array(vals), np.array(wts), np.array(ends, np.int64)


def fit_isotonic(p: np.ndarray, rate: np.ndarray, weight: np.ndarray) -> tuple[list[float], list[float]]:
    """Knots (logit raw p at each PAV block's weighted centre, calibrated p) of the isotonic fit. Samples of equal p
    are pooled first (they must get one value; an edge calibration's flat top gives many)."""
    z = logit(p)
    order = np.argsort(z, kind="stable")
    z, r, w = z[order], np.asarray(rate, np.float64)[order], np.asarray(weight, np.float64)[order]
    if len(z):
        z, first = np.unique(z, return_index=True)  # (z sorted, so groups of equal z are runs)
        wsum = np.add.reduceat(w, first)
        rw = np.add.reduceat(r * w, first)
        cnt = np.diff(np.append(first, len(r)))
        r = np.where(wsum > 0, rw / np.where(wsum > 0, wsum, 1.0), np.add.reduceat(r, first) / cnt)
        w = wsum
    vals, wts, ends = pav(r, w)
    starts = np.concatenate([[0], ends[:-1]])
    xs = [float(np.sum(z[s:e] * w[s:e]) / max(np.sum(w[s:e]), 1e-12)) for s, e in zip(starts, ends, strict=True)]
    return xs, [float(np.clip(v, P_MIN, P_MAX)) for v in vals]


def fit_platt(p: np.ndarray, rate: np.ndarray, weight: np.ndarray, iters: int = 50,
              l2: float = 1e-6) -> tuple[float, float]:
    """(a, b) of σ(a·logit(p) + b) by weighted Newton steps on the cross-entropy against fractional targets."""
    x = np.column_stack([logit(p), np.ones(len(p))])
    beta = fit_logistic(x, np.asarray(rate, np.float64), np.asarray(weight, np.float64), iters=iters, l2=l2,
                        start=np.array([1.0, 0.0]))
    return float(beta[0]), float(beta[1])


def fit_logistic(x: np.ndarray, y: np.ndarray, w: np.ndarray, iters: int = 50, l2: float = 1e-6,
                 start: np.ndarray | None = None) -> np.ndarray:
    """Weighted logistic regression (targets in [0, 1]) by damped Newton steps with a small ridge."""
    beta = np.zeros(x.shape[1]) if start is None else np.asarray(start, np.float64).copy()
    for _ in range(iters):
        mu = sigmoid(x @ beta)
        g = x.T @ (w * (mu - y)) + l2 * beta
        h = (x * (w * mu * (1 - mu))[:, None]).T @ x + l2 * np.eye(x.shape[1])
        step = np.linalg.solve(h + 1e-9 * np.eye(x.shape[1]), g)
        beta -= np.clip(step, -5.0, 5.0)
        if np.max(np.abs(step)) < 1e-9:
            break
    return beta


# ---- the per-edge map ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EdgeCalibration:
    """raw success p → calibrated p (see the module docstring); ``apply`` is vectorised."""

    method: str  # "isotonic" | "platt" | "identity"
    knots_logit: tuple[float, ...] = ()
    knots_p: tuple[float, ...] = ()
    a: float = 1.0
    b: float = 0.0
    metrics: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def apply(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, np.float64)
        if self.method == "isotonic":
            out = np.interp(logit(p), np.asarray(self.knots_logit), np.asarray(self.knots_p))
        elif self.method == "platt":
            out = sigmoid(self.a * logit(p) + self.b)
        elif self.method == "identity":
            return p
        else:
            raise ValueError(f"unknown calibration method {self.method!r}")
        return np.clip(out, P_MIN, P_MAX)

    @classmethod
    def fit(cls, method: str, p: np.ndarray, rate: np.ndarray, weight: np.ndarray, source: str = "") -> EdgeCalibration:
        if method == "isotonic":
            xs, ys = fit_isotonic(p, rate, weight)
            return cls("isotonic", tuple(xs), tuple(ys), source=source)
        if method == "platt":
            a, b = fit_platt(p, rate, weight)
            return cls("platt", a=a, b=b, source=source)
        if method == "identity":
            return cls("identity", source=source)
        raise ValueError(f"unknown calibration method {method!r}")

    def to_json(self) -> dict[str, Any]:
        return {"schema": EDGE_SCHEMA, "method": self.method, "knots_logit": list(self.knots_logit),
                "knots_p": list(self.knots_p), "a": self.a, "b": self.b, "source": self.source,
                "metrics": self.metrics}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> EdgeCalibration:
        if d.get("schema") != EDGE_SCHEMA:
            raise ValueError(f"not a calibration file (schema {d.get('schema')!r}, expected {EDGE_SCHEMA})")
        if len(d.get("knots_logit", [])) != len(d.get("knots_p", [])):
            raise ValueError("calibration knots_logit and knots_p differ in length")
        if d["method"] == "isotonic" and not d["knots_p"]:
            raise ValueError("isotonic calibration without knots")
        return cls(d["method"], tuple(float(v) for v in d["knots_logit"]), tuple(float(v) for v in d["knots_p"]),
                   float(d.get("a", 1.0)), float(d.get("b", 0.0)), dict(d.get("metrics", {})), str(d.get("source", "")))

    def info(self) -> dict[str, Any]:
        """What ``GET /v1/models`` shows: method, source, and the held-out ECE / Brier before and after."""
        m = self.metrics
        return {"loaded": True, "method": self.method, "source": self.source,
                "ece": m.get("test_after", {}).get("ece"), "ece_before": m.get("test_before", {}).get("ece"),
                "brier": m.get("test_after", {}).get("brier"),
                "brier_before": m.get("test_before", {}).get("brier"), "split": m.get("split")}


def load_edge_calibration(directory: str | Path) -> EdgeCalibration | None:
    """``<directory>/success_calibration.json``, or None when absent."""
    f = Path(directory) / EDGE_FILE
    return EdgeCalibration.from_json(json.loads(f.read_text())) if f.is_file() else None


def edge_relief_m(obstacles: np.ndarray | None) -> np.ndarray | None:
    """(N,) the largest of each edge's obstacle features (climb up, climb down, gap, hurdle; m) from
    ``obstacles`` (N, ≥ 4); None for None."""
    if obstacles is None:
        return None
    o = np.asarray(obstacles, np.float64)
    if o.ndim != 2 or o.shape[1] < 4:
        raise ValueError(f"obstacles must be (N, >= 4), got shape {o.shape}")
    return o[:, :4].max(axis=1) if len(o) else np.zeros(0)


@dataclass(frozen=True)
class ReliefCalibration:
    """Calibrated p of edges that cross relief → what executed plans measured (module docstring); isotonic in
    logit p like ``EdgeCalibration``; ``apply`` leaves the other edges as they are."""

    knots_logit: tuple[float, ...]
    knots_p: tuple[float, ...]
    relief_min_m: float = RELIEF_MIN_M
    metrics: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def apply(self, p: np.ndarray, relief_m: np.ndarray | None) -> np.ndarray:
        """``p`` (N,) with the edges whose ``relief_m`` (N,) reaches ``relief_min_m`` mapped; None: unchanged."""
        p = np.asarray(p, np.float64)
        if relief_m is None or not len(p):
            return p
        hit = np.asarray(relief_m, np.float64) >= self.relief_min_m
        if not hit.any():
            return p
        out = p.copy()
        out[hit] = np.clip(np.interp(logit(p[hit]), np.asarray(self.knots_logit), np.asarray(self.knots_p)),
                           P_MIN, P_MAX)
        return out

    @classmethod
    def fit(cls, p: np.ndarray, rate: np.ndarray, weight: np.ndarray, source: str = "",
            relief_min_m: float = RELIEF_MIN_M) -> ReliefCalibration:
        """Fit on relief edges only: their calibrated p, measured success rate, attempts."""
        xs, ys = fit_isotonic(p, rate, weight)
        return cls(tuple(xs), tuple(ys), relief_min_m, source=source)

    def to_json(self) -> dict[str, Any]:
        return {"schema": RELIEF_SCHEMA, "relief_min_m": self.relief_min_m, "knots_logit": list(self.knots_logit),
                "knots_p": list(self.knots_p), "source": self.source, "metrics": self.metrics}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ReliefCalibration:
        if d.get("schema") != RELIEF_SCHEMA:
            raise ValueError(f"not a relief calibration file (schema {d.get('schema')!r}, expected {RELIEF_SCHEMA})")
        xs, ys, lo = d.get("knots_logit", []), d.get("knots_p", []), d.get("relief_min_m", RELIEF_MIN_M)

        def real(v: Any) -> bool:
            return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

        if not isinstance(xs, list) or not isinstance(ys, list) or not xs or len(xs) != len(ys):
            raise ValueError("relief calibration needs knots_logit and knots_p: lists of one length")
        if not all(real(v) for v in (*xs, *ys)) or any(not 0.0 <= v <= 1.0 for v in ys):
            raise ValueError("relief calibration knots must be finite numbers, knots_p in [0, 1]")
        if not real(lo) or lo <= 0.0:
            raise ValueError("relief calibration relief_min_m must be a finite number > 0")
        if not isinstance(d.get("metrics", {}), dict):
            raise ValueError("relief calibration metrics must be an object")
        if any(b < a for a, b in zip(xs, xs[1:], strict=False)) or any(b < a for a, b in zip(ys, ys[1:], strict=False)):
            raise ValueError("relief calibration knots must be increasing")
        return cls(tuple(float(v) for v in xs), tuple(float(v) for v in ys),
                   float(d.get("relief_min_m", RELIEF_MIN_M)), dict(d.get("metrics", {})), str(d.get("source", "")))

    def info(self) -> dict[str, Any]:
        """What ``GET /v1/models`` shows (the knots too: the planner's cache fingerprints ``info()``)."""
        return {"loaded": True, "relief_min_m": self.relief_min_m, "source": self.source,
                "knots_logit": list(self.knots_logit), "knots_p": list(self.knots_p),
                "edges": self.metrics.get("edges"), "attempts": self.metrics.get("attempts"),
                "cross_fitted": self.metrics.get("cross_fitted")}


def load_relief_calibration(directory: str | Path) -> ReliefCalibration | None:
    """``<directory>/relief_calibration.json``, or None when absent."""
    f = Path(directory) / RELIEF_FILE
    return ReliefCalibration.from_json(json.loads(f.read_text())) if f.is_file() else None


# ---- the plan-level aggregation -----------------------------------------------------------------------------------
def plan_features(edge_p: np.ndarray) -> np.ndarray:
    """``PLAN_FEATURES`` of one plan from its calibrated per-edge p: logit Π p, edge count, logit min p."""
    p = np.clip(np.asarray(edge_p, np.float64), P_MIN, P_MAX)
    if len(p) == 0:
        return np.array([logit(P_MAX), 0.0, logit(P_MAX)])
    return np.array([float(logit(np.exp(np.sum(np.log(p))))), float(len(p)), float(logit(p.min()))])


@dataclass(frozen=True)
class PlanCalibration:
    """P(plan succeeds) = σ(coef · [features, 1]) over ``PLAN_FEATURES`` (see the module docstring)."""

    coef: tuple[float, ...]
    features: tuple[str, ...] = PLAN_FEATURES
    metrics: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    #: (a, b): P(plan) = σ(a + b·logit Π p), b > 0; None when the file has none
    product_map: tuple[float, float] | None = None

    def predict(self, edge_p: np.ndarray) -> float:
        x = np.append(plan_features(edge_p), 1.0)
        return float(np.clip(sigmoid(x @ np.asarray(self.coef)), P_MIN, P_MAX))

    @classmethod
    def fit(cls, plans_edge_p: list[np.ndarray], rate: np.ndarray, weight: np.ndarray, l2: float = 1.0,
            source: str = "") -> PlanCalibration:
        """Fit on executed plans (their calibrated edge p, measured success rate, executions). The ridge ``l2``
        (on standardised features, in trials) keeps a fit on few plans near the independent-edges answer."""
        x = np.array([plan_features(p) for p in plans_edge_p])
        mu, sd = x.mean(axis=0), x.std(axis=0) + 1e-9
        xs = np.column_stack([(x - mu) / sd, np.ones(len(x))])
        beta = fit_logistic(xs, np.asarray(rate, np.float64), np.asarray(weight, np.float64), l2=l2)
        coef = np.append(beta[:-1] / sd, beta[-1] - np.sum(beta[:-1] * mu / sd))
        return cls(tuple(float(c) for c in coef), source=source)

    @staticmethod
    def fit_product_map(prod_p: np.ndarray, rate: np.ndarray, weight: np.ndarray,
                        l2: float = 1.0) -> tuple[float, float]:
        """(a, b) of σ(a + b·logit Π p) fitted on executed plans (Π p of calibrated edges, measured success rate,
        executions); b is kept ≥ 0.05 so the map stays strictly increasing."""
        x = logit(np.clip(np.asarray(prod_p, np.float64), P_MIN, P_MAX))
        mu, sd = float(x.mean()), float(x.std()) + 1e-9
        beta = fit_logistic(np.column_stack([(x - mu) / sd, np.ones(len(x))]), np.asarray(rate, np.float64),
                            np.asarray(weight, np.float64), l2=l2)
        b = max(float(beta[0]) / sd, 0.05)
        return float(beta[1]) - b * mu, b

    def success_of_product(self, prod_p: float) -> float:
        """Calibrated plan success of a plan whose edges multiply to ``prod_p`` (``prod_p`` itself without a map)."""
        if self.product_map is None:
            return float(prod_p)
        a, b = self.product_map
        return float(np.clip(sigmoid(a + b * logit(float(np.clip(prod_p, P_MIN, P_MAX)))), P_MIN, P_MAX))

    def product_threshold(self, min_success: float) -> float:
        """The Π p a plan needs for ``success_of_product`` ≥ ``min_success`` (0 → 0, 1 → 1; itself without a map)."""
        if self.product_map is None or min_success <= 0.0 or min_success >= 1.0:
            return float(min_success)
        if min_success <= self.success_of_product(P_MIN):  # every plan is stated at least this: none is refused
            return 0.0
        a, b = self.product_map
        return float(np.clip(sigmoid((logit(float(np.clip(min_success, P_MIN, P_MAX))) - a) / b), P_MIN, 1.0))

    def to_json(self) -> dict[str, Any]:
        d = {"schema": PLAN_SCHEMA, "features": list(self.features), "coef": list(self.coef),
             "source": self.source, "metrics": self.metrics}
        if self.product_map is not None:
            d["product_map"] = {"a": self.product_map[0], "b": self.product_map[1]}
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> PlanCalibration:
        if d.get("schema") != PLAN_SCHEMA:
            raise ValueError(f"not a plan calibration file (schema {d.get('schema')!r}, expected {PLAN_SCHEMA})")
        if tuple(d["features"]) != PLAN_FEATURES or len(d["coef"]) != len(PLAN_FEATURES) + 1:
            raise ValueError(f"plan calibration features must be {PLAN_FEATURES} plus an intercept")
        coef = tuple(float(c) for c in d["coef"])
        if not all(math.isfinite(c) for c in coef):
            raise ValueError("plan calibration coefficients must be finite")
        metrics = dict(d.get("metrics", {}))
        for b in metrics.get("reliability", []):  # every key plan_success reads, so a bad file never fails a plan
            if not all(isinstance(b.get(k), int | float) and 0.0 <= b[k] <= 1.0
                       for k in ("lo", "hi", "low", "high", "rate")):
                raise ValueError("plan calibration reliability bins need lo, hi, low, high, rate in [0, 1]")
            if not all(isinstance(b.get(k), int | float) and b[k] >= 0 for k in ("plans", "executions")):
                raise ValueError("plan calibration reliability bins need plans and executions counts >= 0")
        pm = d.get("product_map")
        if pm is not None:
            a, b = pm.get("a"), pm.get("b")
            if not all(isinstance(v, int | float) and math.isfinite(v) for v in (a, b)) or b <= 0.0:
                raise ValueError("plan calibration product_map needs finite a and b > 0")
            pm = (float(a), float(b))
        return cls(coef, PLAN_FEATURES, metrics, str(d.get("source", "")), pm)


def load_plan_calibration(directory: str | Path) -> PlanCalibration | None:
    """``<directory>/plan_calibration.json``, or None when absent."""
    f = Path(directory) / PLAN_FILE
    return PlanCalibration.from_json(json.loads(f.read_text())) if f.is_file() else None


# ---- a plan's served success with its interval --------------------------------------------------------------------
#: z of the two-sided 95 % Wilson interval
WILSON_Z = 1.959963984540054


def wilson(rate: float, n: float, z: float = WILSON_Z) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate observed over ``n`` trials ((0, 1) for n = 0)."""
    if n <= 0:
        return 0.0, 1.0
    centre = (rate + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(max(rate * (1 - rate) / n + z * z / (4 * n * n), 0.0))
    return max(0.0, centre - half), min(1.0, centre + half)


def plan_reliability(p: np.ndarray, rate: np.ndarray, executions: np.ndarray, bins: int = 10) -> list[dict[str, Any]]:
    """Per non-empty bin of predicted plan success: its range, mean prediction, the measured success rate of the
    plans in it (weighted by executions), the plans and executions, and the 95 % Wilson interval of that rate
    counting **plans** (one plan's executions share its route and fail together, so they are not independent)."""
    out = []
    for b in reliability(p, rate, executions, bins):
        lo, hi = wilson(b["rate"], b["n"])
        out.append({"lo": b["lo"], "hi": b["hi"], "p_mean": b["p_mean"], "rate": b["rate"], "plans": b["n"],
                    "executions": b["weight"], "low": lo, "high": hi})
    return out


def plan_success(edge_p: list[float] | np.ndarray, plan_model: PlanCalibration | None = None) -> dict[str, Any]:
    """A plan's predicted success as served with the plan: ``p``, an interval ``low``–``high`` and the ``method``.

    - ``learned_aggregation`` (``plan_model`` given, i.e. ``plan_calibration.json`` loaded and the plan's edges
      come from the calibrated predictors it was fitted on): p = the aggregation; the interval is the 95 % Wilson
      interval of the measured success rate of the executed plans whose cross-fitted prediction fell in the same
      bin of ``plan_model.metrics["reliability"]`` (counting plans: see ``plan_reliability``). ``bin`` says which.
      Without bins in the file the interval is (0, 1).
    - ``edge_product``: p = Π p (independent edges); the interval is the range of the plan's success under *any*
      dependence between its edges, given their p (Fréchet–Hoeffding): max(0, 1 − Σ (1 − p_i)) ≤ P ≤ min p_i.
      It says nothing about whether the edge p themselves are right.
    """
    q = np.clip(np.asarray(edge_p, np.float64), 0.0, 1.0)
    prod = float(np.prod(q)) if len(q) else 1.0
    if plan_model is not None:
        p = plan_model.predict(q) if len(q) else P_MAX
        rel = plan_model.metrics.get("reliability") or []
        b = next((r for r in rel if r["lo"] <= p < r["hi"] or (r["hi"] >= 1.0 and p >= r["lo"])), None)
        out: dict[str, Any] = {"p": p, "low": 0.0, "high": 1.0, "method": "learned_aggregation",
                               "edge_product": prod}
        if b is not None:
            out.update(low=float(b["low"]), high=float(b["high"]),
                       bin={k: b[k] for k in ("lo", "hi", "rate", "plans", "executions")})
        return out
    low = float(max(0.0, 1.0 - np.sum(1.0 - q))) if len(q) else 1.0
    high = float(q.min()) if len(q) else 1.0
    return {"p": prod, "low": low, "high": high, "method": "edge_product", "edge_product": prod}


def plan_model_info(plan_model: PlanCalibration | None) -> dict[str, Any]:
    """What ``GET /v1/models`` shows of the plan-level aggregation."""
    if plan_model is None:
        return {"loaded": False, "method": "edge_product",
                "interval": "Fréchet–Hoeffding bounds of the plan's success under any dependence between its edges"}
    m = plan_model.metrics
    cf = m.get("cross_fitted", {})
    return {"loaded": True, "method": "learned_aggregation", "features": list(plan_model.features),
            "coef": list(plan_model.coef), "source": plan_model.source, "plans": m.get("plans"),
            "ece": cf.get("learned", {}).get("ece"), "brier": cf.get("learned", {}).get("brier"),
            "ece_edge_product": cf.get("prod_cal", {}).get("ece"),
            "min_success_map": None if plan_model.product_map is None else {
                "a": plan_model.product_map[0], "b": plan_model.product_map[1],
                "what": "min_success constrains σ(a + b·logit Π p) of the calibrated edges",
                "ece": cf.get("product_map", {}).get("ece")},
            "reliability": m.get("reliability", []),
            "interval": "95 % Wilson interval of the measured success rate of the executed plans predicted in the "
                        "same bin (cross-fitted by course, counting plans)"}
