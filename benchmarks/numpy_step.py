"""The paper rules' step (``docs/rules.md`` §1-2) as the straightforward vectorised numpy formulation.

The reference of ``benchmarks/env_step.py``: one numpy operation per rule over ``(n_games, n_bidders)`` arrays,
no masks (every game advances), no tricks. Its random draws are the engine's (one tie-break key per seat of every
game on steps with a tie, the private values of the next decision after the step), so from the same seed it
gives the engine's numbers, which the benchmark checks before it times the two.
"""

from __future__ import annotations

import numpy as np

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.mechanisms import critical_payment, resolve_scoring
from sb3_draco.envs.metrics import jain_index
from sb3_draco.envs.observation import N_FEATURES, feature_scale


class NumpyStep:
    """``AuctionGame(config, n_games, seed)`` for ``rules="paper"`` with built-in scoring, in plain numpy.

    :param config: the game configuration
    :param n_games: number of games
    :param seed: seed of the generator (tie-break keys, private values)
    """

    def __init__(self, config: AuctionConfig, n_games: int, seed: int = 0) -> None:
        cfg = self.cfg = config
        B, n = self.shape = (n_games, config.n_bidders)
        self.rng = np.random.default_rng(seed)
        self.rule = resolve_scoring(cfg.scoring, cfg.forward, cfg.mode, cfg.duration_rule)
        self.scale = feature_scale(cfg)
        self.alone = (
            cfg.reserve_price if cfg.reserve_price is not None else (0.0 if cfg.forward else cfg.max_price)
        )
        self.reserve = np.full((B, n), cfg.initial_reserve)
        self.since, self.game_payoff, self.paid = np.zeros((B, n)), np.zeros((B, n)), np.zeros((B, n))
        self.service_end, self.backoff_end = np.zeros((B, n)), np.zeros((B, n))
        self.free = np.ones((B, n), dtype=bool)
        self.clock, self.t = np.zeros(B), np.zeros(B)
        self.market = np.zeros((B, 4))
        self.values = self.draw_values() if cfg.textbook else np.full((B, n), np.nan)

    def draw_values(self) -> np.ndarray:
        cfg = self.cfg
        return self.rng.uniform(cfg.value_low, cfg.value_high, self.shape[::-1]).T

    def step(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        """One step of every game: the result fields of ``AuctionGame.step``."""
        cfg, (B, n) = self.cfg, self.shape
        games = np.arange(B)
        finite = not cfg.unlimited_reserve
        alpha = np.clip(actions[..., 0], 0.0, 1.0)
        price = np.clip(actions[..., 1], cfg.min_price, cfg.max_price)
        if finite:
            price = np.minimum(price, self.reserve)
        if cfg.duration_rule == "action":
            duration = np.rint(np.clip(actions[..., 2], 1.0, cfg.max_duration))
        else:
            duration = np.full((B, n), float(cfg.fixed_duration))
        submit = self.free & (alpha >= cfg.thresholds)
        backoff = self.free & ~submit
        eligible = submit
        if cfg.reserve_price is not None:
            eligible = submit & (price >= cfg.reserve_price if cfg.forward else price <= cfg.reserve_price)
        score = np.where(eligible, self.rule.score(price, duration, cfg.forward), -np.inf)
        best = score.max(axis=1, keepdims=True)
        won = eligible & (score == best)
        if (won.sum(axis=1) > 1).any():
            keys = self.rng.random((n, B)).T + 1.0
            tied = np.where(won, keys, 0.0)
            won &= tied == tied.max(axis=1, keepdims=True)
        winner = np.where(won.any(axis=1), won.argmax(axis=1), -1)
        w = np.maximum(winner, 0)
        bid, d = price[games, w], duration[games, w]
        clearing = bid
        if cfg.mechanism == "second_price":
            second = np.where(won, -np.inf, score).max(axis=1)
            clearing = critical_payment(self.rule, second, d, cfg.forward, self.alone, cfg.reserve_price)
        if cfg.textbook:
            pay = clearing
            term = self.values[games, w] - clearing if cfg.forward else clearing - self.values[games, w]
        else:
            pay = clearing * d
            term = (bid - clearing) * d if cfg.forward else pay
        # Costs: carrying for every seat, joining and entry for participants; the winner is booked its term on
        # top of a participant's costs, less the joining cost it does not pay (the engine's order of operations).
        idle = -cfg.carrying_cost
        participation = -(cfg.carrying_cost + cfg.joining_cost + cfg.entry_cost) - idle
        win_costs = (cfg.carrying_cost + cfg.entry_cost) - (
            cfg.carrying_cost + cfg.joining_cost + cfg.entry_cost
        )
        payoff = submit * participation + idle - backoff * cfg.backoff_cost
        payoff += won * (term - win_costs)[:, None]
        payment = won * pay[:, None]
        self.paid += payment
        s_next = self.clock + 1.0
        self.service_end = np.where(won, (d + s_next)[:, None], self.service_end)
        k = cfg.max_backoff_duration
        later = np.floor(
            alpha * (k / np.maximum(cfg.thresholds, 1e-300)) + (1.0 - k)
        )  # minus the steps after this
        self.backoff_end = np.where(backoff, s_next[:, None] - later, self.backoff_end)
        bankrupt = (self.reserve + payoff <= 0.0) if finite else np.zeros((B, n), dtype=bool)
        payoff -= bankrupt * cfg.bankruptcy_penalty
        since = np.where(self.free, 0.0, self.since) + payoff
        reserve = self.reserve + payoff if finite else self.reserve
        game_payoff = self.game_payoff + payoff
        ended = self.t + 1.0 >= cfg.game_length
        over = bankrupt | ended[:, None]
        refill = np.where(over, cfg.initial_reserve - reserve, 0.0) if finite else np.zeros((B, n))
        self.reserve = reserve + refill
        jain = np.where(ended, jain_index(self.paid, axis=1, empty_value=cfg.jain_empty_value), np.nan)
        self.paid[ended] = 0.0
        self.service_end[over] = self.backoff_end[over] = 0.0
        self.since = np.where(ended[:, None], 0.0, since)
        self.game_payoff = np.where(over, 0.0, game_payoff)
        self.free = np.maximum(self.service_end, self.backoff_end) <= s_next[:, None]
        has = winner >= 0
        self.market[:, 0], self.market[:, 1] = submit.sum(axis=1), (~self.free).sum(axis=1)
        self.market[has, 2], self.market[has, 3] = clearing[has], d[has]
        self.market[ended] = 0.0
        self.clock, self.t = s_next, np.where(ended, 0.0, self.t + 1.0)
        values = self.values
        if cfg.textbook:
            self.values = self.draw_values()
        game_over_payoff = np.where(over, game_payoff, np.nan)
        extrinsic = (
            np.repeat(jain[:, None], n, axis=1) if cfg.extrinsic_signal == "fairness" else game_over_payoff
        )
        return {
            "obs": self.observe(),
            "payoff": payoff,
            "refill": refill,
            "free": self.free,
            "participated": submit,
            "won": won,
            "backed_off": backoff,
            "price": np.where(submit, price, np.nan),
            "payment": payment,
            "bankrupt": bankrupt,
            "game_over": over,
            "game_payoff": game_over_payoff,
            "extrinsic": extrinsic,
            "game_end": ended,
            "jain": jain,
            "clearing_price": np.where(has, clearing, np.nan),
            "winner": winner,
            "values": values,
        }

    def observe(self) -> np.ndarray:
        cfg, (B, n) = self.cfg, self.shape
        raw = np.empty((B, n, N_FEATURES))
        raw[..., 0] = 0.0 if cfg.unlimited_reserve else self.reserve
        raw[..., 1] = self.values if cfg.textbook else 0.0
        raw[..., 2], raw[..., 3] = cfg.carrying_cost, 1.0
        raw[..., 4:8] = self.market[:, None, :]
        raw[..., 8], raw[..., 9] = self.since, ~self.free
        raw[..., 10] = (cfg.game_length - self.t)[:, None]
        return (raw * self.scale).astype(np.float32)
