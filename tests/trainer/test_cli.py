"""The trainer CLI end to end, as real subprocesses on tiny configs (a few seconds each): ``policy`` (fresh,
``--resume``, a new stage from the previous stage's checkpoint with ``--max-std``, a missing previous checkpoint),
``export-policy``, ``average-policy``, ``eval-policy``, and the cost pipeline ``collect`` → ``fit-analytical`` →
``predictors`` → ``datasheet`` (also through ``python -m s3d_trainer.costs.cli``).

Nothing is written into the repository: ``S3D_MODELS_DIR`` points every command at a temporary models folder, all
outputs go to tmp paths, and ``policy`` runs with the trainer's run folder (``<repo>/runs/policy``) moved into the
temporary folder too (the one module global ``s3d_trainer.train.REPO_ROOT``, set before the real ``__main__`` runs).
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from s3d_shared.policy import MLPPolicy

REPO = Path(__file__).resolve().parents[2]
COMMITTED_POLICY = REPO / "models" / "policy" / "policy.npz"
#: ``python -m s3d_trainer ARGS`` with the run folder under argv[1] instead of the repository's runs/.
SANDBOXED_MAIN = ("import runpy, sys; from pathlib import Path; import s3d_trainer.train as t; "
                  "t.REPO_ROOT = Path(sys.argv[1]); sys.argv = ['s3d_trainer', *sys.argv[2:]]; "
                  "runpy.run_module('s3d_trainer', run_name='__main__', alter_sys=True)")
TINY = ("--num-envs", "4", "--max-iterations", "1", "--budget-minutes", "2")
STEPS_PER_ITERATION = 4 * 24  # 4 envs x 24 steps per env (stages 1-2)


def models_folder(root: Path) -> Path:
    m = root / "models"
    m.mkdir(parents=True)
    shutil.copy(REPO / "models" / "capability.json", m / "capability.json")
    return m


def run(root: Path, *args: str, module: str = "s3d_trainer", sandbox: bool = False,
        timeout: int = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "S3D_MODELS_DIR": str(root / "models"), "S3D_TORCH_THREADS": "1", "MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-c", SANDBOXED_MAIN, str(root), *args] if sandbox else [sys.executable, "-m", module, *args]
    return subprocess.run(cmd, env=env, cwd=root, capture_output=True, text=True, timeout=timeout, check=False)


def ok(p: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert p.returncode == 0, f"stdout:\n{p.stdout[-3000:]}\nstderr:\n{p.stderr[-3000:]}"
    return p


def card(root: Path) -> dict:
    return json.loads((root / "models" / "policy" / "card.json").read_text())


@pytest.fixture(scope="module")
def stage1(tmp_path_factory):
    """A models folder holding a 1-iteration stage-1 policy made by ``policy --stage 1``."""
    root = tmp_path_factory.mktemp("cli_policy")
    models_folder(root)
    p = ok(run(root, "policy", "--stage", "1", *TINY, sandbox=True))
    return root, p


def test_policy_stage1_from_scratch_writes_checkpoint_export_and_card(stage1):
    root, p = stage1
    pol_dir = root / "models" / "policy"
    assert (pol_dir / "checkpoints" / "stage1.pt").is_file()
    assert (root / "runs" / "policy" / "stage1").is_dir()  # the run folder really is the sandboxed one
    c = card(root)
    assert c["latest_stage"] == 1
    assert c["stages"]["1"]["iterations"] == 1 and c["stages"]["1"]["total_steps"] == STEPS_PER_ITERATION
    pol = MLPPolicy.load(pol_dir / "policy.npz")
    assert (pol.obs_dim, pol.action_dim) == (181, 12) and pol.meta["stage"] == 1
    assert "checkpoint stage1.pt" in p.stdout


def test_policy_resume_continues_the_stage(stage1):
    root, _ = stage1
    p = ok(run(root, "policy", "--stage", "1", "--resume", "--desired-kl", "0.004", *TINY, sandbox=True))
    assert "resumed" in p.stdout and "at iteration 1" in p.stdout
    assert "PPO desired_kl 0.004" in p.stdout
    s1 = card(root)["stages"]["1"]
    assert s1["iterations"] == 2 and s1["total_steps"] == 2 * STEPS_PER_ITERATION
    # the run's KL target is in the stage's ppo record and in its own segment; the first segment kept the default
    assert s1["ppo"]["desired_kl"] == 0.004 and s1["ppo"]["learning_rate_now"] > 0.0
    assert [seg["ppo"]["desired_kl"] for seg in s1["segments"]] == [0.01, 0.004]


def test_policy_desired_kl_must_be_positive(tmp_path):
    models_folder(tmp_path)
    p = run(tmp_path, "policy", "--stage", "1", "--desired-kl", "0", *TINY, sandbox=True)
    assert p.returncode == 2 and "--desired-kl must be > 0" in p.stderr
    assert not (tmp_path / "models" / "policy" / "checkpoints" / "stage1.pt").exists()


def test_desired_kl_reaches_the_ppo_schedule(tiny_stage, tmp_path):
    from dataclasses import replace

    from s3d_trainer.train import Trainer

    tr = Trainer(replace(tiny_stage, desired_kl=0.003), run_dir=tmp_path / "run", out_dir=tmp_path / "out",
                 log=lambda m: None)
    try:
        assert tr.runner.alg.desired_kl == 0.003 and tr.runner.alg.schedule == "adaptive"
    finally:
        tr.close()


def test_policy_next_stage_starts_from_the_previous_checkpoint_with_max_std(stage1):
    root, _ = stage1
    prev = torch.load(root / "models" / "policy" / "checkpoints" / "stage1.pt", weights_only=True)
    p = ok(run(root, "policy", "--stage", "2", "--max-std", "0.1", *TINY, sandbox=True))
    assert "initialised from" in p.stdout and "stage1.pt" in p.stdout
    assert "action std clamped to <= 0.1" in p.stdout
    obj = torch.load(root / "models" / "policy" / "checkpoints" / "stage2.pt", weights_only=True)
    std = [v for k, v in obj["actor_state_dict"].items() if k.startswith("distribution") and "std" in k]
    # clamped to 0.1 at the start (stage 2 alone would start at 0.4); one PPO update moves it by ~1 %
    assert std and all(float(v.max()) < 0.11 for v in std)
    # the new stage counts its own iterations, and the stage-1 weights were its start (not a fresh init)
    c = card(root)
    assert c["latest_stage"] == 2 and c["stages"]["2"]["iterations"] == 1
    assert set(obj["actor_state_dict"]) == set(prev["actor_state_dict"])


def test_policy_without_the_previous_stage_checkpoint_fails(tmp_path):
    models_folder(tmp_path)
    p = run(tmp_path, "policy", "--stage", "2", *TINY, sandbox=True)
    assert p.returncode != 0
    assert "stage1.pt" in p.stderr and "train stage 1 first" in p.stderr
    assert not (tmp_path / "models" / "policy" / "checkpoints" / "stage2.pt").exists()


def test_export_policy_rewrites_the_npz_from_a_checkpoint(stage1):
    root, _ = stage1
    npz = root / "models" / "policy" / "policy.npz"
    npz.unlink()
    p = ok(run(root, "export-policy", "--stage", "1"))
    assert Path(p.stdout.strip().splitlines()[-1]) == npz
    pol = MLPPolicy.load(npz)
    assert pol.meta["stage"] == 1 and pol.meta["iterations"] == card(root)["stages"]["1"]["iterations"]
    obs = np.random.default_rng(0).normal(size=(3, 181)).astype(np.float32)
    assert pol.act(obs).shape == (3, 12) and np.isfinite(pol.act(obs)).all()


def test_average_policy_takes_the_runs_snapshots_and_export_policy_drops_the_record(stage1):
    root, _ = stage1
    snaps = sorted((root / "runs" / "policy" / "stage1" / "snapshots").glob("*/policy-*.npz"))
    assert snaps and len({s.parent for s in snaps}) == 1  # a resume keeps one run folder
    npz = root / "models" / "policy" / "policy.npz"
    p = ok(run(root, "average-policy", "--stage", "1", "--last", str(len(snaps)), "--out", str(npz), sandbox=True))
    assert f"averaged {len(snaps)} policies" in p.stdout
    rec = card(root)["averaged"]
    assert [s["sha256"] for s in rec["sources"]] == [hashlib.sha256(s.read_bytes()).hexdigest() for s in snaps]
    assert rec["out_sha256"] == hashlib.sha256(npz.read_bytes()).hexdigest()
    assert len(MLPPolicy.load(npz).meta["averaged_from"]) == len(snaps)
    # more snapshots than the run has: a usage error, and the average stays as it was
    before = npz.read_bytes()
    p = run(root, "average-policy", "--stage", "1", "--last", "99", "--out", str(npz), sandbox=True)
    assert p.returncode == 2 and "fewer than --last 99" in p.stderr and npz.read_bytes() == before
    # a raw export replaces the average: the card's record goes with it
    ok(run(root, "export-policy", "--stage", "1"))
    assert "averaged" not in card(root) and "averaged_from" not in MLPPolicy.load(npz).meta


def test_eval_policy_quick_writes_a_capability_report(tmp_path):
    models_folder(tmp_path)
    out = tmp_path / "cap.json"
    ok(run(tmp_path, "eval-policy", "--quick", "--trials", "1", "--policy", str(COMMITTED_POLICY),
           "--out", str(out)))
    rep = json.loads(out.read_text())
    assert rep["trials_per_cell"] == 1
    assert rep["flat_success_rate"] == 1.0  # the committed policy walks flat ground (1.00 in models/)
    for k in ("max_climb_up_m", "max_climb_down_m", "max_gap_m", "max_hurdle_m"):
        assert rep[k] >= 0.0
    assert out.with_suffix(".png").is_file()


# ---- the cost pipeline ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli_costs")
    models_folder(root)
    p = ok(run(root, "collect", "--world", "block", "--out", str(root / "ds"), "--policy", str(COMMITTED_POLICY),
               "--layouts", "3", "--tasks-per-arena", "2", "--trials", "2", "--n-sizes", "1", "--shard-size", "2"))
    return root, p


def test_collect_writes_shards_datasheet_and_the_manifest_of_its_models_folder(dataset):
    root, p = dataset
    res = json.loads(next(line for line in p.stdout.splitlines() if line.startswith("{")))
    assert res["world"] == "block" and res["new_samples"] == 3 * 2 * 2  # layouts x arenas x tasks per arena
    assert res["pending_shards"] == 0
    assert (root / "ds" / "DATASHEET.md").is_file()
    man = json.loads((root / "models" / "manifest.json").read_text())  # S3D_MODELS_DIR's, never the repo's
    assert man["cost_datasets"]["metrics"]["block"]["samples"] == 12
    assert "--world block" in man["cost_datasets"]["command"]


def test_fit_analytical_then_predictors_on_the_collected_data(dataset):
    root, _ = dataset
    an = root / "analytical.json"
    p = ok(run(root, "fit-analytical", "--policy", str(COMMITTED_POLICY), "--out", str(an), "--data-dir",
               str(root / "an"), "--trials", "2", "--n-sizes", "1", "--no-manifest"))
    head = json.loads(p.stdout.splitlines()[-2])
    assert Path(head["path"]) == an and head["provisional"] is False
    spec = json.loads(an.read_text())
    assert spec["schema"] == "s3d.analytical/1" and spec["energy_j"]["coef"]["d"] > 0
    out = root / "pred"
    ok(run(root, "predictors", "--data", str(root / "ds"), "--out", str(out), "--minutes", "0.05",
           "--max-epochs", "2", "--min-attempts", "1", "--analytical", str(an), "--no-manifest"))
    from s3d_shared.costs.predicted import PredictedCostModel

    model = PredictedCostModel.load(out)
    cfg = json.loads((out / "predictors.json").read_text())
    assert set(cfg["outputs"]) == {"energy_j", "time_s", "success_p"}
    # the analytical fit's per-metre terms cap the learned lower bounds
    assert 0 < model.lb_energy_per_m <= spec["energy_j"]["coef"]["d"] + 1e-9
    assert 0 < model.lb_time_per_m <= spec["time_s"]["coef"]["d"] + 1e-9
    assert not (root / "models" / "manifest.json").read_text().count('"predictors"')  # --no-manifest


def test_predictors_without_data_exit_with_a_message(tmp_path):
    models_folder(tmp_path)
    p = run(tmp_path, "predictors", "--data", str(tmp_path / "empty"), "--out", str(tmp_path / "p"),
            "--no-manifest")
    assert p.returncode != 0 and "run collect first" in p.stderr


def test_costs_cli_standalone_datasheet(dataset):
    root, _ = dataset
    md = root / "ds" / "DATASHEET.md"
    md.unlink()
    p = ok(run(root, "datasheet", "--data", str(root / "ds"), "--no-manifest", module="s3d_trainer.costs.cli"))
    assert Path(p.stdout.strip()) == md and "block" in md.read_text()


def test_help_lists_every_subcommand(tmp_path):
    p = ok(run(tmp_path, "--help"))
    for cmd in ("policy", "eval-policy", "export-policy", "collect", "fit-analytical", "predictors", "datasheet"):
        assert cmd in p.stdout
    assert run(tmp_path, "no-such-command").returncode == 2


def test_manifest_paths_name_the_models_folder_whichever_it_is(tmp_path, monkeypatch):
    """A chain built in a copy of models/ (``S3D_MODELS_DIR``) records the paths the files have once swapped in."""
    from s3d_shared.capability import REPO_ROOT
    from s3d_trainer.costs.cli import _rel

    monkeypatch.setenv("S3D_MODELS_DIR", str(tmp_path / "copy"))
    assert _rel(tmp_path / "copy" / "datasets" / "analytical") == "models/datasets/analytical"
    assert _rel(REPO_ROOT / "runs" / "edges") == "runs/edges"
    assert _rel(tmp_path / "elsewhere.json") == str(tmp_path / "elsewhere.json")
