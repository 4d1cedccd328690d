"""Apply a tuned hyperparameters file (``sb3-draco train --hyperparams FILE``) to a population."""

from __future__ import annotations

import warnings
from pathlib import Path

from sb3_draco.common.hyperparams import HyperparamsFile, load_hyperparams
from sb3_draco.population.learners import ALIASES
from sb3_draco.population.spec import LearnerSpec, PopulationSpec

__all__ = ["apply_hyperparams", "apply_hyperparams_file"]


def apply_hyperparams(spec: PopulationSpec, tuned: HyperparamsFile) -> PopulationSpec:
    """
    Give every learner of ``tuned.algo`` the tuned hyperparameters (on top of its own) and apply the tuned
    ``config`` fields: ``backoff_threshold`` only on those learners' seats (the paper treats it as the bidder's own
    parameter), any other field to the whole game. The history length is the whole population's, so a tuned
    ``meta.history`` is not applied; a ``UserWarning`` says so when it differs from ``spec.history``.

    :param spec: the population
    :param tuned: the loaded file
    :return: the new spec
    """
    algo = ALIASES.get(tuned.algo, tuned.algo)
    targets = [ls for ls in spec.learners if ALIASES.get(ls.algo, ls.algo) == algo]
    if not targets:
        have = sorted({ls.algo for ls in spec.learners})
        raise ValueError(
            f"--hyperparams: the file tunes {tuned.algo!r} but population {spec.name!r} has no such learner "
            f"(it has {have})"
        )
    learners = tuple(
        LearnerSpec(ls.name, ls.algo, ls.seats, {**ls.hyperparams, **tuned.hyperparams}, ls.reward_mode)
        if ls in targets
        else ls
        for ls in spec.learners
    )
    changes = dict(tuned.config)
    config = spec.config
    if "backoff_threshold" in changes:
        value = changes.pop("backoff_threshold")
        n = config.n_bidders
        current = config.backoff_threshold
        per_seat = list(current) if isinstance(current, tuple) else [float(current)] * n
        for ls in targets:
            for s in ls.seats:
                per_seat[s] = float(value)
        config = config.replace(backoff_threshold=tuple(per_seat))
    if changes:
        config = config.replace(**changes)
    tuned_history = tuned.meta.get("history")
    if isinstance(tuned_history, int) and tuned_history != spec.history:
        warnings.warn(
            f"--hyperparams: {tuned.algo!r} was tuned with history={tuned_history}, population {spec.name!r} uses "
            f"history={spec.history} (give --history {tuned_history} to match)",
            UserWarning,
            stacklevel=2,
        )
    return spec.replace(learners=learners, config=config)


def apply_hyperparams_file(spec: PopulationSpec, path: str | Path) -> PopulationSpec:
    """
    :func:`apply_hyperparams` with a file written by ``sb3-draco tune`` (or by hand).

    :param spec: the population
    :param path: the YAML file
    """
    from sb3_draco.population.validation import check_hyperparam_values

    tuned = load_hyperparams(path)
    new = apply_hyperparams(spec, tuned)
    targets = [a.name for a, b in zip(spec.learners, new.learners) if a.hyperparams != b.hyperparams]
    where = f"hyperparams file {str(path)!r}: learner(s) {targets} ({tuned.algo})"
    for ls in new.learners:
        if ls.name in targets:
            check_hyperparam_values(ls.algo, ls.hyperparams, where)
    return new
