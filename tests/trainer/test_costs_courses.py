"""``collect --world courses``: roadmap tasks on course-suite maps obey the planner's edge contract, and a tiny
collection on real MuJoCo writes shards the predictors and ``calibrate`` read (no training)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from s3d_shared.capability import load_capability, models_dir
from s3d_shared.geometry import wrap_angle
from s3d_shared.rules import MAX_EDGE_M, MAX_TURN_RAD, MIN_EDGE_M, in_patch
from s3d_shared.traversal import segment_features, traversable
from s3d_trainer.costs.collect import CollectConfig, collect, load_dataset, load_datasets
from s3d_trainer.costs.roadmap_tasks import course_files, course_world, roadmap_tasks

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def courses(tmp_path_factory):
    d = tmp_path_factory.mktemp("courses")
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "courses" / "generate.py"), "--out", str(d), "--sizes",
                        "10", "--levels", "1", "--families", "blocks", "hurdles", "--pairs", "1", "--no-png"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    return d


def test_roadmap_tasks_are_two_planner_edges(courses):
    cap = load_capability()
    assert [p.name for p in course_files(courses)] == ["blocks-L1-10m-s0.json", "hurdles-L1-10m-s0.json"]
    w = course_world(courses, 1)
    assert w.kind == "courses" and len(w.arenas) == 1
    t = roadmap_tasks(w.terrain, cap, 40, seed=3, cross_fraction=0.5)
    assert 20 <= len(t) <= 40 and t.cross.any() and (~t.cross).any()
    rs = t.start[:, :2] - t.reset
    d_rs = np.hypot(rs[:, 0], rs[:, 1])
    assert np.all((d_rs >= MIN_EDGE_M) & (d_rs <= MAX_EDGE_M) & (t.distance >= MIN_EDGE_M)
                  & (t.distance <= MAX_EDGE_M))
    np.testing.assert_allclose(t.start[:, 2], np.arctan2(rs[:, 1], rs[:, 0]))
    assert np.all(np.abs(t.delta) <= MAX_TURN_RAD + 1e-9)
    assert np.all(in_patch(t.distance * np.cos(t.delta), t.distance * np.sin(t.delta)))
    sg = segment_features(w.terrain, t.start[:, 0], t.start[:, 1], t.goal[:, 0], t.goal[:, 1], cap.gap_depth_m)
    # segment_features' coarse sampling follows the longest segment of its batch, so a segment's ground features
    # can differ between batches (traversal.py); the generator judged these in its own candidate batch
    assert traversable(sg, cap).mean() >= 0.9
    assert (sg.hurdle_m[t.cross] > 0).any()  # crossings of the course's hurdles
    trip = {(tuple(a), tuple(b), tuple(c)) for a, b, c in zip(t.reset, t.start[:, :2], t.goal, strict=True)}
    assert len(trip) == len(t)  # no task twice
    again = roadmap_tasks(w.terrain, cap, 40, seed=3, cross_fraction=0.5)
    np.testing.assert_array_equal(again.goal, t.goal)  # seeded
    assert np.all(np.abs(wrap_angle(t.delta)) == np.abs(t.delta))


def test_collect_courses_writes_a_dataset_that_unions_with_the_obstacle_worlds(courses, tmp_path):
    pol = models_dir() / "policy" / "policy.npz"
    cfg = CollectConfig(world="courses", layouts=2, tasks_per_arena=3, trials=2, shard_size=3,
                        courses_dir=str(courses))
    res = collect(cfg, tmp_path, str(pol) if pol.is_file() else None, progress=False)
    assert res["new_samples"] == 6 and res["shards"] == 2
    meta = json.loads((tmp_path / "courses" / "meta.json").read_text())
    assert meta["cfg"]["courses_dir"] == str(courses) and len(meta["layouts"]) == 2
    d = load_dataset(tmp_path, ["courses"])
    assert d["patch"].shape == (6, 40, 32) and set(d["layout"].tolist()) == {0, 1}
    assert np.all(d["n_attempts"] <= 2) and np.all(d["size_m"] == 0)
    committed = models_dir() / "datasets" / "costs"
    if not (committed / "block").is_dir():
        pytest.skip("no committed cost datasets")
    u = load_datasets([committed, tmp_path])
    assert {"block", "gap", "hurdle", "courses"} <= set(u["world"].tolist())
    assert u["trial_status"].shape[1] == 10 and len(u["layout"]) == len(load_dataset(committed, None)["layout"]) + 6


def test_collect_cli_courses_needs_a_folder(tmp_path):
    r = subprocess.run([sys.executable, "-m", "s3d_trainer", "collect", "--world", "courses", "--out",
                        str(tmp_path / "ds"), "--layouts", "1", "--tasks-per-arena", "1", "--trials", "1",
                        "--no-manifest"], capture_output=True, text=True, timeout=120,
                       env={**__import__("os").environ, "S3D_MODELS_DIR": str(tmp_path)})
    assert r.returncode != 0 and "courses_dir" in r.stderr
