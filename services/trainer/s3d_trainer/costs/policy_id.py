"""Which policy an artifact was measured with: file hash plus the policy card's stage and steps."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from s3d_shared.capability import REPO_ROOT, models_dir


def policy_identity(path: str | Path | None) -> dict[str, Any]:
    """``{"id", "file", "sha256", "stage", "steps", "exported_utc", ...}`` of a policy ``.npz``; ``path`` None or
    ``"zero"`` → the zero-action baseline. ``id`` is a short stable string (stage, steps, hash prefix). A copy with
    the same bytes as ``models/policy/policy.npz`` is reported under that name."""
    if path is None or str(path) == "zero":
        return {"id": "zero-policy", "file": None, "sha256": None, "stage": None, "steps": 0, "card_updated_utc": None}
    p = Path(path).resolve()
    sha = hashlib.sha256(p.read_bytes()).hexdigest()
    card: dict[str, Any] = {}
    card_path = p.parent / "card.json"
    if card_path.is_file():
        card = json.loads(card_path.read_text())
    meta: dict[str, Any] = {}
    try:  # the file's own metadata first (a card written a moment later may describe a newer export)
        import numpy as np

        with np.load(p, allow_pickle=False) as z:
            meta = json.loads(str(z["meta_json"])) if "meta_json" in z.files else {}
    except (OSError, ValueError):
        meta = {}
    stage = meta.get("stage", card.get("latest_stage"))
    steps = meta.get("total_steps", card.get("total_steps_all_stages"))
    try:
        rel = str(p.relative_to(REPO_ROOT))
    except ValueError:
        rel = str(p)
    committed = models_dir() / "policy" / "policy.npz"
    if committed.is_file() and hashlib.sha256(committed.read_bytes()).hexdigest() == sha:
        rel = "models/policy/policy.npz"  # a snapshot of the committed file (same bytes)
    return {"id": f"stage{stage}-{steps}steps-sha256:{sha[:12]}", "file": rel, "sha256": sha, "stage": stage,
            "steps": steps, "exported_utc": meta.get("exported_utc"), "card_updated_utc": card.get("updated_utc"),
            "card_total_steps": card.get("total_steps_all_stages")}


def default_policy_path() -> Path | None:
    """``models/policy/policy.npz`` when it exists."""
    p = models_dir() / "policy" / "policy.npz"
    return p if p.is_file() else None
