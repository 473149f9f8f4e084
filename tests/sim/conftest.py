"""Fixtures: zenoh on 127.0.0.1 (no multicast): a listening test peer (``client``) and its ``endpoint``."""

import pytest

from s3d_shared.zenoh_io import ZenohSettings, open_session
from s3d_sim.service import SimService
from s3d_sim.settings import SimSettings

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


@pytest.fixture
def service(client, endpoint):
    """A running sim service with two robots (``go1-0``, ``go1-1``) holding the stand, connected to ``client``."""
    svc = SimService(SimSettings(sim_robots=2, zenoh_mode="peer", zenoh_connect=endpoint, sim_policy="stand"))
    svc.start()
    yield svc
    svc.stop()
