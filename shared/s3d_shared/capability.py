"""What the policy can traverse: the capability spec the planner's traversability check uses.

The trainer's ``eval-policy`` measures it and writes ``models/capability.json``; until that file exists the
spec below is a PROVISIONAL guess (``provisional=True``), labelled so wherever it is reported.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

#: Repository root (three levels above this file: shared/s3d_shared/capability.py).
REPO_ROOT = Path(__file__).resolve().parents[2]


def models_dir() -> Path:
    """The models/ folder: ``$S3D_MODELS_DIR`` or ``<repo>/models``."""
    return Path(os.environ.get("S3D_MODELS_DIR", REPO_ROOT / "models"))


class CapabilitySpec(BaseModel):
    """Traversability limits in metres. An edge is traversable when every obstacle on it is within them."""

    model_config = ConfigDict(extra="ignore", frozen=True)

    max_climb_up_m: float = Field(ge=0.0, description="highest step up onto a block")
    max_climb_down_m: float = Field(ge=0.0, description="highest step down off a block")
    max_gap_m: float = Field(ge=0.0, description="widest gap jumped")
    max_hurdle_m: float = Field(ge=0.0, description="highest hurdle crossed (up and down in one edge)")
    step_tolerance_m: float = Field(
        default=0.05, ge=0.0, description="height change treated as flat (the obstacle-avoidance baseline's limit)"
    )
    gap_depth_m: float = Field(default=0.15, gt=0.0, description="a drop below the lower end this deep is a gap")
    # ---- real ground (issue 12): what the planner reads about slopes, stairs and rough ground. Until eval-policy
    # measures them (its report's "real_ground" block), they hold the PROVISIONAL values below and are listed in
    # ``provisional_limits``.
    max_slope_up_deg: float = Field(default=15.0, ge=0.0, le=60.0, description="steepest slope walked up")
    max_slope_down_deg: float = Field(default=15.0, ge=0.0, le=60.0, description="steepest slope walked down")
    max_stair_riser_up_m: float = Field(default=0.10, ge=0.0, description="highest riser in a flight of stairs up")
    max_stair_riser_down_m: float = Field(default=0.10, ge=0.0, description="highest riser in stairs down")
    min_stair_tread_m: float = Field(default=0.25, ge=0.0, description="shortest tread a flight may have")
    max_roughness_m: float = Field(default=0.03, ge=0.0,
                                   description="roughest ground walked: amplitude a of ±a uniform relief")
    max_climb_short_m: float | None = Field(
        default=None, ge=0.0,
        description="highest step up onto a block when the edge ends less than rules.CLIMB_RUN_OUT_M past the "
                    "riser (eval-policy measures it with the edge ending rules.CLIMB_SHORT_RUN_OUT_M past); None: "
                    "not measured, such climbs are held to the other climb limits")
    max_climb_running_m: float | None = Field(
        default=None, ge=0.0,
        description="highest step up onto a block reached walking, as every climb in a plan is (eval-policy's "
                    "climb_running cell); None: not measured, climbs are held to max_climb_up_m")
    max_climb_oblique_m: float | None = Field(
        default=None, ge=0.0,
        description="highest step up crossed more than traversal.OBLIQUE_TOL_DEG off square (eval-policy's "
                    "oblique cell, 25° off square); None: not measured, such climbs are held to the others")
    max_climb_down_oblique_m: float | None = Field(
        default=None, ge=0.0,
        description="highest step down crossed more than traversal.OBLIQUE_TOL_DEG off square (eval-policy's "
                    "oblique step-down cell, 40° off square); None: not measured, held to max_climb_down_m")
    max_climb_steep_m: float | None = Field(
        default=None, ge=0.0,
        description="highest step up crossed more than traversal.STEEP_OBLIQUE_DEG off square (eval-policy's "
                    "climb_steep cell: three terraces crossed 55° off square); None: not measured, such climbs are "
                    "held to the others")
    max_climb_down_steep_m: float | None = Field(
        default=None, ge=0.0,
        description="highest step down crossed more than traversal.STEEP_OBLIQUE_DEG off square (eval-policy's "
                    "climb_down_steep cell: the terraces walked down); None: not measured, held to the others")
    max_gap_oblique_m: float | None = Field(
        default=None, ge=0.0,
        description="widest gap crossed more than traversal.GAP_OBLIQUE_TOL_DEG off square (eval-policy's "
                    "gap_oblique cell, 35° off square); None: not measured, such gaps are held to max_gap_m")
    measured_limits: list[str] = Field(default_factory=list, description="limits measured by eval-policy")
    provisional: bool = True
    source: str = "provisional default (no models/capability.json yet)"

    @property
    def plan_climb_up_m(self) -> float:
        """The highest step up a plan can take: ``max_climb_up_m``, or ``max_climb_running_m`` when lower."""
        run = self.max_climb_running_m
        return self.max_climb_up_m if run is None else min(self.max_climb_up_m, run)

    def without_plan_limits(self) -> CapabilitySpec:
        """The spec with every plan-like climb limit (``PLAN_LIMIT_FIELDS``) unset: climbs held to ``max_climb_up_m``
        and ``max_climb_down_m`` only (the A/B of those limits on the same requests)."""
        return self.model_copy(update=dict.fromkeys(PLAN_LIMIT_FIELDS))

    def report(self) -> dict[str, Any]:
        """The spec as JSON, with ``provisional_limits``: the limits not measured yet (provisional values)."""
        return {**self.model_dump(), "provisional_limits": self.provisional_limits}

    @property
    def provisional_limits(self) -> list[str]:
        """The limit fields eval-policy has not measured (their values are the provisional defaults)."""
        return [k for k in LIMIT_FIELDS if k not in self.measured_limits]


#: Every limit field of the spec (the ones a report can measure).
LIMIT_FIELDS = ("max_climb_up_m", "max_climb_down_m", "max_gap_m", "max_hurdle_m", "max_slope_up_deg",
                "max_slope_down_deg", "max_stair_riser_up_m", "max_stair_riser_down_m", "max_roughness_m")

#: Limits of plan-like cells the planner reads when measured and otherwise leaves out (no provisional value).
PLAN_LIMIT_FIELDS = ("max_climb_short_m", "max_climb_running_m", "max_climb_oblique_m", "max_climb_down_oblique_m",
                     "max_climb_steep_m", "max_climb_down_steep_m", "max_gap_oblique_m")


PROVISIONAL = CapabilitySpec(
    max_climb_up_m=0.20,
    max_climb_down_m=0.30,
    max_gap_m=0.30,
    max_hurdle_m=0.15,
    provisional=True,
)


def load_capability(path: str | Path | None = None) -> CapabilitySpec:
    """The measured spec from ``models/capability.json`` if present, else ``PROVISIONAL``."""
    p = Path(path) if path is not None else models_dir() / "capability.json"
    if not p.is_file():
        return PROVISIONAL
    obj: dict[str, Any] = json.loads(p.read_text())
    obj.setdefault("provisional", False)
    obj.setdefault("source", str(p))
    real = obj.get("real_ground") or {}
    for k in LIMIT_FIELDS + PLAN_LIMIT_FIELDS:  # eval-policy's real-ground block: a measured limit (None = not even
        if k in real and k not in obj:  # the smallest size)
            obj[k] = real[k] if real[k] is not None else 0.0
    obj["measured_limits"] = [k for k in LIMIT_FIELDS + PLAN_LIMIT_FIELDS if k in obj]
    return CapabilitySpec.model_validate(obj)
