"""The planner's FastAPI application: ``create_app(settings)``."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from s3d_planner.api import problems
from s3d_planner.api.routers import executions, health, maps, plans
from s3d_planner.settings import PlannerSettings
from s3d_planner.state import PlannerState


class BodyLimit:
    """ASGI middleware: a request body over ``limit`` bytes gets 413 ``body_too_large`` before any parsing."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            return await self._reject(scope, send)
        chunks: list[bytes] = []
        size = 0
        more = True
        while more:
            msg = await receive()
            if msg["type"] != "http.request":
                break
            chunks.append(msg.get("body", b""))
            size += len(chunks[-1])
            if size > self.limit:
                return await self._reject(scope, send)
            more = msg.get("more_body", False)
        body = b"".join(chunks)
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _reject(self, scope: Scope, send: Send) -> None:
        import json

        body = json.dumps({"type": "https://s3d-owns.dev/problems/body_too_large", "title": "Body too large",
                           "status": 413, "code": "body_too_large", "instance": scope.get("path", ""),
                           "detail": f"request body exceeds {self.limit} bytes"}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/problem+json"),
                                (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


def create_app(settings: PlannerSettings | None = None) -> FastAPI:
    settings = settings or PlannerSettings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.planner = PlannerState.create(settings)
        try:
            yield
        finally:
            app.state.planner.executions.close()

    app = FastAPI(title="S3D-OWNS planner", version="1.0.0", lifespan=lifespan,
                  description="Skill-aware PRM + heading-implicit A* waypoint planning for the Go1.")
    problems.install(app)
    for r in (health.router, maps.router, plans.router, executions.router):
        app.include_router(r)
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    return app
