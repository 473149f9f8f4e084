"""Write the course suite: one JSON per course (the documented map format plus start/goal pairs) and a PNG per
family showing its levels with the start/goal pairs.

    .venv/bin/python bench/courses/generate.py [--out out/courses] [--sizes 10 20 30] [--levels 0 1 2]
                                               [--seed 0 [1 ...]] [--pairs 5] [--no-png] [--table]

Deterministic: the same arguments write the same bytes (``index.json`` lists each file's sha256). ``--table``
prints the markdown table of the families and their parameters per level (bench/courses/README.md holds it).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from courses.families import FAMILIES, LEVELS, Course, family_params, make_course  # noqa: E402


def family_table() -> str:
    """Markdown: one row per family, its parameters at levels 0 / 1 / 2."""
    rows = ["| family | level 0 | level 1 | level 2 |", "|---|---|---|---|"]

    def fmt(p: dict) -> str:
        def v(x):
            if isinstance(x, tuple):
                return "–".join(f"{e:g}" for e in x)
            return f"{x:.3g}" if isinstance(x, float) else str(x)
        return ", ".join(f"{k} {v(x)}" for k, x in p.items())

    for f in FAMILIES:
        rows.append(f"| {f} | " + " | ".join(fmt(family_params(f, lv)) for lv in LEVELS) + " |")
    return "\n".join(rows)


def plot_family(courses: list[Course], path: Path) -> None:
    """One panel per course: heights (unknown cells hatched grey) with the start → goal pairs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, len(courses), figsize=(4.2 * len(courses), 4.2), squeeze=False)
    for ax, c in zip(axes[0], courses, strict=True):
        h = np.ma.masked_invalid(c.heights)
        ext = (0, c.size_m, 0, c.size_m)
        im = ax.imshow(h, extent=ext, origin="upper", cmap="terrain", vmin=max(-1.0, float(h.min())),
                       vmax=max(0.2, float(h.max())))
        ax.set_facecolor("0.6")
        for (sx, sy, _sh), (gx, gy) in c.pairs:
            ax.annotate("", (gx, gy), (sx, sy), arrowprops={"arrowstyle": "->", "color": "k", "lw": 0.8})
            ax.plot(sx, sy, "go", ms=4)
            ax.plot(gx, gy, "r*", ms=6)
        ax.set_title(f"{c.name}\n{c.unknown_cells} unknown cells" if c.unknown_cells else c.name, fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="m")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Write the seeded course suite (JSON per course, PNG per family).")
    ap.add_argument("--out", type=Path, default=Path("out/courses"))
    ap.add_argument("--sizes", type=float, nargs="+", default=[10.0, 20.0, 30.0])
    ap.add_argument("--levels", type=int, nargs="+", default=list(LEVELS))
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=list(FAMILIES))
    ap.add_argument("--seed", type=int, nargs="+", default=[0],
                    help="generator seeds; several write every seed's courses, in this order, into one index")
    ap.add_argument("--pairs", type=int, default=5, help="start/goal pairs per course")
    ap.add_argument("--no-png", action="store_true")
    ap.add_argument("--table", action="store_true", help="print the families table (markdown) and exit")
    a = ap.parse_args(argv)
    if a.table:
        print(family_table())
        return 0
    a.out.mkdir(parents=True, exist_ok=True)
    index = []
    for seed in a.seed:
        for f in a.families:
            made = []
            for s in a.sizes:
                for lv in a.levels:
                    c = make_course(f, lv, s, seed, a.pairs)
                    data = json.dumps(c.to_json(), separators=(",", ":")).encode()
                    p = a.out / f"{c.name}.json"
                    p.write_bytes(data)
                    index.append({"file": p.name, "family": f, "level": lv, "size_m": s, "seed": seed,
                                  "pairs": len(c.pairs), "unknown_cells": c.unknown_cells,
                                  "sha256": hashlib.sha256(data).hexdigest()})
                    if s == min(a.sizes):
                        made.append(c)
            if not a.no_png and made and seed == a.seed[0]:
                plot_family(made, a.out / f"{f}.png")
            print(f"seed {seed} {f}: {len(a.sizes) * len(a.levels)} courses", flush=True)
    (a.out / "index.json").write_text(json.dumps(index, indent=1) + "\n")
    print(f"wrote {len(index)} courses to {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
