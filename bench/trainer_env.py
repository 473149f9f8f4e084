"""Trainer env throughput (env control steps/s, 1 step = 4 physics steps of one robot).

    .venv/bin/python bench/trainer_env.py [--num-envs 1024] [--seconds 4] [--quick]

``--quick`` (``make bench``): 256 envs for 1 s per case, a smoke run of every case (the rates are not comparable
with the 1024-env table in ``bench/results/trainer_env.md``).

Cases: physics only via ``mujoco.rollout`` with 1 and 2 threads; 2 worker processes each stepping half the robots
single-threaded (aggregate, no IPC: an upper bound for a process-based design); the full env step (physics +
shared observation + rewards + resets) with 2 threads, under zero and random actions. Stop other heavy processes
first: the machine has 2 cores.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from dataclasses import replace

import numpy as np


def _env(num_envs: int, nthread: int):
    from s3d_trainer.env.go1_env import Go1WaypointEnv
    from s3d_trainer.stages import stage_config

    return Go1WaypointEnv(replace(stage_config(1, num_envs).env, nthread=nthread))


def physics_rate(num_envs: int, nthread: int, seconds: float, q=None) -> float:
    """Control steps/s of the raw rollout call on the env's tile models (random PD targets)."""
    from s3d_shared.go1 import constants as C

    env = _env(num_envs, nthread)
    rng = np.random.default_rng(0)
    n, t0 = 0, time.time()
    while time.time() - t0 < seconds:
        env._ctrl[:] = C.action_to_target(0.3 * rng.standard_normal((num_envs, 12)))[:, None, :]
        env._pool.rollout(env.models, env._datas, env.state, env._ctrl, state=env._sout, sensordata=env._dout,
                          nstep=env.decimation)
        env.state[:] = env._sout[:, -1]
        n += num_envs
    rate = n / (time.time() - t0)
    env.close()
    if q is not None:
        q.put(rate)
    return rate


def env_rate(num_envs: int, nthread: int, seconds: float, scale: float) -> float:
    """Control steps/s of the full ``Go1WaypointEnv.step``."""
    env = _env(num_envs, nthread)
    rng = np.random.default_rng(0)
    n, t0 = 0, time.time()
    while time.time() - t0 < seconds:
        env.step(scale * rng.standard_normal((num_envs, 12)))
        n += num_envs
    rate = n / (time.time() - t0)
    env.close()
    return rate


def main() -> None:
    ap = argparse.ArgumentParser(description="Trainer env throughput (env control steps/s).")
    ap.add_argument("--num-envs", type=int, default=None, help="robots (default 1024; --quick 256)")
    ap.add_argument("--seconds", type=float, default=None, help="seconds per case (default 4; --quick 1)")
    ap.add_argument("--quick", action="store_true", help="256 envs, 1 s per case: a smoke run of every case")
    a = ap.parse_args()
    n = a.num_envs if a.num_envs is not None else (256 if a.quick else 1024)
    s = a.seconds if a.seconds is not None else (1.0 if a.quick else 4.0)
    rows = [
        ("physics, rollout 1 thread", physics_rate(n, 1, s)),
        ("physics, rollout 2 threads", physics_rate(n, 2, s)),
    ]
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=physics_rate, args=(n // 2, 1, s, q)) for _ in range(2)]
    for p in procs:
        p.start()
    agg = sum(q.get() for _ in procs)
    for p in procs:
        p.join()
    rows.append(("physics, 2 processes x 1 thread (no IPC)", agg))
    rows.append(("full env step, 2 threads, zero actions", env_rate(n, 2, s, 0.0)))
    rows.append(("full env step, 2 threads, random actions", env_rate(n, 2, s, 0.5)))
    print(f"| case ({n} envs) | env control steps/s |")
    print("|---|---|")
    for name, r in rows:
        print(f"| {name} | {r:,.0f} |")


if __name__ == "__main__":
    main()
