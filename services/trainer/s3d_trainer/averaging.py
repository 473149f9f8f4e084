"""Weight averaging of exported policies: stochastic weight averaging (Izmailov et al., 2018) over training snapshots.

PPO's late-stage checkpoints swing: on the same 100 trials of a 0.6 m climb, checkpoints 22 M steps apart read
0.99 and 0.70. The average of snapshots along one run is one policy that sits between them in weight space
(where that run's snapshots are mode-connected, as fine-tuning snapshots of one run are); it is exported in the
plain ``policy.npz`` format and is judged by the same cells as any checkpoint: averaging is a candidate, not a
promise.

Each snapshot has its own observation normaliser, so the first layer is averaged in raw-observation space:
``W0 · (x − m) / (s + eps) + b0 = W0' · x + b0'`` with ``W0' = W0 / (s + eps)`` (column-wise) and
``b0' = b0 − W0' · m``. The folded layers are averaged, then unfolded with the last snapshot's normaliser, so the
averaged policy is exactly ``x ↦ MLP(mean W0' · x + mean b0', mean W1, mean b1, ...)``.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from s3d_shared.policy import MLPPolicy

#: metadata keys that must agree for policies to be averaged (they change what an action means or what it sees)
#: (``stage``: the executor's rules depend on it; ``run_id``: snapshots of two runs of a stage are not one path in
#: weight space, and their average is no policy either run trained)
MUST_MATCH = ("obs_version", "obs_dim", "action_dim", "activation", "obs_eps", "action_scale", "action_clip",
              "control_dt", "stage", "run_id")


def fold_normaliser(pol: MLPPolicy) -> tuple[np.ndarray, np.ndarray]:
    """The first layer in raw-observation space: ``W0'`` (H, D) and ``b0'`` (H,), float64."""
    inv = 1.0 / (pol.obs_std.astype(np.float64) + float(pol.meta["obs_eps"]))
    w = pol.weights[0].astype(np.float64) * inv[None, :]
    return w, pol.biases[0].astype(np.float64) - w @ pol.obs_mean.astype(np.float64)


def average_policies(pols: Sequence[MLPPolicy], weights: Sequence[float] | None = None) -> MLPPolicy:
    """The weighted average of ``pols`` (same layer shapes and ``MUST_MATCH`` metadata; ``weights`` default
    uniform, normalised to sum 1). Metadata: the last policy's (its ``total_steps``: the training the newest source
    saw), ``exported_utc`` now, and ``averaged_from`` listing each source's ``total_steps``, ``iterations`` and
    ``exported_utc`` and its weight. Raises ValueError on a mismatch."""
    if not pols:
        raise ValueError("average_policies needs at least one policy")
    wts = np.ones(len(pols)) if weights is None else np.asarray(weights, dtype=np.float64)
    if wts.shape != (len(pols),) or not np.all(np.isfinite(wts)) or np.any(wts < 0) or wts.sum() <= 0:
        raise ValueError("weights must be one non-negative finite number per policy, not all zero")
    wts = wts / wts.sum()
    ref = pols[-1]
    for i, p in enumerate(pols):
        shapes = [w.shape for w in p.weights], [b.shape for b in p.biases]
        if shapes != ([w.shape for w in ref.weights], [b.shape for b in ref.biases]):
            raise ValueError(f"policy {i} has other layer shapes than the last one")
        for k in MUST_MATCH:
            if p.meta.get(k) != ref.meta.get(k):
                raise ValueError(f"policy {i} has {k}={p.meta.get(k)!r}, the last one {ref.meta.get(k)!r}")
    folded = [fold_normaliser(p) for p in pols]
    w0 = sum(a * f[0] for a, f in zip(wts, folded, strict=True))
    b0 = sum(a * f[1] for a, f in zip(wts, folded, strict=True))
    inv = 1.0 / (ref.obs_std.astype(np.float64) + float(ref.meta["obs_eps"]))
    weights_out = [w0 / inv[None, :]]
    biases_out = [b0 + w0 @ ref.obs_mean.astype(np.float64)]
    for li in range(1, len(ref.weights)):
        weights_out.append(sum(a * p.weights[li].astype(np.float64) for a, p in zip(wts, pols, strict=True)))
        biases_out.append(sum(a * p.biases[li].astype(np.float64) for a, p in zip(wts, pols, strict=True)))
    meta: dict[str, Any] = dict(ref.meta)
    meta["exported_utc"] = dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    meta["averaged_from"] = [{"total_steps": p.meta.get("total_steps"), "iterations": p.meta.get("iterations"),
                              "exported_utc": p.meta.get("exported_utc"), "weight": round(float(a), 6)}
                             for a, p in zip(wts, pols, strict=True)]
    return MLPPolicy(weights_out, biases_out, ref.obs_mean, ref.obs_std, meta)


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _shown(p: Path) -> str:
    """``p`` relative to the repository where it lies inside it (as ``policy_identity`` names files), else absolute."""
    from s3d_shared.capability import REPO_ROOT

    r = p.resolve()
    return str(r.relative_to(REPO_ROOT)) if r.is_relative_to(REPO_ROOT) else str(r)


def load_policy(path: Path) -> MLPPolicy:
    """``MLPPolicy.load`` with every way a file can be unreadable as one ValueError that names the file."""
    try:
        return MLPPolicy.load(path)
    except (ValueError, KeyError, OSError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read policy {path}: {exc!r}") from exc


def average_files(paths: Sequence[Path | str], out: Path | str) -> tuple[Path, dict[str, Any]]:
    """Average policy files (oldest first: the last one's normaliser and metadata lead) into ``out``. Returns the
    written path and a provenance record ``{"method", "sources": [{"file", "sha256", "total_steps"}],
    "out_sha256"}``. Sources are read before ``out`` is written, so ``out`` may be one of them."""
    srcs = [Path(p) for p in paths]
    pols = [load_policy(p) for p in srcs]
    record: dict[str, Any] = {
        "method": "uniform weight average of snapshots, normalisation folded into the first layer "
                  "(s3d_trainer.averaging)",
        "sources": [{"file": _shown(p), "sha256": sha256(p), "total_steps": pol.meta.get("total_steps")}
                    for p, pol in zip(srcs, pols, strict=True)]}
    written = average_policies(pols).save(out)
    record["out_sha256"] = sha256(written)
    return written, record


def snapshot_files(stage: int, last: int, runs_dir: Path | None = None, run_id: str | None = None) -> list[Path]:
    """The last ``last`` snapshots of one run of a stage (``runs/policy/stage<N>/snapshots/<run_id>/``; default
    run: the one holding the newest snapshot), oldest first by steps."""
    from . import train  # the trainer's repository root (tests point it at a sandbox)

    root = Path(runs_dir) if runs_dir is not None else train.REPO_ROOT / "runs" / "policy"
    d = root / f"stage{stage}" / "snapshots"
    if run_id is None:
        newest = max(d.glob("*/policy-*.npz"), key=lambda f: f.stat().st_mtime, default=None)
        if newest is None:
            return []
        run_id = newest.parent.name
    files = sorted((d / run_id).glob("policy-*.npz"))
    return files[-last:] if last > 0 else []


def average_cli(inputs: Sequence[str], out: str, stage: int | None = None, last: int | None = None,
                run_id: str | None = None, runs_dir: Path | None = None, error=None) -> int:
    """``python -m s3d_trainer average-policy``: average the inputs (or ``--stage N --last K`` snapshots of one run)
    into ``out``, and record the sources in the ``card.json`` beside an ``out`` named ``policy.npz`` (key
    ``averaged``; the trainer's next export, or ``export-policy``, drops it). Stop a trainer that writes ``out``'s
    folder first: its next checkpoint overwrites ``policy.npz``. Bad input: ``error(msg)`` (argparse: usage, exit 2)
    before anything is written, else ValueError."""

    def fail(msg: str) -> int:
        if error is not None:
            error(msg)
        raise ValueError(msg)

    if inputs and (stage is not None or last is not None or run_id is not None):
        return fail("give either policy files or --stage N --last K [--run-id ID], not both")
    if not inputs:
        if stage is None or last is None or last < 1:
            return fail("give policy files, or --stage N --last K (K >= 1)")
        paths = snapshot_files(stage, last, runs_dir=runs_dir, run_id=run_id)
        if len(paths) < last:
            return fail(f"stage {stage} has {len(paths)} snapshots in that run, fewer than --last {last}")
    else:
        paths = [Path(p) for p in inputs]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        return fail(f"no such policy file: {', '.join(missing)}")
    if len({p.resolve() for p in paths}) < len(paths):
        return fail("a policy file is named twice (it would count twice in the average)")
    dst = Path(out)
    if dst.is_dir() or dst.suffix != ".npz":
        return fail(f"--out must be a .npz file path, not {out}")
    card_p = dst.parent / "card.json"
    card: dict[str, Any] | None = None
    if dst.name == "policy.npz" and card_p.is_file():  # the card describes its folder's policy.npz
        try:
            card = json.loads(card_p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            return fail(f"cannot read {card_p}: {exc}")
    try:
        written, record = average_files(paths, dst)  # every check runs before the file is written
    except (ValueError, OSError) as exc:
        return fail(str(exc))
    if card is not None:
        card["averaged"] = dict(record, utc=dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))
        tmp = card_p.with_name(card_p.name + ".tmp")
        tmp.write_text(json.dumps(card, indent=2, sort_keys=True) + "\n")
        os.replace(tmp, card_p)
    print(f"averaged {len(paths)} policies (steps {record['sources'][0]['total_steps']} .. "
          f"{record['sources'][-1]['total_steps']}) into {written}")
    return 0
