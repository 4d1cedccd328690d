"""Optuna search over the backoff threshold, the reward weights and the learning hyperparameters.

The tuned learner plays seat 0 of a scenario's game against a fixed field of scripted (or frozen) bidders;
trials are scored on a separate evaluation view with a fixed seed. See ``docs/tuning.md``.

Modules: :mod:`~sb3_draco.tuning.space` (search spaces, YAML overrides, conversion), :mod:`~.evaluation`
(the fixed field and the measurement), :mod:`~.objective` (a trial), :mod:`~.storage` (SQLite, RDB URLs,
journal files), :mod:`~.study` (samplers, pruners, workers and the global budget), :mod:`~.export` (the best
trial as a hyperparameters file), :mod:`~.reruns` (a trial again, other seeds or values), :mod:`~.plots` and
:mod:`~.cli` (``sb3-draco tune``).

Names are loaded lazily, so that ``import sb3_draco.tuning.cli`` does not import Optuna or torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "SearchSpace": "space",
    "Param": "space",
    "default_space": "space",
    "load_space": "space",
    "space_from_dict": "space",
    "convert_params": "space",
    "sample_draco2_params": "space",
    "convert_draco2_params": "space",
    "HYPERPARAMS_SAMPLER": "space",
    "HYPERPARAMS_CONVERTER": "space",
    "DEFAULT_OPPONENTS": "evaluation",
    "EvalResult": "evaluation",
    "evaluate": "evaluation",
    "parse_opponents": "evaluation",
    "TuneSettings": "objective",
    "TuneObjective": "objective",
    "TrialEvalCallback": "objective",
    "train_and_evaluate": "objective",
    "make_storage": "storage",
    "parse_storage": "storage",
    "default_storage_url": "storage",
    "make_sampler": "study",
    "make_pruner": "study",
    "open_study": "study",
    "run_worker": "study",
    "best_trial": "export",
    "export_trial": "export",
    "write_plots": "plots",
    "rerun": "reruns",
    "settings_of": "reruns",
    "add_tune_parser": "cli",
    "run_tune": "cli",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'sb3_draco.tuning' has no attribute {name!r}")
    return getattr(importlib.import_module(f"sb3_draco.tuning.{module}"), name)
