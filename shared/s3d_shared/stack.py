"""The embedded stack (``make serve``): our zenoh router, the planner and the sim as supervised local processes.

Each runs as its own process (``python -m ...``), the services in zenoh client mode connected to the router on
127.0.0.1. Settings pass through the environment (``S3D_*``). A process that exits is logged and restarted with
exponential backoff (1 s, doubling to ``MAX_BACKOFF_S``; a run longer than ``STABLE_S`` resets it) while the
others keep serving. Ctrl-C or SIGTERM stops all of them. No service is imported.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

from s3d_shared.router import DEFAULT_LISTEN

MAX_BACKOFF_S = 30.0
STABLE_S = 60.0


def _log(msg: str) -> None:
    print(f"s3d stack: {msg}", flush=True)


@dataclass
class Child:
    """One supervised process: its command, the live ``Popen`` and its restart bookkeeping."""

    name: str
    cmd: list[str]
    env: dict[str, str]
    proc: subprocess.Popen | None = None
    started_at: float = 0.0
    restarts: int = 0
    backoff_s: float = 1.0
    restart_at: float | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen(self.cmd, env=self.env)
        self.started_at = time.monotonic()
        self.restart_at = None
        _log(f"started {self.name} (pid {self.proc.pid})")

    def poll(self, now: float) -> None:
        """Notice an exit and schedule the restart; start it when its backoff is over."""
        if self.proc is not None and self.proc.poll() is not None and self.restart_at is None:
            code = self.proc.returncode
            if now - self.started_at >= STABLE_S:
                self.backoff_s = 1.0
            self.restart_at = now + self.backoff_s
            _log(f"{self.name} (pid {self.proc.pid}) exited with {code}; restarting in {self.backoff_s:.0f} s")
            self.backoff_s = min(2.0 * self.backoff_s, MAX_BACKOFF_S)
        if self.restart_at is not None and now >= self.restart_at:
            self.restarts += 1
            self.start()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()

    def wait(self) -> None:
        if self.proc is None:
            return
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def children(env_in: dict[str, str] | None = None) -> list[Child]:
    """The router, planner and sim, in start order, with the environment that wires them to the router."""
    e = dict(os.environ if env_in is None else env_in)
    listen = e.get("S3D_ZENOH_ROUTER_LISTEN", DEFAULT_LISTEN)
    env = {**e, "S3D_ZENOH_MODE": "client", "S3D_ZENOH_CONNECT": listen}
    env.pop("S3D_ZENOH_LISTEN", None)
    robots = e.get("S3D_SIM_ROBOTS", "1")
    py = sys.executable
    return [
        Child("router", [py, "-m", "s3d_shared.router", "--listen", listen], env),
        Child("planner", [py, "-m", "s3d_planner", "serve"], env),
        Child("sim", [py, "-m", "s3d_sim", "serve", "--robots", robots], env),
    ]


def main() -> int:
    kids = children()
    stopping = False

    def stop(*_: object) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        kids[0].start()
        time.sleep(1.0)  # let the router bind before the clients connect (they also retry)
        for c in kids[1:]:
            c.start()
        port = os.environ.get("S3D_PLANNER_PORT", "8080")
        _log(f"router {kids[0].cmd[-1]}, planner http://127.0.0.1:{port}, sim; supervised; Ctrl-C stops")
        while not stopping:
            now = time.monotonic()
            for c in kids:
                c.poll(now)
            time.sleep(0.2)
    finally:
        for c in reversed(kids):
            c.stop()
        for c in kids:
            c.wait()
        _log("stopped")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
