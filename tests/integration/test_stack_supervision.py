"""The embedded stack (``python -m s3d_shared.stack``, what ``make serve`` runs) supervises its processes: kill the
sim and it is restarted while the planner keeps serving; SIGTERM stops everything."""

from __future__ import annotations

import os
import re
import signal

import httpx

from tests.helpers import StackProcess, free_port, wait_for


def test_killed_sim_is_restarted_and_the_planner_keeps_serving():
    port, zport = free_port(), free_port()
    stack = StackProcess({"S3D_PLANNER_PORT": str(port), "S3D_PLANNER_HOST": "127.0.0.1",
                          "S3D_ZENOH_ROUTER_LISTEN": f"tcp/127.0.0.1:{zport}", "S3D_SIM_POLICY": "stand"})

    def healthy() -> bool:
        try:
            return httpx.get(f"http://127.0.0.1:{port}/health", timeout=1.0).status_code == 200
        except httpx.HTTPError:
            return False

    try:
        assert wait_for(lambda: healthy() and stack.pids("sim"), 60, 0.1), stack.output()
        first = stack.pids("sim")[0]
        os.kill(first, signal.SIGKILL)
        assert wait_for(lambda: len(stack.pids("sim")) >= 2, 20, 0.1), stack.output()
        assert stack.pids("sim")[1] != first
        assert any(re.search(r"sim \(pid \d+\) exited with -9; restarting", x) for x in stack.lines)
        assert healthy(), "the planner must keep serving while the sim restarts"
        assert len(stack.pids("planner")) == 1 and len(stack.pids("router")) == 1  # nobody else was restarted
    finally:
        code = stack.stop()
    assert code == 0
    assert wait_for(lambda: any("stopped" in x for x in stack.lines), 5, 0.1)
