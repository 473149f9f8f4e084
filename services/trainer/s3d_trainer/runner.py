"""Our subclasses of rsl-rl's ``OnPolicyRunner`` and ``Logger`` (the 5.x API that requirements.lock pins).

- ``S3DRunner.save`` writes nothing: rsl-rl would pickle a full checkpoint into the run dir after every ``learn()``
  call; ours are written by ``Trainer.save_checkpoint`` on a wall-clock interval (``weights_only`` tensors).
- ``S3DLogger`` keeps rsl-rl's bookkeeping (reward/length buffers, the log writer's scalars) but prints nothing:
  after each iteration it calls ``on_iteration(IterationStats)``, and the trainer prints its own progress line.
- The log writer (``logwriter.JsonlLogWriter``, rsl-rl's ``cfg["logger"]["class_name"]`` extension point) is
  opened once per runner, not once per ``learn()`` call.

``tests/trainer/test_rsl_rl_hooks.py`` fails loudly if an rsl-rl upgrade moves any of the names used here.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils.logger import Logger


@dataclass(frozen=True)
class IterationStats:
    """One PPO iteration: wall times (s), mean episode reward and length over rsl-rl's last 100 episodes (NaN if
    none ended yet) and the last value of every scalar the log writer received (tag → value)."""

    collect_time_s: float
    learn_time_s: float
    mean_reward: float
    mean_episode_length: float
    scalars: dict[str, float]


class S3DLogger(Logger):
    """rsl-rl's Logger with its console print replaced by an ``on_iteration`` callback."""

    on_iteration: Callable[[IterationStats], None] | None = None

    def log(self, **kw: Any) -> None:  # type: ignore[override]
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):  # rsl-rl's console table; our progress line replaces it
            super().log(**kw)
        if self.on_iteration is not None:
            nan = float("nan")
            self.on_iteration(IterationStats(
                collect_time_s=float(kw["collect_time"]),
                learn_time_s=float(kw["learn_time"]),
                mean_reward=statistics.mean(self.rewbuffer) if self.rewbuffer else nan,
                mean_episode_length=statistics.mean(self.lenbuffer) if self.lenbuffer else nan,
                scalars=dict(getattr(self.writer, "last", {})),
            ))

    def init_logging_writer(self) -> None:
        if self.writer is None:  # once per runner: learn() is called in chunks
            super().init_logging_writer()

    def stop_logging_writer(self) -> None:
        """Flush only; ``close()`` ends the writer (``learn()`` calls this after every chunk)."""
        flush = getattr(self.writer, "flush", None)
        if flush is not None:
            flush()

    def close(self) -> None:
        """End the log writer."""
        super().stop_logging_writer()
        self.writer = None


class S3DRunner(OnPolicyRunner):
    """``OnPolicyRunner`` with our logger and without rsl-rl's own checkpoint files."""

    def __init__(self, env: Any, train_cfg: dict, log_dir: str | None = None, device: str = "cpu") -> None:
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)
        old = self.logger
        self.logger = S3DLogger(
            log_dir=log_dir, cfg=self.cfg, env_cfg=self.env.cfg, num_envs=self.env.num_envs,
            is_distributed=self.is_distributed, gpu_world_size=self.gpu_world_size,
            gpu_global_rank=self.gpu_global_rank, device=self.device,
        )
        del old

    def save(self, path: str, infos: dict | None = None) -> None:
        """No file: the trainer checkpoints on a wall-clock interval (``Trainer.save_checkpoint``)."""
