"""Integration: several robots at once over real HTTP (uvicorn), real zenoh (127.0.0.1, no multicast) and one real
sim process serving 4 robots (MuJoCo, the committed policy).

1. Four different plans execute on go1-0 … go1-3 at the same time; every event and state a test subscriber sees
   on a robot's keys belongs to that robot and to the execution sent to it, and every record ends with its own
   plan's edges.
2. A robot is busy while it executes: a second execution on it is 409 ``robot_busy`` (problem+json) unless the
   request says ``preempt: true``; then the running one ends ``cancelled`` and the new one runs.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from s3d_shared.messages import RobotEvent, RobotState
from s3d_shared.zenoh_io import ALL_EVENTS, ALL_STATES, ZenohSettings, decode, open_session, robot_id_from_key
from tests.helpers import free_port, peer_env, planner_server, sim_process

ROBOTS = [f"go1-{i}" for i in range(4)]
TERMINAL = ("succeeded", "failed", "error")


@pytest.fixture(scope="module")
def stack():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = peer_env(endpoint)
    # paced at real time, so that "at once" and "busy" mean what they would on a robot
    with planner_server(env) as url, sim_process(endpoint, "default", robots=len(ROBOTS),
                                                 extra_env={"S3D_SIM_REALTIME": "1.0"}) as sim:
        yield url, endpoint, sim


class Watcher:
    """A zenoh peer subscribed to every robot's events and states, keeping (key robot, message) pairs."""

    def __init__(self, endpoint: str) -> None:
        self.session = open_session(ZenohSettings(mode="peer", connect=[endpoint]), wait_s=10.0)
        self.lock = threading.Lock()
        self.events: list[tuple[str, RobotEvent]] = []
        self.states: list[tuple[str, RobotState]] = []
        self.subs = [self.session.declare_subscriber(ALL_EVENTS, lambda s: self._keep(s, RobotEvent, self.events)),
                     self.session.declare_subscriber(ALL_STATES, lambda s: self._keep(s, RobotState, self.states))]

    def _keep(self, sample, model, into) -> None:
        msg = decode(sample, model)
        with self.lock:
            into.append((robot_id_from_key(str(sample.key_expr)), msg))

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()


def plan(c: httpx.Client, y: float, length: float) -> dict:
    body = {"map_id": "flat", "start": {"x": 1.0, "y": y, "heading": 0.0}, "goal": {"x": 1.0 + length, "y": y},
            "samples": 100, "cost_model": "analytical", "seed": int(10 * y)}
    r = c.post("/v1/plans", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def execute(c: httpx.Client, pid: str, robot: str, sim, wait_s: float = 60.0, **kw) -> httpx.Response:
    """POST the execution, retrying robot_unavailable while the sim's liveliness tokens propagate."""
    deadline = time.monotonic() + wait_s
    while True:
        r = c.post(f"/v1/plans/{pid}/executions", json={"robot_id": robot, "policy": "default", **kw})
        if r.status_code != 409 or r.json()["code"] != "robot_unavailable" or time.monotonic() > deadline:
            return r
        assert sim.poll() is None, sim.stdout.read()
        time.sleep(0.3)


def wait_all(c: httpx.Client, eids: list[str], timeout_s: float) -> dict[str, dict]:
    deadline = time.monotonic() + timeout_s
    while True:
        got = {e: c.get(f"/v1/executions/{e}").json() for e in eids}
        if all(g["status"] in TERMINAL for g in got.values()) or time.monotonic() > deadline:
            return got
        time.sleep(0.2)


def test_four_robots_execute_different_plans_at_once(stack):
    url, endpoint, sim = stack
    watcher = Watcher(endpoint)
    try:
        with httpx.Client(base_url=url, timeout=60.0) as c:
            plans = {r: plan(c, 1.0 + 2.0 * i, 1.6 + 0.3 * i) for i, r in enumerate(ROBOTS)}
            eids = {}
            for r in ROBOTS:
                resp = execute(c, plans[r]["plan_id"], r, sim)
                assert resp.status_code == 202, resp.text
                eids[r] = resp.json()["execution_id"]
            got = wait_all(c, list(eids.values()), 120.0)
    finally:
        time.sleep(0.3)
        watcher.close()
    by_eid = {e: r for r, e in eids.items()}
    for r in ROBOTS:
        g = got[eids[r]]
        assert g["robot_id"] == r and g["plan_id"] == plans[r]["plan_id"]
        assert g["status"] == "succeeded", g
        assert len(g["edges"]) == len(plans[r]["waypoints"]) - 1
    with watcher.lock:
        events, states = list(watcher.events), list(watcher.states)
    mine = [(k, e) for k, e in events if e.execution_id in by_eid]
    assert {k for k, _ in mine} == set(ROBOTS)
    for key_robot, ev in mine:  # no event crosses robots: key, payload and the execution sent there agree
        assert ev.robot_id == key_robot == by_eid[ev.execution_id], ev
    for key_robot, st in states:
        assert st.robot_id == key_robot
        if st.execution_id is not None and st.execution_id in by_eid:
            assert by_eid[st.execution_id] == key_robot
    executing = {k for k, st in states if st.status == "executing" and st.execution_id in by_eid}
    assert executing == set(ROBOTS)
    # at once: every robot had started before any had finished
    started = {ev.robot_id: ev.stamp for _, ev in mine if ev.kind == "started"}
    finished = {ev.robot_id: ev.stamp for _, ev in mine if ev.final}
    assert set(started) == set(finished) == set(ROBOTS)
    assert max(started.values()) < min(finished.values())
    # each robot's events came in its own order (seq +1 per event of that robot)
    for r in ROBOTS:
        seqs = [ev.seq for k, ev in events if k == r]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_a_busy_robot_refuses_a_second_execution_unless_preempted(stack):
    url, _, sim = stack
    with httpx.Client(base_url=url, timeout=60.0) as c:
        long = plan(c, 5.0, 7.0)
        first = execute(c, long["plan_id"], "go1-1", sim)
        assert first.status_code == 202, first.text
        eid = first.json()["execution_id"]
        r = execute(c, long["plan_id"], "go1-1", sim)
        assert r.status_code == 409 and r.headers["content-type"].startswith("application/problem+json")
        body = r.json()
        assert body["code"] == "robot_busy" and eid in body["detail"]
        other = execute(c, long["plan_id"], "go1-2", sim)  # another robot is free
        assert other.status_code == 202, other.text
        short = plan(c, 5.0, 1.6)
        second = execute(c, short["plan_id"], "go1-1", sim, preempt=True)
        assert second.status_code == 202, second.text
        got = wait_all(c, [eid, second.json()["execution_id"], other.json()["execution_id"]], 120.0)
    old, new = got[eid], got[second.json()["execution_id"]]
    assert old["status"] == "failed" and old["outcome"] == "cancelled", old
    assert old["message"].startswith("preempted by exec-")
    assert new["status"] == "succeeded" and new["robot_id"] == "go1-1", new


def test_two_requests_at_once_on_one_robot_one_wins(stack):
    url, _, sim = stack
    with httpx.Client(base_url=url, timeout=60.0) as c:
        p = plan(c, 7.0, 1.6)
        first = execute(c, p["plan_id"], "go1-3", sim, preempt=True)
        assert first.status_code == 202, first.text

        def two_at_once() -> list[int]:
            with ThreadPoolExecutor(2) as pool:
                return sorted(pool.map(lambda _: c.post(f"/v1/plans/{p['plan_id']}/executions",
                                                        json={"robot_id": "go1-3"}).status_code, range(2)))

        assert two_at_once() == [409, 409]  # busy: both lose
        wait_all(c, [first.json()["execution_id"]], 60.0)
        assert two_at_once() == [202, 409]  # free: exactly one wins
