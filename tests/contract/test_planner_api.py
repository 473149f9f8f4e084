"""Contract tests: every endpoint and error code of the planner API v1 over real HTTP to a real uvicorn."""

import base64
import io
import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image

from tests.helpers import planner_server

REPO = Path(__file__).resolve().parents[2]

PROBLEM = "application/problem+json"
BODY_LIMIT = 3_000_000


@pytest.fixture(scope="module")
def url():
    with planner_server({"S3D_ZENOH_ENABLED": "0", "S3D_MAX_BODY_BYTES": str(BODY_LIMIT),
                         "S3D_MAX_CONCURRENT_PLANS": "2"}) as u:
        yield u


@pytest.fixture(scope="module")
def client(url):
    with httpx.Client(base_url=url, timeout=60.0) as c:
        yield c


def assert_problem(r: httpx.Response, status: int, code: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["code"] == code and body["status"] == status and body["detail"] and body["title"]
    return body


def plan_body(**kw):
    body = {"map_id": "min_energy", "start": {"x": 1, "y": 5, "heading": 0}, "goal": {"x": 9, "y": 5},
            "objective": "energy", "samples": 300, "seed": 0}
    body.update(kw)
    return body


def test_health_and_models(client):
    h = client.get("/health").json()
    assert h["status"] == "ok" and h["zenoh"] == {"enabled": False, "connected": False}
    assert h["maps"] == len(client.get("/v1/maps").json())
    m = client.get("/v1/models").json()
    assert set(m["cost_models"]) == {"analytical", "predicted"}
    # what the service reports is what the committed artifacts say (read here from the files, not the code)
    models = REPO / "models"
    pred = json.loads((models / "predictors" / "predictors.json").read_text())["outputs"]
    assert m["cost_models"]["predicted"]["lb_energy_per_m"] == pytest.approx(pred["energy_j"]["lb_per_m"])
    assert m["cost_models"]["predicted"]["lb_time_per_m"] == pytest.approx(pred["time_s"]["lb_per_m"])
    assert m["cost_models"]["predicted"]["lb_energy_per_m"] > 0
    cap = json.loads((models / "capability.json").read_text())
    for k in ("max_climb_up_m", "max_climb_down_m", "max_gap_m", "max_hurdle_m"):
        assert m["capability"][k] == cap[k]
    assert m["capability"]["provisional"] is cap.get("provisional", False) is h["capability_provisional"]
    card = json.loads((models / "policy" / "card.json").read_text())
    assert m["policy"] == {"present": True, **card}


def test_builtin_maps_listed_and_fetched(client):
    maps = {m["map_id"]: m for m in client.get("/v1/maps").json()}
    assert {"min_energy", "min_time", "long_horizon"} <= set(maps)
    assert maps["long_horizon"]["extent"] == [0.0, 15.0, 0.0, 20.0] and maps["min_energy"]["builtin"]
    d = client.get("/v1/maps/min_time").json()
    assert len(d["heights"]) == d["shape"][0] and min(min(r) for r in d["heights"]) < -0.5
    assert_problem(client.get("/v1/maps/nope"), 404, "map_not_found")


def test_register_json_and_png_maps(client):
    heights = np.zeros((60, 80))
    heights[:, 40:44] = 1.0
    heights[25:35, 40:44] = 0.0  # an opening in the wall, passable by any policy
    r = client.post("/v1/maps", json={"name": "mine", "resolution": 0.1, "origin": [0, 0],
                                      "heights": heights.tolist()})
    assert r.status_code == 201, r.text
    mid = r.json()["map_id"]
    assert r.json()["summary"]["extent"] == [0.0, 8.0, 0.0, 6.0]
    assert mid in {m["map_id"] for m in client.get("/v1/maps").json()}
    buf = io.BytesIO()
    Image.fromarray((heights * 255).astype(np.uint8)).save(buf, format="PNG")
    r = client.post("/v1/maps?resolution=0.1&z_min=0&z_max=1&name=png", content=buf.getvalue(),
                    headers={"content-type": "image/png"})
    assert r.status_code == 201, r.text
    got = client.get(f"/v1/maps/{r.json()['map_id']}").json()
    assert np.allclose(np.array(got["heights"]), heights, atol=0.005)
    r = client.post("/v1/maps", json={"resolution": 0.1, "png_base64": base64.b64encode(buf.getvalue()).decode(),
                                      "z_min": 0, "z_max": 1})
    assert r.status_code == 201
    p = client.post("/v1/plans", json=plan_body(map_id=mid, start={"x": 1, "y": 3}, goal={"x": 7, "y": 3}))
    assert p.status_code == 201, p.text


@pytest.mark.parametrize("body,status,code", [
    ({"resolution": 0.1, "heights": [[0, 0], [0]]}, 422, "invalid_map"),
    ({"resolution": 0.1, "heights": [[0, 0], [0, 0]], "png_base64": "AAAA", "z_min": 0, "z_max": 1}, 422,
     "validation_error"),
    ({"resolution": -1, "heights": [[0, 0], [0, 0]]}, 422, "validation_error"),
    ({"resolution": 0.1, "png_base64": "!!notbase64", "z_min": 0, "z_max": 1}, 422, "invalid_map"),
])
def test_bad_maps(client, body, status, code):
    assert_problem(client.post("/v1/maps", json=body), status, code)


def test_bad_json_and_missing_png_params(client):
    assert_problem(client.post("/v1/maps", content=b"{nope", headers={"content-type": "application/json"}), 422,
                   "validation_error")
    assert_problem(client.post("/v1/maps", content=b"\x89PNG", headers={"content-type": "image/png"}), 422,
                   "validation_error")


def test_map_too_large_and_body_too_large(client):
    big = Image.fromarray(np.zeros((1100, 1000), np.uint8))
    buf = io.BytesIO()
    big.save(buf, format="PNG")
    assert len(buf.getvalue()) < BODY_LIMIT
    assert_problem(client.post("/v1/maps?resolution=0.05&z_min=0&z_max=1", content=buf.getvalue(),
                               headers={"content-type": "image/png"}), 413, "map_too_large")
    assert_problem(client.post("/v1/maps", content=b"0" * (BODY_LIMIT + 10),
                               headers={"content-type": "application/json"}), 413, "body_too_large")


def test_plan_round_trip_and_fields(client):
    r = client.post("/v1/plans", json=plan_body())
    assert r.status_code == 201, r.text
    p = r.json()
    assert p["waypoints"][0] == {"x": 1.0, "y": 5.0, "heading": 0.0}
    last = p["waypoints"][-1]
    assert (last["x"], last["y"]) == (9.0, 5.0)
    n = len(p["waypoints"]) - 1
    assert len(p["energy_j"]) == len(p["time_s"]) == len(p["success_p"]) == len(p["edges"]) == n
    assert p["totals"]["energy_j"] == pytest.approx(sum(p["energy_j"]))
    assert p["totals"]["success_p"] == pytest.approx(float(np.prod(p["success_p"])))
    assert p["objective_cost"] == pytest.approx(p["totals"]["energy_j"], rel=1e-4)  # objective: energy
    wps = p["waypoints"]
    for i, e in enumerate(p["edges"]):
        a, b = wps[i], wps[i + 1]
        assert e["index"] == i and e["energy_j"] == p["energy_j"][i] and 0.0 < e["success_p"] <= 1.0
        assert e["length_m"] == pytest.approx(np.hypot(b["x"] - a["x"], b["y"] - a["y"]))
        assert 0.5 - 1e-9 <= e["length_m"] <= 2.5 + 1e-9  # the spec's edge range
        turn = (b["heading"] - a["heading"] + np.pi) % (2 * np.pi) - np.pi
        assert e["turn_rad"] == pytest.approx(turn, abs=1e-9) and abs(turn) <= np.deg2rad(120.0) + 1e-9
    st = p["stats"]
    assert st["nodes"] == 300 + st["crossing_samples"] + 2  # samples + crossings + start and goal
    assert st["states"] == st["edges"] + 1 and st["edges"] > st["nodes"]
    assert st["expansions"] >= n and st["transitions_evaluated"] >= n and st["heading_bins"] == 32
    parts = ("sampling_s", "node_generation_s", "cost_evaluation_s", "search_s")
    assert all(st[k] >= 0.0 for k in parts) and st["total_s"] >= sum(st[k] for k in parts) - 1e-6
    assert p["cost_model"]["name"] == "predicted"
    assert client.get(f"/v1/plans/{p['plan_id']}").json()["waypoints"] == p["waypoints"]
    assert_problem(client.get("/v1/plans/plan-nope"), 404, "plan_not_found")


def test_inline_map_plan(client):
    heights = np.zeros((40, 40)).tolist()
    r = client.post("/v1/plans", json={"map": {"resolution": 0.1, "heights": heights},
                                       "start": {"x": 0.5, "y": 0.5}, "goal": {"x": 3.5, "y": 3.5},
                                       "cost_model": "analytical", "samples": 100})
    assert r.status_code == 201, r.text
    assert client.get(f"/v1/maps/{r.json()['map_id']}").status_code == 200


@pytest.mark.parametrize("kw,status,code", [
    ({"start": {"x": 50, "y": 5}}, 422, "start_outside_map"),
    ({"goal": {"x": 9, "y": -3}}, 422, "goal_outside_map"),
    ({"start": {"x": 5, "y": 8}}, 422, "start_occupied"),
    ({"goal": {"x": 5, "y": 3}}, 422, "goal_occupied"),
    ({"map_id": "nope"}, 404, "map_not_found"),
    ({"objective": "fun"}, 422, "validation_error"),
    ({"samples": 2}, 422, "validation_error"),
    ({"start": {"x": "a", "y": 1}}, 422, "validation_error"),
    ({"success_threshold": 1.5}, 422, "validation_error"),
    ({"extra_field": 1}, 422, "validation_error"),
    ({"samples": 5000, "seed": 1}, 422, "roadmap_too_large"),
])
def test_plan_errors(client, kw, status, code):
    assert_problem(client.post("/v1/plans", json=plan_body(**kw)), status, code)


def test_no_map_or_both(client):
    b = plan_body()
    del b["map_id"]
    assert_problem(client.post("/v1/plans", json=b), 422, "validation_error")
    both = plan_body(map={"resolution": 0.1, "heights": np.zeros((100, 100)).tolist()})
    assert "map_id" in both
    body = assert_problem(client.post("/v1/plans", json=both), 422, "validation_error")
    assert "exactly one of map_id or map" in body["detail"]
    assert client.post("/v1/plans", json=plan_body()).status_code == 201  # map_id alone is fine


def test_no_valid_path_and_timeout(client):
    h = np.zeros((60, 60))
    h[10:58, 10:58] = 5.0  # walls no capability spec climbs
    h[16:52, 16:52] = 0.0  # an enclosed 3.6 m courtyard (wider than a pit: its walls are > 1 m from its centre)
    mid = client.post("/v1/maps", json={"resolution": 0.1, "heights": h.tolist()}).json()["map_id"]
    assert_problem(client.post("/v1/plans", json=plan_body(map_id=mid, start={"x": 0.5, "y": 0.5},
                                                           goal={"x": 3.4, "y": 2.6})), 422, "no_valid_path")
    r = client.post("/v1/plans", json=plan_body(map_id="long_horizon", start={"x": 7.5, "y": 1, "heading": 1.57},
                                                goal={"x": 7.5, "y": 19}, planner="obstacle_avoidance",
                                                cost_model="analytical", objective="time", samples=1400,
                                                time_budget_s=0.02))
    assert_problem(r, 504, "timeout")


def test_unknown_route_and_method(client):
    assert_problem(client.get("/v1/nothing"), 404, "not_found")
    assert_problem(client.delete("/v1/maps"), 405, "method_not_allowed")


def test_execution_without_zenoh_is_503(client):
    pid = client.post("/v1/plans", json=plan_body()).json()["plan_id"]
    assert_problem(client.post(f"/v1/plans/{pid}/executions", json={"robot_id": "go1-0"}), 503,
                   "execution_unavailable")
    assert_problem(client.post("/v1/plans/plan-nope/executions", json={}), 404, "plan_not_found")
    assert_problem(client.post(f"/v1/plans/{pid}/executions", json={"robot_id": "bad id!"}), 422,
                   "validation_error")
    assert_problem(client.get("/v1/executions/exec-nope"), 404, "execution_not_found")


def test_concurrent_burst_is_consistent(url):
    """12 concurrent plans (4 distinct requests x 3): all succeed and identical requests give identical plans."""
    bodies = [plan_body(seed=s % 4, cost_model=("analytical", "predicted")[s % 2]) for s in range(12)]

    def post(b):
        with httpx.Client(base_url=url, timeout=120.0) as c:
            return c.post("/v1/plans", json=b)

    with ThreadPoolExecutor(12) as ex:
        rs = list(ex.map(post, bodies))
    assert all(r.status_code == 201 for r in rs), [r.text for r in rs if r.status_code != 201]
    by_req = {}
    for b, r in zip(bodies, rs):
        key = json.dumps(b, sort_keys=True)
        by_req.setdefault(key, []).append(r.json()["waypoints"])
    for wps in by_req.values():
        assert all(w == wps[0] for w in wps)
    assert len({r.json()["plan_id"] for r in rs}) == 12


def test_unknown_cells_in_json_and_png_maps(client):
    """null heights (JSON) and alpha 0 (PNG) are unknown cells; plans avoid them by default, trust them on request,
    and say how many there were."""
    heights = [[0.0] * 120 for _ in range(60)]
    for row in heights:
        row[50:70] = [None] * 20  # a 1 m unknown band across a 6 x 3 m map
    mid = client.post("/v1/maps", json={"name": "holes", "resolution": 0.05, "heights": heights}).json()["map_id"]
    detail = client.get(f"/v1/maps/{mid}").json()
    assert detail["heights"][0][50] is None and detail["heights"][0][49] == 0.0
    body = plan_body(map_id=mid, start={"x": 1.0, "y": 1.5}, goal={"x": 5.0, "y": 1.5}, samples=300,
                     cost_model="analytical")
    assert_problem(client.post("/v1/plans", json=body), 422, "no_valid_path")
    r = client.post("/v1/plans", json={**body, "unknown": "traversable"})
    assert r.status_code == 201, r.text
    assert r.json()["stats"]["unknown_cells"] == 1200
    r = client.post("/v1/plans", json={**body, "start": {"x": 3.0, "y": 1.5}})
    assert_problem(r, 422, "start_occupied")
    assert "unknown" in r.json()["detail"]
    assert_problem(client.post("/v1/plans", json={**body, "unknown": "maybe"}), 422, "validation_error")
    arr = np.zeros((60, 120, 2), np.uint8)
    arr[..., 1] = 255
    arr[:, 50:70, 1] = 0  # alpha 0: unknown
    buf = io.BytesIO()
    Image.fromarray(arr, mode="LA").save(buf, format="PNG")
    r = client.post("/v1/maps?resolution=0.05&z_min=0&z_max=1&name=pngholes", content=buf.getvalue(),
                    headers={"content-type": "image/png"})
    assert r.status_code == 201, r.text
    pid = r.json()["map_id"]
    r = client.post("/v1/plans", json={**body, "map_id": pid, "unknown": "traversable"})
    assert r.status_code == 201 and r.json()["stats"]["unknown_cells"] == 1200
