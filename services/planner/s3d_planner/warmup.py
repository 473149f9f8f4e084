"""Start-up warm-up: numba loads (or, without a disk cache, compiles: ~10 s on this machine) the planner's kernels
in a daemon thread before the first request needs them."""

from __future__ import annotations

import logging
import threading

from s3d_shared.capability import CapabilitySpec
from s3d_shared.costs.base import EdgeCostModel

log = logging.getLogger("s3d.planner")


def warm_up(cap: CapabilitySpec, models: dict[str, EdgeCostModel]) -> None:
    """Plan once on a small flat map with every model (best effort: a failure is logged, and shows again on a
    real plan)."""
    from s3d_planner.core.planner import PlanQuery, plan
    from s3d_shared.maps import MapCanvas

    tiny = MapCanvas(4.0, 4.0).build("warm-up")
    for model in models.values():
        try:
            plan(tiny, cap, model, PlanQuery(start=(0.5, 0.5, 0.0), goal=(3.5, 3.5), samples=60))
        except Exception:  # noqa: BLE001
            log.exception("planner warm-up plan failed")


def start(cap: CapabilitySpec, models: dict[str, EdgeCostModel]) -> threading.Thread:
    t = threading.Thread(target=warm_up, args=(cap, models), name="planner-warm-up", daemon=True)
    t.start()
    return t
