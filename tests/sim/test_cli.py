"""``sim run`` end to end (real process), and headless rendering when an OpenGL backend is available."""

import json
import os
import signal
import subprocess
import sys

import pytest

from s3d_shared import maps

PLAN = json.dumps([[1.0, 1.0, 0.0], [1.1, 1.0, 0.0], [2.0, 1.5, 0.5]])


def _run(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "s3d_sim", "run", *args], check=False, capture_output=True,
                          text=True, timeout=120, env=env or dict(os.environ))


def test_run_prints_measured_costs(tmp_path):
    mp = tmp_path / "m.json"
    mp.write_text(json.dumps(maps.with_block(0.2, 4.0, 3.0).to_json()))
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps({"waypoints": [{"x": 1.0, "y": 1.0, "heading": 0.0},
                                              {"x": 1.1, "y": 1.0, "heading": 0.0},
                                              {"x": 3.0, "y": 1.0, "heading": 0.0}]}))
    out = tmp_path / "res.json"
    p = _run("--map", str(mp), "--plan", str(plan), "--trials", "2", "--policy", "stand", "--edge-timeout", "1",
             "--json", str(out))
    assert p.returncode == 0, p.stderr
    brief = json.loads(p.stdout)
    assert brief["n_trials"] == 2 and brief["n_success"] == 0
    assert brief["trials"][0]["status"] == "timeout" and brief["trials"][0]["failed_edge"] == 1
    full = json.loads(out.read_text())
    assert full["edges"][0]["success_rate"] == 1.0 and len(full["trials"][0]["edges"]) == 2


def test_run_rejects_unknown_map():
    p = _run("--map", "no_such_map", "--plan", PLAN, "--policy", "stand")
    assert p.returncode != 0 and "unknown map" in p.stderr


def _gl_available(backend: str) -> bool:
    code = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\"1\"/></worldbody>"
            "</mujoco>'); r = mujoco.Renderer(m, 8, 8)")
    env = dict(os.environ, MUJOCO_GL=backend)
    proc = subprocess.run([sys.executable, "-c", code], check=False, env=env, capture_output=True, timeout=60)
    return proc.returncode == 0


@pytest.mark.parametrize("ext", ["png", "mp4"])
def test_render(tmp_path, ext):
    backend = next((b for b in ("egl", "osmesa") if _gl_available(b)), None)
    if backend is None:
        pytest.skip("no headless OpenGL: install libegl1 + libgl1-mesa-dri (MUJOCO_GL=egl) or libosmesa6 (osmesa)")
    out = tmp_path / f"out.{ext}"
    args = ("--map", "min_energy", "--plan", PLAN, "--policy", "stand", "--edge-timeout", "0.5", "--render", str(out))
    p = _run(*args, env=dict(os.environ, MUJOCO_GL=backend))
    # the headless GL process died of SIGSEGV, with no output, once in a clean-clone CI run (2026-12-24; 12 reruns
    # passed): one retry on that signal only; any other failure, or a second crash, fails the test
    if p.returncode == -signal.SIGSEGV:
        p = _run(*args, env=dict(os.environ, MUJOCO_GL=backend))
    assert p.returncode == 0, p.stderr
    data = out.read_bytes()
    if ext == "png":
        from io import BytesIO

        import numpy as np
        from PIL import Image

        img = np.asarray(Image.open(BytesIO(data)))
        assert img.shape == (640, 960, 3) and img.std() > 5  # not blank
    else:
        assert data[4:8] == b"ftyp" and len(data) > 5000
