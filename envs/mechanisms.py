"""Scoring and payment rules of the auction, vectorised over games and free of game state.

Conventions: arrays are shaped ``(n_games, n_bidders)`` (per seat) or ``(n_games,)`` (per game). A *score* is
"higher wins"; the winner is the best-scoring eligible seat, ties broken uniformly at random with one uniform
key per seat drawn by the caller. A scoring rule may provide ``critical_price(score, duration, forward)``: the
price at which a bid of that duration reaches the given score. The second-price payment is the critical price
of the runner-up's score (for price scoring: the second-highest bid, forward, or the second-lowest ask,
reverse), which is the generalised Vickrey payment.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "SCORING_RULES",
    "ScoringRule",
    "critical_payment",
    "paper_win_payoff",
    "register_scoring_rule",
    "resolve_scoring",
    "resolve_scoring_name",
    "runner_up_score",
    "select_winner",
    "textbook_win_payoff",
]

ScoreFn = Callable[[np.ndarray, np.ndarray, bool], np.ndarray]
CriticalFn = Callable[[np.ndarray, np.ndarray, bool], np.ndarray]

# Prices may be 0 (textbook ``min_price=0``); service-per-price scores then use this floor instead of dividing by 0.
PRICE_FLOOR = 1e-12
# From this many games on, select_winner uses primitives that are faster on large arrays (same results).
_LARGE = 64


@dataclass(frozen=True)
class ScoringRule:
    """A named scoring rule.

    :param name: registry name
    :param score: ``score(price, duration, forward) -> score`` (higher wins), elementwise
    :param critical_price: ``critical_price(score, duration, forward) -> price`` reaching that score, or ``None``
        (then the rule cannot be used with ``mechanism="second_price"``)
    :param description: one line for the docs
    """

    name: str
    score: ScoreFn
    critical_price: CriticalFn | None = None
    description: str = ""


def _price_score(price: np.ndarray, duration: np.ndarray, forward: bool) -> np.ndarray:
    return price if forward else np.negative(price)


def _price_critical(score: np.ndarray, duration: np.ndarray, forward: bool) -> np.ndarray:
    return score if forward else np.negative(score)


def _service_per_price_score(price: np.ndarray, duration: np.ndarray, forward: bool) -> np.ndarray:
    # Reverse: the buyer prefers a low price for a long duration -> duration / price (service per unit price).
    # Forward: the seller prefers a high price for a long duration -> price * duration.
    if forward:
        return price * duration
    return duration / np.maximum(price, PRICE_FLOOR)


def _service_per_price_critical(score: np.ndarray, duration: np.ndarray, forward: bool) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):  # alone (-inf) or d = 0: the caller replaces those
        if forward:
            return score / np.maximum(duration, 1.0)
        return duration / score


SCORING_RULES: dict[str, ScoringRule] = {
    "price": ScoringRule(
        "price",
        _price_score,
        _price_critical,
        "forward: highest price wins; reverse: lowest price wins (duration ignored)",
    ),
    "duration_per_price": ScoringRule(
        "duration_per_price",
        _service_per_price_score,
        _service_per_price_critical,
        "reverse: highest duration / price wins (service per unit of price); forward: highest price * duration",
    ),
}


def register_scoring_rule(
    name: str,
    score: ScoreFn,
    critical_price: CriticalFn | None = None,
    description: str = "",
    overwrite: bool = False,
) -> ScoringRule:
    """Register a scoring rule usable as ``AuctionConfig(scoring=name)``.

    :param name: the registry name (not ``"default"``)
    :param score: ``score(price, duration, forward) -> score``, vectorised, higher wins
    :param critical_price: inverse of ``score`` in the price (needed for second-price payments)
    :param description: one line for the docs
    :param overwrite: allow replacing an existing rule
    :return: the registered rule
    """
    if not isinstance(name, str) or not name or name == "default":
        raise ValueError(
            f"register_scoring_rule: name={name!r} is invalid: must be a non-empty str other than 'default'"
        )
    if not callable(score):
        raise TypeError(f"register_scoring_rule: score={score!r} is invalid: must be callable")
    if critical_price is not None and not callable(critical_price):
        raise TypeError(
            f"register_scoring_rule: critical_price={critical_price!r} is invalid: must be callable or None"
        )
    if name in SCORING_RULES and not overwrite:
        raise ValueError(f"register_scoring_rule: name={name!r} is already registered (pass overwrite=True)")
    rule = ScoringRule(name, score, critical_price, description)
    SCORING_RULES[name] = rule
    return rule


def resolve_scoring_name(name: str, forward: bool, mode: str, duration_rule: str) -> str:
    """The rule that ``scoring="default"`` means for a game.

    Reverse paper-mode games where the bidder chooses its duration use ``"duration_per_price"`` (the paper's FP:
    the buyer "prefers low price for a long duration"); every other game uses ``"price"``.
    """
    if name != "default":
        return name
    if not forward and mode == "paper" and duration_rule == "action":
        return "duration_per_price"
    return "price"


def resolve_scoring(name: str, forward: bool, mode: str, duration_rule: str) -> ScoringRule:
    """The :class:`ScoringRule` object for a game (see :func:`resolve_scoring_name`)."""
    resolved = resolve_scoring_name(name, forward, mode, duration_rule)
    try:
        return SCORING_RULES[resolved]
    except KeyError:
        raise ValueError(
            f"scoring={name!r} is invalid: must be 'default' or one of {sorted(SCORING_RULES)}"
        ) from None


def select_winner(
    scores: np.ndarray, eligible: np.ndarray, rng: np.random.Generator, axis: int = -1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best eligible score per game; ties broken uniformly at random.

    When some game has a tie, one uniform key per seat is drawn (once per call, from ``rng``); the tied seat
    with the largest key wins, so every tied seat wins with the same probability.

    :param scores: scores, seats along ``axis`` (values of ineligible seats are ignored, they may be NaN; a game
        where an eligible score is NaN has no winner)
    :param eligible: bool, same shape
    :param rng: the generator of the tie-break keys
    :param axis: the seat axis (-1 for ``(B, n)`` arrays, 0 for the engine's seat-major ``(n, B)`` arrays)
    :return: ``won`` (one-hot bool, same shape as ``scores``), ``winner`` (int64 per game, -1 if no eligible
        seat) and ``masked`` (scores with ineligible seats at -inf)
    """
    scores_f = np.asarray(scores, dtype=np.float64)
    eligible_f = np.asarray(eligible, dtype=bool)
    seat_major = axis == 0
    if not seat_major:
        scores_f = np.moveaxis(scores_f, axis, 0)
        eligible_f = np.moveaxis(eligible_f, axis, 0)
    n = scores_f.shape[0]
    large = eligible_f[0].size >= _LARGE
    if large:
        # Branch-free masking (np.where is slow on large random masks): score - 0 or score - inf.
        with np.errstate(divide="ignore"):
            penalty = np.divide(np.logical_not(eligible_f), eligible_f, dtype=np.float64)
        masked = scores_f - penalty
        best = np.maximum.reduce(masked, axis=0)
        if np.isnan(best).any():  # a non-finite score somewhere: mask exactly instead
            large = False
    if not large:
        masked = np.where(eligible_f, scores_f, -np.inf)
        best = np.maximum.reduce(masked, axis=0)
    won = masked == best
    won &= eligible_f
    has = best > -np.inf  # False for NaN: an eligible NaN score leaves its game without a winner
    n_games_with_bid = np.count_nonzero(has)
    if np.count_nonzero(won) != n_games_with_bid:  # some game has a tie
        # The tied seat with the largest uniform key wins (uniform among the tied); keys are drawn once.
        keys = rng.random(won.shape)
        keys += 1.0
        keys *= won
        won = keys == np.maximum.reduce(keys, axis=0)
        won &= has
        if np.count_nonzero(won) != n_games_with_bid:  # equal keys (probability ~1e-16): keep the first
            won &= np.cumsum(won, axis=0) == 1
    if won[0].size < _LARGE:  # argmax along the short seat axis is fast for few games
        first = won.argmax(axis=0)
    else:  # ... and slow for many: one-hot -> index by a weighted sum
        seat = np.arange(n, dtype=np.int8 if n < 127 else np.int64).reshape((n,) + (1,) * (won.ndim - 1))
        first = np.add.reduce(won * seat, axis=0, dtype=np.int64)
    winner = np.where(has, first, -1)
    if seat_major:
        return won, winner, masked
    return np.moveaxis(won, 0, axis), winner, np.moveaxis(masked, 0, axis)


def runner_up_score(masked: np.ndarray, won: np.ndarray, axis: int = -1) -> np.ndarray:
    """Best score among the eligible seats other than the winner (-inf if the winner was alone)."""
    return np.maximum.reduce(np.where(won, -np.inf, masked), axis=axis)


def critical_payment(
    rule: ScoringRule,
    second_score: np.ndarray,
    winner_duration: np.ndarray,
    forward: bool,
    alone_price: float,
    reserve_price: float | None,
) -> np.ndarray:
    """Second-price payment per unit of duration: the critical price of the runner-up's score.

    :param second_score: ``(B,)`` runner-up score (-inf when the winner was alone)
    :param winner_duration: ``(B,)`` winner's duration
    :param alone_price: price paid when alone (forward: the reserve price or 0; reverse: the reserve price or
        ``max_price``)
    :param reserve_price: forward: the payment is at least this; reverse: at most this
    """
    if rule.critical_price is None:
        raise ValueError(
            f"scoring rule {rule.name!r} has no critical_price: it cannot be used with second price"
        )
    price = np.asarray(rule.critical_price(second_score, winner_duration, forward), dtype=np.float64)
    price = np.where(second_score == -np.inf, alone_price, price)
    if reserve_price is not None:
        if forward:
            np.maximum(price, reserve_price, out=price)
        else:
            np.minimum(price, reserve_price, out=price)
    return price


def paper_win_payoff(
    forward: bool, bid: np.ndarray, clearing: np.ndarray, duration: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Paper-mode winner payoff and payment (per game).

    Reverse: the winner (a seller) receives ``clearing * d``; its payoff is that payment. Forward: the winner pays
    ``clearing * d`` and its payoff is ``(bid - clearing) * d`` (the paper's formula; paper mode has no values,
    the bid plays the value).

    :return: ``(payoff, payment)``, both ``(B,)``
    """
    payment = clearing * duration
    if forward:
        return (bid - clearing) * duration, payment
    return payment, payment


def textbook_win_payoff(
    forward: bool, value: np.ndarray, clearing: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Textbook (quasi-linear) winner payoff and payment: forward ``v - p``, reverse ``p - c``; payment ``p``."""
    if forward:
        return value - clearing, clearing
    return clearing - value, clearing
