"""Test helpers: free ports, polling, and service subprocesses that are always stopped."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred: Callable[[], object], timeout_s: float = 10.0, period_s: float = 0.02) -> bool:
    """Poll ``pred`` until it is truthy or ``timeout_s`` passes; returns its last truth value."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period_s)
    return bool(pred())


def stop_process(proc: subprocess.Popen, timeout_s: float = 15.0, sig: int = signal.SIGTERM) -> None:
    """Send ``sig`` (SIGTERM), wait up to ``timeout_s``, then kill."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@contextmanager
def sim_process(endpoint: str, policy: str, robots: int = 1,
                extra_env: dict[str, str] | None = None) -> Iterator[subprocess.Popen]:
    """``python -m s3d_sim serve --robots N``, a zenoh peer connecting to ``endpoint``, running ``policy``."""
    env = {**os.environ, "S3D_ZENOH_MODE": "peer", "S3D_ZENOH_CONNECT": endpoint, "S3D_ZENOH_LISTEN": "",
           "S3D_ZENOH_MULTICAST": "0", "S3D_SIM_POLICY": policy, **(extra_env or {})}
    sim = subprocess.Popen([sys.executable, "-m", "s3d_sim", "serve", "--robots", str(robots)], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        yield sim
    finally:
        stop_process(sim)


class StackProcess:
    """``python -m s3d_shared.stack`` (what ``make serve`` runs) with its output collected line by line."""

    def __init__(self, env: dict[str, str]) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "s3d_shared.stack"], env={**os.environ, **env},
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        threading.Thread(target=lambda: [self.lines.append(x) for x in self.proc.stdout], daemon=True).start()

    def pids(self, name: str) -> list[int]:
        """PIDs the supervisor started for ``name`` (router | planner | sim), in order."""
        return [int(m.group(1)) for x in list(self.lines) if (m := re.search(rf"started {name} \(pid (\d+)\)", x))]

    def output(self) -> str:
        return "".join(self.lines)

    def users_file(self) -> str | None:
        """The stack's zenoh ``users.txt`` (per-run passwords of planner, sim, observer), once it has logged it."""
        m = next((m for x in list(self.lines) if (m := re.search(r"zenoh logins \(.*?\) in (\S+),", x))), None)
        return m.group(1) if m else None

    def zenoh_login(self, user: str) -> dict[str, str]:
        """``{"user": ..., "password": ...}`` of ``user`` in this stack's router (keyword arguments of
        ``ZenohSettings``)."""
        path = self.users_file()
        assert path is not None, self.output()
        logins = dict(line.split(":", 1) for line in open(path).read().splitlines() if line)
        return {"user": user, "password": logins[user]}

    def stop(self) -> int:
        """SIGTERM the stack (it stops its children) and return its exit code."""
        stop_process(self.proc, timeout_s=30)
        return self.proc.returncode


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
        stop_process(proc, timeout_s=10)


class PlannerProcess:
    """``python -m s3d_planner serve`` on a free port, its output in a file (a chatty run cannot fill a pipe and
    block it): ``start()`` waits for ``/health``; ``kill()`` SIGKILLs it (a crash), ``stop()`` SIGTERMs it."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        self.env = env or {}
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = tempfile.TemporaryFile(mode="w+")
        self.proc: subprocess.Popen | None = None

    def start(self, timeout_s: float = 60.0) -> PlannerProcess:
        env = {**os.environ, "S3D_PLANNER_HOST": "127.0.0.1", "S3D_PLANNER_PORT": str(self.port), **self.env}
        self.proc = subprocess.Popen([sys.executable, "-m", "s3d_planner", "serve"], env=env, stdout=self.log,
                                     stderr=subprocess.STDOUT, text=True)

        def healthy() -> bool:
            assert self.proc is not None and self.proc.poll() is None, f"planner exited early:\n{self.output()}"
            try:
                return httpx.get(f"{self.url}/health", timeout=1.0).status_code == 200
            except httpx.HTTPError:
                return False

        if not wait_for(healthy, timeout_s, 0.2):
            self.stop()
            raise RuntimeError(f"planner did not become healthy:\n{self.output()}")
        return self

    def output(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def kill(self) -> None:
        if self.proc is not None:
            stop_process(self.proc, timeout_s=5, sig=signal.SIGKILL)

    def stop(self) -> None:
        if self.proc is not None:
            stop_process(self.proc, timeout_s=10)


def peer_env(endpoint: str) -> dict[str, str]:
    """Environment of a planner that is a zenoh peer listening on ``endpoint`` (no connect, multicast off)."""
    return {"S3D_ZENOH_MODE": "peer", "S3D_ZENOH_LISTEN": endpoint, "S3D_ZENOH_CONNECT": "", "S3D_ZENOH_MULTICAST": "0"}


def clutter(seed: int = 0, size: float = 8.0):
    """A ``size`` × ``size`` m map with six seeded boxes: 0.1 m and 0.15 m steps and 0.8 m walls."""
    import numpy as np

    from s3d_shared.maps import MapCanvas

    rng = np.random.default_rng(seed)
    c = MapCanvas(size, size)
    for _ in range(6):
        x, y = rng.uniform(1.5, size - 2.5, 2)
        c.rect(x, x + rng.uniform(0.3, 1.0), y, y + rng.uniform(0.3, 1.0), rng.choice([0.1, 0.15, 0.8]))
    return c.build(f"clutter{seed}")


class Heard:
    """Every payload a zenoh subscription on ``key`` receives, in order (thread-safe: zenoh calls back from its
    own threads)."""

    def __init__(self, session, key: str) -> None:
        self.got: list[bytes] = []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, s) -> None:
        with self.lock:
            self.got.append(s.payload.to_bytes())

    def payloads(self) -> list[bytes]:
        with self.lock:
            return list(self.got)
