"""``AuctionGame``: the repeated auction over ``n_games`` parallel games of ``n_bidders`` seats.

One commodity per step and game. ``step`` takes the actions of every seat of every game in engine units
(``(n_games, n_bidders, 3)``: alpha, price, duration) and returns a :class:`StepResult`; ``step(actions,
active=mask)`` advances only the selected games, each game on its own clock. The rules are those of
``docs/rules.md``: the paper rules and textbook mode are compiled loops in :mod:`sb3_draco.envs.kernels`,
``rules="original"`` is :mod:`sb3_draco.envs.original_rules`; both read and write one
:class:`~sb3_draco.envs.state.EngineState`. The contract (shapes, fields, subset stepping) is in
``docs/architecture.md``.

The engine checks its inputs before any rule runs (a bad step raises and leaves the games as they were), owns
the random stream (tie-break keys, private values, the original's thresholds, all from one numpy
``Generator``), and returns fresh result arrays at every step, which it never writes again.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from sb3_draco.envs import kernels as k
from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.mechanisms import SCORING_RULES, ScoringRule, critical_payment, resolve_scoring
from sb3_draco.envs.observation import N_FEATURES, feature_scale
from sb3_draco.envs.state import STEP_RESULT_FIELDS, EngineState, GameState, StepResult

__all__ = ["ACTION_COLUMNS", "STEP_RESULT_FIELDS", "AuctionGame", "GameState", "StepResult"]

ACTION_COLUMNS: tuple[str, ...] = ("alpha", "price", "duration")

# The compiled rules, by their (score, critical price) functions: a rule registered under another name that
# reuses them is compiled too, a rule that replaced "price" is not.
_COMPILED_RULES = {
    (SCORING_RULES[name].score, SCORING_RULES[name].critical_price): code
    for name, code in (("price", k.PRICE_RULE), ("duration_per_price", k.DURATION_PER_PRICE_RULE))
}
_NONE, _NO_PRICES = np.zeros((0, 0)), np.zeros(0)  # what the step has not asked for


def _rule_params(config: AuctionConfig) -> np.ndarray:
    """The configuration as the compiled step reads it: the ``kernels`` entries, the feature scales, the seats'
    backoff thresholds.

    :param config: the game configuration
    """
    cfg = config
    p = np.zeros(k.SCALE)
    rule = resolve_scoring(cfg.scoring, cfg.forward, cfg.mode, cfg.duration_rule)
    p[k.FORWARD], p[k.TEXTBOOK] = cfg.forward, cfg.textbook
    p[k.SECOND_PRICE] = cfg.mechanism == "second_price"
    p[k.DURATION_ACTION] = cfg.duration_rule == "action" and cfg.rules == "paper"
    p[k.RULE] = _COMPILED_RULES.get((rule.score, rule.critical_price), k.CUSTOM_RULE)
    p[k.MIN_PRICE], p[k.MAX_PRICE] = cfg.min_price, cfg.max_price
    p[k.MAX_DURATION], p[k.FIXED_DURATION] = cfg.max_duration, cfg.fixed_duration
    p[k.HAS_RESERVE_PRICE] = cfg.reserve_price is not None
    p[k.RESERVE_PRICE] = np.nan if cfg.reserve_price is None else cfg.reserve_price
    p[k.ALONE_PRICE] = (
        cfg.reserve_price if cfg.reserve_price is not None else (0.0 if cfg.forward else cfg.max_price)
    )
    p[k.FINITE_RESERVE], p[k.INITIAL_RESERVE] = not cfg.unlimited_reserve, cfg.initial_reserve
    # A participant's costs as (participant - idle) + idle, an idle seat's as 0 * that + idle: the same floats
    # (signed zeros included) as the per-seat formula u = submitted * (participant - idle) + idle.
    idle = -cfg.carrying_cost
    delta = -(cfg.carrying_cost + cfg.joining_cost + cfg.entry_cost) - idle  # the joining and entry costs
    p[k.COST_IDLE], p[k.COST_PARTICIPANT] = 0.0 * delta + idle, 1.0 * delta + idle
    # The winner's payoff term is booked on top of a participant's costs: the entry and carrying costs it pays
    # anyway, minus the joining cost it does not.
    participant = cfg.carrying_cost + cfg.joining_cost + cfg.entry_cost
    p[k.COST_WIN] = (cfg.carrying_cost + cfg.entry_cost) - participant
    p[k.BACKOFF_COST], p[k.PENALTY] = cfg.backoff_cost, cfg.bankruptcy_penalty
    p[k.MAX_BACKOFF], p[k.GAME_LENGTH] = cfg.max_backoff_duration, cfg.game_length
    p[k.HORIZON] = cfg.game_length + 1 if cfg.rules == "original" else cfg.game_length
    p[k.JAIN_EMPTY], p[k.FAIRNESS] = cfg.jain_empty_value, cfg.extrinsic_signal == "fairness"
    p[k.OWN_COST] = cfg.carrying_cost
    return np.concatenate([p, feature_scale(cfg), cfg.thresholds])


class AuctionGame:
    """Repeated-auction engine over ``n_games`` independent games of ``config.n_bidders`` seats.

    Scoring rules registered with :func:`~sb3_draco.envs.mechanisms.register_scoring_rule` are Python
    functions: the engine calls them once per step on the clipped bids of every game (and ``critical_price``
    once per second-price step), outside the compiled step, which makes such a game slower than one with a
    built-in rule.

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
        self._rule: ScoringRule = resolve_scoring(
            config.scoring, config.forward, config.mode, config.duration_rule
        )
        self._params: np.ndarray = _rule_params(config)
        self._n_read: int = (
            3 if self._params[k.DURATION_ACTION] else 2
        )  # action columns read from a free seat
        self._all: np.ndarray = np.ones(self._n_games, dtype=bool)
        self._snapshot: GameState | None = None
        self._obs: np.ndarray = np.empty(0, dtype=np.float32)
        # An inactive game's result rows: payoff, refill and payment 0; price, game payoff, extrinsic signal,
        # clearing price and Jain index NaN; flags False.
        shape = (self._n_games, config.n_bidders)
        self._idle_f: np.ndarray = np.zeros((6, *shape))
        self._idle_f[[k.PRICE, k.GAME_OVER_PAYOFF, k.EXTRINSIC]] = np.nan
        self._idle_b: np.ndarray = np.zeros((6, *shape), dtype=bool)
        self._idle_g: np.ndarray = np.full((2, self._n_games), np.nan)
        self._original: Any = None
        if config.rules == "original":
            from sb3_draco.envs.original_rules import OriginalRules

            self._original = OriginalRules(config, self._n_games)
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
        return (self._n_games, self._config.n_bidders, 3)

    @property
    def rng(self) -> np.random.Generator:
        """The engine's generator (tie-breaks, private values, original thresholds)."""
        return self._rng

    @property
    def state(self) -> GameState:
        """Read-only ``(n_games, n_bidders)`` views of the engine state (valid until the next step)."""
        if self._snapshot is None:
            self._snapshot = self._build_snapshot()
        return self._snapshot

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
        """Current observations of every seat: a new float32 ``(n_games, n_bidders, N_FEATURES)`` array."""
        return self._obs.copy()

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
        a = self._check_actions(actions)
        mask = self._all if active is None else self._check_active(active)
        bad = k.first_bad_action(a, self._state.free, mask, self._n_read)
        if bad >= 0:
            g, s, c = np.unravel_index(bad, a.shape)
            raise ValueError(
                f"AuctionGame.step: actions[{g}, {s}, {c}] ({ACTION_COLUMNS[c]}) = {a[g, s, c]} is invalid for "
                f"the free seat {s} of game {g}: must be finite (NaN/inf is only allowed for seats that are not "
                "free and for inactive games)"
            )
        self._snapshot = None
        self._n_steps += 1
        if self._original is not None:
            return self._step_original(a, mask)
        return self._step_paper(a, mask)

    # ------------------------------------------------------------------ steps
    def _step_paper(self, a: np.ndarray, active: np.ndarray) -> StepResult:
        cfg, st = self._config, self._state
        B, n = self._n_games, cfg.n_bidders
        # The results start as "nothing happened" (an inactive game's rows, its observation unchanged); the step
        # writes the rows of the active games.
        out_f, out_b, out_g = self._idle_f.copy(), self._idle_b.copy(), self._idle_g.copy()
        out_b[k.FREE] = st.free
        game_end, winner, obs = np.zeros(B, dtype=bool), np.full(B, -1, dtype=np.int64), self._obs.copy()
        scores = keys = next_values = _NONE
        critical = _NO_PRICES
        state = (st.seats, st.games, st.free, st.values)
        while True:
            status = k.paper_step(
                a,
                active,
                scores,
                keys,
                critical,
                next_values,
                self._params,
                *state,
                out_f,
                out_b,
                out_g,
                game_end,
                winner,
                obs,
            )
            if status == k.DONE:
                break
            if status == k.NEED_SCORES:  # a Python rule scores the clipped bids
                price = out_f[k.PRICE]
                bid = np.where(np.isnan(price), cfg.min_price, price)
                scores = np.ascontiguousarray(
                    self._rule.score(bid, st.duration, cfg.forward), dtype=np.float64
                )
            elif status == k.NEED_KEYS:  # one key per seat of every game, on steps with a tie
                keys = self._rng.random((n, B))
            elif status == k.NEED_PRICES:
                d_w = st.duration[np.arange(B), np.maximum(winner, 0)]
                alone = float(self._params[k.ALONE_PRICE])
                critical = np.ascontiguousarray(
                    critical_payment(self._rule, st.runner_up, d_w, cfg.forward, alone, None),
                    dtype=np.float64,
                )
            else:
                next_values = self._draw_values()
        # The rows in the order of the kernels' row names (PAYOFF, REFILL, ...; FREE, PARTICIPATED, ...).
        payoff, refill, price, payment, game_payoff, extrinsic = out_f
        free, participated, won, backed_off, bankrupt, game_over = out_b
        clearing_price, jain = out_g
        values = st.values
        st.free = free
        if cfg.textbook:
            st.values = next_values
        self._obs = obs
        return StepResult(
            obs,
            payoff,
            refill,
            free,
            participated,
            won,
            backed_off,
            price,
            payment,
            bankrupt,
            game_over,
            game_payoff,
            extrinsic,
            game_end,
            jain,
            clearing_price,
            winner,
            values,
        )

    def _step_original(self, a: np.ndarray, active: np.ndarray) -> StepResult:
        st = self._state
        fields = self._original.step(st, a, None if active is self._all else active, self._rng)
        self._obs = np.empty((self._n_games, self._config.n_bidders, N_FEATURES), dtype=np.float32)
        k.observe(st.seats, st.games, st.free, st.values, self._params, self._all, self._obs)
        return StepResult(obs=self._obs, values=st.values, **fields)

    # ------------------------------------------------------------------ validation
    def _check_actions(self, actions: Any) -> np.ndarray:
        kind = getattr(getattr(actions, "dtype", None), "kind", None)
        if kind is not None and kind not in "biuf":
            raise TypeError(
                f"AuctionGame.step: actions.dtype={actions.dtype} is invalid: must be a real numeric dtype"
            )
        try:
            a = np.ascontiguousarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(
                f"AuctionGame.step: actions of type {type(actions).__name__} are invalid: must be a numeric "
                f"array of shape {self.action_shape}"
            ) from None
        if a.shape != self.action_shape:
            raise ValueError(
                f"AuctionGame.step: actions.shape={a.shape} is invalid: expected (n_games, n_bidders, 3) = "
                f"{self.action_shape}"
            )
        return a

    def _check_active(self, active: Any) -> np.ndarray:
        arr = np.asarray(active)
        if arr.dtype != np.bool_:
            raise ValueError(
                f"AuctionGame.step: active.dtype={arr.dtype} is invalid: must be bool (a mask of shape "
                f"(n_games,) = ({self._n_games},))"
            )
        if arr.shape != (self._n_games,):
            raise ValueError(
                f"AuctionGame.step: active.shape={arr.shape} is invalid: expected (n_games,) = ({self._n_games},)"
            )
        return np.ascontiguousarray(arr)

    # ------------------------------------------------------------------ state
    def _init_state(self) -> None:
        self._state: EngineState = EngineState.new(self._config, self._n_games)
        st = self._state
        self._snapshot = None
        self._n_steps = 0
        if self._config.textbook:
            st.values = self._draw_values()
        if self._original is not None:
            self._original.reset(st)
        self._obs = np.empty((self._n_games, self._config.n_bidders, N_FEATURES), dtype=np.float32)
        k.observe(st.seats, st.games, st.free, st.values, self._params, self._all, self._obs)

    def _draw_values(self) -> np.ndarray:
        """Private values of the next decision, one per seat of every game (drawn seat-major)."""
        cfg = self._config
        shape = (cfg.n_bidders, self._n_games)
        if cfg.value_low == 0.0 and cfg.value_high == 1.0:  # the numbers of uniform(0, 1), drawn directly
            return np.ascontiguousarray(self._rng.random(shape).T)
        return np.ascontiguousarray(self._rng.uniform(cfg.value_low, cfg.value_high, shape).T)

    def _build_snapshot(self) -> GameState:
        st = self._state
        clock = st.clock.astype(np.int64)
        if self._original is not None:
            occupied = self._original.service_left.T.astype(np.int64)
            backoff = np.zeros_like(occupied)
            pending, created = self._original.pending_views()
        else:
            occupied = np.maximum(st.service_end - st.clock[:, None], 0.0).astype(np.int64)
            backoff = np.maximum(st.backoff_end - st.clock[:, None], 0.0).astype(np.int64)
            pending = np.zeros(st.free.shape, dtype=bool)
            created = np.full(st.free.shape, -1, dtype=np.int64)
        return GameState(
            reserve=_readonly(st.reserve),
            free=_readonly(st.free),
            values=_readonly(st.values),
            step_in_game=_readonly(st.step_in_game.astype(np.int64)),
            occupied_left=_readonly(occupied),
            backoff_left=_readonly(backoff),
            pending=_readonly(pending),
            pending_created=_readonly(created),
            global_step=self._n_steps,
            clock=_readonly(clock),
        )


def _readonly(x: np.ndarray) -> np.ndarray:
    view = x.view()
    view.flags.writeable = False
    return view


def _check_seed(seed: Any) -> None:
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"AuctionGame: seed={seed!r} is invalid: must be None or an integer >= 0")
