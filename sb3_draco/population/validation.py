"""Checks of a population's learners before anything is written: names and values of their hyperparameters.

The algorithms' constructors check some values themselves, but only once the run folder exists, and stock SB3
takes a NaN learning rate without a word. These checks run first, so that a corrected command can reuse the
same ``--out``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any

from sb3_draco.population.learners import check_hyperparams
from sb3_draco.population.spec import PopulationSpec

__all__ = ["RANGES", "check_hyperparam_values", "check_population"]

#: Hyperparameter -> (low, high, low open, kind) for the constructor arguments the stock algorithms and DRACO2
#: share; kind ``"int"`` needs an integer. A learning rate may also be a schedule (a callable), which is left alone.
RANGES: dict[str, tuple[float, float, bool, str]] = {
    "learning_rate": (0.0, math.inf, True, "float"),
    "gamma": (0.0, 1.0, False, "float"),
    "gae_lambda": (0.0, 1.0, False, "float"),
    "ent_coef": (0.0, math.inf, False, "float"),
    "vf_coef": (0.0, math.inf, False, "float"),
    "max_grad_norm": (0.0, math.inf, True, "float"),
    "clip_range": (0.0, math.inf, True, "float"),
    "tau": (0.0, 1.0, False, "float"),
    "n_steps": (1, math.inf, False, "int"),
    "batch_size": (1, math.inf, False, "int"),
    "n_epochs": (1, math.inf, False, "int"),
    "buffer_size": (1, math.inf, False, "int"),
    "learning_starts": (0, math.inf, False, "int"),
    "gradient_steps": (-1, math.inf, False, "int"),
}


def _allowed(low: float, high: float, low_open: bool, kind: str) -> str:
    what = "an integer" if kind == "int" else "a finite number"
    lo = f"> {low:g}" if low_open else f">= {low:g}"
    return f"{what} {lo}" if high == math.inf else f"{what} in [{low:g}, {high:g}]"


def _bad_number(value: Any, path: str) -> str | None:
    """The first NaN/inf among ``value`` (nested mappings and lists searched), as ``"path=value"``."""
    if isinstance(value, bool):
        return None
    if isinstance(value, numbers.Real) and not math.isfinite(float(value)):
        return f"{path}={value!r}"
    if isinstance(value, Mapping):
        for k, v in value.items():
            found = _bad_number(v, f"{path}.{k}")
            if found:
                return found
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            found = _bad_number(v, f"{path}[{i}]")
            if found:
                return found
    return None


def check_hyperparam_values(algo: str, hyperparams: Mapping[str, Any], where: str) -> None:
    """
    Reject unknown names, NaN/inf anywhere in the values, and out-of-range values of :data:`RANGES`.

    :param algo: learner name (see :data:`~sb3_draco.population.learners.ALGORITHMS`)
    :param hyperparams: constructor arguments
    :param where: what the message names first (the file and the learner)
    :raises ValueError: naming ``where``, the field and the allowed range
    """
    try:
        check_hyperparams(algo, hyperparams)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    for name, value in hyperparams.items():
        bad = _bad_number(value, name)
        if bad:
            raise ValueError(
                f"{where}: hyperparameter {bad} is invalid: must be finite (NaN/inf are rejected)"
            )
        if name not in RANGES or callable(value):
            continue
        low, high, low_open, kind = RANGES[name]
        allowed = _allowed(low, high, low_open, kind)
        integral = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        if kind == "int" and not integral:
            raise ValueError(f"{where}: hyperparameter {name}={value!r} is invalid: must be {allowed}")
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            if name == "clip_range" or name == "ent_coef":  # SB3 also takes schedules and "auto" here
                continue
            raise ValueError(f"{where}: hyperparameter {name}={value!r} is invalid: must be {allowed}")
        x = float(value)
        if x < low or (low_open and x == low) or x > high:
            raise ValueError(f"{where}: hyperparameter {name}={value!r} is invalid: must be {allowed}")


def check_population(spec: PopulationSpec, source: str | None = None) -> None:
    """
    Check every learner's hyperparameters (see :func:`check_hyperparam_values`).

    :param spec: the population
    :param source: the file it came from, named in the message (None: the population's name)
    """
    origin = source if source is not None else f"population {spec.name!r}"
    for ls in spec.learning:
        check_hyperparam_values(ls.algo, ls.hyperparams, f"{origin}: learner {ls.name!r} ({ls.algo})")
