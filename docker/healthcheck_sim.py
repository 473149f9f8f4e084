"""Container health check of the sim service: exit 0 when enough robots hold their zenoh liveliness tokens.

    python docker/healthcheck_sim.py [--min-robots N] [--timeout S]

Joins zenoh with the service's own settings (``S3D_ZENOH_MODE`` / ``S3D_ZENOH_CONNECT`` / ... via
``s3d_shared.zenoh_io.ZenohSettings.from_env``; in compose a client of the ``zenoh`` router), asks for the
liveliness tokens on ``s3d/robots/*/alive`` and counts the distinct robot ids. Exit 0 if there are at least
``--min-robots`` (default ``$S3D_SIM_ROBOTS`` or 1), else 1; 2 when zenoh cannot be joined. This checks the whole
path a planner uses to find a robot (router reachable, sim session up, tokens declared), not just a live process.
"""

from __future__ import annotations

import argparse
import os
import sys


def count_alive_robots(timeout_s: float) -> set[str]:
    """Robot ids with a liveliness token, as seen through a fresh zenoh session."""
    from s3d_shared.zenoh_io import ALL_ALIVE, ZenohSettings, open_session, robot_id_from_key

    session = open_session(ZenohSettings.from_env())
    try:
        replies = session.liveliness().get(ALL_ALIVE, timeout=timeout_s)
        return {robot_id_from_key(str(r.ok.key_expr)) for r in replies if r.ok is not None}
    finally:
        session.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--min-robots", type=int, default=int(os.environ.get("S3D_SIM_ROBOTS", "1")))
    ap.add_argument("--timeout", type=float, default=3.0, help="liveliness query timeout (s)")
    a = ap.parse_args(argv)
    try:
        alive = count_alive_robots(a.timeout)
    except Exception as exc:  # zenoh not reachable: unhealthy, with the reason in the health log
        print(f"unhealthy: cannot join zenoh: {exc}", file=sys.stderr)
        return 2
    ok = len(alive) >= a.min_robots
    print(f"{'healthy' if ok else 'unhealthy'}: {len(alive)} robot(s) alive {sorted(alive)}, need {a.min_robots}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
