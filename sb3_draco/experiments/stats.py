"""Statistics over seeds: interquartile mean and percentile-bootstrap confidence intervals (rliable-style)."""

from __future__ import annotations

import numpy as np


def iqm(x: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% of the values (all values when fewer than 4)."""
    v = np.sort(np.asarray(x, dtype=np.float64).ravel())
    if v.size == 0:
        raise ValueError("iqm: x is empty: need at least one value")
    if v.size < 4:
        return float(v.mean())
    lo, hi = int(np.floor(0.25 * v.size)), int(np.ceil(0.75 * v.size))
    return float(v[lo:hi].mean())


def bootstrap_ci(
    x: np.ndarray, stat: str = "mean", level: float = 0.95, n_boot: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """
    Percentile-bootstrap confidence interval of ``stat`` ("mean" or "iqm") over the values ``x`` (one per seed).

    :return: ``(low, high)``; both equal the single value when ``x`` has one element
    """
    v = np.asarray(x, dtype=np.float64).ravel()
    if v.size == 0:
        raise ValueError("bootstrap_ci: x is empty: need at least one value")
    if not 0.0 < level < 1.0:
        raise ValueError(f"bootstrap_ci: level={level} is invalid: must be in (0, 1)")
    if stat not in ("mean", "iqm"):
        raise ValueError(f"bootstrap_ci: stat={stat!r} is invalid: allowed are 'mean', 'iqm'")
    if v.size == 1:
        return float(v[0]), float(v[0])
    rng = np.random.default_rng(seed)
    samples = v[rng.integers(0, v.size, size=(n_boot, v.size))]
    if stat == "mean" or v.size < 4:
        stats = samples.mean(axis=1)
    else:  # the iqm of every resample at once: sort each row, average its middle slice
        lo, hi = int(np.floor(0.25 * v.size)), int(np.ceil(0.75 * v.size))
        stats = np.sort(samples, axis=1)[:, lo:hi].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    return float(np.quantile(stats, alpha)), float(np.quantile(stats, 1.0 - alpha))
