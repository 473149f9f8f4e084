"""The shipped router access control (``docker/zenoh/router.json5``) on a real zenoh router, 127.0.0.1: a client
without credentials, or with a wrong password, cannot connect, so cannot publish a plan; the planner's login puts
plans the sim hears; the sim's and an observer's puts on the plan key, and the planner's on the events key, never
reach anyone; the sim's events and liveliness reach the planner. Sessions log in through ``S3D_ZENOH_USER`` /
``S3D_ZENOH_PASSWORD`` (``ZenohSettings``) as the services do."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import zenoh

from s3d_shared.zenoh_io import ZenohSettings, alive_key, events_key, open_session, plan_key
from tests.helpers import Heard, free_port, wait_for

ROUTER_CONFIG = Path(__file__).resolve().parents[2] / "docker" / "zenoh" / "router.json5"
USERS = {"planner": "planner-secret", "sim": "sim-secret", "observer": "observer-secret"}


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    users = tmp_path_factory.mktemp("zenoh") / "users.txt"
    users.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = ZenohSettings(mode="router", listen=[endpoint], config_file=str(ROUTER_CONFIG)).config()
    cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users)))
    session = zenoh.open(cfg)
    yield endpoint
    session.close()


def _login(endpoint: str, user: str | None, password: str | None = None, monkeypatch=None) -> zenoh.Session:
    if monkeypatch is not None:  # the way the services are configured
        monkeypatch.setenv("S3D_ZENOH_USER", user or "")
        monkeypatch.setenv("S3D_ZENOH_PASSWORD", password or "")
        return open_session(ZenohSettings(mode="client", connect=[endpoint]))
    return open_session(ZenohSettings(mode="client", connect=[endpoint], user=user, password=password))


def test_no_credentials_no_session(router):
    for user, password in ((None, None), ("planner", "wrong"), ("intruder", "x")):
        with pytest.raises(zenoh.ZError):
            _login(router, user, password)


def test_only_the_planner_puts_plans_and_only_the_sim_puts_events(router, monkeypatch):
    planner = _login(router, "planner", USERS["planner"], monkeypatch)
    sim = _login(router, "sim", USERS["sim"])
    observer = _login(router, "observer", USERS["observer"])
    sessions = [planner, sim, observer]
    try:
        plans_at_sim = Heard(sim, plan_key("go1-0"))
        plans_at_observer = Heard(observer, plan_key("go1-0"))
        events_at_planner = Heard(planner, events_key("go1-0"))
        events_at_observer = Heard(observer, events_key("go1-0"))
        token = sim.liveliness().declare_token(alive_key("go1-0"))
        assert wait_for(lambda: any(r.ok for r in planner.liveliness().get(alive_key("go1-0"), timeout=1.0)), 10)
        time.sleep(0.3)
        planner.put(plan_key("go1-0"), b"plan from the planner")
        observer.put(plan_key("go1-0"), b"plan from the observer")
        planner.put(events_key("go1-0"), b"event from the planner")
        observer.put(events_key("go1-0"), b"event from the observer")
        sim.put(events_key("go1-0"), b"event from the sim")
        assert wait_for(lambda: plans_at_sim.payloads() and events_at_planner.payloads()
                        and events_at_observer.payloads(), 10)
        time.sleep(0.5)  # anything denied would have arrived by now
        # a session hears its own puts locally; across the router only what the policy allows arrives
        assert plans_at_sim.payloads() == [b"plan from the planner"]
        assert plans_at_observer.payloads() == [b"plan from the observer"]
        assert set(events_at_planner.payloads()) == {b"event from the planner", b"event from the sim"}
        assert set(events_at_observer.payloads()) == {b"event from the observer", b"event from the sim"}
        token.undeclare()
    finally:
        for s in sessions:
            s.close()
