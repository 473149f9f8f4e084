"""The live view's HTTP side over a real uvicorn (zenoh off): the page and its assets, the token guard's open
routes, unknown assets as problem+json, the robot routes without zenoh; and the assets as package data."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

import httpx
import pytest

from s3d_planner.api.routers.view import ASSETS
from tests.helpers import planner_server

TOKEN = "contract-view-token"
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def open_url():
    with planner_server({"S3D_ZENOH_ENABLED": "0"}) as url:
        yield url


@pytest.fixture(scope="module")
def token_url():
    with planner_server({"S3D_ZENOH_ENABLED": "0", "S3D_API_TOKEN": TOKEN}) as url:
        yield url


@pytest.mark.parametrize("path", ["/", "/view", "/view/", "/view/index.html"])
def test_page_is_served_with_a_strict_csp(open_url, path):
    r = httpx.get(open_url + path, timeout=10)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert '<script src="/view/app.js"' in r.text and "<script>" not in r.text  # no inline script
    csp = r.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "default-src 'none'" in csp and "connect-src 'self'" in csp
    assert r.headers["x-content-type-options"] == "nosniff"


def test_assets_and_unknown_assets(open_url):
    js = httpx.get(open_url + "/view/app.js", timeout=10)
    assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript")
    assert "/v1/robots/stream" in js.text and "http://" not in js.text.replace("http://www.w3.org/2000/svg", "")
    css = httpx.get(open_url + "/view/style.css", timeout=10)
    assert css.status_code == 200 and css.headers["content-type"].startswith("text/css")
    for bad in ("/view/nope.js", "/view/..%2Fsettings.py", "/view/static/app.js", "/view/__init__.py"):
        r = httpx.get(open_url + bad, timeout=10)
        assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json", bad
        assert r.json()["code"] == "not_found"


def test_robot_routes_without_zenoh_are_503(open_url):
    for path in ("/v1/robots", "/v1/robots/stream"):
        r = httpx.get(open_url + path, timeout=10)
        assert r.status_code == 503 and r.json()["code"] == "execution_unavailable", path


def test_with_a_token_the_page_is_open_and_the_api_is_not(token_url):
    for path in ("/", "/view/", "/view/app.js", "/view/style.css"):
        assert httpx.get(token_url + path, timeout=10).status_code == 200, path
    for path in ("/v1/maps", "/v1/robots", "/v1/robots/stream", "/viewer", "/v1/view"):
        r = httpx.get(token_url + path, timeout=10)
        assert r.status_code == 401 and r.json()["code"] == "unauthorized", path
    auth = {"Authorization": f"Bearer {TOKEN}"}
    assert httpx.get(token_url + "/v1/robots/stream", headers=auth, timeout=10).status_code == 503


def test_assets_are_package_data():
    static = resources.files("s3d_planner") / "static"
    assert sorted(p.name for p in static.iterdir() if p.name in ASSETS) == sorted(ASSETS)
    cfg = tomllib.loads((ROOT / "services/planner/pyproject.toml").read_text())
    assert "static/*" in cfg["tool"]["setuptools"]["package-data"]["s3d_planner"]
