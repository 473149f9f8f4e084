"""Spot check of a policy on the capability cells that decide its promotion (50 trials each, CAPABILITY rules).

    .venv/bin/python bench/policy_spot.py [--policy models/policy-next/policy.npz] [--trials 50] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json

#: (eval cell, size): the real-ground gains and the old cells stage V once lost
CELLS = [("slope_down_deg", 25.0), ("slope_down_deg", 30.0), ("stairs_down_m", 0.18), ("stairs_up_m", 0.15),
         ("hurdle_t0.1_m", 0.3), ("friction", 0.15), ("gap", 0.9), ("rough_m", 0.04), ("slope_up_deg", 25.0),
         ("gap", 0.8), ("friction", 0.3)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="models/policy-next/policy.npz")
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--out", default=None, help="write the cells as JSON here")
    a = ap.parse_args()
    from s3d_shared.policy import MLPPolicy
    from s3d_trainer.evaluate import run_cell

    pol = MLPPolicy.load(a.policy)
    out = []
    for i, (kind, size) in enumerate(CELLS):
        c = run_cell(pol, kind, size, a.trials, 100 + i, False)
        out.append({"kind": kind, "size": size, "success_rate": c["success_rate"], "trials": c["trials"],
                    "failures": c["failures"]})
        print(f"| {kind} | {size} | {c['success_rate']:.2f} |", flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump({"policy": pol.meta, "cells": out}, f, indent=2)


if __name__ == "__main__":
    main()
