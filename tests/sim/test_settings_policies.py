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


def test_resolve_policy_operator_default_may_be_a_path(tmp_path):
    assert isinstance(resolve_policy("stand"), StandPolicy)
    with pytest.raises(PolicyError, match="default policy"):
        resolve_policy(None, default=str(tmp_path / "missing.npz"))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PolicyError):
        resolve_policy(None, default=str(bad))
    pol = MLPPolicy([np.zeros((12, OBS_DIM), np.float32)], [np.zeros(12, np.float32)], np.zeros(OBS_DIM),
                    np.ones(OBS_DIM), {"action_clip": 1.0})
    path = pol.save(tmp_path / "p.npz")
    got = resolve_policy(None, default=str(path))
    assert isinstance(got, MLPPolicy) and got.act(np.zeros((1, OBS_DIM), np.float32)).shape == (1, 12)


def test_message_policy_names_only_with_one_uniform_error(tmp_path, monkeypatch):
    """A plan message names a policy; a host path is refused, and a missing file, an unloadable file and a path
    all give the same message (it must not tell whether a file exists)."""
    monkeypatch.setenv("S3D_MODELS_DIR", str(tmp_path))
    pol = MLPPolicy([np.zeros((12, OBS_DIM), np.float32)], [np.zeros(12, np.float32)], np.zeros(OBS_DIM),
                    np.ones(OBS_DIM), {"action_clip": 1.0})
    (tmp_path / "mine").mkdir()
    pol.save(tmp_path / "mine" / "policy.npz")
    assert isinstance(resolve_policy("mine"), MLPPolicy)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "policy.npz").write_bytes(b"not a zip")
    real_file = tmp_path / "mine" / "policy.npz"
    messages = set()
    for name in ("missing", "broken", str(real_file), "/etc/passwd", "../mine"):
        with pytest.raises(PolicyError) as ei:
            resolve_policy(name)
        messages.add(str(ei.value).replace(name, "NAME"))
    assert len({m.split(" is not available")[1] for m in messages}) == 1
    assert all(str(tmp_path) not in m and "/etc" not in m for m in messages)


@pytest.mark.parametrize("name,label", [("default", "default"), ("trot", "trot"), ("policy-next", "policy-next"),
                                        ("models/policy-next/policy.npz", "policy-next"),
                                        ("/tmp/policy-next-60M.npz", "policy-next-60M"), ("policy.npz", "policy")])
def test_policy_labels_the_benches_print(name, label):
    from s3d_sim.policies import policy_label

    assert policy_label(name) == label
