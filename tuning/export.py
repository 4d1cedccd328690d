"""Export a study's best trial as a hyperparameters file that ``sb3-draco train --hyperparams FILE`` reads."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from sb3_draco.common.hyperparams import save_hyperparams
from sb3_draco.tuning.space import convert_params

__all__ = ["best_trial", "export_pareto", "export_trial", "trial_meta", "trial_values"]


def best_trial(study: optuna.Study) -> FrozenTrial:
    """
    The trial to export: the best one (one objective), or the Pareto-optimal trial with the highest first
    objective (payoff) for a payoff/fairness study.

    :raises ValueError: the study has no completed trial
    """
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not complete:
        raise ValueError(
            f"study {study.study_name!r} has no completed trial yet ({len(study.trials)} trials in total): "
            "nothing to export"
        )
    if len(study.directions) == 1:
        return study.best_trial
    return max(study.best_trials, key=lambda t: (t.values[0], t.values[1:]))


def trial_meta(study: optuna.Study, trial: FrozenTrial) -> dict[str, Any]:
    """The informative ``meta`` block of an exported file."""
    settings = dict(study.user_attrs.get("settings") or {})
    metrics = list(study.user_attrs.get("metrics") or [f"value{i}" for i in range(len(study.directions))])
    values = trial.values or []
    return {
        "study": study.study_name,
        "trial": trial.number,
        "values": {m: (float(v) if math.isfinite(v) else None) for m, v in zip(metrics, values)},
        "params": dict(trial.params),
        "seed": trial.user_attrs.get("seed"),
        "history": trial.user_attrs.get("history", settings.get("history")),
        "scenario": settings.get("scenario"),
        "seat": settings.get("seat", 0),
        "steps": settings.get("steps"),
        "opponents": settings.get("opponents"),
        "objective": settings.get("objective"),
        "command": trial.user_attrs.get("command"),
        "versions": trial.user_attrs.get("versions"),
    }


def trial_values(study: optuna.Study, trial: FrozenTrial) -> dict[str, Any]:
    """The trial's search values: its sampled parameters plus the space's fixed values, in space order."""
    space = study.user_attrs.get("space") or {}
    fixed = trial.user_attrs.get("fixed_params") or {}
    out: dict[str, Any] = {}
    for name in space or list(trial.params) + list(fixed):
        if name in trial.params:
            out[name] = trial.params[name]
        elif name in fixed:
            out[name] = fixed[name]
    for name, value in trial.params.items():  # parameters of an older space version, if any
        out.setdefault(name, value)
    return out


def export_trial(study: optuna.Study, trial: FrozenTrial, path: str | Path) -> Path:
    """
    Write one trial's settings as a hyperparameters file.

    :param study: the study (its ``settings`` attribute gives the learner)
    :param trial: the trial
    :param path: the YAML file
    """
    settings = study.user_attrs.get("settings") or {}
    algo = settings.get("algo")
    if not algo:
        raise ValueError(
            f"study {study.study_name!r} has no 'settings' user attribute: not an sb3-draco study"
        )
    converted = convert_params(algo, trial_values(study, trial), settings.get("n_games"))
    return save_hyperparams(
        path, algo, converted.hyperparams, config=converted.config, meta=trial_meta(study, trial)
    )


def export_pareto(study: optuna.Study, folder: str | Path) -> list[Path]:
    """
    Write every Pareto-optimal trial of a multi-objective study as ``<folder>/trial_<number>.yaml``.

    :param study: the study
    :param folder: the output folder
    """
    folder = Path(folder)
    return [export_trial(study, t, folder / f"trial_{t.number}.yaml") for t in study.best_trials]
