"""Sim settings from S3D_* environment variables, and the policy resolver."""

import numpy as np
import pytest

from s3d_shared.observation import OBS_DIM
from s3d_shared.policy import MLPPolicy
from s3d_sim.policies import PolicyError, StandPolicy, resolve_policy
from s3d_sim.settings import SimSettings


def test_settings_from_env(monkeypatch):
    monkeypatch.setenv("S3D_SIM_ROBOTS", "3")
    monkeypatch.setenv("S3D_SIM_REALTIME", "2.5")
    monkeypatch.setenv("S3D_ZENOH_MODE", "client")
    monkeypatch.setenv("S3D_ZENOH_CONNECT", "tcp/127.0.0.1:7447,tcp/127.0.0.1:7448")
    s = SimSettings()
    assert s.robot_ids() == ["go1-0", "go1-1", "go1-2"] and s.sim_realtime == 2.5
    z = s.zenoh()
    assert z.mode == "client" and z.connect == ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"]
    assert z.multicast_scouting is False


def test_stand_policy_outputs_zero_actions():
    p = StandPolicy()
    a = p.act(np.ones((3, OBS_DIM), dtype=np.float32))
    assert a.shape == (3, 12) and not a.any()
    with pytest.raises(ValueError):
        p.act(np.ones((3, 5)))


def test_resolve_policy(tmp_path):
    assert isinstance(resolve_policy("stand"), StandPolicy)
    with pytest.raises(PolicyError, match="not found"):
        resolve_policy(str(tmp_path / "missing.npz"))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PolicyError):
        resolve_policy(str(bad))
    pol = MLPPolicy([np.zeros((12, OBS_DIM), np.float32)], [np.zeros(12, np.float32)], np.zeros(OBS_DIM),
                    np.ones(OBS_DIM), {"action_clip": 1.0})
    path = pol.save(tmp_path / "p.npz")
    got = resolve_policy(str(path))
    assert isinstance(got, MLPPolicy) and got.act(np.zeros((1, OBS_DIM), np.float32)).shape == (1, 12)
