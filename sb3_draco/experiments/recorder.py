"""A callback that turns the auction views' per-step infos into one row per game of the learning seat."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

#: Column order of the per-game rows (``games.csv``).
GAME_FIELDS = (
    "algo",
    "seed",
    "env",
    "timesteps",
    "game",
    "game_payoff",
    "extrinsic",
    "decisions",
    "bids",
    "wins",
    "backoffs",
    "bankruptcies",
    "mean_price",
)


class GameRecorder(BaseCallback):
    """
    Records one row per ended game (episode) of every env: cumulated payoff, extrinsic signal and what the
    seat did (decisions, bids, wins, backoffs, bankruptcies, mean submitted price).

    :param algo: label written into every row
    :param seed: seed written into every row
    """

    def __init__(self, algo: str, seed: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.algo = algo
        self.seed = seed
        self.rows: list[dict[str, Any]] = []
        self._acc: np.ndarray = np.zeros((0, 6))
        self._games: np.ndarray = np.zeros(0, dtype=np.int64)

    def _on_training_start(self) -> None:
        n = self.training_env.num_envs
        # decisions, bids, wins, backoffs, bankruptcies, price sum
        self._acc = np.zeros((n, 6))
        self._games = np.zeros(n, dtype=np.int64)

    def _on_step(self) -> bool:
        infos: list[dict[str, Any]] = self.locals["infos"]
        dones = self.locals["dones"]
        for i, info in enumerate(infos):
            acc = self._acc[i]
            acc[0] += 1
            price = info.get("price")
            if price is not None:
                acc[1] += 1
                acc[5] += price
            acc[2] += bool(info.get("won", False))
            acc[3] += bool(info.get("backed_off", False))
            acc[4] += bool(info.get("bankrupt", False))
            if dones[i] and "game_payoff" in info:
                self.rows.append(
                    {
                        "algo": self.algo,
                        "seed": self.seed,
                        "env": i,
                        "timesteps": self.num_timesteps,
                        "game": int(self._games[i]),
                        "game_payoff": float(info["game_payoff"]),
                        "extrinsic": float(info.get("extrinsic_reward", np.nan)),
                        "decisions": int(acc[0]),
                        "bids": int(acc[1]),
                        "wins": int(acc[2]),
                        "backoffs": int(acc[3]),
                        "bankruptcies": int(acc[4]),
                        "mean_price": float(acc[5] / acc[1]) if acc[1] else float("nan"),
                    }
                )
                self._games[i] += 1
                acc[:] = 0.0
        return True
