"""A zenoh router of our own for the embedded stack: ``python -m s3d_shared.router [--listen tcp/127.0.0.1:7447]``.

Runs a zenoh session in router mode (multicast scouting off) until SIGINT/SIGTERM. ``--config FILE`` (default
``$S3D_ZENOH_ROUTER_CONFIG``) starts it from a zenoh config, e.g. ``docker/zenoh/router.json5`` (user/password
login and the access control that lets only the planner put plans and only the sim put events and states).
"""

from __future__ import annotations

import argparse
import os
import signal
import threading

from s3d_shared.zenoh_io import ZenohSettings, open_session

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="s3d_shared.router", description=__doc__)
    ap.add_argument("--listen", default=DEFAULT_LISTEN, help="comma-separated zenoh endpoints")
    ap.add_argument("--config", default=os.environ.get("S3D_ZENOH_ROUTER_CONFIG") or None,
                    help="a zenoh JSON5 config (authentication, access control, TLS)")
    args = ap.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session(ZenohSettings(mode="router", listen=[e for e in args.listen.split(",") if e],
                                         config_file=args.config, user=None, password=None))
    print(f"zenoh router listening on {args.listen}", flush=True)
    try:
        stop.wait()
    finally:
        session.close()


if __name__ == "__main__":
    main()
