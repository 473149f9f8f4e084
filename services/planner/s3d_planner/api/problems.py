"""RFC 9457 problem+json errors with a stable ``code`` extension."""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from s3d_planner.api import openapi
from s3d_planner.core.planner import PlanError
from s3d_shared.terrain import MapError

log = logging.getLogger("s3d.planner")
PROBLEM = "application/problem+json"


class Problem(Exception):
    """Raise from a route to answer with problem+json."""

    def __init__(self, status: int, code: str, detail: str, title: str | None = None,
                 headers: dict[str, str] | None = None, **extra: Any) -> None:
        super().__init__(detail)
        self.status, self.code, self.detail = status, code, detail
        self.title = title or code.replace("_", " ").capitalize()
        self.headers = headers
        self.extra = extra


def shown_id(value: str, limit: int = 80) -> str:
    """An id echoed back in an error detail: quoted, and cut to ``limit`` characters (a 400 KB id is not echoed)."""
    return repr(value if len(value) <= limit else value[:limit] + "…")


def problem_response(request: Request, status: int, code: str, detail: str, title: str | None = None,
                     headers: dict[str, str] | None = None, **extra: Any) -> JSONResponse:
    body = {"type": f"https://s3d-owns.dev/problems/{code}", "title": title or code.replace("_", " ").capitalize(),
            "status": status, "detail": detail, "code": code, "instance": str(request.url.path), **extra}
    return JSONResponse(body, status_code=status, media_type=PROBLEM, headers=headers)


def install(app: FastAPI) -> None:
    """Register the handlers: every error the API can produce is a problem document, never a bare 500; and
    ``/openapi.json`` documents them (``api/openapi.py``)."""
    openapi.install(app)

    @app.exception_handler(Problem)
    async def _problem(request: Request, exc: Problem) -> JSONResponse:
        return problem_response(request, exc.status, exc.code, exc.detail, exc.title, exc.headers, **exc.extra)

    @app.exception_handler(PlanError)
    async def _plan_error(request: Request, exc: PlanError) -> JSONResponse:
        return problem_response(request, exc.status, exc.code, exc.detail, **exc.extra)

    @app.exception_handler(MapError)
    async def _map_error(request: Request, exc: MapError) -> JSONResponse:
        status = 413 if exc.code == "map_too_large" else 422
        return problem_response(request, status, exc.code, exc.detail)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
                  for e in exc.errors()]
        detail = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in errors[:5])
        return problem_response(request, 422, "validation_error", detail or "invalid request", errors=errors)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400:  # FastAPI's "There was an error parsing the body": bad JSON is invalid input
            return problem_response(request, 422, "validation_error", "the request body is not valid JSON")
        code = {404: "not_found", 405: "method_not_allowed", 413: "body_too_large"}.get(exc.status_code, "http_error")
        resp = problem_response(request, exc.status_code, code, str(exc.detail))
        resp.headers.update(exc.headers or {})
        if exc.status_code == 405:  # Starlette names the first matching route's methods; the path has them all
            resp.headers["allow"] = ", ".join(_allowed_methods(request))
        return resp

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unexpected error on %s", request.url.path)  # the details stay in the log, not the answer
        return problem_response(request, 500, "internal_error", "the planner hit an unexpected error; it is logged")


def _allowed_methods(request: Request) -> list[str]:
    """Every method some route serves on this request's path (for a 405's ``Allow``)."""
    methods: set[str] = set()
    for route in request.app.routes:
        match, _ = route.matches({**request.scope, "method": "GET"}) if hasattr(route, "matches") else (None, None)
        if match is not None and match != Match.NONE:
            methods |= set(getattr(route, "methods", None) or ())
    return sorted(methods)
