"""The sim service's refusals on real zenoh (127.0.0.1, multicast off): a plan addressed to another robot, and an
execution that crashes inside the executor — each gives one final ``error`` event on the receiving robot's events
key, and the robot keeps serving plans afterwards."""

import numpy as np

from s3d_shared.observation import OBS_DIM, OBS_VERSION
from s3d_shared.policy import MLPPolicy
from s3d_shared.zenoh_io import plan_key, put_json
from s3d_sim.service import SimService
from s3d_sim.settings import SimSettings

from .test_service import Collector, plan
from .zhelpers import wait_for


def test_a_plan_for_another_robot_is_refused(client, service):
    col = Collector(client)
    assert wait_for(lambda: len({k for k, _ in col.alive}) == 2)
    put_json(client, plan("misaddressed", robot="go1-1"), plan_key("go1-0"))  # go1-1's plan on go1-0's key
    assert wait_for(lambda: col.final("misaddressed") is not None)
    evs = col.of("misaddressed")
    assert [e.kind for e in evs] == ["error"]  # nothing was executed, by either robot
    err = evs[0]
    assert err.robot_id == "go1-0" and err.final and err.success is False and err.plan_id == "p1"
    assert "go1-1" in err.message and "go1-0" in err.message
    put_json(client, plan("after", robot="go1-0"), plan_key("go1-0"))  # the robot still works
    assert wait_for(lambda: col.final("after") is not None)
    assert col.final("after").kind == "timeout"


def test_an_executor_crash_is_reported_and_the_robot_survives(client, endpoint, tmp_path):
    """The operator's default policy loads but answers 5 actions instead of 12: the executor raises mid-run; the
    worker reports an internal error for that execution and takes the next plan."""
    rng = np.random.default_rng(0)
    bad = MLPPolicy([rng.normal(size=(5, OBS_DIM))], [np.zeros(5)], np.zeros(OBS_DIM), np.ones(OBS_DIM),
                    {"obs_version": OBS_VERSION}).save(tmp_path / "five_actions.npz")
    svc = SimService(SimSettings(sim_robots=1, zenoh_mode="peer", zenoh_connect=endpoint, sim_policy=str(bad)))
    svc.start()
    try:
        col = Collector(client)
        assert wait_for(lambda: len(col.alive) >= 1)
        put_json(client, plan("crash", policy=None), plan_key("go1-0"))
        assert wait_for(lambda: col.final("crash") is not None)
        err = col.final("crash")
        assert err.kind == "error" and err.success is False and err.robot_id == "go1-0"
        assert err.message.startswith("internal error") and "ValueError" in err.message
        put_json(client, plan("next", policy="stand"), plan_key("go1-0"))
        assert wait_for(lambda: col.final("next") is not None)
        assert col.final("next").kind == "timeout" and svc.workers[0].is_alive()
    finally:
        svc.stop()
