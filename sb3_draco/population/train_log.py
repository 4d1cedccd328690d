"""Learner statistics of a population run: every learner's SB3 logger writes to one long-format ``train.csv``."""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stable_baselines3.common.logger import KVWriter, Logger, TensorBoardOutputFormat

from sb3_draco.population.recorder import count_csv_rows
from sb3_draco.population.schema import TRAIN_COLUMNS

__all__ = ["TrainTable", "learner_logger"]


class TrainTable:
    """
    ``train.csv`` of one seed, shared by the learners (they log one at a time: the hub runs them in turns).

    :param path: the file (appended to)
    :param seed: run seed (a column)
    :param step_fn: the current engine step
    """

    def __init__(self, path: str | Path, seed: int, step_fn: Callable[[], int]) -> None:
        self.path = Path(path)
        self.seed = seed
        self.step_fn = step_fn
        new = not self.path.exists() or self.path.stat().st_size == 0
        self.rows_written = 0 if new else count_csv_rows(self.path)
        self._file = self.path.open("a", newline="", encoding="utf-8")
        self._writer = csv.writer(self._file)
        if new:
            self._writer.writerow(TRAIN_COLUMNS)

    def write(self, learner: str, label: str, values: dict[str, Any]) -> None:
        """Append one row per numeric value."""
        step = self.step_fn()
        for key, value in sorted(values.items()):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                continue
            if isinstance(value, float) and math.isnan(value):
                continue
            self._writer.writerow((self.seed, step, learner, label, key, repr(float(value))))
            self.rows_written += 1
        self._file.flush()

    def close(self) -> None:
        """Close the file."""
        if not self._file.closed:
            self._file.close()


_WALL_CLOCK_KEYS = frozenset({"time/fps", "time/time_elapsed"})


class _TableWriter(KVWriter):
    def __init__(self, table: TrainTable, learner: str, label: str) -> None:
        self.table, self.learner, self.label = table, learner, label

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, Any], step: int = 0) -> None:
        # Wall-clock keys go to TensorBoard only, so that seeded runs write identical tables.
        kept = {
            k: v
            for k, v in key_values.items()
            if k not in _WALL_CLOCK_KEYS and "csv" not in (key_excluded.get(k) or ())
        }
        self.table.write(self.learner, self.label, kept)

    def close(self) -> None:
        """The table is closed by its owner."""


def learner_logger(table: TrainTable, learner: str, label: str, tb_dir: str | Path | None) -> Logger:
    """
    An SB3 logger writing to the shared ``train.csv`` and, when ``tb_dir`` is given, to TensorBoard.

    :param table: the shared table
    :param learner: learner name
    :param label: algorithm type
    :param tb_dir: TensorBoard folder of this learner (None: none)
    """
    formats: list[KVWriter] = [_TableWriter(table, learner, label)]
    if tb_dir is not None:
        Path(tb_dir).mkdir(parents=True, exist_ok=True)
        formats.append(TensorBoardOutputFormat(str(tb_dir)))
    return Logger(folder=None if tb_dir is None else str(tb_dir), output_formats=formats)
