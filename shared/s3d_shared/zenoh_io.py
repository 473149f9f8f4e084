"""Zenoh keys and session configuration shared by the sim and the planner (docs/architecture.md §3.4).

Keys: ``plan_key(id)``, ``state_key(id)``, ``events_key(id)``, ``alive_key(id)`` → ``s3d/robots/{id}/plan|state|
events|alive``; ``robot_id_from_key(key)`` inverts them; ``ALL_EVENTS`` / ``ALL_STATES`` / ``ALL_ALIVE`` are the
wildcards over every robot.

Session: ``ZenohSettings`` (mode, connect, listen, multicast scouting — OFF by default) read from the environment
by ``ZenohSettings.from_env()``: ``S3D_ZENOH_MODE`` (peer | client | router, default peer),
``S3D_ZENOH_CONNECT`` and ``S3D_ZENOH_LISTEN`` (comma-separated endpoints such as ``tcp/127.0.0.1:7447``),
``S3D_ZENOH_MULTICAST`` (1 to enable multicast scouting); access: ``S3D_ZENOH_CONFIG`` (a zenoh config file:
authentication, ACL, TLS), ``S3D_ZENOH_USER`` / ``S3D_ZENOH_PASSWORD``; TLS (``tls/host:port`` endpoints):
``S3D_ZENOH_TLS_ROOT_CA`` (the CA that signed the router's certificate, ``s3d_shared.certs``) and, for a router with
mutual TLS, ``S3D_ZENOH_TLS_CERT`` / ``S3D_ZENOH_TLS_KEY`` (this session's certificate). ``open_session(settings)``
opens a session. A peer given no listen endpoints listens on 127.0.0.1 only (``LOOPBACK_PEER_LISTEN``), never on every
interface.
Embedded default: one process listens (``S3D_ZENOH_LISTEN=tcp/127.0.0.1:7447``) and the others connect to it, or
all connect to a router of our own; in compose the services run in client mode against the ``eclipse/zenoh`` router.

Payloads: ``put_json(publisher_or_session, model, key=None)`` publishes a pydantic message as JSON with
``Encoding.APPLICATION_JSON``; ``decode(sample, Model)`` parses one.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import time
from dataclasses import dataclass, field
from typing import Any, TypeVar

import zenoh
from pydantic import BaseModel

PREFIX = "s3d/robots"
ALL_EVENTS = f"{PREFIX}/*/events"
ALL_STATES = f"{PREFIX}/*/state"
ALL_ALIVE = f"{PREFIX}/*/alive"

M = TypeVar("M", bound=BaseModel)
#: Where a peer with no ``listen`` endpoints listens: loopback only, any free port (zenoh's default is every
#: interface, which would let anyone on the network reach the robots).
LOOPBACK_PEER_LISTEN = "tcp/127.0.0.1:0"


def plan_key(robot_id: str) -> str:
    """``s3d/robots/{robot_id}/plan`` (PlanMessage in)."""
    return f"{PREFIX}/{robot_id}/plan"


def state_key(robot_id: str) -> str:
    """``s3d/robots/{robot_id}/state`` (RobotState out, 50 Hz of sim time)."""
    return f"{PREFIX}/{robot_id}/state"


def events_key(robot_id: str) -> str:
    """``s3d/robots/{robot_id}/events`` (RobotEvent out)."""
    return f"{PREFIX}/{robot_id}/events"


def alive_key(robot_id: str) -> str:
    """``s3d/robots/{robot_id}/alive`` (liveliness token while the robot's sim runs)."""
    return f"{PREFIX}/{robot_id}/alive"


def robot_id_from_key(key: str) -> str:
    """The ``{robot_id}`` part of any of the keys above."""
    parts = str(key).split("/")
    if len(parts) < 4 or "/".join(parts[:2]) != PREFIX:
        raise ValueError(f"not an s3d robot key: {key}")
    return parts[2]


def _split(v: str | None) -> list[str]:
    return [s.strip() for s in (v or "").split(",") if s.strip()]


def _env(name: str) -> str | None:
    return os.environ.get(name) or None


@dataclass
class ZenohSettings:
    """How to join zenoh. ``mode``: peer | client | router; endpoints like ``tcp/127.0.0.1:7447``.

    Access (opt-in, read from the process environment): ``config_file`` (``S3D_ZENOH_CONFIG``) is a zenoh JSON5
    config the session starts from — authentication, access control, TLS — with mode, endpoints and scouting
    set over it from these settings; ``user`` / ``password`` (``S3D_ZENOH_USER``, ``S3D_ZENOH_PASSWORD``) log the
    session in to a router that requires user/password authentication (``docker/zenoh/router.json5``);
    ``tls_root_ca`` (``S3D_ZENOH_TLS_ROOT_CA``) is the CA file a ``tls/`` endpoint's certificate must chain to
    (without it zenoh trusts only the public web roots, so our router is refused), ``tls_cert`` / ``tls_key``
    (``S3D_ZENOH_TLS_CERT``, ``S3D_ZENOH_TLS_KEY``) this session's own certificate for mutual TLS
    (``docker/zenoh/router-tls.json5`` with ``enable_mtls``)."""

    mode: str = "peer"
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    multicast_scouting: bool = False
    config_file: str | None = field(default_factory=lambda: _env("S3D_ZENOH_CONFIG"))
    user: str | None = field(default_factory=lambda: _env("S3D_ZENOH_USER"))
    password: str | None = field(default_factory=lambda: _env("S3D_ZENOH_PASSWORD"), repr=False)
    tls_root_ca: str | None = field(default_factory=lambda: _env("S3D_ZENOH_TLS_ROOT_CA"))
    tls_cert: str | None = field(default_factory=lambda: _env("S3D_ZENOH_TLS_CERT"))
    tls_key: str | None = field(default_factory=lambda: _env("S3D_ZENOH_TLS_KEY"))

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None) -> ZenohSettings:
        """Read ``S3D_ZENOH_MODE``, ``S3D_ZENOH_CONNECT``, ``S3D_ZENOH_LISTEN``, ``S3D_ZENOH_MULTICAST``."""
        e = os.environ if env is None else env
        return cls(
            mode=e.get("S3D_ZENOH_MODE", "peer") or "peer",
            connect=_split(e.get("S3D_ZENOH_CONNECT")),
            listen=_split(e.get("S3D_ZENOH_LISTEN")),
            multicast_scouting=e.get("S3D_ZENOH_MULTICAST", "0").lower() in ("1", "true", "yes"),
        )

    def config(self) -> zenoh.Config:
        """A ``zenoh.Config`` with these settings."""
        import json

        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"zenoh mode must be peer, client or router, got {self.mode!r}")
        c = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        if self.user:
            c.insert_json5("transport/auth/usrpwd/user", json.dumps(self.user))
            c.insert_json5("transport/auth/usrpwd/password", json.dumps(self.password or ""))
        if self.tls_root_ca:  # the CA that signed the router's certificate (tls/ endpoints)
            c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(self.tls_root_ca))
        if bool(self.tls_cert) != bool(self.tls_key):
            raise ValueError("S3D_ZENOH_TLS_CERT and S3D_ZENOH_TLS_KEY go together (mutual TLS)")
        if self.tls_cert:  # this session's own certificate, for a router with mutual TLS (sent only with mtls on)
            c.insert_json5("transport/link/tls/enable_mtls", "true")
            c.insert_json5("transport/link/tls/connect_certificate", json.dumps(self.tls_cert))
            c.insert_json5("transport/link/tls/connect_private_key", json.dumps(self.tls_key))
        if self.connect:
            c.insert_json5("connect/endpoints", json.dumps(self.connect))
        if self.listen:
            c.insert_json5("listen/endpoints", json.dumps(self.listen))
        elif self.mode == "peer":  # zenoh's own peer default listens on every interface
            c.insert_json5("listen/endpoints", json.dumps([LOOPBACK_PEER_LISTEN]))
        c.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        return c


def open_session(settings: ZenohSettings | None = None, wait_s: float = 0.0) -> zenoh.Session:
    """Open a zenoh session (settings from the environment when None). ``wait_s`` > 0: keep retrying every 0.5 s
    for that long while the endpoints to connect to are not up yet (e.g. a router starting in parallel); then the
    last ``zenoh.ZError`` is raised."""
    cfg_settings = settings or ZenohSettings.from_env()
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return zenoh.open(cfg_settings.config())
        except zenoh.ZError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.5)


def event_tag(event_key: str, payload: bytes) -> bytes:
    """The signature of an event ``payload`` under a plan's ``event_key``: HMAC-SHA256, hex, as bytes (what the
    sim puts in the sample's attachment and the planner checks)."""
    return hmac.new(event_key.encode(), payload, hashlib.sha256).hexdigest().encode()


def put_json(target: Any, msg: BaseModel, key: str | None = None, sign_with: str | None = None) -> None:
    """Publish ``msg`` as JSON (wire field names) with ``Encoding.APPLICATION_JSON`` on a ``zenoh.Publisher``,
    or on ``key`` through a ``zenoh.Session`` (congestion control BLOCK: a message is delayed, never dropped, when the
    link is congested). ``sign_with``: an ``event_key``; the payload's ``event_tag`` goes
    in the attachment."""
    payload = msg.model_dump_json(by_alias=True).encode()
    extra = {"attachment": event_tag(sign_with, payload)} if sign_with else {}
    if key is None:
        target.put(payload, encoding=zenoh.Encoding.APPLICATION_JSON, **extra)
    else:  # a plan: never dropped when the link is congested (zenoh's put default, DROP, lost plans behind a big map)
        target.put(key, payload, encoding=zenoh.Encoding.APPLICATION_JSON,
                   congestion_control=zenoh.CongestionControl.BLOCK, **extra)


def decode(sample: zenoh.Sample, model: type[M]) -> M:
    """Parse a sample's JSON payload into ``model`` (raises ``pydantic.ValidationError`` / ``ValueError``)."""
    return model.model_validate_json(sample.payload.to_bytes())
