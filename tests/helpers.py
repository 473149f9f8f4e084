"""Test helpers: free ports and service subprocesses that are always stopped."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def planner_server(env: dict[str, str] | None = None, timeout_s: float = 60.0) -> Iterator[str]:
    """Run ``python -m s3d_planner serve`` (a real uvicorn) on a free port; yields its base URL."""
    port = free_port()
    full_env = {**os.environ, "S3D_PLANNER_HOST": "127.0.0.1", "S3D_PLANNER_PORT": str(port), **(env or {})}
    proc = subprocess.Popen([sys.executable, "-m", "s3d_planner", "serve"], env=full_env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"planner exited early:\n{proc.stdout.read() if proc.stdout else ''}")
            try:
                if httpx.get(f"{url}/health", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("planner did not become healthy")
            time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
