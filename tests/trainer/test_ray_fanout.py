"""collect and eval-policy on a real local Ray instance (``--ray local`` / ``S3D_RAY_ADDRESS``): the same dataset and
the same capability curves as the local run, from tasks that ran in Ray's worker processes."""

import json
import os

import numpy as np
import pytest

from s3d_shared.capability import PROVISIONAL, models_dir
from s3d_shared.observation import OBS_DIM
from s3d_shared.policy import MLPPolicy
from s3d_trainer import fanout
from s3d_trainer.costs.collect import CollectConfig, collect, load_dataset
from s3d_trainer.evaluate import run_eval

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def local_ray():
    fanout._init("local", 2)
    yield
    fanout.shutdown()


def _policy():
    p = models_dir() / "policy" / "policy.npz"
    return str(p) if p.is_file() else None


def test_the_address_comes_from_the_flag_then_the_environment(monkeypatch):
    monkeypatch.delenv(fanout.RAY_ENV, raising=False)
    assert fanout.ray_address(None) is None
    monkeypatch.setenv(fanout.RAY_ENV, "auto")
    assert fanout.ray_address(None) == "auto" and fanout.ray_address("ray://h:10001") == "ray://h:10001"


def test_tasks_run_in_ray_workers_and_every_result_comes_back(local_ray):
    got = list(fanout.ray_map_unordered(lambda _: os.getpid(), range(1), "local"))
    assert got and got[0] != os.getpid()
    out = sorted(fanout.ray_map_unordered(lambda x: -x, [-3, -1, -2, 5, -4], "local", max_in_flight=2))
    assert out == [-5, 1, 2, 3, 4]


def test_a_tiny_collection_on_ray_equals_the_local_one(local_ray, tmp_path):
    cfg = CollectConfig(world="block", layouts=1, tasks_per_arena=2, trials=2, sizes=[0.0, 0.1], shard_size=1,
                        edge_timeout_base_s=1.0, edge_timeout_per_m_s=1.0)
    here = collect(cfg, tmp_path / "local", _policy(), cap=PROVISIONAL, progress=False)
    there = collect(cfg, tmp_path / "ray", _policy(), cap=PROVISIONAL, progress=False, ray="local")
    assert there["new_samples"] == here["new_samples"] == 4 and there["shards"] == here["shards"] == 4
    a, b = load_dataset(tmp_path / "local"), load_dataset(tmp_path / "ray")
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    meta = json.loads((tmp_path / "ray" / "block" / "meta.json").read_text())
    assert meta["runs"][-1]["ray"] == "local"


def test_eval_policy_curves_on_ray_equal_the_local_ones(local_ray, tmp_path):
    rng = np.random.default_rng(1)
    pol = MLPPolicy([rng.standard_normal((12, OBS_DIM)) * 0.01], [np.zeros(12)], np.zeros(OBS_DIM),
                    np.ones(OBS_DIM), {"stage": 0})
    p = pol.save(tmp_path / "p.npz")
    here = run_eval(trials=1, policy_path=p, out_path=tmp_path / "a" / "capability.json", quick=True,
                    log=lambda s: None)
    lines: list[str] = []
    there = run_eval(trials=1, policy_path=p, out_path=tmp_path / "b" / "capability.json", quick=True,
                     log=lines.append, ray="local")
    drop = {"wall_s", "eval_wall_s", "finished_utc", "generated_utc"}

    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in drop}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x

    assert strip(there["curves"]) == strip(here["curves"])
    assert list(there["curves"]) == list(here["curves"])
    assert any(line.startswith("[eval] block_up") for line in lines)  # the workers' log lines reach the driver


def test_the_cli_takes_the_ray_address_from_the_environment(local_ray, tmp_path, monkeypatch):
    """``collect`` with S3D_RAY_ADDRESS=local runs on Ray (here the instance already up): the run says so."""
    from s3d_trainer.__main__ import main

    monkeypatch.setenv(fanout.RAY_ENV, "local")
    assert main(["collect", "--world", "block", "--layouts", "1", "--tasks-per-arena", "1", "--trials", "1",
                 "--n-sizes", "1", "--out", str(tmp_path), "--no-manifest", "--policy", "zero"]) == 0
    meta = json.loads((tmp_path / "block" / "meta.json").read_text())
    assert meta["runs"][-1]["ray"] == "local" and meta["runs"][-1]["samples"] > 0
