"""Promote a trained policy to the service policy and rebuild every model that depends on it, resumably.

    python tools/promote.py                       # models/policy-next -> models/policy, then the whole chain
    python tools/promote.py --dry-run             # the steps, which are done, and the time they should take
    python tools/promote.py --models-dir /tmp/m   # build in a copy of models/ (swap it in once it is complete)

A promotion changes what the robot does, so every artifact measured with the old policy is stale: the capability
spec, the cost datasets, the analytical fit, the predictors and both calibrations. The steps below rebuild them in
order, each with the command its ``manifest.json`` entry records. After each step the state file
``<models>/promote_state.json`` records it against the promoted policy's sha256, so a rerun (a session ended, a step
failed) skips what is done and starts at the first step left; a different policy starts over. The sim's logged
executions (``runs/edges``) are the old policy's and are not used.

The minutes printed per step are estimates for a 2-core machine with nothing else running (the first real
promotion, 2026-12-24, took 10.7 / 14.6 / 0.1 / 1.2 / 1.9 / 2.3 min for capability, datasets, analytical, courses,
predictors and calibration, with one seed of course data and two of calibration plans; the chain now collects three
and plans on four); each step's measured wall time goes into the state file.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STATE_FILE = "promote_state.json"
COURSES_DIR = "out/courses_collect"


@dataclass(frozen=True)
class Step:
    """One step: shell-free argv lists run in the repository root with ``S3D_MODELS_DIR`` set."""

    name: str
    what: str
    minutes: float
    commands: tuple[tuple[str, ...], ...]


def steps(python: str) -> tuple[Step, ...]:
    """The promotion chain, in order (``install`` is done in-process, so it has no commands)."""
    t = (python, "-m", "s3d_trainer")
    return (
        Step("install", "copy policy.npz, card.json and the stage checkpoint into policy/", 0.0, ()),
        Step("capability", "eval-policy, every cell, 200 trials -> capability.json + PNG", 12.0,
             (t + ("eval-policy", "--trials", "200", "--cells", "all"),)),
        Step("datasets", "block/gap/hurdle cost datasets (thesis 4.0.2)", 15.0,
             (t + ("collect", "--world", "all", "--layouts", "8", "--tasks-per-arena", "24", "--workers", "2",
                   "--sizes", "thesis", "--n-sizes", "10", "--overwrite"),)),
        Step("analytical", "the analytical cost fit (thesis 4.0.1)", 1.0,
             (t + ("fit-analytical", "--sizes", "thesis", "--n-sizes", "10"),)),
        Step("courses", "plan-like cost data on course maps (generator seeds 2, 5, 6)", 4.0,
             ((python, "bench/courses/generate.py", "--out", COURSES_DIR, "--sizes", "10", "20", "--seed", "2", "5",
               "6", "--pairs", "1", "--no-png"),
              t + ("collect", "--world", "courses", "--courses-dir", COURSES_DIR, "--layouts", "180",
                   "--tasks-per-arena", "12", "--workers", "2", "--overwrite"))),
        Step("predictors", "the CNN+MLP energy/time/success predictors on the union of the datasets", 4.0,
             (t + ("predictors", "--minutes", "6"),)),
        # the predictors step refits the per-edge success calibration itself (``predictors`` without --no-calibrate)
        Step("calibration", "plan-level calibration on executed plans", 7.0,
             ((python, "bench/calibration.py", "--course-seeds", "0", "1", "3", "4", "--pairs", "2", "--builtin",
               "--k", "10", "--fresh", "--write-plan-model", "--workers", "2"),)),
        Step("datasheet", "DATASHEET.md and the dataset PNGs", 1.0, (t + ("datasheet",),)),
    )


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def load_state(models: Path, policy_sha: str) -> dict:
    """The state for this policy: ``{"policy_sha256", "done": {step: {...}}}``; a fresh one for another policy."""
    p = models / STATE_FILE
    if p.exists():
        st = json.loads(p.read_text())
        if st.get("policy_sha256") == policy_sha:
            return st
    return {"policy_sha256": policy_sha, "done": {}}


def save_state(models: Path, state: dict) -> None:
    (models / STATE_FILE).write_text(json.dumps(state, indent=1, sort_keys=True) + "\n")


def install(models: Path, source: Path) -> None:
    """Copy the candidate's policy.npz and card.json into ``models/policy/`` and its checkpoints beside the old
    stages' (``checkpoints/stageN.pt``; the earlier stages' checkpoints stay: they are the card's history)."""
    dst = models / "policy"
    (dst / "checkpoints").mkdir(parents=True, exist_ok=True)
    for name in ("policy.npz", "card.json"):
        shutil.copy2(source / name, dst / name)
    for ck in sorted((source / "checkpoints").glob("stage*.pt")):
        shutil.copy2(ck, dst / "checkpoints" / ck.name)
    card = json.loads((dst / "card.json").read_text())
    card["policy_file"] = "policy/policy.npz"  # the card beside the file it describes
    card["promoted_from"] = f"{source.name}/policy.npz"
    (dst / "card.json").write_text(json.dumps(card, indent=1) + "\n")
    write_manifest_entry(models, "policy", {
        "file": "policy/policy.npz", "card": "policy/card.json", "sha256": sha256(dst / "policy.npz"),
        "latest_stage": card.get("latest_stage"),
        "what": f"{card.get('latest_stage')}-stage goal-conditioned Go1 locomotion policy (plain npz MLP actor), "
                f"promoted from {source.name}/ by tools/promote.py; every training segment and its command is in "
                "card.json"})


def write_manifest_entry(models: Path, key: str, fields: dict) -> None:
    """Set ``fields`` in ``<models>/manifest.json``'s entry ``key`` (its other fields and the other keys kept):
    the ``policy`` and ``capability`` entries, which no trainer command writes."""
    p = models / "manifest.json"
    m = json.loads(p.read_text()) if p.is_file() else {}
    m[key] = {**m.get(key, {}), **fields, "updated_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")}
    p.write_text(json.dumps(m, indent=2, sort_keys=True) + "\n")  # as costs/cli.py:update_manifest writes it


def fmt_min(m: float) -> str:
    return f"{m:.0f} min" if m >= 1 else "<1 min"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--source", default="policy-next", help="folder under the models dir holding the candidate")
    ap.add_argument("--models-dir", type=Path, default=None, help="default $S3D_MODELS_DIR or models/")
    ap.add_argument("--only", nargs="+", default=None, help="run just these steps (in chain order)")
    ap.add_argument("--dry-run", action="store_true", help="print the steps and their state; run nothing")
    a = ap.parse_args(argv)

    models = (a.models_dir or Path(os.environ.get("S3D_MODELS_DIR", ROOT / "models"))).resolve()
    source = models / a.source
    if not (source / "policy.npz").is_file() or not (source / "card.json").is_file():
        ap.error(f"{source} holds no policy.npz and card.json to promote")
    chain = steps(sys.executable)
    names = [s.name for s in chain]
    if a.only and not set(a.only) <= set(names):
        ap.error(f"unknown steps {sorted(set(a.only) - set(names))}; the steps are {names}")
    todo = [s for s in chain if a.only is None or s.name in a.only]
    policy_sha = sha256(source / "policy.npz")
    state = load_state(models, policy_sha)
    left = [s for s in todo if s.name not in state["done"]]
    print(f"[promote] {source.name} (sha256 {policy_sha[:12]}) -> {models / 'policy'}; "
          f"{len(todo) - len(left)} of {len(todo)} steps done, ~{fmt_min(sum(s.minutes for s in left))} left")
    for s in todo:
        mark = "done" if s.name in state["done"] else "todo"
        print(f"  [{mark}] {s.name:<12} ~{fmt_min(s.minutes):>7}  {s.what}")
    if a.dry_run:
        return 0
    env = dict(os.environ, S3D_MODELS_DIR=str(models))
    env.pop("S3D_SIM_LOG_EDGES", None)
    for i, s in enumerate(left):
        eta = sum(x.minutes for x in left[i:])
        print(f"[promote] step {i + 1}/{len(left)} {s.name}: {s.what} (~{fmt_min(s.minutes)}; "
              f"~{fmt_min(eta)} to the end)", flush=True)
        t0 = time.monotonic()
        if s.name == "install":
            install(models, source)
        for cmd in s.commands:
            print("[promote] $ " + " ".join(cmd), flush=True)
            rc = subprocess.run(cmd, cwd=ROOT, env=env).returncode
            if rc != 0:
                print(f"[promote] step {s.name} failed (exit {rc}); rerun to resume from it", flush=True)
                return rc
        if s.name == "capability":
            write_manifest_entry(models, "capability", {"command": "python " + " ".join(s.commands[0][1:])})
        wall = time.monotonic() - t0
        state["done"][s.name] = {"utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
                                 "wall_s": round(wall, 1)}
        save_state(models, state)
        print(f"[promote] step {s.name} done in {wall / 60:.1f} min", flush=True)
    print("[promote] complete: run make test, then commit models/ (the manifest records every step's command)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
