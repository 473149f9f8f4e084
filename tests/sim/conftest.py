"""Fixtures: zenoh on 127.0.0.1 (no multicast): a listening test peer (``client``) and its ``endpoint``."""

import pytest

from s3d_shared.zenoh_io import ZenohSettings, open_session

from .zhelpers import free_port


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def client(endpoint):
    """A zenoh peer that LISTENS on ``endpoint``; the sim under test connects to it."""
    s = open_session(ZenohSettings(mode="peer", listen=[endpoint]))
    yield s
    s.close()
