"""The planner relays the robots' zenoh state and event streams (``GET /v1/robots``, ``GET /v1/robots/stream``):
a real uvicorn, real zenoh (a peer in this process publishes as a robot would). Forged and non-finite states are
dropped, a burst of states is thinned to the latest, and events are relayed; SIGTERM ends a planner with a
stream open."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import httpx
import pytest

from s3d_shared.messages import RobotEvent, RobotState
from s3d_shared.zenoh_io import ZenohSettings, events_key, open_session, put_json, state_key
from tests.helpers import free_port, peer_env, planner_server, stop_process, wait_for


@pytest.fixture(scope="module")
def relay_stack():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = peer_env(endpoint)
    with planner_server(env) as url:
        session = open_session(ZenohSettings(mode="peer", connect=[endpoint]), wait_s=10)
        try:
            yield url, session
        finally:
            session.close()


def state(robot: str, seq: int, x: float, **kw) -> RobotState:
    return RobotState(robot_id=robot, seq=seq, sim_time_s=0.02 * seq, x=x, y=2.0, z=0.3, roll=0.0, pitch=0.0,
                      yaw=0.5, quat_wxyz=[1, 0, 0, 0], twist_linear=[0, 0, 0], twist_angular=[0, 0, 0],
                      joint_q=[0.0] * 12, joint_dq=[0.0] * 12, joint_tau=[0.0] * 12, **kw)


class Reader:
    """Reads the SSE stream in a thread; ``messages`` holds (event, data) pairs."""

    def __init__(self, url: str) -> None:
        self.messages: list[tuple[str, dict]] = []
        self.client = httpx.Client(timeout=httpx.Timeout(10.0, read=60.0))
        threading.Thread(target=self._run, args=(url,), daemon=True).start()

    def _run(self, url: str) -> None:
        try:
            with self.client.stream("GET", url + "/v1/robots/stream") as r:
                assert r.headers["content-type"].startswith("text/event-stream")
                event = ""
                for line in r.iter_lines():
                    if line.startswith("event:"):
                        event = line[6:].strip()
                    elif line.startswith("data:"):
                        self.messages.append((event, json.loads(line[5:])))
        except httpx.HTTPError:
            pass

    def of(self, kind: str) -> list[dict]:
        return [d for e, d in list(self.messages) if e == kind]

    def close(self) -> None:
        self.client.close()


def test_states_and_events_are_relayed(relay_stack):
    url, session = relay_stack
    reader = Reader(url)
    try:
        assert wait_for(lambda: reader.of("hello"), 10), reader.messages
        # the planner's subscriber is declared by the first stream: publish until it sees one state
        assert wait_for(lambda: (put_json(session, state("r-1", 0, 1.0), state_key("r-1")),
                                 reader.of("state"))[1], 10, 0.1)
        put_json(session, state("r-1", 1, 1.5), state_key("r-2"))  # forged: r-1's state on r-2's key
        put_json(session, state("r-3", 1, float("nan")), state_key("r-3"))  # non-finite
        for seq in range(2, 202):  # a burst, faster than the relay's 20 Hz per robot
            put_json(session, state("r-1", seq, 1.0 + 0.01 * seq, execution_id="exec-x", status="executing"),
                     state_key("r-1"))
        ev = RobotEvent(robot_id="r-1", execution_id="exec-x", kind="waypoint_reached", waypoint=1, time_s=1.0,
                        summary={"big": "x" * 5000})
        put_json(session, ev, events_key("r-1"))
        assert wait_for(lambda: any(s["seq"] == 201 for s in reader.of("state")), 10), reader.of("state")[-3:]
        states = reader.of("state")
        assert {s["robot_id"] for s in states} == {"r-1"}  # the forged and the NaN state never reach a client
        assert len(states) < 100  # thinned: the client gets the latest pose, not every one
        last = states[-1]
        assert last["x"] == pytest.approx(3.01) and last["execution_id"] == "exec-x" and "joint_q" not in last
        # an unsigned event of an execution this planner never sent is not relayed (signed ones are:
        # test_served_execution.py::test_the_live_view_relays_only_signed_events)
        assert reader.of("event") == []
        robots = httpx.get(url + "/v1/robots", timeout=10).json()["robots"]
        assert [r["robot_id"] for r in robots] == ["r-1"] and robots[0]["seq"] == 201
        # a second client starts from the latest poses
        second = Reader(url)
        try:
            assert wait_for(lambda: second.of("hello"), 10)
            assert [r["seq"] for r in second.of("hello")[0]["robots"]] == [201]
        finally:
            second.close()
    finally:
        reader.close()


def test_sigterm_ends_a_planner_with_an_open_stream():
    """A stream never ends by itself; the planner's uvicorn cancels it after its graceful 5 s and exits."""
    port, endpoint = free_port(), f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "S3D_PLANNER_HOST": "127.0.0.1", "S3D_PLANNER_PORT": str(port), "S3D_ZENOH_MODE": "peer",
           "S3D_ZENOH_LISTEN": endpoint, "S3D_ZENOH_CONNECT": "", "S3D_ZENOH_MULTICAST": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "s3d_planner", "serve"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    reader = None
    try:
        def up() -> bool:
            try:
                return httpx.get(url + "/health", timeout=1.0).status_code == 200
            except httpx.HTTPError:
                return False

        assert wait_for(up, 60, 0.2)
        reader = Reader(url)
        assert wait_for(lambda: reader.of("hello"), 10)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=15) in (0, -signal.SIGTERM)  # uvicorn re-raises the signal it handled
        assert time.monotonic() - t0 < 9, "the open stream held the planner past its 5 s of grace"
    finally:
        if reader is not None:
            reader.close()
        stop_process(proc, timeout_s=5)
