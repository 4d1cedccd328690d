"""What a population is: the game, and which learner (or scripted/frozen bidder) owns which seats.

A :class:`PopulationSpec` is plain data: it is validated here, built into learners by
:mod:`sb3_draco.population.learners` and run by :class:`~sb3_draco.population.runner.PopulationRunner`.
It is read from YAML (:func:`load_population`) or built from a named scenario
(:func:`~sb3_draco.population.scenarios.get_scenario`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sb3_draco.envs.config import AuctionConfig

__all__ = [
    "ACTION_MODES",
    "CONFIG_PRESETS",
    "REWARD_MODES",
    "LearnerSpec",
    "PopulationSpec",
    "load_population",
    "population_from_dict",
]

REWARD_MODES: tuple[str, ...] = ("payoff", "payoff+extrinsic", "extrinsic")
ACTION_MODES: tuple[str, ...] = ("absolute", "shading")

#: ``config: <name>`` in a population file picks one of these ``AuctionConfig`` presets.
CONFIG_PRESETS: dict[str, Any] = {
    "paper_fp": AuctionConfig.paper_fp,
    "paper_sp": AuctionConfig.paper_sp,
    "original_fp": AuctionConfig.original_fp,
    "original_sp": AuctionConfig.original_sp,
    "textbook_fp": AuctionConfig.textbook_fp,
    "textbook_sp": AuctionConfig.textbook_sp,
    "textbook_fp_reverse": AuctionConfig.textbook_fp_reverse,
    "textbook_sp_reverse": AuctionConfig.textbook_sp_reverse,
}


@dataclasses.dataclass(frozen=True)
class LearnerSpec:
    """
    One player of the population.

    :param name: unique label (metrics rows, checkpoints, logs), e.g. ``"dra0"``
    :param algo: a learner name of :data:`~sb3_draco.population.learners.ALGORITHMS` (``"draco2-dra"``,
        ``"ppo"``, ...), ``"scripted:<bidder>"`` (a scripted bidder of ``sb3_draco.envs.SCRIPTED_BIDDERS``) or
        ``"frozen:<path to a saved model .zip>"``
    :param seats: the seats it plays in every game (several seats = parameter sharing)
    :param hyperparams: constructor arguments of the learner (scripted: of the bidder)
    :param reward_mode: what its reward is: ``"payoff"`` (immediate payoffs; the extrinsic signal is in
        ``info["extrinsic_reward"]``, which DRACO2 reads itself), ``"payoff+extrinsic"`` or ``"extrinsic"``
    """

    name: str
    algo: str
    seats: tuple[int, ...]
    hyperparams: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    reward_mode: str = "payoff"

    @property
    def kind(self) -> str:
        """``"learner"``, ``"scripted"`` or ``"frozen"``."""
        if self.algo.startswith("scripted:"):
            return "scripted"
        if self.algo.startswith("frozen:"):
            return "frozen"
        return "learner"

    @property
    def label(self) -> str:
        """The algorithm type reported in tables and plots (``"DRA"``, ``"CUR"``, ``"SHT"``, ``"PPO"``, ...)."""
        if self.algo.startswith("draco2-"):
            return self.algo.split("-", 1)[1].upper()
        if self.kind != "learner":
            return self.algo.split(":", 1)[1] if self.kind == "scripted" else "frozen"
        return self.algo.upper()

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (as in a population file)."""
        return {
            "name": self.name,
            "algo": self.algo,
            "seats": list(self.seats),
            "hyperparams": dict(self.hyperparams),
            "reward_mode": self.reward_mode,
        }


@dataclasses.dataclass(frozen=True)
class PopulationSpec:
    """
    A whole population: the game and its players.

    :param config: the auction game
    :param learners: the players; together they own every seat exactly once
    :param n_games: parallel games (every learner plays its seats in all of them)
    :param history: ``nu``, the number of past decisions in every observation (``None``: current features only)
    :param action_mode: ``"absolute"`` or ``"shading"`` (textbook mode only)
    :param name: a label (the scenario name, or the population file's stem)
    """

    config: AuctionConfig
    learners: tuple[LearnerSpec, ...]
    n_games: int = 16
    history: int | None = 16
    action_mode: str = "absolute"
    name: str = "custom"

    def __post_init__(self) -> None:
        _validate(self)

    def replace(self, **changes: Any) -> PopulationSpec:
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    @property
    def learning(self) -> tuple[LearnerSpec, ...]:
        """The players that learn (not scripted, not frozen)."""
        return tuple(spec for spec in self.learners if spec.kind == "learner")

    def seat_owner(self) -> list[LearnerSpec]:
        """The owner of every seat, in seat order."""
        owner: dict[int, LearnerSpec] = {}
        for spec in self.learners:
            for s in spec.seats:
                owner[s] = spec
        return [owner[s] for s in range(self.config.n_bidders)]

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form, readable by :func:`population_from_dict` (the config in full)."""
        return {
            "name": self.name,
            "config": self.config.to_dict(),
            "n_games": self.n_games,
            "history": self.history,
            "action_mode": self.action_mode,
            "learners": [spec.to_dict() for spec in self.learners],
        }


def _validate(spec: PopulationSpec) -> None:
    where = f"population {spec.name!r}"
    if not isinstance(spec.config, AuctionConfig):
        raise TypeError(f"{where}: config must be an AuctionConfig, got {type(spec.config).__name__}")
    n = spec.config.n_bidders
    if isinstance(spec.n_games, bool) or not isinstance(spec.n_games, int) or spec.n_games < 1:
        raise ValueError(f"{where}: n_games={spec.n_games!r} is invalid: must be an integer >= 1")
    if spec.history is not None and (
        isinstance(spec.history, bool) or not isinstance(spec.history, int) or spec.history < 1
    ):
        raise ValueError(f"{where}: history={spec.history!r} is invalid: must be None or an integer >= 1")
    if spec.action_mode not in ACTION_MODES:
        raise ValueError(
            f"{where}: action_mode={spec.action_mode!r} is invalid: must be one of {ACTION_MODES}"
        )
    if not spec.learners:
        raise ValueError(f"{where}: learners is empty: the {n} seats need owners")
    names = [s.name for s in spec.learners]
    dup = sorted({x for x in names if names.count(x) > 1})
    if dup:
        raise ValueError(f"{where}: learner names {dup} are used more than once: names must be unique")
    seen: dict[int, str] = {}
    for ls in spec.learners:
        if not isinstance(ls.name, str) or not ls.name or "/" in ls.name:
            raise ValueError(
                f"{where}: learner name {ls.name!r} is invalid: must be a non-empty string without '/'"
            )
        if not isinstance(ls.algo, str) or not ls.algo:
            raise ValueError(
                f"{where}: learner {ls.name!r}: algo={ls.algo!r} is invalid: must be a non-empty string"
            )
        if ls.reward_mode not in REWARD_MODES:
            raise ValueError(
                f"{where}: learner {ls.name!r}: reward_mode={ls.reward_mode!r} is invalid: must be one of {REWARD_MODES}"
            )
        if not isinstance(ls.hyperparams, Mapping):
            raise ValueError(
                f"{where}: learner {ls.name!r}: hyperparams must be a mapping, got {ls.hyperparams!r}"
            )
        if not ls.seats:
            raise ValueError(f"{where}: learner {ls.name!r} owns no seat: seats must list at least one seat")
        for s in ls.seats:
            if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s < n:
                raise ValueError(
                    f"{where}: learner {ls.name!r}: seat {s!r} is invalid: must be an integer in [0, {n - 1}] "
                    f"(the game has n_bidders={n})"
                )
            if s in seen:
                raise ValueError(
                    f"{where}: seat {s} is owned by both {seen[s]!r} and {ls.name!r}: one owner per seat"
                )
            seen[s] = ls.name
    missing = sorted(set(range(n)) - set(seen))
    if missing:
        raise ValueError(
            f"{where}: seats {missing} have no owner: the {len(spec.learners)} learners own {len(seen)} of the "
            f"game's n_bidders={n} seats; every seat needs exactly one owner"
        )


# ---------------------------------------------------------------------------------------------- files
_TOP_KEYS = ("name", "config", "config_overrides", "n_games", "history", "action_mode", "learners")
_LEARNER_KEYS = ("name", "algo", "seats", "hyperparams", "reward_mode")


def _config_from(value: Any, overrides: Any, where: str) -> AuctionConfig:
    if overrides is None:
        overrides = {}
    if not isinstance(overrides, Mapping):
        raise ValueError(
            f"{where}: config_overrides must be a mapping of AuctionConfig fields, got {overrides!r}"
        )
    unknown = sorted(set(overrides) - set(AuctionConfig.field_names()))
    if unknown:
        raise ValueError(
            f"{where}: config_overrides has unknown AuctionConfig field(s) {unknown}; allowed: "
            f"{', '.join(AuctionConfig.field_names())}"
        )
    if value is None:
        value = "paper_fp"
    if isinstance(value, str):
        if value not in CONFIG_PRESETS:
            raise ValueError(
                f"{where}: config={value!r} is invalid: must be one of {sorted(CONFIG_PRESETS)} or a mapping"
            )
        return CONFIG_PRESETS[value](**overrides)
    if isinstance(value, Mapping):
        data = dict(value)
        preset = data.pop("preset", None)
        if preset is not None:
            return _config_from(preset, {**data, **overrides}, where)
        return AuctionConfig.from_dict({**data, **overrides})
    raise ValueError(f"{where}: config={value!r} is invalid: must be a preset name or a mapping of fields")


def population_from_dict(data: Any, name: str = "custom") -> PopulationSpec:
    """
    Build a population from its plain form::

        config: paper_fp                  # preset name, or a mapping of AuctionConfig fields (optional "preset")
        config_overrides: {extrinsic_signal: fairness}
        n_games: 16
        history: 16
        learners:
          - {name: dra, algo: draco2-dra, seats: [0, 1], hyperparams: {learning_rate: 0.001}}
          - {name: ppo, algo: ppo, seats: [2]}
          - {name: bots, algo: "scripted:random", seats: [3, 4, 5]}

    :param data: the mapping
    :param name: label used when ``data`` has no ``name``
    :return: the validated spec
    """
    where = f"population {name!r}"
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a mapping with keys {_TOP_KEYS}, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: {', '.join(_TOP_KEYS)}")
    config = _config_from(data.get("config"), data.get("config_overrides"), where)
    raw = data.get("learners")
    if not isinstance(raw, Sequence) or isinstance(raw, (str, bytes)) or not raw:
        raise ValueError(f"{where}: learners must be a non-empty list of mappings with keys {_LEARNER_KEYS}")
    learners = []
    for i, item in enumerate(raw):
        if not isinstance(item, Mapping):
            raise ValueError(
                f"{where}: learners[{i}] must be a mapping with keys {_LEARNER_KEYS}, got {item!r}"
            )
        bad = sorted(set(item) - set(_LEARNER_KEYS))
        if bad:
            raise ValueError(
                f"{where}: learners[{i}] has unknown key(s) {bad}; allowed: {', '.join(_LEARNER_KEYS)}"
            )
        for key in ("algo", "seats"):
            if key not in item:
                raise ValueError(f"{where}: learners[{i}] lacks the required key {key!r}")
        seats = item["seats"]
        if isinstance(seats, int) and not isinstance(seats, bool):
            seats = [seats]
        if not isinstance(seats, Sequence) or isinstance(seats, (str, bytes)):
            raise ValueError(
                f"{where}: learners[{i}].seats={seats!r} is invalid: must be a list of seat numbers"
            )
        learners.append(
            LearnerSpec(
                name=str(item.get("name", f"{item['algo']}{i}")),
                algo=item["algo"],
                seats=tuple(seats),
                hyperparams=dict(item.get("hyperparams") or {}),
                reward_mode=item.get("reward_mode", "payoff"),
            )
        )
    kwargs: dict[str, Any] = {}
    for key in ("n_games", "history", "action_mode"):
        if key in data:
            kwargs[key] = data[key]
    return PopulationSpec(config=config, learners=tuple(learners), name=str(data.get("name", name)), **kwargs)


def load_population(path: str | Path) -> PopulationSpec:
    """
    Read a population file (YAML or JSON; see :func:`population_from_dict`).

    :param path: the file
    :return: the validated spec (named after the file unless it has a ``name``)
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"population file {str(path)!r} does not exist")
    import yaml  # JSON is YAML

    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ValueError(f"population file {str(path)!r} is not valid YAML: {exc}") from None
    try:
        return population_from_dict(data, name=path.stem)
    except ValueError as exc:
        raise ValueError(f"population file {str(path)!r}: {exc}") from None
