"""bench/climb_contexts.py and bench/climb_limits_ab.py: their geometry, and tiny real runs (MuJoCo, the committed
policy and models)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import climb_contexts  # noqa: E402
import climb_limits_ab  # noqa: E402


@pytest.mark.parametrize("deg", [0.0, 40.0, 55.0, 75.0])
def test_line_crosses_the_face_at_the_angle_after_the_run_up(deg):
    a, face, past = climb_contexts.line(deg, 2.0, (-2.0, 0.0, 1.2))
    assert np.isclose(face[0], 3.0) and np.isclose(a[1], 1.0)
    assert np.isclose(np.hypot(face[0] - a[0], face[1] - a[1]), 2.0)
    assert np.isclose(np.degrees(np.arctan2(past[1] - face[1], past[0] - face[0])), deg)
    assert np.isclose(np.hypot(past[0] - face[0], past[1] - face[1]), 1.2)


def test_a_low_flight_crossed_off_square_is_walked():
    from s3d_shared.policy import load_policy

    assert climb_contexts.flight(load_policy(), 0.05, 0.5, 40.0, trials=2, seed=1) == 1.0


def test_the_ab_rejects_a_limit_that_is_not_plan_like(tmp_path):
    with pytest.raises(SystemExit):
        climb_limits_ab.main(["--unset", "max_climb_up_m", "--json", str(tmp_path / "x.json")])


def test_the_ab_drops_only_the_named_limits(tmp_path):
    out = tmp_path / "ab.json"
    climb_limits_ab.main(["--families", "blocks", "--levels", "0", "--seeds", "0", "--pairs", "1", "--k", "2",
                          "--unset", "max_climb_steep_m", "max_climb_down_steep_m", "--json", str(out),
                          "--out", str(tmp_path / "ab.md")])
    (rec,) = json.loads(out.read_text())
    assert rec["course"] == "blocks-L0-10m-s0" and set(climb_limits_ab.ARMS) <= set(rec)
    assert all(rec[arm]["planned"] and rec[arm]["runs"] == 2 for arm in climb_limits_ab.ARMS)
    assert "without max_climb_steep_m, max_climb_down_steep_m" in (tmp_path / "ab.md").read_text()


def test_rough_falls_reports_speeds_and_every_failure():
    import rough_falls

    r = rough_falls.run_policy("default", [100], 3, 0.05)
    assert r["runs"] == 3 and r["success"] + r["fell"] + r["timeouts"] == 3
    assert 0.0 < r["median_speed_mps"] <= r["p90_speed_mps"] < 5.0
    assert 0.0 <= r["share_above_2mps"] <= 1.0
    for f in r["falls"]:
        assert f["peak_speed_mps"] >= f["speed_mps"] and 0.0 <= f["peak_pitch_deg"] <= 180.0
