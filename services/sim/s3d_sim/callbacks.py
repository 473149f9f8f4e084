"""Small helpers for the executor's callbacks (no heavy imports: the sim service loads this at start)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def combine(*callbacks: Callable[[Any], None] | None) -> Callable[[Any], None] | None:
    """One callback that calls each non-None callback in turn (None when there are none)."""
    fns = [c for c in callbacks if c is not None]
    if not fns:
        return None

    def call(x: Any) -> None:
        for f in fns:
            f(x)

    return call
