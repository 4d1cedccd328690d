"""The learners a population seat can be owned by, and how they are built on their seats' VecEnv.

Stock algorithms get defaults suited to the auction (short rollouts for on-policy methods, which see
``n_games x seats`` transitions per step; a short warm-up for off-policy ones). Every default can be
overridden by the learner's ``hyperparams``.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
from collections.abc import Mapping
from typing import Any

from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

__all__ = ["ALGORITHMS", "AlgorithmEntry", "algorithm_entry", "build_learner", "check_hyperparams"]


@dataclasses.dataclass(frozen=True)
class AlgorithmEntry:
    """
    How to build one learner type.

    :param cls: the SB3 algorithm class
    :param policy: the policy name passed to it
    :param defaults: constructor defaults used by populations (overridden by the learner's hyperparams)
    """

    cls: type[BaseAlgorithm]
    policy: str
    defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def on_policy(self) -> bool:
        """True for rollout-based algorithms (no replay buffer)."""
        return (
            not hasattr(self.cls, "train_freq")
            and "buffer_size" not in inspect.signature(self.cls).parameters
        )


def _registry() -> dict[str, AlgorithmEntry]:
    from sb3_contrib import TQC, RecurrentPPO

    from sb3_draco.draco2 import DRACO2

    off_policy = {"learning_starts": 500, "batch_size": 256, "buffer_size": 200_000}
    return {
        "draco2-sht": AlgorithmEntry(DRACO2, "DracoPolicy", {"variant": "sht"}),
        "draco2-cur": AlgorithmEntry(DRACO2, "DracoPolicy", {"variant": "cur"}),
        "draco2-dra": AlgorithmEntry(DRACO2, "DracoPolicy", {"variant": "dra"}),
        "ppo": AlgorithmEntry(PPO, "MlpPolicy", {"n_steps": 128, "batch_size": 256}),
        "a2c": AlgorithmEntry(A2C, "MlpPolicy", {}),
        "recurrentppo": AlgorithmEntry(RecurrentPPO, "MlpLstmPolicy", {"n_steps": 128, "batch_size": 256}),
        "sac": AlgorithmEntry(SAC, "MlpPolicy", dict(off_policy)),
        "td3": AlgorithmEntry(TD3, "MlpPolicy", dict(off_policy)),
        "ddpg": AlgorithmEntry(DDPG, "MlpPolicy", dict(off_policy)),
        "tqc": AlgorithmEntry(TQC, "MlpPolicy", dict(off_policy)),
    }


class _Registry(Mapping[str, AlgorithmEntry]):
    """Lazy mapping: DRACO2 and sb3-contrib are imported on first use."""

    _data: dict[str, AlgorithmEntry] | None = None

    def _get(self) -> dict[str, AlgorithmEntry]:
        if self._data is None:
            self._data = _registry()
        return self._data

    def __getitem__(self, key: str) -> AlgorithmEntry:
        return self._get()[key]

    def __iter__(self) -> Any:
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())


#: Learner name -> :class:`AlgorithmEntry`: ``draco2-sht``, ``draco2-cur``, ``draco2-dra``, ``ppo``, ``a2c``,
#: ``recurrentppo``, ``sac``, ``td3``, ``ddpg``, ``tqc``.
ALGORITHMS: Mapping[str, AlgorithmEntry] = _Registry()

#: Short names accepted on the command line.
ALIASES: dict[str, str] = {
    "draco2": "draco2-dra",
    "dra": "draco2-dra",
    "cur": "draco2-cur",
    "sht": "draco2-sht",
}


def algorithm_entry(name: str) -> AlgorithmEntry:
    """
    The entry of a learner name (aliases: ``draco2`` = ``draco2-dra``, ``dra``, ``cur``, ``sht``).

    :param name: learner name
    """
    key = ALIASES.get(name, name)
    if key not in ALGORITHMS:
        raise ValueError(
            f"algorithm {name!r} is unknown: must be one of {', '.join(ALGORITHMS)} "
            f"(aliases {', '.join(ALIASES)}), 'scripted:<bidder>' or 'frozen:<model.zip>'"
        )
    return ALGORITHMS[key]


def check_hyperparams(name: str, hyperparams: Mapping[str, Any]) -> None:
    """
    Reject hyperparameter names the algorithm's constructor does not take.

    :param name: learner name
    :param hyperparams: constructor arguments
    """
    entry = algorithm_entry(name)
    params = inspect.signature(entry.cls.__init__).parameters
    allowed = sorted(p for p in params if p not in ("self", "policy", "env") and not p.startswith("_"))
    unknown = sorted(set(hyperparams) - set(allowed))
    if unknown:
        raise ValueError(
            f"hyperparameter(s) {unknown} are unknown for {name!r} ({entry.cls.__name__}); allowed: {', '.join(allowed)}"
        )


def build_learner(
    name: str,
    env: VecEnv,
    hyperparams: Mapping[str, Any] | None = None,
    seed: int | None = None,
    tensorboard_log: str | None = None,
) -> BaseAlgorithm:
    """
    Build a learner on its seats' VecEnv.

    :param name: learner name (see :data:`ALGORITHMS`)
    :param env: the VecEnv of its seats
    :param hyperparams: constructor arguments on top of the population defaults
    :param seed: seed of the learner
    :param tensorboard_log: TensorBoard folder (None: none)
    :return: the SB3 model
    """
    entry = algorithm_entry(name)
    # SB3 writes into policy_kwargs: a deep copy keeps the spec (and reruns of it) untouched.
    hyperparams = copy.deepcopy(dict(hyperparams or {}))
    check_hyperparams(name, hyperparams)
    kwargs = {**copy.deepcopy(dict(entry.defaults)), **hyperparams}
    return entry.cls(entry.policy, env, seed=seed, tensorboard_log=tensorboard_log, verbose=0, **kwargs)
