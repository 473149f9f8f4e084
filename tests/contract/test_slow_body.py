"""A client that trickles a request cannot hold a connection for ever (a real uvicorn): past
``S3D_BODY_TIMEOUT_S`` a body, past ``S3D_HEADER_TIMEOUT_S`` a request head (or nothing at all) gets 408
``request_timeout`` (problem+json) and the connection closes; other clients are served meanwhile."""

from __future__ import annotations

import json
import socket
import time

import httpx

from tests.helpers import PlannerProcess


def test_trickled_requests_get_408_and_others_are_served():
    p = PlannerProcess({"S3D_ZENOH_ENABLED": "0", "S3D_DATA_DIR": "off", "S3D_BODY_TIMEOUT_S": "1.5",
                        "S3D_HEADER_TIMEOUT_S": "2"}).start()
    try:
        socks = []
        for sent in [b"POST /v1/plans HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                     b"Content-Length: 1000\r\n\r\n{\"map_id\":"] * 3 + [  # 990 body bytes never come
                     b"GET /health HTTP/1.1\r\nHost: x\r\n", b""]:  # a head never completed; nothing at all
            s = socket.create_connection(("127.0.0.1", p.port), timeout=10)
            s.sendall(sent)
            socks.append(s)
        t0 = time.monotonic()
        assert httpx.get(f"{p.url}/v1/maps", timeout=5).status_code == 200  # served while they wait
        for s in socks:
            raw = b""
            while b"\r\n\r\n" not in raw or not raw.rstrip().endswith(b"}"):
                chunk = s.recv(65536)
                if not chunk:
                    break
                raw += chunk
            head, _, body = raw.partition(b"\r\n\r\n")
            assert head.startswith(b"HTTP/1.1 408"), raw[:200]
            assert b"application/problem+json" in head
            assert json.loads(body)["code"] == "request_timeout"
            s.close()
        assert 1.0 < time.monotonic() - t0 < 6.0
    finally:
        p.stop()
