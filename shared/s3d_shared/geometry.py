"""Planar geometry helpers. Angles in radians, headings from +x counter-clockwise, wrapped to (-π, π]."""

from __future__ import annotations

from typing import Any

import numpy as np


def wrap_angle(a: Any) -> np.ndarray:
    """Wrap angles to (-π, π]."""
    a = np.asarray(a, dtype=np.float64)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def heading_of(x0: Any, y0: Any, x1: Any, y1: Any) -> np.ndarray:
    """Heading (rad) of the segment from (x0, y0) to (x1, y1)."""
    return np.arctan2(np.asarray(y1) - np.asarray(y0), np.asarray(x1) - np.asarray(x0))


def to_local(px: Any, py: Any, x: Any, y: Any, heading: Any) -> tuple[np.ndarray, np.ndarray]:
    """World points (px, py) in the frame of a robot at (x, y) facing ``heading``: (forward, left) in metres."""
    dx = np.asarray(px) - np.asarray(x)
    dy = np.asarray(py) - np.asarray(y)
    c, s = np.cos(heading), np.sin(heading)
    return c * dx + s * dy, -s * dx + c * dy


def to_world(fx: Any, ly: Any, x: Any, y: Any, heading: Any) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame (forward, left) offsets to world (x, y) for a robot at (x, y) facing ``heading``."""
    c, s = np.cos(heading), np.sin(heading)
    fx = np.asarray(fx)
    ly = np.asarray(ly)
    return np.asarray(x) + c * fx - s * ly, np.asarray(y) + s * fx + c * ly
