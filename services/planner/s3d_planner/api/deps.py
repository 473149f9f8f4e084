"""FastAPI dependencies (``Annotated`` aliases)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from s3d_planner.state import PlannerState


def get_state(request: Request) -> PlannerState:
    return request.app.state.planner


StateDep = Annotated[PlannerState, Depends(get_state)]
