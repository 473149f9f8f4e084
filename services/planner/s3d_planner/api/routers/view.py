"""The live web view: ``GET /`` and ``GET /view/`` serve its page, ``GET /view/{asset}`` its script and style.

Plain static files shipped in the package (``s3d_planner/static/``, package data), no build step, nothing fetched
from elsewhere. They hold no data, so the request guard lets them through without the API token; the page asks
for the token and sends it as ``Authorization: Bearer`` on every API call (docs/architecture.md §3.3).
"""

from __future__ import annotations

from importlib import resources

from fastapi import APIRouter
from fastapi.responses import Response

from s3d_planner.api.problems import Problem, shown_id

router = APIRouter(tags=["view"])
ASSETS = {"index.html": "text/html; charset=utf-8", "app.js": "text/javascript; charset=utf-8",
          "style.css": "text/css; charset=utf-8"}
#: Only our own script, style and API; no inline script, no framing.
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; img-src 'self' data:; "
       "base-uri 'none'; form-action 'none'; frame-ancestors 'none'")


def asset(name: str) -> Response:
    if name not in ASSETS:
        raise Problem(404, "not_found", f"no view asset {shown_id(name)}")
    body = (resources.files("s3d_planner") / "static" / name).read_bytes()
    return Response(body, media_type=ASSETS[name],
                    headers={"cache-control": "no-cache", "content-security-policy": CSP,
                             "x-content-type-options": "nosniff"})


@router.get("/", include_in_schema=False)
@router.get("/view", include_in_schema=False)
@router.get("/view/", include_in_schema=False)
def page() -> Response:
    return asset("index.html")


@router.get("/view/{name}", include_in_schema=False)
def view_asset(name: str) -> Response:
    return asset(name)
