"""The four training stages of thesis 3.2.1 as configs; each resumes from the previous stage's checkpoint.

I   core skills: flat running with turns, blocks up/down, gaps, hurdles; the robot placed to traverse.
II  edges: half-width obstacles and walls, spawn near edges; stronger stumble penalty, sideways penalty, yaw
    tracking halved on edge terrains. From here on: flat legs of the planner's 0.5–2.5 m, 30 % of flat tasks start
    with the executor's start alignment (a waypoint ≤ 0.5 m away in any direction, heading = start yaw), and 25 %
    of episodes replay a random easier level (the small obstacles stay in the data).
III distractors: extra blocks, gaps and walls beside the task corridor.
IV  heading control: a waypoint counts only with |yaw − target| ≤ 5° (``require_heading_prob`` = 1); and plan
    execution as the sim does it: an over-speed penalty above 1.5 m/s, first waypoints 0.3–1.2 m past the obstacle
    (where planner nodes land), half the robots spawn running (up to 1.5 m/s), 35 % of flat tasks start up to
    1.5 m past waypoint 0 (an overshoot to recover from).
V   real ground: rough ground, slopes, stairs, hurdles of varied thickness, rough ground under blocks (height
    field + boxes, ``env.terrains.REAL_KINDS``) mixed with the old kinds (~half the columns), and domain
    randomisation (``env.randomization.DRRanges``: friction, trunk mass/CoM, motor strength, Kp/Kd, observation
    noise, latency, pushes) ramped in over the first 20M steps. Initialised from stage IV's checkpoint
    (models/policy/checkpoints/stage4.pt, std clamped to 0.5); writes to models/policy-next/ (the service policy
    in models/policy/ is replaced only after evaluation). From 111.6 M steps it observes the pooled scan
    (``s3d-obs-v2``: each scandot the highest cell around it, so a 0.1 m bar never falls between two dots). From
    149.7 M steps 35 % of climbs start with a waypoint before the obstacle, off the run-up's line (a plan's node
    before a climb: the robot arrives walking and turns onto the run-up there). From 171.2 M steps half the robots
    that solve a top level stay there, and a penalty on fast turns at speed applies on rough tiles. From 248.2 M
    steps rough tiles of ±3 cm and more penalise speed above 1 m/s; from 273.1 M steps 60 % of rough tasks are a
    plan's run along the tile (legs of 1.2-1.7 m within ±45°), where that speed is reached.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from s3d_shared.observation import OBS_VERSION_POOLED

from .env.go1_env import EnvConfig
from .env.randomization import DRRanges
from .env.terrains import TerrainConfig
from .rewards import RewardConfig

BASE_WEIGHTS: dict[str, float] = {
    "tracking_goal_vel": 2.0,
    "tracking_yaw": 0.5,
    "heading_alignment": 0.3,
    "waypoint": 2.0,
    "finish": 0.5,
    "termination": -3.0,
    "lin_vel_z": -0.5,
    "ang_vel_xy": -0.02,
    "orientation": -1.0,
    "torques": -1e-5,
    "energy": -1e-4,
    "dof_acc": -1e-7,
    "action_rate": -0.005,
    "collision": -1.0,
    "stumble": -0.5,
    "hip_pos": -0.2,
    "dof_pos_limits": -5.0,
    "feet_air_time": 0.5,
}

STAGE1_COLUMNS = ("flat", "flat", "block_up", "block_up", "block_down", "block", "gap", "gap", "hurdle")
STAGE2_COLUMNS = ("flat", "block_up", "block_down", "gap", "hurdle", "wall", "wall", "block_edge", "gap_edge")
STAGE4_COLUMNS = ("flat", "flat", "flat", "block_up", "block_down", "block", "gap", "hurdle", "wall", "block_edge")
#: 9 old-kind columns (two gap columns: segment 2 lost 0.9 m gaps, 1.00 -> 0.68) and 8 real-ground columns. A wall
#: column replaced the second slope column at 64.0 M steps: block_edge and the turns did not teach walls after all
#: (a 1 m box 0.4 m beside a clutter course's edge made the 60 M checkpoint fall 8 of 10 runs, stage IV 0; capped at
#: 0.3 m, 10 of 10 passed), and slopes were solved (20-25° up and down 1.00 at 50-200 trials). A third rough column
#: replaced the second stairs column at 94.7 M steps: stairs 0.15 m held 0.995-1.00 up and down, rough ±5 cm 0.60-0.74
#: (200 trials, 60-94 M), falls on trunk contact and roll. A second block_up column replaced the flat column (the first,
#: so no other robot changes column) at 347.6 M steps: the 0.6 m step-up square on read 0.78 / 0.80 at 344.7 M (100
#: trials, two seeds; the promoted 191.9 M policy 0.98 / 1.00), all trunk contact, and 16 of the 1024 robots trained at
#: that height (block_up's top level, half of them oblique). Flat walking was solved (training success 0.98, every flat
#: target 0.995-1.00); the rough columns' tasks are the flat column's waypoints with turns, on uneven ground. An 18th
#: column would pass the map's cell limit (``s3d_shared.terrain.MAX_CELLS``).
STAGE5_COLUMNS = ("block_up", "block_up", "block_down", "block", "gap", "hurdle", "gap", "block_edge",
                  "rough", "rough", "slope", "wall", "stairs", "rough", "hurdle_var", "hurdle_var", "rough_block")
#: the obstacle kinds whose stage-V run-ups may be oblique: the climbs a multi-level course's plans take at 20-30°
OBLIQUE_CLIMBS = ("block", "block_down", "block_up", "rough_block")
#: from 363.6 M steps: gaps no wider than this (the gap columns' levels 0-3 of 8: 0.10-0.44 m) run up obliquely too
#: (``TerrainConfig.oblique_size_max``). Plans cross narrow trenches at any angle (the planner holds a gap crossed
#: more than 15° off square to ``max_gap_oblique_m``), and every gap task had been square on since the 60.1 M rewind:
#: the 35° trench cell (eval-policy ``gap_oblique_m``, 200 trials) read 0.15 m 0.735 at 363.6 M against 0.91 at 191.9 M,
#: so the limit fell to 0.10 m. Wide gaps stay square on: run up obliquely at every width, 0.8 m gaps went 1.00 → 0.71.
STAGE5_OBLIQUE_GAP_MAX_M = 0.45
#: from 364.8 M steps: the share of block_up tiles with a 1 m wall on the step beside the run-up, climbed 0.3-0.6 m from
#: its face (``TerrainConfig.climb_wall_prob``). The built-in min_energy map's plan climbs a 0.48 m block in a wall's
#: opening 0.375 m from the wall after a 22° turn; there the 363.6 M policy fell 16 of 20 (trunk contact), and in the
#: bench cell ``climb_by_wall_m`` it climbs 0.46 (100 trials), against 1.00 for the same turn and climb with no wall. No
#: training task had met a tall obstacle nearer than 0.7 m beside a climb (the distractor bands).
STAGE5_CLIMB_WALL_PROB = 0.3
#: climbs that start with a waypoint before the obstacle (from 149.7 M steps): the 149.7 M checkpoint climbed a 0.48 m
#: block 20/20 from a standing start at a plan's node but 13/20 arriving there at speed from the edge before, turning
#: 23° onto the run-up (built-in min_energy map; stage IV 20/20), and it fell on multi-level courses (81/160, stage IV
#: 97/160); training tasks had always started the run-up from a spawn
STAGE5_PRE_WAYPOINT_PROB = 0.35
#: of those, on the run-up's line 0.3–1.2 m before the riser (from 214 M steps): stage 5 climbs 0.6 m 1.00 on a
#: straight 2.5 m run-up but 0.35 with a waypoint on it 1.0 m before the riser, stage IV 1.00 (bench/climb_contexts.py)
STAGE5_PRE_NEAR_PROB = 0.5
#: from 171.2 M steps: the 171.2 M checkpoint climbed 0.6 m 0.84 and jumped 0.9 m 0.80 (stage IV 1.00 / 0.98, 100
#: trials); robots that solved a column's top level had always moved to a random level, so the largest sizes, which
#: the capability limits rest on, got the least practice. Half of them now stay at the top.
STAGE5_TOP_STAY_PROB = 0.5
#: from 171.2 M steps: centripetal acceleration above 1 m/s² on rough tiles (``rewards.turn_accel``): falls on the
#: rough target cell came in fast turns (median |yaw rate| 1.4 rad/s before a fall, 0.67 over all steps)
STAGE5_TURN_ACCEL_WEIGHT = -1.0
#: from 191.9 M steps: on multi-level courses the failing edges (4 seeds) were 0.4-0.6 m climbs whose next waypoint
#: lay 0.38-0.46 m past the riser; the 0.6 m climb with the waypoint 0.4 m past (``climb_short_m``) ran 0.77 against
#: stage IV's 0.99 (100 trials), while with it 1.2 m past it ran 0.98. Of the step-up tasks, plan_offset_m's draw put
#: 2 in 9 that close; this share of them now lies 0.3-0.5 m past the riser.
STAGE5_SHORT_RUN_OUT_PROB = 0.35
#: from 248.2 M steps: speed above 1 m/s on rough tiles of amplitude ≥ 3 cm (``rewards.rough_overspeed``). The
#: rough target cell (±5 cm) stayed at 0.77-0.82 from 150 M to 248 M steps while the robot ran it at a median
#: 1.46 m/s, 21 % of the time above 2 m/s (flat ground's pace), and it fell nose-first (trunk contact, pitch
#: 13-35°) at 2.0-2.7 m/s. At −3 (248.2-263.0 M steps) the share above 2 m/s went 0.215 → 0.187 in 15 M steps and
#: the median not at all (1.46 → 1.44); from 263.0 M steps −8: at the median pace that is 1.5/s, as much as the
#: tracking reward, and speeds up to 1 m/s stay free.
STAGE5_ROUGH_SPEED_WEIGHT = -8.0
#: from 273.1 M steps: the share of rough-tile tasks that are a plan's run (``TerrainConfig.run_prob``: three legs of
#: 1.2-1.7 m along the tile, each within ±45°, passed at speed). The rough_overspeed term hardly bound in training:
#: on the old rough tasks (legs bouncing in the 3 m tile, turns to ±137° at level 5, a stop at most waypoints) the
#: 271 M checkpoint ran a median 0.74 m/s, 2 % of steps above 2 m/s, against 1.45 m/s and 19 % on the target cell.
STAGE5_ROUGH_RUN_PROB = 0.6
#: from 293.9 M steps: rough_block's step-ups rise to 0.6 m (``LEVEL_RANGES``: 0.5 m), so 0.6 m climbs get a second
#: column. Stage 5 lost its 0.6 m climbs while it learned rough runs (straight 2.5 m run-up: 1.00 at 191.9 M, 0.93 at
#: 248.2 M, 0.68 at 292.3 M; oblique at 25°: 0.55, 0.80, 0.34; bench/climb_contexts.py, 60-100 trials), though it meets
#: the riser as fast as before (a median 2.2 m/s) and falls on trunk contact; the 292.3 M checkpoint had 37 of 1024
#: robots on 0.6 m step-ups (block_up and block top levels) against 73 on the top rough level.
STAGE5_ROUGH_BLOCK_M = (0.05, 0.6)
#: stage V's domain randomisation: the ranges (each named once, in DRRanges) and their ramp
STAGE5_DR = DRRanges()


@dataclass(frozen=True)
class StageConfig:
    """A stage: env config, PPO/runner config and the time budget."""

    stage: int
    name: str
    env: EnvConfig
    budget_minutes: float
    num_steps_per_env: int = 24
    actor_hidden: tuple[int, ...] = (256, 128, 64)
    critic_hidden: tuple[int, ...] = (256, 128, 64)
    learning_rate: float = 1e-3
    #: the adaptive schedule's KL target: the learning rate shrinks (÷1.5) when an update's KL passes twice this
    #: and grows (×1.5) under half of it, so a lower target means smaller policy steps
    desired_kl: float = 0.01
    entropy_coef: float = 0.005
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    init_std: float = 0.6
    #: output folder under models/ (checkpoints/stageN.pt, policy.npz, card.json)
    out_subdir: str = "policy"
    #: checkpoint (relative to models/) a new run of this stage starts from; None: the previous stage's in out_subdir
    init_from: str | None = None

    def runner_cfg(self) -> dict[str, Any]:
        """The rsl-rl 5.x ``OnPolicyRunner`` train config (obs groups: actor ← policy, critic ← critic)."""
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": 10**9,  # checkpoints are written by our driver on a wall-clock interval
            "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
            "logger": {"class_name": "s3d_trainer.logwriter:JsonlLogWriter"},
            "check_for_nan": True,
            "algorithm": {
                "class_name": "PPO",
                "num_learning_epochs": self.num_learning_epochs,
                "num_mini_batches": self.num_mini_batches,
                "clip_param": 0.2,
                "gamma": 0.99,
                "lam": 0.95,
                "value_loss_coef": 1.0,
                "entropy_coef": self.entropy_coef,
                "learning_rate": self.learning_rate,
                "max_grad_norm": 1.0,
                "use_clipped_value_loss": True,
                "schedule": "adaptive",
                "desired_kl": self.desired_kl,
            },
            "actor": {
                "class_name": "MLPModel",
                "hidden_dims": list(self.actor_hidden),
                "activation": "elu",
                "obs_normalization": True,
                "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": self.init_std,
                                     "std_type": "scalar"},
            },
            "critic": {
                "class_name": "MLPModel",
                "hidden_dims": list(self.critic_hidden),
                "activation": "elu",
                "obs_normalization": True,
            },
        }


def _stage1(num_envs: int) -> StageConfig:
    env = EnvConfig(
        num_envs=num_envs,
        terrain=TerrainConfig(columns=STAGE1_COLUMNS, n_levels=10, distractors=False, seed=1),
        rewards=RewardConfig(weights=dict(BASE_WEIGHTS)),
        require_heading_prob=0.0,
        init_max_level=2,
    )
    return StageConfig(1, "core skills", env, budget_minutes=120.0)


def _stage2(num_envs: int) -> StageConfig:
    w = dict(BASE_WEIGHTS, stumble=-2.0, sideways=-0.5)
    env = EnvConfig(
        num_envs=num_envs,
        terrain=TerrainConfig(columns=STAGE2_COLUMNS, n_levels=10, distractors=False, seed=2,
                              flat_segment_m=(0.5, 2.5), approach_prob=0.3),
        rewards=RewardConfig(weights=w, params={"tracking_yaw": {"edge_scale": 0.5}}),
        init_max_level=3,
        easy_level_prob=0.25,
    )
    return StageConfig(2, "edges", env, budget_minutes=40.0, learning_rate=5e-4, init_std=0.4)


def _stage3(num_envs: int) -> StageConfig:
    base = _stage2(num_envs)
    env = replace(base.env, terrain=replace(base.env.terrain, columns=STAGE2_COLUMNS, distractors=True, seed=3))
    return replace(base, stage=3, name="distractors", env=env, budget_minutes=40.0)


def _stage4(num_envs: int) -> StageConfig:
    base = _stage3(num_envs)
    rewards = replace(base.env.rewards, weights=dict(base.env.rewards.weights, overspeed=-1.0))
    env = replace(
        base.env,
        terrain=replace(base.env.terrain, columns=STAGE4_COLUMNS, distractors=True, seed=4,
                        overshoot_prob=0.35, overshoot_m=1.5, plan_offset_m=(0.3, 1.2)),
        rewards=rewards,
        require_heading_prob=1.0,
        spawn_speed_prob=0.5,
    )
    return replace(base, stage=4, name="heading control", env=env, budget_minutes=40.0, entropy_coef=0.002)


def _stage5(num_envs: int) -> StageConfig:
    base = _stage4(num_envs)
    env = replace(
        base.env,
        # 8 levels: 17 columns × 10 levels would exceed TerrainMap's 1M-cell limit
        # oblique run-ups (from 63.4 M steps): the 60 M checkpoint fell on 31 of 40 multi-level course runs where
        # plans take a platform's edge at ~20°, which the stage-IV policy climbed 38/40; square-on tasks never asked it
        # on the climbs only (from 60.1 M steps, a rewind): with gaps and hurdles run up obliquely too, 60.1 → 83.7 →
        # 93.5 M steps took the 0.3 × 0.1 m hurdle 0.78 → 0.40 → 0.21, the 0.8 m gap 1.00 → 0.96 → 0.71 (200 trials)
        terrain=replace(base.env.terrain, columns=STAGE5_COLUMNS, n_levels=8, seed=5,
                        oblique_prob=0.5, oblique_max_rad=float(np.deg2rad(30.0)),
                        oblique_kinds=(*OBLIQUE_CLIMBS, "gap"), oblique_size_max=(("gap", STAGE5_OBLIQUE_GAP_MAX_M),),
                        pre_waypoint_prob=STAGE5_PRE_WAYPOINT_PROB, pre_waypoint_kinds=OBLIQUE_CLIMBS,
                        short_run_out_prob=STAGE5_SHORT_RUN_OUT_PROB, pre_near_prob=STAGE5_PRE_NEAR_PROB,
                        run_prob=STAGE5_ROUGH_RUN_PROB, level_ranges=(("rough_block", *STAGE5_ROUGH_BLOCK_M),),
                        climb_wall_prob=STAGE5_CLIMB_WALL_PROB),
        dr=STAGE5_DR,
        # pooled scandots (from 111.6 M steps): the 0.15 m point grid missed a 0.1 m bar at a third of the robot's
        # positions; with a scan that showed it, the 94.7 M policy crossed the thin hurdle 120/120 instead of 104/120
        obs_version=OBS_VERSION_POOLED,
        top_stay_prob=STAGE5_TOP_STAY_PROB,
        rewards=replace(base.env.rewards, weights=dict(base.env.rewards.weights, turn_accel=STAGE5_TURN_ACCEL_WEIGHT,
                                                        rough_overspeed=STAGE5_ROUGH_SPEED_WEIGHT)),
    )
    # PPO: 3 epochs × 2 minibatches instead of 5 × 4 (the update was ~2/3 of the iteration time on one core)
    return replace(base, stage=5, name="real ground", env=env, budget_minutes=60.0, init_std=0.5,
                   learning_rate=5e-4, num_learning_epochs=3, num_mini_batches=2,
                   out_subdir="policy-next", init_from="policy/checkpoints/stage4.pt")


STAGES = (1, 2, 3, 4, 5)


def stage_config(stage: int, num_envs: int = 1024) -> StageConfig:
    """The config of stage 1..5."""
    makers = {1: _stage1, 2: _stage2, 3: _stage3, 4: _stage4, 5: _stage5}
    if stage not in makers:
        raise ValueError("stage must be 1, 2, 3, 4 or 5")
    return makers[stage](num_envs)
