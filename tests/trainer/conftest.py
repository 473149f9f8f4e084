"""Small configs for the trainer smoke tests (never real training)."""

from dataclasses import replace

import pytest

from s3d_trainer.env.go1_env import EnvConfig
from s3d_trainer.env.terrains import TerrainConfig
from s3d_trainer.stages import StageConfig, stage_config


def tiny_env(num_envs: int = 8, **kw) -> EnvConfig:
    base = stage_config(1, num_envs).env
    return replace(base, num_envs=num_envs, nthread=1,
                   terrain=TerrainConfig(columns=("flat", "block_up", "gap", "wall"), n_levels=2, seed=0), **kw)


@pytest.fixture
def make_env_cfg():
    """Factory of tiny env configs: ``make_env_cfg(num_envs, **overrides)``."""
    return tiny_env


@pytest.fixture
def tiny_stage() -> StageConfig:
    return replace(stage_config(1, 16), env=tiny_env(16), num_steps_per_env=8, actor_hidden=(32, 16),
                   critic_hidden=(32, 16), num_learning_epochs=1, num_mini_batches=2)
