"""Done-when check: 10 robots in one sim process publish 50 Hz state (paced at real time) with no drops."""

import threading
import time

from s3d_shared import maps
from s3d_shared.messages import PlanMessage, RobotEvent, RobotState
from s3d_shared.zenoh_io import (
    ALL_ALIVE,
    ALL_EVENTS,
    ALL_STATES,
    decode,
    plan_key,
    put_json,
)
from s3d_sim.service import SimService
from s3d_sim.settings import SimSettings

from .zhelpers import wait_for


def test_ten_robots_50hz_no_dropped_state(client, endpoint):
    n, sim_s = 10, 1.0
    states: dict[str, list[RobotState]] = {}
    finals: dict[str, RobotEvent] = {}
    lock = threading.Lock()

    def on_state(s):
        st = decode(s, RobotState)
        if st.status == "executing":
            with lock:
                states.setdefault(st.robot_id, []).append(st)

    def on_event(s):
        ev = decode(s, RobotEvent)
        if ev.final:
            with lock:
                finals[ev.robot_id] = ev

    subs = [client.declare_subscriber(ALL_STATES, on_state), client.declare_subscriber(ALL_EVENTS, on_event)]
    svc = SimService(SimSettings(sim_robots=n, sim_realtime=1.0, zenoh_connect=endpoint, sim_policy="stand"))
    alive: set[str] = set()
    subs.append(client.liveliness().declare_subscriber(ALL_ALIVE, lambda s: alive.add(str(s.key_expr)), history=True))
    svc.start()
    try:
        assert wait_for(lambda: len(alive) == n)
        flat = maps.flat(4, 4, 0.1).to_json()
        t_sent = time.time()  # no execution can start before its plan is sent: the pacer's origin is later
        for i in range(n):
            put_json(client, PlanMessage(
                execution_id=f"t{i}", robot_id=f"go1-{i}", map=flat, policy="stand", start_offset_m=0.0,
                waypoints=[{"x": 1.0, "y": 2.0, "heading": 0.0}, {"x": 3.0, "y": 2.0, "heading": 0.0}],
                edge_timeout_base_s=sim_s, edge_timeout_per_m_s=0.0), plan_key(f"go1-{i}"))
        assert wait_for(lambda: len(finals) == n, timeout_s=30)
    finally:
        svc.stop()
        for s in subs:
            s.undeclare()
    with lock:
        assert set(states) == {f"go1-{i}" for i in range(n)}
        for rid, lst in states.items():
            seqs = [s.seq for s in lst]
            assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), f"{rid} dropped state"
            # every control step of the execution: approach step + timeout after sim_s
            assert len(lst) == round(finals[rid].time_s / 0.02), rid
            assert [round(s.sim_time_s / 0.02) for s in lst] == list(range(1, len(lst) + 1))
            # paced at real time: never ahead of the wall clock since the plan was sent (a loaded machine may
            # publish the first states late and catch up, so the first state is not the origin), and not far behind
            assert lst[-1].stamp - t_sent > lst[-1].sim_time_s - 0.01, rid
            sim_span = lst[-1].sim_time_s - lst[0].sim_time_s
            assert lst[-1].stamp - lst[0].stamp < sim_span + 1.0, rid
