"""Fixtures: a free TCP port on 127.0.0.1 and zenoh settings for a listening / connecting pair (no multicast)."""

import socket
import time

import pytest
from s3d_shared.zenoh_io import ZenohSettings, open_session


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred, timeout_s: float = 10.0, period_s: float = 0.02) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period_s)
    return pred()


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def client(endpoint):
    """A zenoh peer that LISTENS on ``endpoint``; the sim under test connects to it."""
    s = open_session(ZenohSettings(mode="peer", listen=[endpoint]))
    yield s
    s.close()
