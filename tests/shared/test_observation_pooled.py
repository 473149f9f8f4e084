"""The v2 scan (``s3d-obs-v2``): each scandot reads the highest cell around it, so a bar thinner than the 0.15 m
scan spacing is seen from every position, not two of every three; v1 stays the default and is unchanged."""

import numpy as np
import pytest

from s3d_shared.executor import ExecConfig, execute_plan
from s3d_shared.maps import MapCanvas
from s3d_shared.observation import (
    OBS_DIM,
    OBS_VERSION,
    OBS_VERSION_POOLED,
    SCAN_SLICE,
    height_scan,
    scan_pool_cells,
    scan_surface,
)
from s3d_shared.policy import MLPPolicy, obs_version_of
from s3d_shared.terrain import TerrainMap

BAR_M = 0.3


def thin_bar() -> TerrainMap:
    """A 0.3 m high, 0.1 m thick bar across a 6 × 3 m map at x = 3.0-3.1 m."""
    return MapCanvas(6.0, 3.0).rect(3.0, 3.1, 0.0, 3.0, BAR_M).build("thin_bar")


def seen(t: TerrainMap, x: np.ndarray, version: str) -> np.ndarray:
    """(N,) bool: does any scandot of a robot at (x, 1.5), yaw 0, base 0.3 m up, read the bar?"""
    pos = np.stack([x, np.full_like(x, 1.5), np.full_like(x, 0.3)], axis=1)
    scan = height_scan(t, pos, np.zeros(len(x)), version=version)
    return (scan < -BAR_M + 0.05).any(axis=1)  # base_z − bar − offset = −0.3


def test_pool_half_width_covers_one_scan_spacing():
    assert scan_pool_cells(0.05) == 1  # 3 cells = 0.15 m
    assert scan_pool_cells(0.1) == 1  # 0.3 m: 1 cell (0.1 m) would leave gaps
    assert scan_pool_cells(0.02) == 4  # 9 cells = 0.18 m
    assert scan_pool_cells(0.15) == 0 and scan_pool_cells(0.2) == 0
    for res in (0.02, 0.03, 0.05, 0.07, 0.1):
        r = scan_pool_cells(res)
        assert (2 * r + 1) * res >= 0.15 - 1e-9 and (r == 0 or (2 * r - 1) * res < 0.15)


def test_the_v1_scan_misses_a_thin_bar_from_a_third_of_the_positions_v2_from_none():
    t = thin_bar()
    x = np.arange(1.9, 2.6, 0.005)  # the bar is 0.4-1.2 m ahead: inside the scan's forward reach
    v1, v2 = seen(t, x, OBS_VERSION), seen(t, x, OBS_VERSION_POOLED)
    assert 0.25 < 1.0 - v1.mean() < 0.4
    assert v2.all()


def test_scan_surface_takes_the_highest_cell_within_one_and_keeps_the_grid():
    h = np.zeros((6, 7), np.float32)
    h[2, 3] = 0.4
    h[5, 6] = 0.2  # a corner: the window is cut by the border
    t = TerrainMap(h, 0.05, (1.0, 2.0), name="m")
    s = scan_surface(t)
    assert s.heights.shape == h.shape and s.resolution == t.resolution and s.origin == t.origin
    assert np.array_equal(s.heights[1:4, 2:5], np.full((3, 3), 0.4, np.float32))
    assert s.heights[0, 3] == 0.0 and s.heights[2, 5] == 0.0  # beyond one cell: unchanged
    assert np.array_equal(s.heights[4:, 5:], np.full((2, 2), 0.2, np.float32)) and s.heights[3, 6] == 0.0
    assert np.array_equal(t.heights, h)  # the map itself is untouched
    assert scan_surface(t) is s  # cached on the map


def test_v1_is_the_default_and_unknown_versions_are_refused():
    t = thin_bar()
    pos, yaw = np.array([[2.2, 1.5, 0.3]]), np.zeros(1)
    assert np.array_equal(height_scan(t, pos, yaw), height_scan(t, pos, yaw, version=OBS_VERSION))
    with pytest.raises(ValueError, match="s3d-obs-v2"):
        height_scan(t, pos, yaw, version="s3d-obs-v9")


class Recorder:
    """Stands (zero action) and keeps every observation; its layout is ``meta["obs_version"]``."""

    def __init__(self, version: str | None) -> None:
        self.obs_dim, self.action_dim = OBS_DIM, 12
        self.meta = {} if version is None else {"obs_version": version}
        self.seen: list[np.ndarray] = []

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.seen.append(obs.copy())
        return np.zeros((obs.shape[0], 12), np.float32)

    def reset(self, mask=None) -> None:
        pass


def test_the_executor_builds_the_layout_the_policy_was_trained_on():
    """A robot standing where v1's scandots straddle the bar (x = 2.225: dots at 2.975 and 3.125, the bar's cells
    3.0-3.1) sees nothing in v1 and the bar in v2; a policy without a version reads v1."""
    t = thin_bar()
    wp = [(2.225, 1.5, 0.0), (4.0, 1.5, 0.0)]
    cfg = ExecConfig(trials=1, settle_s=0.1, start_offset_m=0.0, approach=False)
    scans = {}
    for v in (None, OBS_VERSION, OBS_VERSION_POOLED):
        pol = Recorder(v)
        steps = iter(range(3))
        execute_plan(t, wp, pol, cfg, should_stop=lambda it=steps: next(it, None) is None)
        scans[v] = pol.seen[0][0, SCAN_SLICE]
    assert np.array_equal(scans[None], scans[OBS_VERSION])
    assert scans[OBS_VERSION].min() > -0.2  # no dot on the bar
    assert scans[OBS_VERSION_POOLED].min() < -0.25  # the bar, 0.3 m above the ground


def test_policies_of_either_layout_load_and_say_which(tmp_path):
    rng = np.random.default_rng(0)
    dims = [OBS_DIM, 8, 12]
    w = [rng.standard_normal((b, a)).astype(np.float32) for a, b in zip(dims[:-1], dims[1:], strict=True)]
    b = [np.zeros(d, np.float32) for d in dims[1:]]
    for v in (OBS_VERSION, OBS_VERSION_POOLED):
        p = MLPPolicy(w, b, np.zeros(OBS_DIM), np.ones(OBS_DIM), {"obs_version": v}).save(tmp_path / f"{v}.npz")
        assert obs_version_of(MLPPolicy.load(p)) == v
    assert obs_version_of(MLPPolicy(w, b, np.zeros(OBS_DIM), np.ones(OBS_DIM))) == OBS_VERSION
    assert obs_version_of(object()) == OBS_VERSION
