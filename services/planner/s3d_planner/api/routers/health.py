"""``GET /health`` and ``GET /v1/models``."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from s3d_planner.api.deps import StateDep
from s3d_planner.plans import served_plan_model
from s3d_shared.costs.calibration import plan_model_info

router = APIRouter()


@router.get("/health")
def health(state: StateDep) -> dict[str, Any]:
    return state.health()


@router.get("/v1/models")
def models(state: StateDep) -> dict[str, Any]:
    """The loaded models; ``plan_success``: the plan-level success aggregation plans serve as ``success``
    (``plans.served_plan_model``: loaded or not, its metrics and reliability bins, what its interval means)."""
    return state.models_info() | {"plan_success": {
        **plan_model_info(served_plan_model()),
        "applies_to": "plans of cost_model predicted with its edge calibration loaded; others serve edge_product"}}
