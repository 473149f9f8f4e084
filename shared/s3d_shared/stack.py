"""The embedded stack (``make serve``): our zenoh router, the planner and the sim as local processes.

Each runs as its own process (``python -m ...``), the services in zenoh client mode connected to the router.
Settings pass through the environment (``S3D_*``); Ctrl-C or SIGTERM stops all three. No service is imported.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from s3d_shared.router import DEFAULT_LISTEN


def main() -> int:
    listen = os.environ.get("S3D_ZENOH_ROUTER_LISTEN", DEFAULT_LISTEN)
    env = {**os.environ, "S3D_ZENOH_MODE": "client", "S3D_ZENOH_CONNECT": listen}
    env.pop("S3D_ZENOH_LISTEN", None)
    robots = os.environ.get("S3D_SIM_ROBOTS", "1")
    cmds = [
        [sys.executable, "-m", "s3d_shared.router", "--listen", listen],
        [sys.executable, "-m", "s3d_planner", "serve"],
        [sys.executable, "-m", "s3d_sim", "serve", "--robots", robots],
    ]
    procs: list[subprocess.Popen] = []
    stopping = False

    def stop(*_: object) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        procs.append(subprocess.Popen(cmds[0], env=env))
        time.sleep(1.0)  # let the router bind before the clients connect
        for c in cmds[1:]:
            procs.append(subprocess.Popen(c, env=env))
        port = os.environ.get("S3D_PLANNER_PORT", "8080")
        print(f"s3d stack: router {listen}, planner http://127.0.0.1:{port}, sim ({robots} robot(s)); Ctrl-C stops",
              flush=True)
        while not stopping:
            for p in procs:
                if p.poll() is not None:
                    print(f"s3d stack: {' '.join(p.args[1:4])} exited with {p.returncode}; stopping", flush=True)
                    stopping = True
            time.sleep(0.5)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
