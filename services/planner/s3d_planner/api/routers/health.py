"""``GET /health`` and ``GET /v1/models``."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from s3d_planner.api.deps import StateDep

router = APIRouter()


@router.get("/health")
def health(state: StateDep) -> dict[str, Any]:
    return state.health()


@router.get("/v1/models")
def models(state: StateDep) -> dict[str, Any]:
    return state.models_info()
