"""ASGI middleware in front of every route: what a request must be before any route or parser sees it.

In this order, each failure a problem+json answer with a stable code:
1. ``S3D_API_TOKEN`` set → every route but ``/health`` and the live view's static page (``/``, ``/view/…``)
   needs ``Authorization: Bearer <token>`` (401 ``unauthorized``, with ``WWW-Authenticate: Bearer``); compared in
   constant time.
2. The body is at most ``max_body_bytes``, declared or streamed (413 ``body_too_large``), and arrives within
   ``body_timeout_s`` of the request (408 ``request_timeout``: a client trickling a body cannot hold a connection
   and its buffer for ever).
3. A non-empty body has a content type its route takes: JSON (``application/json`` or ``+json``) everywhere, and
   ``image/png`` on ``POST /v1/maps`` (415 ``unsupported_media_type``).
4. A JSON body nests at most ``max_json_depth`` levels (``s3d_shared.jsonguard``, checked on the raw bytes: a
   1000-deep body used to raise RecursionError inside the JSON parser; 422 ``validation_error``).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import time

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from s3d_shared.jsonguard import json_depth

PNG_ROUTES = frozenset({"/v1/maps"})
OPEN_ROUTES = frozenset({"/health", "/", "/view"})
OPEN_PREFIXES = ("/view/",)  # the live view's static files (no data; the page sends the token on API calls)


class RequestGuard:
    """See the module docstring. ``token``: None or "" = no authentication (the loopback default)."""

    def __init__(self, app: ASGIApp, limit: int, max_json_depth: int = 64, token: str | None = None,
                 body_timeout_s: float = 30.0) -> None:
        self.app, self.limit, self.max_depth = app, limit, max_json_depth
        self.token = (token or "").encode() or None
        self.body_timeout_s = body_timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        path = scope.get("path", "")
        open_route = path in OPEN_ROUTES or path.startswith(OPEN_PREFIXES)
        if self.token is not None and not open_route and not self._authorised(headers):
            return await _problem(scope, send, 401, "unauthorized", "this planner needs 'Authorization: Bearer "
                                  "<token>' (S3D_API_TOKEN)", extra_headers=[(b"www-authenticate", b"Bearer")])
        declared = headers.get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            return await _problem(scope, send, 413, "body_too_large", f"request body exceeds {self.limit} bytes")
        chunks: list[bytes] = []
        size = 0
        more = True
        deadline = time.monotonic() + self.body_timeout_s
        while more:
            try:
                msg = await asyncio.wait_for(receive(), max(0.0, deadline - time.monotonic()))
            except TimeoutError:
                return await _problem(scope, send, 408, "request_timeout", "the request body did not arrive within "
                                      f"{self.body_timeout_s:g} s", extra_headers=[(b"connection", b"close")])
            if msg["type"] != "http.request":
                break
            chunks.append(msg.get("body", b""))
            size += len(chunks[-1])
            if size > self.limit:
                return await _problem(scope, send, 413, "body_too_large", f"request body exceeds {self.limit} bytes")
            more = msg.get("more_body", False)
        body = b"".join(chunks)
        if body:
            ctype = headers.get(b"content-type", b"").split(b";")[0].strip().lower()
            is_json = ctype == b"application/json" or ctype.endswith(b"+json")
            if not (is_json or (ctype == b"image/png" and path in PNG_ROUTES)):
                allowed = "application/json" + (" or image/png" if path in PNG_ROUTES else "")
                return await _problem(scope, send, 415, "unsupported_media_type",
                                      f"a request body must be {allowed}")
            if is_json and json_depth(body) > self.max_depth:
                return await _problem(scope, send, 422, "validation_error",
                                      f"JSON nests deeper than {self.max_depth} levels")
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    def _authorised(self, headers: dict[bytes, bytes]) -> bool:
        auth = headers.get(b"authorization", b"")
        scheme, _, cred = auth.partition(b" ")
        return scheme.lower() == b"bearer" and hmac.compare_digest(cred.strip(), self.token or b"")


async def _problem(scope: Scope, send: Send, status: int, code: str, detail: str,
                   extra_headers: list[tuple[bytes, bytes]] | None = None) -> None:
    body = json.dumps({"type": f"https://s3d-owns.dev/problems/{code}", "title": code.replace("_", " ").capitalize(),
                       "status": status, "code": code, "instance": scope.get("path", ""), "detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/problem+json"),
                            (b"content-length", str(len(body)).encode()), *(extra_headers or [])]})
    await send({"type": "http.response.body", "body": body})
