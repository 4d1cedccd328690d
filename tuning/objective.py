"""A trial: train the sampled learner on seat 0 against the fixed field, evaluate it, report, prune.

The learner is built by :func:`sb3_draco.population.learners.build_learner` (so its defaults are those of the
populations) on an :class:`~sb3_draco.envs.AuctionVecEnv` of the scenario's game, seat 0, the other seats
played by the fixed evaluation opponents (:mod:`sb3_draco.tuning.evaluation`). The sampled backoff threshold
applies to seat 0 only. Every ``eval_every`` steps :class:`TrialEvalCallback` evaluates it on a separate view
(same opponents, fixed evaluation seed), reports the value and stops the run when the pruner says so.
Hyperparameters that make a learner fail (NaN/inf in training, combinations its constructor rejects) and NaN
objective values give pruned trials whose reason is in the user attribute ``pruned_reason``; any other error
is a bug and propagates (the trial is FAIL and the worker stops with the traceback).
"""

from __future__ import annotations

import dataclasses
import math
import os
import platform
import re
import socket
import sys
import threading
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_draco.tuning.evaluation import EvalResult, build_opponents, evaluate, parse_opponents
from sb3_draco.tuning.space import Converted, SearchSpace, convert_params

if TYPE_CHECKING:
    import optuna

__all__ = [
    "OBJECTIVES",
    "BadTrialError",
    "TrialEvalCallback",
    "TrialResult",
    "TuneObjective",
    "TuneSettings",
    "package_versions",
    "train_and_evaluate",
    "trial_seed",
]

#: Objective name -> the metrics it maximises, in order.
OBJECTIVES: dict[str, tuple[str, ...]] = {
    "payoff": ("payoff",),
    "fairness": ("jain",),
    "both": ("payoff", "jain"),
}

#: Words of the messages of the NaN/inf checks (nan_guard, the Cholesky distribution, torch's argument
#: validation, the views' action checks): a ValueError saying one of them is a diverged run, not a bug.
_DIVERGENCE = re.compile(r"\b(non-finite|nan|inf|infinite)\b|invalid values", re.IGNORECASE)


class BadTrialError(ValueError):
    """A trial's configuration does not work: its learner rejected the hyperparameters or training diverged."""


def _is_divergence(exc: BaseException) -> bool:
    from sb3_draco.common.nan_guard import NonFiniteError

    if isinstance(exc, (NonFiniteError, FloatingPointError)):
        return True
    return isinstance(exc, ValueError) and _DIVERGENCE.search(str(exc)) is not None


@dataclasses.dataclass(frozen=True)
class TuneSettings:
    """
    What every trial of a study does. Workers that join a study must agree on all of it (checked against the
    study's user attribute ``settings``).

    :param scenario: scenario name of :data:`~sb3_draco.population.scenarios.SCENARIOS` (gives the game)
    :param algo: learner name (canonical)
    :param steps: training steps per trial (summed over the ``n_games`` parallel games, as SB3 counts)
    :param n_games: parallel games of the training view
    :param eval_every: evaluate (and report) every this many steps
    :param eval_games: parallel games of the evaluation view (each evaluation plays every one to its end)
    :param objective: ``"payoff"``, ``"fairness"`` or ``"both"``
    :param opponents: canonical opponent entries, one per opponent seat
    :param history: history length of the view when the space has no ``nu``
    :param seed: study seed (trial seeds derive from it and the trial number)
    :param eval_seed: seed of every evaluation (fixed across trials)
    :param deterministic_eval: evaluate the policy's mode instead of its samples
    :param rules: ``"paper"`` or ``"original"``
    :param seat: the tuned seat
    """

    scenario: str
    algo: str
    steps: int
    n_games: int = 8
    eval_every: int = 0
    eval_games: int = 16
    objective: str = "payoff"
    opponents: tuple[str, ...] = ()
    history: int = 16
    seed: int = 0
    eval_seed: int = 1_000_003
    deterministic_eval: bool = False
    rules: str = "paper"
    seat: int = 0

    def __post_init__(self) -> None:
        from sb3_draco.population.learners import ALIASES, algorithm_entry
        from sb3_draco.population.scenarios import scenario_config

        for name, low in (("steps", 1), ("n_games", 1), ("eval_games", 1), ("history", 1), ("eval_every", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name}={value!r} is invalid: must be an integer >= {low}")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective={self.objective!r} is invalid: must be one of {sorted(OBJECTIVES)}")
        for name in ("seed", "eval_seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}={value!r} is invalid: must be an integer >= 0")
        algorithm_entry(self.algo)
        object.__setattr__(self, "algo", ALIASES.get(self.algo, self.algo))
        config = scenario_config(self.scenario, self.rules)
        if self.seat != 0:
            raise ValueError(f"seat={self.seat!r} is invalid: the tuned learner plays seat 0")
        if not self.opponents:
            object.__setattr__(self, "opponents", tuple(parse_opponents(None, config)))
        elif len(self.opponents) != config.n_bidders - 1:
            raise ValueError(
                f"opponents: {len(self.opponents)} entries given, the game has {config.n_bidders - 1} opponent seats"
            )
        if self.eval_every == 0:
            object.__setattr__(self, "eval_every", max(1, self.steps // 4))

    @property
    def metrics(self) -> tuple[str, ...]:
        """The maximised metrics."""
        return OBJECTIVES[self.objective]

    @property
    def eval_steps(self) -> list[int]:
        """The steps at which a trial reports (the last one is the end of training)."""
        points = list(range(self.eval_every, self.steps, self.eval_every))
        return [*points, self.steps]

    def config(self, threshold: float | None = None) -> Any:
        """The scenario's game, with the tuned seat's threshold set (the other seats keep theirs)."""
        from sb3_draco.population.scenarios import scenario_config

        config = scenario_config(self.scenario, self.rules)
        if threshold is None:
            return config
        thresholds = list(config.thresholds.tolist())
        thresholds[self.seat] = float(threshold)
        return config.replace(backoff_threshold=tuple(thresholds))

    def to_dict(self) -> dict[str, Any]:
        """Plain form (study user attribute)."""
        out = dataclasses.asdict(self)
        out["opponents"] = list(self.opponents)
        return out


def trial_seed(study_seed: int, number: int) -> int:
    """
    The seed of trial ``number`` (learner, training view and its opponents).

    :param study_seed: the study seed
    :param number: the trial number
    """
    state = np.random.SeedSequence([int(study_seed), int(number)]).generate_state(1, dtype=np.uint32)
    return int(state[0] % (2**31 - 1))


def package_versions() -> dict[str, str]:
    """Versions of Python and the packages a trial's result depends on."""
    import gymnasium
    import optuna
    import stable_baselines3
    import torch

    import sb3_draco

    return {
        "python": platform.python_version(),
        "sb3_draco": sb3_draco.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "optuna": optuna.__version__,
    }


#: Set when the user interrupted the ``tune`` command. A library may turn the ``KeyboardInterrupt`` into an error
#: it handles itself (SQLite reports an interrupted query as an error, which a storage may retry), so training
#: raises it again at its next step.
STOP_REQUESTED = threading.Event()


class TrialEvalCallback(BaseCallback):
    """
    Evaluate every ``eval_every`` steps, report to the trial and stop training when it should be pruned.

    Reports go to step ``k * eval_every`` (the planned step, so that trials with different rollout sizes are
    compared at the same steps). In multi-objective studies nothing is reported (Optuna cannot prune them);
    the evaluations are still recorded.

    :param eval_env: the evaluation view
    :param settings: the study settings
    :param trial: the trial (``None``: no reports)
    :param report: report to the trial (single-objective studies)
    """

    def __init__(
        self,
        eval_env: Any,
        settings: TuneSettings,
        trial: optuna.Trial | None = None,
        report: bool = True,
    ) -> None:
        super().__init__()
        self.eval_env = eval_env
        self.settings = settings
        self.trial = trial
        self.report = report and trial is not None
        self.evaluations: list[tuple[int, EvalResult]] = []
        self.pruned_at: int | None = None
        self._next = 0
        self._points = settings.eval_steps[:-1]  # the final evaluation is made after learn()

    def evaluate_now(self, step: int) -> EvalResult:
        """Evaluate, record and (single objective) report at ``step``."""
        result = evaluate(
            self.model, self.eval_env, self.settings.eval_seed, deterministic=self.settings.deterministic_eval
        )
        self.evaluations.append((step, result))
        if self.report and self.trial is not None:
            value = result.value(self.settings.metrics[0])
            if math.isfinite(value):
                self.trial.report(value, step)
        return result

    def _on_step(self) -> bool:
        if STOP_REQUESTED.is_set():
            raise KeyboardInterrupt
        while self._next < len(self._points) and self.num_timesteps >= self._points[self._next]:
            step = self._points[self._next]
            self._next += 1
            self.evaluate_now(step)
            if self.report and self.trial is not None and self.trial.should_prune():
                self.pruned_at = step
                return False
        return True


@dataclasses.dataclass(frozen=True)
class TrialResult:
    """
    What one training run gave.

    :param values: objective values, in the order of :attr:`TuneSettings.metrics`
    :param evaluations: ``(step, EvalResult)`` of every evaluation
    :param pruned_at: step at which the pruner stopped the run (``None``: ran to the end)
    :param converted: the learner's settings
    :param history: the view's history length used
    :param seed: the run's seed
    """

    values: tuple[float, ...]
    evaluations: list[tuple[int, EvalResult]]
    pruned_at: int | None
    converted: Converted
    history: int
    seed: int


def _make_env(
    settings: TuneSettings, config: Any, n_games: int, history: int, opponents: list[Any], seed: int
) -> Any:
    from sb3_draco.envs import AuctionVecEnv

    return AuctionVecEnv(
        config, n_games=n_games, seat=settings.seat, opponents=opponents, history=history, seed=seed
    )


def train_and_evaluate(
    settings: TuneSettings,
    sampled: Mapping[str, Any],
    seed: int,
    trial: optuna.Trial | None = None,
    report: bool = True,
) -> TrialResult:
    """
    Train the learner of ``sampled`` search values for ``settings.steps`` steps and evaluate it.

    Usable outside a study, e.g. to re-run the best configuration with other seeds or another threshold.

    :param settings: the study settings
    :param sampled: search name -> value (a :meth:`SearchSpace.sample` result)
    :param seed: seed of the learner and the training view
    :param trial: the trial to report to (``None``: standalone run)
    :param report: report intermediate values (single-objective studies)
    :raises BadTrialError: when the learner rejects the hyperparameters or a NaN/inf appears in training (other
        errors propagate unchanged)
    """
    from sb3_draco.population.learners import build_learner

    converted = convert_params(settings.algo, sampled, settings.n_games)
    history = converted.history if converted.history is not None else settings.history
    config = settings.config(converted.config.get("backoff_threshold"))
    opponents = build_opponents(settings.opponents)
    train_env = _make_env(settings, config, settings.n_games, history, opponents, seed)
    eval_env = _make_env(settings, config, settings.eval_games, history, opponents, settings.eval_seed)
    try:
        model = build_learner(settings.algo, train_env, converted.hyperparams, seed=seed)
    except (ValueError, TypeError, AssertionError) as exc:  # SB3 checks some arguments with assert
        raise BadTrialError(f"the learner rejected the hyperparameters: {type(exc).__name__}: {exc}") from exc
    callback = TrialEvalCallback(eval_env, settings, trial, report=report)
    try:
        model.learn(settings.steps, callback=callback)
        if callback.pruned_at is None:
            final = callback.evaluate_now(settings.steps)
        else:
            final = callback.evaluations[-1][1]
    except (ValueError, FloatingPointError) as exc:
        # Only NaN/inf make a trial "bad"; any other error is a bug and must not hide as a pruned trial.
        if _is_divergence(exc):
            raise BadTrialError(f"training diverged: {type(exc).__name__}: {exc}") from exc
        raise
    values = tuple(final.value(m) for m in settings.metrics)
    return TrialResult(values, callback.evaluations, callback.pruned_at, converted, history, seed)


def _record(value: Any) -> Any:
    """A JSON-serialisable form for user attributes (classes by name)."""
    if isinstance(value, Mapping):
        return {str(k): _record(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_record(v) for v in value]
    if isinstance(value, type):
        from sb3_draco.common.hyperparams import CLASS_KEYS

        for table in CLASS_KEYS.values():
            for name, cls in table.items():
                if cls is value:
                    return name
        return f"{value.__module__}.{value.__qualname__}"
    if isinstance(value, (np.integer, np.floating)):
        return value.item()
    return value


class TuneObjective:
    """
    The Optuna objective of a study: sample, train, evaluate, record.

    User attributes of every trial: ``seed``, ``command``, ``versions``, ``worker`` (host, pid, index),
    ``hyperparams`` / ``config`` / ``history`` (the converted settings, as the exported file writes them),
    ``fixed_params``, ``derived``, ``evaluations`` (``[step, payoff, jain, episodes]`` rows) and, for pruned
    trials, ``pruned_reason``.

    :param settings: the study settings
    :param space: the search space
    :param worker_index: recorded in the ``worker`` attribute
    :param command: recorded in the ``command`` attribute (default: this process's command line)
    """

    def __init__(
        self,
        settings: TuneSettings,
        space: SearchSpace,
        worker_index: int = 0,
        command: str | None = None,
    ) -> None:
        self.settings = settings
        self.space = space
        self.worker_index = worker_index
        self.command = command if command is not None else " ".join([sys.executable, *sys.argv])
        self.versions = package_versions()

    def __call__(self, trial: optuna.Trial) -> float | tuple[float, ...]:
        import optuna

        seed = trial.user_attrs.get("seed")  # a retried trial keeps the seed of the trial it retries
        if not isinstance(seed, int):
            seed = trial_seed(self.settings.seed, trial.number)
        trial.set_user_attr("seed", seed)
        trial.set_user_attr("command", self.command)
        trial.set_user_attr("versions", self.versions)
        trial.set_user_attr(
            "worker", {"host": socket.gethostname(), "pid": os.getpid(), "index": self.worker_index}
        )
        sampled = self.space.sample(trial)
        fixed = {p.name: p.value for p in self.space.params if p.kind == "fixed"}
        if fixed:
            trial.set_user_attr("fixed_params", _record(fixed))
        multi = len(self.settings.metrics) > 1
        try:
            result = train_and_evaluate(self.settings, sampled, seed, trial, report=not multi)
        except BadTrialError as exc:
            reason = str(exc)
            trial.set_user_attr("pruned_reason", reason[:2000])
            raise optuna.TrialPruned(reason) from exc
        self._record_result(trial, result)
        if result.pruned_at is not None:
            step, last = result.evaluations[-1]
            reason = (
                f"pruner {type(trial.study.pruner).__name__} at step {step}: "
                f"{self.settings.metrics[0]} = {last.value(self.settings.metrics[0]):.6g}"
            )
            trial.set_user_attr("pruned_reason", reason)
            raise optuna.TrialPruned(reason)
        bad = [m for m, v in zip(self.settings.metrics, result.values) if not math.isfinite(v)]
        if bad:
            final = result.evaluations[-1][1]
            reason = (
                f"objective {', '.join(bad)} is not finite ({dict(zip(self.settings.metrics, result.values))}; "
                f"{final.n_episodes} episodes and {final.n_games} games ended in the final evaluation)"
            )
            trial.set_user_attr("pruned_reason", reason)
            raise optuna.TrialPruned(reason)
        return result.values if multi else result.values[0]

    @staticmethod
    def _record_result(trial: optuna.Trial, result: TrialResult) -> None:
        conv = result.converted
        trial.set_user_attr("hyperparams", _record(conv.hyperparams))
        trial.set_user_attr("config", _record(conv.config))
        trial.set_user_attr("history", result.history)
        if conv.derived:
            trial.set_user_attr("derived", _record(conv.derived))
        trial.set_user_attr(
            "evaluations",
            [
                [step, _finite_or_none(r.payoff), _finite_or_none(r.jain), r.n_episodes]
                for step, r in result.evaluations
            ],
        )


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None
