"""The planner takes the planner ↔ trainer contract from the rulebook (``s3d_shared.rules``), not from copies."""

import numpy as np

from s3d_planner.core import roadmap, sampling, search
from s3d_shared import rules


def test_planner_modules_use_the_rulebook_constants():
    assert sampling.EDGE_CLEARANCE_M is rules.EDGE_CLEARANCE_M
    assert roadmap.MIN_EDGE_M is rules.MIN_EDGE_M and roadmap.MAX_EDGE_M is rules.MAX_EDGE_M
    assert search.MAX_TURN_RAD is rules.MAX_TURN_RAD
    assert search.GOAL_HEADING_TOL_RAD is rules.GOAL_HEADING_TOL_RAD
    assert search.in_patch is rules.in_patch


def test_rulebook_contract_matches_the_thesis_literals():
    assert rules.EDGE_CLEARANCE_M == 0.3
    assert (rules.MIN_EDGE_M, rules.MAX_EDGE_M) == (0.5, 2.5)
    assert np.isclose(rules.MAX_TURN_RAD, np.deg2rad(120.0))
    assert np.isclose(rules.GOAL_HEADING_TOL_RAD, np.deg2rad(15.0))
