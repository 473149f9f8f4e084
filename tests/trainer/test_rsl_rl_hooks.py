"""The rsl-rl names our runner subclass relies on (services/trainer/s3d_trainer/runner.py). An rsl-rl upgrade that
moves any of them fails here, by name, instead of deep inside a training run."""

from __future__ import annotations

import inspect
import json

import pytest
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils.log_writer import LogWriter
from rsl_rl.utils.logger import Logger

from s3d_trainer.logwriter import JsonlLogWriter
from s3d_trainer.runner import S3DLogger, S3DRunner


def test_logger_api_we_subclass():
    params = inspect.signature(Logger.__init__).parameters
    for name in ("log_dir", "cfg", "env_cfg", "num_envs", "is_distributed", "gpu_world_size", "gpu_global_rank",
                 "device"):
        assert name in params, f"rsl-rl Logger.__init__ lost {name!r}"
    log_params = inspect.signature(Logger.log).parameters
    assert "collect_time" in log_params and "learn_time" in log_params
    for meth in ("init_logging_writer", "stop_logging_writer", "process_env_step"):
        assert callable(getattr(Logger, meth, None)), f"rsl-rl Logger lost {meth}()"


def test_runner_api_we_subclass():
    init = inspect.signature(OnPolicyRunner.__init__).parameters
    assert list(init)[:5] == ["self", "env", "train_cfg", "log_dir", "device"]
    assert list(inspect.signature(OnPolicyRunner.save).parameters) == ["self", "path", "infos"]
    learn = inspect.signature(OnPolicyRunner.learn).parameters
    assert "num_learning_iterations" in learn and "init_at_random_ep_len" in learn
    assert issubclass(S3DRunner, OnPolicyRunner) and issubclass(S3DLogger, Logger)
    assert issubclass(JsonlLogWriter, LogWriter)


def test_runner_uses_our_logger_and_reports_each_iteration(tmp_path, make_env_cfg):
    from s3d_trainer.env.vec_env import RslGo1VecEnv
    from s3d_trainer.stages import stage_config

    sc = stage_config(1, 8)
    env = RslGo1VecEnv(make_env_cfg(8))
    cfg = sc.runner_cfg()
    cfg["num_steps_per_env"] = 4
    runner = S3DRunner(env, cfg, log_dir=str(tmp_path), device="cpu")
    seen = []
    runner.logger.on_iteration = seen.append
    try:
        runner.learn(2)
        runner.learn(1)  # a second chunk reuses the writer
    finally:
        runner.logger.close()
        env.close()
    assert isinstance(runner.logger, S3DLogger)
    assert len(seen) == 3
    assert all(s.collect_time_s > 0 and s.learn_time_s > 0 for s in seen)
    assert "Perf/collection_time" in seen[-1].scalars
    lines = (tmp_path / "scalars.jsonl").read_text().splitlines()
    # one file across both chunks; rsl-rl numbers a resumed chunk from its last iteration (1, again)
    assert {int(json.loads(x)["it"]) for x in lines} == {0, 1}
    assert not list(tmp_path.glob("model_*.pt")), "rsl-rl's own checkpoint files must not be written"


@pytest.mark.parametrize("name", ["rewbuffer", "lenbuffer"])
def test_logger_buffers_exist(name, tmp_path, make_env_cfg):
    from s3d_trainer.env.vec_env import RslGo1VecEnv
    from s3d_trainer.stages import stage_config

    env = RslGo1VecEnv(make_env_cfg(4))
    try:
        runner = S3DRunner(env, stage_config(1, 4).runner_cfg(), log_dir=str(tmp_path), device="cpu")
        assert hasattr(runner.logger, name)
    finally:
        env.close()
