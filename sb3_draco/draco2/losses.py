"""Scales and losses of DRACO2's update: the payoff unit and the opt-in clipped surrogate."""

from __future__ import annotations

import math

import numpy as np
import torch as th

__all__ = ["RunningScale", "clipped_surrogate_loss"]

#: Bound on the log probability ratio of the clipped surrogate (``clip_range``): exp(20) is finite in float32.
_MAX_LOG_RATIO = 20.0


class RunningScale:
    """
    Cumulative root mean square of a stream of numbers: a unit for money-valued payoffs.

    The RMS is used, not the std, because it is defined from the first sample on (a sparse signal may have
    been seen only once) and it does not vanish when the payoff is constant. Below ``floor`` the scale is 1.

    :param floor: smallest scale used
    """

    def __init__(self, floor: float = 1e-8) -> None:
        self.floor = floor
        self.mean_square = 0.0
        self.count = 0

    def update(self, values: np.ndarray) -> None:
        """
        :param values: finite values, any shape
        """
        flat = np.asarray(values, dtype=np.float64).reshape(-1)
        if flat.size == 0:
            return
        total = self.count + flat.size
        self.mean_square += (float(np.mean(flat**2)) - self.mean_square) * flat.size / total
        self.count = total

    @property
    def scale(self) -> float:
        """The current scale (1 before any data or when the RMS is below ``floor``)."""
        rms = math.sqrt(self.mean_square)
        return rms if rms > self.floor else 1.0


def clipped_surrogate_loss(
    log_prob: th.Tensor, old_log_prob: th.Tensor, advantages: th.Tensor, clip_range: float
) -> tuple[th.Tensor, th.Tensor]:
    """
    PPO's clipped surrogate ``-mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A))``, ``rho = pi / pi_old``.

    A row whose ratio left the trust region in the direction its advantage favours gets no gradient.

    :param log_prob: ``log pi(a|s)`` under the current policy (with gradient)
    :param old_log_prob: ``log pi_old(a|s)``
    :param advantages: the advantages
    :param clip_range: ``eps`` in (0, 1]
    :return: the loss and the log ratio (clamped to +-20)
    """
    # Clamped so that exp never overflows: rows where psi played have zero advantage (mask correction) but can
    # lie far out in zeta's tails, and inf * 0 would be NaN. A clamped row is far outside the trust region.
    log_ratio = th.clamp(log_prob - old_log_prob, -_MAX_LOG_RATIO, _MAX_LOG_RATIO)
    ratio = th.exp(log_ratio)
    clipped = th.clamp(ratio, 1.0 - clip_range, 1.0 + clip_range)
    return -th.min(ratio * advantages, clipped * advantages).mean(), log_ratio
