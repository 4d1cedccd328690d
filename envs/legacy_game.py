"""``AuctionGame``: the vectorised engine of the repeated auction over ``n_games`` parallel games.

One commodity per step and game. The engine takes the actions of all seats of all games in semantic units
(``(n_games, n_bidders, 3)``: alpha, price, duration) and returns a :class:`StepResult`; ``step(actions,
active=mask)`` advances only the selected games (each game has its own clock). There is no Python loop over
games: every game advances with the same numpy operations, a fixed number of calls per step whatever
``n_games``. The paper's rules and the textbook mode are implemented here; ``rules="original"`` delegates the
resolution to :mod:`sb3_draco.envs.original_rules`. See ``docs/architecture.md`` (contract), ``docs/rules.md``
(the rules, with formulas) and ``docs/benchmarks.md`` (speed).

How the step stays cheap: seat arrays carry a sentinel seat in row 0 that always bids and loses against any real
bid, so every game has exactly one best row (ties: one count; no winner: the sentinel). Money (reserve, payoff
since the last decision, game payoff) is one double-buffered array updated with one call; the old buffer is kept
for the exact recomputation at a bankruptcy. Work whose mask is empty is skipped with cheap checks (no winner,
no backoff, a reserve cap that cannot bind). Two vectorised steps share the state and the rare events:

* few games (``n_games < 32``, :meth:`AuctionGame._step_fast`): the cost is the number of numpy calls (about
  45, most of them on a handful of numbers). Every per-seat array is handled as its ``(n_games, n_bidders)``
  transpose, so the arrays it creates are the results; the winner's price, duration, index and value come from
  one 2-D matrix product with the one-hot best rows (the diagonal blocks of a block-diagonal matrix), the bid and
  occupied counts from one product with ones; the observation is one product of the feature rows of the money
  buffer (reserve, payoff since the last decision, occupied flags, market memory, steps left are rows of it) with
  the scales. Every ufunc call is made a plain one where the layout allows (operands of one shape, contiguous,
  or 0-d: no broadcasting iterator, which costs two to three plain calls): the actions are clipped in their own
  layout and copied seat-major in one assignment, one game reduces its best score into a 0-d buffer, money rows
  are added one by one; a winner in every game writes the gather straight into the market memory; the result's
  dict is a copy of a template (a dict display of 18 fields costs as much as two numpy calls); cheap call forms
  throughout (the clip ufunc, ``fmin``/``fmax`` where they equal ``minimum``/``maximum``, 0-d operands instead
  of Python floats, the C functions behind ``np.dot``/``np.vdot``/``np.putmask`` without their dispatcher,
  ``putmask`` instead of masked ufuncs, the score ufunc with its arguments bound, no module attribute lookups).
  One game takes cheaper forms of the same operations: the best row by argmax, the scores computed from the
  price result (NaN where not submitted: no negated mask), the cost terms and the winner's spread as matrix
  products (where the sign of a zero cannot show), the winner index as a shared constant, the bankruptcy test
  by argmin;
* many games (:meth:`AuctionGame._step_paper`): the memory traffic counts. The winner's bookkeeping, sparse
  backoffs and bankruptcies go through flat indices (one winner per game, few seats) instead of products over
  every seat, masks are applied branch-free (data-dependent branches of ``np.where``/``copyto(where=)`` cost
  several times a plain pass on random masks; the NaN masks of the results are built on the bits, see
  :meth:`AuctionGame._step_paper`), an unlimited reserve is not added to, and each observation row is written
  once.

The results are bit for bit those of the straightforward formulation (``tests/test_game_golden.py`` holds the
trajectories of the engine before this speed work).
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
    SCORING_RULES,
    bind_score_into,
    bind_score_of_price,
    critical_payment,
    resolve_scoring,
    score_into,
    select_winner,
)
from sb3_draco.envs.observation import N_FEATURES, feature_scale

__all__ = ["ACTION_COLUMNS", "AuctionGame", "GameState", "StepResult"]

ACTION_COLUMNS: tuple[str, ...] = ("alpha", "price", "duration")

# Feature rows of the (F, n, B) observation buffer (see observation.FEATURES).
_F_RESERVE, _F_VALUE, _F_COST, _F_SEATS = 0, 1, 2, 3
_F_GAME = slice(4, 8)  # active_bids, occupied_bidders, last_price, last_duration
_F_LAST_PAYOFF, _F_OCCUPIED, _F_TIME = 8, 9, 10

# Score of the sentinel seat (row 0 of the engine's seat arrays): below every real score but -inf.
_SENTINEL = -float(np.finfo(np.float64).max)
# Below this many games the winner gather is a matrix product (_step_fast), from it on flat indices (_step_paper).
_SMALL_BATCH = 32
# The ufuncs behind np.clip and np.count_nonzero, called directly: their Python wrappers cost more than the
# work on the engine's small arrays. Same results (np.clip is this ufunc; count_nonzero is this function).
try:
    from numpy._core.umath import clip as _clip  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - other numpy layouts

    def _clip(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, out: np.ndarray) -> np.ndarray:
        return np.clip(x, lo, hi, out=out)


try:
    from numpy._core.multiarray import count_nonzero as _count  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - other numpy layouts
    _count = np.count_nonzero
# The C functions behind np.vdot, np.dot and np.putmask, without the array-function dispatcher (a Python-level
# call per use): the engine only passes plain ndarrays. Same functions, same results.
try:
    from numpy._core._multiarray_umath import dot as _dot  # type: ignore[attr-defined]
    from numpy._core._multiarray_umath import putmask as _putmask
    from numpy._core._multiarray_umath import vdot as _vdot
except ImportError:  # pragma: no cover - other numpy layouts
    _dot, _putmask, _vdot = np.dot, np.putmask, np.vdot
_F64 = np.dtype(np.float64)
_F32, _I64 = np.dtype(np.float32), np.dtype(np.int64)  # dtype instances: cheaper astype arguments than types
# The seat columns of a (n_games, 1 + n_bidders) array (the sentinel is column 0), as a constant index.
_SEATS = (slice(None), slice(1, None))

# Bound once: module attribute lookups cost a measurable share of a few-games step.
_add, _subtract, _multiply = np.add, np.subtract, np.multiply
_fmax, _fmin, _rint, _floor = np.fmax, np.fmin, np.rint, np.floor
_greater, _greater_equal, _less_equal, _equal = np.greater, np.greater_equal, np.less_equal, np.equal
_logical_and, _logical_not, _negative = np.logical_and, np.logical_not, np.negative
_max_reduce = np.maximum.reduce
_right_shift, _bitwise_and = np.right_shift, np.bitwise_and

_new, _setattr = object.__new__, object.__setattr__

# Few-games money buffer: rows 0-10 the observed features (reserve and payoff since the last decision are money
# rows), then the submitted floats (counted with the busy row 9), ones (one game: the payoff's cost terms as a
# product with the submitted row) and the game payoff (money row 2).
_RAW_SF, _RAW_ONES, _RAW_GAME_PAYOFF = 11, 12, 16
_RAW_ROWS = 17
_RAW_ACC = slice(0, 17, 8)  # reserve, since, game payoff
_RAW_SB = slice(11, 8, -2)  # submitted, busy

# Score functions of the built-in rules (they never return NaN for the engine's finite, clipped inputs).
_BUILTIN_SCORES = frozenset(SCORING_RULES[name].score for name in ("price", "duration_per_price"))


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
        # The dict becomes the instance's __dict__ (no copy): the caller passes a fresh one.
        obj = _new(cls)
        _setattr(obj, "__dict__", data)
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
            from sb3_draco.envs.legacy_original_rules import OriginalRules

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
            occ = np.maximum(self._rel0 - clock, 0.0)
            bo = np.maximum(self._rel1 - clock, 0.0)
            pending = np.zeros(occ.shape, dtype=bool)
            created = np.full(occ.shape, -1, dtype=np.int64)
            step_in_game = t.copy()
        return GameState(
            reserve=_readonly(self._acc[self._cur, 0].T),
            free=_readonly(self._free_bn),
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
        return self._obs_bn.copy(order="K")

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
        if type(actions) is np.ndarray and (actions.dtype is _F64 or actions.dtype == _F64):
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
        if self._fast:
            return self._step_fast(a, mask)
        # Copy the read columns, seat-major and clipped, into the action buffer. A dot product with tiny weights
        # is finite iff every entry is (it cannot overflow): one cheap test, the slow path finds the entry.
        view = self._act_read
        if not math.isfinite(_vdot(a, self._finite_weights)):
            self._load_nonfinite(a, mask)
            np.minimum(view, self._hi, out=view)
        elif self._small:  # maximum then minimum: the clip ufunc's strided loop differs on signed zeros
            np.maximum(a.transpose(2, 1, 0)[: self._n_read], self._lo, out=view)
            np.minimum(view, self._hi, out=view)
        else:  # the clip ufunc (np.clip without its Python layer): one pass over the strided (transposing) read
            _clip(a.transpose(2, 1, 0)[: self._n_read], self._lo, self._hi, view)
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

    def _load_nonfinite(self, a: np.ndarray, mask: np.ndarray | None, lo: np.ndarray | None = None) -> None:
        """Slow path of the action load: NaN/inf somewhere. An error if a read entry is not finite."""
        k = self._n_read
        view = self._act_read
        np.copyto(view, a.transpose(2, 1, 0)[:k])
        read = self._free_bn if mask is None else self._free_bn & mask[:, None]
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
        np.maximum(view, self._lo if lo is None else lo, out=view)

    # ------------------------------------------------------------------ set-up
    def _setup(self) -> None:
        cfg = self._config
        B, n = self._n_games, cfg.n_bidders
        self._shape = (n, B)  # internal, seat-major
        self._action_shape = (B, n, 3)
        self._finite_weights = np.full((B, n, 3), 1e-200)  # |a| <= 1.8e308: the sum stays < 1e110
        self._forward = cfg.forward
        self._textbook = cfg.textbook
        self._finite_reserve = not cfg.unlimited_reserve
        self._dur_action = cfg.duration_rule == "action" and cfg.rules == "paper"
        self._sp = cfg.mechanism == "second_price"
        self._small = B < _SMALL_BATCH
        self._fast = self._small and cfg.rules == "paper"  # the few-games step (_step_fast)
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
        self._alpha, self._price, self._dur = act[0, 1:], act[1, 1:], act[2, 1:]
        self._values_row = act[4, 1:] if self._textbook else None
        self._lo = np.array([0.0, cfg.min_price, 1.0])[:k, None, None]
        self._hi = np.array([1.0, cfg.max_price, float(cfg.max_duration)])[:k, None, None]
        self._max_price = float(cfg.max_price)
        # One-hot best row as floats, and the winner gather: a matrix product for few games, flat indices for many.
        self._q_flat = act[1:].reshape(rows - 1, (n + 1) * B)
        if B < _SMALL_BATCH:
            # The one-hot rows are the diagonal blocks of a block-diagonal ((n + 1) B, B) matrix (the rest stays
            # 0): the winner's price, duration, index and value of every game are one 2-D product with it,
            # q_flat . W, the cheapest product numpy has (no gufunc machinery).
            self._gather = np.zeros(((n + 1) * B, B))
            item = self._gather.itemsize
            self._wf = np.lib.stride_tricks.as_strided(
                self._gather, shape=(n + 1, B), strides=(B * B * item, (B + 1) * item)
            )
        else:
            self._wf = np.zeros((n + 1, B))
        self._wf_seats = self._wf[1:]
        self._wf_sentinel = self._wf[0]
        # The gather's output (few games), reused: rows price, duration, index[, value] of each game's winner.
        self._w_out = np.zeros((rows - 1, B))
        self._w_rows = tuple(self._w_out)
        # Few games: the market memory (active bids, occupied seats, last price, last duration) followed by the
        # gather's index and value rows, so that a gather with a winner in every game writes the memory directly.
        self._game_w = np.zeros((rows + 1, B if self._fast else 0))
        self._w_game = self._game_w[2:]
        self._w_game_rows = tuple(self._w_game)
        self._row_offsets = np.arange(n + 1, dtype=np.float64) * B  # flat index of row r, game b: r * B + b
        self._cols_f = np.arange(B, dtype=np.float64)
        self._nan_if_none = np.zeros(n + 1)  # indexed by the winner: NaN at -1 (no winner), else 0
        self._nan_if_none[-1] = np.nan
        # np.nan's bit pattern (0x7ff8000000000000) as uint64 and int64 0-d arrays, for branch-free NaN masks.
        self._nan_bits_u = np.array(np.nan).view(np.uint64)
        self._nan_bits_i = np.array(np.nan).view(np.int64)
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
        self._bo_off = np.array(1.0 - mbd)
        self._alpha_flat, self._bo_c_flat = self._alpha.reshape(-1), self._bo_c.reshape(-1)
        self._rule = resolve_scoring(cfg.scoring, cfg.forward, cfg.mode, cfg.duration_rule)
        self._score_into = score_into(self._rule, cfg.forward, cfg.min_price)
        # A user rule may return NaN (that game then has no winner); the built-in rules cannot (finite clipped
        # inputs, prices floored), so only user rules pay for the NaN test of the best scores.
        self._nan_scores = self._rule.score not in _BUILTIN_SCORES
        # Scores of the eligible seats (-inf for the others), with the sentinel's score in row 0.
        self._masked_x = np.full((n + 1, B), -np.inf)
        self._masked_x[0] = _SENTINEL
        self._masked_seats = self._masked_x[1:]
        self._masked_flat = self._masked_x.reshape(-1)
        # Few games: the best score of each game, reduced into a persistent buffer. One game reduces the flat seat
        # vector into a 0-d view, so that the one-hot comparison with it is a plain call (no broadcasting).
        best_out = np.empty((B, 1))
        if B == 1:
            self._best_args: tuple[Any, ...] = (self._masked_flat, 0, None, best_out.reshape(()))
        else:
            self._best_args = (self._masked_x.T, 1, None, best_out, True)
        self._best = self._best_args[3]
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
        # 0-d arrays: as ufunc operands they cost less than Python floats (same numbers).
        self._cd0, self._ci0 = np.array(self._cost_delta), np.array(self._cost_idle)
        self._idle_payoff = float(np.add(0.0, self._ci0))  # 0 + idle, as the many-games step computes it
        self._cws0, self._bc0 = np.array(self._cost_win_submit), np.array(self._backoff_cost)
        self._setup_one_game()
        self._zero0, self._one0 = np.zeros(()), np.ones(())
        self._nan0, self._minus_inf0 = np.array(np.nan), np.array(-np.inf)
        self._ones_n = np.ones(n)
        self._penalty0, self._initial0 = np.array(self._penalty), np.array(cfg.initial_reserve)
        self._alone0 = np.array(self._alone_price)
        # Second price with the price rule: the payment is max(second, alone) (forward) or min(-second, alone)
        # (reverse), the same numbers as critical_payment (no NaN; no signed-zero tie unless min_price is -0.0).
        self._sp_price_rule = (
            self._sp
            and self._rule is SCORING_RULES["price"]
            and math.copysign(1.0, cfg.min_price) > 0
            and math.copysign(1.0, self._alone_price) > 0
        )
        self._s0 = np.zeros(())  # the clock after this step while every game is at the same step
        self._scale = scale = feature_scale(cfg)
        self._scale_08 = np.array([scale[_F_RESERVE], scale[_F_LAST_PAYOFF]])[:, None, None]
        self._scale_game = scale[_F_GAME][:, None]
        self._scale_time = scale[_F_TIME]
        self._length = cfg.game_length
        self._g32 = np.zeros((4, B), dtype=np.float32)
        self._time32 = np.zeros(B, dtype=np.float32)
        self._g32_b = self._g32[:, None, :]
        # Shared read-only results for the steps where nothing happens (saves allocations on the hot path).
        self._c_false = _constant((n, B), False, bool)
        self._c_nan = _constant((n, B), np.nan, np.float64)
        self._c_zero = _constant((n, B), 0.0, np.float64)
        self._c_false_b = _constant((B,), False, bool)
        self._c_nan_b = _constant((B,), np.nan, np.float64)
        self._c_none_b = _constant((B,), -1, np.int64)
        # The event fields of a step without bankruptcy or game end, already transposed.
        self._quiet = (
            self._c_zero.T,
            self._c_false.T,
            self._c_nan.T,
            self._c_false_b,
            self._c_nan_b,
        )
        # The result fields of a step without bankruptcy or game end (the others are set by every step), and the
        # private values of paper mode.
        self._res_quiet: dict[str, np.ndarray | None] = dict.fromkeys(STEP_RESULT_FIELDS)
        c_zero_t, c_false_t, c_nan_t = self._quiet[0:3]
        self._res_quiet.update(
            refill=c_zero_t,
            bankrupt=c_false_t,
            game_over=c_false_t,
            game_payoff=c_nan_t,
            extrinsic=c_nan_t,
            game_end=self._c_false_b,
            jain=self._c_nan_b,
            values=c_nan_t,
        )
        self._tmp = np.empty((n, B))
        self._obs_shape = (N_FEATURES, n, B)
        # Observation rows that never change: [own cost, n_bidders], the private value in paper mode, the
        # reserve when unlimited (0).
        self._const_rows = (
            ([_F_RESERVE] if not self._finite_reserve else [])
            + ([] if self._textbook else [_F_VALUE])
            + [_F_COST, _F_SEATS]
        )
        self._wt = np.zeros((3, B))  # per game: winner's payoff term, payment, release step
        self._wt_b = self._wt[:, None, :]
        self._wt_rows = (self._wt[0], self._wt[1], self._wt[2])
        self._uniform_01 = cfg.value_low == 0.0 and cfg.value_high == 1.0
        # The few-games step's (n_games, n_bidders) views of the persistent seat-major arrays.
        # alpha is not clipped by the few-games step: a threshold 0 is -inf there (clip(alpha) >= 0 always).
        thr_f = np.where(self._thr > 0, self._thr, -np.inf)
        lo_f = np.array([-np.inf, cfg.min_price, 1.0])[:k, None, None]
        hi_f = np.empty((k, n, B))
        hi_f[0], hi_f[1] = np.inf, cfg.max_price
        if k == 3:
            hi_f[2] = float(cfg.max_duration)
        # The clip runs in the actions' own layout (B, n, 3), where every operand is contiguous and of one shape:
        # one plain pass (the transposing read with broadcast bounds costs three plain calls on few games); one
        # assignment then writes the read columns seat-major. An unread duration column is clipped but not copied.
        B_fast = B if self._fast else 0  # the many-games step does not use them
        lo_a, hi_a = np.empty((B_fast, n, 3)), np.empty((B_fast, n, 3))
        lo_a[...] = [-np.inf, cfg.min_price, 1.0]
        hi_a[...] = [np.inf, cfg.max_price, float(cfg.max_duration) if k == 3 else np.inf]
        clipped = np.empty((B_fast, n, 3))
        self._fast_bounds = (lo_f, hi_f, lo_a, hi_a, clipped, clipped.T[:k])
        self._zero_price_floor = cfg.min_price == 0.0 and math.copysign(1.0, cfg.min_price) > 0
        self._negative_zero_floor = cfg.min_price == 0.0 and not self._zero_price_floor
        self._fast_views = (
            self._alpha.T,
            self._price.T,
            self._dur.T,
            thr_f.T,
            self._masked_x.T,
            self._masked_seats.T,
            self._wf.T,
            self._wf_seats.T,
            self._tmp.T,
            self._bo_c.T,
            self._wt[:, :, None],
        )
        self._score_fast = bind_score_into(
            self._rule, cfg.forward, cfg.min_price, self._price.T, self._dur.T, self._masked_seats.T
        )

    def _setup_one_game(self) -> None:
        """The constants of the one-game forms of the few-games step (``n_games == 1``; see ``_step_fast``)."""
        cfg = self._config
        one = self._fast and self._n_games == 1
        # The payoff's cost terms and the winner's spread as matrix products, (cd, ci) . (submitted, 1) and
        # (3, 1) x (1, n): each is one call where elementwise products and sums take two, or broadcast. A product's
        # zeros are all +0.0 (elementwise ones have the sign of their factors), so they are used only where that
        # sign cannot show: every payoff is nonzero before the winner's term (a carrying cost), payments are >= +0
        # (min_price is not -0.0), release steps are >= 1.
        self._one_game_products = one and cfg.carrying_cost > 0 and math.copysign(1.0, cfg.min_price) > 0
        self._cd_ci = np.array([[self._cost_delta, self._cost_idle]])
        # A built-in rule without reserve price: the scores are computed from the price result (NaN where not
        # submitted).
        self._score_of_price: Callable[[np.ndarray, np.ndarray], object] | None = None
        if one and not self._nan_scores and cfg.reserve_price is None:
            self._score_of_price = bind_score_of_price(self._rule, cfg.forward, cfg.min_price, self._dur.T)
        # The winner index as a shared read-only array, read off the gathered index (0-d view).
        self._winner_one = tuple(_constant((1,), k, np.int64) for k in range(cfg.n_bidders))
        self._w_index0 = self._w_game[2, 0, ...] if one else np.zeros(())

    def _init_state(self) -> None:
        cfg = self._config
        self._state_cache = None
        n, B = self._shape
        # Observation buffer (F, n, B), float32, already normalised; constant rows are written once here.
        scale = self._scale
        obs = self._obs = np.zeros((N_FEATURES, n, B), dtype=np.float32)
        obs[_F_COST] = cfg.carrying_cost * scale[_F_COST]
        obs[_F_SEATS] = 1.0 * scale[_F_SEATS]
        # Each constant row holds one number: filled (a write) rather than copied (a read and a write).
        self._obs_const = tuple((row, obs[row, 0, 0]) for row in self._const_rows)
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
        if self._fast:
            # Few games, paper rules: money, the counted floats and the observed features of each parity in one
            # buffer (features in rows 0-10, unscaled): the observation is one product with the scales.
            raw = np.zeros((2, _RAW_ROWS, n, B))
            raw[:, _F_COST] = cfg.carrying_cost
            raw[:, _F_SEATS] = 1.0
            acc = self._acc = raw[:, _RAW_ACC]
            sb: tuple[np.ndarray, np.ndarray] = (raw[0, _RAW_SB], raw[1, _RAW_SB])
        else:
            acc = self._acc = np.zeros((2, 3, n, B))
            sb_one = np.zeros((2, n, B))
            sb = (sb_one, sb_one)
        acc[:, 0] = cfg.initial_reserve
        self._cur = 0
        # [submitted, not free] as floats of each parity (the same arrays for many games): one reduction counts
        # both.
        self._sb_p = sb
        self._sf_p, self._busy_p = (sb[0][0], sb[1][0]), (sb[0][1], sb[1][1])
        self._acc_reserve_flat = (acc[0, 0].reshape(-1), acc[1, 0].reshape(-1))
        self._acc_views = (acc[0], acc[1])
        self._acc_rows = ((acc[0, 0], acc[0, 1], acc[0, 0:2]), (acc[1, 0], acc[1, 1], acc[1, 0:2]))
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
        self._rel1_flat = self._rel1.reshape(-1)
        self._release_flat = self._release[0].reshape(-1)
        self._counters = np.zeros((2, n, B))  # original rules: [service countdown, unused]
        self._free_bn = np.ones((B, n), dtype=bool)  # (B, n): the last result's free (never written in place)
        if self._fast:  # active_bids, occupied_bidders, last_price, last_duration
            self._game = self._game_w[:4]
            self._game.fill(0.0)
        else:
            self._game = np.zeros((4, B))
        self._game_col = self._game[:, :, None]  # (4, B, 1): per seat in the few-games layout
        self._game_counts, self._game_pd = self._game[0:2], self._game[2:4]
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
        self._obs_bn = self._obs.transpose(2, 1, 0)
        if self._fast:
            self._init_fast(raw)

    def _init_fast(self, raw: np.ndarray) -> None:
        """Views of the few-games step: every per-seat array as its ``(n_games, n_bidders)`` transpose, so that the
        arrays it creates are the results without transposing (and stay seat-major in memory)."""
        lo = 0 if self._finite_reserve else 1  # the unlimited reserve (inf) is not observed: row 0 stays 0
        obs64 = np.zeros(self._obs_shape)
        self._obs64_out = obs64.transpose(2, 1, 0)
        out = self._obs64_out[:, :, lo:]
        scale_t = np.ascontiguousarray(
            np.broadcast_to(self._scale[:, None, None], self._obs_shape)
        ).transpose(2, 1, 0)[:, :, lo:]
        self._fast_parity = tuple(
            (
                raw[p, _RAW_GAME_PAYOFF].T,  # game payoff
                raw[p, 0].T,  # reserve
                raw[p, _F_LAST_PAYOFF].T,  # since
                raw[p, _F_OCCUPIED].T,  # busy
                raw[p, _RAW_SF].T,  # submitted
                raw[p, _RAW_SB].transpose(0, 2, 1),  # [submitted, busy]
                raw[p, _F_GAME].transpose(0, 2, 1),  # market memory (4, B, n)
                raw[p, _F_TIME].T,  # steps left
                raw[p, _F_VALUE].T,  # private values
                raw[p, 0:N_FEATURES].transpose(2, 1, 0)[:, :, lo:],  # observed features (B, n, F)
            )
            for p in (0, 1)
        )
        self._fast_obs = (scale_t, out, self._obs64_out)
        # The winner's payoff term, payment and release step spread over the seats (reused buffer), seat-major in
        # memory like the rows they are added to (same memory order: plain calls).
        spread_seat_major = np.empty((3, *self._shape))
        spread = spread_seat_major.transpose(0, 2, 1)
        self._fast_spread = (spread, tuple(spread), spread_seat_major.reshape(3, -1))
        # One game: the payoff's cost terms as a product with the submitted and ones rows (see _setup_one_game).
        raw[:, _RAW_ONES] = 1.0
        self._sf_ones = (raw[0, _RAW_SF : _RAW_ONES + 1, :, 0], raw[1, _RAW_SF : _RAW_ONES + 1, :, 0])
        self._fast_state = (self._rel0.T, self._rel1.T, self._pay_acc.T)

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
        np.logical_not(self._free_bn.T, out=obs[_F_OCCUPIED])
        # Per game, scaled in float32 first (broadcasting with a cast is slow on large arrays).
        np.copyto(obs[_F_TIME], np.multiply(self._steps_left, self._scale_time, out=self._time32))

    def _draw_values(self) -> np.ndarray:
        cfg = self._config
        if self._uniform_01:  # the same numbers as uniform(0, 1): 0 + 1 * u
            return self._rng.random(self._shape)
        return self._rng.uniform(cfg.value_low, cfg.value_high, self._shape)

    def _set_free(self, free: np.ndarray) -> None:
        """Set the seats' ``free`` mask, seat-major (rules="original"; the paper step keeps ``busy`` itself)."""
        self._free_bn = free.T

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
    def _step_fast(self, a: np.ndarray, mask: np.ndarray | None) -> StepResult:
        """One step of rules="paper" (paper and textbook modes) for few games, where the cost is the number of
        numpy calls: every per-seat array is a ``(n_games, n_bidders)`` view of seat-major memory, so that new
        arrays are the results without transposing; the winner's values come from one matrix product with the
        one-hot best rows; the observation is one product of the feature rows of the money buffer with the scales.
        The numbers are bit for bit those of the engine's earlier few-games step (tests/test_game_golden.py); they
        differ from :meth:`_step_paper`'s only in the sign of some zeros, as they always did (an input price -0.0
        at a price floor +0.0 becomes +0.0 here; an idle seat's payoff -0.0 may become +0.0 here)."""
        B = self._n_games
        alpha, price, dur, thr, masked_x, masked, wf, wf_seats, tmp, bo_c, wt_b = self._fast_views
        rel0, rel1, pay_acc = self._fast_state
        cur = self._cur
        game_acc, reserve, since, busy, _, _, _, _, _, _ = self._fast_parity[cur]
        game_acc_n, reserve_n, since_n, busy_n, sf_n, sb_n, game_n, time_n, value_n, feat_n = (
            self._fast_parity[1 - cur]
        )
        # Load the read columns, seat-major, clipped to the documented ranges (see the finite test in step): price
        # to [min_price, max_price], then at most the reserve (min(clip(x), r) is clip(x) with the bound
        # min(max_price, r): min is exact), duration to [1, max]. These bounds are > 0, so the clip's numbers are
        # those of maximum then minimum (no signed-zero tie), except that an input -0.0 stays -0.0 where
        # min_price is +0.0: adding +0.0 makes it +0.0, as maximum(-0.0, +0.0) does. alpha is not clipped: the
        # thresholds are compared as clip(alpha) would be (0 -> -inf), and the backoff length clips it itself.
        # fmin is minimum here (no NaN; reserves are > 0 at the start of a step).
        view = self._act_read
        if not math.isfinite(_vdot(a, self._finite_weights)):
            lo, hi = self._fast_bounds[0:2]
            self._load_nonfinite(a, mask, lo)
            np.minimum(view, hi, out=view)
        elif self._negative_zero_floor:  # min_price = -0.0: maximum's signed-zero ties (returns the bound)
            lo, hi = self._fast_bounds[0:2]
            np.maximum(a.T[: self._n_read], lo, out=view)
            np.minimum(view, hi, out=view)
        else:  # clipped in the actions' layout (one plain pass), then copied seat-major
            _, _, lo_a, hi_a, clipped, clipped_read = self._fast_bounds
            _clip(a, lo_a, hi_a, clipped)
            view[...] = clipped_read
        if self._finite_reserve:
            _fmin(price, reserve, price)
        if self._zero_price_floor:
            _add(price, self._zero0, price)
        if self._dur_action:
            _rint(dur, dur)

        # Clocks: s_next is the clock after this step (release steps are in its units); s_seat its per-seat form.
        if mask is None and self._sync:
            s_next: np.ndarray = self._s0
            s_next[()] = self._clock_s + 1
            s_seat = s_next
            t_next = self._t_s + 1
            n_ended = B if t_next >= self._length else 0
            ended = None
        else:
            self._desync()
            inc: int | np.ndarray = 1 if mask is None else mask
            s_next = self._clock_a + inc
            s_seat = s_next[:, None]
            t_next_a = self._t_a + inc
            ended = t_next_a >= self._length
            n_ended = int(_count(ended))

        # Decisions of the free seats of the active games (fresh arrays: the results keep them).
        free = self._free_bn
        deciding = free if mask is None else free & mask[:, None]
        if self._backoff_possible:
            submit = _greater_equal(alpha, thr)
            _logical_and(submit, deciding, submit)
            backoff = _greater(deciding, submit)  # deciding and not submitting
        else:  # every threshold is 0 <= alpha: every deciding seat submits
            submit = deciding.copy(order="K") if deciding is free else deciding
            backoff = self._quiet[1]
        if self._reserve_price is None:
            eligible = submit
        else:
            r = self._reserve_price
            eligible = submit & ((price >= r) if self._forward else (price <= r))
        sf_n[...] = submit
        # Winner: best score among eligible seats (the sentinel, column 0, when none), uniform random tie-break.
        score_of_price = self._score_of_price
        if score_of_price is None:
            # Not submitted: NaN in the price result; not eligible: -inf score (two putmasks, no masked ufunc).
            not_submit = _logical_not(submit)
            not_eligible = not_submit if eligible is submit else _logical_not(eligible)
            self._score_fast()
            _putmask(masked, not_eligible, self._minus_inf0)
            price_out = price.copy()
            _putmask(price_out, not_submit, self._nan0)
        else:
            # The price result first (NaN where not submitted): the built-in rules score its NaN prices NaN, and
            # fmax turns them into -inf (no negated mask; fmax(x, -inf) is x for any other x).
            price_out = self._quiet[2].copy()  # the NaN constant (1, n)
            _putmask(price_out, submit, price)
            score_of_price(price_out, masked)
            _fmax(masked, self._minus_inf0, masked)
        if B == 1:
            # One game: the first best row by argmax (a third of the reduction's cost; NaN scores: the first NaN)
            # and the seats' one-hot row by one comparison. The best row is unique iff the seats' count is 1 for a
            # seat (i > 0) and 0 for the sentinel; anything else (ties, a NaN best, a seat tied with the sentinel)
            # takes the exact path. The sentinel's one-hot entry stays 0: the gather only runs with a winner.
            i = self._masked_flat.argmax()
            best = self._masked_flat[i, ...]
            won = _equal(masked, best)
            n_win = 1 if i else 0
            if _count(won) != n_win:
                won = self._break_ties(eligible.T, _equal(masked_x, best).T).T[_SEATS]
                n_win = int(_count(won))
            wf_seats[...] = won
        else:
            _max_reduce(*self._best_args)
            best = self._best
            won_x = _equal(masked_x, best)
            # A tie somewhere, or a NaN best score (no best row: it could hide a tie elsewhere from the count).
            if _count(won_x) != B or (self._nan_scores and np.isnan(best).any()):
                won_x = self._break_ties(eligible.T, won_x.T).T
            wf[...] = won_x
            won = won_x[_SEATS]
            n_win = B - int(_count(self._wf_sentinel))

        # Payoff: carrying cost for all, joining + entry for participants, backoff cost, winner's payoff.
        if mask is None:
            cost_idle: np.ndarray = self._ci0
        else:
            # Inactive games: busy, and book nothing.
            inactive_f = np.logical_not(mask).astype(np.float64)[:, None]
            cost_idle = np.where(mask, self._cost_idle, 0.0)[:, None]
        if self._one_game_products and mask is None:  # (cd, ci) . (submitted, 1): two terms, ci != 0
            payoff = _dot(self._cd_ci, self._sf_ones[1 - cur])
        elif self._cost_delta:
            payoff = _multiply(sf_n, self._cd0)
            payoff += cost_idle
        else:
            payoff = _add(self._quiet[0], cost_idle)
        if self._backoff_cost and self._backoff_possible:  # x - 0 is x: subtract only where backing off
            _subtract(payoff, self._bc0, payoff, where=backoff)
        clearing: np.ndarray = self._c_nan_b
        if n_win:
            # Winner's price, duration, index and value: one product with the block-diagonal one-hot rows. When every
            # game has a winner, the product writes the price and duration straight into the market memory.
            if n_win == B:
                _dot(self._q_flat, self._gather, self._w_game)
                w = self._w_game_rows
            else:
                _dot(self._q_flat, self._gather, self._w_out)
                w = self._w_rows
            bid_w, d_w = w[0], w[1]
            # One game: the winner's index as a shared read-only array (no conversion of the gathered float).
            winner = self._winner_one[int(self._w_index0)] if B == 1 else w[2].astype(_I64)
            wt0, wt1, wt2 = self._wt_rows
            cws = self._cws0
            if self._sp:  # the runner-up: the best eligible score but the winner's (the sentinel stays)
                _putmask(masked, won, self._minus_inf0)
                second = _max_reduce(masked, axis=1)
                if self._sp_price_rule:  # critical_payment of the price rule, in one or two calls
                    if self._forward:  # where(second == -inf, alone, second), then at least the reserve price
                        clearing = _fmax(second, self._alone0)
                    else:  # where(second == -inf, alone, -second), then at most the reserve price
                        clearing = _fmin(_negative(second), self._alone0)
                else:
                    clearing = critical_payment(
                        self._rule, second, d_w, self._forward, self._alone_price, self._reserve_price
                    )
            else:
                clearing = bid_w
            if self._textbook:
                if self._forward:
                    _subtract(w[3], clearing, wt0)
                else:
                    _subtract(clearing, w[3], wt0)
                wt1[...] = clearing
                if self._cost_win_submit:  # x - 0 is x: skipped without costs
                    _subtract(wt0, cws, wt0)
            elif self._forward:
                _multiply(clearing, d_w, wt1)
                _subtract(bid_w, clearing, wt0)
                _multiply(wt0, d_w, wt0)
                if self._cost_win_submit:
                    _subtract(wt0, cws, wt0)
            else:
                _multiply(clearing, d_w, wt1)
                _subtract(wt1, cws, wt0)
            # The winner of step s is released at s + d + 1 (its old release step is <= s).
            _add(d_w, s_next, wt2)
            # Per seat: the winner's payoff term, payment and release step in one product. fmax is maximum here
            # (release steps are finite and >= +0).
            spread, spread_rows, spread_flat = self._fast_spread
            if self._one_game_products:  # the outer product of the winner's terms and its one-hot row
                _dot(self._wt, wf_seats, spread_flat)
            else:
                _multiply(wf_seats, wt_b, spread)
            _add(payoff, spread_rows[0], payoff)
            pay_seat = spread_rows[1].copy()  # a result: the buffer is reused
            _add(pay_acc, pay_seat, pay_acc)
            _fmax(rel0, spread_rows[2], rel0)
            # The clearing price now: the gather's rows are overwritten by later steps (and a game end clears the
            # market memory).
            if n_win == B:
                clearing_out = clearing.copy() if clearing is bid_w else clearing
            else:
                clearing_out = clearing + self._nan_if_none[winner]
        else:
            winner = self._c_none_b
            pay_seat = self._quiet[0]
            clearing_out = self._c_nan_b

        # Money: since (reset where the seat decides), reserve, game payoff; the next buffer gets the sums, row by
        # row (three plain additions cost less than one broadcast over the stacked rows).
        _multiply(since, busy if mask is None else _fmax(busy, inactive_f), since)
        _add(reserve, payoff, reserve_n)
        _add(since, payoff, since_n)
        _add(game_acc, payoff, game_acc_n)
        if not self._finite_reserve:
            any_bankrupt = False
        elif B == 1:  # the smallest reserve by argmin: cheaper than a comparison and a count
            flat = self._acc_reserve_flat[1 - cur]
            any_bankrupt = bool(flat[flat.argmin()] <= 0.0)
        else:
            any_bankrupt = bool(_count(_less_equal(reserve_n, self._zero0)))

        # Backoff for k steps: released at s + k.
        if self._backoff_possible and _count(backoff):
            left = _fmax(alpha, self._zero0, tmp)  # clip(alpha) where backing off (alpha < threshold <= 1)
            _multiply(left, bo_c, left)
            left += self._bo_off
            _floor(left, left)  # -(k - 1)
            _subtract(s_seat, left, rel1, where=backoff)

        # The result's fields: a copy of the quiet step's (a dict copy is far cheaper than a dict display).
        res = self._res_quiet.copy()
        if any_bankrupt or n_ended:
            refill, bankrupt, game_over, game_payoff, extrinsic, game_end, jain = self._events(
                payoff.T, self._acc_views[cur], self._acc_views[1 - cur], any_bankrupt, ended, n_ended, True
            )
            res["refill"] = refill.T
            res["bankrupt"] = bankrupt.T
            res["game_over"] = game_over.T
            res["game_payoff"] = game_payoff.T
            res["extrinsic"] = extrinsic.T
            res["game_end"] = game_end
            res["jain"] = jain

        # Free at the next step: service and backoff both over.
        free_n = _less_equal(_fmax(rel0, rel1, tmp), s_seat)
        self._free_bn = free_n
        busy_n[...] = free_n
        _subtract(self._one0, busy_n, busy_n)

        # Market memory of each game (cleared at a game end).
        game = self._game
        if n_ended < B:
            # Bids and occupied seats: sums of 0/1 floats (exact), as a product with ones (cheaper than a reduce).
            if mask is None:
                _dot(sb_n, self._ones_n, self._game_counts)
            else:  # an inactive game keeps its market memory (its occupied count is unchanged anyway)
                counts = _dot(sb_n, self._ones_n)
                np.copyto(game[0], counts[0], where=mask)
                game[1] = counts[1]
            if n_win == B:  # the gather wrote the winner's price and duration; SP: the payment instead
                if clearing is not bid_w:
                    game[2] = clearing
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
            time_n.fill(self._length - self._t_s)
        else:
            if n_ended:
                t_next_a *= ~ended
            self._clock_a = s_next
            self._t_a = t_next_a
            self._steps_left = steps_left = self._length - t_next_a.astype(np.float64)
            time_n[...] = steps_left[:, None]
            if mask is not None and s_next[0] == s_next[-1]:
                self._maybe_resync()
        self._n_steps += 1
        self._cur = 1 - cur

        # Observation: the features (market memory per seat, steps left, private values) times the scales.
        game_n[...] = self._game_col
        values = self._values
        if self._textbook:
            nxt = self._draw_values()
            if mask is not None:  # drawn for every game, kept only for the active ones
                np.copyto(nxt, values, where=~mask)
            self._values = nxt
            assert self._values_row is not None
            self._values_row[...] = nxt
            value_n[...] = nxt.T
        scale_t, obs_out, obs64 = self._fast_obs
        _multiply(feat_n, scale_t, obs_out)
        self._obs_bn = obs = obs64.astype(_F32)

        res["obs"] = obs
        res["payoff"] = payoff
        res["free"] = free_n
        res["participated"] = submit
        res["won"] = won
        res["backed_off"] = backoff
        res["price"] = price_out
        res["payment"] = pay_seat
        res["clearing_price"] = clearing_out
        res["winner"] = winner
        if values is not self._c_nan:
            res["values"] = values.T
        result = _new(StepResult)  # as StepResult._build, inlined
        _setattr(result, "__dict__", res)
        return result

    def _step_paper(self, mask: np.ndarray | None) -> StepResult:
        """One step of rules="paper" (paper and textbook modes), many games (see :meth:`_step_fast` for few)."""
        n, B = self._shape
        alpha, price, dur = self._alpha, self._price, self._dur
        cur = self._cur
        acc, acc_next = self._acc_views[cur], self._acc_views[1 - cur]
        # act is clipped to the documented ranges: alpha [0, 1], price [min, max], duration [1, max]. fmin is
        # minimum here (no NaN; reserves are > 0 at the start of a step, so no signed-zero tie) and much cheaper.
        if self._finite_reserve and self._r_min < self._max_price:  # cannot bind otherwise
            np.fmin(price, acc[0], price)
        if self._dur_action:
            np.rint(dur, dur)

        # Clocks: s_next is the clock after this step (release steps are in its units), per game if needed.
        if mask is None and self._sync:
            s_next: np.ndarray = self._s0
            s_next[()] = self._clock_s + 1
            t_next = self._t_s + 1
            n_ended = B if t_next >= self._length else 0
            ended = None
        else:
            self._desync()
            inc: int | np.ndarray = 1 if mask is None else mask
            s_next = self._clock_a + inc
            t_next_a = self._t_a + inc
            ended = t_next_a >= self._length
            n_ended = int(_count(ended))

        # Decisions of the free seats of the active games; every array is fresh (the results keep them).
        free = self._free_bn.T
        deciding = free if mask is None else free & mask
        if self._backoff_possible:
            submit = np.greater_equal(alpha, self._thr)
            np.logical_and(submit, deciding, submit)
            backoff = np.greater(deciding, submit)  # deciding and not submitting
        else:  # every threshold is 0 <= alpha: every deciding seat submits
            submit = deciding.copy() if deciding is free else deciding
            backoff = self._c_false
        if self._reserve_price is None:
            eligible = submit
        else:
            r = self._reserve_price
            eligible = submit & ((price >= r) if self._forward else (price <= r))
        sf = self._sf_p[0]  # submit as floats (with busy below: one reduction counts both)
        sf[...] = submit

        # Winner: best score among eligible seats (the sentinel, row 0, when none), uniform random tie-break.
        masked_x, masked = self._masked_x, self._masked_seats
        # Branch-free (masked writes are slow on large random masks): min(score, +inf or -inf).
        self._score_into(price, dur, masked)
        cap = np.subtract(sf if eligible is submit else eligible, 0.5, out=self._tmp)
        cap *= np.inf  # +-0.5 * inf: never 0 * inf
        # fmin is minimum for the built-in rules' finite scores; a user rule's NaN must propagate.
        (np.minimum if self._nan_scores else np.fmin)(masked, cap, out=masked)
        best = np.maximum.reduce(masked_x, axis=0)
        won_x = np.equal(masked_x, best)
        # A tie somewhere, or a NaN best score (no best row: it could hide a tie elsewhere from the count).
        if _count(won_x) != B or (self._nan_scores and np.isnan(best).any()):
            won_x = self._break_ties(eligible, won_x)
        n_win = B - int(_count(won_x[0]))

        # Payoff: carrying cost for all, joining + entry for participants, backoff cost, winner's payoff (with the
        # trash row 0 of the winner scatter).
        if mask is None:
            cost_idle: np.ndarray = self._ci0
        else:
            inactive_f = np.logical_not(mask).astype(np.float64)  # inactive games: busy, and book nothing
            cost_idle = np.where(mask, self._cost_idle, 0.0)
        payoff_x = np.empty((n + 1, B))
        payoff_x[0] = 0.0
        payoff = payoff_x[1:]
        if self._cost_delta:
            np.multiply(sf, self._cd0, payoff)
            payoff += cost_idle
        elif mask is None:  # 0 + idle everywhere: one number, written (not computed from a zero array)
            payoff.fill(self._idle_payoff)
        else:
            np.add(self._c_zero, cost_idle, payoff)
        if self._backoff_cost and self._backoff_possible:  # x - 0 is x: subtract only where backing off
            np.subtract(payoff, self._bc0, payoff, where=backoff)
        clearing: np.ndarray = self._c_nan_b
        if n_win:
            wf = self._wf
            wf[...] = won_x
            # Winner's price, duration, index and value through the flat index of the best row (row 0, the
            # sentinel, where nobody wins).
            fw_f = np.matmul(self._row_offsets, wf)
            fw_f += self._cols_f
            fw = fw_f.astype(np.intp)
            w = self._q_flat.take(fw, axis=1)
            bid_w, d_w = w[0], w[1]
            winner = w[2].astype(np.int64)
            wt0, wt1, wt2 = self._wt_rows
            cws = self._cws0
            if self._sp:  # the runner-up: the best eligible score but the winner's
                # The winner's score to -inf through its flat index (one entry per game, no masked pass over every
                # seat); where nobody wins that is the sentinel's, restored afterwards.
                self._masked_flat[fw] = -np.inf
                second = np.maximum.reduce(masked, axis=0)
                if n_win < B:
                    masked_x[0] = _SENTINEL
                clearing = critical_payment(
                    self._rule, second, d_w, self._forward, self._alone_price, self._reserve_price
                )
            else:
                clearing = bid_w
            if self._textbook:
                if self._forward:
                    np.subtract(w[3], clearing, wt0)
                else:
                    np.subtract(clearing, w[3], wt0)
                np.copyto(wt1, clearing)
                if self._cost_win_submit:  # x - 0 is x: skipped without costs
                    np.subtract(wt0, cws, wt0)
            elif self._forward:
                np.multiply(clearing, d_w, wt1)
                np.subtract(bid_w, clearing, wt0)
                np.multiply(wt0, d_w, wt0)
                if self._cost_win_submit:
                    np.subtract(wt0, cws, wt0)
            else:
                np.multiply(clearing, d_w, wt1)
                np.subtract(wt1, cws, wt0)
            # The winner of step s is released at s + d + 1 (its old release step is <= s).
            np.add(d_w, s_next, wt2)
            # Per seat: the winner's payoff term, payment and release step; one entry per game: scattering is
            # cheaper than products over every seat.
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
        busy_next = self._busy_p[0]  # the same array in both parities (many games)
        busy = busy_next if mask is None else np.fmax(busy_next, inactive_f)
        since = self._acc_rows[cur][1]
        acc08_next = self._acc_rows[1 - cur][2]
        np.multiply(since, busy, since)
        if self._finite_reserve:
            np.add(acc, payoff, acc_next)
        else:  # an unlimited reserve stays inf (inf + finite payoff) in both buffers: not added
            np.add(acc[1:], payoff, acc_next[1:])
        any_bankrupt = False
        if self._finite_reserve:
            low = np.minimum.reduce(self._acc_reserve_flat[1 - cur])
            if low <= 0.0:
                any_bankrupt = True
            else:
                self._r_min = float(low)

        # Backoff for k steps: released at s + k (> the seat's old release step).
        n_backoff = int(_count(backoff)) if self._backoff_possible else 0
        if 8 * n_backoff < backoff.size and n_backoff:  # few seats: on their flat indices
            idx = np.flatnonzero(backoff)
            left = self._alpha_flat[idx] * self._bo_c_flat[idx]
            left += self._bo_off
            np.floor(left, left)  # -(k - 1)
            self._rel1_flat[idx] = (s_next if ended is None else s_next[idx % B]) - left
        elif n_backoff:
            left = np.multiply(alpha, self._bo_c, self._tmp)
            left += self._bo_off
            np.floor(left, left)
            # Masked writes are slow on large arrays: max with 0 where not backing off (releases >= +0).
            np.subtract(s_next, left, left)
            np.multiply(left, backoff, left)
            np.fmax(self._rel1, left, self._rel1)

        if any_bankrupt or n_ended:
            refill, bankrupt, game_over, game_payoff, extrinsic, game_end, jain = self._events(
                payoff, acc, acc_next, any_bankrupt, ended, n_ended
            )
            event_fields = (refill.T, bankrupt.T, game_over.T, game_payoff.T, extrinsic.T, game_end, jain)
        else:
            c_zero_t, c_false_t, c_nan_t, c_false_b, c_nan_b = self._quiet
            event_fields = (c_zero_t, c_false_t, c_false_t, c_nan_t, c_nan_t, c_false_b, c_nan_b)

        # Free at the next step: service and backoff both over.
        busy_until = np.fmax(self._rel0, self._rel1, self._tmp)
        free_next = np.less_equal(busy_until, s_next)
        self._free_bn = free_next.T
        np.greater(busy_until, s_next, out=busy_next)  # as floats, in one pass

        # Market memory of each game (cleared at a game end).
        game = self._game
        if n_ended < B:
            if mask is None:
                np.add.reduce(self._sb_p[0], axis=1, out=self._game_counts)  # bids, occupied seats
            else:  # an inactive game keeps its market memory (its occupied count is unchanged anyway)
                counts = np.add.reduce(self._sb_p[0], axis=1)
                np.copyto(game[0], counts[0], where=mask)
                game[1] = counts[1]
            if n_win == B:
                if clearing is bid_w:
                    np.copyto(self._game_pd, w[0:2])
                else:
                    game[2] = clearing
                    game[3] = d_w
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
            self._clock_a = s_next
            self._t_a = t_next_a
            steps_left = self._length - t_next_a.astype(np.float64)
            if mask is not None and s_next[0] == s_next[-1]:
                self._maybe_resync()
        self._n_steps += 1
        self._cur = 1 - cur

        # Observation: a fresh buffer (the results keep it), constant rows filled, the others written once.
        obs = np.empty(self._obs_shape, dtype=np.float32)
        for row, value in self._obs_const:
            obs[row].fill(value)
        rows_08, row_value, row_game = obs[0:9:8], obs[_F_VALUE], obs[_F_GAME]
        row_occupied, row_time, row_since = obs[_F_OCCUPIED], obs[_F_TIME], obs[_F_LAST_PAYOFF]
        if self._finite_reserve:
            np.multiply(acc08_next, self._scale_08, rows_08)
        else:
            np.multiply(acc_next[1], self._scale[_F_LAST_PAYOFF], row_since)
        values = self._values
        if self._textbook:
            nxt = self._draw_values()
            if mask is not None:  # drawn for every game, kept only for the active ones
                np.copyto(nxt, values, where=~mask)
            self._values = nxt
            assert self._values_row is not None
            self._values_row[...] = nxt
            np.multiply(nxt, self._scale[_F_VALUE], row_value)
        # Per game first (broadcasting into float32 is slow on large arrays).
        np.multiply(game, self._scale_game, self._g32)
        np.copyto(row_game, self._g32_b)
        np.copyto(row_occupied, busy_next)
        if ended is None:
            row_time.fill(steps_left * self._scale_time)
        else:  # per game: scaled in float32 first (broadcasting with a cast is slow)
            np.copyto(row_time, np.multiply(steps_left, self._scale_time, out=self._time32))
        self._steps_left = steps_left  # type: ignore[assignment]
        self._obs = obs
        self._obs_bn = obs_bn = obs.transpose(2, 1, 0)
        # price where submitted, NaN elsewhere, branch-free (np.where is slow on random masks) and without a
        # floating-point exception, on the bits: NaN's bit pattern shifted right by the bits of the submitted float
        # (1.0: a shift by >= 64 bits, giving 0; 0.0: no shift) is +0.0 or NaN, and price - (+0.0) is price
        # exactly (signed zeros included), price - NaN this NaN (np.nan's bits).
        zero_or_nan = _right_shift(self._nan_bits_u, sf.view(np.uint64)).view(np.float64)
        price_out = _subtract(price, zero_or_nan, zero_or_nan)

        if n_win == B:
            clearing_out = clearing  # a view of this step's fresh winner gather (or a fresh SP payment)
        elif n_win:  # + 0.0 (a winner: winner & NaN bits is 0) or NaN (-1, all bits set), branch-free
            clearing_out = _add(clearing, _bitwise_and(winner, self._nan_bits_i).view(np.float64))
        else:
            clearing_out = self._c_nan_b
        refill_t, bankrupt_t, game_over_t, game_payoff_t, extrinsic_t, game_end, jain = event_fields
        return StepResult._build(
            {
                "obs": obs_bn,
                "payoff": payoff.T,
                "refill": refill_t,
                "free": free_next.T,
                "participated": submit.T,
                "won": won_x[1:].T,
                "backed_off": backoff.T,
                "price": price_out.T,
                "payment": pay_seat.T,
                "bankrupt": bankrupt_t,
                "game_over": game_over_t,
                "game_payoff": game_payoff_t,
                "extrinsic": extrinsic_t,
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
            won, _, _ = select_winner(self._masked_seats, eligible, self._rng, 0)
            exact = np.empty_like(won_x)
            exact[1:] = won
            exact[0] = ~won.any(axis=0)  # a NaN best score: nobody wins that game
            return exact
        # Ties among real seats: the tied seat with the largest uniform key wins. One key per seat and game is
        # drawn for every game (the stream does not depend on where the ties are); only the tied games are
        # worked on (the others keep their one best row).
        won = won_x[1:]
        keys = self._rng.random(won.shape)
        tied = np.flatnonzero(per_game > 1)
        k = keys[:, tied]
        k += 1.0
        k *= won[:, tied]
        won_tied = k == np.maximum.reduce(k, axis=0)
        if np.count_nonzero(won_tied) != tied.size:  # equal keys (probability ~1e-16): the first
            won_tied &= np.cumsum(won_tied, axis=0) == 1
        won[:, tied] = won_tied
        return won_x

    def _events(
        self,
        payoff: np.ndarray,
        acc: np.ndarray,
        acc_next: np.ndarray,
        any_bankrupt: bool,
        ended: np.ndarray | None,
        n_ended: int,
        masked: bool = False,
    ) -> tuple[np.ndarray, ...]:
        """Bankruptcies and game ends of this step (refills, restarts) and their result fields (seat-major).

        ``masked``: bankruptcies alone are handled with masked operations (fewer calls than the flat indices,
        cheaper for few games); the numbers are the same."""
        cfg = self._config
        B = self._n_games
        new_reserve = acc_next[0]
        game_acc = acc_next[2]
        refill = self._c_zero
        bankrupt = self._c_false
        game_end = self._c_false_b
        jain = self._c_nan_b
        extrinsic = self._c_nan
        if any_bankrupt and masked and not n_ended:
            # putmask (a plain pass) rather than masked ufuncs and copyto(where=) (several times dearer on few seats).
            bankrupt = _less_equal(new_reserve, self._zero0)
            if self._penalty:
                _putmask(payoff, bankrupt, _subtract(payoff, self._penalty0))
                # From the old money again (the same value where payoff did not change): exact conservation.
                np.add(acc, payoff, acc_next, where=bankrupt)
            game_payoff = self._c_nan.copy()
            _putmask(game_payoff, bankrupt, game_acc)
            refill = np.zeros(self._shape)
            _putmask(refill, bankrupt, _subtract(self._initial0, new_reserve))
            new_reserve += refill  # r + 0 is r elsewhere (r > 0)
            zero = self._zero0
            _putmask(game_acc, bankrupt, zero)
            _putmask(self._rel0, bankrupt, zero)
            _putmask(self._rel1, bankrupt, zero)
            if cfg.extrinsic_signal == "payoff":
                extrinsic = game_payoff
            return refill, bankrupt, bankrupt, game_payoff, extrinsic, game_end, jain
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
