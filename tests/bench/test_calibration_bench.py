"""bench/calibration.py: a tiny real run (plan, execute K = 2 in MuJoCo, log edges, report) and the analysis on
hand-made records (cross-fitting, bias)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import calibration as bench  # noqa: E402


def test_tiny_run_writes_report_plots_cache_and_edge_data(tmp_path):
    args = ["--families", "blocks", "--levels", "0", "--pairs", "1", "--k", "2", "--planners", "energy",
            "--out-dir", str(tmp_path), "--json", str(tmp_path / "plans.json"), "--log-edges", str(tmp_path / "edges")]
    assert bench.main(args) == 0
    recs = json.loads((tmp_path / "plans.json").read_text())
    assert len(recs) == 1 and recs[0]["planned"] and recs[0]["k"] == 2
    r = recs[0]
    assert len(r["edge_p_raw"]) == len(r["edge_p_cal"]) == len(r["waypoints"]) - 1 == len(r["edge_attempts"])
    md = (tmp_path / "calibration.md").read_text()
    assert "**1 executed × K = 2**" in md and "Π p, calibrated edges" in md
    assert (tmp_path / "calibration_plans.png").is_file() and (tmp_path / "calibration_costs.png").is_file()
    shards = list((tmp_path / "edges" / "plans").glob("shard_*.npz"))
    assert len(shards) == 1
    with np.load(shards[0], allow_pickle=False) as z:
        assert z["n_trials"].tolist() == [2] * len(r["edge_p_raw"])
        assert z["n_attempts"].tolist() == r["edge_attempts"]
    # a rerun reuses the cached execution (no new shard, same record)
    assert bench.main(args) == 0
    assert json.loads((tmp_path / "plans.json").read_text()) == recs


def test_two_workers_give_the_records_one_gives(tmp_path):
    """The same two plans, executed K = 2 times here and over two processes: the same records, in task order."""
    base = ["--families", "blocks", "gaps", "--levels", "0", "--pairs", "1", "--k", "2", "--planners", "energy"]
    recs = []
    for w in (1, 2):
        d = tmp_path / f"w{w}"
        assert bench.main([*base, "--workers", str(w), "--out-dir", str(d), "--json", str(d / "plans.json")]) == 0
        recs.append(json.loads((d / "plans.json").read_text()))
    strip = [[{k: v for k, v in r.items() if k != "plan_s"} for r in rs] for rs in recs]
    assert len(strip[0]) == 2 and [r["family"] for r in strip[0]] == ["blocks", "gaps"]
    assert strip[0] == strip[1]


def _rec(course, edge_p, success, k=10, e_pred=100.0, e_meas=80.0, t_pred=10.0, t_meas=12.5, family="f"):
    return {"course": course, "family": family, "planned": True, "k": k, "success": success, "edge_p_raw": edge_p,
            "edge_p_cal": edge_p, "edge_attempts": [k] * len(edge_p), "edge_successes": [k] * len(edge_p),
            "predicted": {"energy_j": e_pred, "time_s": t_pred, "success_p": float(np.prod(edge_p))},
            "energy_j_mean": e_meas, "time_s_mean": t_meas}


def test_analysis_cross_fits_by_course_and_measures_bias():
    rng = np.random.default_rng(0)
    names = [f"c{i}" for i in range(40)]
    assert {bench.course_fold(n) for n in names} == {0, 1}
    recs = []
    for n in names:
        p = list(rng.uniform(0.7, 1.0, rng.integers(3, 10)))
        recs.append(_rec(n, p, int(rng.binomial(10, min(p)))))
    recs.append({"course": "x", "family": "f", "planned": False, "code": "no_valid_path"})
    res = bench.analyse(recs)
    assert res["plans_executed"] == 40 and res["plans_refused"] == 1 and res["executions"] == 400
    pp = res["_pp"]
    assert np.isfinite(pp["learned"]).all()  # every plan predicted by the fold it was not fitted on
    pl = res["plan_level"]
    assert pl["learned"]["ece"] < pl["prod_cal"]["ece"]  # these plans fail as their weakest edge does
    b = res["cost_bias"]["all"]
    assert b["energy_bias"] == pytest.approx(0.25) and b["time_bias"] == pytest.approx(-0.2)
    assert b["energy_spread"] == pytest.approx(0.0, abs=1e-12)
    assert res["edge_level_on_plans"]["raw"]["n"] == sum(len(r["edge_p_raw"]) for r in recs[:-1])


def test_relief_calibration_is_cross_fitted_and_fixes_what_relief_edges_do():
    """Plans whose relief edges (p 0.99 stated) succeed 80 %: the relief calibration, fitted on the other fold,
    brings both the edges and the plans near what they measured; flat edges keep their p."""
    rng = np.random.default_rng(2)
    recs = []
    for i in range(60):
        n = int(rng.integers(3, 7))
        relief = [0.2 if j % 2 else 0.0 for j in range(n)]
        ok_edges = [int(rng.binomial(10, 0.8 if h else 0.99)) for h in relief]
        r = _rec(f"c{i}", [0.99] * n, int(min(ok_edges)))
        r.update(edge_relief_m=relief, edge_successes=ok_edges, edge_p_base=[0.99] * n)
        recs.append(r)
    e = bench.relief_edges(recs)
    assert len(e["p"]) == sum(len(r["edge_p_cal"]) // 2 for r in recs)
    rel = bench.fit_relief(recs)
    assert abs(float(rel.apply(np.array([0.99]), np.array([0.2]))[0]) - 0.8) < 0.03
    assert bench.served_p(recs[0], rel)[0] == 0.99  # a flat edge
    assert bench.fit_relief(recs[:3]) is None  # too few relief edges
    res = bench.analyse(recs)
    el = res["edge_level_on_plans"]
    assert el["relief-calibrated (cross-fitted), relief edges"]["ece"] < 0.05
    assert el["calibrated, relief edges"]["ece"] > 0.15
    pl = res["plan_level"]
    assert pl["prod_relief"]["ece"] < pl["prod_cal"]["ece"]


def test_write_plan_model_writes_the_relief_map_or_removes_a_stale_one(tmp_path, monkeypatch):
    from s3d_shared.costs.calibration import PLAN_FILE, RELIEF_FILE, load_relief_calibration

    monkeypatch.setenv("S3D_MODELS_DIR", str(tmp_path))
    (tmp_path / "predictors").mkdir()
    rng = np.random.default_rng(3)
    recs = []
    for i in range(40):
        r = _rec(f"c{i}", [0.99] * 4, int(rng.binomial(10, 0.8)))
        r.update(edge_relief_m=[0.2, 0.0, 0.2, 0.0], edge_successes=[8, 10, 8, 10], edge_p_base=[0.99] * 4)
        recs.append(r)
    res = bench.analyse(recs)
    bench.write_plan_model(recs, res, "test")
    rel = load_relief_calibration(tmp_path / "predictors")
    assert rel is not None and rel.metrics["edges"] == 80 and (tmp_path / "predictors" / PLAN_FILE).is_file()
    flat = [_rec(f"c{i}", [0.99] * 4, 9) for i in range(10)]  # no relief edges: no relief map
    bench.write_plan_model(flat, bench.analyse(flat), "test")
    assert not (tmp_path / "predictors" / RELIEF_FILE).exists()
