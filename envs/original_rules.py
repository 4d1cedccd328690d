"""``rules="original"``: the original DRACO2 code's game mechanics, quirks included, vectorised over games.

What is reproduced (``docs/rules.md`` has the table of differences with ``rules="paper"``):

* submission threshold drawn per decision from TruncNormal(loc=backoff_threshold[seat], 0.45) on [0, 1];
  a wait lasts exactly one step;
* FP duration ``d = floor(max_duration * alpha)`` (0..5; ``d = 0`` occupies nothing and earns 0); SP ``d``
  fixed; prices are clipped to [min_price, max_price] (the original's ``beta = 0 -> 0.01`` is ``min_price``),
  the reserve is not checked;
* the broker's pending list: carried-over bids first (in their order), then the new bids in seat order;
* FP winner: the sequential pairwise "champion" rule with weight 2.3 (earlier bid keeps exact ties);
  SP winner: highest price, with the original's tie handling (coin flip; the second price is not updated when
  the later bid wins) and a lone bid paid 0;
* only the bids at even list positions are resolved each step; odd positions carry over; a winner at an odd
  position is not activated;
* losers pay the joining cost, every seat the carrying cost; a winner is released at ``t + d + 1``;
* bankruptcy (reserve <= 0) and the game end are detected at the start of the next step (no penalty beyond
  ``config.bankruptcy_penalty``, 0 in the presets); ``G = reserve - initial_reserve``; the game counter is not
  reset by a bankruptcy; period ``game_length + 1`` (games end at their steps 150, 301, 452, ...: each game
  has its own clock, and an inactive game of a masked step keeps its whole state);
* Jain index with fixed ``n = n_bidders``, ``jain_empty_value`` (0.5 in the presets) when empty, each seat's
  payment window pruned only when it wins again; SP records the winner's payoff, not a payment.

The engine applies the start-of-step bookkeeping of step ``t + 1`` (game counter, bankruptcy, game end,
release of finished services) at the end of step ``t`` ("look-ahead"): it does not depend on the actions of
``t + 1``, and this way the observation after step ``t`` is the state in which the seats decide at ``t + 1``,
as in the original.
"""

from __future__ import annotations

import numpy as np

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.state import EngineState

__all__ = [
    "PRICE_WEIGHT",
    "THRESHOLD_SCALE",
    "OriginalRules",
    "fp_champion",
    "sp_champion",
    "truncated_normal",
]

#: The original FP pairwise rule's weight (``priceWeight``; in effect it weights the duration gap).
PRICE_WEIGHT = 2.3
#: Standard deviation of the original's truncated-normal submission threshold.
THRESHOLD_SCALE = 0.45


def truncated_normal(rng: np.random.Generator, loc: np.ndarray, scale: float) -> np.ndarray:
    """Draws from Normal(loc, scale) truncated to [0, 1] (vectorised rejection sampling)."""
    x = rng.normal(loc, scale)
    bad = (x < 0.0) | (x > 1.0)
    while bad.any():
        x[bad] = rng.normal(loc[bad], scale)
        bad = (x < 0.0) | (x > 1.0)
    return x


def original_jain_index(x: np.ndarray, axis: int = -1, empty_value: float = 0.5) -> np.ndarray:
    """The original's Jain index ``(sum X)^2 / (n sum X^2)`` with fixed ``n = x.shape[axis]``; ``empty_value``
    where the denominator is 0. Unlike ``metrics.jain_index`` it accepts negative entries (SP records payoffs,
    which the original's tie bug can make negative), so it can leave [1/n, 1]."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[axis]
    total = np.add.reduce(x, axis=axis)
    squares = np.add.reduce(x * x, axis=axis)
    out = np.full(total.shape, float(empty_value))
    np.divide(total * total, n * squares, out=out, where=squares > 0)
    return out


def fp_challenger_wins(
    p_c: np.ndarray, d_c: np.ndarray, p_b: np.ndarray, d_b: np.ndarray, weight: float = PRICE_WEIGHT
) -> np.ndarray:
    """The original FP pairwise rule: does the later bid ``b`` replace the champion ``c``?

    Keep ``c`` if ``P_b >= P_c and d_b <= d_c`` (exact ties included); take ``b`` if it weakly dominates
    (``P_b <= P_c and d_b >= d_c``); otherwise with ``x = min P / max P``, ``y = min d / max d`` and
    ``s = (1 - x) y - weight (1 - y)``: the longer bid wins if ``s < 0``, the cheaper one if ``s > 0``.
    """
    keep = (p_b >= p_c) & (d_b <= d_c)
    take = ~keep & (p_b <= p_c) & (d_b >= d_c)
    mixed = ~keep & ~take
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.minimum(p_b, p_c) / np.maximum(p_b, p_c)
        y = np.minimum(d_b, d_c) / np.maximum(d_b, d_c)
    y = np.where(np.isfinite(y), y, 0.0)
    s = (1.0 - x) * y - weight * (1.0 - y)
    take |= mixed & (((s < 0) & (d_b > d_c)) | ((s > 0) & (p_b < p_c)))
    return take


def fp_champion(prices: np.ndarray, durations: np.ndarray, length: np.ndarray | int) -> np.ndarray:
    """Position of the FP winner in each pending list (sequential champion scan in list order).

    :param prices: ``(P, B)`` prices by list position (``(P,)`` for one list)
    :param durations: ``(P, B)`` durations by list position
    :param length: ``(B,)`` list lengths (entries at positions >= length are ignored)
    :return: ``(B,)`` winning position (-1 for an empty list)
    """
    prices = np.asarray(prices, dtype=np.float64)
    durations = np.asarray(durations, dtype=np.float64)
    single = prices.ndim == 1
    if single:
        prices, durations = prices[:, None], durations[:, None]
    length = np.broadcast_to(np.asarray(length), prices.shape[1:])
    pos = np.where(length > 0, 0, -1)
    p_c, d_c = prices[0].copy(), durations[0].copy()
    for j in range(1, prices.shape[0]):
        take = fp_challenger_wins(p_c, d_c, prices[j], durations[j]) & (j < length)
        p_c = np.where(take, prices[j], p_c)
        d_c = np.where(take, durations[j], d_c)
        pos = np.where(take, j, pos)
    return pos[0] if single else pos


def sp_champion(
    prices: np.ndarray, length: np.ndarray | int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The original SP rule over each pending list: ``(winning position, second price)``.

    Champion = first bid, second = -1. Later bid lower: ``second = max(second, P_b)``; equal: with probability
    1/2 ``second = P_max`` and the champion stays, otherwise the later bid becomes champion *without updating
    second* (the original's bug); higher: ``second = P_max`` and the later bid becomes champion. A lone bid gets
    ``second = its own price``. ``second`` stays -1 when the bug left it unset (the caller then uses ``P * d``,
    as the original does).

    :param prices: ``(P, B)`` prices by list position
    :param length: ``(B,)`` list lengths
    :return: ``(B,)`` winning position (-1 for an empty list), ``(B,)`` second price
    """
    prices = np.asarray(prices, dtype=np.float64)
    single = prices.ndim == 1
    if single:
        prices = prices[:, None]
    length = np.broadcast_to(np.asarray(length), prices.shape[1:])
    pos = np.where(length > 0, 0, -1)
    p_max = prices[0].copy()
    second = np.where(length == 1, p_max, -1.0)
    for j in range(1, prices.shape[0]):
        valid = j < length
        p = prices[j]
        lower = valid & (p < p_max)
        equal = valid & (p == p_max)
        higher = valid & (p > p_max)
        second = np.where(lower, np.maximum(second, p), second)
        if equal.any():
            heads = rng.random(p.shape) < 0.5
            second = np.where(equal & heads, p_max, second)
            later = equal & ~heads
            pos = np.where(later, j, pos)
        second = np.where(higher, p_max, second)
        pos = np.where(higher, j, pos)
        p_max = np.where(higher, p, p_max)
    if single:
        return pos[0], second[0]
    return pos, second


class OriginalRules:
    """The original's own state (seat-major ``(n_bidders, n_games)`` arrays: pending list, service countdown,
    Jain window) and its step on an :class:`~sb3_draco.envs.state.EngineState`.

    :param config: the game configuration (``rules="original"``)
    :param n_games: number of games
    """

    def __init__(self, config: AuctionConfig, n_games: int) -> None:
        cfg = self.config = config
        n, B = cfg.n_bidders, n_games
        self.n, self.B = n, B
        self.fp = cfg.mechanism == "first_price"
        self.period = cfg.game_length  # the original's interval T (games last T + 1 steps after the first)
        self.window = cfg.game_length + 1  # payment window [s - T, s]
        self.loc = np.ascontiguousarray(np.broadcast_to(cfg.thresholds[:, None], (n, B)))
        self.cols = np.arange(B)

    # ------------------------------------------------------------------ state
    def reset(self, state: EngineState) -> None:
        """Start the games of ``state`` (the original's own state emptied)."""
        n, B = self.n, self.B
        self.service_left = np.zeros((n, B))  # steps of service left, counted down at the end of a step
        self.queue = np.full((n, B), -1, dtype=np.int64)  # seat at each list position
        self.qlen = np.zeros(B, dtype=np.int64)
        self.pending = np.zeros((n, B), dtype=bool)
        self.bid_price = np.zeros((n, B))
        self.bid_dur = np.zeros((n, B))
        self.created = np.full((n, B), -1, dtype=np.int64)
        self.retained = np.zeros((n, B))  # X_m: sum of each seat's retained payments
        self.ring_seat = np.full((self.window, B), -1, dtype=np.int64)  # winner per step, last T + 1 steps
        self.ring_pay = np.zeros((self.window, B))
        # Look-ahead of step 0's bookkeeping: the game counter (state.step_in_game) is incremented before the
        # first decision.
        state.step_in_game[:] = 1.0

    def pending_views(self) -> tuple[np.ndarray, np.ndarray]:
        """``(pending, pending_created)`` as ``(n_games, n_bidders)`` arrays (created -1 where not pending)."""
        return self.pending.T.copy(), np.where(self.pending, self.created, -1).T

    # ------------------------------------------------------------------ step
    def step(
        self, state: EngineState, actions: np.ndarray, mask: np.ndarray | None, rng: np.random.Generator
    ) -> dict[str, np.ndarray]:
        """One step of the games selected by ``mask`` (``None``: all); inactive games keep their state (their
        pending bids are neither resolved nor carried over) and book nothing.

        :param state: the games, updated in place (``free`` replaced)
        :param actions: ``(B, n, 3)`` engine actions, finite where a free seat of an active game reads them
        :param mask: ``(B,)`` bool, the active games
        :param rng: the engine's generator
        :return: the step's result fields but ``obs`` and ``values``
        """
        cfg = self.config
        n, B = self.n, self.B
        cols = self.cols
        s = state.clock.astype(np.int64)  # per game: the step being played, in the game's own clock
        step_inc: int | np.ndarray = 1 if mask is None else mask

        # Decisions of the free seats: alpha and price clipped (no reserve check); ignored rows may hold anything.
        act = np.where(np.isfinite(actions), actions, 0.0).T
        alpha = np.clip(act[0], 0.0, 1.0)
        price = np.clip(act[1], cfg.min_price, cfg.max_price)
        free = state.free.T if mask is None else state.free.T & mask
        # Drawn for every game (inactive ones included, then unused): the stream does not depend on the mask.
        theta = truncated_normal(rng, self.loc, THRESHOLD_SCALE)
        submit = free & (alpha >= theta)
        backoff = free & ~submit
        dur = np.floor(cfg.max_duration * alpha) if self.fp else np.full((n, B), float(cfg.fixed_duration))
        self.bid_price = np.where(submit, price, self.bid_price)
        self.bid_dur = np.where(submit, dur, self.bid_dur)
        self.created = np.where(submit, s, self.created)
        self.pending |= submit
        # Append the new bids in seat order after the carried-over ones.
        position = self.qlen[None, :] + np.cumsum(submit, axis=0) - 1
        seats, games = np.nonzero(submit)
        self.queue[position[seats, games], games] = seats
        self.qlen = self.qlen + np.add.reduce(submit, axis=0)

        # Broker: statistics as seen at allocation, winner over the whole list (inactive games: empty list).
        qlen = self.qlen if mask is None else self.qlen * mask
        n_submitted = qlen.astype(np.float64)
        n_active = np.add.reduce(self.service_left > 0, axis=0).astype(np.float64)
        q_safe = np.where(self.queue >= 0, self.queue, 0)
        q_price = self.bid_price[q_safe, cols]
        q_dur = self.bid_dur[q_safe, cols]
        if self.fp:
            win_pos = fp_champion(q_price, q_dur, qlen)
            second = np.full(B, np.nan)
        else:
            win_pos, second = sp_champion(q_price, qlen, rng)
        positions = np.arange(n)[:, None]
        in_list = positions < qlen
        resolved_pos = in_list & (positions % 2 == 0)
        activated = (win_pos >= 0) & (win_pos % 2 == 0)
        safe_pos = np.maximum(win_pos, 0)
        w_seat = np.where(activated, self.queue[safe_pos, cols], -1)
        w_price = q_price[safe_pos, cols]
        w_dur = q_dur[safe_pos, cols]
        if self.fp:
            payment = w_price * w_dur
            clearing = w_price
        else:
            second = np.where(second < 0, w_price * w_dur, second)
            payment = (w_price - second) * w_dur
            clearing = second
        payment = np.where(activated, payment, 0.0)

        # Seats resolved this step, and the winner.
        resolved = np.zeros((n, B), dtype=bool)
        r_pos, r_game = np.nonzero(resolved_pos)
        resolved[self.queue[r_pos, r_game], r_game] = True
        won = np.zeros((n, B), dtype=bool)
        won[w_seat[activated], cols[activated]] = True
        lost = resolved & ~won
        self.pending &= ~resolved
        # Carry-over: odd positions move to the front, in order.
        new_queue = np.full((n, B), -1, dtype=np.int64)
        carried = self.queue[1::2]
        new_queue[: carried.shape[0]] = np.where(positions[1::2] < qlen, carried, -1)
        if mask is None:
            self.queue = new_queue
            self.qlen = qlen // 2
        else:  # inactive games keep their list
            self.queue = np.where(mask, new_queue, self.queue)
            self.qlen = np.where(mask, qlen // 2, self.qlen)

        # Jain window: prune the winner's entries older than s - T, then append (only when it wins).
        slot = s % self.window
        if mask is None:
            self.ring_seat[slot, cols] = -1
            self.ring_pay[slot, cols] = 0.0
        else:
            self.ring_seat[slot[mask], cols[mask]] = -1
            self.ring_pay[slot[mask], cols[mask]] = 0.0
        if activated.any():
            gw = cols[activated]
            mine = self.ring_seat[:, gw] == w_seat[gw]
            self.retained[w_seat[gw], gw] = (
                np.add.reduce(np.where(mine, self.ring_pay[:, gw], 0.0), axis=0) + payment[gw]
            )
            self.ring_seat[slot[gw], gw] = w_seat[gw]
            self.ring_pay[slot[gw], gw] = payment[gw]

        # Payoffs: winner's payment, losers' joining cost, entry cost of resolved bids, carrying cost for all.
        payoff = np.full((n, B), -cfg.carrying_cost)
        if mask is not None:
            payoff *= mask  # inactive games book nothing
        payoff -= lost * cfg.joining_cost
        if cfg.entry_cost:
            payoff -= resolved * cfg.entry_cost
        if cfg.backoff_cost:
            payoff -= backoff * cfg.backoff_cost
        pay_seat = won * payment[None, :]
        payoff += pay_seat
        # Service: activated at s with duration d -> released at s + d + 1 (c0 = d + 1, decremented below).
        self.service_left = np.where(won, w_dur[None, :] + 1.0, self.service_left)

        # Look-ahead: bookkeeping of step s + 1 (bankruptcy, counter, game end), then the service countdown.
        reserve = state.reserve.T
        new_reserve = reserve + payoff
        counter = state.step_in_game
        counter += step_inc
        ended = counter > self.period  # (B,)
        any_ended = bool(ended.any())
        bankrupt = new_reserve <= 0.0
        any_bankrupt = bool(bankrupt.any())
        if any_bankrupt and cfg.bankruptcy_penalty:
            payoff -= bankrupt * cfg.bankruptcy_penalty
            new_reserve = np.where(bankrupt, reserve + payoff, new_reserve)
        game_acc = state.game_payoff.T  # only needed (and kept) with an unlimited reserve
        if cfg.unlimited_reserve:
            game_acc += payoff
        over = bankrupt | ended if any_ended else bankrupt
        game_over = over if (any_ended or any_bankrupt) else np.zeros((n, B), dtype=bool)
        game_payoff, refill = np.full((n, B), np.nan), np.zeros((n, B))
        if any_ended or any_bankrupt:
            if not cfg.unlimited_reserve:  # the original's G: savings above the initial reserve
                game_payoff = np.where(over, new_reserve - cfg.initial_reserve, np.nan)
                refill = np.where(over, cfg.initial_reserve - new_reserve, 0.0)
            else:  # unlimited reserve (no bankruptcy, no refill): the payoff cumulated over the game
                game_payoff = np.where(over, game_acc, np.nan)
                game_acc *= ~over
        new_reserve += refill
        np.copyto(reserve, new_reserve)
        game_end = np.zeros(B, dtype=bool)
        jain = np.full(B, np.nan)
        extrinsic = np.full((n, B), np.nan)
        if any_ended:
            counter[ended] = 0.0
            game_end = ended
            jain = original_jain_index(self.retained, axis=0, empty_value=cfg.jain_empty_value)
            jain = np.where(ended, jain, np.nan)
        if cfg.extrinsic_signal == "payoff":
            extrinsic = game_payoff
        elif any_ended:
            extrinsic = np.repeat(jain[None, :], n, axis=0)
        self.service_left = np.maximum(self.service_left - step_inc, 0.0)
        free_next = ~self.pending & (self.service_left == 0.0)
        state.free = np.ascontiguousarray(free_next.T)

        # Observation features (the original's broker numbers are those of this allocation).
        since = state.since.T
        since *= ~free
        since += payoff
        game = state.market
        if mask is None:
            game[0] = n_submitted
            game[1] = n_active
        else:  # an inactive game keeps its broker numbers
            game[0] = np.where(mask, n_submitted, game[0])
            game[1] = np.where(mask, n_active, game[1])
        game[2] = np.where(activated, w_price, game[2])
        game[3] = np.where(activated, w_dur, game[3])
        state.clock[:] += step_inc
        return {
            "payoff": payoff.T,
            "refill": refill.T,
            "free": state.free,
            "participated": submit.T,
            "won": won.T,
            "backed_off": backoff.T,
            "price": np.where(submit, price, np.nan).T,
            "payment": pay_seat.T,
            "bankrupt": bankrupt.T,
            "game_over": game_over.T,
            "game_payoff": game_payoff.T,
            "extrinsic": extrinsic.T,
            "game_end": game_end,
            "jain": jain,
            "clearing_price": np.where(activated, clearing, np.nan),
            "winner": w_seat,
        }
