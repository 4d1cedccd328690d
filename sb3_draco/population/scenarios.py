"""Named populations: the paper's experiments and the comparison populations.

Names are ``<game>-<population>-<signal>``:

* game ``fp`` (the paper's first-price reverse auction) or ``sp`` (second-price forward);
* population ``hetero`` (two SHT, two CUR, two DRA), ``all-dra``, ``all-cur`` or ``all-sht``;
* signal ``payoff`` (own cumulated payoff at game end) or ``fairness`` (Jain index of payments).

Every seat has its own independent learner (no parameter sharing), as in the paper. The comparison protocol
of ``sb3-draco compare`` uses :func:`homogeneous_population` and :func:`mixed_population` on the same game.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.population.spec import LearnerSpec, PopulationSpec

__all__ = [
    "GAMES",
    "POPULATIONS",
    "SCENARIOS",
    "SIGNALS",
    "get_scenario",
    "homogeneous_population",
    "mixed_population",
    "scenario_config",
]

GAMES: dict[str, Any] = {"fp": AuctionConfig.paper_fp, "sp": AuctionConfig.paper_sp}
SIGNALS: tuple[str, ...] = ("payoff", "fairness")
#: Learner of every seat, in seat order.
POPULATIONS: dict[str, tuple[str, ...]] = {
    "hetero": ("draco2-sht",) * 2 + ("draco2-cur",) * 2 + ("draco2-dra",) * 2,
    "all-dra": ("draco2-dra",) * 6,
    "all-cur": ("draco2-cur",) * 6,
    "all-sht": ("draco2-sht",) * 6,
}
SCENARIOS: tuple[str, ...] = tuple(f"{g}-{p}-{s}" for g in GAMES for p in POPULATIONS for s in SIGNALS)

DEFAULT_N_GAMES = 16
DEFAULT_HISTORY = 16


def _split(name: str) -> tuple[str, str, str]:
    if not isinstance(name, str) or name not in SCENARIOS:
        raise ValueError(
            f"scenario {name!r} is unknown: must be one of {', '.join(SCENARIOS)} (or a population YAML file)"
        )
    game, rest = name.split("-", 1)
    population, signal = rest.rsplit("-", 1)
    return game, population, signal


def scenario_config(name: str, rules: str = "paper") -> AuctionConfig:
    """
    The game of a scenario.

    :param name: scenario name
    :param rules: ``"paper"`` or ``"original"`` (the original code's mechanics, see ``docs/rules.md``)
    :return: the configuration
    """
    game, _, signal = _split(name)
    if rules == "paper":
        return GAMES[game](extrinsic_signal=signal)
    if rules == "original":
        preset = AuctionConfig.original_fp if game == "fp" else AuctionConfig.original_sp
        return preset(extrinsic_signal=signal)
    raise ValueError(f"rules={rules!r} is invalid: must be 'paper' or 'original'")


def _one_per_seat(algos: Sequence[str]) -> tuple[LearnerSpec, ...]:
    counts: dict[str, int] = {}
    out = []
    for seat, algo in enumerate(algos):
        short = algo.split("-", 1)[1] if algo.startswith("draco2-") else algo.replace(":", "_")
        k = counts.get(short, 0)
        counts[short] = k + 1
        out.append(LearnerSpec(name=f"{short}{k}", algo=algo, seats=(seat,)))
    return tuple(out)


def get_scenario(
    name: str,
    n_games: int = DEFAULT_N_GAMES,
    history: int | None = DEFAULT_HISTORY,
    rules: str = "paper",
) -> PopulationSpec:
    """
    The population of a named scenario.

    :param name: e.g. ``"fp-hetero-payoff"`` (see :data:`SCENARIOS`)
    :param n_games: parallel games
    :param history: ``nu`` past decisions in every observation
    :param rules: ``"paper"`` or ``"original"``
    :return: the validated spec
    """
    _, population, _ = _split(name)
    config = scenario_config(name, rules)
    label = name if rules == "paper" else f"{name}-original"
    return PopulationSpec(
        config=config,
        learners=_one_per_seat(POPULATIONS[population]),
        n_games=n_games,
        history=history,
        name=label,
    )


def homogeneous_population(base: PopulationSpec, algo: str) -> PopulationSpec:
    """
    Every seat of ``base``'s game played by its own ``algo`` learner (the comparison protocol).

    :param base: gives the game, ``n_games``, ``history`` and ``action_mode``
    :param algo: learner name
    """
    n = base.config.n_bidders
    return base.replace(learners=_one_per_seat([algo] * n), name=f"{base.name}:all-{algo}")


def mixed_population(base: PopulationSpec, algos: Sequence[str]) -> PopulationSpec:
    """
    The algorithms side by side in one game: seats dealt round-robin, one learner per seat.

    :param base: gives the game, ``n_games``, ``history`` and ``action_mode``
    :param algos: learner names (at most ``n_bidders``)
    """
    n = base.config.n_bidders
    if not algos or len(algos) > n:
        raise ValueError(
            f"mixed_population: {len(algos)} algorithms given: must be between 1 and n_bidders={n}"
        )
    seats = [algos[s % len(algos)] for s in range(n)]
    return base.replace(learners=_one_per_seat(seats), name=f"{base.name}:mixed")
