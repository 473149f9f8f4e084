"""A truthful ``/openapi.json``: every operation lists the problem+json answers it can give, with one schema.

FastAPI documents only the success answer and its own ``422`` (as ``application/json`` ``HTTPValidationError``,
which this API never sends). ``add_problems`` post-processes the generated document:
- the ``Problem`` schema (RFC 9457 plus ``code`` and, for validation failures, ``errors``) is added to the
  components, and every 4xx/5xx answer of every operation is ``application/problem+json`` with it;
- every operation gets the answers of the request guard and the handlers (``api/guards.py``, ``problems.py``):
  500 ``internal_error``; 401 ``unauthorized`` (with ``S3D_API_TOKEN`` set) except on ``/health``; 408
  ``request_timeout``, 413 ``body_too_large``, 415 ``unsupported_media_type`` and 422 ``validation_error`` where a
  body is taken, 422 where there are parameters;
- the route-specific codes below (``ROUTE_PROBLEMS``), and any a route declares itself with ``responses=``;
- the bearer token (``S3D_API_TOKEN``) as the ``bearer`` security scheme of every operation but ``/health``.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

PROBLEM_REF = {"$ref": "#/components/schemas/Problem"}
PROBLEM_SCHEMA: dict[str, Any] = {
    "title": "Problem",
    "type": "object",
    "description": "RFC 9457 problem details with a stable `code` (docs/architecture.md §3.3).",
    "required": ["type", "title", "status", "detail", "code", "instance"],
    "properties": {
        "type": {"type": "string", "description": "https://s3d-owns.dev/problems/{code}"},
        "title": {"type": "string"},
        "status": {"type": "integer", "minimum": 400, "maximum": 599},
        "detail": {"type": "string"},
        "code": {"type": "string"},
        "instance": {"type": "string", "description": "the request path"},
        "errors": {"type": "array", "description": "validation failures (code validation_error)",
                   "items": {"type": "object", "required": ["loc", "msg", "type"],
                             "properties": {"loc": {"type": "array",
                                                    "items": {"anyOf": [{"type": "string"}, {"type": "integer"}]}},
                                            "msg": {"type": "string"}, "type": {"type": "string"}}}},
    },
}
STATUS_TEXT = {401: "Unauthorized", 404: "Not found", 408: "Request timeout", 409: "Conflict", 410: "Gone",
               413: "Content too large",
               415: "Unsupported media type", 422: "Unprocessable content", 429: "Too many requests",
               500: "Internal error", 503: "Service unavailable", 504: "Gateway timeout"}
_PLAN_422 = ["validation_error", "invalid_map", "start_outside_map", "goal_outside_map", "start_occupied",
             "goal_occupied", "start_is_goal", "no_valid_path", "roadmap_too_large", "front_too_large"]
#: (method, path) → {status: codes} beyond the generic answers.
ROUTE_PROBLEMS: dict[tuple[str, str], dict[int, list[str]]] = {
    ("post", "/v1/maps"): {413: ["map_too_large"], 422: ["invalid_map"]},
    ("get", "/v1/maps/{map_id}"): {404: ["map_not_found"]},
    ("post", "/v1/plans"): {404: ["map_not_found"], 413: ["map_too_large"], 422: _PLAN_422, 504: ["timeout"]},
    ("get", "/v1/plans/{plan_id}"): {404: ["plan_not_found"]},
    ("post", "/v1/plans/{plan_id}/executions"): {404: ["plan_not_found"], 409: ["robot_unavailable", "robot_busy"],
                                                 410: ["map_gone"], 503: ["execution_unavailable"]},
    ("get", "/v1/executions/{execution_id}"): {404: ["execution_not_found"]},
    ("get", "/v1/robots"): {503: ["execution_unavailable"]},
    ("get", "/v1/robots/stream"): {503: ["execution_unavailable"]},
}
OPEN_PATHS = frozenset({"/health"})
BODY_METHODS = frozenset({"post", "put", "patch"})


def _codes(method: str, path: str, op: dict[str, Any]) -> dict[int, list[str]]:
    codes: dict[int, list[str]] = {500: ["internal_error"]}
    if path not in OPEN_PATHS:
        codes[401] = ["unauthorized"]
    if method in BODY_METHODS or "requestBody" in op:
        codes.update({408: ["request_timeout"], 413: ["body_too_large"], 415: ["unsupported_media_type"],
                      422: ["validation_error"]})
    if op.get("parameters"):
        codes[422] = ["validation_error"]
    for status, extra in ROUTE_PROBLEMS.get((method, path), {}).items():
        codes[status] = [*codes.get(status, []), *(c for c in extra if c not in codes.get(status, []))]
    return codes


def add_problems(doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` (an OpenAPI document from FastAPI) with the problem answers described in the module docstring."""
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    schemas["Problem"] = PROBLEM_SCHEMA
    doc["components"].setdefault("securitySchemes", {})["bearer"] = {
        "type": "http", "scheme": "bearer",
        "description": "the planner's S3D_API_TOKEN; needed on every route but /health when it is set"}
    for path, item in doc.get("paths", {}).items():
        for method, op in item.items():
            if not isinstance(op, dict) or "responses" not in op:
                continue
            responses = op["responses"]
            if path not in OPEN_PATHS:
                op["security"] = [{"bearer": []}, {}]  # {}: no token needed while S3D_API_TOKEN is unset
            for status, codes in _codes(method, path, op).items():
                entry = responses.setdefault(str(status), {})
                old = entry.get("description", "")
                listed = ", ".join(f"`{c}`" for c in codes)
                entry["description"] = listed if not old or old == "Validation Error" else f"{old} ({listed})"
            for status, entry in responses.items():
                if status[:1] in ("4", "5"):
                    entry["content"] = {"application/problem+json": {"schema": PROBLEM_REF}}
                    entry.setdefault("description", STATUS_TEXT.get(int(status), "Error"))
    used = str(doc.get("paths"))
    for name in ("HTTPValidationError", "ValidationError"):
        if f"#/components/schemas/{name}" not in used:
            schemas.pop(name, None)
    return doc


def install(app: FastAPI) -> None:
    """Serve ``add_problems`` of FastAPI's document as ``/openapi.json`` (built once, on first request)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = add_problems(get_openapi(
                title=app.title, version=app.version, openapi_version=app.openapi_version,
                description=app.description, routes=app.routes))
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
