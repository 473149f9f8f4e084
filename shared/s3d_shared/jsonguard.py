"""Size and nesting guards for untrusted JSON, checked on the raw bytes before any parser recurses into them.

``check_json(payload, max_bytes, max_depth)`` raises ``JsonGuardError`` (``code``: ``too_large`` | ``too_deep``)
without recursion, so a 2 KB message nested 1000 deep costs a linear scan, not a ``RecursionError`` in
``json.loads`` or pydantic. Brackets inside JSON strings (with escapes) are not counted. Used by the sim on every
zenoh payload and by the planner on every HTTP JSON body.
"""

from __future__ import annotations

import re

import numpy as np

#: Nesting the wire formats need: a map's heights are depth 3 inside a plan message (message → map → rows → row).
DEFAULT_MAX_DEPTH = 32


class JsonGuardError(ValueError):
    """A payload over a guard. ``code``: ``too_large`` or ``too_deep``; ``detail``: a short reason for users."""

    def __init__(self, code: str, detail: str) -> None:
        super().__init__(detail)
        self.code = code
        self.detail = detail


def json_depth(payload: bytes | str) -> int:
    """Deepest ``[``/``{`` nesting of ``payload`` (0 for a scalar); linear and vectorised (a few ms per MB)."""
    data = payload.encode() if isinstance(payload, str) else bytes(payload)
    if b'"' in data:
        data = _STRING.sub(b'""', data)
    arr = np.frombuffer(data, dtype=np.uint8)
    step = np.zeros(arr.shape, dtype=np.int32)
    step[(arr == 0x5B) | (arr == 0x7B)] = 1  # [ {
    step[(arr == 0x5D) | (arr == 0x7D)] = -1  # ] }
    return int(np.cumsum(step).max(initial=0))


_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"?', re.DOTALL)  # a JSON string (or an unterminated tail)


def check_json(payload: bytes | str, max_bytes: int, max_depth: int = DEFAULT_MAX_DEPTH) -> None:
    """Raise ``JsonGuardError`` when ``payload`` is over ``max_bytes`` or nests deeper than ``max_depth``."""
    n = len(payload.encode() if isinstance(payload, str) else payload)
    if n > max_bytes:
        raise JsonGuardError("too_large", f"payload of {n} bytes is over the limit of {max_bytes} bytes")
    if json_depth(payload) > max_depth:
        raise JsonGuardError("too_deep", f"JSON nests deeper than {max_depth} levels")
