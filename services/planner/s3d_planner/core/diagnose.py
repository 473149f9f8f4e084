"""Why a roadmap does not connect start and goal: which traversability limits cut it (``no_valid_path``).

The start's side is every node the start reaches along roadmap edges; the cut is every candidate segment
(0.5–2.5 m) from that side to a node outside it. Each is tested against the same limits as
``s3d_shared.traversal.traversable`` (``limit_violations`` mirrors it test by test, and a test checks that a
segment fails ``traversable`` exactly when it violates one of them), and the detail names the limits that block
the most segments, with the largest value measured and the spec's limit.
"""

from __future__ import annotations

import numpy as np

from s3d_planner.core import kernels
from s3d_planner.core.roadmap import Roadmap
from s3d_shared.capability import CapabilitySpec
from s3d_shared.rules import MAX_EDGE_M, MIN_EDGE_M
from s3d_shared.terrain import TerrainMap
from s3d_shared.traversal import SegmentFeatures, plan_limits, segment_features

#: Most cut segments measured for the detail (the ones nearest the goal).
MAX_CUT = 20000


def limit_violations(f: SegmentFeatures, cap: CapabilitySpec,
                     baseline: bool = False) -> dict[str, tuple[np.ndarray, np.ndarray, float, str]]:
    """Per limit of ``traversable``: (violated (N,) bool, measured value (N,), limit, unit)."""
    out: dict[str, tuple[np.ndarray, np.ndarray, float, str]] = {}

    def above(name: str, v: np.ndarray, lim: float, unit: str = "m") -> None:
        out[name] = (np.asarray(v) > lim, np.asarray(v, np.float64), float(lim), unit)

    gr = f.ground
    if gr is None:
        above("climb up", f.climb_up_m, cap.max_climb_up_m)
        above("climb down", f.climb_down_m, cap.max_climb_down_m)
    else:
        above("riser up", gr.riser_up_m, cap.max_climb_up_m)
        above("riser down", gr.riser_down_m, cap.max_climb_down_m)
        above("stair riser up", gr.stair_up_m, cap.max_stair_riser_up_m)
        above("stair riser down", gr.stair_down_m, cap.max_stair_riser_down_m)
        out["stair tread"] = (np.asarray(gr.min_tread_m) < cap.min_stair_tread_m,
                              np.asarray(gr.min_tread_m, np.float64), float(cap.min_stair_tread_m), "m (minimum)")
        above("slope up", gr.slope_up_deg, cap.max_slope_up_deg, "°")
        above("slope down", gr.slope_down_deg, cap.max_slope_down_deg, "°")
        above("slope across", gr.slope_across_deg, min(cap.max_slope_up_deg, cap.max_slope_down_deg), "°")
        above("steepest slope", gr.slope_max_deg, max(cap.max_slope_up_deg, cap.max_slope_down_deg), "°")
        above("roughness", gr.roughness_m, cap.max_roughness_m)
        for name, feature, limit in plan_limits(gr, cap):
            above(name, feature, limit)
    above("gap", f.gap_m, cap.max_gap_m)
    above("hurdle", f.hurdle_m, cap.max_hurdle_m)
    if f.clear_rise_m is not None:
        above("wall within the clearance", f.clear_rise_m, max(cap.max_climb_up_m, cap.max_hurdle_m))
    if baseline:
        above("flat-ground deviation (obstacle-avoidance baseline)", f.deviation_m, cap.step_tolerance_m)
    return out


def reached_from(rm: Roadmap, start: int) -> np.ndarray:
    """(M,) bool: nodes reachable from ``start`` along directed roadmap edges."""
    d = kernels.dijkstra_in(rm.out_ptr, rm.dst, np.ones(rm.n_edges),
                            int(start), rm.n_nodes)
    return np.isfinite(d)


def why_no_path(terrain: TerrainMap, cap: CapabilitySpec, rm: Roadmap, start: int, goal: int,
                baseline: bool = False) -> str:
    """The ``no_valid_path`` detail for a roadmap on which ``goal`` is unreachable from ``start``."""
    side = reached_from(rm, start)
    inside, outside = np.flatnonzero(side), np.flatnonzero(~side)
    head = (f"the roadmap does not connect start and goal: the start reaches {len(inside)} of {rm.n_nodes} "
            "nodes")
    xy = rm.xy
    d = np.hypot(xy[inside, None, 0] - xy[None, outside, 0], xy[inside, None, 1] - xy[None, outside, 1]) \
        if len(inside) * len(outside) <= 4_000_000 else None
    if d is None or not len(inside) or not len(outside):
        return head + " (or too few samples)"
    ii, oo = np.nonzero((d >= MIN_EDGE_M) & (d <= MAX_EDGE_M))
    if not len(ii):
        return head + "; no sample lies within 2.5 m of that region: more samples, or the free space is cut " \
                      "(walls or unknown cells, 0.3 m clearance)"
    a, b = inside[ii], outside[oo]
    if len(a) > MAX_CUT:
        near = np.argsort(np.hypot(xy[b, 0] - xy[goal, 0], xy[b, 1] - xy[goal, 1]))[:MAX_CUT]
        a, b = a[near], b[near]
    f = segment_features(terrain, xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], cap.gap_depth_m)
    viol = limit_violations(f, cap, baseline)
    ranked = sorted(((int(m.sum()), name) for name, (m, _, _, _) in viol.items() if m.any()), reverse=True)
    if not ranked:
        return head + f"; none of the {len(a)} segments out of it breaks a limit (edges exist one way only)"
    parts = []
    for count, name in ranked[:3]:
        m, v, lim, unit = viol[name]
        worst = float(np.min(v[m])) if "minimum" in unit else float(np.max(v[m]))
        parts.append(f"{name} on {count} ({'smallest' if 'minimum' in unit else 'largest'} {worst:.3g} "
                     f"{unit.split(' ')[0]} vs the limit {lim:.3g} {unit.split(' ')[0]})")
    return (head + f"; of the {len(a)} segments leaving that region, the limits that block them are: "
            + "; ".join(parts))
