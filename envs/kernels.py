"""The paper rules and textbook mode as compiled loops over games and seats (``docs/rules.md`` §1-2, §8).

:func:`paper_step` plays one step of every active game, in the order of the rules: free seats decide, actions
are clipped, seats submit or back off, eligibility, scores, the winner (uniform tie-break), the payment, payoffs
and costs, occupancy, reserves and bankruptcy, the game end and its signal, then the observation. It reads and
writes the rows of :class:`~sb3_draco.envs.state.EngineState` and fills the result rows the caller allocated.

Random numbers stay with the engine's numpy ``Generator``: the step returns :data:`NEED_KEYS` before changing
anything when a game has a tie and no tie-break keys were passed, and :data:`NEED_VALUES` when textbook mode
needs the next private values; the caller draws them (keys first, as the rules use them) and calls again. A
custom Python scoring rule is scored by the caller (:func:`bids` gives it the clipped bids; :func:`winners` the
runner-up for its critical price), its scores and payments passed in.

The inputs were checked by the caller (:func:`first_bad_action`): no kernel sees a NaN or inf it would read.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sb3_draco.envs.state import (
    BACKOFF_END,
    BIDS,
    CLOCK,
    GAME_PAYOFF,
    LAST_DURATION,
    LAST_PRICE,
    OCCUPIED,
    PAID,
    RESERVE,
    SERVICE_END,
    SINCE,
    STEP_IN_GAME,
)

# Entries of the rule parameters (``params``, float64; flags are 0/1).
(FORWARD, SECOND_PRICE, TEXTBOOK, DURATION_ACTION, RULE, MIN_PRICE, MAX_PRICE, MAX_DURATION, FIXED_DURATION) = range(9)
(HAS_RESERVE_PRICE, RESERVE_PRICE, ALONE_PRICE, FINITE_RESERVE, INITIAL_RESERVE) = range(9, 14)
(COST_IDLE, COST_PARTICIPANT, COST_WIN, BACKOFF_COST, PENALTY, MAX_BACKOFF) = range(14, 20)
(GAME_LENGTH, HORIZON, JAIN_EMPTY, FAIRNESS, OWN_COST) = range(20, 25)
N_PARAMS = 25
# Built-in scoring rules (``params[RULE]``); CUSTOM: the caller passes the scores.
PRICE_RULE, DURATION_PER_PRICE_RULE, CUSTOM_RULE = 0, 1, 2
# Rows of the per-seat results: float64 and bool.
PAYOFF, REFILL, PRICE, PAYMENT, GAME_OVER_PAYOFF, EXTRINSIC = range(6)
FREE, PARTICIPATED, WON, BACKED_OFF, BANKRUPT, GAME_OVER = range(6)
# Rows of the per-game float64 results.
CLEARING_PRICE, JAIN = range(2)
# What paper_step returns.
DONE, NEED_KEYS, NEED_VALUES = range(3)
# duration_per_price divides by the price; a price 0 (textbook min_price=0) is scored at this floor instead.
PRICE_FLOOR = 1e-12

_jit = numba.njit(cache=True)


@_jit
def first_bad_action(actions: np.ndarray, free: np.ndarray, active: np.ndarray, n_read: int) -> int:
    """Flat index into ``actions`` of the first NaN/inf that a free seat of an active game would read, or -1."""
    n_games, n = free.shape
    for b in range(n_games):
        if active[b]:
            for m in range(n):
                if free[b, m]:
                    for c in range(n_read):
                        if not math.isfinite(actions[b, m, c]):
                            return (b * n + m) * actions.shape[2] + c
    return -1


@_jit
def _clip(x: float, lo: float, hi: float) -> float:
    # np.clip's order of comparisons (a value equal to a bound, signed zeros included, becomes the bound).
    x = x if x > lo else lo
    return x if x < hi else hi


@_jit
def _duration(actions: np.ndarray, b: int, m: int, params: np.ndarray) -> float:
    if params[DURATION_ACTION]:
        return np.rint(_clip(actions[b, m, 2], 1.0, params[MAX_DURATION]))
    return params[FIXED_DURATION]


@_jit
def _bids(b, actions, free, reserve, thresholds, params, out_f, out_b) -> None:  # type: ignore[no-untyped-def]
    """§1.1-1.3: the free seats decide; clipped actions; submit (price kept) or back off."""
    for m in range(free.shape[1]):
        submit = backoff = False
        price = np.nan
        if free[b, m]:
            alpha = _clip(actions[b, m, 0], 0.0, 1.0)
            price = _clip(actions[b, m, 1], params[MIN_PRICE], params[MAX_PRICE])
            if params[FINITE_RESERVE] and reserve[b, m] < price:  # a bid is at most the reserve
                price = reserve[b, m]
            submit = alpha >= thresholds[m]
            backoff = not submit
            if backoff:
                price = np.nan
        out_b[PARTICIPATED, b, m] = submit
        out_b[BACKED_OFF, b, m] = backoff
        out_f[PRICE, b, m] = price


@_jit
def _eligible(price: float, params: np.ndarray) -> bool:
    """§1.4: a submitted bid (price not NaN) on the right side of the reserve price."""
    if price != price:
        return False
    if not params[HAS_RESERVE_PRICE]:
        return True
    return price >= params[RESERVE_PRICE] if params[FORWARD] else price <= params[RESERVE_PRICE]


@_jit
def _seat_score(b, m, actions, price, scores, params):  # type: ignore[no-untyped-def]
    """§3: the score of an eligible seat (higher wins), -inf for the others."""
    p = price[b, m]
    if not _eligible(p, params):
        return -np.inf
    if params[RULE] == CUSTOM_RULE:
        return scores[b, m]
    if params[RULE] == PRICE_RULE:
        return p if params[FORWARD] else -p
    d = _duration(actions, b, m, params)
    if params[FORWARD]:
        return p * d
    return d / (p if p >= PRICE_FLOOR else PRICE_FLOOR)


@_jit
def _winner(b, actions, price, scores, keys, params):  # type: ignore[no-untyped-def]
    """§1.5: ``(winner, runner-up score)``: winner -1 without an eligible finite score (an eligible NaN score
    leaves the game without a winner), -2 for a tie when no ``keys`` were passed; the tied seat with the
    largest key wins."""
    n = price.shape[1]
    best, n_best = -np.inf, 0
    for m in range(n):
        s = _seat_score(b, m, actions, price, scores, params)
        if s != s:
            return -1, -np.inf
        if s > best:
            best, n_best = s, 1
        elif s == best and best > -np.inf:
            n_best += 1
    if n_best == 0:
        return -1, -np.inf
    if n_best > 1 and keys.size == 0:
        return -2, -np.inf
    w, top_key = -1, 0.0
    for m in range(n):
        if _seat_score(b, m, actions, price, scores, params) == best:
            key = keys[m, b] + 1.0 if n_best > 1 else 1.0
            if w < 0 or key > top_key:
                w, top_key = m, key
    second = -np.inf
    for m in range(n):
        if m != w:
            s = _seat_score(b, m, actions, price, scores, params)
            second = second if second >= s else s
    return w, second


@_jit
def _clearing_price(bid: float, duration: float, second: float, critical: float, params: np.ndarray) -> float:
    """§1.6: first price the bid; second price the critical price of the runner-up's score."""
    if not params[SECOND_PRICE]:
        return bid
    forward = params[FORWARD]
    if second == -np.inf:
        p = params[ALONE_PRICE]
    elif params[RULE] == CUSTOM_RULE:
        p = critical
    elif params[RULE] == PRICE_RULE:
        p = second if forward else -second
    else:
        p = second / (duration if duration >= 1.0 else 1.0) if forward else duration / second
    if params[HAS_RESERVE_PRICE]:
        r = params[RESERVE_PRICE]
        p = (p if p >= r else r) if forward else (p if p <= r else r)
    return p


@_jit
def _jain(paid: np.ndarray, b: int, empty_value: float) -> float:
    """§1.11: ``(sum X)^2 / (n sum X^2)`` of the game's payments, as metrics.jain_index computes it."""
    n = paid.shape[1]
    top = 0.0
    for m in range(n):
        top = max(top, paid[b, m])
    if top == 0.0:
        return empty_value
    s = s2 = 0.0
    for m in range(n):
        x = paid[b, m] / top
        s += x
        s2 += x * x
    return _clip(s * s / (n * s2), 1.0 / n, 1.0)


@_jit
def _settle(b, actions, scores, keys, critical, thresholds, params, seats, games, free, values, out_f, out_b, out_g, game_end):  # type: ignore[no-untyped-def]
    """§1.5-1.11 for game ``b``, after :func:`_bids`."""
    n = free.shape[1]
    price = out_f[PRICE]
    w, second = _winner(b, actions, price, scores, keys, params)
    s_next = games[CLOCK, b] + 1.0  # release steps are in the game's own clock
    t_next = games[STEP_IN_GAME, b] + 1.0
    ended = t_next >= params[GAME_LENGTH]

    # §1.6-1.7: the winner's payment and payoff term.
    win_term = payment = clearing = duration = np.nan
    if w >= 0:
        duration = _duration(actions, b, w, params)
        clearing = _clearing_price(price[b, w], duration, second, critical[b], params)
        if params[TEXTBOOK]:
            payment = clearing
            win_term = values[b, w] - clearing if params[FORWARD] else clearing - values[b, w]
        elif params[FORWARD]:
            payment = clearing * duration
            win_term = (price[b, w] - clearing) * duration
        else:
            payment = clearing * duration
            win_term = payment
        win_term -= params[COST_WIN]
    out_g[CLEARING_PRICE, b] = clearing
    out_g[JAIN, b] = np.nan

    # §1.7-1.9 per seat: payoff, money, occupancy and backoff, bankruptcy.
    n_bids = n_busy = 0.0
    for m in range(n):
        submitted, backed_off = out_b[PARTICIPATED, b, m], out_b[BACKED_OFF, b, m]
        u = params[COST_PARTICIPANT] if submitted else params[COST_IDLE]
        if backed_off:
            u -= params[BACKOFF_COST]
        out_f[PAYMENT, b, m] = 0.0
        if m == w:
            u += win_term
            out_f[PAYMENT, b, m] = payment
            seats[PAID, b, m] += payment
            seats[SERVICE_END, b, m] = duration + s_next
        if backed_off:  # k = max(1, ceil(K (thr - alpha) / thr)) steps, this one included
            k_less_one = np.floor(
                _clip(actions[b, m, 0], 0.0, 1.0) * (params[MAX_BACKOFF] / max(thresholds[m], 1e-300))
                + (1.0 - params[MAX_BACKOFF])
            )
            seats[BACKOFF_END, b, m] = s_next - k_less_one
        since_kept = seats[SINCE, b, m] * (0.0 if free[b, m] else 1.0)  # reset where the seat decided
        reserve = seats[RESERVE, b, m] + u if params[FINITE_RESERVE] else seats[RESERVE, b, m]
        bankrupt = params[FINITE_RESERVE] and reserve <= 0.0
        if bankrupt:
            u -= params[PENALTY]
            reserve = seats[RESERVE, b, m] + u
        game_payoff = seats[GAME_PAYOFF, b, m] + u
        refill = 0.0
        if ended or bankrupt:
            if params[FINITE_RESERVE]:
                refill = params[INITIAL_RESERVE] - reserve
                reserve += refill
            seats[SERVICE_END, b, m] = seats[BACKOFF_END, b, m] = 0.0
        seats[RESERVE, b, m] = reserve
        seats[SINCE, b, m] = 0.0 if ended else since_kept + u
        seats[GAME_PAYOFF, b, m] = 0.0 if ended or bankrupt else game_payoff
        out_f[PAYOFF, b, m] = u
        out_f[REFILL, b, m] = refill
        out_f[GAME_OVER_PAYOFF, b, m] = game_payoff if ended or bankrupt else np.nan
        out_b[BANKRUPT, b, m] = bankrupt
        out_b[GAME_OVER, b, m] = ended or bankrupt
        out_b[WON, b, m] = m == w
        is_free = max(seats[SERVICE_END, b, m], seats[BACKOFF_END, b, m]) <= s_next
        out_b[FREE, b, m] = is_free
        n_bids += submitted
        n_busy += not is_free

    # §1.10-1.11: the game end restarts the game; the signal.
    jain = np.nan
    if ended:
        jain = _jain(seats[PAID], b, params[JAIN_EMPTY])
        out_g[JAIN, b] = jain
        seats[PAID, b, :] = 0.0
    for m in range(n):
        if params[FAIRNESS]:
            out_f[EXTRINSIC, b, m] = jain
        else:
            out_f[EXTRINSIC, b, m] = out_f[GAME_OVER_PAYOFF, b, m]
    game_end[b] = ended
    games[CLOCK, b] = s_next
    games[STEP_IN_GAME, b] = 0.0 if ended else t_next
    if ended:
        games[BIDS : LAST_DURATION + 1, b] = 0.0
    else:
        games[BIDS, b], games[OCCUPIED, b] = n_bids, n_busy
        if w >= 0:
            games[LAST_PRICE, b], games[LAST_DURATION, b] = clearing, duration
    return w


@_jit
def _idle(b, free, out_f, out_b, out_g, game_end) -> None:  # type: ignore[no-untyped-def]
    """§8: an inactive game reports that nothing happened."""
    for m in range(free.shape[1]):
        out_f[:, b, m] = 0.0
        out_f[PRICE, b, m] = out_f[GAME_OVER_PAYOFF, b, m] = out_f[EXTRINSIC, b, m] = np.nan
        out_b[:, b, m] = False
        out_b[FREE, b, m] = free[b, m]
    out_g[:, b] = np.nan
    game_end[b] = False


@_jit
def observe(seats, games, free, values, params, scale, obs) -> None:  # type: ignore[no-untyped-def]
    """§4: the normalised features of every seat (``obs``: float32 ``(B, n, F)``)."""
    n_games, n = free.shape
    for b in range(n_games):
        steps_left = params[HORIZON] - games[STEP_IN_GAME, b]
        for m in range(n):
            f = obs[b, m]
            f[0] = seats[RESERVE, b, m] * scale[0] if params[FINITE_RESERVE] else 0.0
            f[1] = values[b, m] * scale[1] if params[TEXTBOOK] else 0.0
            f[2] = params[OWN_COST] * scale[2]
            f[3] = scale[3]
            for k in range(4):
                f[4 + k] = games[BIDS + k, b] * scale[4 + k]
            f[8] = seats[SINCE, b, m] * scale[8]
            f[9] = 0.0 if free[b, m] else 1.0
            f[10] = steps_left * scale[10]


@_jit
def bids(actions, free, active, reserve, thresholds, params, out_f, out_b, durations) -> None:  # type: ignore[no-untyped-def]
    """The clipped bids of the active games (price NaN where not submitted) and every seat's duration."""
    for b in range(free.shape[0]):
        if active[b]:
            _bids(b, actions, free, reserve, thresholds, params, out_f, out_b)
            for m in range(free.shape[1]):
                durations[b, m] = _duration(actions, b, m, params)


@_jit
def winners(actions, active, price, scores, keys, params, winner, second) -> bool:  # type: ignore[no-untyped-def]
    """Winner and runner-up score of every active game (-1, -inf elsewhere); False if a tie needs keys."""
    for b in range(price.shape[0]):
        winner[b], second[b] = -1, -np.inf
        if active[b]:
            w, s = _winner(b, actions, price, scores, keys, params)
            if w == -2:
                return False
            winner[b], second[b] = w, s
    return True


@_jit
def paper_step(actions, active, scores, keys, next_values, critical, thresholds, params, scale, seats, games, free, values, out_f, out_b, out_g, game_end, winner, obs) -> int:  # type: ignore[no-untyped-def]
    """One step of the active games (see the module docstring); returns DONE, NEED_KEYS or NEED_VALUES."""
    n_games = free.shape[0]
    for b in range(n_games):
        if active[b]:
            _bids(b, actions, free, seats[RESERVE], thresholds, params, out_f, out_b)
    if keys.size == 0:
        for b in range(n_games):
            if active[b] and _winner(b, actions, out_f[PRICE], scores, keys, params)[0] == -2:
                return NEED_KEYS
    if params[TEXTBOOK] and next_values.size == 0:
        return NEED_VALUES
    for b in range(n_games):
        if active[b]:
            winner[b] = _settle(
                b, actions, scores, keys, critical, thresholds, params, seats, games, free, values, out_f, out_b, out_g, game_end
            )
        else:
            winner[b] = -1
            _idle(b, free, out_f, out_b, out_g, game_end)
        if params[TEXTBOOK] and not active[b]:
            next_values[b] = values[b]
    new_free = out_b[FREE]
    observe(seats, games, new_free, next_values if params[TEXTBOOK] else values, params, scale, obs)
    return DONE
