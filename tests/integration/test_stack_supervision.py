"""The embedded stack (``python -m s3d_shared.stack``, what ``make serve`` runs) supervises its processes: kill the
sim and it is restarted while the planner keeps serving; SIGTERM stops everything."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

import httpx

from tests.helpers import free_port


def _wait(pred, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.1)
    return pred()


def test_killed_sim_is_restarted_and_the_planner_keeps_serving():
    port, zport = free_port(), free_port()
    env = {**os.environ, "S3D_PLANNER_PORT": str(port), "S3D_PLANNER_HOST": "127.0.0.1",
           "S3D_ZENOH_ROUTER_LISTEN": f"tcp/127.0.0.1:{zport}", "S3D_SIM_POLICY": "stand"}
    proc = subprocess.Popen([sys.executable, "-m", "s3d_shared.stack"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: [lines.append(x) for x in proc.stdout], daemon=True)
    reader.start()

    def pids(name: str) -> list[int]:
        return [int(m.group(1)) for x in list(lines) if (m := re.search(rf"started {name} \(pid (\d+)\)", x))]

    def healthy() -> bool:
        try:
            return httpx.get(f"http://127.0.0.1:{port}/health", timeout=1.0).status_code == 200
        except httpx.HTTPError:
            return False

    try:
        assert _wait(lambda: healthy() and pids("sim"), 60), "".join(lines)
        first = pids("sim")[0]
        os.kill(first, signal.SIGKILL)
        assert _wait(lambda: len(pids("sim")) >= 2, 20), "".join(lines)
        assert pids("sim")[1] != first
        assert any(re.search(r"sim \(pid \d+\) exited with -9; restarting", x) for x in lines)
        assert healthy(), "the planner must keep serving while the sim restarts"
        assert len(pids("planner")) == 1 and len(pids("router")) == 1  # nobody else was restarted
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
    assert proc.returncode == 0
    assert _wait(lambda: any("stopped" in x for x in lines), 5)
