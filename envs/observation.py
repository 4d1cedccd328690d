"""Observation layout shared by the engine (``AuctionGame``) and the views.

Every seat observes ``N_FEATURES`` normalised numbers after each step (see ``docs/architecture.md``). The
engine keeps the raw values in a ``(n_games, n_bidders, N_FEATURES)`` buffer laid out like the observation and
multiplies it by :func:`feature_scale` to produce the float32 observation.
"""

from __future__ import annotations

import math

import numpy as np

from sb3_draco.envs.config import AuctionConfig

__all__ = [
    "FEATURES",
    "FEATURE_INDEX",
    "N_FEATURES",
    "feature_bounds",
    "feature_scale",
]

FEATURES: tuple[str, ...] = (
    "reserve",
    "private_value",
    "own_cost",
    "n_bidders",
    "active_bids",
    "occupied_bidders",
    "last_price",
    "last_duration",
    "last_payoff",
    "occupied",
    "time_left",
)
N_FEATURES: int = len(FEATURES)
FEATURE_INDEX: dict[str, int] = {name: i for i, name in enumerate(FEATURES)}


def feature_scale(config: AuctionConfig) -> np.ndarray:
    """Multipliers from the engine's raw feature values to the observation, shape ``(N_FEATURES,)``.

    Raw values: reserve (0 stored when unlimited), private value, carrying cost, 1, number of bids, number of
    occupied bidders, clearing price, duration, payoff since the previous decision, occupied flag, steps left.
    """
    reserve = 0.0 if math.isinf(config.initial_reserve) else 1.0 / config.initial_reserve
    period = config.game_length + 1 if config.rules == "original" else config.game_length
    return np.array(
        [
            reserve,
            1.0 / config.value_high,
            1.0 / config.max_price,
            1.0 / config.n_bidders,
            1.0 / config.n_bidders,
            1.0 / config.n_bidders,
            1.0 / config.max_price,
            1.0 / config.max_duration,
            1.0 / config.payoff_scale,
            1.0,
            1.0 / period,
        ],
        dtype=np.float64,
    )


def feature_bounds(config: AuctionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of every feature for the views' ``Box``: ``(low, high)``, float32 arrays of shape ``(N_FEATURES,)``.

    The reserve is unbounded above (it accumulates winnings; 0 when unlimited) and, under ``rules="original"``
    (bankruptcy detected one step late), below; ``last_payoff`` is unbounded. Constant features (own cost,
    1 / n_bidders, the private value in paper mode) get ``[0, max(1, value)]``.
    """
    inf = np.inf
    reserve_low = -inf if config.rules == "original" else 0.0
    scale = feature_scale(config)
    # Constant features get [0, max(1, value)] rather than low == high (valid, but gymnasium's checker warns).
    own_cost = max(1.0, float(np.float32(config.carrying_cost * scale[2])))
    low = np.array([reserve_low, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -inf, 0.0, 0.0], dtype=np.float32)
    high = np.array([inf, 1.0, own_cost, 1.0, 1.0, 1.0, 1.0, 1.0, inf, 1.0, 1.0], dtype=np.float32)
    return low, high
