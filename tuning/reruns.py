"""Re-run a trial of a study outside Optuna: other seeds, or some values changed (e.g. the paper's threshold)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import optuna
from optuna.trial import FrozenTrial

from sb3_draco.tuning.export import trial_values
from sb3_draco.tuning.objective import TrialResult, TuneSettings, train_and_evaluate

__all__ = ["rerun", "settings_of"]


def settings_of(study: optuna.Study) -> TuneSettings:
    """
    The :class:`~sb3_draco.tuning.objective.TuneSettings` a study was created with.

    :raises ValueError: the study has no ``settings`` user attribute (not an sb3-draco study)
    """
    data = study.user_attrs.get("settings")
    if not isinstance(data, Mapping):
        raise ValueError(
            f"study {study.study_name!r} has no 'settings' user attribute: not an sb3-draco study"
        )
    return TuneSettings(**{**data, "opponents": tuple(data.get("opponents") or ())})


def rerun(
    study: optuna.Study,
    trial: FrozenTrial | int,
    seeds: Iterable[int] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> list[TrialResult]:
    """
    Train and evaluate a trial's configuration again, once per seed.

    With the trial's own seed (the default) and no overrides the result is the trial's (runs are seeded).

    :param study: the study
    :param trial: the trial or its number
    :param seeds: seeds of the runs (default: the trial's ``seed`` user attribute)
    :param overrides: search values to change, e.g. ``{"backoff_threshold": 0.1}``
    :return: one result per seed
    """
    if isinstance(trial, int):
        trial = study.trials[trial]
    settings = settings_of(study)
    sampled = {**trial_values(study, trial), **dict(overrides or {})}
    run_seeds = list(seeds) if seeds is not None else [int(trial.user_attrs["seed"])]
    return [train_and_evaluate(settings, sampled, seed, report=False) for seed in run_seeds]
