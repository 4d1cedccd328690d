"""Studies and workers: create or join a study by name, run trials until the global budget is used.

Any number of worker processes, on one machine or many, run :func:`run_worker` on the same storage and study
name. Before every trial a worker fails the stale trials of dead workers (heartbeat storages; their retries
are enqueued) and counts the trials that use the budget (COMPLETE, PRUNED, RUNNING); it stops when that count
reaches ``n_trials``, so the budget is global across workers (two workers that check at the same instant may
overshoot it by one trial each). The first worker stores the study settings and the search space in the study's
user attributes; a worker whose settings differ is refused with a ``ValueError`` before any trial.
"""

from __future__ import annotations

import dataclasses
import sys
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

from sb3_draco.tuning.objective import TuneObjective, TuneSettings
from sb3_draco.tuning.space import SearchSpace

__all__ = [
    "BUDGET_STATES",
    "PRUNERS",
    "SAMPLERS",
    "WorkerReport",
    "budget_used",
    "make_pruner",
    "make_sampler",
    "open_study",
    "run_worker",
    "sampler_seed",
]

SAMPLERS: tuple[str, ...] = ("auto", "tpe", "random", "nsga2")
PRUNERS: tuple[str, ...] = ("median", "halving", "hyperband", "none")
#: Trial states that use the global budget (FAIL does not: a dead worker's trial is retried).
BUDGET_STATES: tuple[TrialState, ...] = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING)


def sampler_seed(seed: int, worker_index: int) -> int:
    """
    The sampler seed of a worker: distinct workers (``--worker-index``) draw distinct streams.

    :param seed: the study seed
    :param worker_index: the worker's index
    """
    state = np.random.SeedSequence([int(seed), int(worker_index), 7]).generate_state(1, dtype=np.uint32)
    return int(state[0])


def make_sampler(
    name: str,
    seed: int,
    n_objectives: int = 1,
    n_startup_trials: int = 5,
    population_size: int = 10,
) -> optuna.samplers.BaseSampler:
    """
    The sampler of a worker.

    :param name: ``"auto"`` (TPE for one objective, NSGA-II for two), ``"tpe"`` (multivariate, constant liar,
        as Optuna 5 defaults but pinned), ``"random"`` or ``"nsga2"``
    :param seed: sampler seed
    :param n_objectives: number of objectives
    :param n_startup_trials: random trials before TPE models the results
    :param population_size: NSGA-II population size
    """
    if name not in SAMPLERS:
        raise ValueError(f"sampler={name!r} is invalid: must be one of {SAMPLERS}")
    if name == "auto":
        name = "tpe" if n_objectives == 1 else "nsga2"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if name == "tpe":
            return optuna.samplers.TPESampler(
                n_startup_trials=n_startup_trials, seed=seed, multivariate=True, constant_liar=True
            )
        if name == "random":
            return optuna.samplers.RandomSampler(seed=seed)
        return optuna.samplers.NSGAIISampler(population_size=population_size, seed=seed)


def make_pruner(
    name: str, settings: TuneSettings, n_startup_trials: int = 5, n_warmup_steps: int | None = None
) -> optuna.pruners.BasePruner:
    """
    The pruner of a worker (reports are at steps ``k * eval_every``).

    :param name: ``"median"``, ``"halving"`` (successive halving), ``"hyperband"`` or ``"none"``; multi-objective
        studies cannot prune and always get ``"none"``
    :param settings: the study settings
    :param n_startup_trials: trials that complete before the median pruner prunes
    :param n_warmup_steps: steps before a trial can be pruned (median; default a third of the steps)
    """
    if name not in PRUNERS:
        raise ValueError(f"pruner={name!r} is invalid: must be one of {PRUNERS}")
    if len(settings.metrics) > 1 or name == "none":
        return optuna.pruners.NopPruner()
    if name == "median":
        warmup = settings.steps // 3 if n_warmup_steps is None else n_warmup_steps
        return optuna.pruners.MedianPruner(n_startup_trials=n_startup_trials, n_warmup_steps=warmup)
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(
            min_resource=settings.eval_every, reduction_factor=3, min_early_stopping_rate=0
        )
    return optuna.pruners.HyperbandPruner(
        min_resource=settings.eval_every, max_resource=settings.steps, reduction_factor=3
    )


def open_study(
    storage: Any,
    study_name: str,
    settings: TuneSettings,
    space: SearchSpace,
    sampler: optuna.samplers.BaseSampler | None = None,
    pruner: optuna.pruners.BasePruner | None = None,
) -> optuna.Study:
    """
    Create the study or join it, and check that its settings and search space are this worker's.

    :param storage: an Optuna storage (:func:`~sb3_draco.tuning.storage.make_storage`)
    :param study_name: the study name (workers join by name)
    :param settings: the trials' settings
    :param space: the search space
    :param sampler: this worker's sampler
    :param pruner: this worker's pruner
    :raises ValueError: the study exists with other settings, another space, or other objective directions
    """
    directions: list[Any] = ["maximize"] * len(settings.metrics)
    if not isinstance(study_name, str) or not study_name.strip():
        raise ValueError(f"study={study_name!r} is invalid: must be a non-empty name")
    try:
        existing = optuna.load_study(study_name=study_name, storage=storage)
    except KeyError:
        existing = None
    if existing is not None and len(existing.directions) != len(directions):
        raise ValueError(
            f"study {study_name!r} exists with {len(existing.directions)} objective(s), this worker has "
            f"{len(directions)} (objective={settings.objective!r}): use another --study name"
        )
    study = optuna.create_study(
        storage=storage,
        study_name=study_name,
        sampler=sampler,
        pruner=pruner,
        directions=directions,
        load_if_exists=True,
    )
    mine = {"settings": settings.to_dict(), "space": space.to_dict(), "metrics": list(settings.metrics)}
    attrs = study.user_attrs
    for key, value in mine.items():
        if key not in attrs:
            study.set_user_attr(key, value)
        elif attrs[key] != value:
            diff = _diff(attrs[key], value) if isinstance(value, dict) else f"{attrs[key]!r} != {value!r}"
            raise ValueError(
                f"study {study_name!r} was created with other {key}: {diff}; a worker must use the settings "
                "and search space of the study it joins (or another --study name)"
            )
    return study


def _diff(theirs: Any, mine: dict[str, Any]) -> str:
    if not isinstance(theirs, dict):
        return f"{theirs!r} != {mine!r}"
    keys = sorted(set(theirs) | set(mine))
    parts = [
        f"{k}: study {theirs.get(k)!r}, worker {mine.get(k)!r}" for k in keys if theirs.get(k) != mine.get(k)
    ]
    return "; ".join(parts)


def budget_used(study: optuna.Study) -> int:
    """Trials that use the global budget: COMPLETE, PRUNED and RUNNING (FAIL trials are retried instead)."""
    return len(study.get_trials(deepcopy=False, states=BUDGET_STATES))


@dataclasses.dataclass
class WorkerReport:
    """
    What one worker did.

    :param trials: numbers of the trials this worker ran
    :param stopped_by: ``"budget"``, ``"max_worker_trials"`` or ``"timeout"``
    """

    trials: list[int] = dataclasses.field(default_factory=list)
    stopped_by: str = "budget"


def run_worker(
    study: optuna.Study,
    objective: TuneObjective,
    n_trials: int,
    max_worker_trials: int | None = None,
    timeout: float | None = None,
    log: Callable[[str], None] | None = None,
) -> WorkerReport:
    """
    Run trials of the study until the global budget is used (or this worker's own limits).

    :param study: the study (see :func:`open_study`)
    :param objective: the objective
    :param n_trials: global budget: stop when the study has this many COMPLETE/PRUNED/RUNNING trials
    :param max_worker_trials: at most this many trials from this worker (``None``: no limit)
    :param timeout: start no trial after this many seconds (``None``: no limit)
    :param log: where progress lines go (default: stderr)
    """
    say = log if log is not None else (lambda msg: print(msg, file=sys.stderr, flush=True))
    report = WorkerReport()
    start = time.monotonic()
    storage = study._storage
    heartbeat = (
        isinstance(storage, optuna.storages.RDBStorage) and storage.get_heartbeat_interval() is not None
    )
    if heartbeat:
        _fail_stale(study)
    _warn_same_index(study, objective.worker_index, say)

    def record(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        report.trials.append(trial.number)
        if trial.state == TrialState.PRUNED:
            outcome = f"PRUNED ({trial.user_attrs.get('pruned_reason')})"
        else:
            outcome = f"{trial.state.name} {trial.values}"
        params = ", ".join(
            f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in trial.params.items()
        )
        say(f"trial {trial.number} {outcome} [{budget_used(study)}/{n_trials}] {params}")

    while True:
        if heartbeat:
            _fail_stale(study)
        if budget_used(study) >= n_trials:
            report.stopped_by = "budget"
            break
        if max_worker_trials is not None and len(report.trials) >= max_worker_trials:
            report.stopped_by = "max_worker_trials"
            break
        if timeout is not None and time.monotonic() - start >= timeout:
            report.stopped_by = "timeout"
            break
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.optimize(objective, n_trials=1, callbacks=[record], gc_after_trial=True)
    return report


def _warn_same_index(study: optuna.Study, index: int, say: Callable[[str], None]) -> None:
    running = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    same = [t.number for t in running if (t.user_attrs.get("worker") or {}).get("index") == index]
    if same:
        say(
            f"warning: trials {same} are running in workers with the same --worker-index {index}; give every "
            "worker its own index, or their samplers draw the same random start-up points"
        )


def _fail_stale(study: optuna.Study) -> None:
    """Mark the trials of dead workers FAIL (their retries are enqueued by the storage's callback)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)
