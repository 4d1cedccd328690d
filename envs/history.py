"""Rolling window over the last ``nu`` decisions of many rows (games x seats), vectorised over rows.

Every view keeps one :class:`HistoryBuffer` whose rows are the (game, seat) pairs it tracks. A row is pushed
only at the seat's *decisions* (steps where the seat is free), so a window spans ``nu`` decisions, not ``nu``
time steps, exactly like the paper's state ``S_m^t`` made of the ``nu`` most recent RL records.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

__all__ = ["HistoryBuffer", "history_space", "validate_history"]


def validate_history(history: int | None) -> int | None:
    """
    Check the ``history`` argument of a view.

    :param history: ``None`` (no history: the observation is the current feature vector) or the window length
        ``nu >= 1``
    :return: the validated value
    """
    if history is None:
        return None
    if isinstance(history, bool) or not isinstance(history, (int, np.integer)):
        raise TypeError(
            f"history must be None or an int >= 1, got {history!r} of type {type(history).__name__}"
        )
    if history < 1:
        raise ValueError(f"history must be None or an int >= 1, got {history}")
    return int(history)


def history_space(feature_space: spaces.Box, nu: int) -> spaces.Box:
    """
    Observation space of a ``(nu, n_features)`` window built from a per-decision feature space.

    The bounds are widened to include 0 because windows are zero-padded at the start of an episode.

    :param feature_space: the ``(n_features,)`` Box of one decision
    :param nu: window length
    :return: the ``(nu, n_features)`` Box
    """
    low = np.minimum(np.asarray(feature_space.low, dtype=np.float32), 0.0)
    high = np.maximum(np.asarray(feature_space.high, dtype=np.float32), 0.0)
    return spaces.Box(
        low=np.tile(low, (nu, 1)),
        high=np.tile(high, (nu, 1)),
        dtype=np.float32,
    )


class HistoryBuffer:
    """
    ``(n_rows, nu, n_features)`` float32 windows; the newest decision is the last row of each window.

    :param n_rows: number of independent windows (e.g. ``n_games * n_bidders``)
    :param nu: window length (number of decisions kept)
    :param n_features: length of one feature vector
    """

    def __init__(self, n_rows: int, nu: int, n_features: int) -> None:
        if n_rows < 1 or nu < 1 or n_features < 1:
            raise ValueError(
                f"HistoryBuffer needs n_rows, nu, n_features >= 1, got {n_rows}, {nu}, {n_features}"
            )
        self.n_rows = n_rows
        self.nu = nu
        self.n_features = n_features
        self._buf = np.zeros((n_rows, nu, n_features), dtype=np.float32)

    @property
    def windows(self) -> np.ndarray:
        """Read-only view of all windows, ``(n_rows, nu, n_features)``."""
        view = self._buf.view()
        view.flags.writeable = False
        return view

    def get(self, rows: np.ndarray | slice | None = None) -> np.ndarray:
        """
        Copy of the windows of some rows.

        :param rows: row indices, boolean mask or slice (all rows when ``None``)
        :return: ``(k, nu, n_features)`` float32 copy
        """
        if rows is None:
            return self._buf.copy()
        return self._buf[rows].copy()

    def push(self, features: np.ndarray, mask: np.ndarray | None = None) -> None:
        """
        Append one decision to the windows of the selected rows (the oldest one drops out).

        :param features: ``(n_rows, n_features)`` feature vectors (only the selected rows are read)
        :param mask: boolean ``(n_rows,)`` selecting the rows that decide; all rows when ``None``
        """
        features = np.asarray(features)
        if features.shape != (self.n_rows, self.n_features):
            raise ValueError(
                f"features must have shape {(self.n_rows, self.n_features)}, got {features.shape}"
            )
        if mask is None:
            self._buf[:, :-1] = self._buf[:, 1:]
            self._buf[:, -1] = features
            return
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.n_rows,):
            raise ValueError(f"mask must have shape {(self.n_rows,)}, got {mask.shape}")
        k = np.count_nonzero(mask)  # with axis=None a direct C call, cheaper than any()/all() on small masks
        if k == 0:
            return
        if k == self.n_rows:
            self.push(features)
            return
        # Fancy indexing copies, so the shifted block is materialised before it is written back.
        self._buf[mask, :-1] = self._buf[mask, 1:]
        self._buf[mask, -1] = features[mask]

    def reset(self, mask: np.ndarray | None = None) -> None:
        """
        Clear (zero) the windows of the selected rows.

        :param mask: boolean ``(n_rows,)`` selecting the rows to clear; all rows when ``None``
        """
        if mask is None:
            self._buf.fill(0.0)
            return
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.n_rows,):
            raise ValueError(f"mask must have shape {(self.n_rows,)}, got {mask.shape}")
        self._buf[mask] = 0.0
