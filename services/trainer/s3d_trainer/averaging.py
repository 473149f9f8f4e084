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

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from s3d_shared.policy import MLPPolicy

#: metadata keys that must agree for policies to be averaged (they change what an action means or what it sees)
MUST_MATCH = ("obs_version", "obs_dim", "action_dim", "activation", "obs_eps", "action_scale", "action_clip",
              "control_dt")


def fold_normaliser(pol: MLPPolicy) -> tuple[np.ndarray, np.ndarray]:
    """The first layer in raw-observation space: ``W0'`` (H, D) and ``b0'`` (H,), float64."""
    inv = 1.0 / (pol.obs_std.astype(np.float64) + float(pol.meta["obs_eps"]))
    w = pol.weights[0].astype(np.float64) * inv[None, :]
    return w, pol.biases[0].astype(np.float64) - w @ pol.obs_mean.astype(np.float64)


def average_policies(pols: Sequence[MLPPolicy], weights: Sequence[float] | None = None) -> MLPPolicy:
    """The weighted average of ``pols`` (same layer shapes and ``MUST_MATCH`` metadata; ``weights`` default
    uniform, normalised to sum 1). Metadata: the last policy's, with ``averaged_from`` listing each source's
    ``total_steps``, ``iterations`` and ``exported_utc`` and its weight. Raises ValueError on a mismatch."""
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
    meta["averaged_from"] = [{"total_steps": p.meta.get("total_steps"), "iterations": p.meta.get("iterations"),
                              "exported_utc": p.meta.get("exported_utc"), "weight": round(float(a), 6)}
                             for a, p in zip(wts, pols, strict=True)]
    return MLPPolicy(weights_out, biases_out, ref.obs_mean, ref.obs_std, meta)


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def average_files(paths: Sequence[Path | str], out: Path | str) -> tuple[Path, dict[str, Any]]:
    """Average policy files (oldest first: the last one's normaliser and metadata lead) into ``out``. Returns the
    written path and a provenance record ``{"sources": [{"file", "sha256", "total_steps"}], "out_sha256"}``.
    Sources are read before ``out`` is written, so ``out`` may be one of them."""
    srcs = [Path(p) for p in paths]
    pols = [MLPPolicy.load(p) for p in srcs]
    record = {"method": "uniform weight average of snapshots, normalisation folded into the first layer "
                        "(s3d_trainer.averaging)",
              "sources": [{"file": str(p), "sha256": sha256(p), "total_steps": pol.meta.get("total_steps")}
                          for p, pol in zip(srcs, pols, strict=True)]}
    written = average_policies(pols).save(out)
    record["out_sha256"] = sha256(written)
    return written, record


def snapshot_files(stage: int, last: int, runs_dir: Path | None = None) -> list[Path]:
    """The last ``last`` snapshots a stage's trainer kept (``runs/policy/stage<N>/snapshots``), oldest first."""
    from s3d_shared.capability import REPO_ROOT

    d = (Path(runs_dir) if runs_dir is not None else REPO_ROOT / "runs" / "policy") / f"stage{stage}" / "snapshots"
    files = sorted(d.glob("policy-*.npz"))
    return files[-last:] if last > 0 else []


def average_cli(inputs: Sequence[str], out: str, stage: int | None = None, last: int | None = None,
                error=None) -> int:
    """``python -m s3d_trainer average-policy``: average the inputs (or ``--stage N --last K`` snapshots) into
    ``out``, and record the sources in ``card.json`` beside it (key ``averaged``; the trainer's next export drops
    it). Stop a trainer that writes ``out``'s folder first: its next checkpoint overwrites ``policy.npz``."""
    import datetime as dt
    import json

    def fail(msg: str) -> int:
        if error is not None:
            error(msg)  # argparse: prints usage and exits 2
        raise ValueError(msg)

    if bool(inputs) == (last is not None):
        return fail("give either policy files or --stage N --last K")
    if last is not None:
        if stage is None or last < 1:
            return fail("--last K needs --stage N and K >= 1")
        paths = snapshot_files(stage, last)
        if len(paths) < last:
            return fail(f"stage {stage} has {len(paths)} snapshots, fewer than --last {last}")
    else:
        paths = [Path(p) for p in inputs]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        return fail(f"no such policy file: {', '.join(missing)}")
    try:
        written, record = average_files(paths, out)
    except ValueError as exc:
        return fail(str(exc))
    card_p = written.parent / "card.json"
    if written.name == "policy.npz" and card_p.is_file():  # the card describes its folder's policy.npz
        card = json.loads(card_p.read_text())
        card["averaged"] = dict(record, utc=dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
                                policy_file=f"{written.parent.name}/{written.name}")
        card_p.write_text(json.dumps(card, indent=2, sort_keys=True) + "\n")
    print(f"averaged {len(paths)} policies (steps {record['sources'][0]['total_steps']} .. "
          f"{record['sources'][-1]['total_steps']}) into {written}")
    return 0
