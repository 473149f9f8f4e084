"""rsl-rl 5.x ``VecEnv`` adapter over ``Go1WaypointEnv`` (torch CPU tensors, TensorDict observation groups).

Observation groups: ``policy`` (N, OBS_DIM) — the actor's input, the exported policy's input — and ``critic``
(N, CRITIC_DIM) = policy obs + privileged extras (asymmetric actor-critic).
"""

from __future__ import annotations

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from .go1_env import EnvConfig, Go1WaypointEnv


class RslGo1VecEnv(VecEnv):
    """The batched Go1 env as an rsl-rl ``VecEnv``. ``extras["log"]`` carries episode metrics (keys with "/")."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.core = Go1WaypointEnv(cfg)
        self.cfg = cfg
        self.num_envs = cfg.num_envs
        self.num_actions = 12
        self.max_episode_length = self.core.max_episode_length
        self.device = "cpu"
        self.kind_names = list(self.core.curriculum.kinds)

    @property
    def episode_length_buf(self) -> torch.Tensor:  # type: ignore[override]
        return torch.from_numpy(self.core.episode_len)

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.core.episode_len[:] = np.asarray(value.cpu().numpy(), dtype=np.int64)

    def _td(self, obs: np.ndarray, critic: np.ndarray) -> TensorDict:
        return TensorDict(
            {"policy": torch.from_numpy(np.ascontiguousarray(obs)), "critic": torch.from_numpy(critic)},
            batch_size=[self.num_envs],
        )

    def get_observations(self) -> TensorDict:
        obs, critic = self.core.observations()
        return self._td(obs, critic)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        obs, critic, rew, term, trunc, info = self.core.step(actions.detach().cpu().numpy())
        dones = torch.from_numpy((term | trunc).astype(np.int64))
        log: dict[str, torch.Tensor | float] = {f"/rew/{k}": v for k, v in info["reward_terms"].items()}
        ep = info.get("episodes")
        if ep is not None:
            for k in ("success", "fell", "left_tile", "waypoints_reached", "energy_j"):
                log[f"/episode/{k}"] = torch.from_numpy(ep[k])
            for ci, name in enumerate(self.kind_names):
                m = ep["kind"] == ci
                if m.any():
                    log[f"/success/{name}_{ci}"] = torch.from_numpy(ep["success"][m])
        log["/curriculum/mean_level"] = float(self.core.level.mean())
        extras = {"time_outs": torch.from_numpy(trunc.astype(np.float32)), "log": log}
        return self._td(obs, critic), torch.from_numpy(rew), dones, extras

    def close(self) -> None:
        self.core.close()
