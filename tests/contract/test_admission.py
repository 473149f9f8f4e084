"""Admission control and the map store's bounds over real HTTP to a real uvicorn (issue 14): a full plan queue
is 503 with Retry-After, queue wait counts against the budget, a plan whose client left is cancelled, inline maps
evict no registered map, the store is bounded by cells, and GET /v1/maps/{id} reports the map's caches."""

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from tests.helpers import planner_server

#: A plan that takes seconds here (a dense roadmap: 3000 samples on a 10 x 10 m map; 1500 took 0.9 s once the
#: search got faster, under the 1 s this test needs).
SLOW = {"map_id": "min_energy", "start": {"x": 1.0, "y": 5.0, "heading": 0.0}, "goal": {"x": 9.0, "y": 5.0},
        "samples": 3000, "cost_model": "analytical"}
QUICK = {**SLOW, "samples": 100}


@pytest.fixture(scope="module")
def url():
    with planner_server({"S3D_ZENOH_ENABLED": "0", "S3D_MAX_CONCURRENT_PLANS": "1", "S3D_MAX_QUEUED_PLANS": "1",
                         "S3D_MAX_USER_MAPS": "3", "S3D_MAX_USER_CELLS": "30000",
                         "S3D_MAX_INLINE_CELLS": "20000", "S3D_DATA_DIR": "off"}) as u:
        yield u


def post(url, body, timeout=120.0):
    with httpx.Client(base_url=url, timeout=timeout) as c:
        return c.post("/v1/plans", json=body)


def slow_alone(url) -> float:
    t0 = time.perf_counter()
    r = post(url, {**SLOW, "seed": 99})
    assert r.status_code == 201, r.text
    return time.perf_counter() - t0


def test_a_full_queue_is_503_with_retry_after_and_queue_wait_counts(url):
    took = slow_alone(url)
    assert took > 1.0, "the slow plan must be slow for this test"
    with ThreadPoolExecutor(4) as ex:
        first = ex.submit(post, url, {**SLOW, "seed": 1})
        time.sleep(0.3)  # running
        queued = ex.submit(post, url, {**QUICK, "time_budget_s": 0.2})  # waits longer than its budget
        time.sleep(0.3)
        t0 = time.perf_counter()
        full = post(url, QUICK)
        refused_in = time.perf_counter() - t0
        r_first, r_queued = first.result(), queued.result()
    assert full.status_code == 503 and full.json()["code"] == "overloaded", full.text
    assert full.headers["content-type"].startswith("application/problem+json")
    assert int(full.headers["retry-after"]) >= 1
    assert refused_in < 0.5 * took  # refused at once, not after waiting
    assert r_first.status_code == 201
    assert r_queued.status_code == 504 and r_queued.json()["code"] == "timeout", r_queued.text
    assert "queue" in r_queued.json()["detail"]


def test_a_plan_whose_client_left_is_cancelled(url):
    took = slow_alone(url)
    def leave():
        with pytest.raises(httpx.ReadTimeout):
            post(url, {**SLOW, "seed": 2}, timeout=0.4)

    t = threading.Thread(target=leave)
    t.start()
    t.join()
    t0 = time.perf_counter()
    r = post(url, QUICK)  # one slot: it runs once the abandoned plan has stopped
    assert r.status_code == 201, r.text
    assert time.perf_counter() - t0 < 0.6 * took, (time.perf_counter() - t0, took)


def grid(n_rows: int, n_cols: int):
    return [[0.0] * n_cols for _ in range(n_rows)]


def test_inline_maps_do_not_evict_registered_maps_and_cells_bound_the_store(url):
    with httpx.Client(base_url=url, timeout=60.0) as c:
        def register(rows, cols=100):
            r = c.post("/v1/maps", json={"resolution": 0.05, "heights": grid(rows, cols)})
            assert r.status_code == 201, r.text
            return r.json()["map_id"]

        a, b = register(100), register(100)  # 20000 of 30000 cells
        for _ in range(4):  # inline maps (8000 cells each) fill and cycle their own pool
            body = {"map": {"resolution": 0.05, "heights": grid(80, 100)}, "start": {"x": 1.0, "y": 1.0},
                    "goal": {"x": 4.0, "y": 3.0}, "samples": 100, "cost_model": "analytical"}
            r = c.post("/v1/plans", json=body)
            assert r.status_code == 201, r.text
        assert c.get(f"/v1/maps/{a}").status_code == 200 and c.get(f"/v1/maps/{b}").status_code == 200
        listed = {m["map_id"] for m in c.get("/v1/maps").json()}
        assert a in listed and b in listed and all(not m["inline"] for m in c.get("/v1/maps").json())
        inline_id = r.json()["map_id"]
        got = c.get(f"/v1/maps/{inline_id}").json()  # the plan's map stays fetchable (executions need it)
        assert got["inline"] is True and got["cells"] == 8000
        d = register(150)  # 15000 more cells: the oldest registered map goes, by cells (3 maps would fit by count)
        assert c.get(f"/v1/maps/{a}").status_code == 404
        assert c.get(f"/v1/maps/{b}").status_code == 200 and c.get(f"/v1/maps/{d}").status_code == 200
        r = c.post("/v1/maps", json={"resolution": 0.05, "heights": grid(200, 200)})  # alone over the bound
        assert r.status_code == 413 and r.json()["code"] == "map_too_large"


def test_the_map_reports_its_caches(url):
    with httpx.Client(base_url=url, timeout=60.0) as c:
        mid = c.post("/v1/maps", json={"resolution": 0.05, "heights": grid(100, 120)}).json()["map_id"]
        assert c.get(f"/v1/maps/{mid}").json()["cache"]["bytes"] == 0
        body = {"map_id": mid, "start": {"x": 1.0, "y": 1.0}, "goal": {"x": 5.0, "y": 4.0}, "samples": 200,
                "cost_model": "predicted"}
        cold = c.post("/v1/plans", json=body).json()
        warm = c.post("/v1/plans", json={**body, "start": {"x": 1.3, "y": 1.1}}).json()
        assert cold["stats"]["cache"]["roadmap"] == "miss" and warm["stats"]["cache"]["roadmap"] == "hit"
        cache = c.get(f"/v1/maps/{mid}").json()["cache"]
        assert 0 < cache["bytes"] <= cache["max_bytes"]
        assert cache["hits"]["roadmap"] == 1 and cache["misses"]["roadmap"] == 1
        (entry,) = cache["roadmaps"]
        assert entry["samples"] == 200 and entry["contexts"] > 0 and entry["transitions"] > 0
