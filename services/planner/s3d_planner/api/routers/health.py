"""``GET /health`` and ``GET /v1/models``."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter

from s3d_planner.api.deps import StateDep

router = APIRouter()


@router.get("/health")
def health(state: StateDep) -> dict[str, Any]:
    return {"status": "ok", "uptime_s": time.time() - state.started_at,
            "maps": len(state.maps.all()), "zenoh": state.executions.session is not None,
            "capability_provisional": state.capability.provisional}


@router.get("/v1/models")
def models(state: StateDep) -> dict[str, Any]:
    return state.models_info()
