"""Rerun recordings: a real execution written to .rrd and read back with the SDK holds every listed entity."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from s3d_shared import maps
from s3d_shared.executor import ExecConfig, execute_plan
from s3d_shared.rules import SERVICE
from s3d_sim.policies import TrotPolicy
from s3d_sim.record import RrdRecorder, entity_summary, terrain_mesh

ENTITIES = {"/world/terrain", "/world/plan", "/world/plan/waypoints", "/world/plan/headings", "/world/robot",
            "/world/robot/trunk", "/world/robot/trajectory", "/world/robot/feet", "/edges/energy_j",
            "/edges/time_s", "/events"}


def test_terrain_mesh_is_the_height_grid():
    t = maps.MapCanvas(2.0, 1.0, 0.05).rect(1.0, 2.0, 0.0, 1.0, 0.3).build("step")
    v, tri, col = terrain_mesh(t, max_side=40)
    assert v.shape == (20 * 40, 3) and tri.shape == (2 * 19 * 39, 3) and col.shape == (800, 3)
    assert tri.max() == len(v) - 1
    left, right = v[v[:, 0] < 0.95], v[v[:, 0] > 1.05]
    assert np.allclose(left[:, 2], 0.0) and np.allclose(right[:, 2], 0.3)
    assert v[:, 1].max() < 1.0 and v[:, 1].min() > 0.0  # y up from the origin, row 0 at the top


def test_execution_recording_holds_every_entity(tmp_path):
    t = maps.flat(5, 4)
    wp = np.array([[1.0, 2.0, 0.0], [2.0, 2.0, 0.0], [3.0, 2.0, 0.0]])
    rec = RrdRecorder(tmp_path / "run.rrd", t, wp)
    res = execute_plan(t, wp, TrotPolicy(), ExecConfig.of(SERVICE, trials=1), on_step=rec.on_step,
                       on_event=rec.on_event)
    path = rec.finish(res)
    rows = entity_summary(path)
    assert ENTITIES <= set(rows), sorted(set(rows))
    steps = round(res.sim_time_s / 0.02)
    assert rows["/world/robot/trunk"] == steps and rows["/world/robot/feet"] == steps
    assert rows["/edges/energy_j"] == sum(e.status != "not_started" for e in res.trials[0].edges)
    assert rows["/events"] >= 3  # started, waypoint(s), the outcome


def test_sim_run_cli_writes_a_recording(tmp_path):
    plan = json.dumps([[1.0, 1.0, 0.0], [2.0, 1.0, 0.0]])
    out = tmp_path / "cli.rrd"
    r = subprocess.run([sys.executable, "-m", "s3d_sim", "run", "--map", "flat", "--plan", plan, "--policy", "trot",
                        "--record", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert {"/world/terrain", "/world/robot/trunk", "/events"} <= set(entity_summary(out))
