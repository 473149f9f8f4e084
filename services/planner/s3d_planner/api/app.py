"""The planner's FastAPI application: ``create_app(settings)``."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from s3d_planner import warmup
from s3d_planner.api import problems
from s3d_planner.api.guards import RequestGuard
from s3d_planner.api.routers import executions, health, maps, plans, robots, view
from s3d_planner.settings import PlannerSettings
from s3d_planner.state import PlannerState


def create_app(settings: PlannerSettings | None = None) -> FastAPI:
    settings = settings or PlannerSettings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.planner = PlannerState.create(settings)
        warmup.start(app.state.planner.capability, app.state.planner.models)  # numba kernels, before request 1
        try:
            yield
        finally:
            app.state.planner.executions.close()

    app = FastAPI(title="S3D-OWNS planner", version="1.0.0", lifespan=lifespan,
                  description="Skill-aware PRM + heading-implicit A* waypoint planning for the Go1.")
    problems.install(app)
    for r in (health.router, maps.router, plans.router, executions.router, robots.router, view.router):
        app.include_router(r)
    app.add_middleware(RequestGuard, limit=settings.max_body_bytes, max_json_depth=settings.max_json_depth,
                       token=settings.api_token, body_timeout_s=settings.body_timeout_s)
    return app
