"""Zenoh over TLS on a real router, 127.0.0.1, multicast scouting off: ``python -m s3d_shared.certs`` makes a CA and
certificates; ``python -m s3d_shared.router`` runs the shipped ``docker/zenoh/router-tls.json5`` (the ACL of
``router.json5``, a ``tls/`` endpoint) with them. A client that trusts the CA (``S3D_ZENOH_TLS_ROOT_CA``) and logs in
puts and gets across; one without the CA, with another CA, speaking plain tcp to the TLS port, or without a login,
cannot open a session; a certificate for another host name is refused; with mutual TLS, only a client with its own
certificate from the CA gets in. The planner and the sim themselves, configured as compose does, talk over it."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest
import zenoh

from s3d_shared.certs import make_certs
from s3d_shared.zenoh_io import ZenohSettings, alive_key, events_key, open_session, plan_key
from tests.helpers import Heard, free_port, planner_server, sim_process, stop_process, wait_for

ROOT = Path(__file__).resolve().parents[2]
TLS_CONFIG = ROOT / "docker" / "zenoh" / "router-tls.json5"
USERS = {"planner": "planner-secret", "sim": "sim-secret", "observer": "observer-secret"}


@contextmanager
def tls_router(certs: dict[str, Path], users: Path, *extra: str) -> Iterator[str]:
    """The shipped TLS router config in ``python -m s3d_shared.router``, our certificates set over it; yields its
    ``tls/127.0.0.1:port`` endpoint once it accepts a session."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    sets = {"transport/auth/usrpwd/dictionary_file": users, "transport/link/tls/root_ca_certificate": certs["ca"],
            "transport/link/tls/listen_certificate": certs["router"],
            "transport/link/tls/listen_private_key": certs["router_key"]}
    cmd = [sys.executable, "-m", "s3d_shared.router", "--config", str(TLS_CONFIG), "--listen", endpoint]
    for k, v in sets.items():
        cmd += ["--cfg", f'{k}:"{v}"']
    for x in extra:
        cmd += ["--cfg", x]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = proc.stdout.readline()  # printed once the session (and its listener) is open
        assert "zenoh router listening on" in line and endpoint in line, line + proc.stdout.read()
        yield endpoint
    finally:
        stop_process(proc, timeout_s=5)


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> dict[str, dict[str, Path] | Path]:
    d = tmp_path_factory.mktemp("pki")
    users = d / "users.txt"
    users.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    return {"ours": make_certs(d / "ours", hosts=["localhost", "127.0.0.1"], clients=["sim"]),
            "other": make_certs(d / "other", hosts=["localhost", "127.0.0.1"], clients=[]),
            "wrong_name": make_certs(d / "wrong_name", hosts=["zenoh"], clients=[]),
            "users": users}


@pytest.fixture(scope="module")
def router(pki) -> Iterator[str]:
    with tls_router(pki["ours"], pki["users"]) as endpoint:
        yield endpoint


def _client(endpoint: str, user: str | None, ca: Path | None, **kw) -> zenoh.Session:
    return open_session(ZenohSettings(mode="client", connect=[endpoint], user=user,
                                      password=USERS.get(user or ""), tls_root_ca=str(ca) if ca else None, **kw))


def test_make_certs_files_modes_and_names(pki, tmp_path):
    c = pki["ours"]
    for name in ("ca_key", "router_key", "sim_key"):
        assert stat.S_IMODE(os.stat(c[name]).st_mode) == 0o600, name
    assert stat.S_IMODE(os.stat(c["ca"]).st_mode) == 0o644
    text = subprocess.run(["openssl", "x509", "-in", str(c["router"]), "-noout", "-text"], capture_output=True,
                          text=True, check=True).stdout
    assert "DNS:localhost" in text and "IP Address:127.0.0.1" in text and "TLS Web Server Authentication" in text
    ok = subprocess.run(["openssl", "verify", "-CAfile", str(c["ca"]), str(c["router"]), str(c["sim"])],
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    bad = subprocess.run(["openssl", "verify", "-CAfile", str(pki["other"]["ca"]), str(c["router"])],
                         capture_output=True, text=True)
    assert bad.returncode != 0
    first = make_certs(tmp_path, hosts=["localhost"], clients=[])
    ca, router = first["ca"].read_bytes(), first["router"].read_bytes()
    again = make_certs(tmp_path, hosts=["localhost"], clients=[])  # a rerun keeps the CA clients already trust
    assert again["ca"].read_bytes() == ca and again["router"].read_bytes() == router
    forced = make_certs(tmp_path, hosts=["localhost"], clients=[], force=True)
    assert forced["ca"].read_bytes() != ca and forced["router"].read_bytes() != router


def test_the_tls_config_has_the_same_access_control_as_the_plain_one():
    plain = zenoh.Config.from_file(str(ROOT / "docker" / "zenoh" / "router.json5"))
    tls = zenoh.Config.from_file(str(TLS_CONFIG))
    acl = json.loads(tls.get_json("access_control"))
    assert acl == json.loads(plain.get_json("access_control")) and acl["enabled"] and acl["rules"]
    assert tls.get_json("transport/auth/usrpwd") == plain.get_json("transport/auth/usrpwd")
    endpoints = json.loads(tls.get_json("listen/endpoints"))
    assert endpoints and all(e.startswith("tls/") for e in endpoints)
    assert json.loads(tls.get_json("transport/link/tls"))["listen_certificate"]


def test_with_the_ca_and_a_login_puts_and_gets_cross_the_tls_router(router, pki, monkeypatch):
    ca = pki["ours"]["ca"]
    monkeypatch.setenv("S3D_ZENOH_TLS_ROOT_CA", str(ca))  # the way the services are configured
    monkeypatch.setenv("S3D_ZENOH_USER", "planner")
    monkeypatch.setenv("S3D_ZENOH_PASSWORD", USERS["planner"])
    planner = open_session(ZenohSettings(mode="client", connect=[router]))
    sim = _client(router, "sim", ca)
    try:
        plans, events = Heard(sim, plan_key("go1-0")), Heard(planner, events_key("go1-0"))
        token = sim.liveliness().declare_token(alive_key("go1-0"))
        deadline = time.monotonic() + 10
        while not any(r.ok for r in planner.liveliness().get(alive_key("go1-0"), timeout=1.0)):
            assert time.monotonic() < deadline, "the sim's liveliness token never reached the planner over TLS"
        time.sleep(0.2)
        planner.put(plan_key("go1-0"), b"plan over tls")
        sim.put(events_key("go1-0"), b"event over tls")
        assert wait_for(lambda: plans.payloads() and events.payloads(), 15), (plans.payloads(), events.payloads())
        assert (plans.payloads(), events.payloads()) == ([b"plan over tls"], [b"event over tls"])
        token.undeclare()
        for h in (plans, events):
            h.sub.undeclare()
    finally:
        planner.close()
        sim.close()


def test_without_our_ca_or_over_plain_tcp_or_without_a_login_no_session(router, pki):
    ours, other = pki["ours"]["ca"], pki["other"]["ca"]
    plain = router.replace("tls/", "tcp/")
    for endpoint, user, ca in ((router, "planner", None),     # no CA: the router's certificate is not trusted
                               (router, "planner", other),    # a CA that did not sign it
                               (plain, "planner", ours),      # plain tcp to the TLS port
                               (router, None, ours),          # TLS fine, but no login
                               (router, "intruder", ours)):
        with pytest.raises(zenoh.ZError):
            _client(endpoint, user, ca).close()
    _client(router, "observer", ours).close()  # and the port is up: the right client still gets in


def test_a_certificate_for_another_host_name_is_refused(pki):
    with tls_router(pki["wrong_name"], pki["users"]) as endpoint:  # certificate for "zenoh", reached as 127.0.0.1
        with pytest.raises(zenoh.ZError):
            _client(endpoint, "planner", pki["wrong_name"]["ca"]).close()


def test_mutual_tls_needs_a_client_certificate_from_the_ca(pki):
    ours = pki["ours"]
    with tls_router(ours, pki["users"], "transport/link/tls/enable_mtls:true") as endpoint:
        with pytest.raises(zenoh.ZError):  # the CA alone is not enough
            _client(endpoint, "sim", ours["ca"]).close()
        with pytest.raises(zenoh.ZError):  # the router's own (server-only) certificate is no client certificate
            _client(endpoint, "sim", ours["ca"], tls_cert=str(ours["router"]), tls_key=str(ours["router_key"])).close()
        s = _client(endpoint, "sim", ours["ca"], tls_cert=str(ours["sim"]), tls_key=str(ours["sim_key"]))
        try:
            token = s.liveliness().declare_token(alive_key("go1-0"))
            assert any(r.ok for r in s.liveliness().get(alive_key("go1-0"), timeout=1.0))
            token.undeclare()
        finally:
            s.close()


def test_the_planner_and_the_sim_run_over_tls_as_compose_configures_them(router, pki):
    """The services themselves, configured through the environment as in compose (client, ``tls/`` endpoint, the CA,
    their own login): the sim's state reaches the planner through the TLS router, and the sim container's health
    check sees the robot over TLS."""
    common = {"S3D_ZENOH_MODE": "client", "S3D_ZENOH_CONNECT": router, "S3D_ZENOH_LISTEN": "",
              "S3D_ZENOH_MULTICAST": "0", "S3D_ZENOH_TLS_ROOT_CA": str(pki["ours"]["ca"])}
    sim_env = {**common, "S3D_ZENOH_USER": "sim", "S3D_ZENOH_PASSWORD": USERS["sim"]}
    planner_env = {**common, "S3D_ZENOH_USER": "planner", "S3D_ZENOH_PASSWORD": USERS["planner"],
                   "S3D_DATA_DIR": "off", "S3D_API_TOKEN": ""}
    with sim_process(router, "stand", extra_env=sim_env) as sim, planner_server(planner_env) as url:
        def relayed() -> bool:
            assert sim.poll() is None, sim.stdout.read() if sim.stdout else ""
            robots = httpx.get(f"{url}/v1/robots", timeout=2.0).json()["robots"]
            return any(r["robot_id"] == "go1-0" for r in robots)

        assert httpx.get(f"{url}/health", timeout=2.0).json()["zenoh"]["connected"]
        assert wait_for(relayed, 30, 0.1), "the sim's state never reached the planner over TLS"
        check = subprocess.run([sys.executable, str(ROOT / "docker" / "healthcheck_sim.py"), "--min-robots", "1",
                                "--timeout", "1"],
                               env={**os.environ, **sim_env}, capture_output=True, text=True, timeout=60)
        assert check.returncode == 0 and "go1-0" in check.stdout, check.stdout + check.stderr
        no_ca = {**sim_env, "S3D_ZENOH_TLS_ROOT_CA": ""}
        check = subprocess.run([sys.executable, str(ROOT / "docker" / "healthcheck_sim.py"), "--min-robots", "1",
                                "--timeout", "1"],
                               env={**os.environ, **no_ca}, capture_output=True, text=True, timeout=60)
        assert check.returncode == 2 and "cannot join zenoh" in check.stderr, check.stdout + check.stderr
