"""The fixed evaluation population and the measurement a trial is scored by.

A trial's learner plays seat 0 of the scenario's game; every other seat is played by a **fixed** opponent, the
same in training and evaluation and in every trial, so objective values of different trials compare (never a
moving self-play target). The default field (:data:`DEFAULT_OPPONENTS`, cycled over the opponent seats) is

* ``random`` x 2: uniform alpha, price and duration (a noisy, exploitable field);
* ``linear_shading:k=0.5`` and ``linear_shading:k=0.8``: fixed markups (paper FP: asks of 5.55 and 2.8; paper
  SP: bids of 5 and 8), which a learner can undercut or outbid;
* ``truthful``: the Bertrand/dominant bid (paper FP: asks the carrying cost, so it wins whenever it is free; paper
  SP: bids the maximum price). Against it, backing off while it is free is worth learning, which is what the
  backoff threshold acts on.

An opponent spec is a comma-separated list (one entry for every opponent seat, or one entry for all of them)
of ``name[:key=value[:key=value]]`` scripted bidders of ``sb3_draco.envs.SCRIPTED_BIDDERS`` and
``frozen:<model.zip>`` saved SB3/DRACO2 models (played deterministically), or a YAML file holding such a list.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.population.reference import SCRIPTED_FIELD

__all__ = [
    "DEFAULT_OPPONENTS",
    "EvalResult",
    "build_opponents",
    "evaluate",
    "load_frozen_model",
    "parse_opponents",
]

#: The default evaluation field, cycled over the opponent seats (5 seats in the paper's 6-bidder games); the
#: reports' reference row plays the same field on every seat.
DEFAULT_OPPONENTS: tuple[str, ...] = SCRIPTED_FIELD


def _parse_entry(entry: str, where: str) -> str:
    from sb3_draco.envs import SCRIPTED_BIDDERS

    entry = entry.strip()
    if not entry:
        raise ValueError(f"{where}: an entry is empty (two commas in a row?)")
    if entry.startswith("frozen:"):
        path = entry.split(":", 1)[1]
        if not Path(path).is_file():
            raise ValueError(f"{where}: frozen model {path!r} does not exist")
        return entry
    name, *args = entry.split(":")
    if name not in SCRIPTED_BIDDERS:
        raise ValueError(
            f"{where}: opponent {name!r} is unknown: must be one of {sorted(SCRIPTED_BIDDERS)} or frozen:<model.zip>"
        )
    for arg in args:
        if "=" not in arg or not arg.split("=", 1)[0]:
            raise ValueError(f"{where}: argument {arg!r} of opponent {name!r} is invalid: must be key=value")
    return entry


def parse_opponents(spec: str | Sequence[str] | None, config: AuctionConfig, seat: int = 0) -> list[str]:
    """
    The canonical list of opponent entries, one per opponent seat (in seat order).

    :param spec: ``None`` (:data:`DEFAULT_OPPONENTS` cycled), a comma-separated string, a list of entries, or
        the path of a YAML file holding a list of entries
    :param config: the game (gives the number of opponent seats)
    :param seat: the tuned seat
    :raises ValueError: unknown bidder names, missing frozen models, a wrong number of entries
    """
    n = config.n_bidders - 1
    if n < 1:
        raise ValueError(f"opponents: the game has n_bidders={config.n_bidders}: there is no opponent seat")
    where = "opponents"
    if spec is None:
        entries = [DEFAULT_OPPONENTS[i % len(DEFAULT_OPPONENTS)] for i in range(n)]
    else:
        if isinstance(spec, str) and spec.strip().endswith((".yaml", ".yml", ".json")):
            import yaml

            path = Path(spec.strip())
            where = f"opponents file {str(path)!r}"
            if not path.is_file():
                raise ValueError(f"{where} does not exist")
            try:
                data = yaml.safe_load(path.read_text(encoding="utf-8"))
            except yaml.YAMLError as exc:
                raise ValueError(f"{where} is not valid YAML: {exc}") from None
            if not isinstance(data, list) or not all(isinstance(x, str) for x in data):
                raise ValueError(f"{where}: expected a list of opponent entries (strings), got {data!r}")
            items: list[str] = data
        elif isinstance(spec, str):
            items = spec.split(",")
        else:
            items = list(spec)
        entries = [_parse_entry(str(e), where) for e in items]
        if len(entries) == 1:
            entries = entries * n
        if len(entries) != n:
            raise ValueError(
                f"{where}: {len(entries)} entries given: the game has {n} opponent seats (every seat but {seat}); "
                f"give {n} entries or one for all of them"
            )
    return entries


def _value(text: str) -> Any:
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def load_frozen_model(path: str | Path) -> Any:
    """
    Load a saved model of any learner of :data:`~sb3_draco.population.learners.ALGORITHMS` for inference.

    The zip does not name its algorithm class; the classes whose policy matches the saved policy class are
    tried in registry order (for a frozen opponent only ``predict`` matters, which the policy alone decides).

    :param path: the ``.zip`` written by ``model.save``
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    from sb3_draco.population.learners import ALGORITHMS

    path = Path(path)
    try:
        data, _, _ = load_from_zip_file(path, device="cpu", load_data=True)
    except Exception as exc:
        raise ValueError(f"frozen model {str(path)!r} cannot be read: {exc}") from None
    policy_class = (data or {}).get("policy_class")
    errors = []
    tried: set[type] = set()
    for name, entry in ALGORITHMS.items():
        if entry.cls in tried:
            continue
        aliases = tuple(getattr(entry.cls, "policy_aliases", {}).values())
        if isinstance(policy_class, type) and aliases and not issubclass(policy_class, aliases):
            continue
        tried.add(entry.cls)
        try:
            return entry.cls.load(path, device="cpu")
        except Exception as exc:
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
    raise ValueError(
        f"frozen model {str(path)!r} could not be loaded by any learner class: {'; '.join(errors)}"
    )


def build_opponents(entries: Sequence[str]) -> list[Any]:
    """
    Opponent objects of canonical entries (:func:`parse_opponents`); equal entries share one object, so the
    view batches their seats.

    :param entries: one entry per opponent seat
    """
    from sb3_draco.envs import PolicyOpponent, make_bidder

    cache: dict[str, Any] = {}
    out = []
    for entry in entries:
        if entry not in cache:
            if entry.startswith("frozen:"):
                cache[entry] = PolicyOpponent(load_frozen_model(entry.split(":", 1)[1]), deterministic=True)
            else:
                name, *args = entry.split(":")
                kwargs = {k: _value(v) for k, v in (a.split("=", 1) for a in args)}
                try:
                    cache[entry] = make_bidder(name, **kwargs)
                except TypeError as exc:
                    raise ValueError(f"opponent {entry!r}: {exc}") from None
        out.append(cache[entry])
    return out


@dataclasses.dataclass(frozen=True)
class EvalResult:
    """
    One evaluation of the tuned seat.

    :param payoff: mean cumulated payoff per game of the seat (``info["game_payoff"]`` at its episode ends;
        a bankruptcy ends the seat's game early)
    :param jain: mean Jain index of the payments over the ended games (``info["jain"]``)
    :param n_episodes: the seat's games that ended
    :param n_games: global games that ended (one per parallel game)
    :param steps: view steps played
    """

    payoff: float
    jain: float
    n_episodes: int
    n_games: int
    steps: int

    def value(self, metric: str) -> float:
        """``"payoff"`` or ``"jain"``."""
        return float(self.payoff if metric == "payoff" else self.jain)


def evaluate(
    model: Any, env: Any, seed: int, deterministic: bool = False, max_steps: int | None = None
) -> EvalResult:
    """
    Play the model on the evaluation view until every parallel game has ended once.

    The view is reseeded with ``seed`` and torch's generator is forked and seeded with it, so every evaluation
    sees the same opponents' draws and the same action noise, and training's random streams are untouched.

    :param model: an SB3 model (``predict``)
    :param env: an :class:`~sb3_draco.envs.AuctionVecEnv` on the tuned seat with the evaluation opponents
    :param seed: the evaluation seed
    :param deterministic: play the policy's mode (default: sample, i.e. what the learner plays)
    :param max_steps: safety cap on view steps (default: ``4 * game_length``)
    """
    import torch as th

    n = env.num_envs
    cap = max_steps if max_steps is not None else 4 * int(env.config.game_length) + 1
    payoffs: list[float] = []
    jains: list[float] = []
    finished = np.zeros(n, dtype=bool)
    steps = 0
    with th.random.fork_rng(devices=[]):
        th.manual_seed(int(seed))
        env.seed(int(seed))
        obs = env.reset()
        while not finished.all() and steps < cap:
            actions, _ = model.predict(obs, deterministic=deterministic)
            obs, _, _, infos = env.step(actions)
            steps += 1
            for i, info in enumerate(infos):
                if finished[i] or not info.get("game_over"):
                    continue
                payoffs.append(float(info["game_payoff"]))
                if "jain" in info:  # the global game ended (not only the seat's, by bankruptcy)
                    jains.append(float(info["jain"]))
                    finished[i] = True
    payoff = float(np.mean(payoffs)) if payoffs else math.nan
    jain = float(np.mean(jains)) if jains else math.nan
    return EvalResult(payoff=payoff, jain=jain, n_episodes=len(payoffs), n_games=len(jains), steps=steps)
