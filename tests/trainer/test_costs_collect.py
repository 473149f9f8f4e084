"""Cost-dataset collection on a tiny world with 2 robots: a valid, consistent, resumable dataset (real MuJoCo)."""

import json

import numpy as np
import pytest

from s3d_shared.capability import PROVISIONAL, models_dir
from s3d_shared.terrain import TerrainMap
from s3d_trainer.costs.collect import STATUS_CODES, CollectConfig, collect, load_dataset
from s3d_trainer.costs.datasheet import write_datasheet


def reference_patches(t: TerrainMap, starts: np.ndarray) -> np.ndarray:
    """The patch of thesis Fig 3.8 written out from its literal geometry, independently of ``extract_patches``:
    40 x 32 cells of 0.086 m, row 0 the front (2.752 m ahead), column 0 the robot's left (1.376 m), heights of the
    containing map cell relative to the ground under the robot (off the map: the robot's own ground)."""
    fwd = 2.752 - (np.arange(40) + 0.5) * 0.086
    left = 1.376 - (np.arange(32) + 0.5) * 0.086
    out = []
    for x, y, psi in starts.astype(np.float64):
        f, lft = np.meshgrid(fwd, left, indexing="ij")
        px = x + f * np.cos(psi) - lft * np.sin(psi)
        py = y + f * np.sin(psi) + lft * np.cos(psi)
        ground = float(t.height_at(np.array([x]), np.array([y]))[0])
        out.append(t.height_at(px, py, outside=ground) - ground)
    return np.asarray(out, np.float32)


def _policy():
    p = models_dir() / "policy" / "policy.npz"
    return str(p) if p.is_file() else None  # None = the zero-action policy


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("costdata")
    cfg = CollectConfig(world="block", layouts=1, tasks_per_arena=2, trials=2, sizes=[0.0, 0.1], shard_size=3,
                        edge_timeout_base_s=1.0, edge_timeout_per_m_s=1.0)
    res = collect(cfg, root, _policy(), cap=PROVISIONAL, progress=False)
    return root, cfg, res


def test_collection_writes_a_valid_dataset(tiny):
    root, cfg, res = tiny
    assert res["new_samples"] == 4 and res["shards"] == 2
    d = load_dataset(root)
    n, k = 4, 2
    assert d["patch"].shape == (n, 40, 32) and d["features"].shape == (n, 4) and d["obstacles"].shape == (n, 4)
    assert d["trial_status"].shape == (n, k) and set(np.unique(d["trial_status"])) <= set(STATUS_CODES.values())
    assert np.all(d["world"] == "block") and np.all(d["n_trials"] == k)
    ok = d["trial_status"] == STATUS_CODES["reached"]
    started = d["trial_status"] != STATUS_CODES["not_started"]
    np.testing.assert_array_equal(d["n_success"], ok.sum(1))
    np.testing.assert_array_equal(d["n_attempts"], started.sum(1))
    has = d["n_attempts"] > 0
    np.testing.assert_allclose(d["success_rate"][has], (d["n_success"] / np.maximum(d["n_attempts"], 1))[has])
    assert np.all(np.isnan(d["success_rate"][~has]))
    for i in range(n):  # summaries are means over the successful robots only
        if ok[i].any():
            assert d["energy_j"][i] == pytest.approx(d["trial_energy_j"][i][ok[i]].mean(), rel=1e-5)
            assert d["time_s"][i] == pytest.approx(d["trial_time_s"][i][ok[i]].mean(), rel=1e-5)
        else:
            assert np.isnan(d["energy_j"][i]) and np.isnan(d["time_s"][i])
    assert np.all(d["trial_energy_j"] >= d["trial_energy_signed_j"] - 1e-4)  # Σ|τω| ≥ Σ τω
    assert np.all(d["trial_energy_j"] >= 0) and np.all(d["trial_time_s"] >= 0)
    # features are the measured edge's; the patch is the stored map's at S along ψ
    delta = np.arctan2(d["goal"][:, 1] - d["start"][:, 1], d["goal"][:, 0] - d["start"][:, 0]) - d["start"][:, 2]
    np.testing.assert_allclose(d["features"][:, 2], np.sin(delta), atol=1e-5)
    with np.load(root / "block" / "layout_0.npz", allow_pickle=False) as z:
        t = TerrainMap(z["heights"], float(z["resolution"]), tuple(z["origin"]))
    np.testing.assert_allclose(reference_patches(t, d["start"]), d["patch"], atol=1e-6)
    meta = json.loads((root / "block" / "meta.json").read_text())
    assert meta["total_tasks"] == n and meta["cfg"]["trials"] == k and meta["policy"]


def test_collection_resumes_and_refuses_a_different_config(tiny):
    root, cfg, _ = tiny
    again = collect(cfg, root, _policy(), cap=PROVISIONAL, progress=False)
    assert again["new_samples"] == 0 and again["shards"] == 2
    (root / "block" / "shard_L0_0001.npz").unlink()  # an interrupted run: the missing shard is redone
    again = collect(cfg, root, _policy(), cap=PROVISIONAL, progress=False)
    assert again["new_samples"] == 1
    other = CollectConfig(**{**cfg.__dict__, "trials": 3})
    with pytest.raises(RuntimeError, match="different"):
        collect(other, root, _policy(), cap=PROVISIONAL, progress=False)


def test_datasheet_counts_the_samples(tiny):
    root, _, _ = tiny
    md = write_datasheet(root).read_text()
    assert "| block | 4 / 4 planned |" in md
    assert (root / "success_histogram.png").is_file() and (root / "cost_distributions.png").is_file()
