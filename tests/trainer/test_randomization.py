"""Domain randomisation (stage 5): sampled parameters stay in their ranges and reach the models, pushes change
the base velocity, latency delays the action, noise reaches the actor observation and not the critic."""

import subprocess
from dataclasses import replace

import numpy as np
import pytest

from s3d_shared.go1 import constants as C
from s3d_trainer.env.go1_env import Go1WaypointEnv
from s3d_trainer.env.randomization import DRRanges
from s3d_trainer.stages import STAGE5_DR, stage_config

FULL = replace(DRRanges(), ramp_steps=0.0, pool_size=4)


@pytest.fixture
def dr_env(make_env_cfg):
    def make(n=8, dr=FULL):
        return Go1WaypointEnv(replace(make_env_cfg(n), dr=dr))
    return make


def test_stage5_carries_the_ranges_once():
    sc = stage_config(5, 8)
    assert sc.env.dr is STAGE5_DR and sc.stage == 5 and sc.out_subdir == "policy-next"
    r = STAGE5_DR
    assert r.friction == (0.15, 1.25) and r.added_mass_kg == (-1.0, 3.0) and r.com_shift_m == 0.05
    assert r.motor_strength == (0.9, 1.1) and r.kp_scale == (0.9, 1.1) and r.kd_scale == (0.9, 1.1)
    assert r.latency_s == 0.02 and r.push_mps == 0.6 and r.push_interval_s == (5.0, 10.0)
    assert stage_config(4, 8).env.dr is None


def test_model_parameters_within_bounds(dr_env):
    env = dr_env()
    try:
        pool, r = env.pool, FULL
        fr, mass, kp, kd, frc = [], [], [], [], []
        for row in pool.copies:
            for cps in row:
                for m in cps:
                    fr.append(m.geom_friction[m.geom("FL_foot").id, 0])
                    mass.append(m.body_mass[pool.trunk] - pool.base_mass)
                    assert np.all(np.abs(m.body_ipos[pool.trunk] - pool.base_ipos) <= r.com_shift_m + 1e-12)
                    kp.append(m.actuator_gainprm[0, 0] / C.KP)
                    kd.append(-m.actuator_biasprm[0, 2] / C.KD)
                    frc.append(m.actuator_forcerange[0, 1] / pool.base_force[0, 1])
        fr, mass, kp, kd, frc = map(np.array, (fr, mass, kp, kd, frc))
        assert fr.min() >= 0.15 - 1e-9 and fr.max() <= 1.25 + 1e-9 and np.ptp(fr) > 0.1
        assert mass.min() >= -1.0 - 1e-9 and mass.max() <= 3.0 + 1e-9 and np.ptp(mass) > 0.5
        assert frc.min() >= 0.9 - 1e-9 and frc.max() <= 1.1 + 1e-9
        lo, hi = 0.9 * 0.9, 1.1 * 1.1  # gain scale × motor strength
        assert kp.min() >= lo - 1e-9 and kp.max() <= hi + 1e-9 and kd.min() >= lo - 1e-9 and kd.max() <= hi + 1e-9
        # robots run on pool copies, not on the shared tile models
        assert all(m is not env.tile_models[lv][c] for m, lv, c in zip(env.models, env.play_level, env.col))
    finally:
        env.close()


def test_ramp_scales_ranges_towards_nominal(dr_env):
    env = dr_env(dr=replace(FULL, ramp_steps=1e6, start_strength=0.0))
    try:
        assert env.dr_strength() == 0.0
        m = env.models[0]
        assert np.isclose(m.body_mass[env.pool.trunk], env.pool.base_mass)
        assert np.all(env.ep_dr.latency_sub == 0) and np.all(np.isinf(env.ep_dr.push_timer))
        env.steps_done = 5e5
        env._update_dr_strength()
        assert np.isclose(env.dr_strength(), 0.5)
        p = env.pool.params(0, 0, 0)
        assert 0.3 + 0.5 * 0.7 - 1e-9 <= p.friction <= 1.0 + 0.5 * 0.25 + 1e-9
    finally:
        env.close()


def test_push_changes_base_velocity(dr_env):
    env = dr_env()
    try:
        env.ep_dr.push_timer[:] = np.inf
        env.ep_dr.push_timer[0] = 0.0
        before = env.state[:, env._qv][:, 0:2].copy()
        env._push()
        after = env.state[:, env._qv][:, 0:2]
        dv = np.hypot(*(after[0] - before[0]))
        assert 0.0 < dv <= FULL.push_mps + 1e-9
        assert np.allclose(after[1:], before[1:])
        assert FULL.push_interval_s[0] <= env.ep_dr.push_timer[0] <= FULL.push_interval_s[1]
    finally:
        env.close()


def test_latency_holds_the_previous_target(dr_env):
    env = dr_env()
    try:
        env.ep_dr.latency_sub[:] = 0
        env.ep_dr.latency_sub[0] = 3
        env.last_action[:] = 0.0
        a = np.full((env.n, 12), 1.0)
        env._physics(a)
        new, old = C.action_to_target(a), C.action_to_target(np.zeros((env.n, 12)))
        assert np.allclose(env._ctrl[0, :3], old[0]) and np.allclose(env._ctrl[0, 3:], new[0])
        assert np.allclose(env._ctrl[1:], new[1:, None, :])
        assert FULL.latency_s / 0.005 == 4  # 0–20 ms = 0–4 physics sub-steps
    finally:
        env.close()


def test_noise_reaches_actor_not_critic(dr_env, make_env_cfg):
    env = dr_env()
    clean = Go1WaypointEnv(make_env_cfg(8))
    try:
        obs, critic = env.observations()
        # the critic's first OBS_DIM channels are the clean observation; the actor's differ by the noise
        d = obs - critic[:, : obs.shape[1]]
        assert np.abs(d[:, 0:30]).max() > 0 and np.abs(d[:, 30:49]).max() == 0  # no noise on last action / goal
        assert np.abs(d[:, 49:]).max() > 0
        o2, c2 = clean.observations()
        assert np.array_equal(o2, c2[:, : o2.shape[1]])  # no DR: actor obs == critic's copy
    finally:
        env.close()
        clean.close()


def test_stage5_starts_from_init_checkpoint_writes_out_dir_and_resumes(tmp_path, monkeypatch):
    """policy --stage 5 --init-from X --out-dir D: a first segment from X, then --resume adds a second segment
    and continues the DR ramp where it stopped (tiny: 8 robots, one iteration each). Both runs start in the same
    second (as they did on a fast machine, where the resume once replaced the first segment)."""
    import json

    import torch

    from s3d_trainer import train
    from s3d_trainer.stages import stage_config
    from s3d_trainer.train import Trainer, train_stage

    monkeypatch.setattr(train, "_now", lambda: "2026-12-24T06:47:00Z")

    sc = stage_config(5, 8)
    src = Trainer(sc, run_dir=tmp_path / "r0", out_dir=tmp_path / "src", log=lambda m: None)
    try:
        init = src.save_checkpoint()
    finally:
        src.close()
    out = tmp_path / "next"
    kw = dict(num_envs=8, out_dir=out, run_dir=tmp_path / "run", max_iterations=1, budget_minutes=5.0)
    train_stage(5, init_from=init, **kw)
    card = json.loads((out / "card.json").read_text())["stages"]["5"]
    assert card["initialised_from"] == str(init) and len(card["segments"]) == 1
    assert card["domain_randomization"]["friction"] == [0.15, 1.25]
    steps1 = card["total_steps"]
    train_stage(5, resume=True, **kw)
    card = json.loads((out / "card.json").read_text())["stages"]["5"]
    assert len(card["segments"]) == 2 and card["total_steps"] == 2 * steps1
    assert card["segments"][1]["start_steps"] == steps1
    for seg in card["segments"]:  # each segment records what it trained on: stage 5's map and ranges
        assert seg["terrain"]["oblique_prob"] == 0.5 and "rough" in seg["terrain"]["columns"]
        assert seg["domain_randomization"]["friction"] == [0.15, 1.25]
        assert seg["reward_weights"]["turn_accel"] < 0.0 and seg["curriculum"]["top_stay_prob"] == 0.5
        assert seg["terrain"]["pre_waypoint_prob"] > 0.0
        assert seg["code"] == train.code_version()  # the commit it trained with (None outside a git checkout)
    ck = torch.load(out / "checkpoints" / "stage5.pt", weights_only=True)
    assert json.loads(ck["progress"])["total_steps"] == 2 * steps1
    assert (out / "policy.npz").is_file()


def test_code_version_is_the_checkouts_head_or_none_outside_git(tmp_path):
    from s3d_shared.capability import REPO_ROOT
    from s3d_trainer.train import code_version

    v = code_version()
    if (REPO_ROOT / ".git").exists():
        head = subprocess.run(["git", "-C", str(REPO_ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
        assert v is not None and v["commit"] == head and isinstance(v["dirty"], bool)
    assert code_version(tmp_path) is None  # not a git checkout
