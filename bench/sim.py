"""Sim benchmarks: µs per mj_step (flat / block map, terrain modes, collision sets, contact options), executor
throughput and real-time factor, and 10 robots publishing 50 Hz state over zenoh with no drops.

    .venv/bin/python bench/sim.py [--quick]

Prints markdown tables. Numbers depend on the machine; the report quotes this machine's.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the sim CLI does (small-batch MLPs; see s3d_sim.cli)

import argparse
import itertools
import platform
import socket
import threading
import time

import mujoco
import numpy as np

from s3d_shared import maps
from s3d_shared.executor import ExecConfig, execute_plan
from s3d_shared.go1 import constants as C
from s3d_shared.go1.model import PhysicsOptions
from s3d_shared.observation import OBS_DIM
from s3d_shared.policy import MLPPolicy
from s3d_shared.scene import build_scene


def us_per_step(terrain, n_robots=1, mode="auto", collision="legs", options=None, seconds=2.0):
    """Median µs per mj_step of robots standing (zero action) after a 0.5 s settle; also sanity of the stand."""
    sc = build_scene(terrain, n_robots, mode=mode, collision=collision, options=options or PhysicsOptions())
    d = sc.make_data()
    x = 1.0 + 0.6 * (np.arange(n_robots) % 8)
    y = 1.0 + 0.6 * (np.arange(n_robots) // 8)
    sc.place(d, np.arange(n_robots), x, y, 0.0)
    m = sc.model
    for _ in range(100):
        mujoco.mj_step(m, d)
    n = int(seconds / m.opt.timestep)
    reps = []
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n // 3):
            mujoco.mj_step(m, d)
        reps.append((time.perf_counter() - t0) / (n // 3) * 1e6)
    z = d.qpos[sc.qpos_idx][:, 2]
    warn = sum(w.number for w in d.warning)
    return float(np.median(reps)), sc, float(z.min()), warn


def table_steps(quick: bool) -> None:
    flat, block = maps.flat(10, 10), maps.with_block(0.3, 10, 10, (4.0, 5.0))
    secs = 0.6 if quick else 2.0
    print("\n### µs per mj_step (1 robot standing; dt = 5 ms)\n")
    print("| map | terrain | collision | cone / impratio | µs/step | real-time × (physics only) | trunk z min "
          "| warnings |")
    print("|---|---|---|---|---|---|---|---|")
    rows = [
        ("flat", flat, "boxes", "legs", None),
        ("block 0.3 m", block, "boxes", "legs", None),
        ("flat", flat, "hfield", "legs", None),
        ("block 0.3 m", block, "hfield", "legs", None),
        ("block 0.3 m", block, "boxes", "feet", None),
        ("block 0.3 m", block, "boxes", "legs", PhysicsOptions(cone="elliptic", impratio=1.0)),
        ("block 0.3 m", block, "boxes", "legs", PhysicsOptions(cone="elliptic", impratio=100.0)),
    ]
    for name, t, mode, coll, opt in rows:
        us, sc, z, warn = us_per_step(t, 1, mode, coll, opt, secs)
        o = opt or PhysicsOptions()
        print(f"| {name} | {sc.terrain_mode} ({sc.n_terrain_geoms} geoms) | {coll} | {o.cone} / {o.impratio:g} | "
              f"{us:.1f} | {C.SIM_DT / (us * 1e-6):.0f} | {z:.3f} | {warn} |")
    print("\n(trunk z min < 0.2 m or NaN = the stand diverged: elliptic cones with impratio > 1 are unstable at "
          "dt = 5 ms with these light legs, so pyramidal / impratio 1 is the choice.)")
    print("\n### Several robots in one model (block map, boxes)\n")
    print("| robots | µs/step | µs/step per robot |")
    print("|---|---|---|")
    for n in (1, 10, 32):
        us, *_ = us_per_step(block, n, seconds=secs / 2)
        print(f"| {n} | {us:.1f} | {us / n:.1f} |")


def table_batching(quick: bool) -> None:
    """N robots in ONE model (one mj_step call) vs N MjData of a 1-robot model through mujoco.rollout."""
    from mujoco import rollout

    print("\n### Batching 10 robots: one model with 10 robots vs 10 MjData via mujoco.rollout (block map)\n")
    print("| layout | threads | µs per control step (4 physics steps, all 10 robots) | µs per robot-control-step |")
    print("|---|---|---|---|")
    t = maps.with_block(0.3, 10, 10, (4.0, 5.0))
    n, reps = 10, (100 if quick else 300)
    sc = build_scene(t, n)
    d = sc.make_data()
    sc.place(d, np.arange(n), 1.0 + 0.6 * np.arange(n), 5.0, 0.0)
    t0 = time.perf_counter()
    for _ in range(reps):
        d.ctrl[sc.ctrl_idx] = C.Q_STAND
        mujoco.mj_step(sc.model, d, nstep=C.DECIMATION)
    us = (time.perf_counter() - t0) / reps * 1e6
    print(f"| one model, {n} robots | 1 | {us:.0f} | {us / n:.0f} |")
    one = build_scene(t, 1)
    m = one.model
    datas = [one.make_data() for _ in range(n)]
    for i, di in enumerate(datas):
        one.place(di, [0], [1.0 + 0.6 * i], [5.0], [0.0])
        mujoco.mj_forward(m, di)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x0 = np.zeros((n, mujoco.mj_stateSize(m, spec)))
    for i, di in enumerate(datas):
        mujoco.mj_getState(m, di, x0[i], spec)
    ctrl = np.tile(C.Q_STAND, (n, C.DECIMATION, 1))
    for nthread in (1, 2):
        with rollout.Rollout(nthread=nthread) as pool:
            ds = datas[: max(nthread, 1)]
            state = x0.copy()
            t0 = time.perf_counter()
            for _ in range(reps):
                out, _ = pool.rollout([m] * n, ds, state, ctrl, nstep=C.DECIMATION)
                state = out[:, -1]
            us = (time.perf_counter() - t0) / reps * 1e6
        print(f"| {n} MjData, rollout | {nthread} | {us:.0f} | {us / n:.0f} |")


def table_executor(quick: bool) -> None:
    print("\n### Executor (policy in the loop, 50 Hz control, energy + fall checks), 1 core\n")
    print("| policy | trials in one model | sim s | wall s | control steps/s (all trials) | real-time × |")
    print("|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    dims = [OBS_DIM, 512, 256, 128, 12]
    mlp = MLPPolicy([rng.normal(0, 1.0 / np.sqrt(i), (o, i)).astype(np.float32) for i, o in itertools.pairwise(dims)],
                    [np.zeros(o, np.float32) for o in dims[1:]], np.zeros(OBS_DIM), np.ones(OBS_DIM),
                    {"action_clip": 1.0})
    from s3d_sim.policies import StandPolicy

    t = maps.with_block(0.3, 10, 10, (4.0, 5.0))
    wp = [(1.0, 5.0, 0.0), (1.1, 5.0, 0.0), (8.0, 5.0, 0.0)]
    sim_s = 4.0 if quick else 10.0
    for pname, pol in (("stand", StandPolicy()), ("MLP 512-256-128 (random weights)", mlp)):
        for k in (1, 10):
            sc = build_scene(t, k)
            cfg = ExecConfig(trials=k, edge_timeout_base_s=sim_s, edge_timeout_per_m_s=0.0, settle_s=0.0)
            t0 = time.perf_counter()
            res = execute_plan(sc, wp, pol, cfg)
            wall = time.perf_counter() - t0
            steps = res.sim_time_s / C.CONTROL_DT * k
            print(f"| {pname} | {k} | {res.sim_time_s:.1f} | {wall:.2f} | {steps / wall:.0f} | "
                  f"{res.sim_time_s * k / wall:.1f} |")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def table_zenoh(quick: bool) -> None:
    from s3d_shared.messages import PlanMessage, RobotEvent, RobotState
    from s3d_shared.zenoh_io import (
        ALL_EVENTS,
        ALL_STATES,
        ZenohSettings,
        decode,
        open_session,
        plan_key,
        put_json,
    )
    from s3d_sim.service import SimService
    from s3d_sim.settings import SimSettings

    print("\n### 10 robots in one sim process publishing state over zenoh (127.0.0.1)\n")
    print("| realtime | robots | sim s each | wall s | states received | expected (50 Hz) | seq gaps | "
          "max publish gap ms (wall) |")
    print("|---|---|---|---|---|---|---|---|")
    ep = f"tcp/127.0.0.1:{free_port()}"
    sub_sess = open_session(ZenohSettings(listen=[ep]))
    n = 10
    sim_s = 3.0 if quick else 6.0
    for rt in (1.0, 0.0):
        got: dict[str, list[tuple[int, float]]] = {}
        finals: set[str] = set()
        lock = threading.Lock()

        def on_state(s, got=got, lock=lock):
            st = decode(s, RobotState)
            if st.status == "executing":
                with lock:
                    got.setdefault(st.robot_id, []).append((st.seq, time.monotonic()))

        def on_event(s, finals=finals):
            ev = decode(s, RobotEvent)
            if ev.final:
                finals.add(ev.robot_id)

        subs = [sub_sess.declare_subscriber(ALL_STATES, on_state), sub_sess.declare_subscriber(ALL_EVENTS, on_event)]
        svc = SimService(SimSettings(sim_robots=n, sim_realtime=rt, zenoh_connect=ep, sim_policy="stand"))
        svc.start()
        time.sleep(1.0)
        flat = maps.flat(6, 6, 0.1).to_json()
        t0 = time.monotonic()
        for i in range(n):
            msg = PlanMessage(execution_id=f"b{i}", robot_id=f"go1-{i}", map=flat, policy="stand",
                              waypoints=[{"x": 1.0, "y": 2.0, "heading": 0.0},
                                         {"x": 4.0, "y": 2.0, "heading": 0.0}],
                              edge_timeout_base_s=sim_s, edge_timeout_per_m_s=0.0, start_offset_m=0.0)
            put_json(sub_sess, msg, plan_key(f"go1-{i}"))
        while len(finals) < n and time.monotonic() - t0 < 120:
            time.sleep(0.05)
        wall = time.monotonic() - t0
        time.sleep(0.3)
        svc.stop()
        for s in subs:
            s.undeclare()
        with lock:
            total = sum(len(v) for v in got.values())
            gaps = sum(int(np.sum(np.diff([q for q, _ in v]) != 1)) for v in got.values())
            max_gap = max((np.diff([t for _, t in v]).max() for v in got.values() if len(v) > 1), default=0.0)
        expected = n * round((sim_s + C.CONTROL_DT) / C.CONTROL_DT)
        print(f"| {rt or 'max'} | {n} | {sim_s:.1f} | {wall:.2f} | {total} | ≈{expected} | {gaps} | "
              f"{max_gap * 1e3:.0f} |")
    sub_sess.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=["steps", "batching", "executor", "zenoh"])
    a = ap.parse_args()
    print(f"## Sim benchmark — mujoco {mujoco.__version__}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs")
    if a.only in (None, "steps"):
        table_steps(a.quick)
    if a.only in (None, "batching"):
        table_batching(a.quick)
    if a.only in (None, "executor"):
        table_executor(a.quick)
    if a.only in (None, "zenoh"):
        table_zenoh(a.quick)


if __name__ == "__main__":
    main()
