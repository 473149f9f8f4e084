"""The plain-format policy (s3d_shared.policy): save/load without pickle, clipping, rsl-rl actor equivalence."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from s3d_shared.observation import OBS_DIM, OBS_VERSION
from s3d_shared.policy import MLPPolicy, Policy, ZeroPolicy


def _random_policy(rng, clip=None):
    dims = [OBS_DIM, 16, 8, 12]
    w = [rng.standard_normal((b, a)).astype(np.float32) * 0.3 for a, b in zip(dims[:-1], dims[1:])]
    b = [rng.standard_normal(d).astype(np.float32) * 0.1 for d in dims[1:]]
    meta = {"action_clip": clip} if clip else {}
    return MLPPolicy(w, b, rng.standard_normal(OBS_DIM), rng.uniform(0.5, 2.0, OBS_DIM), meta)


def test_save_load_roundtrip_without_pickle(tmp_path):
    rng = np.random.default_rng(0)
    pol = _random_policy(rng)
    p = pol.save(tmp_path / "p.npz")
    with np.load(p, allow_pickle=False) as z:  # plain arrays only
        assert {"obs_mean", "obs_std", "w0", "b0", "meta_json"} <= set(z.files)
    back = MLPPolicy.load(p)
    obs = rng.standard_normal((5, OBS_DIM)).astype(np.float32)
    assert np.allclose(back.act(obs), pol.act(obs), atol=1e-6)
    assert back.meta["obs_version"] == OBS_VERSION and back.obs_dim == OBS_DIM and back.action_dim == 12
    assert isinstance(back, Policy) and isinstance(ZeroPolicy(), Policy)
    assert p.stat().st_size < 5_000_000


def test_wrong_layout_version_is_rejected(tmp_path):
    pol = _random_policy(np.random.default_rng(1))
    pol.meta["obs_version"] = "other"
    p = pol.save(tmp_path / "p.npz")
    with pytest.raises(ValueError):
        MLPPolicy.load(p)


def test_action_clip():
    pol = _random_policy(np.random.default_rng(2), clip=0.5)
    a = pol.act(np.random.default_rng(3).standard_normal((50, OBS_DIM)) * 10)
    assert a.shape == (50, 12) and np.abs(a).max() <= 0.5 + 1e-7 and np.abs(a).max() > 0.4


def test_matches_rsl_rl_mlp_model():
    from rsl_rl.models import MLPModel

    torch.manual_seed(0)
    obs = TensorDict({"policy": torch.randn(64, OBS_DIM) * 3 + 1}, batch_size=[64])
    m = MLPModel(obs, {"actor": ["policy"]}, "actor", 12, hidden_dims=[32, 16], activation="elu",
                 obs_normalization=True, distribution_cfg={"class_name": "GaussianDistribution", "init_std": 1.0})
    m.train()
    m.update_normalization(obs)  # non-trivial normaliser statistics
    m.eval()
    with torch.no_grad():
        ref = m(obs).numpy()
    pol = MLPPolicy.from_rsl_rl_state_dict(m.state_dict())
    assert np.allclose(pol.act(obs["policy"].numpy()), ref, atol=1e-5)
    assert not np.allclose(pol.obs_mean, 0.0)
