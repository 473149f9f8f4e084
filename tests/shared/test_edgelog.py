"""Executions as cost data (issue 15): a real execution's edges written in the cost-dataset format, consistent with
the executor's own result, readable by the trainer's loader and unioned with other datasets."""

import json

import numpy as np
import pytest

from s3d_shared import maps
from s3d_shared.capability import models_dir
from s3d_shared.costs.base import edge_features
from s3d_shared.edgelog import STATUS_CODES, EdgeLogger, layout_id, path_inputs
from s3d_shared.executor import ExecConfig, execute_plan
from s3d_shared.patch import extract_patches
from s3d_shared.policy import ZeroPolicy, load_policy
from s3d_shared.rules import SERVICE
from s3d_shared.traversal import segment_features


def _policy():
    p = models_dir() / "policy" / "policy.npz"
    return load_policy(p) if p.is_file() else ZeroPolicy()


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    root = tmp_path_factory.mktemp("edges")
    t = maps.MapCanvas(6.0, 4.0, 0.05).rect(3.2, 4.0, 0.0, 4.0, 0.1).build("step")
    wp = np.array([[1.0, 2.0, 0.0], [2.2, 2.0, 0.0], [3.6, 2.4, np.arctan2(0.4, 1.4)], [4.6, 2.4, 0.0]])
    cfg = ExecConfig.of(SERVICE, trials=3, seed=0, edge_timeout_base_s=2.0)
    log = EdgeLogger(root, t, wp, cfg, world="executions", policy="default", gap_depth_m=0.15, name="exec-1")
    res = execute_plan(t, wp, _policy(), cfg, on_step=log.on_step, on_event=log.on_event)
    return root, t, wp, res, log.finish(res)


def test_shard_matches_the_execution(logged):
    root, t, wp, res, path = logged
    assert path == root / "executions" / f"shard_L{layout_id(t)}_exec-1.npz"
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    n, k = len(wp) - 1, 3
    assert d["patch"].shape == (n, 40, 32) and d["trial_status"].shape == (n, k)
    for e in range(n):
        s = res.edges[e]
        assert d["n_attempts"][e] == s.attempts and d["n_success"][e] == s.successes
        for i, tr in enumerate(res.trials):
            assert d["trial_status"][e, i] == STATUS_CODES[tr.edges[e].status]
            assert d["trial_energy_j"][e, i] == pytest.approx(tr.edges[e].energy_j, rel=1e-5)
            assert d["trial_time_s"][e, i] == pytest.approx(tr.edges[e].time_s, rel=1e-5)
        if s.successes:
            assert d["energy_j"][e] == pytest.approx(s.energy_j_mean, rel=1e-5)
            assert d["time_s"][e] == pytest.approx(s.time_s_mean, rel=1e-5)
    # inputs: the patch at waypoint e along its heading, (d, delta) of e -> e+1, the segment's obstacles
    np.testing.assert_allclose(d["patch"], extract_patches(t, wp[:-1, 0], wp[:-1, 1], wp[:-1, 2]))
    h = np.arctan2(np.diff(wp[:, 1]), np.diff(wp[:, 0]))
    np.testing.assert_allclose(d["features"], edge_features(np.hypot(np.diff(wp[:, 0]), np.diff(wp[:, 1])),
                                                            (h - wp[:-1, 2] + np.pi) % (2 * np.pi) - np.pi), atol=1e-6)
    ob = segment_features(t, wp[:-1, 0], wp[:-1, 1], wp[1:, 0], wp[1:, 1], 0.15).as_array()
    np.testing.assert_allclose(d["obstacles"], ob, atol=1e-6)
    assert d["obstacles"][1, 0] > 0.05  # edge 1 climbs the 0.1 m step
    # arrival state: where a trial reached waypoint e, its yaw error is within the heading rule
    got = np.isfinite(d["trial_yaw_err_rad"])
    reached = d["trial_status"][:, :] != STATUS_CODES["not_started"]
    assert got[reached].all() and np.all(np.abs(d["trial_yaw_err_rad"][got]) <= np.radians(5) + 1e-6)
    assert np.all(d["trial_arrival_speed_mps"][got] >= 0)
    meta = json.loads((root / "executions" / "meta.json").read_text())
    assert meta["schema"] == "s3d.costdata/1" and meta["rules"]["start_offset_m"] == SERVICE.start_offset_m


def test_the_trainer_reads_logged_edges_and_unions_them(logged, tmp_path):
    from s3d_trainer.costs.collect import load_dataset, load_datasets

    root, t, wp, res, _ = logged
    d = load_dataset(root, None)
    assert len(d["layout"]) == len(wp) - 1 and set(d["world"]) == {"executions"}
    # a second root, with fewer trials per sample and the same layout id: kept apart and padded
    other = tmp_path / "other"
    cfg = ExecConfig.of(SERVICE, trials=2, seed=1)
    log = EdgeLogger(other, t, wp[:2], cfg, world="executions", gap_depth_m=0.15, name="exec-2")
    log.finish(execute_plan(t, wp[:2], _policy(), cfg, on_step=log.on_step, on_event=log.on_event))
    u = load_datasets([root, other])
    assert len(u["layout"]) == len(wp) - 1 + 1 and u["trial_status"].shape[1] == 3
    assert len(set(u["layout"].tolist())) == 2  # the roots' layouts stay distinct split units
    assert u["trial_status"][-1, 2] == STATUS_CODES["not_started"] and np.isnan(u["trial_time_s"][-1, 2])


def test_path_inputs_of_a_single_edge():
    t = maps.flat(4, 4)
    inp = path_inputs(t, np.array([[1.0, 1.0, 0.5], [2.0, 1.0, 0.0]]), 0.15)
    assert inp["patch"].shape == (1, 40, 32) and inp["features"][0, 1] == pytest.approx(-0.5)
    assert np.all(inp["obstacles"] == 0)
