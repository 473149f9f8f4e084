"""rsl-rl ``LogWriter`` that appends scalars to ``<log_dir>/scalars.jsonl`` (no tensorboard needed)."""

from __future__ import annotations

import json
import os

from rsl_rl.utils.log_writer import LogWriter


class JsonlLogWriter(LogWriter):
    """One JSON object per (tag, value, iteration) line."""

    def __init__(self, log_dir: str) -> None:
        os.makedirs(log_dir, exist_ok=True)
        self._f = open(os.path.join(log_dir, "scalars.jsonl"), "a", encoding="utf-8")  # noqa: SIM115
        self.last: dict[str, float] = {}

    def add_scalar(self, tag: str, scalar_value: float, global_step: int) -> None:
        v = float(scalar_value)
        self.last[tag] = v
        self._f.write(json.dumps({"it": int(global_step), "tag": tag, "v": v}) + "\n")

    def flush(self) -> None:
        self._f.flush()

    def stop(self) -> None:
        self._f.flush()
        self._f.close()
