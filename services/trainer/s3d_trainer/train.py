"""Stage training driver around rsl-rl's ``OnPolicyRunner``: time budget, progress/ETA lines, wall-clock
checkpoints (resumable after a kill), export of the inference actor and the model card.

Files (``models_dir`` = ``models/``):
  models/policy/checkpoints/stage{N}.pt   latest training state of stage N (torch.save of tensors/plain values;
                                          loaded with ``weights_only=True``): actor, critic, optimizer, progress
  models/policy/policy.npz                exported actor (``s3d_shared.policy`` plain format)
  models/policy/card.json                 command, steps, wall time and metrics per stage
  runs/policy/stage{N}/                   rsl-rl logs (scalars.jsonl), git-ignored
"""

from __future__ import annotations

import datetime as dt
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
import uuid
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import torch

from s3d_shared.capability import REPO_ROOT, models_dir
from s3d_shared.go1 import constants as C
from s3d_shared.observation import OBS_DIM
from s3d_shared.policy import MLPPolicy

from .env.vec_env import RslGo1VecEnv
from .runner import IterationStats, S3DRunner
from .stages import StageConfig, stage_config


def policy_dir() -> Path:
    return models_dir() / "policy"


def _now() -> str:
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def code_version(root: Path = REPO_ROOT) -> dict[str, Any] | None:
    """The code a run trains with: {"commit": git HEAD, "dirty": uncommitted changes to tracked files}, or None
    where git cannot say (no git checkout, as in a Docker image, or no git). The card's config keys say what a
    segment trained on; the commit says with which code (terrain drawing, rewards), which the config does not.
    Read-only: ``--no-optional-locks`` keeps ``git status`` from rewriting the index beside a running checkout, and
    ``safe.directory`` lets a checkout owned by another user answer."""
    git = ["git", "-c", "safe.directory=*", "--no-optional-locks", "-C", str(root)]
    try:
        head = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                              check=True).stdout.strip()
        dirty = subprocess.run([*git, "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": head, "dirty": bool(dirty)}


class Trainer:
    """Owns the env, the runner and the bookkeeping of one stage run."""

    def __init__(
        self,
        sc: StageConfig,
        run_dir: Path | None = None,
        log=None,
        out_dir: Path | None = None,
        command: str | None = None,
    ) -> None:
        # one torch thread: on this shared 2-core machine a second OpenMP thread made PPO updates ~15x slower
        # whenever another process held a core (measured 21 s vs 1.4 s per update); physics keeps 2 threads
        torch.set_num_threads(int(os.environ.get("S3D_TORCH_THREADS", "1")))
        self.sc = sc
        self.log = log or (lambda msg: print(msg, flush=True))
        self.out_dir = Path(out_dir) if out_dir is not None else models_dir() / sc.out_subdir
        self.command = command or " ".join(shlex.quote(a) for a in ["python", "-m", "s3d_trainer", *sys.argv[1:]])
        self.env = RslGo1VecEnv(sc.env)
        self.run_dir = Path(run_dir) if run_dir is not None else REPO_ROOT / "runs" / "policy" / f"stage{sc.stage}"
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.runner = S3DRunner(self.env, sc.runner_cfg(), log_dir=str(self.run_dir), device="cpu")
        self.runner.logger.on_iteration = self._on_iteration
        self.steps_per_it = sc.num_steps_per_env * sc.env.num_envs
        #: run_id: one stage run's lineage, kept across resumes (in the checkpoint's progress) and written into every
        #: export, so snapshots of different runs of a stage never mix (``s3d_trainer.averaging``)
        self.progress: dict[str, Any] = {"stage": sc.stage, "iterations": 0, "total_steps": 0, "wall_s": 0.0,
                                         "run_id": uuid.uuid4().hex[:12]}
        self.history: list[dict[str, Any]] = []
        self.init_from: str | None = None
        #: this run's entry in the card: what it trained on (the curriculum map's config and the randomisation
        #: ranges as this run had them: a later run may change either, so the stage-level keys are the last run's)
        self.segment: dict[str, Any] = {"id": uuid.uuid4().hex[:12], "started_utc": _now(), "command": self.command,
                                        "start_steps": 0,
                                        "start_wall_s": 0.0, "code": code_version(),
                                        "terrain": asdict(sc.env.terrain),
                                        "obs_version": sc.env.obs_version,
                                        "reward_weights": dict(sc.env.rewards.weights),
                                        "reward_params": {k: dict(v) for k, v in sc.env.rewards.params.items()},
                                        "curriculum": {"easy_level_prob": sc.env.easy_level_prob,
                                                       "top_stay_prob": sc.env.top_stay_prob,
                                                       "spawn_speed_prob": sc.env.spawn_speed_prob,
                                                       "require_heading_prob": sc.env.require_heading_prob},
                                        "domain_randomization": None if sc.env.dr is None else sc.env.dr.to_dict(),
                                        "ppo": {"desired_kl": sc.desired_kl}}

    # ---- checkpoints -----------------------------------------------------------------------------------------
    def ckpt_path(self) -> Path:
        return self.out_dir / "checkpoints" / f"stage{self.sc.stage}.pt"

    def save_checkpoint(self) -> Path:
        p = self.ckpt_path()
        p.parent.mkdir(parents=True, exist_ok=True)
        alg = self.runner.alg
        obj = {
            "actor_state_dict": alg.actor.state_dict(),
            "critic_state_dict": alg.critic.state_dict(),
            "optimizer_state_dict": alg.optimizer.state_dict(),
            "learning_rate": float(alg.learning_rate),
            "iter": int(self.runner.current_learning_iteration),
            "progress": json.dumps(self.progress),
            "levels": torch.from_numpy(self.env.core.level.copy()),
        }
        tmp = p.with_suffix(".tmp")
        torch.save(obj, tmp)
        os.replace(tmp, p)
        return p

    def load_checkpoint(self, path: Path, full: bool) -> None:
        """Load a checkpoint (``weights_only=True``). ``full``: also optimizer, iteration, progress, levels."""
        obj = torch.load(path, weights_only=True, map_location="cpu")
        alg = self.runner.alg
        alg.actor.load_state_dict(obj["actor_state_dict"])
        alg.critic.load_state_dict(obj["critic_state_dict"])
        if full:
            alg.optimizer.load_state_dict(obj["optimizer_state_dict"])
            alg.learning_rate = float(obj.get("learning_rate", alg.optimizer.param_groups[0]["lr"]))
            self.runner.current_learning_iteration = int(obj["iter"])
            self.progress.update(json.loads(obj["progress"]))
            lv = obj.get("levels")
            if lv is not None and lv.numel() == self.env.num_envs:
                self.env.core.level[:] = lv.numpy()
            self.env.core.steps_done = float(self.progress["total_steps"])  # the DR ramp goes on where it was
            self.env.core._update_dr_strength()
        else:  # a new stage: keep the skills, restart exploration noise no higher than this stage's init_std
            self.clamp_std(self.sc.init_std)

    def clamp_std(self, max_std: float) -> bool:
        """Clamp the actor's scalar action std to at most ``max_std``; False if the distribution has none."""
        dist = self.runner.alg.actor.distribution
        if not hasattr(dist, "std_param"):
            return False
        with torch.no_grad():
            dist.std_param.clamp_(max=max_std)
        return True

    # ---- export ----------------------------------------------------------------------------------------------
    def export(self) -> Path:
        meta = policy_meta(self.sc, self.progress["iterations"], self.progress["total_steps"],
                           self.progress.get("run_id"))
        pol = MLPPolicy.from_rsl_rl_state_dict(self.runner.alg.actor.state_dict(), meta)
        return pol.save(self.out_dir / "policy.npz")

    def write_card(self) -> Path:
        p = self.out_dir / "card.json"
        card: dict[str, Any] = json.loads(p.read_text()) if p.is_file() else {}
        card.setdefault("what", "Go1 goal-conditioned locomotion policy (thesis 3.2.1), rsl-rl PPO in MuJoCo on CPU")
        card["policy_file"] = f"{self.out_dir.name}/policy.npz"
        card["obs_version"] = self.sc.env.obs_version
        card["latest_stage"] = self.sc.stage
        card["updated_utc"] = _now()
        card.pop("averaged", None)  # policy.npz is this run's raw export again, not an average
        stages = card.setdefault("stages", {})
        last = self.history[-1] if self.history else {}
        stages[str(self.sc.stage)] = {
            "name": self.sc.name,
            "command": self.command,
            "num_envs": self.sc.env.num_envs,
            "iterations": self.progress["iterations"],
            "total_steps": self.progress["total_steps"],
            "wall_s": round(self.progress["wall_s"], 1),
            "steps_per_s": round(self.progress["total_steps"] / max(self.progress["wall_s"], 1e-9), 1),
            "checkpoint": f"{self.out_dir.name}/checkpoints/stage{self.sc.stage}.pt",
            "initialised_from": self.init_from,
            "columns": list(self.sc.env.terrain.columns),
            "ppo": {"num_learning_epochs": self.sc.num_learning_epochs, "num_mini_batches": self.sc.num_mini_batches,
                    "learning_rate_start": self.sc.learning_rate, "desired_kl": self.sc.desired_kl,
                    "learning_rate_now": float(self.runner.alg.learning_rate), "entropy_coef": self.sc.entropy_coef,
                    "torch_threads": torch.get_num_threads()},
            "domain_randomization": None if self.sc.env.dr is None else self.sc.env.dr.to_dict(),
            "dr_strength_now": self.env.core.dr_strength(),
            "segments": self._segments(stages.get(str(self.sc.stage), {}).get("segments", [])),
            "training_metrics_last_iteration": last,
            "curriculum_mean_level_by_kind": self.env.core.level_summary(),
            "n_levels": self.sc.env.terrain.n_levels,
        }
        card["total_steps_all_stages"] = sum(int(s["total_steps"]) for s in stages.values())
        card["total_wall_s_all_stages"] = round(sum(float(s["wall_s"]) for s in stages.values()), 1)
        p.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(p, card)
        return p

    def _segments(self, old: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """The card's training segments of this stage: earlier runs' entries plus this run's (updated in place)."""
        seg = dict(self.segment, ended_utc=_now(), end_steps=self.progress["total_steps"],
                   end_iterations=self.progress["iterations"], wall_s=round(self.progress["wall_s"]
                                                                            - self.segment["start_wall_s"], 1))
        # by id: two runs can start within the same second (started_utc alone once merged a tiny resume into the
        # segment before it); entries written before ids existed are earlier runs'
        kept = [s for s in old if s.get("id") != seg["id"]]
        return [*kept, seg]

    # ---- logging ---------------------------------------------------------------------------------------------
    def _on_iteration(self, st: IterationStats) -> None:
        it_time, collect_time = st.collect_time_s + st.learn_time_s, st.collect_time_s
        self.progress["iterations"] += 1
        self.progress["total_steps"] += self.steps_per_it
        self.progress["wall_s"] += it_time
        w = st.scalars
        rew, eplen = st.mean_reward, st.mean_episode_length
        rec = {
            "iteration": self.progress["iterations"],
            "total_steps": self.progress["total_steps"],
            "steps_per_s": round(self.steps_per_it / it_time, 1),
            "collect_steps_per_s": round(self.steps_per_it / max(collect_time, 1e-9), 1),
            "mean_reward": round(rew, 4),
            "mean_episode_length": round(eplen, 1),
            "success_rate": round(w.get("/episode/success", float("nan")), 4),
            "fall_rate": round(w.get("/episode/fell", float("nan")), 4),
            "mean_level": round(w.get("/curriculum/mean_level", float("nan")), 3),
            "action_std": round(w.get("Policy/mean_std", float("nan")), 3),
        }
        self.history.append(rec)
        elapsed = time.time() - self._t0
        frac = min(elapsed / self._budget_s, 1.0) if self._budget_s > 0 else 1.0
        eta = max(self._budget_s - elapsed, 0.0)
        bar = "#" * int(frac * 20) + "-" * (20 - int(frac * 20))
        self.log(
            f"[stage {self.sc.stage}] [{bar}] {100 * frac:5.1f}% it {self.progress['iterations']} "
            f"steps {self.progress['total_steps'] / 1e6:.2f}M | {rec['steps_per_s']:.0f} steps/s "
            f"(collect {rec['collect_steps_per_s']:.0f}) | rew {rew:.2f} len {eplen:.0f} | "
            f"succ {rec['success_rate']:.2f} fall {rec['fall_rate']:.2f} lvl {rec['mean_level']:.2f} "
            f"std {rec['action_std']:.2f}{self._dr_text()} | ETA {dt.timedelta(seconds=int(eta))}"
        )

    def _dr_text(self) -> str:
        return "" if self.sc.env.dr is None else f" dr {self.env.core.dr_strength():.2f}"

    # ---- main loop -------------------------------------------------------------------------------------------
    def train(self, budget_minutes: float, checkpoint_every_s: float = 180.0, chunk_iters: int = 5,
              max_iterations: int | None = None, on_checkpoint=None) -> dict[str, Any]:
        self._budget_s = budget_minutes * 60.0
        self._t0 = time.time()
        last_ckpt = time.time()
        first = self.progress["iterations"] == 0
        done_its = 0
        while True:
            n = chunk_iters if max_iterations is None else min(chunk_iters, max_iterations - done_its)
            if n <= 0:
                break
            self.runner.learn(n, init_at_random_ep_len=first)
            first = False
            done_its += n
            now = time.time()
            out_of_time = now - self._t0 >= self._budget_s
            if now - last_ckpt >= checkpoint_every_s or out_of_time:
                self.checkpoint_all()
                if on_checkpoint is not None:
                    on_checkpoint(self)
                last_ckpt = now
            if out_of_time:
                break
        self.checkpoint_all()
        return self.progress

    def snapshot(self, exported: Path) -> Path:
        """Keep a copy of the export in ``<run_dir>/snapshots/<run_id>/policy-<total_steps>.npz`` (git-ignored):
        the history ``python -m s3d_trainer average-policy`` averages (``s3d_trainer.averaging``). Written to a
        temporary name first, so a kill never leaves a truncated snapshot."""
        d = self.run_dir / "snapshots" / str(self.progress.get("run_id") or "unknown")
        d.mkdir(parents=True, exist_ok=True)
        dst = d / f"policy-{int(self.progress['total_steps']):012d}.npz"
        tmp = dst.with_name(dst.name + ".tmp")
        shutil.copy2(exported, tmp)
        os.replace(tmp, dst)
        return dst

    def checkpoint_all(self) -> None:
        c = self.save_checkpoint()
        e = self.export()
        self.snapshot(e)
        self.write_card()
        self.log(f"[stage {self.sc.stage}] checkpoint {c.name}, exported {e.name} at {_now()}")

    def close(self) -> None:
        self.runner.logger.close()
        self.env.close()


def train_stage(
    stage: int,
    resume: bool = False,
    budget_minutes: float | None = None,
    num_envs: int = 1024,
    checkpoint_every_s: float = 180.0,
    out_dir: Path | None = None,
    run_dir: Path | None = None,
    max_iterations: int | None = None,
    max_std: float | None = None,
    init_from: Path | None = None,
    desired_kl: float | None = None,
) -> dict[str, Any]:
    """Train stage ``stage``: resume its own checkpoint (in ``out_dir``, default models/<stage's out_subdir>) with
    ``resume``, else start from ``init_from`` (default: the stage config's ``init_from``, else the previous stage's
    checkpoint in ``out_dir``; stage 1: from scratch). ``max_std``: clamp the loaded policy's action std to at most
    this (restart exploration that the entropy bonus inflated). ``desired_kl``: this run's KL target for PPO's
    adaptive learning rate (default: the stage config's). Returns the progress dict."""
    sc = stage_config(stage, num_envs)
    if desired_kl is not None:
        if not desired_kl > 0.0:
            raise ValueError(f"desired_kl must be > 0, got {desired_kl}")
        sc = replace(sc, desired_kl=float(desired_kl))
    tr = Trainer(sc, run_dir=run_dir, out_dir=out_dir)
    own = tr.ckpt_path()
    if init_from is not None:
        prev = Path(init_from)
    elif sc.init_from is not None:
        prev = models_dir() / sc.init_from
    else:
        prev = tr.out_dir / "checkpoints" / f"stage{stage - 1}.pt"
    if resume and own.is_file():
        tr.load_checkpoint(own, full=True)
        tr.log(f"[stage {stage}] resumed {own} at iteration {tr.progress['iterations']}")
    elif stage > 1:
        if not prev.is_file():
            raise FileNotFoundError(f"stage {stage} starts from {prev}; train stage {stage - 1} first")
        tr.load_checkpoint(prev, full=False)
        tr.init_from = str(prev.relative_to(REPO_ROOT)) if prev.is_relative_to(REPO_ROOT) else str(prev)
        tr.log(f"[stage {stage}] initialised from {prev}")
    tr.segment.update(start_steps=tr.progress["total_steps"], start_wall_s=tr.progress["wall_s"])
    if resume and own.is_file():
        card = tr.out_dir / "card.json"
        if card.is_file():
            tr.init_from = json.loads(card.read_text()).get("stages", {}).get(str(stage), {}).get("initialised_from")
    if max_std is not None and tr.clamp_std(max_std):
        tr.log(f"[stage {stage}] action std clamped to <= {max_std}")
    if desired_kl is not None:
        lr = tr.runner.alg.learning_rate
        tr.log(f"[stage {stage}] PPO desired_kl {sc.desired_kl:g} (learning rate now {lr:.3g})")
    budget = sc.budget_minutes if budget_minutes is None else budget_minutes
    try:
        return tr.train(budget, checkpoint_every_s, max_iterations=max_iterations)
    finally:
        tr.close()


def policy_meta(sc: StageConfig, iterations: int | None, total_steps: int | None,
                run_id: str | None = None) -> dict[str, Any]:
    """The exported ``policy.npz``'s metadata for a stage config after ``iterations`` / ``total_steps`` of the
    stage run ``run_id``."""
    return {
        "run_id": run_id,
        "obs_version": sc.env.obs_version,
        "obs_dim": OBS_DIM,
        "action_scale": C.ACTION_SCALE,
        "action_clip": sc.env.action_clip,
        "control_dt": C.CONTROL_DT,
        "stage": sc.stage,
        "stage_name": sc.name,
        "iterations": iterations,
        "total_steps": total_steps,
        "exported_utc": _now(),
    }


def export_from_checkpoint(stage: int, out_dir: Path | None = None) -> Path:
    """Write ``policy.npz`` from a stage checkpoint (no env needed; ``weights_only=True`` load)."""
    sc = stage_config(stage)
    out = Path(out_dir) if out_dir is not None else models_dir() / sc.out_subdir
    obj = torch.load(out / "checkpoints" / f"stage{stage}.pt", weights_only=True, map_location="cpu")
    prog = json.loads(obj["progress"])
    meta = policy_meta(sc, prog.get("iterations"), prog.get("total_steps"), prog.get("run_id"))
    written = MLPPolicy.from_rsl_rl_state_dict(obj["actor_state_dict"], meta).save(out / "policy.npz")
    card_p = out / "card.json"
    if card_p.is_file():  # policy.npz is a raw export again: the card no longer describes an average
        card = json.loads(card_p.read_text())
        if card.pop("averaged", None) is not None:
            write_json_atomic(card_p, card)
    return written


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON through a temporary file and ``os.replace``."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)
