"""tools/promote.py: the promotion chain's order, its resumable state, and the install step (the heavy steps are the
trainer's commands, tested where they live)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("promote", ROOT / "tools" / "promote.py")
promote = importlib.util.module_from_spec(spec)
sys.modules["promote"] = promote  # dataclasses look their module up
spec.loader.exec_module(promote)


def _models(tmp_path: Path, payload: bytes = b"weights-1") -> Path:
    m = tmp_path / "models"
    (m / "policy-next" / "checkpoints").mkdir(parents=True)
    (m / "policy-next" / "policy.npz").write_bytes(payload)
    (m / "policy-next" / "card.json").write_text('{"latest_stage": 5, "policy_file": "policy-next/policy.npz"}')
    (m / "policy-next" / "checkpoints" / "stage5.pt").write_bytes(b"ck5")
    (m / "policy" / "checkpoints").mkdir(parents=True)
    (m / "policy" / "policy.npz").write_bytes(b"old")
    (m / "policy" / "checkpoints" / "stage4.pt").write_bytes(b"ck4")
    (m / "manifest.json").write_text(json.dumps({"policy": {"sha256": "old", "latest_stage": 4},
                                                 "predictors": {"command": "keep"}}))
    return m


def test_chain_order_rebuilds_what_depends_on_what():
    names = [s.name for s in promote.steps("python")]
    assert names == ["install", "capability", "datasets", "analytical", "courses", "predictors", "calibration",
                     "datasheet"]
    cmds = {s.name: [" ".join(c) for c in s.commands] for s in promote.steps("python")}
    assert any("--overwrite" in c for c in cmds["datasets"]) and any("--overwrite" in c for c in cmds["courses"])
    assert any("--cells all" in c for c in cmds["capability"])
    # a promotion has the machine to itself: both collections and the executed plans use both cores
    assert all(" --workers 2" in c for k in ("datasets", "courses") for c in cmds[k] if " collect " in c)
    assert all(" --workers 2" in c for c in cmds["calibration"])
    assert not any("runs/edges" in c for cs in cmds.values() for c in cs)  # the old policy's logged executions


def test_every_command_is_an_argv_of_strings_starting_with_the_python():
    # a step's commands are a tuple of argv tuples: a missing comma makes one argv a flat tuple of strings, and the
    # runner would then run each string as a command of its own
    for s in promote.steps("PY"):
        for cmd in s.commands:
            assert isinstance(cmd, tuple) and all(isinstance(a, str) for a in cmd), s.name
            assert cmd[0] == "PY" and len(cmd) > 1, s.name
    assert {s.name for s in promote.steps("PY") if not s.commands} == {"install"}


def test_dry_run_lists_every_step_as_todo(tmp_path, capsys):
    m = _models(tmp_path)
    assert promote.main(["--models-dir", str(m), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "0 of 8 steps done" in out and out.count("[todo]") == 8
    assert (m / "policy" / "policy.npz").read_bytes() == b"old"  # nothing ran


def test_install_copies_the_candidate_and_keeps_the_old_stages(tmp_path):
    m = _models(tmp_path)
    assert promote.main(["--models-dir", str(m), "--only", "install"]) == 0
    assert (m / "policy" / "policy.npz").read_bytes() == b"weights-1"
    # the card is the candidate's, pointing at the file it now sits beside
    assert json.loads((m / "policy" / "card.json").read_text()) == {
        "latest_stage": 5, "policy_file": "policy/policy.npz", "promoted_from": "policy-next/policy.npz"}
    assert (m / "policy" / "checkpoints" / "stage5.pt").read_bytes() == b"ck5"
    # the manifest's policy entry names the promoted file by its hash; other entries stay
    man = json.loads((m / "manifest.json").read_text())
    assert man["policy"]["sha256"] == promote.sha256(m / "policy" / "policy.npz")
    assert man["policy"]["latest_stage"] == 5 and man["policy"]["file"] == "policy/policy.npz"
    assert man["predictors"] == {"command": "keep"}
    assert (m / "policy" / "checkpoints" / "stage4.pt").read_bytes() == b"ck4"
    st = json.loads((m / promote.STATE_FILE).read_text())
    assert st["policy_sha256"] == promote.sha256(m / "policy-next" / "policy.npz") and list(st["done"]) == ["install"]


def test_a_rerun_skips_done_steps_and_a_new_candidate_starts_over(tmp_path, capsys):
    m = _models(tmp_path)
    promote.main(["--models-dir", str(m), "--only", "install"])
    (m / "policy" / "policy.npz").write_bytes(b"touched")
    promote.main(["--models-dir", str(m), "--only", "install"])
    assert (m / "policy" / "policy.npz").read_bytes() == b"touched"  # done for this policy: not run again
    assert "1 of 1 steps done" in capsys.readouterr().out
    (m / "policy-next" / "policy.npz").write_bytes(b"weights-2")
    promote.main(["--models-dir", str(m), "--only", "install"])
    assert (m / "policy" / "policy.npz").read_bytes() == b"weights-2"


def test_bad_arguments_are_refused(tmp_path):
    m = _models(tmp_path)
    with pytest.raises(SystemExit) as e:
        promote.main(["--models-dir", str(m), "--only", "install", "deploy"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        promote.main(["--models-dir", str(m), "--source", "nothing-here"])
    assert e.value.code == 2
