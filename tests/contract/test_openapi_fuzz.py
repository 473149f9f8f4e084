"""The OpenAPI document is truthful: every operation lists its problem+json answers, and a bounded schemathesis run
(its CLI, ``tests/contract/schemathesis.toml``) against a live uvicorn planner finds no failure — no 5xx the
document does not allow, no undocumented status, no response off its schema or content type, negative data
rejected, ``Allow`` on 405s. Fixed seed and example count: about 30 s on a quiet machine."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.helpers import PlannerProcess

CONFIG = Path(__file__).with_name("schemathesis.toml")
TOKEN = "fuzz-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def planner():
    p = PlannerProcess({"S3D_ZENOH_ENABLED": "0", "S3D_PLAN_TIME_BUDGET_S": "3", "S3D_DATA_DIR": "off",
                        "S3D_API_TOKEN": TOKEN}).start()
    try:
        yield p
    finally:
        p.stop()


def test_every_operation_documents_its_problems(planner):
    doc = httpx.get(f"{planner.url}/openapi.json", headers=AUTH).json()
    assert "Problem" in doc["components"]["schemas"] and "HTTPValidationError" not in doc["components"]["schemas"]
    for path, item in doc["paths"].items():
        for method, op in item.items():
            codes = {int(c) for c in op["responses"]}
            assert 500 in codes and (path == "/health" or 401 in codes), (method, path)
            for c, r in op["responses"].items():
                if int(c) >= 400:
                    assert list(r["content"]) == ["application/problem+json"], (method, path, c)
    plans = doc["paths"]["/v1/plans"]["post"]["responses"]
    assert {"404", "413", "415", "422", "504"} <= set(plans) and "no_valid_path" in plans["422"]["description"]
    ex = doc["paths"]["/v1/plans/{plan_id}/executions"]["post"]["responses"]
    assert {"404", "409", "410", "503"} <= set(ex)
    body = doc["paths"]["/v1/maps"]["post"]["requestBody"]["content"]
    assert set(body) == {"application/json", "image/png"}


def test_schemathesis_finds_no_failure(planner, tmp_path):
    plan = httpx.post(f"{planner.url}/v1/plans", headers=AUTH, timeout=60.0, json={
        "map_id": "flat", "start": {"x": 1.0, "y": 1.0}, "goal": {"x": 3.0, "y": 1.0}, "samples": 60,
        "cost_model": "analytical"})
    assert plan.status_code == 201, plan.text
    env = {**os.environ, "S3D_FUZZ_MAP_ID": "flat", "S3D_FUZZ_PLAN_ID": plan.json()["plan_id"]}
    cli = Path(sys.executable).with_name("schemathesis")
    r = subprocess.run([str(cli), "--config-file", str(CONFIG), "run", f"{planner.url}/openapi.json",
                        "--header", f"Authorization: Bearer {TOKEN}", "--max-examples", "15", "--seed", "1",
                        "--workers", "1", "--request-timeout", "30", "--no-shrink",
                        "--exclude-path", "/v1/robots/stream"],  # an endless event stream
                       env=env, capture_output=True, text=True, timeout=240, cwd=tmp_path)  # its cache there
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-2000:]
    assert "Missing authentication" not in r.stdout, r.stdout[-3000:]  # the token was sent: the routes ran
    assert " passed" in r.stdout and "failure" not in r.stdout.split("SUMMARY")[-1].lower(), r.stdout[-3000:]
