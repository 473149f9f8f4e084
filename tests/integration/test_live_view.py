"""The live web view in a real browser: headless Debian Chromium driven by selenium through the system
chromedriver (no Selenium Manager, no download), against a real planner.

1. The whole stack (``python -m s3d_shared.stack``, what ``make serve`` runs: router, planner, sim with the
   committed policy): the page loads ``min_energy``, plans S3D and the baseline on it, draws each polyline with every
   waypoint, receives the idle robot's pose over the relayed state stream, executes the plan and draws the robot's
   trail while the execution ends, shows an edge's costs on hover, marks edge 0 as failed when a standing robot
   times out on it, and follows an execution started over HTTP by someone else. ``S3D_VIEW_SCREENSHOT=path``
   also saves a screenshot there (the README's).
2. A planner with ``S3D_API_TOKEN`` (and no zenoh): the page itself loads without the token, asks for it, and
   after it is entered loads the maps, plans and says that there is no live stream; clicks on the map set the
   start and the goal.

Skipped, saying so, when chromium or chromedriver is missing (``.ci/run`` installs them).
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.helpers import StackProcess, free_port, planner_server, wait_for

try:
    from selenium.webdriver.common.action_chains import ActionChains
except ImportError:  # selenium is in requirements.lock; without it the browser tests skip below
    ActionChains = None

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--window-size=1400,1000")

pytestmark = pytest.mark.skipif(
    ActionChains is None or not (os.access(CHROMIUM, os.X_OK) and os.access(CHROMEDRIVER, os.X_OK)),
    reason=f"the live-view browser test needs selenium and Debian's chromium and chromium-driver ({CHROMIUM}, "
           f"{CHROMEDRIVER}): `apt-get install chromium chromium-driver` (.ci/run does)")


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[object]:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={tmp_path / 'chromium-profile'}")
    drv = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    drv.set_page_load_timeout(60)
    try:
        yield drv
    finally:
        drv.quit()


def js(drv, expr: str):
    return drv.execute_script(f"return {expr};")


def wait_js(drv, expr: str, timeout_s: float, what: str):
    """Poll a JS expression in the page until truthy; on timeout fail with the page's status line."""
    ok = wait_for(lambda: js(drv, expr), timeout_s, 0.2)
    status = js(drv, "document.getElementById('status').textContent")
    assert ok, f"{what}: page status {status!r}"
    return js(drv, expr)


def plan_polyline(drv, planner: str) -> tuple[str, int]:
    """The drawn plan of ``planner``: its plan id and how many points its polyline has."""
    sel = f"#layer-plans g.plan[data-planner='{planner}']"
    pid = js(drv, f"document.querySelector(\"{sel}\").dataset.planId")
    pts = js(drv, f"document.querySelector(\"{sel} polyline.plan-line\").getAttribute('points')")
    return pid, len(pts.split())


def test_page_plans_min_energy_and_shows_the_robot_walking(browser, tmp_path):
    port, zport = free_port(), free_port()
    url = f"http://127.0.0.1:{port}"
    stack = StackProcess({"S3D_PLANNER_PORT": str(port), "S3D_PLANNER_HOST": "127.0.0.1",
                          "S3D_ZENOH_ROUTER_LISTEN": f"tcp/127.0.0.1:{zport}", "S3D_SIM_POLICY": "default",
                          "S3D_SIM_REALTIME": "1"})

    def healthy() -> bool:
        try:
            return httpx.get(f"{url}/health", timeout=1.0).json()["zenoh"]["connected"]
        except (httpx.HTTPError, ValueError, KeyError):
            return False

    try:
        assert wait_for(healthy, 90, 0.2), stack.output()
        drv = browser
        drv.get(url + "/")
        wait_js(drv, "window.s3dView && window.s3dView.map && window.s3dView.map.map_id === 'min_energy'", 30,
                "min_energy loaded")
        assert js(drv, "document.getElementById('map-canvas').width") == 200  # the 200 x 200 height grid
        assert js(drv, "document.getElementById('legend-max').textContent").endswith("m  height")
        # the suggested start and goal are filled in; plan S3D on min_energy
        assert js(drv, "document.getElementById('sx').value") == "1.00"
        assert js(drv, "document.getElementById('objective').value") == "energy"
        drv.find_element("css selector", "#planner option[value='both']").click()  # S3D, then the baseline
        drv.find_element("id", "plan-btn").click()
        wait_js(drv, "document.querySelectorAll('#layer-plans polyline.plan-line').length === 2", 90,
                "S3D and baseline polylines drawn")
        pid, n_points = plan_polyline(drv, "s3d")
        plan = httpx.get(f"{url}/v1/plans/{pid}", timeout=10).json()
        assert n_points == len(plan["waypoints"]) >= 3 and plan["request"]["objective"] == "energy"
        bid, b_points = plan_polyline(drv, "obstacle_avoidance")
        assert b_points == len(httpx.get(f"{url}/v1/plans/{bid}", timeout=10).json()["waypoints"])
        assert js(drv, "window.s3dView.selected") == pid  # the S3D plan is the one to execute
        hits = js(drv, f"document.querySelectorAll(\"g.plan[data-plan-id='{pid}'] line.edge-hit\").length")
        assert hits == len(plan["edges"])
        # the idle robot's pose arrives over the relayed state stream (the sim publishes it at 2 Hz)
        wait_js(drv, "window.s3dView.robots['go1-0']", 60, "robot pose relayed")
        assert js(drv, "window.s3dView.stream") == "on"
        drv.find_element("id", "exec-btn").click()
        wait_js(drv, "document.querySelector('#exec-status')", 30, "execution accepted")
        status = wait_js(drv, "['succeeded','failed','error'].includes((document.querySelector('#exec-status')"
                              " || {dataset: {}}).dataset.status) && document.querySelector('#exec-status')"
                              ".dataset.status", 180, "execution ended")
        trail = js(drv, "window.s3dView.robots['go1-0'].trail")
        seen = js(drv, "JSON.stringify([window.s3dView.execution, window.s3dView.stream, "
                       "window.s3dView.streamMessages, window.s3dView.robots['go1-0'].state])")
        assert len(trail) > 20, f"{trail}\n{seen}\n{stack.output()[-4000:]}"  # the robot walked, the page drew it
        # the drawn trail catches up with the data (drawing is once per animation frame; idle states keep coming)
        wait_js(drv, "+document.querySelector(\"g.robot[data-robot-id='go1-0']\").dataset.trail === "
                     "window.s3dView.robots['go1-0'].trail.length", 5, "the trail drawn")
        start = plan["waypoints"][0]
        assert abs(trail[0][0] - start["x"]) < 1.0 and abs(trail[0][1] - start["y"]) < 1.0
        if status == "succeeded":
            goal = plan["waypoints"][-1]
            assert ((trail[-1][0] - goal["x"]) ** 2 + (trail[-1][1] - goal["y"]) ** 2) ** 0.5 < 0.6
        else:
            assert js(drv, "document.querySelector('#layer-fail line.fail-edge')"), "the failed edge is marked"
        # hovering an edge shows its predicted (and now measured) costs
        edge = drv.find_element("css selector", f"g.plan[data-plan-id='{pid}'] line.edge-hit[data-edge='1']")
        ActionChains(drv).move_to_element(edge).perform()
        tip = wait_js(drv, "!document.getElementById('tooltip').hidden && "
                           "document.getElementById('tooltip').textContent", 10, "edge tooltip")
        assert "edge 1" in tip and "predicted" in tip and f"{plan['edges'][1]['energy_j']:.0f} J" in tip
        assert "measured" in tip or status != "succeeded"
        ActionChains(drv).move_to_element(drv.find_element("id", "plan-btn")).perform()  # tooltip away
        time.sleep(0.5)
        shot = os.environ.get("S3D_VIEW_SCREENSHOT")
        drv.save_screenshot(shot or str(tmp_path / "live_view.png"))
        # a robot that only stands times out on the first edge: the page says so and marks that edge
        drv.find_element("id", "policy").send_keys("stand")
        first = js(drv, "window.s3dView.execution.execution_id")
        drv.find_element("id", "exec-btn").click()
        wait_js(drv, f"window.s3dView.execution.execution_id !== '{first}' && "
                     "document.querySelector('#exec-status').dataset.status === 'failed'", 60, "stand fails")
        assert "failed on edge 0: timeout" in js(drv, "document.getElementById('exec-failed-edge').textContent")
        assert js(drv, "document.querySelector('#layer-fail line.fail-edge').dataset.edge") == "0"
        # an execution started elsewhere (here over HTTP, as with curl) is picked up from the stream and followed
        r = httpx.post(f"{url}/v1/plans/{bid}/executions", json={"robot_id": "go1-0", "policy": "stand"}, timeout=30)
        assert r.status_code == 202, r.text
        eid = r.json()["execution_id"]
        wait_js(drv, f"window.s3dView.execution.execution_id === '{eid}' && "
                     "document.querySelector('#exec-status').dataset.status === 'failed'", 60, "foreign execution")
        assert js(drv, "window.s3dView.selected") == bid
    finally:
        code = stack.stop()
    assert code == 0, stack.output()


def test_page_with_an_api_token(browser):
    token = "view-test-token"
    with planner_server({"S3D_API_TOKEN": token, "S3D_ZENOH_ENABLED": "0"}) as url:
        assert httpx.get(f"{url}/v1/maps", timeout=10).status_code == 401
        drv = browser
        drv.get(url + "/")  # the page and its assets need no token
        wait_js(drv, "document.getElementById('status').textContent.includes('API token')", 30, "asks for token")
        assert js(drv, "window.s3dView.map") is None
        drv.find_element("id", "token").send_keys(token)
        drv.find_element("css selector", "#token-form button").click()
        wait_js(drv, "window.s3dView.map && window.s3dView.map.map_id === 'min_energy'", 30, "maps with token")
        assert js(drv, "sessionStorage.getItem('s3d_api_token')") == token
        drv.find_element("css selector", "#planner option[value='obstacle_avoidance']").click()
        drv.find_element("id", "samples").clear()
        drv.find_element("id", "samples").send_keys("400")
        drv.find_element("id", "plan-btn").click()
        wait_js(drv, "document.querySelector('#layer-plans g.plan.baseline polyline.plan-line')", 60, "baseline drawn")
        pid, n_points = plan_polyline(drv, "obstacle_avoidance")
        plan = httpx.get(f"{url}/v1/plans/{pid}", headers={"Authorization": f"Bearer {token}"}, timeout=10).json()
        assert n_points == len(plan["waypoints"]) and plan["request"]["planner"] == "obstacle_avoidance"
        wait_js(drv, "window.s3dView.stream === 'off'", 10, "no live stream without zenoh")
        assert "no zenoh" in js(drv, "document.getElementById('live').textContent")
        # clicks on the map set the start, then the goal, in world metres
        overlay = drv.find_element("id", "overlay")
        w = js(drv, "document.getElementById('overlay').getBoundingClientRect().width")
        ActionChains(drv).move_to_element_with_offset(overlay, -w / 4, 0).click().perform()  # x = 2.5 m, y = 5 m
        ActionChains(drv).move_to_element_with_offset(overlay, w / 4, -w / 4).click().perform()  # x = 7.5, y = 7.5
        got = [float(js(drv, f"document.getElementById('{i}').value")) for i in ("sx", "sy", "gx", "gy")]
        assert got == pytest.approx([2.5, 5.0, 7.5, 7.5], abs=0.15)
        assert js(drv, "document.querySelector('#layer-query circle.q-start').getAttribute('cx')").startswith("2.")
