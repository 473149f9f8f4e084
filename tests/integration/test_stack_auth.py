"""The embedded stack (``python -m s3d_shared.stack``, what ``make serve`` runs) has compose's access control: per-run
random passwords in a private users file (0600 in a 0700 directory, removed at exit), its router runs the shipped
ACL config, and planner and sim log in as themselves. A session without a login, or with a wrong password, is
refused; the planner and the sim still connect (``/health`` zenoh up, the robot's state relayed); the observer login
hears states but its plan never reaches the sim, where the planner's does. ``S3D_STACK_ZENOH_AUTH=0`` opts out."""

from __future__ import annotations

import os
import stat
import sys
import time
from pathlib import Path

import httpx
import pytest
import zenoh

from s3d_shared.stack import SHIPPED_ROUTER_CONFIG, children
from s3d_shared.zenoh_io import ZenohSettings, events_key, open_session, plan_key, state_key
from tests.helpers import Heard, StackProcess, free_port, wait_for


def test_the_stack_router_refuses_sessions_without_a_login_and_the_services_still_connect():
    port, zport = free_port(), free_port()
    router = f"tcp/127.0.0.1:{zport}"
    url = f"http://127.0.0.1:{port}"
    stack = StackProcess({"S3D_PLANNER_PORT": str(port), "S3D_PLANNER_HOST": "127.0.0.1",
                          "S3D_ZENOH_ROUTER_LISTEN": router, "S3D_SIM_POLICY": "stand",
                          "S3D_ZENOH_USER": "", "S3D_ZENOH_PASSWORD": "", "S3D_STACK_ZENOH_AUTH": ""})

    def robot_relayed() -> bool:
        try:
            ok = httpx.get(f"{url}/health", timeout=1.0).json()["zenoh"]["connected"]
            return ok and any(r["robot_id"] == "go1-0" for r in httpx.get(f"{url}/v1/robots").json()["robots"])
        except (httpx.HTTPError, KeyError, ValueError):
            return False

    try:
        assert wait_for(stack.users_file, 20, 0.1), stack.output()
        users = Path(stack.users_file())
        assert stat.S_IMODE(users.stat().st_mode) == 0o600 and stat.S_IMODE(users.parent.stat().st_mode) == 0o700
        lines = users.read_text().splitlines()
        assert sorted(x.split(":")[0] for x in lines) == ["observer", "planner", "sim"]
        assert len({x.split(":", 1)[1] for x in lines}) == 3  # a password of each own
        # the planner logged in and sees the sim's state, which went through the ACL router
        assert wait_for(robot_relayed, 60, 0.2), stack.output()

        for user, password in ((None, None), ("planner", "wrong"), ("intruder", "x")):
            with pytest.raises(zenoh.ZError):
                open_session(ZenohSettings(mode="client", connect=[router], user=user, password=password)).close()

        observer = open_session(ZenohSettings(mode="client", connect=[router], **stack.zenoh_login("observer")))
        planner = open_session(ZenohSettings(mode="client", connect=[router], **stack.zenoh_login("planner")))
        try:
            states, events = Heard(observer, state_key("go1-0")), Heard(observer, events_key("go1-0"))
            assert wait_for(states.payloads, 10, 0.05), "the observer must hear the sim's idle states"
            time.sleep(0.2)
            # not a plan: a sim that gets it answers with an error event, which the observer would hear
            observer.put(plan_key("go1-0"), b'{"execution_id": "from-the-observer"}')
            time.sleep(1.0)
            assert events.payloads() == [], "the ACL must keep the observer's put from the sim"
            planner.put(plan_key("go1-0"), b'{"execution_id": "from-the-planner"}')  # the planner's login may
            assert wait_for(events.payloads, 10, 0.05)
            first = events.payloads()[0]
            assert b"from-the-planner" in first and b'"error"' in first
            for h in (states, events):
                h.sub.undeclare()
        finally:
            observer.close()
            planner.close()
        assert len(stack.pids("planner")) == 1 and len(stack.pids("sim")) == 1  # nobody crashed on the way
    finally:
        code = stack.stop()
    assert code == 0
    assert not users.parent.exists(), "the per-run logins are removed when the stack stops"


def test_the_opt_out_runs_without_logins_and_the_default_runs_the_shipped_acl(tmp_path):
    env = {**os.environ, "S3D_ZENOH_ROUTER_LISTEN": "tcp/127.0.0.1:7999", "S3D_ZENOH_USER": "someone"}
    router, planner, sim = children({**env, "S3D_STACK_ZENOH_AUTH": "0"}, secrets_dir=None)
    assert "--config" not in router.cmd and "S3D_ZENOH_USER" not in planner.env
    router, planner, sim = children(env, secrets_dir=tmp_path)
    assert router.cmd[router.cmd.index("--config") + 1] == str(SHIPPED_ROUTER_CONFIG)
    assert (planner.env["S3D_ZENOH_USER"], sim.env["S3D_ZENOH_USER"]) == ("planner", "sim")
    assert planner.env["S3D_ZENOH_PASSWORD"] != sim.env["S3D_ZENOH_PASSWORD"]
    assert "S3D_ZENOH_PASSWORD" not in router.env and router.cmd[0] == sys.executable
    assert f"{planner.env['S3D_ZENOH_PASSWORD']}" in (tmp_path / "users.txt").read_text()
