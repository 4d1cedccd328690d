"""The hyperparameters file: one learner's tuned settings, as written by ``sb3-draco tune`` and read by ``train``.

Layout (YAML)::

    algo: draco2-dra                 # a learner name of sb3_draco.population.learners.ALGORITHMS
    hyperparams:                     # constructor arguments of that learner
      learning_rate: 0.00042
      n_steps: 64
      xi: 0.31
      policy_kwargs:
        net_arch: [128, 128]
        activation_fn: tanh          # classes are stored by name (see ACTIVATIONS, OPTIMIZERS, EXTRACTORS)
        features_extractor_kwargs: {features_dim: 64}
    config:                          # AuctionConfig fields that belong to this learner's seats
      backoff_threshold: 0.17
    meta:                            # informative only: study, trial, values, seed, versions, history ...
      study: fp-hetero-payoff-draco2-dra-payoff

Only those four keys are allowed; ``algo`` is required, the others default to empty mappings. Values that are
not YAML-native (activation functions, optimiser and extractor classes) are written as names and mapped back
on loading. :func:`load_hyperparams` validates everything a learner build would otherwise reject late: the
learner name, the constructor argument names, the class names and the ``AuctionConfig`` fields and values.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from torch import nn

__all__ = [
    "ACTIVATIONS",
    "CLASS_KEYS",
    "EXTRACTORS",
    "FILE_KEYS",
    "OPTIMIZERS",
    "HyperparamsFile",
    "decode_hyperparams",
    "encode_hyperparams",
    "load_hyperparams",
    "save_hyperparams",
]

FILE_KEYS: tuple[str, ...] = ("algo", "hyperparams", "config", "meta")

#: Activation functions by name (``policy_kwargs.activation_fn``).
ACTIVATIONS: dict[str, type[nn.Module]] = {
    "tanh": nn.Tanh,
    "relu": nn.ReLU,
    "elu": nn.ELU,
    "leaky_relu": nn.LeakyReLU,
    "gelu": nn.GELU,
    "silu": nn.SiLU,
    "sigmoid": nn.Sigmoid,
    "identity": nn.Identity,
}

#: Optimiser classes by name (``policy_kwargs.optimizer_class``).
OPTIMIZERS: dict[str, type[th.optim.Optimizer]] = {
    "adam": th.optim.Adam,
    "adamw": th.optim.AdamW,
    "rmsprop": th.optim.RMSprop,
    "sgd": th.optim.SGD,
}


def _extractors() -> dict[str, type]:
    from stable_baselines3.common.torch_layers import FlattenExtractor

    from sb3_draco.common.torch_layers import HistoryCNNHighway

    return {"HistoryCNNHighway": HistoryCNNHighway, "FlattenExtractor": FlattenExtractor}


class _LazyExtractors(Mapping[str, type]):
    """Features extractor classes by name (``policy_kwargs.features_extractor_class``), imported on first use."""

    def __getitem__(self, key: str) -> type:
        return _extractors()[key]

    def __iter__(self) -> Any:
        return iter(_extractors())

    def __len__(self) -> int:
        return len(_extractors())


EXTRACTORS: Mapping[str, type] = _LazyExtractors()

#: Keys of ``policy_kwargs`` whose values are classes, and the name tables they are stored with.
CLASS_KEYS: dict[str, Mapping[str, type]] = {
    "activation_fn": ACTIVATIONS,
    "optimizer_class": OPTIMIZERS,
    "features_extractor_class": EXTRACTORS,
}


@dataclasses.dataclass(frozen=True)
class HyperparamsFile:
    """
    The content of a hyperparameters file.

    :param algo: learner name of :data:`~sb3_draco.population.learners.ALGORITHMS` (aliases resolved),
        e.g. ``"draco2-dra"``
    :param hyperparams: constructor keyword arguments, classes mapped back from their names (``policy_kwargs``
        is a mapping, e.g. ``{"net_arch": [64, 64], "activation_fn": nn.Tanh}``)
    :param config: ``AuctionConfig`` field overrides that belong to this learner's seats (e.g.
        ``backoff_threshold``)
    :param meta: informative data (study name, trial number, objective values, seed, package versions ...)
    """

    algo: str
    hyperparams: dict[str, Any]
    config: dict[str, Any]
    meta: dict[str, Any]


# ------------------------------------------------------------------------------------------------ encoding
def _plain(value: Any, where: str, strict: bool) -> Any:
    """YAML-native form of a value: numpy scalars to Python, tuples to lists; classes must be encoded first."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{where}: key {k!r} is invalid: keys must be strings")
            out[k] = _plain(v, f"{where}.{k}", strict)
        return out
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{where}[{i}]", strict) for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), where, strict)
    if strict:
        raise ValueError(
            f"{where}={value!r} is invalid: a hyperparameters file holds YAML values only (numbers, strings, "
            f"lists, mappings); classes are allowed at policy_kwargs.{{{', '.join(CLASS_KEYS)}}} by name"
        )
    return str(value)


def _class_name(value: Any, key: str, table: Mapping[str, type], where: str) -> str:
    if isinstance(value, str):
        if value not in table:
            raise ValueError(f"{where}={value!r} is invalid: must be one of {sorted(table)}")
        return value
    for name, cls in table.items():
        if value is cls:
            return name
    raise ValueError(
        f"{where}={value!r} is invalid: only these classes can be stored, by name: "
        + ", ".join(f"{n} ({c.__module__}.{c.__name__})" for n, c in table.items())
    )


def encode_hyperparams(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """
    The YAML-native form of constructor arguments: classes of ``policy_kwargs`` replaced by their names.

    :param hyperparams: constructor arguments
    :return: a new mapping of YAML values
    :raises ValueError: naming the key of a value that cannot be stored
    """
    if not isinstance(hyperparams, Mapping):
        raise ValueError(f"hyperparams must be a mapping, got {type(hyperparams).__name__}")
    out = dict(hyperparams)
    pk = out.get("policy_kwargs")
    if pk is not None:
        if not isinstance(pk, Mapping):
            raise ValueError(f"hyperparams.policy_kwargs must be a mapping, got {pk!r}")
        pk = dict(pk)
        for key, table in CLASS_KEYS.items():
            if key in pk:
                pk[key] = _class_name(pk[key], key, table, f"hyperparams.policy_kwargs.{key}")
        out["policy_kwargs"] = pk
    return _plain(out, "hyperparams", strict=True)


def decode_hyperparams(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """
    Constructor arguments from their YAML form: class names of ``policy_kwargs`` mapped back to classes.

    :param hyperparams: the ``hyperparams`` mapping of a file
    :return: a new mapping
    :raises ValueError: for an unknown class name
    """
    out = dict(hyperparams)
    pk = out.get("policy_kwargs")
    if pk is not None:
        if not isinstance(pk, Mapping):
            raise ValueError(f"hyperparams.policy_kwargs must be a mapping, got {pk!r}")
        pk = dict(pk)
        for key, table in CLASS_KEYS.items():
            if key in pk:
                pk[key] = table[_class_name(pk[key], key, table, f"hyperparams.policy_kwargs.{key}")]
        if "net_arch" in pk and isinstance(pk["net_arch"], tuple):
            pk["net_arch"] = list(pk["net_arch"])
        out["policy_kwargs"] = pk
    return out


# ------------------------------------------------------------------------------------------------ validation
def _canonical_algo(algo: Any, where: str) -> str:
    from sb3_draco.population.learners import ALIASES, algorithm_entry

    if not isinstance(algo, str) or not algo:
        raise ValueError(f"{where}: algo={algo!r} is invalid: must be a learner name such as 'draco2-dra'")
    try:
        algorithm_entry(algo)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    return ALIASES.get(algo, algo)


def _check_config(config: Mapping[str, Any], where: str) -> None:
    from sb3_draco.envs.config import AuctionConfig

    fields = [f.name for f in dataclasses.fields(AuctionConfig)]
    unknown = sorted(set(config) - set(fields))
    if unknown:
        raise ValueError(
            f"{where}: config key(s) {unknown} are not AuctionConfig fields; allowed: {', '.join(fields)}"
        )
    try:
        AuctionConfig(**config)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: config is invalid: {exc}") from None


def _check_numbers(value: Any, where: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where}={value!r} is invalid: must be a finite number")
    if isinstance(value, Mapping):
        for k, v in value.items():
            _check_numbers(v, f"{where}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_numbers(v, f"{where}[{i}]")


def _validated(data: Any, where: str) -> HyperparamsFile:
    from sb3_draco.population.learners import check_hyperparams

    if not isinstance(data, Mapping):
        raise ValueError(
            f"{where}: expected a mapping with keys {', '.join(FILE_KEYS)}, got {type(data).__name__}"
        )
    unknown = sorted(str(k) for k in set(data) - set(FILE_KEYS))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: {', '.join(FILE_KEYS)}")
    if "algo" not in data:
        raise ValueError(f"{where}: the required key 'algo' is missing")
    algo = _canonical_algo(data["algo"], where)
    parts: dict[str, dict[str, Any]] = {}
    for key in ("hyperparams", "config", "meta"):
        value = data.get(key)
        if value is None:
            value = {}
        if not isinstance(value, Mapping):
            raise ValueError(f"{where}: {key} must be a mapping, got {value!r}")
        bad = [k for k in value if not isinstance(k, str)]
        if bad:
            raise ValueError(f"{where}: {key} has non-string key(s) {bad}")
        parts[key] = dict(value)
    _check_numbers(parts["hyperparams"], f"{where}: hyperparams")
    try:
        check_hyperparams(algo, parts["hyperparams"])
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    try:
        hyperparams = decode_hyperparams(parts["hyperparams"])
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    _check_config(parts["config"], where)
    return HyperparamsFile(algo=algo, hyperparams=hyperparams, config=parts["config"], meta=parts["meta"])


# ------------------------------------------------------------------------------------------------ files
def save_hyperparams(
    path: str | Path,
    algo: str,
    hyperparams: Mapping[str, Any],
    config: Mapping[str, Any] | None = None,
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """
    Write a hyperparameters file (validated as :func:`load_hyperparams` would read it).

    :param path: the YAML file (parent folders are created)
    :param algo: learner name (aliases are resolved, e.g. ``"draco2"`` -> ``"draco2-dra"``)
    :param hyperparams: constructor arguments; classes of ``policy_kwargs`` are stored by name
    :param config: ``AuctionConfig`` overrides of this learner's seats (e.g. ``{"backoff_threshold": 0.2}``)
    :param meta: informative data (values that are not YAML-native are stored as strings)
    :return: the path written
    """
    import yaml

    where = f"hyperparameters file {str(path)!r}"
    data = {
        "algo": _canonical_algo(algo, where),
        "hyperparams": encode_hyperparams(hyperparams),
        "config": _plain(dict(config or {}), "config", strict=True),
        "meta": _plain(dict(meta or {}), "meta", strict=False),
    }
    _validated(data, where)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = "# sb3-draco hyperparameters file: `sb3-draco train --hyperparams FILE` (see docs/tuning.md)\n"
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    path.write_text(header + text, encoding="utf-8")
    return path


def load_hyperparams(path: str | Path) -> HyperparamsFile:
    """
    Read and validate a hyperparameters file.

    :param path: the YAML file
    :return: the content, with classes mapped back from their names and ``algo`` canonical
    :raises ValueError: naming the file and the offending key or value (missing file, not YAML, not a mapping,
        unknown top-level key, unknown learner, hyperparameter names the constructor does not take, unknown
        class names, keys that are not ``AuctionConfig`` fields, invalid config values)
    """
    import yaml

    path = Path(path)
    where = f"hyperparameters file {str(path)!r}"
    if not path.is_file():
        raise ValueError(f"{where} does not exist")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ValueError(f"{where} is not valid YAML: {exc}") from None
    return _validated(data, where)
