"""bench/chance.py: a tiny real run (plan with min_success, execute K = 2 in MuJoCo, report), here and over two
processes: the records do not depend on the split."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import chance as bench  # noqa: E402


def test_two_workers_give_the_records_one_gives(tmp_path):
    base = ["--families", "blocks", "clutter", "--levels", "0", "--course-seeds", "0", "--k", "2",
            "--min-success", "0.3"]
    recs = []
    for w in (1, 2):
        d = tmp_path / f"w{w}"
        assert bench.main([*base, "--workers", str(w), "--out-dir", str(d), "--json", str(d / "plans.json")]) == 0
        recs.append(json.loads((d / "chance_plans.json").read_text()))
        assert "min_success = 0.3" in (d / "chance.md").read_text()
    strip = [[{k: v for k, v in r.items() if k != "plan_s"} for r in rs] for rs in recs]
    assert sorted(r["family"] for r in strip[0]) == ["blocks", "clutter"]
    assert all(r["min_success"] == 0.3 for r in strip[0])
    assert strip[0] == strip[1]
