"""Metrics of repeated auctions: fairness, welfare, revenue, regret and distance to a known equilibrium.

Everything here is plain numpy and vectorised; nothing depends on the engine except :class:`EpisodeMetrics`,
which only reads the documented fields of a ``StepResult`` (duck-typed, so this module imports nothing from
the engine). Definitions, units and sources are collected in ``docs/metrics.md``.

Conventions: "forward" auctions sell to the highest bid (values ``v``, bidders pay); "reverse" auctions buy
from the lowest ask (costs ``c``, bidders are paid). Prices are money per unit of service duration; payments
are money.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "EpisodeMetrics",
    "LinearFit",
    "absolute_utility_loss",
    "bankruptcies",
    "best_competing_price",
    "bid_value_fit",
    "bid_value_slope",
    "buyer_payment",
    "cumulated_payoff",
    "jain_index",
    "l2_distance",
    "linf_distance",
    "overbid_regret",
    "relative_utility_loss",
    "seller_revenue",
    "social_welfare",
    "stack_field",
    "underbid_regret",
    "win_rate",
]


# ----------------------------------------------------------------------------------------------------------
# input checking
# ----------------------------------------------------------------------------------------------------------


def _as_float(x: npt.ArrayLike, name: str, *, allow_nan: bool = False) -> np.ndarray:
    """Convert to a float64 array; reject non-numeric input, inf, and NaN unless ``allow_nan``."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array, got {type(x).__name__}") from exc
    if allow_nan:
        bad = np.isinf(arr)
        what = "inf"
    else:
        bad = ~np.isfinite(arr)
        what = "NaN or inf"
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name} must not contain {what}; found {arr[idx]!r} at index {idx}")
    return arr


def _as_bool(x: npt.ArrayLike, name: str) -> np.ndarray:
    arr = np.asarray(x)
    if arr.dtype != np.bool_:
        if not np.issubdtype(arr.dtype, np.number):
            raise TypeError(f"{name} must be a boolean array, got dtype {arr.dtype}")
        if not np.isin(arr, (0, 1)).all():
            raise ValueError(f"{name} must be boolean (or 0/1), got values outside {{0, 1}}")
        arr = arr.astype(bool)
    return arr


def _scalar_or_array(x: np.ndarray) -> float | np.ndarray:
    return float(x) if x.ndim == 0 else x


# ----------------------------------------------------------------------------------------------------------
# fairness
# ----------------------------------------------------------------------------------------------------------


def jain_index(x: npt.ArrayLike, axis: int = -1, empty_value: float = 1.0) -> float | np.ndarray:
    """
    Jain's fairness index ``J = (sum x)^2 / (n * sum x^2)`` along ``axis`` (Jain, Chiu, Hawe 1984).

    For ``x >= 0`` not all zero, ``1/n <= J <= 1``; ``J = 1`` iff all entries are equal, ``J = 1/n`` iff
    exactly one entry is non-zero, ``J = k/n`` for ``k`` equal non-zero entries, and ``J(lambda x) = J(x)``.
    The index is only meaningful for non-negative quantities (payments, throughput).

    When all entries are zero the formula is 0/0; ``empty_value`` is returned instead. The default 1.0 reads
    "everybody got the same, nothing". The original DRACO2 code returns 0.5 in that case (pass
    ``empty_value=0.5`` to reproduce it).

    :param x: non-negative amounts, e.g. per-bidder payments summed over a game; ``n = x.shape[axis]``.
    :param axis: the axis holding the ``n`` participants.
    :param empty_value: the value returned where all entries are zero.
    :return: a float for 1-d input, otherwise an array with ``axis`` removed.
    :raises ValueError: on NaN/inf, negative entries, or an empty participant axis.
    """
    arr = _as_float(x, "x")
    if arr.ndim == 0:
        raise ValueError("x must have at least one dimension (the participants), got a scalar")
    n = arr.shape[axis]
    if n == 0:
        raise ValueError(f"x must have at least one participant along axis {axis}, got shape {arr.shape}")
    if (arr < 0).any():
        idx = tuple(int(i) for i in np.argwhere(arr < 0)[0])
        raise ValueError(
            f"x must be non-negative for the Jain index (it is only meaningful for x >= 0); "
            f"found {arr[idx]!r} at index {idx}"
        )
    # Normalising by the maximum makes the result exactly scale invariant and immune to under/overflow of x^2.
    top = arr.max(axis=axis, keepdims=True)
    empty = np.squeeze(top == 0.0, axis=axis)
    scaled = arr / np.where(top > 0.0, top, 1.0)
    s = scaled.sum(axis=axis)
    s2 = np.square(scaled).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        j = np.square(s) / (n * s2)
    # Cauchy-Schwarz bounds J to [1/n, 1]; clip only the last-ulp rounding, never a real violation.
    j = np.clip(j, 1.0 / n, 1.0)
    j = np.where(empty, float(empty_value), j)
    return _scalar_or_array(np.asarray(j, dtype=np.float64))


# ----------------------------------------------------------------------------------------------------------
# welfare, revenue, payoffs
# ----------------------------------------------------------------------------------------------------------


def social_welfare(
    values: npt.ArrayLike,
    won: npt.ArrayLike,
    *,
    reverse: bool = False,
    buyer_value: float = 1.0,
    duration: npt.ArrayLike | None = None,
    axis: int = -1,
) -> float | np.ndarray:
    """
    Realised social welfare of each auction: the value created by the allocation (payments are transfers).

    Forward: ``W = sum_i v_i * won_i``. Reverse (procurement): ``W = sum_i (buyer_value - c_i) * won_i``, the
    mirror image ``v = buyer_value - c``; with ``buyer_value = value_high`` its expectation under the BNE is the
    forward ``n/(n+1)`` on U[0, 1]. Values are per unit duration; with ``duration`` the welfare is multiplied
    by the winner's duration.

    :param values: private values (forward) or costs (reverse), shape ``(..., n)``.
    :param won: which seat won, same shape (at most one winner per auction).
    :param reverse: procurement (reverse) auction.
    :param buyer_value: the buyer's value of the service per unit duration (reverse only).
    :param duration: optional service durations of the same shape.
    :param axis: the seat axis.
    :return: welfare per auction (seat axis removed).
    """
    won_b = _as_bool(won, "won")
    v = _as_float(values, "values", allow_nan=True)
    v = np.broadcast_to(v, won_b.shape)
    if np.isnan(v[won_b]).any():
        raise ValueError("values must not be NaN for a winning seat (paper mode has no private values)")
    gain = (float(buyer_value) - v) if reverse else v
    if duration is not None:
        gain = gain * _as_float(duration, "duration", allow_nan=True)
    return _scalar_or_array(np.where(won_b, gain, 0.0).sum(axis=axis))


def seller_revenue(payment: npt.ArrayLike, axis: int | None = -1) -> float | np.ndarray:
    """
    Seller's revenue of forward auctions: the money paid by the bidders (``StepResult.payment``) summed over
    the seat axis. Units: money. Expectation at the BNE on U[0, 1]: ``(n-1)/(n+1)`` per auction (G5).

    :param payment: money transferred per seat, shape ``(..., n)``; 0 for non-winners.
    :param axis: the seat axis, or ``None`` to sum everything.
    """
    return _scalar_or_array(np.asarray(_as_float(payment, "payment").sum(axis=axis)))


def buyer_payment(payment: npt.ArrayLike, axis: int | None = -1) -> float | np.ndarray:
    """
    Buyer's payment of reverse (procurement) auctions: the money the buyer pays to the winning seller
    (``StepResult.payment``) summed over the seat axis. Units: money. Expectation at the BNE with costs on
    U[0, 1]: ``2/(n+1)`` per auction (G8). Numerically identical to :func:`seller_revenue`; the two names
    keep call sites readable.

    :param payment: money received per seat, shape ``(..., n)``; 0 for non-winners.
    :param axis: the seat axis, or ``None`` to sum everything.
    """
    return seller_revenue(payment, axis=axis)


def cumulated_payoff(payoff: npt.ArrayLike, axis: int = 0) -> float | np.ndarray:
    """
    Per-bidder cumulated payoff: the immediate payoffs ``u`` summed over time (``axis``, default the first).

    :param payoff: ``StepResult.payoff`` stacked over steps, e.g. ``(T, n)`` or ``(T, n_games, n)``.
    :param axis: the time axis.
    """
    return _scalar_or_array(np.asarray(_as_float(payoff, "payoff").sum(axis=axis)))


def win_rate(
    won: npt.ArrayLike, participated: npt.ArrayLike | None = None, axis: int = 0
) -> float | np.ndarray:
    """
    Fraction of auctions won along ``axis`` (time).

    Without ``participated`` this is wins per step; with it, wins per submitted bid (NaN where the bidder
    never participated).

    :param won: ``StepResult.won`` stacked over steps.
    :param participated: ``StepResult.participated`` stacked the same way, or ``None``.
    :param axis: the time axis.
    """
    won_b = _as_bool(won, "won")
    if participated is None:
        return _scalar_or_array(np.asarray(won_b.mean(axis=axis)))
    part = _as_bool(participated, "participated")
    if (won_b & ~part).any():
        raise ValueError("won must imply participated: found a win without participation")
    wins = won_b.sum(axis=axis).astype(np.float64)
    bids = part.sum(axis=axis).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(bids > 0, wins / np.where(bids > 0, bids, 1.0), np.nan)
    return _scalar_or_array(np.asarray(rate))


def bankruptcies(bankrupt: npt.ArrayLike, axis: int = 0) -> int | np.ndarray:
    """
    Number of bankruptcies (reserve depleted) along ``axis`` (time).

    :param bankrupt: ``StepResult.bankrupt`` stacked over steps.
    :param axis: the time axis.
    """
    count = _as_bool(bankrupt, "bankrupt").sum(axis=axis)
    return int(count) if np.ndim(count) == 0 else np.asarray(count, dtype=np.int64)


# ----------------------------------------------------------------------------------------------------------
# regret (AuctionGym-style, one auction at a time)
# ----------------------------------------------------------------------------------------------------------


def best_competing_price(
    price: npt.ArrayLike, *, reverse: bool = False, fill: float = np.nan, axis: int = -1
) -> np.ndarray:
    """
    For each seat, the best price among the *other* seats' submitted bids: the highest (forward) or lowest
    (reverse). This is the price a seat had to beat to win (ties aside).

    :param price: effective submitted prices, NaN for seats that did not submit (``StepResult.price``).
    :param reverse: lowest price wins.
    :param fill: the result where no other seat submitted (e.g. ``min_price`` forward, ``max_price`` reverse).
    :param axis: the seat axis.
    :return: an array of the same shape as ``price``.
    """
    p = _as_float(price, "price", allow_nan=True)
    p = np.moveaxis(p, axis, -1)
    n = p.shape[-1]
    if n < 2:
        out = np.full(p.shape, float(fill))
        return np.moveaxis(out, -1, axis)
    # Work on "higher is better" numbers so that one code path serves both directions.
    score = np.where(np.isnan(p), -np.inf, -p if reverse else p)
    order = np.argsort(score, axis=-1)
    best_idx = order[..., -1:]
    best = np.take_along_axis(score, best_idx, axis=-1)
    second = np.take_along_axis(score, order[..., -2:-1], axis=-1)
    seat = np.arange(n)
    competing = np.where(seat == best_idx, second, best)
    competing = -competing if reverse else competing
    out = np.where(np.isinf(competing), float(fill), competing)
    return np.moveaxis(out, -1, axis)


def overbid_regret(
    paid: npt.ArrayLike, competing: npt.ArrayLike, won: npt.ArrayLike, *, reverse: bool = False
) -> np.ndarray:
    """
    AuctionGym's overbid regret, per seat and auction: how much better a winner would have done by bidding
    just enough to win.

    Forward: ``(paid - competing) * won`` with ``paid`` the unit price the winner paid and ``competing`` the
    best competing bid. Reverse: ``(competing - paid) * won`` with ``paid`` the unit price received. Zero in
    second-price auctions by construction. Sum over time for AuctionGym's cumulative regret. Units: money per
    unit duration.

    :param paid: unit price paid (forward) / received (reverse) by each seat where it won (anything elsewhere,
        NaN allowed).
    :param competing: best competing price per seat (see :func:`best_competing_price`); must be finite where
        ``won``.
    :param won: winning seats.
    :param reverse: procurement auction.
    """
    won_b = _as_bool(won, "won")
    p = np.broadcast_to(_as_float(paid, "paid", allow_nan=True), won_b.shape)
    c = np.broadcast_to(_as_float(competing, "competing", allow_nan=True), won_b.shape)
    if np.isnan(p[won_b]).any() or np.isnan(c[won_b]).any():
        raise ValueError("paid and competing must be finite for every winning seat")
    gap = (c - p) if reverse else (p - c)
    return np.where(won_b, np.maximum(gap, 0.0), 0.0)


def underbid_regret(
    bid: npt.ArrayLike,
    winning_price: npt.ArrayLike,
    values: npt.ArrayLike,
    lost: npt.ArrayLike,
    *,
    reverse: bool = False,
) -> np.ndarray:
    """
    AuctionGym's underbid regret, per seat and auction: for a loser that could have won profitably, the gap
    between the winning price and its own bid.

    Forward: ``(winning_price - bid) * lost * [winning_price < value]``. Reverse: ``(bid - winning_price) *
    lost * [winning_price > cost]``. Units: money per unit duration.

    :param bid: the seat's submitted price (NaN allowed where not lost).
    :param winning_price: the winning bid of the auction, broadcastable to ``bid`` (NaN if no winner).
    :param values: the seat's value (forward) or cost (reverse).
    :param lost: seats that submitted and lost.
    :param reverse: procurement auction.
    """
    lost_b = _as_bool(lost, "lost")
    b = np.broadcast_to(_as_float(bid, "bid", allow_nan=True), lost_b.shape)
    w = np.broadcast_to(_as_float(winning_price, "winning_price", allow_nan=True), lost_b.shape)
    v = np.broadcast_to(_as_float(values, "values", allow_nan=True), lost_b.shape)
    if np.isnan(b[lost_b]).any() or np.isnan(v[lost_b]).any():
        raise ValueError("bid and values must be finite for every losing seat")
    with np.errstate(invalid="ignore"):
        profitable = (w > v) if reverse else (w < v)
        gap = (b - w) if reverse else (w - b)
    mask = lost_b & profitable & ~np.isnan(w)
    return np.where(mask, np.maximum(gap, 0.0), 0.0)


# ----------------------------------------------------------------------------------------------------------
# distance to a known equilibrium (bnelearn-style)
# ----------------------------------------------------------------------------------------------------------

BidFunction = Callable[[np.ndarray], npt.ArrayLike]


def _eval_strategy(fn: BidFunction | npt.ArrayLike, samples: np.ndarray, name: str) -> np.ndarray:
    out = fn(samples) if callable(fn) else fn
    arr = _as_float(out, name)
    if arr.shape != samples.shape:
        try:
            arr = np.broadcast_to(arr, samples.shape)
        except ValueError as exc:
            raise ValueError(f"{name} must give one bid per sample {samples.shape}, got {arr.shape}") from exc
    return arr


def l2_distance(
    bid_fn: BidFunction | npt.ArrayLike, bne_fn: BidFunction | npt.ArrayLike, samples: npt.ArrayLike
) -> float:
    """
    bnelearn's L2 distance: ``sqrt(mean_v (beta(v) - beta*(v))^2)`` over prior samples ``v`` (RMS bid error).

    :param bid_fn: the learner's bid function (callable on an array of values) or its bids at ``samples``.
    :param bne_fn: the equilibrium bid function or its bids at ``samples``.
    :param samples: values drawn from the prior.
    :return: the RMS bid error, in price units.
    """
    s = _as_float(samples, "samples")
    if s.size == 0:
        raise ValueError("samples must not be empty")
    diff = _eval_strategy(bid_fn, s, "bid_fn") - _eval_strategy(bne_fn, s, "bne_fn")
    return float(np.sqrt(np.mean(np.square(diff))))


def linf_distance(
    bid_fn: BidFunction | npt.ArrayLike, bne_fn: BidFunction | npt.ArrayLike, samples: npt.ArrayLike
) -> float:
    """
    bnelearn's L-infinity distance: ``max_v |beta(v) - beta*(v)|`` over the samples.

    :param bid_fn: the learner's bid function or its bids at ``samples``.
    :param bne_fn: the equilibrium bid function or its bids at ``samples``.
    :param samples: values at which to compare (prior samples or a grid).
    """
    s = _as_float(samples, "samples")
    if s.size == 0:
        raise ValueError("samples must not be empty")
    diff = _eval_strategy(bid_fn, s, "bid_fn") - _eval_strategy(bne_fn, s, "bne_fn")
    return float(np.max(np.abs(diff)))


def relative_utility_loss(u_learner: npt.ArrayLike, u_bne: npt.ArrayLike) -> float | np.ndarray:
    """
    bnelearn's relative utility loss ``eps_rel = 1 - u(beta_i, beta*_-i) / u(beta*_i, beta*_-i)``.

    0 at the equilibrium, positive when the learner earns less than the BNE utility against BNE opponents,
    negative if it earns more (Monte Carlo noise, or the opponents are not at the BNE).

    :param u_learner: the learner's expected utility against equilibrium opponents.
    :param u_bne: the equilibrium utility (must be > 0).
    """
    u = _as_float(u_learner, "u_learner")
    ub = _as_float(u_bne, "u_bne")
    if (ub <= 0).any():
        raise ValueError(f"u_bne must be > 0 for a relative loss, got {ub.min()!r}")
    return _scalar_or_array(np.asarray(1.0 - u / ub))


def absolute_utility_loss(u_learner: npt.ArrayLike, u_bne: npt.ArrayLike) -> float | np.ndarray:
    """
    bnelearn's absolute utility loss ``eps_abs = u* - u``.

    :param u_learner: the learner's expected utility against equilibrium opponents.
    :param u_bne: the equilibrium utility.
    """
    return _scalar_or_array(np.asarray(_as_float(u_bne, "u_bne") - _as_float(u_learner, "u_learner")))


@dataclass(frozen=True)
class LinearFit:
    """Ordinary least-squares fit ``bid = slope * value + intercept`` with its coefficient of determination."""

    slope: float
    intercept: float
    r2: float


def _paired(values: npt.ArrayLike, bids: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    v = _as_float(values, "values").ravel()
    b = _as_float(bids, "bids").ravel()
    if v.shape != b.shape:
        raise ValueError(f"values and bids must have the same size, got {v.size} and {b.size}")
    if v.size < 2:
        raise ValueError(f"need at least 2 (value, bid) pairs, got {v.size}")
    return v, b


def bid_value_slope(values: npt.ArrayLike, bids: npt.ArrayLike, fit_intercept: bool = False) -> float:
    """
    The "bid/value slope" used by the project's learning tests.

    By default the least-squares slope **through the origin**, ``k = sum(v b) / sum(v^2)``: for the linear
    strategies ``b = k v`` of the textbook equilibria (FP ``(n-1)/n``, SP 1) it returns ``k`` exactly. With
    ``fit_intercept=True`` the slope of the ordinary least-squares line with intercept (see
    :func:`bid_value_fit`).

    :param values: private values.
    :param bids: the bids made at those values.
    :param fit_intercept: fit ``b = k v + a`` instead of ``b = k v``.
    """
    v, b = _paired(values, bids)
    if fit_intercept:
        return bid_value_fit(v, b).slope
    denom = float(np.dot(v, v))
    if denom == 0.0:
        raise ValueError("values must not be all zero for a slope through the origin")
    return float(np.dot(v, b) / denom)


def bid_value_fit(values: npt.ArrayLike, bids: npt.ArrayLike) -> LinearFit:
    """
    Ordinary least-squares line ``b = slope * v + intercept`` and its R^2 (1.0 when the bids are constant and
    exactly fitted).

    :param values: private values (not all equal).
    :param bids: the bids made at those values.
    """
    v, b = _paired(values, bids)
    vc = v - v.mean()
    sxx = float(np.dot(vc, vc))
    if sxx == 0.0:
        raise ValueError("values must not be all equal for a fit with intercept")
    slope = float(np.dot(vc, b - b.mean()) / sxx)
    intercept = float(b.mean() - slope * v.mean())
    resid = b - (slope * v + intercept)
    sst = float(np.sum(np.square(b - b.mean())))
    r2 = 1.0 if sst == 0.0 else 1.0 - float(np.sum(np.square(resid))) / sst
    return LinearFit(slope=slope, intercept=intercept, r2=r2)


# ----------------------------------------------------------------------------------------------------------
# per-game accumulator over engine steps
# ----------------------------------------------------------------------------------------------------------


class EpisodeMetrics:
    """
    Accumulates the ``StepResult`` s of an ``AuctionGame`` with ``n_games`` parallel games and emits one row
    per (game, seat) every time a game ends (``StepResult.game_end``); the population runner writes the rows
    as CSV (:attr:`FIELDS` is the column order).

    Row fields: ``game`` (index of the parallel game), ``episode`` (games this slot finished before),
    ``seat``, ``steps``, ``cumulated_payoff`` (sum of ``payoff``, money), ``bankruptcies``, ``decisions``
    (steps the seat was free to decide), ``bids`` (submitted), ``wins``, ``win_rate`` (wins per bid, NaN
    without bids), ``mean_price`` (mean effective submitted unit price over its bids, NaN without bids),
    ``mean_win_price`` (mean clearing unit price of its wins, NaN without wins), ``backoff_rate`` (backoffs
    per decision), ``payments`` (money transferred in its wins), ``jain`` (:func:`jain_index` of the seats'
    ``payments`` over the game, with ``empty_value``), ``engine_jain`` (``StepResult.jain``: equal to ``jain``
    under ``rules="paper"``; ``rules="original"`` uses the original's stale payment window instead),
    ``revenue`` (all payments of the game: seller revenue forward, buyer payment reverse), ``auctions`` (steps
    with a winner), ``social_welfare`` (game level) and ``welfare_per_auction``.

    Social welfare is the surplus created, payments being transfers. Textbook mode: the sum over won auctions
    of the winner's value (forward) or ``buyer_value - cost`` (reverse), as :func:`social_welfare`. Paper mode
    (no values): the bidders' summed payoffs plus the seller's revenue (forward: the bid plays the value, so
    this is ``sum bid * d`` minus all costs), or minus the buyer's payment plus ``buyer_value`` per unit of
    service bought (reverse). Costs (carrying, joining, entry, backoff, bankruptcy penalty) are destroyed money
    and lower the paper-mode welfare.

    Rows of a game that has not ended yet are not emitted; :meth:`flush` emits partial rows on demand.

    :param n_games: number of parallel games of the engine.
    :param n_bidders: seats per game.
    :param reverse: the auction is a procurement (reverse) auction.
    :param buyer_value: the buyer's value per unit duration for reverse welfare (``from_config``: textbook
        ``value_high``, paper ``max_price``).
    :param empty_value: Jain index of a game without payments (see :func:`jain_index`).
    """

    FIELDS: tuple[str, ...] = (
        "game",
        "episode",
        "seat",
        "steps",
        "cumulated_payoff",
        "bankruptcies",
        "decisions",
        "bids",
        "wins",
        "win_rate",
        "mean_price",
        "mean_win_price",
        "backoff_rate",
        "payments",
        "jain",
        "engine_jain",
        "revenue",
        "auctions",
        "social_welfare",
        "welfare_per_auction",
    )

    def __init__(
        self,
        n_games: int,
        n_bidders: int,
        *,
        reverse: bool = False,
        buyer_value: float = 1.0,
        empty_value: float = 1.0,
    ) -> None:
        if isinstance(n_games, bool) or not isinstance(n_games, (int, np.integer)) or n_games < 1:
            raise ValueError(f"n_games must be an int >= 1, got {n_games!r}")
        if isinstance(n_bidders, bool) or not isinstance(n_bidders, (int, np.integer)) or n_bidders < 1:
            raise ValueError(f"n_bidders must be an int >= 1, got {n_bidders!r}")
        if not np.isfinite(buyer_value):
            raise ValueError(f"buyer_value must be finite, got {buyer_value!r}")
        if not (np.isfinite(empty_value) and 0.0 <= empty_value <= 1.0):
            raise ValueError(f"empty_value must lie in [0, 1], got {empty_value!r}")
        self.n_games = int(n_games)
        self.n_bidders = int(n_bidders)
        self.reverse = bool(reverse)
        self.buyer_value = float(buyer_value)
        self.empty_value = float(empty_value)
        self.rows: list[dict[str, Any]] = []
        self._episode = np.zeros(self.n_games, dtype=np.int64)
        shape = (self.n_games, self.n_bidders)
        self._steps = np.zeros(self.n_games, dtype=np.int64)
        self._auctions = np.zeros(self.n_games, dtype=np.int64)
        self._welfare = np.zeros(self.n_games)
        self._payoff = np.zeros(shape)
        self._payments = np.zeros(shape)
        self._price_sum = np.zeros(shape)
        self._win_price_sum = np.zeros(shape)
        self._bankrupt = np.zeros(shape, dtype=np.int64)
        self._decisions = np.zeros(shape, dtype=np.int64)
        self._bids = np.zeros(shape, dtype=np.int64)
        self._wins = np.zeros(shape, dtype=np.int64)
        self._backoffs = np.zeros(shape, dtype=np.int64)
        self._free_prev = np.ones(shape, dtype=bool)

    @classmethod
    def from_config(cls, config: Any, n_games: int, **kwargs: Any) -> EpisodeMetrics:
        """
        An accumulator for an ``AuctionConfig``: reads ``n_bidders``, the direction, ``jain_empty_value`` and
        the buyer's value for reverse welfare (textbook ``value_high``, paper ``max_price``).

        :param config: the engine's configuration.
        :param n_games: parallel games of the engine.
        :param kwargs: overrides of the other constructor arguments.
        """
        textbook = bool(getattr(config, "textbook", False))
        kwargs.setdefault("buyer_value", float(config.value_high if textbook else config.max_price))
        kwargs.setdefault("empty_value", float(getattr(config, "jain_empty_value", 1.0)))
        return cls(n_games, int(config.n_bidders), reverse=not bool(config.forward), **kwargs)

    def _accumulators(self) -> tuple[np.ndarray, ...]:
        return (
            self._steps,
            self._auctions,
            self._welfare,
            self._payoff,
            self._payments,
            self._price_sum,
            self._win_price_sum,
            self._bankrupt,
            self._decisions,
            self._bids,
            self._wins,
            self._backoffs,
        )

    def reset(self) -> None:
        """Forget all accumulated data and rows (call together with ``game.reset()``)."""
        for arr in self._accumulators():
            arr[...] = 0
        self._episode[:] = 0
        self._free_prev[...] = True
        self.rows = []

    def update(self, result: Any) -> list[dict[str, Any]]:
        """
        Consume one ``StepResult``.

        A seat decides at a step iff it was ``free`` after the previous step (every seat is free after a
        reset). Returns the rows of the games that ended at this step (also appended to :attr:`rows`).

        :param result: the engine's ``StepResult`` of this step.
        :return: the new rows.
        """
        shape = (self.n_games, self.n_bidders)
        payoff = np.asarray(result.payoff, dtype=np.float64)
        if payoff.shape != shape:
            raise ValueError(
                f"result.payoff must have shape {shape} (n_games, n_bidders), got {payoff.shape}"
            )
        if not np.isfinite(payoff).all():
            raise ValueError("result.payoff contains NaN or inf")
        won = np.asarray(result.won, dtype=bool)
        part = np.asarray(result.participated, dtype=bool)
        payment = np.asarray(result.payment, dtype=np.float64)
        clearing = np.asarray(result.clearing_price, dtype=np.float64)
        has_winner = won.any(axis=1)

        self._steps += 1
        self._auctions += has_winner
        self._payoff += payoff
        self._payments += payment
        self._bankrupt += np.asarray(result.bankrupt, dtype=bool)
        self._decisions += self._free_prev
        self._bids += part
        self._wins += won
        self._backoffs += np.asarray(result.backed_off, dtype=bool)
        self._price_sum += np.where(part, np.nan_to_num(np.asarray(result.price, dtype=np.float64)), 0.0)
        self._win_price_sum += np.where(won, np.nan_to_num(clearing)[:, None], 0.0)
        self._welfare += self._step_welfare(
            np.asarray(result.values, dtype=np.float64), won, payoff, payment, clearing
        )
        self._free_prev = np.array(result.free, dtype=bool)

        ended = np.flatnonzero(np.asarray(result.game_end, dtype=bool))
        if ended.size == 0:
            return []
        engine_jain = np.asarray(result.jain, dtype=np.float64)
        new_rows = [row for g in ended for row in self._rows_for(int(g), float(engine_jain[g]))]
        self._episode[ended] += 1
        for arr in self._accumulators():
            arr[ended] = 0
        self.rows.extend(new_rows)
        return new_rows

    def _step_welfare(
        self,
        values: np.ndarray,
        won: np.ndarray,
        payoff: np.ndarray,
        payment: np.ndarray,
        clearing: np.ndarray,
    ) -> np.ndarray:
        winner_value = np.where(won, values, 0.0)
        if not np.isnan(winner_value).any() and not np.isnan(values).all():
            gain = (self.buyer_value - values) if self.reverse else values
            return np.where(won, gain, 0.0).sum(axis=1)
        paid = payment.sum(axis=1)
        if not self.reverse:
            return payoff.sum(axis=1) + paid
        with np.errstate(invalid="ignore", divide="ignore"):
            served = np.where(clearing > 0, paid / np.where(clearing > 0, clearing, 1.0), 0.0)
        return payoff.sum(axis=1) - paid + self.buyer_value * served

    def _rows_for(self, g: int, engine_jain: float) -> list[dict[str, Any]]:
        bids = self._bids[g]
        wins = self._wins[g]
        dec = self._decisions[g]
        nan = np.nan
        mean_price = np.where(bids > 0, self._price_sum[g] / np.maximum(bids, 1), nan)
        mean_win = np.where(wins > 0, self._win_price_sum[g] / np.maximum(wins, 1), nan)
        rate = np.where(bids > 0, wins / np.maximum(bids, 1), nan)
        backoff = np.where(dec > 0, self._backoffs[g] / np.maximum(dec, 1), nan)
        jain = float(jain_index(self._payments[g], empty_value=self.empty_value))
        auctions = int(self._auctions[g])
        welfare = float(self._welfare[g])
        revenue = float(self._payments[g].sum())
        return [
            {
                "game": g,
                "episode": int(self._episode[g]),
                "seat": i,
                "steps": int(self._steps[g]),
                "cumulated_payoff": float(self._payoff[g, i]),
                "bankruptcies": int(self._bankrupt[g, i]),
                "decisions": int(dec[i]),
                "bids": int(bids[i]),
                "wins": int(wins[i]),
                "win_rate": float(rate[i]),
                "mean_price": float(mean_price[i]),
                "mean_win_price": float(mean_win[i]),
                "backoff_rate": float(backoff[i]),
                "payments": float(self._payments[g, i]),
                "jain": jain,
                "engine_jain": engine_jain,
                "revenue": revenue,
                "auctions": auctions,
                "social_welfare": welfare,
                "welfare_per_auction": welfare / auctions if auctions else nan,
            }
            for i in range(self.n_bidders)
        ]

    def flush(self) -> list[dict[str, Any]]:
        """
        Rows of the games in progress (partial games, ``engine_jain`` NaN), without resetting them.

        :return: one row per (game, seat) for the games with at least one step.
        """
        return [
            row for g in range(self.n_games) if self._steps[g] > 0 for row in self._rows_for(g, float("nan"))
        ]


def stack_field(results: Sequence[Any], name: str) -> np.ndarray:
    """
    Stack one field of a sequence of ``StepResult`` s along a new leading time axis.

    :param results: step results in time order.
    :param name: the field name, e.g. ``"payoff"``.
    """
    if not results:
        raise ValueError("results must not be empty")
    return np.stack([np.asarray(getattr(r, name)) for r in results])
