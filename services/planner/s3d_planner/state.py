"""What the planner service holds while it runs: settings, capability spec, cost models, stores, executions."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any

from s3d_planner.admission import Admission
from s3d_planner.executions import ExecutionManager
from s3d_planner.persist import Persistence
from s3d_planner.replan import make_replanner
from s3d_planner.settings import PlannerSettings
from s3d_planner.store import MapStore, PlanStore
from s3d_shared.capability import CapabilitySpec, load_capability, models_dir
from s3d_shared.costs.analytical import AnalyticalCostModel
from s3d_shared.costs.base import EdgeCostModel
from s3d_shared.costs.predicted import PredictedCostModel
from s3d_shared.zenoh_io import ZenohSettings


def policy_info() -> dict[str, Any]:
    """The committed policy's card (``models/policy/card.json``), or that there is none yet."""
    card = models_dir() / "policy" / "card.json"
    if card.is_file():
        return {"present": True, **json.loads(card.read_text())}
    return {"present": False, "detail": "no trained policy committed yet (models/policy/card.json missing)"}


@dataclass
class PlannerState:
    settings: PlannerSettings
    capability: CapabilitySpec
    models: dict[str, EdgeCostModel]
    maps: MapStore
    plans: PlanStore
    executions: ExecutionManager
    plan_slots: Admission
    started_at: float
    persist: Persistence | None = None

    @classmethod
    def create(cls, settings: PlannerSettings) -> PlannerState:
        import torch

        torch.set_num_threads(settings.torch_threads)
        cap = load_capability()
        analytical = AnalyticalCostModel.load(cap=cap)
        predicted = PredictedCostModel.load()
        zs = ZenohSettings.from_env() if settings.zenoh_enabled else None
        persist = Persistence.open(settings.data_dir, settings.data_max_bytes,
                                   settings.data_max_age_days * 86400.0 if settings.data_max_age_days > 0 else None)
        persist.prune()
        persist.interrupt_running()  # their events went to the process that stopped: they can never end now
        state = cls(settings=settings, capability=cap, models={"analytical": analytical, "predicted": predicted},
                   maps=MapStore(cap, settings.max_user_maps, persist, settings.max_user_cells,
                                 settings.max_inline_cells, settings.max_cache_mb * 2**20,
                                 settings.map_cache_mb * 2**20),
                   plans=PlanStore(settings.max_plans, persist),
                   executions=ExecutionManager(zs, settings.robot_alive_timeout_s, settings.max_executions,
                                               persist=persist),
                   plan_slots=Admission(settings.max_concurrent_plans, settings.max_queued_plans),
                   started_at=time.time(),
                   persist=persist)
        state.executions.replanner = make_replanner(state)  # closed-loop executions replan on this state
        return state

    def health(self) -> dict[str, Any]:
        """``GET /health``: up since when, how many maps, whether zenoh can reach robots now (``zenoh``: enabled,
        mode, routers and peers connected, ``connected``), the spec's status. ``status`` is ``degraded`` while zenoh
        is enabled but not connected (e.g. the router is down)."""
        z = self.executions.zenoh_status()
        return {"status": "degraded" if z["enabled"] and not z["connected"] else "ok",
                "uptime_s": time.time() - self.started_at, "maps": len(self.maps.all()), "zenoh": z,
                "events": self.executions.event_counts(),
                "persistence": {"durable": self.persist is not None and self.persist.durable},
                "capability_provisional": self.capability.provisional}

    def models_info(self) -> dict[str, Any]:
        return {"cost_models": {k: m.info() for k, m in self.models.items()},
                "capability": self.capability.report(),
                "policy": policy_info()}
