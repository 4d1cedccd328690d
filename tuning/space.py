"""Search spaces: what a trial samples, and how sampled values become learner, game and view settings.

A :class:`SearchSpace` is an ordered set of :class:`Param` (float, int or categorical, plus fixed values).
Every learner of :data:`~sb3_draco.population.learners.ALGORITHMS` has a default space
(:func:`default_space`), rl-zoo3 style: log scales for rates, powers of two for rollout sizes, named network
sizes, ``one_minus_gamma`` for discount factors. A YAML file overrides it (:func:`load_space`)::

    backoff_threshold: {low: 0.02, high: 0.5}      # new range
    learning_rate: {low: 1.0e-4, high: 1.0e-3, log: true}
    n_steps: {choices: [32, 64]}                   # new choices
    nu: 16                                         # fixed value: not searched
    ent_coef: null                                 # not searched: the learner's default
    gae_lambda: {type: float, low: 0.0, high: 0.9} # a constructor argument the default space leaves out

The sampled values are mapped by :func:`convert_params` to constructor arguments (``policy_kwargs`` for the
network), the tuned seat's ``AuctionConfig`` overrides (``backoff_threshold``) and the view's history length
(``nu``). The zoo-style entry points :func:`sample_draco2_params` / :func:`convert_draco2_params` and the
registries :data:`HYPERPARAMS_SAMPLER` / :data:`HYPERPARAMS_CONVERTER` follow rl-zoo3's contract (the sampler
returns constructor arguments; the env settings go to the trial's user attribute :data:`ZOO_ENV_KWARGS`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import optuna

__all__ = [
    "HYPERPARAMS_CONVERTER",
    "HYPERPARAMS_SAMPLER",
    "NET_ARCHS",
    "SPECIAL_PARAMS",
    "ZOO_ENV_KWARGS",
    "Converted",
    "Param",
    "SearchSpace",
    "convert_draco2_params",
    "convert_params",
    "default_space",
    "env_kwargs_of",
    "load_space",
    "sample_draco2_params",
    "space_from_dict",
]

#: Named network sizes (``net_arch``): hidden layers of the actor and of the critic.
NET_ARCHS: dict[str, list[int]] = {
    "tiny": [32],
    "small": [64, 64],
    "medium": [128, 128],
    "large": [256, 256],
}

#: Search names that are not constructor arguments, and where they go.
SPECIAL_PARAMS: dict[str, str] = {
    "backoff_threshold": "the tuned seat's AuctionConfig.backoff_threshold",
    "nu": "history length nu of the observation window (and DRACO2's credit window nu)",
    "one_minus_gamma": "discount factor gamma = 1 - value",
    "one_minus_gae_lambda": "GAE lambda = 1 - value",
    "net_arch": f"policy_kwargs.net_arch, by name: {', '.join(NET_ARCHS)}",
    "activation_fn": "policy_kwargs.activation_fn, by name (tanh, relu, ...)",
    "features_dim": "policy_kwargs.features_extractor_kwargs.features_dim (DracoPolicy's CNN-highway output)",
    "log_diag_init": "policy_kwargs.log_diag_init (initial log std, Cholesky policies)",
    "log_std_init": "policy_kwargs.log_std_init (initial log std, stock SB3 policies)",
    "lstm_hidden_size": "policy_kwargs.lstm_hidden_size (RecurrentPPO)",
}

#: Admissible bounds of some values (ranges and fixed values outside them are refused early).
_BOUNDS: dict[str, tuple[float, float]] = {
    "backoff_threshold": (0.0, 1.0),
    "xi": (0.0, 1.0),
    "nu": (1, math.inf),
    "n_steps": (1, math.inf),
    "batch_size": (1, math.inf),
    "n_epochs": (1, math.inf),
    "one_minus_gamma": (0.0, 1.0),
    "one_minus_gae_lambda": (0.0, 1.0),
    "gae_lambda": (0.0, 1.0),
    "gamma": (0.0, 1.0),
    "learning_rate": (0.0, math.inf),
    "curiosity_learning_rate": (0.0, math.inf),
    "credit_learning_rate": (0.0, math.inf),
    "fsp_learning_rate": (0.0, math.inf),
    "ent_coef": (0.0, math.inf),
    "extrinsic_weight": (0.0, math.inf),
    "eta_c": (0.0, math.inf),
    "features_dim": (1, math.inf),
    "lstm_hidden_size": (1, math.inf),
    "tau": (0.0, 1.0),
    "avg_reward_rate": (0.0, 1.0),
}

KINDS: tuple[str, ...] = ("float", "int", "categorical", "fixed")
_OVERRIDE_KEYS: tuple[str, ...] = ("type", "low", "high", "log", "step", "choices", "value")


@dataclasses.dataclass(frozen=True)
class Param:
    """
    One dimension of a search space.

    :param name: the search name (a constructor argument or one of :data:`SPECIAL_PARAMS`)
    :param kind: ``"float"``, ``"int"``, ``"categorical"`` or ``"fixed"`` (not searched)
    :param low: lower end (float/int)
    :param high: upper end (float/int), > ``low``
    :param log: sample on a log scale (float/int, ``low > 0``)
    :param step: discretisation step (float/int; not with ``log``)
    :param choices: the values of a categorical parameter (numbers, strings, booleans)
    :param value: the value of a fixed parameter
    """

    name: str
    kind: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    choices: tuple[Any, ...] | None = None
    value: Any = None

    def __post_init__(self) -> None:
        _validate_param(self)

    def sample(self, trial: optuna.Trial) -> Any:
        """
        The trial's value of this parameter.

        :param trial: the Optuna trial
        """
        if self.kind == "fixed":
            return self.value
        if self.kind == "categorical":
            assert self.choices is not None
            return trial.suggest_categorical(self.name, list(self.choices))
        assert self.low is not None and self.high is not None
        if self.kind == "int":
            return trial.suggest_int(
                self.name, int(self.low), int(self.high), step=int(self.step or 1), log=self.log
            )
        return trial.suggest_float(self.name, float(self.low), float(self.high), step=self.step, log=self.log)

    def to_dict(self) -> dict[str, Any]:
        """Plain form (as in a space file, with ``type``)."""
        if self.kind == "fixed":
            return {"value": self.value}
        if self.kind == "categorical":
            return {"choices": list(self.choices or ())}
        out: dict[str, Any] = {"type": self.kind, "low": self.low, "high": self.high}
        if self.log:
            out["log"] = True
        if self.step is not None:
            out["step"] = self.step
        return out

    def describe(self) -> str:
        """A short human-readable description (``[1e-05, 0.003] log``, ``{16, 32}``, ``= 16``)."""
        if self.kind == "fixed":
            return f"= {self.value!r}"
        if self.kind == "categorical":
            return "{" + ", ".join(str(c) for c in self.choices or ()) + "}"
        extra = " log" if self.log else ""
        if self.step is not None:
            extra += f" step {self.step:g}"
        return f"[{self.low:g}, {self.high:g}]{extra} ({self.kind})"


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _validate_param(p: Param) -> None:
    where = f"search space: parameter {p.name!r}"
    if not isinstance(p.name, str) or not p.name:
        raise ValueError(f"search space: parameter name {p.name!r} is invalid: must be a non-empty string")
    if p.kind not in KINDS:
        raise ValueError(f"{where}: type={p.kind!r} is invalid: must be one of {KINDS[:3]}")
    bounds = _BOUNDS.get(p.name)
    if p.kind == "fixed":
        if bounds is not None and _is_number(p.value) and not bounds[0] <= p.value <= bounds[1]:
            raise ValueError(
                f"{where}: value={p.value!r} is outside the admissible range [{bounds[0]}, {bounds[1]}]"
            )
        return
    if p.kind == "categorical":
        if not isinstance(p.choices, tuple) or not p.choices:
            raise ValueError(f"{where}: choices={p.choices!r} is invalid: must be a non-empty list")
        for c in p.choices:
            if c is not None and not isinstance(c, (bool, int, float, str)):
                raise ValueError(
                    f"{where}: choice {c!r} is invalid: choices must be numbers, strings, booleans or null "
                    "(network sizes are chosen by name, see NET_ARCHS)"
                )
            if bounds is not None and _is_number(c) and not bounds[0] <= float(c) <= bounds[1]:  # type: ignore[arg-type]
                raise ValueError(
                    f"{where}: choice {c!r} is outside the admissible range [{bounds[0]}, {bounds[1]}]"
                )
        if len(set(map(repr, p.choices))) != len(p.choices):
            raise ValueError(f"{where}: choices={list(p.choices)} has duplicates")
        return
    for key, v in (("low", p.low), ("high", p.high)):
        if not _is_number(v) or not math.isfinite(v):  # type: ignore[arg-type]
            raise ValueError(f"{where}: {key}={v!r} is invalid: must be a finite number")
    assert p.low is not None and p.high is not None
    if p.kind == "int" and (int(p.low) != p.low or int(p.high) != p.high):
        raise ValueError(f"{where}: an int range needs integer ends, got low={p.low!r}, high={p.high!r}")
    if p.low > p.high:
        raise ValueError(f"{where}: the range is inverted: low={p.low!r} > high={p.high!r}")
    if p.low == p.high:
        raise ValueError(
            f"{where}: the range is empty: low = high = {p.low!r} (fix the value instead: '{p.name}: {p.low!r}')"
        )
    if not isinstance(p.log, bool):
        raise ValueError(f"{where}: log={p.log!r} is invalid: must be true or false")
    if p.log and p.low <= 0:
        raise ValueError(f"{where}: a log range needs low > 0, got low={p.low!r}")
    if p.step is not None:
        if not _is_number(p.step) or not p.step > 0:
            raise ValueError(f"{where}: step={p.step!r} is invalid: must be a number > 0")
        if p.log:
            raise ValueError(f"{where}: step and log cannot be combined")
        if p.kind == "int" and int(p.step) != p.step:
            raise ValueError(f"{where}: step={p.step!r} is invalid for an int range: must be an integer")
    if bounds is not None and not (bounds[0] <= p.low and p.high <= bounds[1]):
        raise ValueError(
            f"{where}: the range [{p.low!r}, {p.high!r}] is outside the admissible range [{bounds[0]}, {bounds[1]}]"
        )


def _f(name: str, low: float, high: float, log: bool = False) -> Param:
    return Param(name, "float", low=low, high=high, log=log)


def _c(name: str, *choices: Any) -> Param:
    return Param(name, "categorical", choices=tuple(choices))


@dataclasses.dataclass(frozen=True)
class SearchSpace:
    """
    The search space of one learner.

    :param algo: learner name (canonical, e.g. ``"draco2-dra"``)
    :param params: the parameters, in sampling order
    """

    algo: str
    params: tuple[Param, ...]

    def __post_init__(self) -> None:
        names = [p.name for p in self.params]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"search space of {self.algo!r}: parameter(s) {dup} are given more than once")

    @property
    def names(self) -> list[str]:
        """Parameter names, in order."""
        return [p.name for p in self.params]

    @property
    def searched(self) -> list[Param]:
        """The parameters that are sampled (not fixed)."""
        return [p for p in self.params if p.kind != "fixed"]

    def sample(self, trial: optuna.Trial) -> dict[str, Any]:
        """
        Sample every parameter (fixed ones give their value).

        :param trial: the Optuna trial
        :return: search name -> value
        """
        return {p.name: p.sample(trial) for p in self.params}

    def to_dict(self) -> dict[str, Any]:
        """Plain form (name -> :meth:`Param.to_dict`), stored in the study to check that workers agree."""
        return {p.name: p.to_dict() for p in self.params}

    def table(self) -> list[tuple[str, str]]:
        """``(name, description)`` rows."""
        return [(p.name, p.describe()) for p in self.params]


# ------------------------------------------------------------------------------------------------ defaults
def _common_draco2() -> list[Param]:
    return [
        _f("backoff_threshold", 0.0, 0.8),
        _f("learning_rate", 1e-5, 3e-3, log=True),
        _c("n_steps", 16, 32, 64, 128),
        _f("ent_coef", 1e-6, 1e-1, log=True),
        _f("extrinsic_weight", 0.0, 2.0),
        _f("eta_c", 16.0, 4096.0, log=True),
        _c("nu", 8, 16, 32),
        _c("net_arch", "small", "medium", "large"),
        _c("features_dim", 32, 64, 128),
        _c("activation_fn", "tanh", "relu"),
    ]


def _draco2(variant: str) -> list[Param]:
    params = _common_draco2()
    if variant in ("cur", "dra"):
        params += [_f("xi", 0.0, 1.0), _f("curiosity_learning_rate", 1e-4, 1e-2, log=True)]
    if variant == "dra":
        params += [_f("credit_learning_rate", 1e-4, 1e-2, log=True)]
    return params


def _stock_common() -> list[Param]:
    return [
        _f("backoff_threshold", 0.0, 0.8),
        _c("nu", 8, 16, 32),
        _c("net_arch", "small", "medium", "large"),
        _c("activation_fn", "tanh", "relu"),
    ]


def _ppo(recurrent: bool = False) -> list[Param]:
    params = [
        *_stock_common(),
        _f("learning_rate", 1e-5, 3e-3, log=True),
        _c("n_steps", 32, 64, 128, 256),
        _c("batch_size", 64, 128, 256),
        _c("n_epochs", 1, 5, 10),
        _f("one_minus_gamma", 1e-3, 0.1, log=True),
        _f("one_minus_gae_lambda", 1e-3, 0.2, log=True),
        _c("clip_range", 0.1, 0.2, 0.3),
        _f("ent_coef", 1e-6, 1e-1, log=True),
    ]
    if recurrent:
        params.append(_c("lstm_hidden_size", 32, 64, 128))
    return params


def _a2c() -> list[Param]:
    return [
        *_stock_common(),
        _f("learning_rate", 1e-5, 3e-3, log=True),
        _c("n_steps", 5, 8, 16, 32),
        _f("one_minus_gamma", 1e-3, 0.1, log=True),
        _f("one_minus_gae_lambda", 1e-3, 0.2, log=True),
        _f("ent_coef", 1e-6, 1e-1, log=True),
        _f("vf_coef", 0.2, 1.0),
    ]


def _off_policy() -> list[Param]:
    return [
        *_stock_common(),
        _f("learning_rate", 1e-5, 3e-3, log=True),
        _c("batch_size", 64, 128, 256),
        _f("one_minus_gamma", 1e-3, 0.1, log=True),
        _f("tau", 1e-3, 0.05, log=True),
        _c("train_freq", 1, 4, 8),
    ]


_DEFAULTS: dict[str, Callable[[], list[Param]]] = {
    "draco2-sht": lambda: _draco2("sht"),
    "draco2-cur": lambda: _draco2("cur"),
    "draco2-dra": lambda: _draco2("dra"),
    "ppo": _ppo,
    "recurrentppo": lambda: _ppo(recurrent=True),
    "a2c": _a2c,
    "sac": _off_policy,
    "td3": _off_policy,
    "ddpg": _off_policy,
    "tqc": _off_policy,
}


def _canonical(algo: str) -> str:
    from sb3_draco.population.learners import ALIASES, algorithm_entry

    algorithm_entry(algo)  # raises a clear ValueError for unknown names
    return ALIASES.get(algo, algo)


def default_space(algo: str) -> SearchSpace:
    """
    The default search space of a learner (see ``docs/tuning.md`` for the table).

    :param algo: learner name of :data:`~sb3_draco.population.learners.ALGORITHMS` (aliases accepted)
    """
    key = _canonical(algo)
    return SearchSpace(key, tuple(_DEFAULTS[key]()))


def allowed_names(algo: str) -> list[str]:
    """
    Names a space of ``algo`` may hold: the learner's constructor arguments and :data:`SPECIAL_PARAMS`
    (``lstm_hidden_size`` for RecurrentPPO only, ``features_dim`` / ``log_diag_init`` for DRACO2 only).

    :param algo: learner name
    """
    import inspect

    from sb3_draco.population.learners import algorithm_entry

    entry = algorithm_entry(algo)
    params = inspect.signature(entry.cls.__init__).parameters
    ctor = {p for p in params if p not in ("self", "policy", "env", "policy_kwargs", "seed", "verbose")}
    ctor = {p for p in ctor if not p.startswith("_") and p not in ("tensorboard_log", "device")}
    special = set(SPECIAL_PARAMS)
    key = _canonical(algo)
    if key != "recurrentppo":
        special.discard("lstm_hidden_size")
    if key.startswith("draco2"):
        special.discard("log_std_init")
    else:
        special -= {"features_dim", "log_diag_init"}
    return sorted(ctor | special)


# ------------------------------------------------------------------------------------------------ overrides
def _override(base: Param | None, name: str, spec: Any, where: str) -> Param | None:
    try:
        return _override_unchecked(base, name, spec, where)
    except ValueError as exc:  # a Param's own check does not know the file: name it
        text = str(exc)
        if text.startswith("search space:"):
            text = f"{where}:" + text[len("search space:") :]
        raise ValueError(text) from None


def _override_unchecked(base: Param | None, name: str, spec: Any, where: str) -> Param | None:
    if spec is None:
        return None
    if not isinstance(spec, Mapping):
        if isinstance(spec, (list, tuple)) and name != "net_arch":
            raise ValueError(
                f"{where}: {name}={spec!r} is invalid: write {{choices: {list(spec)}}} for a categorical "
                "parameter (a plain list is only a fixed value for net_arch)"
            )
        return Param(name, "fixed", value=list(spec) if isinstance(spec, tuple) else spec)
    bad = sorted(set(spec) - set(_OVERRIDE_KEYS))
    if bad:
        raise ValueError(
            f"{where}: parameter {name!r} has unknown key(s) {bad}; allowed: {', '.join(_OVERRIDE_KEYS)}"
        )
    if "value" in spec:
        if len(spec) > 1:
            raise ValueError(
                f"{where}: parameter {name!r}: 'value' (fixed) cannot be combined with other keys"
            )
        return Param(name, "fixed", value=spec["value"])
    if "choices" in spec:
        extra = sorted(set(spec) - {"choices", "type"})
        if extra:
            raise ValueError(f"{where}: parameter {name!r}: 'choices' cannot be combined with {extra}")
        choices = spec["choices"]
        if not isinstance(choices, (list, tuple)):
            raise ValueError(f"{where}: parameter {name!r}: choices={choices!r} is invalid: must be a list")
        return Param(name, "categorical", choices=tuple(choices))
    kind = spec.get("type")
    if kind is None:
        if base is not None and base.kind in ("float", "int"):
            kind = base.kind
        elif "low" in spec and "high" in spec:
            both_int = all(
                isinstance(spec[k], int) and not isinstance(spec[k], bool) for k in ("low", "high")
            )
            kind = "int" if both_int else "float"
        else:
            raise ValueError(
                f"{where}: parameter {name!r} needs a full definition: {{low, high[, log, step]}}, {{choices}} "
                "or a fixed value"
            )
    if kind not in ("float", "int"):
        raise ValueError(f"{where}: parameter {name!r}: type={kind!r} is invalid: must be 'float' or 'int'")
    inherit = base is not None and base.kind == kind
    low = spec.get("low", base.low if inherit and base else None)
    high = spec.get("high", base.high if inherit and base else None)
    if low is None or high is None:
        raise ValueError(f"{where}: parameter {name!r} needs both low and high")
    # An override keeps the default's scale and step unless it says otherwise.
    log = spec.get("log", base.log if inherit and base else False)
    step = spec.get("step", base.step if inherit and base else None)
    return Param(name, kind, low=low, high=high, log=log, step=step)


def space_from_dict(
    algo: str, data: Any, base: SearchSpace | None = None, source: str = "space"
) -> SearchSpace:
    """
    Apply overrides to a search space (see the module doc for the format).

    :param algo: learner name
    :param data: mapping name -> override (a mapping, a fixed value, or ``null`` to drop the parameter)
    :param base: the space to override (default: :func:`default_space`)
    :param source: label of the overrides in error messages (e.g. the file name)
    :return: the new space (overridden parameters keep their place; new ones are appended)
    :raises ValueError: for unknown names, bad keys, empty or inverted ranges, values outside the admissible
        range
    """
    key = _canonical(algo)
    base = base if base is not None else default_space(key)
    where = f"search space {source}"
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a mapping of parameter names, got {type(data).__name__}")
    allowed = allowed_names(key)
    unknown = sorted(str(n) for n in data if n not in allowed)
    if unknown:
        raise ValueError(
            f"{where}: unknown parameter name(s) {unknown} for {key!r}; allowed: {', '.join(allowed)}"
        )
    by_name = {p.name: p for p in base.params}
    out: list[Param] = []
    for p in base.params:
        if p.name in data:
            new = _override(p, p.name, data[p.name], where)
            if new is not None:
                out.append(new)
        else:
            out.append(p)
    for name, spec in data.items():
        if name not in by_name:
            new = _override(None, name, spec, where)
            if new is not None:
                out.append(new)
    for p in out:
        if p.name == "net_arch" and p.kind == "categorical":
            bad = [c for c in p.choices or () if c not in NET_ARCHS]
            if bad:
                raise ValueError(
                    f"{where}: net_arch choices {bad} are unknown: must be among {sorted(NET_ARCHS)}"
                )
        if p.name == "activation_fn":
            from sb3_draco.common.hyperparams import ACTIVATIONS

            vals = list(p.choices or ()) if p.kind == "categorical" else [p.value]
            bad = [c for c in vals if c not in ACTIVATIONS]
            if bad:
                raise ValueError(
                    f"{where}: activation_fn value(s) {bad} are unknown: must be among {sorted(ACTIVATIONS)}"
                )
    return SearchSpace(key, tuple(out))


def load_space(path: str | Path, algo: str) -> SearchSpace:
    """
    Read search-space overrides from a YAML file and apply them to the default space of ``algo``.

    :param path: the YAML file
    :param algo: learner name
    """
    import yaml

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"search space file {str(path)!r} does not exist")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ValueError(f"search space file {str(path)!r} is not valid YAML: {exc}") from None
    return space_from_dict(algo, data, source=repr(str(path)))


# ------------------------------------------------------------------------------------------------ conversion
@dataclasses.dataclass(frozen=True)
class Converted:
    """
    A trial's settings.

    :param hyperparams: constructor arguments (``policy_kwargs`` with classes)
    :param config: ``AuctionConfig`` overrides of the tuned seat (``backoff_threshold``)
    :param history: the view's history length (``None``: the tuning run's default)
    :param derived: values computed from search names (``gamma`` from ``one_minus_gamma`` ...), for the record
    """

    hyperparams: dict[str, Any]
    config: dict[str, Any]
    history: int | None
    derived: dict[str, Any]


def convert_params(algo: str, sampled: Mapping[str, Any], n_envs: int | None = None) -> Converted:
    """
    Map sampled values to the learner's constructor arguments, the seat's config and the view's history.

    :param algo: learner name
    :param sampled: search name -> value (from :meth:`SearchSpace.sample`)
    :param n_envs: parallel games of the training view (caps on-policy ``batch_size`` at ``n_steps * n_envs``)
    """
    from sb3_draco.common.hyperparams import ACTIVATIONS

    key = _canonical(algo)
    hp: dict[str, Any] = {}
    pk: dict[str, Any] = {}
    config: dict[str, Any] = {}
    derived: dict[str, Any] = {}
    history: int | None = None
    for name, value in sampled.items():
        if name == "backoff_threshold":
            config["backoff_threshold"] = float(value)
        elif name == "nu":
            history = int(value)
            if key.startswith("draco2"):
                # DRA's credit window; SHT/CUR accept and ignore it, so the file still says what the run used.
                hp["nu"] = history
        elif name == "one_minus_gamma":
            hp["gamma"] = derived["gamma"] = 1.0 - float(value)
        elif name == "one_minus_gae_lambda":
            hp["gae_lambda"] = derived["gae_lambda"] = 1.0 - float(value)
        elif name == "net_arch":
            pk["net_arch"] = list(NET_ARCHS[value]) if isinstance(value, str) else list(value)
        elif name == "activation_fn":
            pk["activation_fn"] = ACTIVATIONS[value]
        elif name == "features_dim":
            pk.setdefault("features_extractor_kwargs", {})["features_dim"] = int(value)
        elif name in ("log_diag_init", "log_std_init", "lstm_hidden_size"):
            pk[name] = value
        else:
            hp[name] = value
    if n_envs is not None and "batch_size" in hp and "n_steps" in hp:
        cap = int(hp["n_steps"]) * int(n_envs)
        if int(hp["batch_size"]) > cap:
            hp["batch_size"] = derived["batch_size"] = cap
    if pk:
        hp["policy_kwargs"] = pk
    return Converted(hyperparams=hp, config=config, history=history, derived=derived)


# ------------------------------------------------------------------------------------------------ zoo style
#: Trial user attribute holding the env kwargs of a zoo-style sample (the threshold and the history).
ZOO_ENV_KWARGS = "env_kwargs"


def env_kwargs_of(converted: Converted) -> dict[str, Any]:
    """
    The view keyword arguments of a converted sample (``gym.make(env_id, **kwargs)`` / rl-zoo3's
    ``--env-kwargs``): ``backoff_threshold`` (an ``AuctionConfig`` field, for every seat of the single-seat view)
    and ``history`` (the window ``nu``).

    :param converted: from :func:`convert_params`
    """
    out: dict[str, Any] = dict(converted.config)
    if converted.history is not None:
        out["history"] = converted.history
    return out


def _zoo_sample(
    algo: str, trial: optuna.Trial, n_envs: int | None, additional_args: Mapping[str, Any] | None
) -> dict[str, Any]:
    space = (additional_args or {}).get("space") or default_space(algo)
    converted = convert_params(algo, space.sample(trial), n_envs)
    # rl-zoo3 passes the sample to the constructor: the env settings go to the trial, for the env factory.
    trial.set_user_attr(ZOO_ENV_KWARGS, env_kwargs_of(converted))
    return converted.hyperparams


def _zoo_sampler(algo: str) -> Callable[..., dict[str, Any]]:
    def sample(
        trial: optuna.Trial,
        n_actions: int | None = None,
        n_envs: int | None = None,
        additional_args: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        return _zoo_sample(algo, trial, n_envs, additional_args)

    sample.__name__ = f"sample_{algo.replace('-', '_')}_params"
    sample.__doc__ = (
        f"rl-zoo3-style sampler of {algo!r}: constructor arguments of a sample of the default space (or "
        f"``additional_args['space']``); the env settings are in the trial's user attribute {ZOO_ENV_KWARGS!r}."
    )
    return sample


def _zoo_converter(algo: str) -> Callable[..., dict[str, Any]]:
    def convert(sampled: Mapping[str, Any], n_envs: int | None = None) -> dict[str, Any]:
        return convert_params(algo, sampled, n_envs).hyperparams

    convert.__name__ = f"convert_{algo.replace('-', '_')}_params"
    return convert


def sample_draco2_params(
    trial: optuna.Trial,
    n_actions: int | None = None,
    n_envs: int | None = None,
    additional_args: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """
    rl-zoo3-style sampler of DRACO2 (variant ``additional_args['algo']``, default ``"draco2-dra"``), as
    rl-zoo3's ``-optimize`` calls it: the DRACO2 constructor arguments of one sample (``xi``,
    ``extrinsic_weight``, learning rates, ``nu``, ``eta_c``, ``n_steps``, ``ent_coef``, ``policy_kwargs``).
    The backoff threshold and the history length are env settings: they are left out and stored as the
    trial's user attribute :data:`ZOO_ENV_KWARGS` (``{"backoff_threshold": ..., "history": ...}``), which
    ``python -m sb3_draco.zoo`` passes to the envs. ``additional_args['space']`` replaces the default space.

    :param trial: the Optuna trial
    :param n_actions: unused (zoo signature)
    :param n_envs: parallel envs (caps on-policy batch sizes)
    :param additional_args: ``{"algo": ..., "space": SearchSpace}``
    :return: constructor keyword arguments
    """
    args = dict(additional_args or {})
    return _zoo_sample(args.get("algo", "draco2-dra"), trial, n_envs, args)


def convert_draco2_params(sampled: Mapping[str, Any], n_envs: int | None = None) -> dict[str, Any]:
    """
    DRACO2 constructor arguments of a trial's raw values (``trial.params``), as rl-zoo3's converter (the
    threshold and the history are left out: see :func:`env_kwargs_of`).

    :param sampled: the trial's raw values
    :param n_envs: unused by DRACO2
    """
    return convert_params("draco2-dra", sampled, n_envs).hyperparams


#: Learner name -> zoo-style sampler ``(trial, n_actions, n_envs, additional_args) -> constructor kwargs``.
HYPERPARAMS_SAMPLER: dict[str, Callable[..., dict[str, Any]]] = {
    name: (sample_draco2_params if name == "draco2-dra" else _zoo_sampler(name)) for name in _DEFAULTS
}
#: Learner name -> converter ``(raw values, n_envs) -> constructor arguments``.
HYPERPARAMS_CONVERTER: dict[str, Callable[..., dict[str, Any]]] = {
    name: (convert_draco2_params if name == "draco2-dra" else _zoo_converter(name)) for name in _DEFAULTS
}
