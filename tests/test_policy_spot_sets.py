"""bench/policy_spot.py's cell sets: the ``decide`` cells run on the seed and trial count their cell has in
``targets`` / ``top``, so a decide number is the same measurement as that set's (same worlds, same trials)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import policy_spot  # noqa: E402


def test_decide_cells_are_the_targets_and_top_cells_on_their_seeds():
    full = {(k, s): (n, seed) for name in ("targets", "top") for k, s, _, n, seed in policy_spot.cell_set(name, None)}
    decide = policy_spot.cell_set("decide", None)
    assert [(k, s) for k, s, *_ in decide] == [("rough_m", 0.05), ("block_up", 0.6), ("climb_oblique_m", 0.6),
                                                ("climb_short_m", 0.6)]
    for k, s, _, n, seed in decide:
        assert full[(k, s)] == (n, seed), (k, s)


def test_trials_override_and_default_seeds():
    assert [c[3] for c in policy_spot.cell_set("decide", 7)] == [7, 7, 7, 7]
    spot = policy_spot.cell_set("spot", None)
    assert [c[4] for c in spot] == list(range(100, 100 + len(spot))) and {c[3] for c in spot} == {50}


def test_markdown_lists_each_cells_trials_and_seed():
    rows = [{"kind": k, "size": s, "goal": g, "trials": n, "seed": seed,
             "by_policy": [{"success_rate": 0.5, "failures": {}}]} for k, s, g, n, seed in
            policy_spot.cell_set("decide", None)]
    md = policy_spot.markdown(argparse.Namespace(set="decide", policy=["p.npz"]), [{"file": "p.npz"}], rows, None, 1.0)
    assert "| rough_m | 0.05 | 200 | 100 | 0.500 | ≥ 0.95 | **no** |" in md
    assert "| climb_short_m | 0.6 | 100 | 108 | 0.500 |  |  |" in md
    assert "--trials" not in md and "as listed" in md


def test_seed_offset_moves_every_seed_and_is_in_the_markdown():
    for name in ("decide", "targets", "top", "spot", "edges"):
        base, held = policy_spot.cell_set(name, None), policy_spot.cell_set(name, None, 1000)
        assert [c[:4] for c in held] == [c[:4] for c in base]
        assert [c[4] for c in held] == [c[4] + 1000 for c in base]
    rows = [{"kind": k, "size": s, "goal": g, "trials": n, "seed": seed,
             "by_policy": [{"success_rate": 1.0, "failures": {}}]} for k, s, g, n, seed in
            policy_spot.cell_set("targets", None, 1000)]
    md = policy_spot.markdown(argparse.Namespace(set="targets", policy=["p.npz"], seed_offset=1000),
                              [{"file": "p.npz"}], rows, 200, 1.0)
    assert "--seed-offset 1000" in md and "seed 1100 + cell index" in md
    assert "| rough_m | 0.05 | 200 | 1100 | 1.000 | ≥ 0.95 | yes |" in md


def test_edges_cells_run_on_seeds_of_their_own():
    """``edges``: the regressed edges and the min_energy climb, 100 trials, seeds 120 + index (none shared with the
    other sets, so no edge number is read off worlds a decide or top cell picked on)."""
    edges = policy_spot.cell_set("edges", None)
    assert ("gap_oblique_m", 0.15) in [(k, s) for k, s, *_ in edges]
    assert ("climb_by_wall_m", 0.48) in [(k, s) for k, s, *_ in edges]
    assert {c[3] for c in edges} == {100} and [c[4] for c in edges] == list(range(120, 120 + len(edges)))
    others = {c[4] for name in ("decide", "targets", "top", "spot") for c in policy_spot.cell_set(name, None)}
    assert not others & {c[4] for c in edges}
    from s3d_trainer.evaluate import PLAN_LIKE_KINDS, REAL_SIZES

    assert all(k in REAL_SIZES or k in PLAN_LIKE_KINDS for k, *_ in edges)  # run_cell builds every one
