"""Admission control for ``POST /v1/plans``: a bounded plan queue and cancellation of plans whose client left.

``Admission`` replaces a plain semaphore: at most ``running`` plans at once, at most ``queued`` waiting for a
slot; one more is refused at once with ``QueueFull`` (the router answers 503 ``overloaded`` with
``Retry-After``: the queue ahead of it times the recent median plan time, per slot, rounded up, ≥ 1 s).
``watch_disconnect`` sets an event when the HTTP client goes away, which the planner checks between its phases.
"""

from __future__ import annotations

import asyncio
import math
import statistics
import threading
import time
from collections import deque
from collections.abc import Awaitable, Callable
from types import TracebackType


class QueueFull(Exception):
    """The plan queue is full; ``retry_after_s`` is the suggested wait (whole seconds)."""

    def __init__(self, retry_after_s: int, running: int, queued: int) -> None:
        super().__init__(f"{running} plans running and {queued} queued")
        self.retry_after_s, self.running, self.queued = retry_after_s, running, queued


class Admission:
    """``async with admission:`` waits for one of ``running`` slots, or raises ``QueueFull`` when ``queued``
    requests already wait."""

    def __init__(self, running: int, queued: int) -> None:
        self.max_running, self.max_queued = running, queued
        self._sem = asyncio.Semaphore(running)
        self.running = 0
        self.waiting = 0
        self._recent: deque[float] = deque(maxlen=32)
        self._t0: list[float] = []

    def retry_after_s(self) -> int:
        per = statistics.median(self._recent) if self._recent else 1.0
        return max(1, math.ceil(per * (self.waiting + 1) / self.max_running))

    async def __aenter__(self) -> Admission:
        if self.running >= self.max_running and self.waiting >= self.max_queued:
            raise QueueFull(self.retry_after_s(), self.running, self.waiting)
        self.waiting += 1
        try:
            await self._sem.acquire()
        finally:
            self.waiting -= 1
        self.running += 1
        self._t0.append(time.perf_counter())
        return self

    async def __aexit__(self, et: type[BaseException] | None, e: BaseException | None,
                        tb: TracebackType | None) -> None:
        self.running -= 1
        if self._t0:
            self._recent.append(time.perf_counter() - self._t0.pop(0))
        self._sem.release()

    def report(self) -> dict[str, int]:
        return {"running": self.running, "queued": self.waiting, "max_running": self.max_running,
                "max_queued": self.max_queued}


async def watch_disconnect(is_disconnected: Callable[[], Awaitable[bool]], event: threading.Event,
                           period_s: float = 0.05) -> None:
    """Set ``event`` once ``is_disconnected()`` says the client is gone (polled every ``period_s``)."""
    while not event.is_set():
        if await is_disconnected():
            event.set()
            return
        await asyncio.sleep(period_s)
