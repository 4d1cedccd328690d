"""The RL-side correction of fictitious self-play: advantages consistent with the actions psi played."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_draco.common.nan_guard import check_finite

__all__ = ["FSP_CORRECTIONS", "check_choice", "correct_advantages"]

#: How the RL update accounts for the actions psi played, see :func:`correct_advantages`.
FSP_CORRECTIONS = ("mask", "importance")


def check_choice(value: Any, allowed: Sequence[str], name: str) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {tuple(allowed)}, got {value!r}")
    return str(value)


def correct_advantages(
    advantages: np.ndarray,
    is_best_response: np.ndarray,
    correction: str = "mask",
    normalize: bool = False,
    rescale: bool = True,
    log_pi: np.ndarray | None = None,
    log_mu: np.ndarray | None = None,
) -> np.ndarray:
    """
    Make an actor-critic advantage array consistent with the actions psi played.

    * ``"mask"``: psi's rows get advantage 0 (no policy gradient); if ``normalize``, the best-response rows are
      normalised among themselves (mean 0, std 1) *before*, so the zeros survive; if ``rescale``, they are then
      multiplied by ``n_rows / n_best_response`` so that a minibatch mean over all rows is, in expectation, the
      mean over best-response rows (the actor's step size does not shrink with eta);
    * ``"importance"``: if ``normalize``, all rows are normalised, then every row is multiplied by the
      importance weight ``w = pi(a|s) / mu(a|s) = exp(log_pi - log_mu)`` (``w <= 1 / eta``). For algorithms
      without a probability ratio (A2C); PPO gets the same correction by storing ``log mu`` as old log-prob.

    The caller must then switch off the algorithm's own advantage normalisation (PPO's per-minibatch one
    would shift the masked zeros, and A2C's would add a biased baseline term to weighted advantages).

    :param advantages: any shape, e.g. ``(n_steps, n_envs)``
    :param is_best_response: bool, same shape
    :param correction: ``"mask"`` or ``"importance"``
    :param normalize: apply the algorithm's advantage normalisation here
    :param rescale: (mask) rescale best-response rows by ``n_rows / n_best_response``
    :param log_pi: (importance) ``log pi(a|s)`` at collection time, same shape
    :param log_mu: (importance) ``log mu(a|s)``, same shape
    :return: the corrected advantages (a new float32 array)
    """
    correction = check_choice(correction, FSP_CORRECTIONS, "correction")
    adv = np.asarray(advantages, dtype=np.float64)
    mask = np.asarray(is_best_response)
    if mask.dtype != np.bool_ or mask.shape != adv.shape:
        raise ValueError(
            f"is_best_response must be a bool array of the advantages' shape {adv.shape}, got dtype {mask.dtype} "
            f"shape {mask.shape}"
        )
    check_finite(adv, "advantages (before the FSP correction)")
    out = adv.copy()
    if correction == "mask":
        n_br = int(mask.sum())
        br = adv[mask]
        # Same rule as SB3: no normalisation of a single value (GH#325); std with Bessel's correction like torch.
        if normalize and n_br > 1:
            br = (br - br.mean()) / (br.std(ddof=1) + 1e-8)
        if rescale and n_br > 0:
            br = br * (adv.size / n_br)
        out[:] = 0.0
        out[mask] = br
    else:
        if log_pi is None or log_mu is None:
            raise ValueError("correction='importance' needs log_pi and log_mu")
        lp = np.asarray(log_pi, dtype=np.float64).reshape(adv.shape)
        lm = np.asarray(log_mu, dtype=np.float64).reshape(adv.shape)
        check_finite(lp, "log_pi (importance weights)")
        check_finite(lm, "log_mu (importance weights)")
        if normalize and adv.size > 1:
            out = (out - out.mean()) / (out.std(ddof=1) + 1e-8)
        out = out * np.exp(lp - lm)
    return out.astype(np.float32)
