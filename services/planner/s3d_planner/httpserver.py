"""uvicorn's HTTP/1.1 protocol with a deadline on the request head (overload: slowloris).

uvicorn has no timeout before a request's headers are complete: a connection that sends nothing, or trickles a
header line now and then, is held for ever, and enough of them exhaust the process's sockets. ``head_deadline(s)``
is ``H11Protocol`` that answers a connection whose first request head is not complete ``s`` seconds after it
opened with 408 ``request_timeout`` (problem+json) and closes it. Later requests on a kept-alive connection are
covered by uvicorn's own ``timeout_keep_alive``; a slow body by ``api/guards.py``.
"""

from __future__ import annotations

import asyncio
import json

from uvicorn.protocols.http.h11_impl import H11Protocol


def _timeout_response(seconds: float) -> bytes:
    body = json.dumps({"type": "https://s3d-owns.dev/problems/request_timeout", "title": "Request timeout",
                       "status": 408, "code": "request_timeout", "instance": "",
                       "detail": f"the request head did not arrive within {seconds:g} s"}).encode()
    return (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/problem+json\r\n"
            b"content-length: " + str(len(body)).encode() + b"\r\nconnection: close\r\n\r\n" + body)


def head_deadline(seconds: float) -> type[H11Protocol]:
    """An ``H11Protocol`` subclass for ``uvicorn.run(http=...)`` with a ``seconds`` deadline on the first head."""

    class HeadDeadlineH11(H11Protocol):
        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._head_timer = self.loop.call_later(seconds, self._head_late)

        def _head_late(self) -> None:
            if self.cycle is None and not self.transport.is_closing():  # no request head parsed yet
                self.transport.write(_timeout_response(seconds))
                self.transport.close()

        def connection_lost(self, exc: Exception | None) -> None:
            self._head_timer.cancel()
            super().connection_lost(exc)

    return HeadDeadlineH11
