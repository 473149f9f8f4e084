"""Weight averaging of exported policies (s3d_trainer.averaging): folding the normaliser, checks, the CLI."""

import json

import numpy as np
import pytest

from s3d_shared.policy import MLPPolicy
from s3d_trainer.__main__ import main
from s3d_trainer.averaging import average_policies, fold_normaliser, snapshot_files

META = {"obs_version": "s3d-obs-v2", "action_scale": 0.25, "action_clip": 5.0, "control_dt": 0.02, "total_steps": 100}


def _random_policy(rng, dims=(9, 16, 8, 3), meta=None) -> MLPPolicy:
    ws = [rng.normal(0, 0.5, (o, i)) for i, o in zip(dims[:-1], dims[1:])]
    bs = [rng.normal(0, 0.1, o) for o in dims[1:]]
    return MLPPolicy(ws, bs, rng.normal(0, 1, dims[0]), rng.uniform(0.5, 2.0, dims[0]), dict(META, **(meta or {})))


def _renormalised(pol: MLPPolicy, mean: np.ndarray, std: np.ndarray) -> MLPPolicy:
    """The same function as ``pol`` with another observation normaliser (first layer re-expressed)."""
    w, b = fold_normaliser(pol)
    inv = 1.0 / (std + float(pol.meta["obs_eps"]))
    return MLPPolicy([w / inv[None, :], *pol.weights[1:]], [b + w @ mean, *pol.biases[1:]], mean, std,
                     dict(pol.meta))


def test_average_folds_each_normaliser_and_averages_the_layers():
    rng = np.random.default_rng(0)
    a, b = _random_policy(rng), _random_policy(rng, meta={"total_steps": 200})
    obs = rng.normal(0, 2, (64, 9)).astype(np.float32)
    # a policy averaged with itself under another normaliser is that policy: the normalisers are folded in
    # (averaging the raw w0/b0 of the two files would give another function)
    a2 = _renormalised(a, rng.normal(0, 1, 9).astype(np.float32), rng.uniform(0.5, 2, 9).astype(np.float32))
    assert np.allclose(a2.act(obs), a.act(obs), atol=1e-4)
    assert np.allclose(average_policies([a2, a]).act(obs), a.act(obs), atol=1e-4)
    naive = MLPPolicy([(a.weights[0] + a2.weights[0]) / 2, *a.weights[1:]],
                      [(a.biases[0] + a2.biases[0]) / 2, *a.biases[1:]], a.obs_mean, a.obs_std, a.meta)
    assert not np.allclose(naive.act(obs), a.act(obs), atol=1e-2)
    # two different policies: hidden layers are the weighted mean, the first layer the mean in raw-obs space
    m = average_policies([a, b], weights=[1.0, 3.0])
    for li in (1, 2):
        assert np.allclose(m.weights[li], 0.25 * a.weights[li] + 0.75 * b.weights[li], atol=1e-6)
    wm, bm = fold_normaliser(m)
    (wa, ba), (wb, bb) = fold_normaliser(a), fold_normaliser(b)
    assert np.allclose(wm, 0.25 * wa + 0.75 * wb, atol=1e-5) and np.allclose(bm, 0.25 * ba + 0.75 * bb, atol=1e-4)
    # the last policy's normaliser and metadata lead; the sources are listed
    assert np.array_equal(m.obs_mean, b.obs_mean) and m.meta["total_steps"] == 200
    assert [s["total_steps"] for s in m.meta["averaged_from"]] == [100, 200]
    assert [s["weight"] for s in m.meta["averaged_from"]] == [0.25, 0.75]


def test_average_refuses_policies_that_do_not_match():
    rng = np.random.default_rng(1)
    a = _random_policy(rng)
    with pytest.raises(ValueError, match="layer shapes"):
        average_policies([_random_policy(rng, dims=(9, 12, 8, 3)), a])
    with pytest.raises(ValueError, match="action_scale"):
        average_policies([_random_policy(rng, meta={"action_scale": 0.5}), a])
    with pytest.raises(ValueError, match="obs_version"):
        average_policies([_random_policy(rng, meta={"obs_version": "s3d-obs-v1"}), a])
    with pytest.raises(ValueError, match="weights"):
        average_policies([a, a], weights=[1.0, -1.0])
    with pytest.raises(ValueError, match="at least one"):
        average_policies([])


def test_average_policy_cli_writes_the_average_and_records_its_sources(tmp_path, capsys):
    rng = np.random.default_rng(2)
    srcs = [_random_policy(rng, meta={"total_steps": s}).save(tmp_path / f"p{s}.npz") for s in (10, 20, 30)]
    out_dir = tmp_path / "policy-next"
    out_dir.mkdir()
    (out_dir / "card.json").write_text(json.dumps({"stages": {"5": {}}}))
    assert main(["average-policy", *map(str, srcs), "--out", str(out_dir / "policy.npz")]) == 0
    assert "averaged 3 policies (steps 10 .. 30)" in capsys.readouterr().out
    pol = MLPPolicy.load(out_dir / "policy.npz")
    ref = average_policies([MLPPolicy.load(p) for p in srcs])
    obs = rng.normal(0, 1, (8, 9)).astype(np.float32)
    assert np.allclose(pol.act(obs), ref.act(obs), atol=1e-6)
    card = json.loads((out_dir / "card.json").read_text())
    assert card["stages"] == {"5": {}}  # the rest of the card stays
    assert [s["total_steps"] for s in card["averaged"]["sources"]] == [10, 20, 30]
    assert all(len(s["sha256"]) == 64 for s in card["averaged"]["sources"])
    assert len(card["averaged"]["out_sha256"]) == 64
    # bad input is a usage error (exit 2), and nothing is written
    for argv in (["average-policy", "--out", str(tmp_path / "x.npz")],
                 ["average-policy", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "x.npz")],
                 ["average-policy", "--last", "2", "--out", str(tmp_path / "x.npz")]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
    assert not (tmp_path / "x.npz").exists()


def test_snapshot_files_are_the_last_k_by_steps(tmp_path):
    d = tmp_path / "stage5" / "snapshots"
    d.mkdir(parents=True)
    for s in (5, 40, 300, 2000):
        (d / f"policy-{s:012d}.npz").write_bytes(b"")
    assert [p.name for p in snapshot_files(5, 2, runs_dir=tmp_path)] == ["policy-000000000300.npz",
                                                                        "policy-000000002000.npz"]
    assert len(snapshot_files(5, 10, runs_dir=tmp_path)) == 4 and snapshot_files(4, 2, runs_dir=tmp_path) == []
