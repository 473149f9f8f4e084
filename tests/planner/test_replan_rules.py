"""The planner's closed-loop rules (s3d_planner/replan.py): where a replan starts, what repeats the failure, and
what the continuation message carries."""

import math

from s3d_planner.api.schemas import ExecutionRequest, PlanOut, ReplanOptions, WaypointOut
from s3d_planner.core.planner import check_endpoint
from s3d_planner.core.sampling import free_mask, in_mask
from s3d_planner.replan import Loop, nearest_free, repeats, replan_fields
from s3d_shared.maps import MapCanvas
from s3d_shared.messages import PlanMessage


def test_nearest_free_cell(cap):
    m = MapCanvas(6.0, 4.0).rect(2.0, 4.0, 0.0, 4.0, 1.5).build("wall")  # a 2 m thick wall
    for x in (1.95, 2.1, 4.05):  # at the wall's faces: a free cell close by
        p = nearest_free(m, cap, x, 2.0)
        assert p is not None and math.hypot(p[0] - x, p[1] - 2.0) <= 0.75
        assert in_mask(m, free_mask(m, cap), p[0], p[1])
        check_endpoint(m, cap, p[0], p[1], "start")  # a start the planner takes
    assert nearest_free(m, cap, 2.0, 2.0, radius_m=0.2) is None  # free cells keep 0.3 m from an edge
    assert nearest_free(m, cap, 1.0, 2.0) == nearest_free(m, cap, 1.0, 2.0, 0.1)  # a free pose is its own cell


def _plan(pid: str, pts) -> PlanOut:
    return PlanOut.model_construct(plan_id=pid, waypoints=[WaypointOut(x=x, y=y, heading=0.0) for x, y in pts])


def test_repeats_and_continuation():
    new = _plan("plan-b", [(1.0, 1.0), (2.1, 1.0), (3.0, 1.0)])
    assert repeats(new, (2.0, 1.1)) and not repeats(new, (2.0, 1.5)) and not repeats(new, None)
    opts = ReplanOptions(max_replans=2, on=["timeout", "deviation"], deviation_m=0.8)
    assert replan_fields(opts) == {"replan_on": ["timeout", "deviation"], "deviation_m": 0.8}
    assert replan_fields(None) == {} and replan_fields(ReplanOptions(max_replans=0)) == {}
    assert replan_fields(ReplanOptions(on=["timeout"]))["deviation_m"] is None
    msg = PlanMessage(execution_id="exec-1", plan_id="plan-a", robot_id="go1-0", map={}, event_key="ab" * 16,
                      waypoints=[{"x": 0.0, "y": 1.0}, {"x": 1.0, "y": 1.0}], **replan_fields(opts))
    loop = Loop(opts, 1, ExecutionRequest(replan=opts), msg, _plan("plan-a", [(0, 1), (1, 1)]))
    c = loop.continuation(new)
    assert c.continues and c.execution_id == "exec-1" and c.event_key == msg.event_key and c.plan_id == "plan-b"
    assert [(w.x, w.y) for w in c.waypoints] == [(1.0, 1.0), (2.1, 1.0), (3.0, 1.0)]
    assert c.replan_on == ["timeout", "deviation"] and c.deviation_m == 0.8
    loop.left = 0  # the last allowed continuation asks for no more holds
    last = loop.continuation(new)
    assert last.replan_on == [] and last.deviation_m is None
    loop.add_segment([], {"energy_j": 2.0, "time_s": 1.0})
    loop.add_segment([], {"energy_j": 3.0, "time_s": 0.5})
    assert loop.totals == {"energy_j": 5.0, "energy_signed_j": 0.0, "time_s": 1.5}
