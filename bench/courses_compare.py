"""Sum the executed-plan successes of several ``courses_run.py`` tables (one per generator seed) by family and policy.

    python bench/courses_compare.py runs/courses_seed0.md runs/courses_seed1.md [--planner "s3d predicted"]
        [--rename policy-next-r111M=111.6M] [--out table.md]

Each table's ``success (<policy>)`` columns are read for the rows of ``--planner``; a policy missing from a table is
left out of that table's sums and its cells say how many tables it covers. Prints a markdown table (families × policies,
``successes/runs``) and writes it to ``--out`` when given.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

SUCCESS = re.compile(r"success \((.+)\)")
RATIO = re.compile(r"(\d+)/(\d+)")


def read_table(path: Path, planner: str) -> dict[str, dict[str, tuple[int, int]]]:
    """{policy: {family: (successes, runs)}} of one ``courses_run.py`` markdown table."""
    out: dict[str, dict[str, tuple[int, int]]] = {}
    cols: list[str] = []
    for line in path.read_text().splitlines():
        cells = [c.strip() for c in line.split("|")]
        if len(cells) > 2 and cells[1] == "family":
            cols = cells
            continue
        if not cols or len(cells) != len(cols) or cells[2] != planner:
            continue
        for i, name in enumerate(cols):
            m, r = SUCCESS.fullmatch(name), RATIO.fullmatch(cells[i])
            if m and r:
                out.setdefault(m.group(1), {})[cells[1]] = (int(r.group(1)), int(r.group(2)))
    if not cols:
        raise SystemExit(f"{path}: no courses_run.py table (no 'family' header)")
    return out


def combine(tables: list[dict[str, dict[str, tuple[int, int]]]]) -> tuple[dict, dict[str, int], list[str]]:
    """Sums {policy: {family: (s, n)}}, the number of tables each policy appears in, and the families in order."""
    total: dict[str, dict[str, tuple[int, int]]] = {}
    seen: dict[str, int] = {}
    families: list[str] = []
    for t in tables:
        for pol, fams in t.items():
            seen[pol] = seen.get(pol, 0) + 1
            for fam, (s, n) in fams.items():
                if fam not in families:
                    families.append(fam)
                a, b = total.setdefault(pol, {}).get(fam, (0, 0))
                total[pol][fam] = (a + s, b + n)
    return total, seen, families


def render(total: dict, seen: dict[str, int], families: list[str], n_tables: int, names: dict[str, str]) -> str:
    pols = list(total)
    head = [names.get(p, p) + ("" if seen[p] == n_tables else f" ({seen[p]} of {n_tables} tables)") for p in pols]
    lines = ["| family | " + " | ".join(head) + " |", "|---" * (len(pols) + 1) + "|"]
    for fam in families:
        cells = [f"{total[p][fam][0]}/{total[p][fam][1]}" if fam in total[p] else "-" for p in pols]
        lines.append(f"| {fam} | " + " | ".join(cells) + " |")
    sums = [f"{sum(s for s, _ in total[p].values())}/{sum(n for _, n in total[p].values())}" for p in pols]
    lines.append("| **all** | " + " | ".join(sums) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("tables", nargs="+", type=Path)
    ap.add_argument("--planner", default="s3d predicted")
    ap.add_argument("--rename", nargs="*", default=[], help="LABEL=NAME for a policy's column")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    names = dict(r.split("=", 1) for r in a.rename)
    total, seen, families = combine([read_table(p, a.planner) for p in a.tables])
    if not total:
        raise SystemExit(f"no executed '{a.planner}' rows in {', '.join(map(str, a.tables))}")
    md = render(total, seen, families, len(a.tables), names)
    if a.out:
        a.out.write_text(md)
    print(md, end="")
    return md


if __name__ == "__main__":
    main()
