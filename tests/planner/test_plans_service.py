"""The plan service behind ``POST /v1/plans`` (``s3d_planner.plans``) and the publication of a stored plan
(``ExecutionManager.start``), without HTTP or zenoh."""

import json

import numpy as np
import pytest
import zenoh

from s3d_planner.api.schemas import ExecutionRequest, PlanOut, PlanRequest
from s3d_planner.core.planner import PlanResult
from s3d_planner.executions import ExecutionManager
from s3d_planner.plans import make_plan, plan_edges, plan_query, plan_response
from s3d_shared.maps import min_energy


def request(**kw):
    body = {"map_id": "min_energy", "start": {"x": 1, "y": 5, "heading": 0.2}, "goal": {"x": 9, "y": 5},
            "samples": 200, "seed": 3} | kw
    return PlanRequest.model_validate(body)


def test_plan_query_maps_the_request_and_caps_the_budget():
    q = plan_query(request(goal={"x": 9, "y": 5, "heading": 1.0}, objective="time", heuristic_weight=2.0,
                           success_threshold=0.9, planner="obstacle_avoidance", heading_bins=0), 30.0)
    assert (q.start, q.goal, q.goal_heading) == ((1.0, 5.0, 0.2), (9.0, 5.0), 1.0)
    assert (q.objective, q.heuristic_weight, q.success_threshold, q.planner) == ("time", 2.0, 0.9,
                                                                                  "obstacle_avoidance")
    assert (q.samples, q.seed, q.heading_bins, q.time_budget_s) == (200, 3, 0, 30.0)
    assert plan_query(request(time_budget_s=5.0), 30.0).time_budget_s == 5.0
    assert plan_query(request(time_budget_s=100.0), 30.0).time_budget_s == 30.0


def toy_result():
    wps = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 2.0, np.pi / 2), (0.0, 2.0, np.pi)]
    return PlanResult(waypoints=wps, energy_j=[10.0, 20.0, 12.0], time_s=[1.0, 2.5, 1.5],
                      success_p=[0.99, 0.9, 0.95], objective_cost=42.0,
                      stats={"sampling_s": 0.1, "node_generation_s": 0.2, "cost_evaluation_s": 0.3, "search_s": 0.4,
                             "total_s": 1.0, "patch_encoding_s": 0.05, "nodes": 10, "states": 31, "expansions": 5,
                             "edges": 30, "transitions_evaluated": 12, "patches_encoded": 4, "crossing_samples": 2,
                             "heading_bins": 32, "free_fraction": 0.8})


def test_plan_edges_lengths_turns_and_costs():
    edges = plan_edges(toy_result())
    assert [e.index for e in edges] == [0, 1, 2]
    assert [e.length_m for e in edges] == pytest.approx([1.0, 2.0, 1.0])
    assert [e.turn_rad for e in edges] == pytest.approx([0.0, np.pi / 2, np.pi / 2])
    assert [(e.energy_j, e.time_s, e.success_p) for e in edges] == [(10.0, 1.0, 0.99), (20.0, 2.5, 0.9),
                                                                    (12.0, 1.5, 0.95)]
    assert plan_edges(PlanResult([(0.0, 0.0, 0.0)], [], [], [], 0.0)) == []


def test_plan_response_is_the_plan_resource(cap, analytical):
    req = request(map={"resolution": 0.1, "heights": [[0.0] * 4] * 4}, map_id=None)
    out = plan_response(req, "map-x", toy_result(), analytical, cap, plan_id="plan-abc", created_at=12.5)
    assert isinstance(out, PlanOut)
    assert (out.plan_id, out.map_id, out.created_at) == ("plan-abc", "map-x", 12.5)
    assert "map" not in out.request and out.request["map_id"] == "map-x" and out.request["seed"] == 3
    assert [w.model_dump() for w in out.waypoints][2] == {"x": 1.0, "y": 2.0, "heading": np.pi / 2}
    assert out.totals == {"energy_j": 42.0, "time_s": 5.0, "success_p": pytest.approx(0.99 * 0.9 * 0.95)}
    assert out.objective_cost == 42.0 and out.stats.expansions == 5 and len(out.edges) == 3
    assert out.cost_model == analytical.info() and out.capability == cap.report()
    assert "max_slope_up_deg" in out.capability["provisional_limits"]
    fresh = plan_response(req, "map-x", toy_result(), analytical, cap)
    assert fresh.plan_id.startswith("plan-") and len(fresh.plan_id) == 17 and fresh.created_at > 1e9


def test_make_plan_plans_the_request(cap, analytical):
    out = make_plan(min_energy(cap), "min_energy", cap, analytical, request(cost_model="analytical"), 30.0)
    assert out.waypoints[0].model_dump() == {"x": 1.0, "y": 5.0, "heading": pytest.approx(0.2)}
    assert (out.waypoints[-1].x, out.waypoints[-1].y) == (9.0, 5.0)
    assert out.totals["energy_j"] == pytest.approx(sum(out.energy_j)) == pytest.approx(out.objective_cost)


class FakeSession:
    """What ``ExecutionManager.start`` uses of a zenoh session: liveliness, a subscriber, put."""

    def __init__(self):
        self.puts = []

    def liveliness(self):
        class Reply:
            ok = object()

        class Liveliness:
            def get(self, key, timeout):
                return [Reply()]

        return Liveliness()

    def declare_subscriber(self, key, callback):
        return object()

    def put(self, key, payload, encoding=None, congestion_control=None):
        self.puts.append((key, json.loads(payload)))
        self.congestion = congestion_control


def test_execution_start_publishes_the_stored_plan(cap, analytical):
    m = min_energy(cap)
    out = make_plan(m, "min_energy", cap, analytical, request(cost_model="analytical"), 30.0)
    mgr = ExecutionManager(None, alive_timeout_s=0.1)
    mgr.session = FakeSession()
    rec = mgr.start(out, m, ExecutionRequest(robot_id="go1-3", trials=2, seed=7))
    assert rec.status == "pending" and rec.plan_id == out.plan_id and rec.predicted_totals == out.totals
    [(key, msg)] = mgr.session.puts
    assert "go1-3" in key
    assert mgr.session.congestion == zenoh.CongestionControl.BLOCK  # a plan is never dropped on a congested link
    assert (msg["plan_id"], msg["map_id"], msg["robot_id"], msg["trials"]) == (out.plan_id, "min_energy", "go1-3", 2)
    assert [(w["x"], w["y"], w["heading"]) for w in msg["waypoints"]] == [(w.x, w.y, w.heading) for w in out.waypoints]
    assert mgr.get(rec.execution_id).execution_id == rec.execution_id
