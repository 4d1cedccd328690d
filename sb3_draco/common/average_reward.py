"""Average-reward (differential) return estimation for continuing tasks.

The DRACO2 paper's critic (Alg. 2) uses no discount. It uses the differential TD error of Sutton & Barto
(2018, section 10.3):

.. math::

    \\delta_t = r_t - \\bar r + V(S_{t+1}) - V(S_t),

where :math:`\\bar r` is an exponential moving average (EMA) of past rewards with rate :math:`\\lambda`
(the paper's :math:`\\bar u`). This module holds that estimator. It also holds the GAE-style
:math:`\\lambda`-return over differential TD errors that the algorithms use when ``gae_lambda > 0``
(``gae_lambda = 0`` is the paper's one-step TD error).

Nothing here depends on a particular algorithm. Arrays are *time-major*, ``(n_steps, n_envs)``, like SB3's
rollout buffers.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["AverageRewardEstimator", "differential_gae", "differential_td_errors"]


def _check_rate(rate: float) -> float:
    if isinstance(rate, bool) or not isinstance(rate, (int, float, np.floating, np.integer)):
        raise TypeError(
            f"avg_reward_rate must be a float in (0, 1], got {rate!r} of type {type(rate).__name__}"
        )
    rate = float(rate)
    if not (0.0 < rate <= 1.0) or not np.isfinite(rate):
        raise ValueError(f"avg_reward_rate must be in (0, 1], got {rate}")
    return rate


class AverageRewardEstimator:
    """
    Exponential moving average :math:`\\bar r` of the reward per step.

    Each call to :meth:`update` processes one rollout, step by step in time order. The estimate *before* step
    ``t`` is the baseline of that step, and then
    :math:`\\bar r \\leftarrow \\bar r + \\text{rate}\\,(\\text{mean}_e\\, r_{t,e} - \\bar r)`.
    So the time constant is ``1 / rate`` *steps*, whatever the number of parallel envs (their rewards at one
    step are averaged first). The first reward ever seen initialises the estimate (instead of 0). This removes
    the start-up bias of a zero-initialised EMA when rewards are in money units.

    The state (``value``, ``initialized``, ``n_steps``) round-trips through :meth:`state_dict` /
    :meth:`load_state_dict` and through pickling, so algorithms can save it either way.

    :param rate: EMA rate in (0, 1] (the paper's :math:`\\lambda`; 1 means "the last step's mean reward")
    :param initial_value: optional initial estimate. If ``None``, the first observed reward is used.
    """

    def __init__(self, rate: float = 0.01, initial_value: float | None = None) -> None:
        self.rate = _check_rate(rate)
        if initial_value is not None and not np.isfinite(initial_value):
            raise ValueError(f"initial_value must be finite or None, got {initial_value}")
        self.value = 0.0 if initial_value is None else float(initial_value)
        self.initialized = initial_value is not None
        self.n_steps = 0

    def update(self, rewards: np.ndarray) -> np.ndarray:
        """
        Advance the EMA over one rollout. Return the baseline of every step.

        :param rewards: ``(n_steps,)`` or ``(n_steps, n_envs)`` rewards in time order
        :return: ``(n_steps,)`` float64 baseline :math:`\\bar r` in force *before* each step
        """
        rewards = np.asarray(rewards, dtype=np.float64)
        if rewards.ndim == 1:
            rewards = rewards[:, None]
        if rewards.ndim != 2:
            raise ValueError(f"rewards must be (n_steps,) or (n_steps, n_envs), got shape {rewards.shape}")
        if not np.isfinite(rewards).all():
            bad = np.argwhere(~np.isfinite(rewards))[0]
            raise ValueError(
                f"AverageRewardEstimator.update: reward at step {bad[0]}, env {bad[-1]} is "
                f"{rewards[tuple(bad)]} (rewards must be finite)"
            )
        step_means = rewards.mean(axis=1)
        baselines = np.empty(len(step_means), dtype=np.float64)
        value, rate = self.value, self.rate
        if not self.initialized and len(step_means) > 0:
            value = float(step_means[0])
            self.initialized = True
        # A Python loop over n_steps scalars costs a few microseconds per step. That is far below one
        # network forward pass, and it keeps the recursion obviously correct.
        for t, m in enumerate(step_means):
            baselines[t] = value
            value += rate * (m - value)
        self.value = float(value)
        self.n_steps += len(step_means)
        return baselines

    def state_dict(self) -> dict[str, Any]:
        """
        :return: the estimator state (plain Python scalars, safe for ``torch.load(weights_only=True)``)
        """
        return {
            "value": self.value,
            "initialized": self.initialized,
            "n_steps": self.n_steps,
            "rate": self.rate,
        }

    def load_state_dict(self, state: dict[str, Any], strict: bool = True) -> None:
        """
        Restore a state produced by :meth:`state_dict`.

        :param state: the state
        :param strict: if True, the keys must match exactly
        """
        expected = {"value", "initialized", "n_steps", "rate"}
        if strict and set(state) != expected:
            raise KeyError(
                f"AverageRewardEstimator state keys {sorted(state)} != expected {sorted(expected)}"
            )
        self.value = float(state.get("value", self.value))
        self.initialized = bool(state.get("initialized", self.initialized))
        self.n_steps = int(state.get("n_steps", self.n_steps))
        self.rate = _check_rate(state.get("rate", self.rate))

    def __repr__(self) -> str:
        return f"AverageRewardEstimator(rate={self.rate}, value={self.value:.6g}, initialized={self.initialized})"


def differential_td_errors(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    avg_reward: np.ndarray | float,
    next_non_terminal: np.ndarray | None = None,
) -> np.ndarray:
    """
    Differential (average-reward) TD errors :math:`\\delta = r - \\bar r + V(S') - V(S)`.

    :param rewards: ``(n_steps, n_envs)`` rewards
    :param values: ``(n_steps, n_envs)`` :math:`V(S_t)`
    :param next_values: ``(n_steps, n_envs)`` :math:`V(S_{t+1})` of the *true* successor state (the terminal
        observation when a game was truncated)
    :param avg_reward: scalar, ``(n_steps,)`` or ``(n_steps, n_envs)`` baseline :math:`\\bar r`
    :param next_non_terminal: optional ``(n_steps, n_envs)`` mask, 0 where :math:`S_{t+1}` is a true terminal
        state (then :math:`V(S_{t+1}) = 0`). Truncations are *not* terminal.
    :return: ``(n_steps, n_envs)`` TD errors
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    avg = np.asarray(avg_reward, dtype=np.float64)
    if avg.ndim == 1 and rewards.ndim == 2:
        avg = avg[:, None]
    nv = np.asarray(next_values, dtype=np.float64)
    if next_non_terminal is not None:
        nv = nv * np.asarray(next_non_terminal, dtype=np.float64)
    return rewards - avg + nv - np.asarray(values, dtype=np.float64)


def differential_gae(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    avg_reward: np.ndarray | float,
    gae_lambda: float,
    episode_ends: np.ndarray,
    next_non_terminal: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """
    GAE(:math:`\\lambda`) over differential TD errors (undiscounted, :math:`\\gamma = 1`).

    :math:`A_t = \\delta_t + \\lambda (1 - \\text{end}_t) A_{t+1}`. The trace stops at the end of an episode
    (``episode_ends[t]``: the next stored step belongs to a new episode). The bootstrap *through* a truncated
    game still happens, inside :math:`\\delta_t`, through ``next_values``. The last step of the rollout
    bootstraps with :math:`A_{T} = 0`. ``gae_lambda = 0`` gives the paper's one-step TD error. ``gae_lambda =
    1`` gives the differential Monte-Carlo return up to the end of the rollout.

    :param rewards: ``(n_steps, n_envs)``
    :param values: ``(n_steps, n_envs)`` :math:`V(S_t)`
    :param next_values: ``(n_steps, n_envs)`` :math:`V(S_{t+1})` (true successor)
    :param avg_reward: scalar, ``(n_steps,)`` or ``(n_steps, n_envs)`` baseline
    :param gae_lambda: trace parameter in [0, 1]
    :param episode_ends: ``(n_steps, n_envs)`` bool, True where step ``t`` ended an episode
        (terminated or truncated)
    :param next_non_terminal: optional ``(n_steps, n_envs)``, 0 where :math:`S_{t+1}` is a true terminal state
    :return: ``(advantages, returns)``, both ``(n_steps, n_envs)`` float32. ``returns = advantages + values``
        is the critic's regression target.
    """
    if not (0.0 <= gae_lambda <= 1.0):
        raise ValueError(f"gae_lambda must be in [0, 1], got {gae_lambda}")
    values = np.asarray(values, dtype=np.float64)
    deltas = differential_td_errors(rewards, values, next_values, avg_reward, next_non_terminal)
    if deltas.ndim == 1:
        deltas = deltas[:, None]
        values = values[:, None]
    ends = np.asarray(episode_ends, dtype=np.float64).reshape(deltas.shape)
    advantages = np.zeros_like(deltas)
    last = np.zeros(deltas.shape[1], dtype=np.float64)
    for t in reversed(range(deltas.shape[0])):
        last = deltas[t] + gae_lambda * (1.0 - ends[t]) * last
        advantages[t] = last
    returns = advantages + values.reshape(advantages.shape)
    shape = np.shape(rewards)
    return advantages.astype(np.float32).reshape(shape), returns.astype(np.float32).reshape(shape)
