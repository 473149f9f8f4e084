"""``python -m s3d_planner serve|demo``."""

from __future__ import annotations

import os

# Before numpy loads: BLAS threads only add overhead to the planner's small per-expansion matmuls (measured
# 0.88 s -> 0.61 s CPU for min_energy, predicted, w=1); concurrency comes from serving plans in parallel.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import logging  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="s3d_planner", description="S3D-OWNS planner service")
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("serve", help="run the HTTP service (host/port from S3D_PLANNER_HOST / S3D_PLANNER_PORT)")
    d = sub.add_parser("demo", help="plan the built-in maps with S3D and the baseline; print a table, write PNGs")
    d.add_argument("--out", default="out/demo")
    d.add_argument("--samples", type=int, default=None)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.cmd == "serve":
        import uvicorn

        from s3d_planner.api.app import create_app
        from s3d_planner.httpserver import head_deadline
        from s3d_planner.settings import PlannerSettings

        s = PlannerSettings()
        # a live-view event stream never ends by itself: on SIGTERM give open responses 5 s, then cancel them
        uvicorn.run(create_app(s), host=s.planner_host, port=s.planner_port, log_level="info",
                    timeout_graceful_shutdown=5, http=head_deadline(s.header_timeout_s))
    else:
        from s3d_planner.demo import run_demo

        run_demo(args.out, args.samples)


if __name__ == "__main__":
    main()
