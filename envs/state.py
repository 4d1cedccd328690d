"""The engine's state and results: plain dataclasses of arrays with named fields.

:class:`EngineState` is what the rules read and write (the paper rules and textbook mode in
:mod:`sb3_draco.envs.kernels`, ``rules="original"`` in :mod:`sb3_draco.envs.original_rules`); its per-seat
fields are ``(n_games, n_bidders)`` views of one ``seats`` array and its per-game fields views of ``games``, so
that a compiled step receives a handful of arrays. :class:`StepResult` is what a step returns,
:class:`GameState` the read-only snapshot that ``AuctionGame.state`` publishes.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from sb3_draco.envs.config import AuctionConfig

__all__ = ["STEP_RESULT_FIELDS", "EngineState", "GameState", "StepResult"]

# Rows of EngineState.seats and EngineState.games (the compiled step indexes them by these names).
RESERVE, SINCE, GAME_PAYOFF, PAID, SERVICE_END, BACKOFF_END, DURATION = range(7)
N_SEAT_ROWS = 7
CLOCK, STEP_IN_GAME, BIDS, OCCUPIED, LAST_PRICE, LAST_DURATION, RUNNER_UP = range(7)
N_GAME_ROWS = 7


@dataclass
class EngineState:
    """Mutable state of ``n_games`` games (per seat: ``(n_games, n_bidders)``; per game: ``(n_games,)``).

    The per-seat fields are views of the rows of ``seats``, the per-game fields views of the rows of ``games``
    (float64: clocks are whole numbers), so that the compiled step receives two arrays.

    :param reserve: reserve pools (``inf`` when unlimited)
    :param since: payoff booked since the seat's previous decision
    :param game_payoff: payoff of the seat's current game
    :param paid: payments of the current game (the Jain index's amounts)
    :param service_end: paper rules: the clock step at which the seat's service ends
    :param backoff_end: paper rules: the clock step at which the seat's backoff ends
    :param duration: paper rules: the seat's clipped duration at the last step (the step's working row)
    :param clock: steps the game advanced since the last reset
    :param step_in_game: steps of the current game (``rules="original"``: the original's game counter)
    :param market: ``(4, B)`` market memory: bids at the last step, seats not free at the next decision, last
        clearing price per unit (kept until a new winner), last winner's duration
    :param runner_up: paper rules: the runner-up's score at the last step (the step's working row)
    :param free: the seat decides at the next step (replaced by every step, never written in place)
    :param values: private values of the next decision (NaN in paper mode; replaced, never written in place)
    """

    seats: np.ndarray
    games: np.ndarray
    reserve: np.ndarray
    since: np.ndarray
    game_payoff: np.ndarray
    paid: np.ndarray
    service_end: np.ndarray
    backoff_end: np.ndarray
    duration: np.ndarray
    clock: np.ndarray
    step_in_game: np.ndarray
    market: np.ndarray
    runner_up: np.ndarray
    free: np.ndarray
    values: np.ndarray

    @classmethod
    def new(cls, config: AuctionConfig, n_games: int) -> EngineState:
        """The state of freshly started games: reserves full, every seat free, clocks at 0.

        :param config: the game configuration
        :param n_games: number of games
        """
        seats = np.zeros((N_SEAT_ROWS, n_games, config.n_bidders))
        seats[RESERVE] = config.initial_reserve
        games = np.zeros((N_GAME_ROWS, n_games))
        values = np.full((n_games, config.n_bidders), np.nan)
        values.flags.writeable = False
        free = np.ones((n_games, config.n_bidders), dtype=bool)
        return cls(
            seats=seats,
            games=games,
            reserve=seats[RESERVE],
            since=seats[SINCE],
            game_payoff=seats[GAME_PAYOFF],
            paid=seats[PAID],
            service_end=seats[SERVICE_END],
            backoff_end=seats[BACKOFF_END],
            duration=seats[DURATION],
            clock=games[CLOCK],
            step_in_game=games[STEP_IN_GAME],
            market=games[BIDS : LAST_DURATION + 1],
            runner_up=games[RUNNER_UP],
            free=free,
            values=values,
        )


@dataclass
class StepResult:
    """Outcome of one joint step (all arrays ``(n_games, n_bidders)`` unless noted; see docs/architecture.md).

    A plain dataclass: every step builds one (a frozen one costs a third of a one-game step to build); the engine
    never writes its arrays or rebinds its fields.

    :param obs: float32 ``(B, n, F)`` observations after the step
    :param payoff: immediate payoff booked this step
    :param refill: money added back by a reset (bankruptcy or game restart; negative when a restart removes
        winnings above the initial reserve)
    :param free: the seat decides at the next step
    :param participated: the seat submitted a bid this step
    :param won: the seat won this step
    :param backed_off: the seat decided to back off this step
    :param price: effective submitted price (NaN when not submitted)
    :param payment: money transferred in the winning transaction (0 for non-winners)
    :param bankrupt: the seat's reserve was depleted this step
    :param game_over: the seat's game ended this step (bankruptcy or global game end)
    :param game_payoff: cumulated payoff of the seat's game that ended (NaN where ``game_over`` is false)
    :param extrinsic: the configured extrinsic signal where delivered (NaN elsewhere)
    :param game_end: ``(B,)`` the global game ended this step
    :param jain: ``(B,)`` Jain index of payments over the ended game (NaN where ``game_end`` is false)
    :param clearing_price: ``(B,)`` price per unit duration paid/received by the winner (NaN if no winner)
    :param winner: ``(B,)`` int64 winning seat or -1
    :param values: private values/costs in force this step (textbook mode; NaN in paper mode)
    """

    obs: np.ndarray
    payoff: np.ndarray
    refill: np.ndarray
    free: np.ndarray
    participated: np.ndarray
    won: np.ndarray
    backed_off: np.ndarray
    price: np.ndarray
    payment: np.ndarray
    bankrupt: np.ndarray
    game_over: np.ndarray
    game_payoff: np.ndarray
    extrinsic: np.ndarray
    game_end: np.ndarray
    jain: np.ndarray
    clearing_price: np.ndarray
    winner: np.ndarray
    values: np.ndarray


STEP_RESULT_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(StepResult))


@dataclass(frozen=True)
class GameState:
    """Read-only views of the engine state (all ``(n_games, n_bidders)`` unless noted).

    :param reserve: reserve pools
    :param free: the seat decides at the next step
    :param values: private values/costs of the *next* decision (NaN in paper mode)
    :param step_in_game: ``(B,)`` steps played in the current game (rules="original": the original's counter)
    :param occupied_left: steps of service left (the seat misses that many decisions)
    :param backoff_left: steps of backoff left
    :param pending: rules="original": the seat's bid is pending (carried over); all False otherwise
    :param pending_created: the game's ``clock`` when the pending bid was created (-1 if none)
    :param global_step: calls of ``step`` since the last ``reset``
    :param clock: ``(B,)`` steps each game advanced since the last ``reset`` (its steps as an active game; equal
        to ``global_step`` for every game as long as every step advanced every game)
    """

    reserve: np.ndarray
    free: np.ndarray
    values: np.ndarray
    step_in_game: np.ndarray
    occupied_left: np.ndarray
    backoff_left: np.ndarray
    pending: np.ndarray
    pending_created: np.ndarray
    global_step: int
    clock: np.ndarray
