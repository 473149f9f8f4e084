"""``/v1/maps``: register (JSON, base64 PNG, or a raw ``image/png`` body), list, fetch."""

from __future__ import annotations

from fastapi import APIRouter, Query, Request
from pydantic import ValidationError

from s3d_planner.api.deps import StateDep
from s3d_planner.api.problems import Problem, shown_id
from s3d_planner.api.schemas import MapCreated, MapDetail, MapIn, MapSummary
from s3d_planner.maps import terrain_from
from s3d_shared.terrain import TerrainMap

router = APIRouter(prefix="/v1/maps", tags=["maps"])


#: The body the route reads itself (JSON or raw PNG), documented for /openapi.json.
MAP_BODY = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": {"$ref": "#/components/schemas/MapIn"}},
    "image/png": {"schema": {"type": "string", "format": "binary"}}}}}


@router.post("", status_code=201, response_model=MapCreated, openapi_extra=MAP_BODY)
async def create_map(request: Request, state: StateDep,
                     resolution: float | None = Query(None, ge=0.005, le=1.0), z_min: float | None = None,
                     z_max: float | None = None, origin_x: float = 0.0, origin_y: float = 0.0,
                     name: str = Query("", max_length=100)) -> MapCreated:
    """JSON body (``MapIn``), or a raw PNG (``Content-Type: image/png``) with ``resolution``, ``z_min``, ``z_max``
    query parameters."""
    body = await request.body()
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype == "image/png":
        if resolution is None or z_min is None or z_max is None:
            raise Problem(422, "validation_error", "a PNG map needs resolution, z_min and z_max query parameters")
        terrain = TerrainMap.from_png(body, resolution, z_min, z_max, (origin_x, origin_y), name)
    else:
        try:  # the request guard has bounded the body's size, content type and nesting
            m = MapIn.model_validate_json(body or b"null")
        except ValidationError as exc:
            errs = [{"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"]} for e in exc.errors()]
            raise Problem(422, "validation_error", "; ".join(
                f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in errs[:5]), errors=errs) from None
        terrain = terrain_from(m)
    entry = state.maps.add(terrain)
    return MapCreated(map_id=entry.map_id, summary=entry.summary())


@router.get("", response_model=list[MapSummary])
def list_maps(state: StateDep) -> list[MapSummary]:
    return [m.summary() for m in state.maps.all()]


@router.get("/{map_id}", response_model=MapDetail)
def get_map(map_id: str, state: StateDep) -> MapDetail:
    entry = state.maps.get(map_id)
    if entry is None:
        raise Problem(404, "map_not_found", f"no map with id {shown_id(map_id)}")
    return entry.detail()
