"""TerrainMap: image convention, world<->cell, JSON/PNG round trips, clear errors."""

import io

import numpy as np
import pytest
from PIL import Image

from s3d_shared.maps import MapCanvas, builtin_maps
from s3d_shared.terrain import MapError, TerrainMap


def asym_map() -> TerrainMap:
    # 4 rows x 6 cols at 0.5 m; one raised cell at the top-right (largest y, largest x)
    h = np.zeros((4, 6), np.float32)
    h[0, 5] = 1.0
    return TerrainMap(h, 0.5, (10.0, 20.0))


def test_image_convention_and_lookup():
    m = asym_map()
    assert m.extent == (10.0, 13.0, 20.0, 22.0)
    x, y = m.cell_centre(0, 5)
    assert (float(x), float(y)) == (12.75, 21.75)
    assert m.height_at(12.9, 21.9) == pytest.approx(1.0)
    assert m.height_at(10.1, 20.1) == pytest.approx(0.0)
    r, c = m.world_to_cell(np.array([10.01, 12.99]), np.array([21.99, 20.01]))
    assert r.tolist() == [0, 3] and c.tolist() == [0, 5]
    assert m.height_at(9.0, 21.0, outside=-7.0) == pytest.approx(-7.0)
    assert not bool(m.contains(13.0, 21.0)) and bool(m.contains(12.99, 21.0))


def test_json_round_trip():
    m = asym_map()
    m2 = TerrainMap.from_json(m.to_json())
    assert np.array_equal(m.heights, m2.heights) and m2.origin == m.origin and m2.resolution == m.resolution


@pytest.mark.parametrize("bits", [8, 16])
def test_png_decoding(bits):
    arr = np.array([[0, 0, 0], [0, 255 if bits == 8 else 65535, 0]], dtype=np.uint8 if bits == 8 else np.uint16)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    m = TerrainMap.from_png(buf.getvalue(), 0.1, -1.0, 1.0)
    assert m.heights[1, 1] == pytest.approx(1.0) and m.heights[0, 0] == pytest.approx(-1.0)


def test_png_round_trip_builtin():
    m = builtin_maps()["min_energy"]
    png, lo, hi = m.to_png()
    m2 = TerrainMap.from_png(png, m.resolution, lo, hi)
    assert np.abs(m2.heights - m.heights).max() < 1e-4


@pytest.mark.parametrize("obj,msg", [
    ({"resolution": 0.1}, "missing heights"),
    ({"resolution": 0.1, "heights": [[0, 0], [0]]}, "same length"),
    ({"resolution": 0.1, "heights": [[0, "a"], [0, 0]]}, "numbers"),
    ({"resolution": 0.0, "heights": [[0, 0], [0, 0]]}, "resolution"),
    ({"resolution": 0.1, "heights": [[0, float("inf")], [0, 0]]}, "infinite"),
    ({"resolution": 0.1, "heights": [[None, None], [None, None]]}, "every height is unknown"),
    ({"resolution": 0.1, "heights": [[0, True], [0, 0]]}, "numbers"),
    ({"resolution": 0.1, "heights": [[0]]}, "2x2"),
])
def test_invalid_maps_raise_clear_errors(obj, msg):
    with pytest.raises(MapError, match=msg):
        TerrainMap.from_json(obj)


def test_too_large_and_bad_png():
    with pytest.raises(MapError) as e:
        TerrainMap(np.zeros((1001, 1000), np.float32), 0.05)
    assert e.value.code == "map_too_large"
    with pytest.raises(MapError, match="PNG"):
        TerrainMap.from_png(b"not an image", 0.1, 0, 1)
    rgb = io.BytesIO()
    Image.fromarray(np.zeros((2, 2, 3), np.uint8)).save(rgb, format="PNG")
    with pytest.raises(MapError, match="grayscale"):
        TerrainMap.from_png(rgb.getvalue(), 0.1, 0, 1)


def test_canvas_rect_in_world_coordinates():
    m = MapCanvas(2.0, 1.0, 0.1).rect(1.0, 1.5, 0.0, 0.5, 0.3).build("t")
    assert m.height_at(1.25, 0.25) == pytest.approx(0.3)
    assert m.height_at(1.25, 0.75) == pytest.approx(0.0)
    assert m.height_at(0.95, 0.25) == pytest.approx(0.0)


def test_unknown_cells_from_nan_null_and_png_alpha():
    import io

    from PIL import Image

    t = TerrainMap.from_json({"resolution": 0.1, "heights": [[0.0, None, 0.5], [0.0, 0.0, 0.5]]})
    assert t.unknown_cells == 1 and t.unknown[0, 1] and np.isfinite(t.heights).all()
    assert t.heights[0, 1] in (0.0, 0.5)  # the nearest known cell's height
    assert t.to_json()["heights"][0] == [0.0, None, 0.5]  # unknown stays unknown on the way out
    walls = t.with_unknown_as_walls()
    assert walls.heights[0, 1] == 2.5 and walls.unknown is None  # 2 m above the highest known cell
    assert t.with_unknown_known().heights[0, 1] == t.heights[0, 1] and t.with_unknown_known().unknown is None
    arr = np.zeros((3, 4, 2), np.uint8)
    arr[..., 0], arr[..., 1] = 128, 255
    arr[1, 2, 1] = 0  # alpha 0: unknown
    buf = io.BytesIO()
    Image.fromarray(arr, mode="LA").save(buf, format="PNG")
    p = TerrainMap.from_png(buf.getvalue(), 0.1, 0.0, 1.0)
    assert p.unknown_cells == 1 and p.unknown[1, 2]
    assert TerrainMap(np.array([[0, np.nan], [0, 0]], np.float32), 0.1).unknown_cells == 1
