"""The trainer's observation layout follows the stage config (stage V: the pooled scan, ``s3d-obs-v2``) into the
env's observations, the exported policy and the card."""

import json
from dataclasses import replace

import numpy as np

from s3d_shared.go1 import constants as C
from s3d_shared.observation import OBS_VERSION, OBS_VERSION_POOLED, build_observation
from s3d_shared.policy import MLPPolicy
from s3d_trainer.env.go1_env import Go1WaypointEnv
from s3d_trainer.env.terrains import TerrainConfig
from s3d_trainer.stages import stage_config
from s3d_trainer.train import Trainer


def test_stage_five_reads_the_pooled_scan_and_the_earlier_stages_the_point_scan():
    assert stage_config(5, 8).env.obs_version == OBS_VERSION_POOLED
    assert all(stage_config(s, 8).env.obs_version == OBS_VERSION for s in (1, 2, 3, 4))


def test_the_env_observes_in_its_configured_layout(make_env_cfg):
    for version in (OBS_VERSION, OBS_VERSION_POOLED):
        rough = TerrainConfig(columns=("rough", "flat"), n_levels=2, seed=0)  # the scans differ under the feet
        env = Go1WaypointEnv(replace(make_env_cfg(8, obs_version=version), terrain=rough))
        obs, _ = env.observations()
        qpos, qvel = env.state[:, env._qp], env.state[:, env._qv]
        ref = {v: build_observation(qpos, qvel, env.last_action, C.Q_STAND, env.terrain, env.task, version=v)
               for v in (OBS_VERSION, OBS_VERSION_POOLED)}
        assert not np.array_equal(ref[OBS_VERSION], ref[OBS_VERSION_POOLED])
        assert np.array_equal(obs, ref[version])


def test_export_and_card_carry_the_layout(tiny_stage, tmp_path):
    sc = replace(tiny_stage, env=replace(tiny_stage.env, obs_version=OBS_VERSION_POOLED))
    out = tmp_path / "policy"
    tr = Trainer(sc, run_dir=tmp_path / "run", out_dir=out, log=lambda s: None, command="test")
    try:
        tr.train(budget_minutes=5.0, max_iterations=1, chunk_iters=1)
    finally:
        tr.close()
    assert MLPPolicy.load(out / "policy.npz").meta["obs_version"] == OBS_VERSION_POOLED
    card = json.loads((out / "card.json").read_text())
    assert card["obs_version"] == OBS_VERSION_POOLED
    assert card["stages"]["1"]["segments"][-1]["obs_version"] == OBS_VERSION_POOLED
