"""``GET /v1/robots`` (every robot's latest pose) and ``GET /v1/robots/stream`` (Server-Sent Events).

Both read the planner's ``StateRelay`` (``s3d_planner/relay.py``), made on first use over the executions' zenoh
session and closed with it. Without zenoh (``S3D_ZENOH_ENABLED=0``) both are 503 ``execution_unavailable``. The
stream needs the API token like any other route; a browser sends it with ``fetch`` (EventSource cannot set
headers), so the token never appears in a URL.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import StreamingResponse

from s3d_planner.api.deps import StateDep
from s3d_planner.api.problems import Problem
from s3d_planner.relay import StateRelay, sse_stream
from s3d_planner.state import PlannerState

router = APIRouter(prefix="/v1/robots", tags=["robots"])


def get_relay(request: Request, state: PlannerState) -> StateRelay:
    relay: StateRelay | None = getattr(request.app.state, "relay", None)
    if relay is not None:
        return relay
    session = state.executions.session
    if session is None:
        raise Problem(503, "execution_unavailable", "this planner runs without zenoh (S3D_ZENOH_ENABLED=0): "
                      "no robot states to relay")
    # routes run on the event loop: no other request makes one meanwhile
    relay = StateRelay(session, authentic=state.executions.signed)
    request.app.state.relay = relay
    return relay


@router.get("")
async def robots(request: Request, state: StateDep) -> dict[str, Any]:
    """``{"robots": [state, ...]}``: each robot's latest relayed pose (``RobotState`` without joints, plus
    ``received``, the planner's clock when it arrived). Robots appear once they have published a state."""
    return {"robots": get_relay(request, state).robots()}


@router.get("/stream", response_class=StreamingResponse)
async def stream(request: Request, state: StateDep) -> StreamingResponse:
    """``text/event-stream``: ``hello`` (``{"robots": [...]}``), then ``state`` and ``event`` messages."""
    relay = get_relay(request, state)
    return StreamingResponse(sse_stream(relay), media_type="text/event-stream",
                             headers={"cache-control": "no-cache", "x-accel-buffering": "no"})
