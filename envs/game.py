"""``AuctionGame``: the vectorised engine of the repeated auction over ``n_games`` parallel games.

One commodity per step and game. The engine takes the actions of all seats of all games in semantic units
(``(n_games, n_bidders, 3)``: alpha, price, duration) and returns a :class:`StepResult`; ``step(actions,
active=mask)`` advances only the selected games (each game has its own clock). There is no Python loop over
games: every game advances with the same numpy operations, about 45 calls per step whatever ``n_games``. The
paper's rules and the textbook mode are implemented here; ``rules="original"`` delegates the resolution to
:mod:`sb3_draco.envs.original_rules`. See ``docs/architecture.md`` (contract), ``docs/rules.md`` (the rules,
with formulas) and ``docs/benchmarks.md`` (speed).

How the step stays cheap: seat arrays carry a sentinel seat in row 0 that always bids and loses against any real
bid, so every game has exactly one best row (ties: one count; no winner: the sentinel) and the winner's price,
duration, index and value come from one product with the one-hot best row. Money (reserve, payoff since the
last decision, game payoff) is one double-buffered array updated with one call; the old buffer is kept for the
exact recomputation at a bankruptcy. Work whose mask is empty is skipped with cheap checks (no winner, no
backoff, a reserve cap that cannot bind). With many games the winner's bookkeeping and bankruptcies go through
flat indices (one winner per game, few bankrupt seats) instead of products over every seat, which bounds the
memory traffic. The results are bit for bit those of the straightforward formulation.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.mechanisms import critical_payment, resolve_scoring, score_into, select_winner
from sb3_draco.envs.observation import N_FEATURES, feature_scale

__all__ = ["ACTION_COLUMNS", "AuctionGame", "GameState", "StepResult"]

ACTION_COLUMNS: tuple[str, ...] = ("alpha", "price", "duration")

# Feature rows of the (F, n, B) observation buffer (see observation.FEATURES).
_F_RESERVE, _F_VALUE, _F_COST, _F_SEATS = 0, 1, 2, 3
_F_GAME = slice(4, 8)  # active_bids, occupied_bidders, last_price, last_duration
_F_LAST_PAYOFF, _F_OCCUPIED, _F_TIME = 8, 9, 10

# Score of the sentinel seat (row 0 of the engine's seat arrays): below every real score but -inf.
_SENTINEL = -float(np.finfo(np.float64).max)
# Below this many games the winner gather uses a batched matmul, from it on einsum and branch-free masking.
_SMALL_BATCH = 32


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
    C-contiguous). Each game has its own clock (:meth:`step` may advance a subset of the games).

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
        """Read-only ``(n_games, n_bidders)`` views of the engine state (built once per step, then cached; the
        views are only valid until the next step)."""
        cached = self._state_cache
        if cached is None:
            cached = self._state_cache = self._build_state()
        return cached

    def _build_state(self) -> GameState:
        clock, t = self._clock_arrays()
        if self._original is not None:
            occ, bo = self._counters[0], np.zeros(self._shape)
            pending, created = self._original.pending_views()
            step_in_game = self._original.counter.copy()
        else:
            occ = np.maximum(self._release[0, 1:] - clock, 0.0)
            bo = np.maximum(self._release[1, 1:] - clock, 0.0)
            pending = np.zeros(occ.shape, dtype=bool)
            created = np.full(occ.shape, -1, dtype=np.int64)
            step_in_game = t.copy()
        return GameState(
            reserve=_readonly(self._acc[self._cur, 0].T),
            free=_readonly(self._free[1:].T),
            values=_readonly(self._values.T),
            step_in_game=_readonly(step_in_game),
            occupied_left=_readonly(occ.astype(np.int64).T),
            backoff_left=_readonly(bo.astype(np.int64).T),
            pending=_readonly(pending.T),
            pending_created=_readonly(created.T),
            global_step=self._n_steps,
            clock=_readonly(clock.astype(np.int64)),
        )

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Restart every game (reserves refilled, nothing occupied, step counters and clocks 0).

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

    def step(self, actions: np.ndarray, active: np.ndarray | None = None) -> StepResult:
        """Advance the games by one step (every game, or the games selected by ``active``).

        :param actions: ``(n_games, n_bidders, 3)`` engine actions (alpha, price, duration); rows of seats that
            are not free, and of inactive games, are ignored (they may hold anything, even NaN)
        :param active: ``(n_games,)`` bool mask of the games to advance (``None``: all). An inactive game does
            not advance at all (state, clock, observation unchanged) and its result rows say that nothing
            happened. Random draws are made for every game and discarded for inactive ones (see
            ``docs/architecture.md``, "Subset stepping")
        :return: the :class:`StepResult`
        """
        if type(actions) is np.ndarray and actions.dtype == np.float64:
            a = actions
        else:
            a = self._as_float_actions(actions)
        if a.shape != self._action_shape:
            raise ValueError(
                f"AuctionGame.step: actions.shape={a.shape} is invalid: expected (n_games, n_bidders, 3) = "
                f"{self._action_shape}"
            )
        mask = None if active is None else self._load_active(active)
        self._state_cache = None
        # Copy the read columns, seat-major and clipped, into the action buffer. A dot product with tiny weights
        # is finite iff every entry is (it cannot overflow): one cheap test, the slow path finds the entry.
        view = self._act_read
        if not math.isfinite(np.dot(a.reshape(-1), self._finite_weights)):
            self._load_nonfinite(a, mask)
            np.minimum(view, self._hi, out=view)
        elif self._small:  # two ufunc calls are cheaper than np.clip's Python layer on small arrays
            np.maximum(a.transpose(2, 1, 0)[: self._n_read], self._lo, out=view)
            np.minimum(view, self._hi, out=view)
        else:  # one pass over the strided (transposing) read
            np.clip(a.transpose(2, 1, 0)[: self._n_read], self._lo, self._hi, out=view)
        if self._original is not None:
            return self._original.step(self._act, mask)
        return self._step_paper(mask)

    # ------------------------------------------------------------------ validation
    def _as_float_actions(self, actions: Any) -> np.ndarray:
        kind = getattr(getattr(actions, "dtype", None), "kind", None)
        if kind is not None and kind not in "biuf":
            raise TypeError(
                f"AuctionGame.step: actions.dtype={actions.dtype} is invalid: must be a real numeric dtype"
            )
        try:
            return np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(
                f"AuctionGame.step: actions of type {type(actions).__name__} are invalid: must be a numeric "
                f"array of shape {self._action_shape}"
            ) from None

    def _load_active(self, active: Any) -> np.ndarray | None:
        """``None`` when every game is active (the fast path), else the validated ``(B,)`` bool mask."""
        arr = active if isinstance(active, np.ndarray) else np.asarray(active)
        if arr.dtype != np.bool_:
            raise ValueError(
                f"AuctionGame.step: active.dtype={arr.dtype} is invalid: must be bool (a mask of shape "
                f"(n_games,) = ({self._n_games},))"
            )
        if arr.shape != (self._n_games,):
            raise ValueError(
                f"AuctionGame.step: active.shape={arr.shape} is invalid: expected (n_games,) = ({self._n_games},)"
            )
        if np.count_nonzero(arr) == self._n_games:
            return None
        return arr.copy()

    def _load_nonfinite(self, a: np.ndarray, mask: np.ndarray | None) -> None:
        """Slow path of the action load: NaN/inf somewhere. An error if a read entry is not finite."""
        k = self._n_read
        view = self._act_read
        np.copyto(view, a.transpose(2, 1, 0)[:k])
        read = self._free[1:].T if mask is None else self._free[1:].T & mask[:, None]
        bad = ~np.isfinite(a[..., :k]) & read[..., None]
        if bad.any():
            g, s, c = (int(i) for i in np.argwhere(bad)[0])
            raise ValueError(
                f"AuctionGame.step: actions[{g}, {s}, {c}] ({ACTION_COLUMNS[c]}) = {a[g, s, c]} is invalid for "
                f"the free seat {s} of game {g}: must be finite (NaN/inf is only allowed for seats that are not "
                "free and for inactive games)"
            )
        # Only ignored entries are non-finite: neutralise them so that masked arithmetic stays finite.
        np.copyto(view, 0.0, where=~np.isfinite(view))
        np.maximum(view, self._lo, out=view)

    # ------------------------------------------------------------------ set-up
    def _setup(self) -> None:
        cfg = self._config
        B, n = self._n_games, cfg.n_bidders
        self._shape = (n, B)  # internal, seat-major
        self._action_shape = (B, n, 3)
        self._finite_weights = np.full(B * n * 3, 1e-200)  # |a| <= 1.8e308: the sum stays < 1e110
        self._forward = cfg.forward
        self._textbook = cfg.textbook
        self._finite_reserve = not cfg.unlimited_reserve
        self._dur_action = cfg.duration_rule == "action" and cfg.rules == "paper"
        self._sp = cfg.mechanism == "second_price"
        self._small = B < _SMALL_BATCH
        # Action columns read from a free seat (and checked for NaN/inf): the duration only when it is read.
        k = self._n_read = 3 if self._dur_action else 2
        # Seat-major action buffer with a sentinel seat in row 0; rows: alpha, price, duration, seat index and
        # (textbook) the private values in force. The sentinel (alpha 1, always submitting, score -max, price,
        # duration and value 0, index -1) loses against every real bid, so each game has exactly one best row:
        # ties are detected with one count, and the winner's price, duration, index (-1: no winner) and value
        # are gathered with one product against the one-hot best row.
        rows = 5 if self._textbook else 4
        act = np.zeros((rows, n + 1, B))
        act[0, 0] = 1.0
        act[2, 1:] = float(cfg.fixed_duration)  # overwritten by the actions when the duration is an action
        act[3] = np.arange(-1, n, dtype=np.float64)[:, None]
        self._act = act
        self._act_read = act[:k, 1:]
        self._alpha_x, self._alpha = act[0], act[0, 1:]
        self._price, self._dur = act[1, 1:], act[2, 1:]
        self._values_row = act[4, 1:] if self._textbook else None
        self._lo = np.array([0.0, cfg.min_price, 1.0])[:k, None, None]
        self._hi = np.array([1.0, cfg.max_price, float(cfg.max_duration)])[:k, None, None]
        self._max_price = float(cfg.max_price)
        # One-hot best row as floats, and the winner gather: batched matmul for few games, einsum for many.
        self._wf = np.zeros((n + 1, B))
        self._wf_seats = self._wf[1:]
        self._q_batched = act[1:].transpose(2, 0, 1)  # (B, rows - 1, n + 1)
        self._wf_batched = self._wf.T[:, :, None]  # (B, n + 1, 1)
        self._q_flat = act[1:].reshape(rows - 1, (n + 1) * B)
        self._row_offsets = np.arange(n + 1, dtype=np.float64) * B  # flat index of row r, game b: r * B + b
        self._cols_f = np.arange(B, dtype=np.float64)
        self._nan_if_none = np.zeros(n + 1)  # indexed by the winner: NaN at -1 (no winner), else 0
        self._nan_if_none[-1] = np.nan
        thr = cfg.thresholds
        self._thr_x = np.zeros((n + 1, B))  # sentinel threshold 0
        self._thr_x[1:] = thr[:, None]
        self._backoff_possible = bool((thr > 0).any())
        mbd = float(cfg.max_backoff_duration)
        # Backoff of k = max(1, ceil(mbd * (thr - alpha) / thr)) steps; the engine computes the k - 1 steps left
        # after this one as -floor(alpha * mbd / thr + 1 - mbd), the same number for 0 <= alpha < thr.
        bo_c = np.where(
            thr > 0, mbd / np.maximum(thr, 1e-300), 0.0
        )  # 1e-300: no overflow for tiny thresholds
        self._bo_c = np.ascontiguousarray(np.broadcast_to(bo_c[:, None], (n, B)))
        self._bo_off = 1.0 - mbd
        self._rule = resolve_scoring(cfg.scoring, cfg.forward, cfg.mode, cfg.duration_rule)
        self._score_into = score_into(self._rule, cfg.forward, cfg.min_price)
        self._score = np.zeros((n + 1, B))
        self._score[0] = _SENTINEL
        self._score_seats = self._score[1:]
        self._reserve_price = cfg.reserve_price
        if cfg.reserve_price is not None:
            self._alone_price = float(cfg.reserve_price)
        else:
            self._alone_price = 0.0 if cfg.forward else float(cfg.max_price)
        self._cost_idle = -cfg.carrying_cost
        self._cost_submit = -(cfg.carrying_cost + cfg.joining_cost + cfg.entry_cost)
        self._cost_delta = self._cost_submit - self._cost_idle
        self._backoff_cost = float(cfg.backoff_cost)
        self._penalty = float(cfg.bankruptcy_penalty)
        self._cost_win = cfg.carrying_cost + cfg.entry_cost
        self._cost_win_submit = (
            self._cost_win + self._cost_submit
        )  # winner's payoff on top of the submit cost
        self._scale = scale = feature_scale(cfg)
        self._scale_08 = np.array([scale[_F_RESERVE], scale[_F_LAST_PAYOFF]])[:, None, None]
        self._scale_game = scale[_F_GAME][:, None]
        self._scale_time = scale[_F_TIME]
        self._length = cfg.game_length
        self._g32 = np.zeros((4, B), dtype=np.float32)
        self._time32 = np.zeros(B, dtype=np.float32)
        self._scale_game_b = self._scale_game[:, :, None]
        self._g32_b = self._g32[:, None, :]
        # Shared read-only results for the steps where nothing happens (saves allocations on the hot path).
        self._c_false = _constant((n, B), False, bool)
        self._c_nan = _constant((n, B), np.nan, np.float64)
        self._c_zero = _constant((n, B), 0.0, np.float64)
        self._c_false_b = _constant((B,), False, bool)
        self._c_nan_b = _constant((B,), np.nan, np.float64)
        self._c_none_b = _constant((B,), -1, np.int64)
        self._c_zero_x = _constant((n + 1, B), 0.0, np.float64)
        self._tmp = np.empty((n, B))
        self._tmp_x = np.empty((n + 1, B))
        self._masked = np.empty((n + 1, B))
        self._obs_shape = (N_FEATURES, n, B)
        # Observation rows that never change: [own cost, n_bidders], the private value in paper mode, the
        # reserve when unlimited (0).
        self._const_rows = (
            0 if not self._finite_reserve else (2 if self._textbook else 1),
            _F_SEATS + 1,
        )
        self._wt = np.zeros((3, B))  # per game: winner's payoff term, payment, release step
        self._wt_b = self._wt[:, None, :]
        self._wt_rows = (self._wt[0], self._wt[1], self._wt[2])
        self._uniform_01 = cfg.value_low == 0.0 and cfg.value_high == 1.0

    def _init_state(self) -> None:
        cfg = self._config
        self._state_cache = None
        n, B = self._shape
        # Observation buffer (F, n, B), float32, already normalised; constant rows are written once here.
        scale = self._scale
        obs = self._obs = np.zeros((N_FEATURES, n, B), dtype=np.float32)
        obs[_F_COST] = cfg.carrying_cost * scale[_F_COST]
        obs[_F_SEATS] = 1.0 * scale[_F_SEATS]
        lo, hi = self._const_rows
        self._obs_const = obs[lo:hi].copy()
        self._obs_rows = (
            obs[0:9:8],
            obs[_F_VALUE],
            obs[_F_GAME],
            obs[_F_OCCUPIED],
            obs[_F_TIME],
            obs[_F_LAST_PAYOFF],
        )
        # Money per seat, double-buffered (the step writes the other buffer, the old values stay available for
        # the exact recomputation at a bankruptcy): rows reserve, payoff since the seat's previous decision,
        # payoff of the seat's current game.
        acc = self._acc = np.zeros((2, 3, n, B))
        acc[:, 0] = cfg.initial_reserve
        self._cur = 0
        self._acc_reserve_flat = (acc[0, 0].reshape(-1), acc[1, 0].reshape(-1))
        self._acc_views = (acc[0], acc[1])
        self._r_min = float(
            cfg.initial_reserve
        )  # smallest reserve (the price cap cannot bind above max_price)
        # Payments of the current game (Jain index), with the trash row 0 of the winner scatter.
        self._pay_acc_x = np.zeros((n + 1, B))
        self._pay_acc = self._pay_acc_x[1:]
        self._pay_acc_flat = self._pay_acc_x.reshape(-1)
        # Release steps (paper rules), in the game's clock: [service end, backoff end]; sentinel row 0.
        self._release = np.zeros((2, n + 1, B))
        self._rel0, self._rel1 = self._release[0, 1:], self._release[1, 1:]
        self._release_flat = self._release[0].reshape(-1)
        self._counters = np.zeros((2, n, B))  # original rules: [service countdown, unused]
        self._free = np.ones((n + 1, B), dtype=bool)  # sentinel row 0 always True
        # [submitted, not free] as floats with the sentinel row 0 (never busy): one reduction counts both.
        self._sb = np.zeros((2, n + 1, B))
        self._sb_seats = self._sb[:, 1:]
        self._sf_x = self._sb[0]
        self._busy_x, self._busy = self._sb[1], self._sb[1, 1:]
        self._game = np.zeros((4, B))  # active_bids, occupied_bidders, last_price, last_duration
        self._game_b = self._game[:, None, :]
        # Clocks: Python ints while every game is at the same step (the fast path), else per-game arrays.
        self._sync = self._original is None
        self._clock_s = 0
        self._t_s = 0
        self._clock_a = np.zeros(B)
        self._t_a = np.zeros(B, dtype=np.int64)
        self._n_steps = 0
        self._steps_left = np.full(B, float(cfg.game_length))
        if self._textbook:
            self._values = self._draw_values()
            assert self._values_row is not None
            np.copyto(self._values_row, self._values)
        else:
            self._values = self._c_nan
        if self._original is not None:
            self._original.reset()
        self._publish()

    def _publish(self) -> None:
        """Write the normalised dynamic features of the current state into the observation buffer."""
        obs, scale = self._obs, self._scale
        acc = self._acc[self._cur]
        if self._finite_reserve:
            np.multiply(acc[0], scale[_F_RESERVE], out=obs[_F_RESERVE])
        if self._textbook:
            np.multiply(self._values, scale[_F_VALUE], out=obs[_F_VALUE])
        np.copyto(obs[_F_GAME], np.multiply(self._game, self._scale_game, out=self._g32)[:, None, :])
        np.multiply(acc[1], scale[_F_LAST_PAYOFF], out=obs[_F_LAST_PAYOFF])
        np.logical_not(self._free[1:], out=obs[_F_OCCUPIED])
        # Per game, scaled in float32 first (broadcasting with a cast is slow on large arrays).
        np.copyto(obs[_F_TIME], np.multiply(self._steps_left, self._scale_time, out=self._time32))

    def _draw_values(self) -> np.ndarray:
        cfg = self._config
        if self._uniform_01:  # the same numbers as uniform(0, 1): 0 + 1 * u
            return self._rng.random(self._shape)
        return self._rng.uniform(cfg.value_low, cfg.value_high, self._shape)

    def _set_free(self, free: np.ndarray) -> None:
        """Set the seats' ``free`` mask (rules="original"; the paper step keeps ``busy`` itself)."""
        free_x = np.empty((free.shape[0] + 1, free.shape[1]), dtype=bool)
        free_x[0] = True
        free_x[1:] = free
        self._free = free_x

    # ------------------------------------------------------------------ clocks
    def _clock_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(clock, step_in_game)`` per game, as arrays."""
        if self._sync:
            B = self._n_games
            return np.full(B, float(self._clock_s)), np.full(B, self._t_s, dtype=np.int64)
        return self._clock_a, self._t_a

    def _desync(self) -> None:
        if self._sync:
            self._clock_a, self._t_a = self._clock_arrays()
            self._sync = False

    # ------------------------------------------------------------------ paper rules / textbook mode
    def _step_paper(self, mask: np.ndarray | None) -> StepResult:
        n, B = self._shape
        alpha, price, dur = self._alpha, self._price, self._dur
        cur = self._cur
        acc, acc_next = self._acc_views[cur], self._acc_views[1 - cur]
        # act is clipped to the documented ranges: alpha [0, 1], price [min, max], duration [1, max].
        if self._finite_reserve and self._r_min < self._max_price:  # the cap cannot bind otherwise
            np.minimum(price, acc[0], out=price)
        if self._dur_action:
            np.rint(dur, dur)

        # Clocks: s_next is the clock after this step (release steps are in its units), per game if needed.
        if mask is None and self._sync:
            s_next: float | np.ndarray = float(self._clock_s + 1)
            t_next = self._t_s + 1
            n_ended = B if t_next >= self._length else 0
            ended = None
        else:
            self._desync()
            inc: int | np.ndarray = 1 if mask is None else mask
            s_next = self._clock_a + inc
            t_next_a = self._t_a + inc
            ended = t_next_a >= self._length
            n_ended = int(np.count_nonzero(ended))

        # Decisions: the free seats of the active games. Seat arrays carry the sentinel in row 0.
        free = self._free
        if mask is None:
            deciding = free
        else:
            deciding = free & mask
            deciding[0] = True
        # Fresh (the results keep views): submitted, [backed off,] free at the next step.
        if self._backoff_possible:
            submit_x, backoff_x, free_x = np.empty((3, n + 1, B), dtype=bool)
            np.greater_equal(self._alpha_x, self._thr_x, submit_x)
            np.logical_and(submit_x, deciding, submit_x)
            np.greater(deciding, submit_x, backoff_x)  # deciding and not submitting
            backoff = backoff_x[1:]
        else:
            submit_x, free_x = np.empty((2, n + 1, B), dtype=bool)
            np.greater_equal(self._alpha_x, self._thr_x, submit_x)
            np.logical_and(submit_x, deciding, submit_x)
            backoff_x = backoff = self._c_false
        if self._reserve_price is None:
            eligible_x = submit_x
        else:
            r = self._reserve_price
            eligible_x = submit_x & ((self._act[1] >= r) if self._forward else (self._act[1] <= r))
            eligible_x[0] = True

        # Winner: best score among eligible seats (the sentinel when none), uniform random tie-break.
        self._score_into(price, dur, self._score_seats)
        sf_x = self._sf_x  # submit as floats (with the busy floats below: one reduction counts both)
        np.copyto(sf_x, submit_x)
        if self._small:
            masked = np.where(eligible_x, self._score, -np.inf)
        else:  # branch-free (np.where is slow on large random masks): min(score, +inf or -inf)
            cap = np.subtract(sf_x if eligible_x is submit_x else eligible_x, 0.5, out=self._tmp_x)
            cap *= np.inf  # +-0.5 * inf: never 0 * inf
            masked = np.minimum(self._score, cap, out=self._masked)
        best = np.maximum.reduce(masked, axis=0)
        won_x = np.equal(masked, best)
        if np.count_nonzero(won_x) != B:  # a tie (or a NaN score) somewhere
            won_x = self._break_ties(eligible_x[1:], won_x)
        n_win = B - int(np.count_nonzero(won_x[0]))

        # Payoff: carrying cost for all, joining + entry for participants, backoff cost, winner's payoff.
        if mask is None:
            cost_idle: float | np.ndarray = self._cost_idle
        else:
            inactive_f = np.logical_not(mask).astype(np.float64)  # inactive games: busy, and book nothing
            cost_idle = np.where(mask, self._cost_idle, 0.0)
        if self._cost_delta:
            payoff_x = np.multiply(sf_x, self._cost_delta)
            payoff_x += cost_idle
        else:
            payoff_x = np.add(self._c_zero_x, cost_idle)
        if self._backoff_cost and self._backoff_possible:
            payoff_x -= backoff_x * self._backoff_cost
        payoff = payoff_x[1:]
        clearing: np.ndarray = self._c_nan_b
        if n_win:
            wf = self._wf
            np.copyto(wf, won_x)
            fw: np.ndarray | None = None
            if self._small:  # winner's price, duration, index and value: one batched product
                w = np.matmul(self._q_batched, self._wf_batched)[:, :, 0].T
            else:  # through the flat index of the best row (row 0, the sentinel, where nobody wins)
                fw_f = np.matmul(self._row_offsets, wf)
                fw_f += self._cols_f
                fw = fw_f.astype(np.intp)
                w = self._q_flat.take(fw, axis=1)
            bid_w, d_w = w[0], w[1]
            winner = w[2].astype(np.int64)
            wt0, wt1, wt2 = self._wt_rows
            cws = self._cost_win_submit
            if self._sp:
                np.copyto(masked, -np.inf, where=won_x)
                clearing = critical_payment(
                    self._rule,
                    np.maximum.reduce(masked[1:], axis=0),
                    d_w,
                    self._forward,
                    self._alone_price,
                    self._reserve_price,
                )
            else:
                clearing = bid_w
            if self._textbook:
                if self._forward:
                    np.subtract(w[3], clearing, wt0)
                else:
                    np.subtract(clearing, w[3], wt0)
                np.copyto(wt1, clearing)
                if cws:  # x - 0 is x: skipped without costs
                    np.subtract(wt0, cws, wt0)
            elif self._forward:
                np.multiply(clearing, d_w, wt1)
                np.subtract(bid_w, clearing, wt0)
                np.multiply(wt0, d_w, wt0)
                if cws:
                    np.subtract(wt0, cws, wt0)
            else:
                np.multiply(clearing, d_w, wt1)
                np.subtract(wt1, cws, wt0)
            # The winner of step s is released at s + d + 1 (its old release step is <= s).
            np.add(d_w, s_next, wt2)
            # Per seat: the winner's payoff term, payment and release step (row 0 takes them where nobody won).
            if fw is None:
                spread = np.multiply(wf, self._wt_b)
                payoff_x += spread[0]
                pay_x = spread[1]
                self._pay_acc_x += pay_x
                np.maximum(self._release[0], spread[2], out=self._release[0])
            else:  # one entry per game: scattering is cheaper than products over every seat
                payoff_flat = payoff_x.reshape(-1)
                payoff_flat[fw] += wt0
                pay_x = np.zeros((n + 1, B))
                pay_x.reshape(-1)[fw] = wt1
                self._pay_acc_flat[fw] += wt1
                self._release_flat[fw] = wt2
            pay_seat = pay_x[1:]
        else:
            winner = self._c_none_b
            pay_seat = self._c_zero

        # Money: since (reset where the seat decides), reserve, game payoff; the next buffer gets the sums.
        busy = self._busy if mask is None else np.maximum(self._busy, inactive_f)
        since = acc[1]
        np.multiply(since, busy, since)
        np.add(acc, payoff, acc_next)
        any_bankrupt = False
        if self._finite_reserve:
            low = np.minimum.reduce(self._acc_reserve_flat[1 - cur])
            if low <= 0.0:
                any_bankrupt = True
            else:
                self._r_min = float(low)

        # Backoff for k steps: released at s + k.
        if self._backoff_possible and np.count_nonzero(backoff_x):
            left = np.multiply(alpha, self._bo_c, self._tmp)
            left += self._bo_off
            np.floor(left, left)  # -(k - 1)
            np.subtract(s_next, left, left)
            if self._small:
                np.copyto(self._rel1, left, where=backoff)
            else:  # masked copies are slow on large arrays: max with 0 where not backing off (releases >= 0)
                np.multiply(left, backoff, left)
                np.maximum(self._rel1, left, out=self._rel1)

        refill = self._c_zero
        bankrupt = self._c_false
        game_over = self._c_false
        game_payoff = self._c_nan
        extrinsic = self._c_nan
        game_end = self._c_false_b
        jain = self._c_nan_b
        if any_bankrupt or n_ended:
            refill, bankrupt, game_over, game_payoff, extrinsic, game_end, jain = self._events(
                payoff, acc, acc_next, any_bankrupt, ended, n_ended
            )

        # Free at the next step: service and backoff both over.
        busy_until = np.maximum(self._release[0], self._release[1], out=self._tmp_x)
        np.less_equal(busy_until, s_next, free_x)
        self._free = free_x
        np.logical_not(free_x, self._busy_x)

        # Market memory of each game (cleared at a game end).
        game = self._game
        if n_ended < B:
            if mask is None:
                np.add.reduce(self._sb_seats, axis=1, out=game[0:2])  # bids, occupied seats
            else:  # an inactive game keeps its market memory (its occupied count is unchanged anyway)
                counts = np.add.reduce(self._sb_seats, axis=1)
                np.copyto(game[0], counts[0], where=mask)
                game[1] = counts[1]
            if n_win == B:
                if clearing is bid_w:
                    np.copyto(game[2:4], w[0:2])
                else:
                    np.copyto(game[2], clearing)
                    np.copyto(game[3], d_w)
            elif n_win:
                has = winner >= 0
                np.copyto(game[2], clearing, where=has)
                np.copyto(game[3], d_w, where=has)
            if n_ended:
                assert ended is not None
                game *= ~ended

        # Clocks advance.
        if ended is None:
            self._clock_s += 1
            self._t_s = 0 if n_ended else t_next
            steps_left: float | np.ndarray = float(self._length - self._t_s)
        else:
            if n_ended:
                t_next_a *= ~ended
            self._clock_a = s_next  # type: ignore[assignment]
            self._t_a = t_next_a
            steps_left = self._length - t_next_a.astype(np.float64)
            if mask is not None and s_next[0] == s_next[-1]:  # type: ignore[index]
                self._maybe_resync()
        self._n_steps += 1
        self._cur = 1 - cur

        # Observation. Many games: a fresh buffer (the results keep it), constant rows copied, the others written
        # once. Few games: the persistent buffer and its row views, copied at the end (cheaper in calls).
        if self._small:
            obs = self._obs
            rows_08, row_value, row_game, row_occupied, row_time, row_since = self._obs_rows
        else:
            obs = np.empty(self._obs_shape, dtype=np.float32)
            lo, hi = self._const_rows
            np.copyto(obs[lo:hi], self._obs_const)
            rows_08, row_value, row_game = obs[0:9:8], obs[_F_VALUE], obs[_F_GAME]
            row_occupied, row_time, row_since = obs[_F_OCCUPIED], obs[_F_TIME], obs[_F_LAST_PAYOFF]
        if self._finite_reserve:
            np.multiply(acc_next[0:2], self._scale_08, rows_08)
        else:
            np.multiply(acc_next[1], self._scale[_F_LAST_PAYOFF], row_since)
        values = self._values
        if self._textbook:
            nxt = self._draw_values()
            if mask is not None:  # drawn for every game, kept only for the active ones
                np.copyto(nxt, values, where=~mask)
            self._values = nxt
            assert self._values_row is not None
            np.copyto(self._values_row, nxt)
            np.multiply(nxt, self._scale[_F_VALUE], row_value)
        if self._small:  # one call (broadcasting into float32 is slow on large arrays)
            np.multiply(self._game_b, self._scale_game_b, row_game)
        else:
            np.multiply(game, self._scale_game, self._g32)
            np.copyto(row_game, self._g32_b)
        np.copyto(row_occupied, self._busy)
        if ended is None:
            row_time.fill(steps_left * self._scale_time)
        else:  # per game: scaled in float32 first (broadcasting with a cast is slow)
            np.copyto(row_time, np.multiply(steps_left, self._scale_time, out=self._time32))
        self._steps_left = steps_left  # type: ignore[assignment]
        if self._small:
            obs = obs.copy()
        else:
            self._obs = obs

        if n_win == B:
            clearing_out = clearing  # a view of this step's fresh winner gather (or a fresh SP payment)
        elif n_win:
            clearing_out = clearing + self._nan_if_none[winner]
        else:
            clearing_out = self._c_nan_b
        return StepResult._build(
            {
                "obs": obs.transpose(2, 1, 0),
                "payoff": payoff.T,
                "refill": refill.T,
                "free": free_x[1:].T,
                "participated": submit_x[1:].T,
                "won": won_x[1:].T,
                "backed_off": backoff.T,
                "price": np.where(submit_x[1:], price, np.nan).T,
                "payment": pay_seat.T,
                "bankrupt": bankrupt.T,
                "game_over": game_over.T,
                "game_payoff": game_payoff.T,
                "extrinsic": extrinsic.T,
                "game_end": game_end,
                "jain": jain,
                "clearing_price": clearing_out,
                "winner": winner,
                "values": values.T,
            }
        )

    def _break_ties(self, eligible: np.ndarray, won_x: np.ndarray) -> np.ndarray:
        """Winner selection for a step where some game has several best rows: the one-hot best rows (sentinel row
        0 where no seat wins), with the semantics and random draws of
        :func:`~sb3_draco.envs.mechanisms.select_winner` (which handles NaN scores and scores equal to the
        sentinel's exactly)."""
        per_game = np.add.reduce(won_x, axis=0)
        if np.count_nonzero(per_game) != per_game.shape[0] or np.count_nonzero(won_x[0] & (per_game > 1)):
            won, _, _ = select_winner(self._score_seats, eligible, self._rng, 0)
            exact = np.empty_like(won_x)
            exact[1:] = won
            exact[0] = ~won.any(axis=0)  # a NaN best score: nobody wins that game
            return exact
        # Ties among real seats: the tied seat with the largest uniform key wins (one key per seat and game).
        won = won_x[1:]
        keys = self._rng.random(won.shape)
        keys += 1.0
        keys *= won
        won_new = keys == np.maximum.reduce(keys, axis=0)
        has = ~won_x[0]
        won_new &= has
        if np.count_nonzero(won_new) != np.count_nonzero(has):  # equal keys (probability ~1e-16): the first
            won_new &= np.cumsum(won_new, axis=0) == 1
        won_x[1:] = won_new
        return won_x

    def _events(
        self,
        payoff: np.ndarray,
        acc: np.ndarray,
        acc_next: np.ndarray,
        any_bankrupt: bool,
        ended: np.ndarray | None,
        n_ended: int,
    ) -> tuple[np.ndarray, ...]:
        """Bankruptcies and game ends of this step (refills, restarts) and their result fields."""
        cfg = self._config
        B = self._n_games
        new_reserve = acc_next[0]
        game_acc = acc_next[2]
        refill = self._c_zero
        bankrupt = self._c_false
        game_end = self._c_false_b
        jain = self._c_nan_b
        extrinsic = self._c_nan
        if any_bankrupt:
            bankrupt = new_reserve <= 0.0
            # Few seats go bankrupt at once: work on their flat indices (acc rows and payoff are contiguous).
            idx = bankrupt.reshape(-1).nonzero()[0]
            if self._penalty:
                payoff_flat = payoff.reshape(-1)
                payoff_flat[idx] -= self._penalty
                # From the old money again (the same value where payoff did not change): exact conservation.
                p = payoff_flat[idx]
                for row in range(3):
                    acc_next[row].reshape(-1)[idx] = acc[row].reshape(-1)[idx] + p
            if not n_ended:
                game_payoff = np.empty(self._shape)
                game_payoff.fill(np.nan)
                game_payoff.reshape(-1)[idx] = game_acc.reshape(-1)[idx]
                reserve_flat = new_reserve.reshape(-1)
                refill = np.zeros(self._shape)
                refill_flat = refill.reshape(-1)
                refill_flat[idx] = cfg.initial_reserve - reserve_flat[idx]
                reserve_flat[idx] += refill_flat[idx]
                game_acc.reshape(-1)[idx] = 0.0
                self._rel0.reshape(-1)[idx] = 0.0
                self._rel1.reshape(-1)[idx] = 0.0
                if cfg.extrinsic_signal == "payoff":
                    extrinsic = game_payoff
                self._r_min = 0.0  # a lower bound (the cap test only needs one); the next step measures it
                return refill, bankrupt, bankrupt, game_payoff, extrinsic, game_end, jain
        if n_ended == B:  # every game ends (the synchronised case): restart everything
            over = np.ones(self._shape, dtype=bool)
            game_payoff = game_acc.copy()
            game_end = np.ones(B, dtype=bool) if ended is None else ended
            jain = jain_index(self._pay_acc, axis=0, empty_value=cfg.jain_empty_value)
            if self._finite_reserve:
                refill = cfg.initial_reserve - new_reserve
                new_reserve += refill
            self._release[...] = 0.0
            self._pay_acc_x[...] = 0.0
            acc_next[1:] = 0.0  # since, game payoff
            self._game[...] = 0.0
        else:  # some games end (clocks apart after masked steps): work on their columns and the seats over
            assert ended is not None
            game_end = ended
            cols = np.flatnonzero(ended)
            over = bankrupt | ended
            game_payoff = np.where(over, game_acc, np.nan)
            jain = np.full(B, np.nan)
            jain[cols] = jain_index(self._pay_acc[:, cols], axis=0, empty_value=cfg.jain_empty_value)
            idx = np.flatnonzero(over)
            if self._finite_reserve:
                reserve_flat = new_reserve.reshape(-1)
                refill = np.zeros(self._shape)
                refill_flat = refill.reshape(-1)
                refill_flat[idx] = cfg.initial_reserve - reserve_flat[idx]
                reserve_flat[idx] += refill_flat[idx]
            game_acc.reshape(-1)[idx] = 0.0
            self._rel0.reshape(-1)[idx] = 0.0
            self._rel1.reshape(-1)[idx] = 0.0
            self._release[:, 0, cols] = 0.0
            self._pay_acc_x[:, cols] = 0.0
            acc_next[1][:, cols] = 0.0  # since
        if cfg.extrinsic_signal == "payoff":
            extrinsic = game_payoff
        else:
            extrinsic = np.repeat(jain[None, :], cfg.n_bidders, axis=0)
        self._r_min = 0.0  # a lower bound (the cap test only needs one); the next step measures it
        return refill, bankrupt, over, game_payoff, extrinsic, game_end, jain

    def _maybe_resync(self) -> None:
        """Back to the scalar clocks when every game is at the same step again (after masked steps)."""
        c, t = self._clock_a, self._t_a
        if (c == c[0]).all() and (t == t[0]).all():
            self._clock_s, self._t_s = int(c[0]), int(t[0])
            self._sync = True


def _check_seed(seed: Any) -> None:
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"AuctionGame: seed={seed!r} is invalid: must be None or an integer >= 0")
