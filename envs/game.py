"""``AuctionGame``: the vectorised engine of the repeated auction over ``n_games`` parallel games.

One commodity per step and game. The engine takes the actions of all seats of all games in semantic units
(``(n_games, n_bidders, 3)``: alpha, price, duration) and returns a :class:`StepResult`. There is no Python loop
over games: every game advances with the same numpy operations. The paper's rules and the textbook mode are
implemented here; ``rules="original"`` delegates the resolution to :mod:`sb3_draco.envs.original_rules`.
See ``docs/architecture.md`` (contract) and ``docs/rules.md`` (the rules, with formulas).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.mechanisms import (
    critical_payment,
    paper_win_payoff,
    resolve_scoring,
    runner_up_score,
    select_winner,
    textbook_win_payoff,
)
from sb3_draco.envs.observation import N_FEATURES, feature_scale

__all__ = ["ACTION_COLUMNS", "AuctionGame", "GameState", "StepResult"]

ACTION_COLUMNS: tuple[str, ...] = ("alpha", "price", "duration")

# Feature rows of the (F, n, B) observation buffer (see observation.FEATURES).
_F_RESERVE, _F_VALUE, _F_COST, _F_SEATS = 0, 1, 2, 3
_F_GAME = slice(4, 8)  # active_bids, occupied_bidders, last_price, last_duration
_F_LAST_PAYOFF, _F_OCCUPIED, _F_TIME = 8, 9, 10


@dataclass(frozen=True)
class StepResult:
    """Outcome of one joint step (all arrays ``(n_games, n_bidders)`` unless noted; see docs/architecture.md).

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

    @classmethod
    def _build(cls, data: dict[str, np.ndarray]) -> StepResult:
        # The generated frozen __init__ costs one object.__setattr__ per field; this is the engine's hot path.
        obj = object.__new__(cls)
        obj.__dict__.update(data)
        return obj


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
    :param pending_created: global step at which the pending bid was created (-1 if none)
    :param global_step: steps since the last ``reset``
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


def _readonly(x: np.ndarray) -> np.ndarray:
    view = x.view()
    view.flags.writeable = False
    return view


def _constant(shape: tuple[int, ...], value: Any, dtype: Any) -> np.ndarray:
    arr = np.full(shape, value, dtype=dtype)
    arr.flags.writeable = False
    return arr


def _jain_fallback(x: np.ndarray, axis: int = -1, empty_value: float = 1.0) -> np.ndarray:
    """Jain index ``(sum x)^2 / (n sum x^2)``; ``empty_value`` where the denominator is 0."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[axis]
    total = x.sum(axis=axis)
    squares = (x * x).sum(axis=axis)
    out = np.full(total.shape, float(empty_value))
    np.divide(total * total, n * squares, out=out, where=squares > 0)
    return out


_JAIN: Callable[..., np.ndarray] | None = None


def jain_index(x: np.ndarray, axis: int = -1, empty_value: float = 1.0) -> np.ndarray:
    """The Jain index of ``sb3_draco.envs.metrics`` when that module exists, else an identical local version."""
    global _JAIN
    if _JAIN is None:
        try:  # resolved lazily (game ends are rare) so that metrics may import the engine without a cycle
            from sb3_draco.envs.metrics import jain_index as metrics_jain
        except ModuleNotFoundError as exc:
            if exc.name != "sb3_draco.envs.metrics":
                raise
            _JAIN = _jain_fallback
        except ImportError:  # metrics exists but is mid-import (cycle) or lacks the function
            return _jain_fallback(x, axis=axis, empty_value=empty_value)
        else:
            _JAIN = metrics_jain
    return np.asarray(_JAIN(x, axis=axis, empty_value=empty_value), dtype=np.float64)


class AuctionGame:
    """Vectorised repeated-auction engine over ``n_games`` independent games of ``config.n_bidders`` seats.

    Internally every per-seat array is seat-major, ``(n_bidders, n_games)``, so that per-game reductions over
    the seats are fast; results are returned as ``(n_games, n_bidders)`` transposed views (not necessarily
    C-contiguous).

    :param config: the game configuration (default: the paper's FP game)
    :param n_games: number of parallel games B (>= 1)
    :param seed: seed of the engine's ``np.random.Generator`` (tie-breaks, private values, original thresholds)
    """

    def __init__(
        self, config: AuctionConfig | None = None, n_games: int = 1, seed: int | None = None
    ) -> None:
        if config is None:
            config = AuctionConfig()
        if not isinstance(config, AuctionConfig):
            raise TypeError(f"AuctionGame: config={config!r} is invalid: must be an AuctionConfig")
        if isinstance(n_games, bool) or not isinstance(n_games, numbers.Integral) or n_games < 1:
            raise ValueError(f"AuctionGame: n_games={n_games!r} is invalid: must be an integer >= 1")
        _check_seed(seed)
        self._config: AuctionConfig = config
        self._n_games: int = int(n_games)
        self._rng: np.random.Generator = np.random.default_rng(seed)
        self._state_cache: GameState | None = None
        self._setup()
        self._original: Any = None
        if config.rules == "original":
            from sb3_draco.envs.original_rules import OriginalRules

            self._original = OriginalRules(self)
        self._init_state()

    # ------------------------------------------------------------------ public API
    @property
    def config(self) -> AuctionConfig:
        """The game configuration."""
        return self._config

    @property
    def n_games(self) -> int:
        """Number of parallel games B."""
        return self._n_games

    @property
    def n_bidders(self) -> int:
        """Number of seats per game."""
        return self._config.n_bidders

    @property
    def action_shape(self) -> tuple[int, int, int]:
        """Shape of the engine action array, ``(n_games, n_bidders, 3)``."""
        return self._action_shape

    @property
    def rng(self) -> np.random.Generator:
        """The engine's generator (tie-breaks, private values, original thresholds)."""
        return self._rng

    @property
    def state(self) -> GameState:
        """Read-only ``(n_games, n_bidders)`` views of the engine state (built once per step, then cached)."""
        cached = self._state_cache
        if cached is None:
            cached = self._state_cache = self._build_state()
        return cached

    def _build_state(self) -> GameState:
        if self._original is not None:
            occ, bo = self._counters[0], np.zeros(self._shape)
            pending, created = self._original.pending_views()
            step_in_game = np.full(self._n_games, self._original.counter, dtype=np.int64)
        else:
            occ = np.maximum(self._release[0] - self._global_step, 0.0)
            bo = np.maximum(self._release[1] - self._global_step, 0.0)
            pending = np.zeros(occ.shape, dtype=bool)
            created = np.full(occ.shape, -1, dtype=np.int64)
            step_in_game = np.full(self._n_games, self._t, dtype=np.int64)
        return GameState(
            reserve=_readonly(self._reserve.T),
            free=_readonly(self._free.T),
            values=_readonly(self._values.T),
            step_in_game=_readonly(step_in_game),
            occupied_left=_readonly(occ.astype(np.int64).T),
            backoff_left=_readonly(bo.astype(np.int64).T),
            pending=_readonly(pending.T),
            pending_created=_readonly(created.T),
            global_step=self._global_step,
        )

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Restart every game (reserves refilled, nothing occupied, step counters 0).

        :param seed: if given, reseed the engine's generator first
        :return: observations ``(n_games, n_bidders, N_FEATURES)`` float32
        """
        if seed is not None:
            _check_seed(seed)
            self._rng = np.random.default_rng(seed)
        self._init_state()
        return self.observe()

    def observe(self) -> np.ndarray:
        """Current observations of every seat: a new float32 ``(n_games, n_bidders, N_FEATURES)`` array (a
        transposed view of a feature-major buffer)."""
        return self._obs.copy().transpose(2, 1, 0)

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every game by one step.

        :param actions: ``(n_games, n_bidders, 3)`` engine actions (alpha, price, duration); rows of seats that
            are not free are ignored (they may hold anything, even NaN)
        :return: the :class:`StepResult`
        """
        act = self._load_actions(actions)
        self._state_cache = None
        if self._original is not None:
            return self._original.step(act)
        return self._step_paper(act)

    # ------------------------------------------------------------------ set-up
    def _setup(self) -> None:
        cfg = self._config
        B, n = self._n_games, cfg.n_bidders
        self._shape = (n, B)  # internal, seat-major
        self._action_shape = (B, n, 3)
        self._cols = np.arange(B)
        self._forward = cfg.forward
        self._textbook = cfg.textbook
        self._finite_reserve = not cfg.unlimited_reserve
        self._dur_action = cfg.duration_rule == "action"
        self._sp = cfg.mechanism == "second_price"
        # Columns a free seat must provide finite: the duration only when it is read.
        self._checked_cols = 3 if (self._dur_action and cfg.rules == "paper") else 2
        self._lo3 = np.array([0.0, cfg.min_price, 1.0])[:, None, None]
        self._hi3 = np.array([1.0, cfg.max_price, float(cfg.max_duration)])[:, None, None]
        self._act = np.empty((3, n, B))
        thr = cfg.thresholds
        self._thr = np.ascontiguousarray(np.broadcast_to(thr[:, None], (n, B)))
        self._backoff_possible = bool((thr > 0).any())
        mbd = float(cfg.max_backoff_duration)
        # Backoff of k = max(1, ceil(mbd * (thr - alpha) / thr)) steps; the engine computes the k - 1 steps left
        # after this one as -floor(alpha * mbd / thr + 1 - mbd), the same number for 0 <= alpha < thr.
        bo_c = np.where(
            thr > 0, mbd / np.maximum(thr, 1e-300), 0.0
        )  # 1e-300: no overflow for tiny thresholds
        self._bo_c = np.ascontiguousarray(np.broadcast_to(bo_c[:, None], (n, B)))
        self._bo_off = 1.0 - mbd
        self._fixed_dur = np.full((n, B), float(cfg.fixed_duration))
        self._rule = resolve_scoring(cfg.scoring, cfg.forward, cfg.mode, cfg.duration_rule)
        if cfg.reserve_price is not None:
            self._alone_price = float(cfg.reserve_price)
        else:
            self._alone_price = 0.0 if cfg.forward else float(cfg.max_price)
        self._cost_idle = -cfg.carrying_cost
        self._cost_submit = -(cfg.carrying_cost + cfg.joining_cost + cfg.entry_cost)
        self._cost_backoff = -(cfg.carrying_cost + cfg.backoff_cost)
        self._cost_win = cfg.carrying_cost + cfg.entry_cost
        self._cost_win_submit = (
            self._cost_win + self._cost_submit
        )  # winner's payoff on top of the submit cost
        self._scale = feature_scale(cfg)
        self._scale_game = self._scale[_F_GAME][:, None]
        # Shared read-only results for the steps where nothing happens (saves allocations on the hot path).
        self._c_false = _constant((n, B), False, bool)
        self._c_nan = _constant((n, B), np.nan, np.float64)
        self._c_zero = _constant((n, B), 0.0, np.float64)
        self._c_false_b = _constant((B,), False, bool)
        self._tmp = np.empty((7, n, B))
        self._c_nan_b = _constant((B,), np.nan, np.float64)

    def _init_state(self) -> None:
        cfg = self._config
        self._state_cache = None
        n, B = self._shape
        # Observation buffer (F, n, B), float32, already normalised; constant rows are written once here.
        scale = self._scale
        self._obs = np.zeros((N_FEATURES, n, B), dtype=np.float32)
        self._obs[_F_COST] = cfg.carrying_cost * scale[_F_COST]
        self._obs[_F_SEATS] = 1.0 * scale[_F_SEATS]
        self._reserve = np.full((n, B), cfg.initial_reserve)
        self._since = np.zeros((n, B))  # payoff accumulated since the seat's previous decision
        self._release = np.zeros((2, n, B))  # paper rules: global step ending [service, backoff]
        self._counters = np.zeros((2, n, B))  # original rules: [service countdown, unused]
        self._free = np.ones((n, B), dtype=bool)
        self._game_acc = np.zeros((n, B))
        self._pay_acc = np.zeros((n, B))
        self._game = np.zeros((4, B))  # active_bids, occupied_bidders, last_price, last_duration
        self._t = 0
        self._global_step = 0
        self._steps_left = float(cfg.game_length)
        self._values = self._draw_values() if self._textbook else self._c_nan
        if self._original is not None:
            self._original.reset()
        self._publish()

    def _publish(self) -> None:
        """Write the normalised dynamic features of the current state into the observation buffer."""
        obs, scale = self._obs, self._scale
        if self._finite_reserve:
            np.multiply(self._reserve, scale[_F_RESERVE], out=obs[_F_RESERVE])
        if self._textbook:
            np.multiply(self._values, scale[_F_VALUE], out=obs[_F_VALUE])
        obs[_F_GAME] = (self._game * self._scale_game)[:, None, :]
        np.multiply(self._since, scale[_F_LAST_PAYOFF], out=obs[_F_LAST_PAYOFF])
        np.logical_not(self._free, out=obs[_F_OCCUPIED])
        obs[_F_TIME] = self._steps_left * scale[_F_TIME]

    def _draw_values(self) -> np.ndarray:
        cfg = self._config
        return self._rng.uniform(cfg.value_low, cfg.value_high, self._shape)

    # ------------------------------------------------------------------ validation
    def _load_actions(self, actions: Any) -> np.ndarray:
        """Check the actions and copy them, seat-major and clipped to the engine ranges, into ``(3, n, B)``."""
        if type(actions) is np.ndarray and actions.dtype == np.float64:
            a = actions
        else:
            kind = getattr(getattr(actions, "dtype", None), "kind", None)
            if kind is not None and kind not in "biuf":
                raise TypeError(
                    f"AuctionGame.step: actions.dtype={actions.dtype} is invalid: must be a real numeric dtype"
                )
            try:
                a = np.asarray(actions, dtype=np.float64)
            except (TypeError, ValueError):
                raise TypeError(
                    f"AuctionGame.step: actions of type {type(actions).__name__} are invalid: must be a numeric "
                    f"array of shape {self._action_shape}"
                ) from None
        if a.shape != self._action_shape:
            raise ValueError(
                f"AuctionGame.step: actions.shape={a.shape} is invalid: expected (n_games, n_bidders, 3) = "
                f"{self._action_shape}"
            )
        act = self._act
        k = self._checked_cols
        # Fast path: one reduction over the whole array detects any NaN/inf (the rare slow path sorts it out).
        if not math.isfinite(np.add.reduce(a, axis=None)):
            np.copyto(act, a.transpose(2, 1, 0))
            bad = ~np.isfinite(a[..., :k]) & self._free.T[..., None]
            if bad.any():
                g, s, c = (int(i) for i in np.argwhere(bad)[0])
                raise ValueError(
                    f"AuctionGame.step: actions[{g}, {s}, {c}] ({ACTION_COLUMNS[c]}) = {a[g, s, c]} is invalid for "
                    f"the free seat {s} of game {g}: must be finite (NaN/inf is only allowed for seats that are "
                    "not free)"
                )
            # Only ignored entries are non-finite: neutralise them so that masked arithmetic stays finite.
            np.copyto(act, 0.0, where=~np.isfinite(act))
            np.maximum(act, self._lo3, out=act)
        else:
            np.maximum(a.transpose(2, 1, 0), self._lo3, out=act)
        np.minimum(act, self._hi3, out=act)
        return act

    # ------------------------------------------------------------------ paper rules / textbook mode
    def _step_paper(self, act: np.ndarray) -> StepResult:
        cfg = self._config
        # act is clipped to the documented ranges: alpha [0, 1], price [min, max], duration [1, max].
        alpha = act[0]
        price = act[1]
        if self._finite_reserve:
            np.minimum(price, self._reserve, out=price)
        if self._dur_action:
            dur = act[2]
            np.rint(dur, out=dur)
        else:
            dur = self._fixed_dur
        free = self._free
        submit = alpha >= self._thr
        submit &= free
        backoff = free ^ submit if self._backoff_possible else self._c_false
        if cfg.reserve_price is not None:
            eligible = submit & (
                (price >= cfg.reserve_price) if self._forward else (price <= cfg.reserve_price)
            )
        else:
            eligible = submit

        # Winner: best score among eligible seats, uniform random tie-break.
        won, winner, masked = select_winner(
            self._rule.score(price, dur, self._forward), eligible, self._rng, 0
        )
        has = winner >= 0
        tmp = self._tmp  # scratch buffers: fresh large arrays cost page faults on every step
        won_f = tmp[0]
        np.copyto(won_f, won)
        cols = self._cols
        # Winner's bid and duration (0 where nobody won).
        bid_w = price[winner, cols] * has
        d_w = dur[winner, cols] * has
        if self._sp:
            clearing = critical_payment(
                self._rule,
                runner_up_score(masked, won, 0),
                d_w,
                self._forward,
                self._alone_price,
                cfg.reserve_price,
            )
        else:
            clearing = bid_w
        if self._textbook:
            value_w = self._values[winner, cols] * has
            win_payoff, payment = textbook_win_payoff(self._forward, value_w, clearing)
        else:
            win_payoff, payment = paper_win_payoff(self._forward, bid_w, clearing, d_w)

        # Payoff: carrying cost for all, joining + entry for participants, backoff cost, winner's payoff.
        submit_f = tmp[1]
        np.copyto(submit_f, submit)
        if self._cost_submit != self._cost_idle:
            payoff = submit_f * (self._cost_submit - self._cost_idle)
            payoff += self._cost_idle
        else:
            payoff = self._c_zero + self._cost_idle
        if cfg.backoff_cost:
            payoff -= backoff * cfg.backoff_cost
        payoff += won_f * (win_payoff - self._cost_win_submit)
        pay_seat = won_f * payment

        refill = self._c_zero
        bankrupt = self._c_false
        game_over = self._c_false
        game_payoff = self._c_nan
        extrinsic = self._c_nan
        game_end = self._c_false_b
        jain = self._c_nan_b
        any_bankrupt = False
        if self._finite_reserve:
            reserve = self._reserve
            new_reserve = np.add(reserve, payoff, out=tmp[2])
            if np.minimum.reduce(new_reserve, axis=None) <= 0.0:
                any_bankrupt = True
                bankrupt = new_reserve <= 0.0
                bankrupt_f = tmp[3]
                np.copyto(bankrupt_f, bankrupt)
                if cfg.bankruptcy_penalty:
                    payoff -= bankrupt_f * cfg.bankruptcy_penalty
                    # From the old reserve again (the same value where payoff did not change): exact conservation.
                    np.add(reserve, payoff, out=new_reserve)

        since = self._since
        since *= ~free  # a seat that decided this step starts a new accumulation
        since += payoff
        self._game_acc += payoff
        self._pay_acc += pay_seat

        # Release steps: a seat decides at global step s iff service and backoff both end by s. The winner of
        # step s is released at s + d + 1, a seat backing off for k steps at s + k.
        s_next = float(self._global_step + 1)
        release = self._release
        if self._n_games < 64:
            np.copyto(release[0], dur + s_next, where=won)
        else:  # scatter through the winner index (one winner per game): masked copies are slow on large B
            rel_w = release[0][winner, cols]
            rel_w += has * (d_w + s_next - rel_w)
            release[0][winner, cols] = rel_w
        if self._backoff_possible:
            left = np.multiply(alpha, self._bo_c, out=tmp[4])
            left += self._bo_off
            np.floor(left, out=left)  # -(k - 1)
            np.subtract(s_next, left, out=left)
            np.copyto(release[1], left, where=backoff)

        self._t += 1
        self._global_step += 1
        ended = self._t >= cfg.game_length
        if any_bankrupt or ended:
            over = np.ones(self._shape, dtype=bool) if ended else bankrupt
            game_payoff = _nan_unless(over, self._game_acc)
            if ended:
                game_end = np.ones(self._n_games, dtype=bool)
                jain = jain_index(self._pay_acc, axis=0, empty_value=cfg.jain_empty_value)
            if cfg.extrinsic_signal == "payoff":
                extrinsic = game_payoff
            elif ended:
                extrinsic = np.repeat(jain[None, :], cfg.n_bidders, axis=0)
            game_over = over
            if ended:
                if self._finite_reserve:
                    refill = cfg.initial_reserve - new_reserve
                    new_reserve += refill
                self._restart_paper()
            else:
                # Float masks: same-dtype multiplies are much faster than bool * float on large arrays.
                keep = np.subtract(1.0, bankrupt_f, out=tmp[5])
                if self._finite_reserve:
                    refill = cfg.initial_reserve - new_reserve
                    refill *= bankrupt_f  # exact: x * 1 = x; x * 0 = +-0
                    new_reserve += refill
                self._game_acc *= keep
                release *= keep
        if self._finite_reserve:
            np.copyto(self._reserve, new_reserve)

        busy_until = np.maximum(release[0], release[1], out=tmp[6])
        free_next = busy_until <= s_next
        self._free = free_next
        game = self._game
        if not ended:
            np.add.reduce(submit_f, axis=0, out=game[0])
            game[1] = self.n_bidders - np.add.reduce(free_next, axis=0)
            np.copyto(game[2], clearing, where=has)
            np.copyto(game[3], d_w, where=has)
        self._steps_left = float(cfg.game_length - self._t)
        values = self._values
        if self._textbook:
            self._values = self._draw_values()
        self._publish()

        return StepResult._build(
            {
                "obs": self.observe(),
                "payoff": payoff.T,
                "refill": refill.T,
                "free": free_next.T,
                "participated": submit.T,
                "won": won.T,
                "backed_off": backoff.T,
                "price": _nan_unless(submit, price).T,
                "payment": pay_seat.T,
                "bankrupt": bankrupt.T,
                "game_over": game_over.T,
                "game_payoff": game_payoff.T,
                "extrinsic": extrinsic.T,
                "game_end": game_end,
                "jain": jain,
                "clearing_price": np.where(has, clearing, np.nan),
                "winner": winner,
                "values": values.T,
            }
        )

    def _restart_paper(self) -> None:
        """Global game end: everybody restarts (occupancy, backoff, Jain window and market memory cleared)."""
        self._t = 0
        self._release[...] = 0.0
        self._pay_acc[...] = 0.0
        self._game_acc[...] = 0.0
        self._game[...] = 0.0
        self._since[...] = 0.0


_NAN_BITS = np.uint64(0x7FF8000000000000)


def _nan_unless(mask: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` where ``mask``, NaN elsewhere (a new array).

    ``np.where`` branches per element, which is slow on large arrays with random masks; there the NaN is set
    branch-free by OR-ing the quiet-NaN bit pattern into the masked-out entries (any such pattern is a NaN).
    """
    if mask.size < 64 * mask.shape[0]:
        return np.where(mask, values, np.nan)
    bits = np.logical_not(mask).astype(np.uint64)
    bits *= _NAN_BITS
    bits |= values.view(np.uint64)
    return bits.view(np.float64)


def _check_seed(seed: Any) -> None:
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"AuctionGame: seed={seed!r} is invalid: must be None or an integer >= 0")
