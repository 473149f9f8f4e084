"""The course suite generator: deterministic, every family builds at every level, the start/goal strips are
standable, and the JSON is the documented map format (unknown cells as null)."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

from courses.families import FAMILIES, LEVELS, ZONE_M, make_course  # noqa: E402


def _digest(c) -> str:
    return hashlib.sha256(json.dumps(c.to_json(), separators=(",", ":")).encode()).hexdigest()


def test_deterministic_and_seed_sensitive():
    a, b = make_course("dem", 2, 10.0, 3, 4), make_course("dem", 2, 10.0, 3, 4)
    assert _digest(a) == _digest(b)
    assert _digest(make_course("dem", 2, 10.0, 4, 4)) != _digest(a)
    assert _digest(make_course("dem", 1, 10.0, 3, 4)) != _digest(a)


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_and_level_builds(family):
    for lv in LEVELS:
        c = make_course(family, lv, 10.0, 0, 3)
        h = c.heights
        assert h.shape == (200, 200) and h.dtype == np.float32
        assert len(c.pairs) == 3
        for (sx, sy, _), (gx, gy) in c.pairs:
            assert ZONE_M[0] <= sx <= ZONE_M[1] and 10.0 - ZONE_M[1] <= gx <= 10.0 - ZONE_M[0]
            assert 0.8 <= sy <= 9.2 and 0.8 <= gy <= 9.2
        # the strips: known ground, no walls or pits
        strip = h[:, : round((ZONE_M[1] + 0.3) / 0.05)]
        assert np.isfinite(strip).all() and strip.max() - strip.min() <= 0.05 + 1e-6
        j = c.to_json()
        assert j["schema"] == "s3d.course/1" and j["map"]["resolution"] == 0.05
        assert len(j["map"]["heights"]) == 200 and len(j["map"]["heights"][0]) == 200
        assert sum(v is None for row in j["map"]["heights"] for v in row) == c.unknown_cells


def test_family_geometry_matches_its_parameters():
    st = make_course("stairs", 2, 10.0, 0, 1)
    rises = np.unique(np.round(np.diff(st.heights[100, :].astype(np.float64)), 3))
    assert rises[rises > 0].tolist() == [0.18]  # level-2 risers
    rp = make_course("ramps", 2, 10.0, 0, 1)
    slope = np.degrees(np.arctan(np.max(np.abs(np.diff(rp.heights[100, :]))) / 0.05))
    assert 24.0 <= slope <= 26.0  # level-2 ramps: 25 deg
    ml = make_course("multilevel", 1, 10.0, 0, 1)
    assert ml.heights[:, -10:].min() == pytest.approx(0.6) and ml.heights[:, :10].max() == 0.0
    dem = make_course("dem", 2, 10.0, 0, 1)
    assert dem.unknown_cells > 0


def test_courses_run_plans_and_executes(tmp_path):
    """One tiny family end to end: plan with the three planners, execute S3D's and the baseline's plans once."""
    import courses_run

    out = tmp_path / "courses.md"
    assert courses_run.main(["--families", "blocks", "--levels", "0", "--pairs", "1", "--execute", "1",
                             "--out", str(out), "--json-dir", str(tmp_path)]) == 0
    text = out.read_text()
    assert "| blocks | s3d predicted | 1/1 |" in text and "success (default)" in text
    assert (tmp_path / "blocks.png").is_file() and (tmp_path / "courses_run.json").is_file()
