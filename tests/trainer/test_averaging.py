"""Weight averaging of exported policies (s3d_trainer.averaging): folding the normaliser, checks, the CLI."""

import json
import os
from pathlib import Path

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
    with pytest.raises(ValueError, match="stage"):
        average_policies([_random_policy(rng, meta={"stage": 4}), _random_policy(rng, meta={"stage": 5})])
    with pytest.raises(ValueError, match="run_id"):  # two runs of a stage: no path between them in weight space
        average_policies([_random_policy(rng, meta={"run_id": "a"}), _random_policy(rng, meta={"run_id": "b"})])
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
    assert card["averaged"]["sources"][0]["file"] == str(srcs[0].resolve())  # outside the repository: absolute


def _bad_inputs(tmp: Path) -> dict[str, tuple[list[str], str]]:
    """Name -> (argv after ``average-policy``, a phrase of the error). Every file named here is made below."""
    rng = np.random.default_rng(3)
    good = _random_policy(rng).save(tmp / "good.npz")
    other = _random_policy(rng, dims=(9, 12, 8, 3)).save(tmp / "other.npz")
    (tmp / "truncated.npz").write_bytes(good.read_bytes()[:200])  # a trainer killed mid-copy
    (tmp / "text.npz").write_text("not a policy")
    np.savez(tmp / "nometa.npz", w0=np.zeros((2, 2)))
    (tmp / "outdir.npz").mkdir()
    bad_card = tmp / "badcard"
    bad_card.mkdir()
    (bad_card / "card.json").write_text("{not json")
    out = str(tmp / "x.npz")
    return {
        "nothing": (["--out", out], "give policy files"),
        "missing": ([str(tmp / "missing.npz"), "--out", out], "no such policy file"),
        "last without stage": (["--last", "2", "--out", out], "give policy files"),
        "files and --last": ([str(good), "--stage", "5", "--last", "1", "--out", out], "not both"),
        "twice": ([str(good), str(good), "--out", out], "named twice"),
        "shapes": ([str(other), str(good), "--out", out], "layer shapes"),
        "truncated": ([str(tmp / "truncated.npz"), str(good), "--out", out], "cannot read policy"),
        "not an npz": ([str(tmp / "text.npz"), str(good), "--out", out], "cannot read policy"),
        "no meta": ([str(tmp / "nometa.npz"), str(good), "--out", out], "cannot read policy"),
        "out is a folder": ([str(good), "--out", str(tmp / "outdir.npz")], "--out must be a .npz file"),
        "out not npz": ([str(good), "--out", str(tmp / "x.json")], "--out must be a .npz file"),
        "card unreadable": ([str(good), "--out", str(bad_card / "policy.npz")], "cannot read"),
    }


BAD_CASES = ("nothing", "missing", "last without stage", "files and --last", "twice", "shapes", "truncated",
             "not an npz", "no meta", "out is a folder", "out not npz", "card unreadable")


def test_bad_cases_cover_every_bad_input(tmp_path):
    assert set(_bad_inputs(tmp_path)) == set(BAD_CASES)


@pytest.mark.parametrize("case", BAD_CASES)
def test_average_policy_cli_bad_input_is_a_usage_error_and_writes_nothing(case, tmp_path, capsys):
    argv, phrase = _bad_inputs(tmp_path)[case]
    before = sorted(p.name for p in tmp_path.rglob("*"))
    with pytest.raises(SystemExit) as exc:
        main(["average-policy", *argv])
    assert exc.value.code == 2
    assert phrase in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # no output, no temporary file


def test_snapshot_files_are_one_runs_last_k_by_steps(tmp_path):
    d = tmp_path / "stage5" / "snapshots"
    for run_id, steps in (("old", (7, 9000)), ("new", (5, 40, 300, 2000))):
        (d / run_id).mkdir(parents=True)
        for s in steps:
            (d / run_id / f"policy-{s:012d}.npz").write_bytes(b"")
    os.utime(d / "old" / f"policy-{9000:012d}.npz", (1, 1))  # the old run's snapshots are older
    os.utime(d / "old" / f"policy-{7:012d}.npz", (1, 1))
    # the run of the newest snapshot, never the old run's higher step counts
    assert [p.name for p in snapshot_files(5, 2, runs_dir=tmp_path)] == ["policy-000000000300.npz",
                                                                        "policy-000000002000.npz"]
    assert len(snapshot_files(5, 10, runs_dir=tmp_path)) == 4 and snapshot_files(4, 2, runs_dir=tmp_path) == []
    assert [p.name for p in snapshot_files(5, 5, runs_dir=tmp_path, run_id="old")] == ["policy-000000000007.npz",
                                                                                       "policy-000000009000.npz"]
