"""Locomotion policies: the ``Policy`` protocol and the exported MLP actor in a plain ``.npz`` format.

A policy maps observations (N, OBS_DIM) float32 (layout in ``s3d_shared.observation``) to actions (N, 12) float32,
dimensionless; the executor turns an action into joint position targets with the Go1 constants
(``target = default_joint_pos + action_scale · clip(action, ±action_clip)``, values in the file's metadata).

File format (``policy.npz``, loaded with ``allow_pickle=False``; a few hundred kB):
  ``obs_mean`` (D,), ``obs_std`` (D,)   running observation normalisation: x_n = (x − mean) / (std + obs_eps)
  ``w0``, ``b0``, ``w1``, ``b1``, ...    linear layers, ``w_i`` (out, in), ``b_i`` (out,), ELU between layers
  ``meta_json`` ()                        a unicode scalar holding JSON metadata: obs_version, obs_dim, action_dim,
                                          activation, obs_eps, action_scale, action_clip, stage, steps, ...
Inference runs in numpy (no torch, no unpickling).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, BinaryIO, Protocol, runtime_checkable

import numpy as np

from s3d_shared.observation import NUM_JOINTS, OBS_DIM, OBS_VERSION, OBS_VERSIONS

#: Default location of the committed policy, relative to the models/ folder.
POLICY_FILE = "policy/policy.npz"


@runtime_checkable
class Policy(Protocol):
    """What the executor needs from a policy."""

    obs_dim: int
    action_dim: int

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions (N, action_dim) float32 for observations (N, obs_dim) float32."""
        ...

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Clear internal state of the robots in ``mask`` (N,) bool (all when None). No-op for MLPs."""
        ...


def _elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0.0, x, np.expm1(np.minimum(x, 0.0)))


_ACTIVATIONS = {
    "elu": _elu,
    "relu": lambda x: np.maximum(x, 0.0),
    "tanh": np.tanh,
    "identity": lambda x: x,
}


class MLPPolicy:
    """A deterministic MLP actor with observation normalisation, evaluated in numpy (float32)."""

    def __init__(
        self,
        weights: list[np.ndarray],
        biases: list[np.ndarray],
        obs_mean: np.ndarray,
        obs_std: np.ndarray,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.weights = [np.asarray(w, dtype=np.float32) for w in weights]
        self.biases = [np.asarray(b, dtype=np.float32) for b in biases]
        self.obs_mean = np.asarray(obs_mean, dtype=np.float32).reshape(-1)
        self.obs_std = np.asarray(obs_std, dtype=np.float32).reshape(-1)
        self.meta: dict[str, Any] = dict(meta or {})
        self.meta.setdefault("activation", "elu")
        self.meta.setdefault("obs_eps", 1e-2)
        self.meta.setdefault("obs_version", OBS_VERSION)
        self.obs_dim = int(self.weights[0].shape[1])
        self.action_dim = int(self.weights[-1].shape[0])
        self.meta["obs_dim"] = self.obs_dim
        self.meta["action_dim"] = self.action_dim
        if self.obs_mean.shape != (self.obs_dim,) or self.obs_std.shape != (self.obs_dim,):
            raise ValueError("obs_mean/obs_std must have the first layer's input size")
        for a, b in zip(self.weights[:-1], self.weights[1:], strict=True):
            if a.shape[0] != b.shape[1]:
                raise ValueError(f"layer shapes do not chain: {a.shape} -> {b.shape}")
        self._act = _ACTIVATIONS[self.meta["activation"]]
        self._inv_std = (1.0 / (self.obs_std + float(self.meta["obs_eps"]))).astype(np.float32)

    # ---- Policy protocol ----
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions (N, action_dim) float32 for observations (N, obs_dim), clipped to ±``meta["action_clip"]``."""
        x = (np.asarray(obs, dtype=np.float32) - self.obs_mean) * self._inv_std
        n = len(self.weights)
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = x @ w.T + b
            if i < n - 1:
                x = self._act(x)
        clip = self.meta.get("action_clip")
        if clip is not None:
            x = np.clip(x, -float(clip), float(clip))
        return x.astype(np.float32)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """No internal state."""

    # ---- I/O ----
    def save(self, path: str | Path) -> Path:
        """Write the plain ``.npz`` file (see module docstring); returns its path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, np.ndarray] = {"obs_mean": self.obs_mean, "obs_std": self.obs_std}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"w{i}"] = w
            arrays[f"b{i}"] = b
        arrays["meta_json"] = np.array(json.dumps(self.meta, sort_keys=True))
        tmp = p.with_name(p.name + ".tmp.npz")
        np.savez(tmp, **arrays)
        tmp.replace(p)
        return p

    @classmethod
    def load(cls, path: str | Path | BinaryIO) -> MLPPolicy:
        """Load a ``.npz`` written by ``save`` (a path, or an open binary file such as ``io.BytesIO`` of its bytes;
        no pickle); checks the observation layout version."""
        with np.load(path if hasattr(path, "read") else Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["meta_json"]))
            n = sum(1 for k in z.files if k.startswith("w"))
            weights = [z[f"w{i}"] for i in range(n)]
            biases = [z[f"b{i}"] for i in range(n)]
            pol = cls(weights, biases, z["obs_mean"], z["obs_std"], meta)
        if meta.get("obs_version") not in OBS_VERSIONS:
            raise ValueError(f"policy observation layout {meta.get('obs_version')!r} is not one of "
                             f"{', '.join(OBS_VERSIONS)}")
        return pol

    @classmethod
    def from_rsl_rl_state_dict(cls, state: dict[str, Any], meta: dict[str, Any] | None = None) -> MLPPolicy:
        """Build from an rsl-rl ``MLPModel`` actor state dict (tensors or arrays): ``obs_normalizer._mean/_std``
        (absent when normalisation is off) and ``mlp.<i>.weight/bias``."""

        def arr(v: Any) -> np.ndarray:
            return v.detach().cpu().numpy() if hasattr(v, "detach") else np.asarray(v)

        idx = sorted({int(k.split(".")[1]) for k in state if k.startswith("mlp.") and k.endswith(".weight")})
        weights = [arr(state[f"mlp.{i}.weight"]) for i in idx]
        biases = [arr(state[f"mlp.{i}.bias"]) for i in idx]
        d = weights[0].shape[1]
        mean = arr(state["obs_normalizer._mean"]).reshape(-1) if "obs_normalizer._mean" in state else np.zeros(d)
        std = arr(state["obs_normalizer._std"]).reshape(-1) if "obs_normalizer._std" in state else np.ones(d)
        m = dict(meta or {})
        if "obs_normalizer._mean" not in state:
            m["obs_eps"] = 0.0
        return cls(weights, biases, mean, std, m)


class ZeroPolicy:
    """Always outputs zero actions (the robot holds its default pose); a baseline and a test double of the protocol."""

    def __init__(self, obs_dim: int = OBS_DIM, action_dim: int = NUM_JOINTS) -> None:
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.meta: dict[str, Any] = {"obs_version": OBS_VERSION, "kind": "zero"}

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Zeros (N, action_dim)."""
        return np.zeros((np.asarray(obs).shape[0], self.action_dim), dtype=np.float32)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """No internal state."""


def obs_version_of(policy: Any) -> str:
    """The observation layout a policy reads (``meta["obs_version"]``; v1 for a policy without one)."""
    return str((getattr(policy, "meta", None) or {}).get("obs_version", OBS_VERSION))


def policy_path(path: str | Path | None = None) -> Path:
    """``path``, or the committed policy ``models/policy/policy.npz`` (honouring ``S3D_MODELS_DIR``)."""
    if path is not None:
        return Path(path)
    from s3d_shared.capability import models_dir

    return models_dir() / POLICY_FILE


def load_policy(path: str | Path | None = None) -> MLPPolicy:
    """Load the committed policy (``policy_path``'s default) or the one at ``path``."""
    return MLPPolicy.load(policy_path(path))
