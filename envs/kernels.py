"""The paper rules and textbook mode as compiled loops over games and seats (``docs/rules.md`` §1-2, §8).

:func:`paper_step` plays one step of every active game, top to bottom in the order of the rules: free seats
decide, actions are clipped, seats submit or back off, eligibility, scores, the winner (uniform tie-break), the
payment, payoffs and costs, occupancy, reserves and bankruptcy, the game end and its signal, and the observation.
It reads and writes the rows of :class:`~sb3_draco.envs.state.EngineState` and writes the active games' rows of
the result arrays, which the caller passes filled with "nothing happened" (and the previous observation).

The step asks for what it does not compute itself and returns before it changes anything: :data:`NEED_SCORES`
(a custom Python scoring rule: the caller scores the clipped bids), :data:`NEED_KEYS` (a game has a tie: one
uniform key per seat of every game from the engine's ``Generator``), :data:`NEED_PRICES` (a custom rule under
second price: the critical prices of the runner-up scores) and :data:`NEED_VALUES` (textbook mode: the next
private values). The caller provides them and calls again, so the random stream is drawn in the order of the
rules. The caller has checked the actions (:func:`first_bad_action`): no step reads a NaN or inf.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sb3_draco.envs.mechanisms import PRICE_FLOOR
from sb3_draco.envs.observation import N_FEATURES
from sb3_draco.envs.state import (
    BACKOFF_END,
    BIDS,
    CLOCK,
    DURATION,
    GAME_PAYOFF,
    LAST_DURATION,
    LAST_PRICE,
    OCCUPIED,
    PAID,
    RESERVE,
    RUNNER_UP,
    SERVICE_END,
    SINCE,
    STEP_IN_GAME,
)

# Entries of the rule parameters (``params``, float64; flags are 0 or 1).
(
    FORWARD,
    SECOND_PRICE,
    TEXTBOOK,
    DURATION_ACTION,
    RULE,
    MIN_PRICE,
    MAX_PRICE,
    MAX_DURATION,
    FIXED_DURATION,
) = range(9)
(HAS_RESERVE_PRICE, RESERVE_PRICE, ALONE_PRICE, FINITE_RESERVE, INITIAL_RESERVE) = range(9, 14)
(COST_IDLE, COST_PARTICIPANT, COST_WIN, BACKOFF_COST, PENALTY, MAX_BACKOFF) = range(14, 20)
(GAME_LENGTH, HORIZON, JAIN_EMPTY, FAIRNESS, OWN_COST) = range(20, 25)
# Then the observation's feature scales and the seats' backoff thresholds.
SCALE = 25
THRESHOLDS = SCALE + N_FEATURES
# Scoring rules (``params[RULE]``); CUSTOM_RULE: a Python rule, scored by the caller.
PRICE_RULE, DURATION_PER_PRICE_RULE, CUSTOM_RULE = 0, 1, 2
# Rows of the per-seat results: float64, then bool.
PAYOFF, REFILL, PRICE, PAYMENT, GAME_OVER_PAYOFF, EXTRINSIC = range(6)
FREE, PARTICIPATED, WON, BACKED_OFF, BANKRUPT, GAME_OVER = range(6)
# Rows of the per-game float64 results.
CLEARING_PRICE, JAIN = range(2)
# What paper_step returns.
DONE, NEED_SCORES, NEED_KEYS, NEED_PRICES, NEED_VALUES = range(5)

# Helpers take numbers, not arrays: a call with arrays counts references to them, which costs more than a rule.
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
    x = x if x > lo else lo
    return x if x < hi else hi


@_jit
def _eligible(price: float, has_reserve_price: bool, reserve_price: float, forward: bool) -> bool:
    """§1.4: a submitted bid (its price is not NaN) on the right side of the reserve price."""
    if price != price:
        return False
    if not has_reserve_price:
        return True
    return price >= reserve_price if forward else price <= reserve_price


@_jit
def _score(price: float, duration: float, rule: float, forward: bool) -> float:
    """§3 for the built-in rules: higher wins."""
    if rule == PRICE_RULE:
        return price if forward else -price
    if forward:
        return price * duration
    return duration / (price if price >= PRICE_FLOOR else PRICE_FLOOR)


@_jit
def _critical_price(second: float, duration: float, rule: float, forward: bool) -> float:
    """§3: the price at which a bid of ``duration`` reaches the runner-up's score ``second``."""
    if rule == PRICE_RULE:
        return second if forward else -second
    if forward:
        return second / (duration if duration >= 1.0 else 1.0)
    return duration / second


@_jit
def paper_step(  # type: ignore[no-untyped-def]
    actions, active, scores, keys, critical, next_values, params,
    seats, games, free, values, out_f, out_b, out_g, game_end, winner, obs,
) -> int:  # fmt: skip
    """One step of the active games (see the module docstring): DONE, or what the step needs first."""
    n_games, n = free.shape
    durations, runner_up = seats[DURATION], games[RUNNER_UP]
    forward, rule = params[FORWARD] != 0.0, params[RULE]
    finite_reserve = params[FINITE_RESERVE] != 0.0
    has_reserve_price, r = params[HAS_RESERVE_PRICE] != 0.0, params[RESERVE_PRICE]

    # 1-4. Free seats decide; clipped actions; submit (the price is kept) or back off; eligibility and score.
    best = np.full(n_games, -np.inf)
    n_best = np.zeros(n_games, dtype=np.int64)
    for b in range(n_games):
        if not active[b]:
            continue
        for m in range(n):
            submit = backed_off = False
            price = np.nan
            durations[b, m] = params[FIXED_DURATION]
            if free[b, m]:
                alpha = _clip(actions[b, m, 0], 0.0, 1.0)
                price = _clip(actions[b, m, 1], params[MIN_PRICE], params[MAX_PRICE])
                if finite_reserve and seats[RESERVE, b, m] < price:  # a bid is at most the reserve
                    price = seats[RESERVE, b, m]
                if params[DURATION_ACTION]:
                    durations[b, m] = np.rint(_clip(actions[b, m, 2], 1.0, params[MAX_DURATION]))
                submit = alpha >= params[THRESHOLDS + m]
                backed_off = not submit
                if backed_off:
                    price = np.nan
            out_b[PARTICIPATED, b, m] = submit
            out_b[BACKED_OFF, b, m] = backed_off
            out_f[PRICE, b, m] = price
            if not _eligible(price, has_reserve_price, r, forward):
                continue
            if rule == CUSTOM_RULE:
                if scores.size == 0:
                    continue
                s = scores[b, m]
            else:
                s = _score(price, durations[b, m], rule, forward)
            if s != s or best[b] != best[b]:  # an eligible NaN score: no winner in this game
                best[b] = np.nan
            elif s > best[b]:
                best[b], n_best[b] = s, 1
            elif s == best[b] and s > -np.inf:
                n_best[b] += 1
    if rule == CUSTOM_RULE and scores.size == 0:
        return NEED_SCORES
    if keys.size == 0:
        for b in range(n_games):
            if n_best[b] > 1 and best[b] == best[b]:
                return NEED_KEYS

    # 5. Winner: the best eligible score; among tied seats, the one with the largest key. Runner-up score.
    for b in range(n_games):
        winner[b], runner_up[b] = -1, -np.inf
        if n_best[b] == 0 or best[b] != best[b]:
            continue
        top_key = 0.0
        for m in range(n):
            price = out_f[PRICE, b, m]
            if not _eligible(price, has_reserve_price, r, forward):
                continue
            s = scores[b, m] if rule == CUSTOM_RULE else _score(price, durations[b, m], rule, forward)
            key = keys[m, b] + 1.0 if n_best[b] > 1 else 1.0
            if s == best[b] and (winner[b] < 0 or key > top_key):
                if winner[b] >= 0:
                    runner_up[b] = s
                winner[b], top_key = m, key
            else:
                runner_up[b] = runner_up[b] if runner_up[b] >= s else s
    if rule == CUSTOM_RULE and params[SECOND_PRICE] and critical.size == 0:
        return NEED_PRICES
    if params[TEXTBOOK] and next_values.size == 0:
        return NEED_VALUES

    for b in range(n_games):
        if not active[b]:  # §8: nothing happens (the caller's result rows say so), its values stay in force
            if params[TEXTBOOK]:
                for m in range(n):
                    next_values[b, m] = values[b, m]
            continue
        w = winner[b]
        s_next = games[CLOCK, b] + 1.0  # release steps are in the game's own clock
        t_next = games[STEP_IN_GAME, b] + 1.0
        ended = t_next >= params[GAME_LENGTH]

        # 6. Payment per unit of duration: first price the bid; second price the critical price of the
        # runner-up's score (alone: the reserve price, or 0 forward and max_price reverse).
        clearing = payment = win_term = duration = np.nan
        if w >= 0:
            duration = durations[b, w]
            clearing = out_f[PRICE, b, w]
            if params[SECOND_PRICE]:
                if runner_up[b] == -np.inf:
                    clearing = params[ALONE_PRICE]
                elif rule == CUSTOM_RULE:
                    clearing = critical[b]
                else:
                    clearing = _critical_price(runner_up[b], duration, rule, forward)
                if has_reserve_price and not (clearing >= r if forward else clearing <= r):
                    clearing = r  # forward: at least the reserve price; reverse: at most
            # 7. The winner's payoff term, booked on top of a participant's costs.
            if params[TEXTBOOK]:
                payment = clearing
                win_term = values[b, w] - clearing if forward else clearing - values[b, w]
            else:
                payment = clearing * duration
                win_term = (out_f[PRICE, b, w] - clearing) * duration if forward else payment
            win_term -= params[COST_WIN]
        out_g[CLEARING_PRICE, b] = clearing

        # 7-9. Per seat: payoff and costs, money, occupancy and backoff, reserve and bankruptcy.
        n_bids = n_busy = 0.0
        for m in range(n):
            submitted, backed_off = out_b[PARTICIPATED, b, m], out_b[BACKED_OFF, b, m]
            u = params[COST_PARTICIPANT] if submitted else params[COST_IDLE]
            if backed_off:
                u -= params[BACKOFF_COST]
                # k = max(1, ceil(K (thr - alpha) / thr)) steps of backoff, this one included.
                rate = params[MAX_BACKOFF] / max(params[THRESHOLDS + m], 1e-300)
                k_less_one = np.floor(_clip(actions[b, m, 0], 0.0, 1.0) * rate + (1.0 - params[MAX_BACKOFF]))
                seats[BACKOFF_END, b, m] = s_next - k_less_one
            out_f[PAYMENT, b, m] = 0.0
            if m == w:
                u += win_term
                out_f[PAYMENT, b, m] = payment
                seats[PAID, b, m] += payment
                seats[SERVICE_END, b, m] = duration + s_next  # misses the decisions of the next d steps
            since_kept = seats[SINCE, b, m] * (0.0 if free[b, m] else 1.0)  # reset where the seat decided
            reserve = seats[RESERVE, b, m] + u if finite_reserve else seats[RESERVE, b, m]
            bankrupt = finite_reserve and reserve <= 0.0
            if bankrupt:
                u -= params[PENALTY]
                reserve = seats[RESERVE, b, m] + u
            game_payoff = seats[GAME_PAYOFF, b, m] + u
            over = ended or bankrupt
            refill = 0.0
            if over:  # refilled and free
                if finite_reserve:
                    refill = params[INITIAL_RESERVE] - reserve
                    reserve += refill
                seats[SERVICE_END, b, m] = seats[BACKOFF_END, b, m] = 0.0
            seats[RESERVE, b, m] = reserve
            seats[SINCE, b, m] = 0.0 if ended else since_kept + u
            seats[GAME_PAYOFF, b, m] = 0.0 if over else game_payoff
            is_free = max(seats[SERVICE_END, b, m], seats[BACKOFF_END, b, m]) <= s_next
            out_f[PAYOFF, b, m] = u
            out_f[REFILL, b, m] = refill
            out_f[GAME_OVER_PAYOFF, b, m] = game_payoff if over else np.nan
            out_b[FREE, b, m] = is_free
            out_b[WON, b, m] = m == w
            out_b[BANKRUPT, b, m] = bankrupt
            out_b[GAME_OVER, b, m] = over
            n_bids += submitted
            n_busy += not is_free

        # 10. Game end: the Jain index of the game's payments, then everything restarts.
        jain = np.nan
        if ended:
            top = 0.0
            for m in range(n):
                top = max(top, seats[PAID, b, m])
            jain = params[JAIN_EMPTY]
            if top > 0.0:  # as metrics.jain_index: scaled by the largest payment, clipped to [1/n, 1]
                total = squares = 0.0
                for m in range(n):
                    x = seats[PAID, b, m] / top
                    total += x
                    squares += x * x
                jain = _clip(total * total / (n * squares), 1.0 / n, 1.0)
            for m in range(n):
                seats[PAID, b, m] = 0.0
        out_g[JAIN, b] = jain
        game_end[b] = ended
        # 11. Extrinsic signal: the game payoff at a game over, or the Jain index at the game end.
        for m in range(n):
            out_f[EXTRINSIC, b, m] = jain if params[FAIRNESS] else out_f[GAME_OVER_PAYOFF, b, m]

        # Clocks and market memory.
        games[CLOCK, b] = s_next
        games[STEP_IN_GAME, b] = 0.0 if ended else t_next
        if ended:
            games[BIDS, b] = games[OCCUPIED, b] = games[LAST_PRICE, b] = games[LAST_DURATION, b] = 0.0
        else:
            games[BIDS, b], games[OCCUPIED, b] = n_bids, n_busy
            if w >= 0:
                games[LAST_PRICE, b], games[LAST_DURATION, b] = clearing, duration

    observe(seats, games, out_b[FREE], next_values if params[TEXTBOOK] else values, params, active, obs)
    return DONE


@_jit
def observe(seats, games, free, values, params, active, obs) -> None:  # type: ignore[no-untyped-def]
    """§4: the normalised features of every seat of the active games into ``obs`` (float32 ``(B, n, F)``)."""
    n_games, n = free.shape
    finite_reserve, textbook = params[FINITE_RESERVE] != 0.0, params[TEXTBOOK] != 0.0
    for b in range(n_games):
        if not active[b]:
            continue
        steps_left = params[HORIZON] - games[STEP_IN_GAME, b]
        for m in range(n):
            obs[b, m, 0] = seats[RESERVE, b, m] * params[SCALE + 0] if finite_reserve else 0.0
            obs[b, m, 1] = values[b, m] * params[SCALE + 1] if textbook else 0.0
            obs[b, m, 2] = params[OWN_COST] * params[SCALE + 2]
            obs[b, m, 3] = params[SCALE + 3]
            for f in range(4):
                obs[b, m, 4 + f] = games[BIDS + f, b] * params[SCALE + 4 + f]
            obs[b, m, 8] = seats[SINCE, b, m] * params[SCALE + 8]
            obs[b, m, 9] = 0.0 if free[b, m] else 1.0
            obs[b, m, 10] = steps_left * params[SCALE + 10]
