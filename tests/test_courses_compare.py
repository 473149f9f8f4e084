"""bench/courses_compare.py sums per-seed course tables by family and policy, and says which policy a table lacks."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import courses_compare  # noqa: E402

HEAD = ("| family | planner | planned | refused (codes) | plan s (median) | predicted energy J (median) | "
        "{} |\n|---|---|---|---|---|---|{}\n")


def table(tmp_path: Path, name: str, policies: list[str], rows: list[tuple[str, str, list[str]]]) -> Path:
    cols = " | ".join(f"success ({p}) | failures ({p})" for p in policies)
    body = "".join(f"| {fam} | {planner} | 6/6 | - | 0.1 | 1200 | " + " | ".join(f"{c} | -" for c in cells) + " |\n"
                   for fam, planner, cells in rows)
    p = tmp_path / name
    p.write_text("# Course suite\n\n" + HEAD.format(cols, "---|" * (2 * len(policies))) + body)
    return p


def test_sums_by_family_and_policy_over_tables(tmp_path):
    a = table(tmp_path, "s0.md", ["default", "next"], [("rough", "s3d predicted", ["1/10", "9/10"]),
                                                         ("rough", "baseline", ["-", "-"]),
                                                         ("gaps", "s3d predicted", ["4/10", "6/10"])])
    b = table(tmp_path, "s1.md", ["default"], [("rough", "s3d predicted", ["2/20"]),
                                               ("gaps", "s3d predicted", ["5/20"])])
    md = courses_compare.main([str(a), str(b), "--rename", "default=stage IV", "--out", str(tmp_path / "o.md")])
    lines = md.splitlines()
    assert lines[0] == "| family | stage IV | next (1 of 2 tables) |"
    assert "| rough | 3/30 | 9/10 |" in lines and "| gaps | 9/30 | 6/10 |" in lines
    assert lines[-1] == "| **all** | 12/60 | 15/20 |"
    assert (tmp_path / "o.md").read_text() == md


def test_a_file_without_a_table_is_refused(tmp_path):
    p = tmp_path / "x.md"
    p.write_text("no table here\n")
    with pytest.raises(SystemExit, match="no courses_run.py table"):
        courses_compare.main([str(p)])
