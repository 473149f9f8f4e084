"""The ``climb_by_wall_m`` cell (built-in min_energy's first climb: a block in a 1 m wall's opening, reached walking
after a 22° turn) at several clearances from the wall, so it shows whether the wall is what makes it hard.

    .venv/bin/python bench/climb_by_wall.py [--policy P ...] [--clear 0.375 0.7 1.2] [--size 0.48] [--trials 100]
        [--seed 130] [--out FILE.md]

Same seed for every policy and clearance (the same trial worlds); CAPABILITY rules.
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", nargs="+", default=["models/policy/policy.npz"])
    ap.add_argument("--clear", type=float, nargs="+", default=[0.375, 0.7, 1.2], help="path to wall face (m)")
    ap.add_argument("--size", type=float, default=0.48, help="block height (m)")
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=130)
    ap.add_argument("--out", default=None, help="also write the table here")
    a = ap.parse_args()
    from s3d_shared.policy import MLPPolicy
    from s3d_trainer.evaluate import by_wall_map_and_plan, run_cell

    pols = [MLPPolicy.load(p) for p in a.policy]
    t0 = time.time()
    lines = [f"# Climb beside a wall, {a.size:g} m block ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})", "",
             f"`python bench/climb_by_wall.py --policy {' '.join(a.policy)} --clear {' '.join(map(str, a.clear))} "
             f"--size {a.size:g} --trials {a.trials} --seed {a.seed}`; CAPABILITY rules.", "",
             "| clearance (m) | " + " | ".join(a.policy) + " |", "|---|" + "---|" * len(pols)]
    for c in a.clear:
        cell = by_wall_map_and_plan(a.size, c)
        rates = [run_cell(p, "climb_by_wall_m", a.size, a.trials, a.seed, False, cell=cell) for p in pols]
        lines.append(f"| {c:g} | " + " | ".join(f"{r['success_rate']:.3f} {r['failures'] or ''}" for r in rates) + " |")
        print(lines[-1], f"[{time.time() - t0:.0f} s]", flush=True)
    if a.out:
        with open(a.out, "w") as f:
            f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
