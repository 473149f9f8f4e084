"""``sim`` command line: ``sim serve`` (the zenoh service) and ``sim run`` (an offline execution).

    sim serve [--robots N] [--realtime F] [--policy default|stand|trot|PATH]
    sim run --map M --plan P [--trials K] [--policy stand] [--start-offset 0.5] [--seed 0]
            [--render out.png|out.mp4] [--record out.rrd] [--json result.json]

``--map``: a built-in map name (``flat``, ``min_energy``, ``min_time``, ``long_horizon``) or a TerrainMap ``.json``
file, or a grayscale ``.png`` with ``--resolution``, ``--z-min``, ``--z-max``. ``--plan``: a JSON file (or inline
JSON) holding a list of waypoints ``[{"x", "y", "heading"}, ...]`` or ``[[x, y, heading], ...]``, or an object with a
``waypoints`` list (e.g. the planner's ``POST /v1/plans`` response). Prints the result summary as JSON.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported (rendering is headless)
# Policy MLPs run on small batches: OpenBLAS threads make a (10, 181) @ (181, 512) product ~20x SLOWER on a busy
# 2-core machine (measured 4.9 ms vs 0.21 ms); one thread per process is faster. Set before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any


def load_map(spec: str, resolution: float | None = None, z_min: float | None = None, z_max: float | None = None):
    """A TerrainMap from a built-in name or a .json / .png file."""
    from s3d_shared.maps import builtin_maps
    from s3d_shared.terrain import TerrainMap

    p = Path(spec)
    if p.suffix.lower() == ".json" and p.is_file():
        return TerrainMap.from_json(json.loads(p.read_text()), name=p.stem)
    if p.suffix.lower() == ".png" and p.is_file():
        if resolution is None or z_min is None or z_max is None:
            raise SystemExit("a PNG map needs --resolution, --z-min and --z-max")
        return TerrainMap.from_png(p.read_bytes(), resolution, z_min, z_max, name=p.stem)
    maps = builtin_maps()
    if spec in maps:
        return maps[spec]
    raise SystemExit(f"unknown map {spec!r}: not a file, built-ins are {', '.join(maps)}")


def load_plan(spec: str) -> list[Any]:
    """Waypoints from a JSON file or inline JSON (list, or object with ``waypoints``)."""
    text = spec if spec.lstrip().startswith(("[", "{")) else Path(spec).read_text()
    obj = json.loads(text)
    if isinstance(obj, dict):
        obj = obj.get("waypoints")
    if not isinstance(obj, list) or len(obj) < 2:
        raise SystemExit("a plan must hold at least two waypoints")
    return obj


def cmd_run(a: argparse.Namespace) -> int:
    import numpy as np

    from s3d_shared.executor import ExecConfig, execute_plan, waypoints_array
    from s3d_shared.rules import SERVICE
    from s3d_shared.scene import build_scene

    from .policies import PolicyError, resolve_policy

    tmap = load_map(a.map, a.resolution, a.z_min, a.z_max)
    wps = waypoints_array(load_plan(a.plan))
    try:  # the operator's command line may name a policy or give a path to one
        policy = resolve_policy(None, default=a.policy or "default")
    except PolicyError as exc:
        raise SystemExit(str(exc)) from None
    cfg_kw: dict[str, Any] = {"trials": a.trials, "seed": a.seed}
    if a.start_offset is not None:
        cfg_kw["start_offset_m"] = a.start_offset
    if a.edge_timeout is not None:
        cfg_kw.update(edge_timeout_base_s=a.edge_timeout, edge_timeout_per_m_s=0.0)
    cfg = ExecConfig.of(SERVICE, **cfg_kw)
    scene = build_scene(tmap, a.trials)
    rec = None
    if a.render:
        from .render import Recorder

        rec = Recorder(scene, wps, a.render)
    rrd = None
    if a.record:
        from .record import RrdRecorder

        rrd = RrdRecorder(a.record, tmap, wps)
    from .callbacks import combine

    res = execute_plan(scene, wps, policy, cfg, on_step=combine(rec.on_step if rec else None,
                                                                rrd.on_step if rrd else None),
                       on_event=rrd.on_event if rrd else None)
    out = res.to_dict()
    if rec is not None:
        out["render"] = str(rec.finish())
    if rrd is not None:
        out["recording"] = str(rrd.finish(res))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))
    brief = {k: v for k, v in out.items() if k not in ("trials", "edges")}
    brief["trials"] = [{k: tr[k] for k in ("trial", "status", "success", "energy_j", "time_s", "failed_edge")}
                       for tr in out["trials"]]
    brief["edges"] = out["edges"]
    print(json.dumps(brief, indent=1, default=lambda v: float(v) if isinstance(v, np.floating) else str(v)))
    return 0


def cmd_serve(a: argparse.Namespace) -> int:
    from .service import SimService
    from .settings import SimSettings

    over: dict[str, Any] = {}
    if a.robots is not None:
        over["sim_robots"] = a.robots
    if a.realtime is not None:
        over["sim_realtime"] = a.realtime
    if a.policy is not None:
        over["sim_policy"] = a.policy
    settings = SimSettings(**over)
    import zenoh

    try:
        service = SimService(settings)
    except zenoh.ZError as exc:
        print(f"sim: cannot join zenoh ({settings.zenoh_mode}, connect={settings.zenoh_connect or '-'}, "
              f"listen={settings.zenoh_listen or '-'}): {exc}", file=sys.stderr)
        return 2
    service.serve_forever()
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``sim`` / ``python -m s3d_sim``."""
    ap = argparse.ArgumentParser(prog="sim", description="S3D-OWNS MuJoCo Go1 simulator")
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("serve", help="join zenoh and execute plans (settings: S3D_* environment)")
    s.add_argument("--robots", type=int, help="robots in this process (S3D_SIM_ROBOTS)")
    s.add_argument("--realtime", type=float, help="pace factor, 1 = real time, 0 = max speed (S3D_SIM_REALTIME)")
    s.add_argument("--policy", help="default | stand | trot | path to policy .npz (S3D_SIM_POLICY)")
    s.set_defaults(func=cmd_serve)
    r = sub.add_parser("run", help="execute a plan offline and print the measured costs")
    r.add_argument("--map", required=True)
    r.add_argument("--plan", required=True)
    r.add_argument("--trials", type=int, default=1)
    r.add_argument("--policy", default="default")
    r.add_argument("--start-offset", type=float, default=None,
                   help="max start offset of trials 1..K-1 (m; default: the service rules' 0.5)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--edge-timeout", type=float, help="fixed per-edge timeout (s)")
    r.add_argument("--render", help="out.png (overview) or out.mp4 (follows robot 0)")
    r.add_argument("--record", help="out.rrd: a Rerun recording of trial 0 (open with `rerun out.rrd`)")
    r.add_argument("--json", help="write the full result here")
    r.add_argument("--resolution", type=float)
    r.add_argument("--z-min", type=float)
    r.add_argument("--z-max", type=float)
    r.set_defaults(func=cmd_run)
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s",
                        stream=sys.stderr)
    logging.getLogger("OpenGL").setLevel(logging.WARNING)
    return int(a.func(a))
