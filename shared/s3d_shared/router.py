"""A zenoh router of our own for the embedded stack: ``python -m s3d_shared.router [--listen tcp/127.0.0.1:7447]
[--config FILE] [--cfg KEY:VALUE ...]``.

Runs a zenoh session in router mode (multicast scouting off) until SIGINT/SIGTERM. ``--config FILE`` (default
``$S3D_ZENOH_ROUTER_CONFIG``) starts it from a zenoh config, e.g. ``docker/zenoh/router.json5`` (user/password
login and the access control that lets only the planner put plans and only the sim put events and states) or
``docker/zenoh/router-tls.json5`` (the same over TLS). ``--cfg KEY:VALUE`` sets one config key over the file, as
``zenohd --cfg`` does: KEY a ``/``-separated path, VALUE JSON5, e.g.
``--cfg 'transport/auth/usrpwd/dictionary_file:"/tmp/users.txt"'``. Listen endpoints: ``--listen``, else the
config file's ``listen.endpoints`` when it sets them, else ``tcp/127.0.0.1:7447`` (never zenoh's own default, every
interface).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import threading

import zenoh

from s3d_shared.zenoh_io import ZenohSettings

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def parse_cfg(item: str) -> tuple[str, str]:
    """``KEY:VALUE`` → (KEY, VALUE); the key is everything before the first ``:``."""
    key, sep, value = item.partition(":")
    if not sep or not key.strip() or not value.strip():
        raise argparse.ArgumentTypeError(f"--cfg wants KEY:VALUE (VALUE in JSON5), got {item!r}")
    return key.strip().strip("/"), value


def router_config(listen: str | None, config_file: str | None, overrides: list[tuple[str, str]]) -> zenoh.Config:
    """The router's ``zenoh.Config``: the file, ``--listen`` (or the file's endpoints, or ``DEFAULT_LISTEN``) and the
    ``--cfg`` overrides."""
    endpoints = [e.strip() for e in (listen or "").split(",") if e.strip()]
    if not endpoints and not (config_file and isinstance(json.loads(zenoh.Config.from_file(config_file).get_json(
            "listen/endpoints")), list)):  # a file without endpoints leaves zenoh's default: every interface
        endpoints = [DEFAULT_LISTEN]
    cfg = ZenohSettings(mode="router", listen=endpoints, config_file=config_file, user=None, password=None,
                        tls_root_ca=None, tls_cert=None, tls_key=None).config()
    for key, value in overrides:
        cfg.insert_json5(key, value)
    return cfg


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="s3d_shared.router", description=__doc__.splitlines()[0])
    ap.add_argument("--listen", default=None, help=f"comma-separated zenoh endpoints (default {DEFAULT_LISTEN})")
    ap.add_argument("--config", default=os.environ.get("S3D_ZENOH_ROUTER_CONFIG") or None,
                    help="a zenoh JSON5 config (authentication, access control, TLS)")
    ap.add_argument("--cfg", action="append", type=parse_cfg, default=[], metavar="KEY:VALUE",
                    help="set a config key over the file (VALUE in JSON5); repeatable")
    args = ap.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    cfg = router_config(args.listen, args.config, args.cfg)
    session = zenoh.open(cfg)
    print(f"zenoh router listening on {cfg.get_json('listen/endpoints')}", flush=True)
    try:
        stop.wait()
    finally:
        session.close()


if __name__ == "__main__":
    main()
