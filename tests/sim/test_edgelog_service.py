"""The sim service with ``S3D_SIM_LOG_EDGES``: every execution leaves a cost-data shard of its edges (real zenoh)."""

import threading

import numpy as np

from s3d_shared import maps
from s3d_shared.messages import PlanMessage, RobotEvent
from s3d_shared.zenoh_io import ALL_ALIVE, ALL_EVENTS, decode, plan_key, put_json
from s3d_sim.service import SimService
from s3d_sim.settings import SimSettings

from .zhelpers import wait_for


def test_service_logs_each_execution_as_cost_data(client, endpoint, tmp_path):
    finals: list[RobotEvent] = []
    lock = threading.Lock()

    def on(s):
        ev = decode(s, RobotEvent)
        if ev.final:
            with lock:
                finals.append(ev)

    alive: list[str] = []
    sub = client.declare_subscriber(ALL_EVENTS, on)
    tok = client.liveliness().declare_subscriber(ALL_ALIVE, lambda s: alive.append(str(s.key_expr)), history=True)
    svc = SimService(SimSettings(sim_robots=1, zenoh_mode="peer", zenoh_connect=endpoint, sim_policy="stand",
                                 sim_log_edges=str(tmp_path)))
    svc.start()
    try:
        assert wait_for(lambda: alive, 20)
        msg = PlanMessage(execution_id="exec-log-1", plan_id="p1", robot_id="go1-0", map=maps.flat(4, 4, 0.1).to_json(),
                          policy="stand", trials=2, edge_timeout_base_s=0.5, edge_timeout_per_m_s=0.2,
                          waypoints=[{"x": 1.0, "y": 2.0, "heading": 0.0}, {"x": 1.1, "y": 2.0, "heading": 0.0},
                                     {"x": 2.6, "y": 2.0, "heading": 0.0}])
        put_json(client, msg, plan_key("go1-0"))
        assert wait_for(lambda: _got(finals, lock), 60)
    finally:
        svc.stop()
        sub.undeclare()
        tok.undeclare()
    shards = list((tmp_path / "executions").glob("shard_*_exec-log-1.npz"))
    assert len(shards) == 1
    with np.load(shards[0], allow_pickle=False) as z:
        assert z["patch"].shape == (2, 40, 32) and z["n_trials"].tolist() == [2, 2]
        # the standing robot reaches the 0.1 m waypoint and times out on the 1.5 m edge
        assert z["n_success"][1] == 0 and z["trial_status"][1, 0] == 2  # trial 0 starts on waypoint 0
        assert set(z["trial_status"][1].tolist()) <= {2, 3}  # trial 1 (0.5 m off) may time out on its approach


def _got(finals, lock) -> bool:
    with lock:
        return any(e.execution_id == "exec-log-1" for e in finals)
