"""Wire schemas and zenoh helpers: JSON round trips with the ``schema`` field, keys, session settings."""

import json

import pytest
from pydantic import ValidationError

from s3d_shared.messages import PLAN_SCHEMA, PlanMessage, RobotEvent, RobotState
from s3d_shared.zenoh_io import (
    ZenohSettings,
    alive_key,
    events_key,
    plan_key,
    robot_id_from_key,
    state_key,
)

MAP = {"resolution": 0.1, "origin": [0, 0], "heights": [[0.0, 0.0], [0.0, 0.2]]}


def test_plan_round_trip_has_schema_field_on_the_wire():
    p = PlanMessage(execution_id="x1", robot_id="go1-0", map=MAP,
                    waypoints=[{"x": 0.1, "y": 0.1, "heading": 0.0}, {"x": 0.15, "y": 0.1}])
    wire = json.loads(p.to_json())
    assert wire["schema"] == PLAN_SCHEMA and "schema_" not in wire
    back = PlanMessage.model_validate_json(p.to_json())
    assert back == p and back.waypoints[1].heading is None and back.trials == 1


@pytest.mark.parametrize("bad", [
    {"robot_id": "go1-0", "map": MAP, "waypoints": [{"x": 0, "y": 0}, {"x": 1, "y": 0}]},  # no execution_id
    {"execution_id": "e", "robot_id": "go1-0", "map": MAP, "waypoints": [{"x": 0, "y": 0}]},  # one waypoint
    {"execution_id": "e", "robot_id": "go1-0", "map": MAP, "waypoints": [{"x": 0, "y": 0}, {"x": 1, "y": 0}],
     "trials": 0},
    {"schema": "s3d.plan/999", "execution_id": "e", "robot_id": "go1-0", "map": MAP,
     "waypoints": [{"x": 0, "y": 0}, {"x": 1, "y": 0}]},
])
def test_plan_validation(bad):
    with pytest.raises(ValidationError):
        PlanMessage.model_validate(bad)


def test_event_and_state_defaults():
    e = RobotEvent(robot_id="go1-0", execution_id="e", kind="started")
    assert json.loads(e.to_json())["schema"] == "s3d.event/1" and not e.final
    with pytest.raises(ValidationError):
        RobotEvent(robot_id="go1-0", execution_id="e", kind="exploded")
    s = RobotState(robot_id="r", seq=0, sim_time_s=0, x=0, y=0, z=0, roll=0, pitch=0, yaw=0, quat_wxyz=[1, 0, 0, 0],
                   twist_linear=[0] * 3, twist_angular=[0] * 3, joint_q=[0] * 12, joint_dq=[0] * 12,
                   joint_tau=[0] * 12)
    assert json.loads(s.to_json())["schema"] == "s3d.state/1" and s.stamp > 1e9


def test_keys():
    assert plan_key("go1-0") == "s3d/robots/go1-0/plan"
    assert state_key("a") == "s3d/robots/a/state" and events_key("a") == "s3d/robots/a/events"
    assert alive_key("a") == "s3d/robots/a/alive"
    assert robot_id_from_key("s3d/robots/go1-3/events") == "go1-3"
    with pytest.raises(ValueError):
        robot_id_from_key("other/thing")


def test_settings_from_env():
    s = ZenohSettings.from_env({"S3D_ZENOH_MODE": "client",
                                "S3D_ZENOH_CONNECT": "tcp/127.0.0.1:7447, tcp/127.0.0.1:7448"})
    assert s.mode == "client" and s.connect == ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"]
    assert s.listen == [] and s.multicast_scouting is False
    c = s.config()
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("mode")) == "client"
    assert json.loads(c.get_json("connect/endpoints")) == s.connect
    with pytest.raises(ValueError):
        ZenohSettings(mode="bogus").config()
