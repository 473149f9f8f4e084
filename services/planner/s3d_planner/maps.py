"""Maps from their wire form (``POST /v1/maps`` and a plan request's inline ``map``)."""

from __future__ import annotations

import base64
import binascii

from s3d_planner.api.schemas import MapIn
from s3d_shared.terrain import MapError, TerrainMap


def terrain_from(m: MapIn) -> TerrainMap:
    """A validated TerrainMap from the wire form (``heights`` rows or a base64 PNG); raises ``MapError``."""
    if m.heights is not None:
        return TerrainMap.from_json({"resolution": m.resolution, "origin": list(m.origin), "heights": m.heights,
                                     "name": m.name})
    try:
        data = base64.b64decode(m.png_base64 or "", validate=True)
    except (binascii.Error, ValueError):
        raise MapError("png_base64 is not valid base64") from None
    return TerrainMap.from_png(data, m.resolution, float(m.z_min), float(m.z_max), m.origin, m.name)
