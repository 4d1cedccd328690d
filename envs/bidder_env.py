"""``BidderEnv``: a gymnasium view of one seat of the repeated auction, with the other seats played by opponents.

The single-agent views (this one and :class:`~sb3_draco.envs.vec_env.AuctionVecEnv`) share
:class:`SeatRunner`, which drives one seat across the ``n_games`` games of one vectorised engine. Semantics
(see ``docs/envs.md``):

* a view step is one *decision* of the seat: while the seat is occupied (in service, backing off, or with a
  pending bid) the game runs on without it, the opponents keep acting, and the view returns at the seat's
  next decision with the payoff accumulated meanwhile as reward;
* the end of the seat's game (global game end or its own bankruptcy) ends the episode with
  ``truncated=True, terminated=False``: the task is continuing, the engine has already restarted the game and
  the next ``reset()`` continues it (``reset(seed=...)`` reseeds and restarts everything);
* the extrinsic signal of an ended game is in ``info["extrinsic_reward"]`` (and in the reward, depending on
  ``reward_mode``).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_draco.envs.actions import ActionMap
from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import AuctionGame, StepResult
from sb3_draco.envs.history import HistoryBuffer, history_space, validate_history
from sb3_draco.envs.observation import N_FEATURES, feature_bounds
from sb3_draco.envs.opponents import OpponentSet, make_opponents
from sb3_draco.envs.render import TEXT_RENDER_MODES, check_render_mode, seat_text

__all__ = ["ACTION_MODES", "REWARD_MODES", "SYNC_MODES", "BidderEnv", "SeatRunner", "resolve_config"]

REWARD_MODES: tuple[str, ...] = ("payoff", "payoff+extrinsic", "extrinsic")
ACTION_MODES: tuple[str, ...] = ("absolute", "shading")
SYNC_MODES: tuple[str, ...] = ("decision", "step")

# The hot paths test masks with count_nonzero: with axis=None it is a direct C call, several times cheaper than
# ndarray.any()/all() on the small arrays of a few games.
_count = np.count_nonzero


def resolve_config(config: AuctionConfig | None, overrides: dict[str, Any], owner: str) -> AuctionConfig:
    """
    The configuration of a view: ``config`` (default: the paper's FP game) with field overrides applied.

    :param config: base configuration
    :param overrides: ``AuctionConfig`` field overrides (unknown keys raise ``ValueError`` naming them)
    :param owner: name of the view, for error messages
    """
    if config is None:
        config = AuctionConfig()
    if not isinstance(config, AuctionConfig):
        raise TypeError(f"{owner}: config={config!r} is invalid: must be an AuctionConfig or None")
    if not overrides:
        return config
    unknown = sorted(set(overrides) - set(AuctionConfig.field_names()))
    if unknown:
        raise ValueError(
            f"{owner}: unknown argument(s) {unknown}: must be view options or AuctionConfig fields "
            f"({', '.join(AuctionConfig.field_names())})"
        )
    return config.replace(**overrides)


def _choice(owner: str, name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(
            f"{owner}: {name}={value!r} is invalid: must be one of {', '.join(map(repr, allowed))}"
        )
    return value


def _seed_arg(owner: str, seed: Any) -> int | None:
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"{owner}: seed={seed!r} is invalid: must be None or an integer >= 0")
    return int(seed)


def _child_seeds(seed: int | None, n: int) -> list[int | None]:
    if seed is None:
        return [None] * n
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in np.random.SeedSequence(seed).spawn(n)]


class _EngineActionWriter:
    """
    :meth:`ActionMap.to_engine <sb3_draco.envs.actions.ActionMap.to_engine>` for actions the view has already
    validated and clipped, written in place into the seat's rows of the engine action buffer.

    ``to_engine`` converts and re-validates its input on every call (about as costly as the mapping itself);
    the view has checked its actions once already, so it maps with the coefficients computed here from the same
    ``ActionMap`` (bit-for-bit equality with ``to_engine`` is tested for every preset and action mode). Components that are not part of
    the action (alpha without backoff, a fixed duration) are constant and written once by :meth:`init_rows`.

    :param action_map: the view's action map
    """

    def __init__(self, action_map: ActionMap) -> None:
        cfg = action_map.config
        comps = action_map.components
        self._alpha = comps.index("alpha") if "alpha" in comps else None
        self._price = comps.index("price")
        self._dur = comps.index("duration") if "duration" in comps else None
        self._shading = action_map.action_mode == "shading"
        self._mirror = self._shading and not cfg.forward and action_map.reverse_shading == "mirror"
        if self._shading:
            self._scale = float(action_map.shading_max)
            self._high = float(cfg.value_high)
        else:
            self._scale = float(cfg.max_price - cfg.min_price)
            self._low = float(cfg.min_price)
        self._dur_span = float(cfg.max_duration - 1)
        self._const_alpha = 1.0
        self._const_dur = float(cfg.fixed_duration) if cfg.duration_rule == "fixed" else 0.0

    def init_rows(self, rows: np.ndarray) -> None:
        """Write the constant components into ``rows`` (``(m, 3)`` engine actions)."""
        if self._alpha is None:
            rows[:, 0] = self._const_alpha
        if self._dur is None:
            rows[:, 2] = self._const_dur

    def write(self, rows: np.ndarray, actions: np.ndarray, values: np.ndarray) -> None:
        """
        Map ``(m, k)`` clipped normalised actions into ``rows`` (``(m, 3)``, written in place).

        :param rows: the seat's rows of the engine action buffer
        :param actions: the clipped normalised actions
        :param values: ``(m,)`` private values (read by shading only)
        """
        if self._alpha is not None:
            rows[:, 0] = actions[:, self._alpha]
        price = rows[:, 1]
        np.multiply(actions[:, self._price], self._scale, out=price)
        if not self._shading:
            price += self._low
        elif self._mirror:  # value_high - a * shading_max * (value_high - cost)
            price *= self._high - values
            np.subtract(self._high, price, out=price)
        else:
            price *= values
        if self._dur is not None:
            dur = rows[:, 2]
            np.multiply(actions[:, self._dur], self._dur_span, out=dur)
            np.rint(dur, out=dur)
            dur += 1.0


class SeatRunner:
    """
    One seat of ``n_games`` games of one :class:`~sb3_draco.envs.game.AuctionGame`, the other seats played by
    opponents. Shared engine room of :class:`BidderEnv` (``n_games=1``) and ``AuctionVecEnv``.

    ``sync`` decides what one :meth:`step` is:

    * ``"decision"`` (default): one decision of the seat in every game, exactly the transition a
      :class:`BidderEnv` on that game produces. The engine steps every game with the seat's actions; then,
      while the seat is occupied in some games, it steps *only those* games (``AuctionGame.step(actions,
      active=...)``; the other games do not advance) with the opponents' actions, until the seat is free again
      in every game. The seat therefore acts in every game at every step (no idling, no forced backoff); the
      reward of a game is the payoff accumulated over its own engine steps (``info["engine_steps"]``).
    * ``"step"``: exactly one engine step of every game. Games where the seat is occupied report a transition
      in which the action had no effect (``info["acted"] = False``): exact dynamics, but the learner sees no-op
      steps (what a lock-step multi-learner runner needs).

    A game over of the seat ends its episode at that engine step. Under ``rules="paper"`` the seat is then
    free. Under ``rules="original"`` its service or pending bid survives the game over: ``"decision"`` runs
    that game on until the seat decides again, carrying those payoffs into the next episode's first reward; a
    game over in that stretch (an episode without a decision of the seat) is reported in
    ``info["hidden_game_overs"]`` / ``info["hidden_game_payoffs"]`` and its signal is dropped.

    :param config: the game configuration
    :param n_games: number of parallel games
    :param seat: the seat exposed
    :param opponents: opponent specification (see :func:`~sb3_draco.envs.opponents.make_opponents`)
    :param reward_mode: ``"payoff"``, ``"payoff+extrinsic"`` or ``"extrinsic"``
    :param history: ``None`` or the number ``nu`` of past decisions in the observation
    :param action_mode: ``"absolute"`` or ``"shading"`` (textbook mode only)
    :param backoff_action: include the backoff decision in the action (default: paper mode yes, textbook no)
    :param seed: seed of the engine and the opponents
    :param sync: ``"decision"`` or ``"step"`` (see above)
    :param max_episode_steps: cut episodes (truncation) after this many view steps; ``None``: game ends only
    :param shading_max: largest shading factor (see :class:`~sb3_draco.envs.actions.ActionMap`)
    :param reverse_shading: reverse-auction shading form, ``"cost"`` or ``"mirror"``
    :param owner: view name used in error messages
    """

    def __init__(
        self,
        config: AuctionConfig,
        n_games: int = 1,
        seat: int = 0,
        opponents: Any = None,
        reward_mode: str = "payoff",
        history: int | None = None,
        action_mode: str = "absolute",
        backoff_action: bool | None = None,
        seed: int | None = None,
        sync: str = "decision",
        max_episode_steps: int | None = None,
        shading_max: float | None = None,
        reverse_shading: str = "cost",
        owner: str = "SeatRunner",
    ) -> None:
        self.owner = owner
        if isinstance(n_games, bool) or not isinstance(n_games, (int, np.integer)) or n_games < 1:
            raise ValueError(f"{owner}: n_games={n_games!r} is invalid: must be an integer >= 1")
        n = config.n_bidders
        if isinstance(seat, bool) or not isinstance(seat, (int, np.integer)) or not 0 <= seat < n:
            raise ValueError(
                f"{owner}: seat={seat!r} is invalid: must be an integer in [0, n_bidders - 1 = {n - 1}]"
            )
        self.reward_mode = _choice(owner, "reward_mode", reward_mode, REWARD_MODES)
        action_mode = _choice(owner, "action_mode", action_mode, ACTION_MODES)
        if action_mode == "shading" and not config.textbook:
            raise ValueError(
                f"{owner}: action_mode='shading' is invalid with mode={config.mode!r}: must be 'absolute' "
                "(shading scales a private value, which only mode='textbook' has)"
            )
        if backoff_action is not None and not isinstance(backoff_action, (bool, np.bool_)):
            raise ValueError(
                f"{owner}: backoff_action={backoff_action!r} is invalid: must be None, True or False"
            )
        try:
            self.history = validate_history(history)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{owner}: {exc}") from None
        self.sync = _choice(owner, "sync", sync, SYNC_MODES)
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, (int, np.integer))
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"{owner}: max_episode_steps={max_episode_steps!r} is invalid: must be None or an int >= 1"
            )
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.seed = _seed_arg(owner, seed)

        self.config = config
        self.n_games = B = int(n_games)
        self.n_bidders = n
        self.seat = int(seat)
        self.action_map = ActionMap(
            config,
            action_mode=action_mode,
            backoff=None if backoff_action is None else bool(backoff_action),
            shading_max=shading_max,
            reverse_shading=reverse_shading,
        )
        self.action_mode = action_mode
        self.action_space: spaces.Box = self.action_map.action_space
        self._action_shape = (B, self.action_map.size)
        self._writer = _EngineActionWriter(self.action_map)
        low, high = feature_bounds(config)
        self.feature_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self.observation_space: spaces.Box = (
            self.feature_space if self.history is None else history_space(self.feature_space, self.history)
        )
        self.opponent_seats = [s for s in range(n) if s != self.seat]
        self.game = AuctionGame(config, n_games=B)
        self._textbook = config.textbook
        self._decision = self.sync == "decision"
        self._seat_rows = np.arange(B) * n + self.seat
        self._opp_mask = np.ones((B, n), dtype=bool)
        self._opp_mask[:, self.seat] = False
        # A seat is occupied for at most max(duration, backoff) + 1 steps in a row (rules="original": plus the
        # carry-over of a pending bid, which halves the broker's list every step); this bound is generous.
        self._max_wait = 4 * (
            config.max_duration + config.fixed_duration + config.max_backoff_duration + config.game_length + 2
        )
        self._swap_count = 0
        self.opponents: OpponentSet = self._build_opponents(opponents, None)
        self._started = False
        self._alloc_history()

    # ------------------------------------------------------------------ construction helpers
    def _build_opponents(self, spec: Any, seed: int | None) -> OpponentSet:
        return make_opponents(
            spec,
            self.config,
            seed=seed,
            seats=self.opponent_seats,
            action_map=self.action_map,
            history=self.history,
        )

    def _alloc_history(self) -> None:
        lengths = [x for x in (self.history, self.opponents.max_history) if x is not None]
        nu = max(lengths) if lengths else 0
        self._hist: HistoryBuffer | None = (
            HistoryBuffer(self.n_games * self.n_bidders, nu, N_FEATURES) if nu > 0 else None
        )

    def set_opponents(self, opponents: Any) -> None:
        """
        Replace the opponents (effective from the next engine step; call it between episodes or rollouts).

        The new opponents are seeded from the runner's seed and a swap counter, so seeded runs stay
        reproducible. Decision windows are kept (they belong to the seats, not to the opponents).

        :param opponents: opponent specification (see :func:`~sb3_draco.envs.opponents.make_opponents`)
        """
        self._swap_count += 1
        seed = (
            None
            if self._base_seed is None
            else int(
                np.random.SeedSequence([self._base_seed, self._swap_count]).generate_state(
                    1, dtype=np.uint32
                )[0]
            )
        )
        new = self._build_opponents(opponents, seed)
        kept = self._hist.nu if self._hist is not None else 0
        if new.max_history is not None and new.max_history > kept:
            raise ValueError(
                f"{self.owner}.set_opponents: the new opponents read a history of {new.max_history} decisions but "
                f"this view keeps windows of {kept}; build the view with history >= {new.max_history}"
            )
        self.opponents = new

    # ------------------------------------------------------------------ reset
    _base_seed: int | None = None

    def reset(self, seed: int | None = None) -> np.ndarray:
        """
        Restart the engine (first call, or when ``seed`` is given), or continue it.

        :param seed: reseed the engine and the opponents and restart every game; ``None`` on the first call
            uses the constructor's seed, later calls continue the running games
        :return: the seat's observations ``(n_games, *observation_space.shape)``
        """
        seed = _seed_arg(self.owner, seed)
        if seed is not None or not self._started:
            self._full_reset(self.seed if seed is None else seed)
        else:
            # Nothing to advance: under sync="decision" every step ends with the seat free in every game, and
            # under sync="step" an occupied seat's observation is a valid one.
            self._episode_steps[:] = 0
        return self._observation()

    def _full_reset(self, seed: int | None) -> None:
        self._base_seed = seed
        self._swap_count = 0
        engine_seed, opp_seed = _child_seeds(seed, 2)
        # AuctionGame.reset(seed=None) keeps the engine's generator (fresh entropy from its construction).
        self._obs = self.game.reset(seed=engine_seed)
        self.opponents.reset(self.config, opp_seed)
        self._free = np.array(self.game.state.free, dtype=bool)
        self._values = np.array(self.game.state.values, dtype=np.float64)
        B = self.n_games
        self._carry = np.zeros(B)  # payoffs booked after an episode's end, before the seat's next decision
        self._carrying = False
        self._pushed = np.zeros(B, dtype=bool)
        self._over_windows: np.ndarray | None = None
        self._actions = np.zeros((B, self.n_bidders, 3))
        self._writer.init_rows(self._actions[:, self.seat])
        self._episode_steps = np.zeros(B, dtype=np.int64)
        if self._hist is not None:
            self._hist.reset()
            # The seat's row is pushed by _observation(), when the view hands it the decision.
            self._hist.push(self._obs.reshape(-1, N_FEATURES), (self._free & self._opp_mask).reshape(-1))
        self._started = True

    # ------------------------------------------------------------------ engine stepping
    def _windows(self) -> np.ndarray | None:
        """The decision windows of every row, ``(B, n, nu, F)``, when some opponent reads them."""
        if self._hist is None or self.opponents.max_history is None:  # a few groups: cheap
            return None
        return self._hist.windows.reshape(self.n_games, self.n_bidders, self._hist.nu, N_FEATURES)

    def _engine_step(self, active: np.ndarray | None) -> StepResult:
        """
        One engine step of the ``active`` games (all when ``None``): the opponents act on their free rows,
        the engine steps, the decision windows are updated.
        """
        deciding = self._free & self._opp_mask
        if active is not None:
            deciding &= active[:, None]
        values = self._values if self._textbook else None  # paper mode: no private values (NaN)
        self.opponents.fill_actions(self._actions, self._obs, values, deciding, self._windows())
        res = (
            self.game.step(self._actions) if active is None else self.game.step(self._actions, active=active)
        )
        self._obs = res.obs
        self._free = res.free
        if self._textbook:  # paper mode has no private values (NaN); game.state is not free to build
            self._values = self.game.state.values
        hist = self._hist
        if hist is not None:
            if active is None:
                self._pushed[:] = False
            else:
                self._pushed &= ~active
            over = res.game_over
            if _count(over):
                if _count(over[:, self.seat]):
                    # The seat's window at its last decision: the terminal observation is built from it.
                    self._over_windows = hist.get(self._seat_rows)
                hist.reset(over.reshape(-1))
            push = self._free & self._opp_mask  # the seat's row is pushed when the view hands it a decision
            if active is not None:
                push &= active[:, None]
            hist.push(res.obs.reshape(-1, N_FEATURES), push.reshape(-1))
        return res

    # ------------------------------------------------------------------ observations
    def _observation(self) -> np.ndarray:
        """The seat's observation in every game (pushes the seat's new decisions into its window once)."""
        feats = self._obs[:, self.seat]
        if self.history is None:
            return np.array(feats, dtype=np.float32)
        assert self._hist is not None
        rows = self._seat_rows
        free = self._free[:, self.seat]
        new = free & ~self._pushed
        if _count(new):
            mask = np.zeros(self.n_games * self.n_bidders, dtype=bool)
            mask[rows[new]] = True
            self._hist.push(self._obs.reshape(-1, N_FEATURES), mask)
            self._pushed |= new
        win = self._hist.get(rows)[:, -self.history :]
        if _count(free) < self.n_games:
            # An occupied seat sees its last nu-1 decisions and its current (occupied) features.
            busy = ~free
            win[busy] = np.concatenate([win[busy, 1:], feats[busy, None, :]], axis=1)
        return win

    def _closing_observation(self, windows: np.ndarray | None, feats: np.ndarray) -> np.ndarray:
        """Last observation of an episode: the last nu-1 decisions (``windows``) and the current features."""
        if self.history is None:
            return np.array(feats, dtype=np.float32)
        assert windows is not None
        win = windows[:, -self.history :]
        return np.concatenate([win[:, 1:], feats[:, None, :]], axis=1).astype(np.float32)

    # ------------------------------------------------------------------ step
    def validate_actions(self, actions: Any) -> np.ndarray:
        """Check the shape and finiteness of ``(n_games, action_dim)`` view actions (before clipping)."""
        if type(actions) is np.ndarray and actions.dtype == np.float64:
            a = actions
        else:
            try:
                a = np.asarray(actions, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(
                    f"{self.owner}: action of type {type(actions).__name__} is invalid: must be a numeric array"
                ) from None
        if a.shape != self._action_shape:
            raise ValueError(
                f"{self.owner}: actions of shape {a.shape} are invalid: expected {self._action_shape} "
                f"(components {self.action_map.components})"
            )
        # One reduction detects any NaN/inf (a finite sum that overflows is sorted out by the exact check).
        if not math.isfinite(np.add.reduce(a, axis=None)):
            bad = ~np.isfinite(a)
            if bad.any():
                g, j = (int(i) for i in np.argwhere(bad)[0])
                raise ValueError(
                    f"{self.owner}: action component {self.action_map.components[j]!r} of game {g} is "
                    f"{a[g, j]}: actions must be finite (NaN/inf are reported, never clipped)"
                )
        return a

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]], np.ndarray]:
        """
        One view step (see the class doc for ``sync``).

        :param actions: ``(n_games, action_dim)`` normalised actions
        :return: observations ``(n_games, *obs_shape)`` (after an episode end: the first observation of the
            next episode), rewards ``(n_games,)``, episode ends ``(n_games,)``, infos (one dict per game) and
            the last observations of the ended episodes, one row per game where the episode ended, in game
            order (``(k, *obs_shape)``, ``k = dones.sum()``)
        """
        if not self._started:
            raise RuntimeError(f"{self.owner}: call reset() before step()")
        return self.step_checked(self.validate_actions(actions))

    def step_checked(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]], np.ndarray]:
        """
        :meth:`step` for actions already checked by :meth:`validate_actions` (a float64 ``(n_games,
        action_dim)`` array of finite values); the views call this after their own check.

        :param actions: the checked normalised actions
        :return: see :meth:`step`
        """
        if not self._started:
            raise RuntimeError(f"{self.owner}: call reset() before step()")
        B, seat = self.n_games, self.seat
        clipped = np.minimum(np.maximum(actions, 0.0), 1.0)
        out_of_box = clipped != actions
        n_clipped = np.count_nonzero(out_of_box, axis=1).tolist() if _count(out_of_box) else [0] * B
        acted = self._free[:, seat].tolist()
        # Rows of games where the seat is occupied (sync="step") are ignored by the engine.
        self._writer.write(self._actions[:, seat], clipped, self._values[:, seat])
        decision_values = self._values[:, seat].tolist() if self._textbook else None

        # First engine step: every game, with the seat's actions. The per-seat columns of the result are
        # read-only views (results may share constant arrays): they are combined into new arrays, never
        # updated in place.
        res = self._engine_step(None)
        if self._carrying:
            payoff = res.payoff[:, seat] + self._carry
            self._carry = np.zeros(B)
            self._carrying = False
        else:
            payoff = res.payoff[:, seat].copy()
        n_steps = np.ones(B, dtype=np.int64)
        won = res.won[:, seat]
        payment = res.payment[:, seat]
        bankrupt = res.bankrupt[:, seat]
        price = res.price[:, seat].tolist()
        backed_off = res.backed_off[:, seat].tolist()
        clearing = res.clearing_price if _count(won) else None
        ended: np.ndarray | None = None
        end: _EpisodeEnds | None = None
        over = res.game_over[:, seat]
        if _count(over):
            ended = over.copy()
            end = _EpisodeEnds(self)
            end.record(res, over)

        # sync="decision": advance only the games where the seat is occupied, until it is free in all of them.
        # Seats waiting in service or backoff neither win nor pay, and a bankruptcy is a game over: only the
        # payoff is accumulated on every engine step, the rest on the (rare) steps where something happens.
        guard = 0
        while self._decision:
            seat_free = self._free[:, seat]
            n_free = _count(seat_free)
            if n_free == B:
                break
            guard += 1
            if guard > self._max_wait:
                raise RuntimeError(f"{self.owner}: seat {seat} was not free after {guard} engine steps")
            wait = ~seat_free
            # The other games do not advance (their rows of the result are neutral); stepping every game
            # when all of them wait (always with one game) spares the engine the mask.
            res = self._engine_step(None if n_free == 0 else wait)
            p = res.payoff[:, seat]
            live = wait
            if ended is None:  # common case, no masks needed
                payoff += p
            else:
                # rules="original" only: a seat still occupied after its game over (service and pending bids
                # survive a game end or a bankruptcy). The game runs on until the seat decides again; those
                # payoffs belong to the next episode and are carried into its first reward.
                live = wait & ~ended
                payoff += np.where(live, p, 0.0)
                self._carry += np.where(ended, p, 0.0)
                self._carrying = True
            n_steps += live
            w = res.won[:, seat]
            if _count(w):  # rules="original": a carried-over bid of the seat is activated later
                w = w & live
                won = won | w
                payment = payment + np.where(w, res.payment[:, seat], 0.0)
                clearing = np.where(w, res.clearing_price, np.nan if clearing is None else clearing)
            over = res.game_over[:, seat]
            if _count(over):
                new_end = over if ended is None else over & ~ended
                bankrupt = bankrupt | (res.bankrupt[:, seat] & new_end)
                if end is None:
                    end = _EpisodeEnds(self)
                end.record(res, new_end)
                if ended is None:
                    ended = new_end.copy()
                else:
                    end.hide(res, over & ended)
                    ended |= new_end

        return self._finish(
            payoff,
            n_clipped,
            acted,
            decision_values,
            n_steps,
            won,
            payment,
            bankrupt,
            price,
            backed_off,
            clearing,
            ended,
            end,
        )

    def _finish(
        self,
        payoff: np.ndarray,
        n_clipped: list[int],
        acted: list[bool],
        decision_values: list[float] | None,
        n_steps: np.ndarray,
        won: np.ndarray,
        payment: np.ndarray,
        bankrupt: np.ndarray,
        price: list[float],
        backed_off: list[bool],
        clearing: np.ndarray | None,
        ended: np.ndarray | None,
        end: _EpisodeEnds | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]], np.ndarray]:
        """Episode ends and cuts, observations, rewards and infos of a step."""
        B, seat = self.n_games, self.seat
        self._episode_steps += 1
        done = ended
        if self.max_episode_steps is not None:
            cut = self._episode_steps >= self.max_episode_steps
            if ended is not None:
                cut &= ~ended
            if _count(cut):
                if end is None:
                    end = _EpisodeEnds(self)
                end.feats[cut] = self._obs[cut, seat]
                if end.windows is not None:
                    assert self._hist is not None
                    rows = self._seat_rows[cut]
                    end.windows[cut] = self._hist.get(rows)
                    # The cut episode's window is closed: the next episode starts zero-padded.
                    mask = np.zeros(B * self.n_bidders, dtype=bool)
                    mask[rows] = True
                    self._hist.reset(mask)
                    self._pushed[cut] = False
                done = cut if done is None else done | cut
        if done is None:
            done = np.zeros(B, dtype=bool)
            closing = _NO_ROWS
        elif _count(done):
            assert end is not None
            idx = np.flatnonzero(done)
            closing = self._closing_observation(
                None if end.windows is None else end.windows[idx], end.feats[idx]
            )
            self._episode_steps[idx] = 0
        else:
            closing = _NO_ROWS

        obs = self._observation()
        mode = self.reward_mode
        if mode == "payoff":
            reward = payoff
        elif end is None:
            reward = payoff if mode == "payoff+extrinsic" else np.zeros(B)
        elif mode == "payoff+extrinsic":
            reward = payoff + end.ext
        else:
            reward = end.ext.copy()
        # One reduction detects any NaN/inf (a finite sum that overflows is sorted out by the exact check).
        check = np.add.reduce(payoff) if reward is payoff else np.add.reduce(payoff) + np.add.reduce(reward)
        if not math.isfinite(check):
            bad = ~(np.isfinite(payoff) & np.isfinite(reward))
            if bad.any():
                g = int(np.flatnonzero(bad)[0])
                raise FloatingPointError(
                    f"{self.owner}: non-finite reward {reward[g]} for seat {seat} of game {g} (engine payoff "
                    f"{payoff[g]}, extrinsic signal {0.0 if end is None else end.ext[g]})"
                )

        # Built from Python lists: per-element numpy scalar conversion dominates for thousands of games.
        infos: list[dict[str, Any]] = [
            {
                "won": w,
                "payment": pay,
                "price": None if pr != pr else pr,  # NaN: not submitted
                "backed_off": bo,
                "bankrupt": bk,
                "payoff": po,
                "clipped_action": nc,
                "engine_steps": ns,
                "acted": ac,
            }
            for w, pay, pr, bo, bk, po, nc, ns, ac in zip(
                won.tolist(),
                payment.tolist(),
                price,
                backed_off,
                bankrupt.tolist(),
                payoff.tolist(),
                n_clipped,
                n_steps.tolist(),
                acted,
            )
        ]
        if decision_values is not None:
            for info, v in zip(infos, decision_values):
                info["value"] = v
        if clearing is not None:
            for g in np.flatnonzero(won).tolist():
                infos[g]["clearing_price"] = float(clearing[g])
        if end is not None:
            end.write(infos, ended)
        return obs, reward, done, infos, closing


_NO_ROWS = np.zeros(0, dtype=np.float32)


class _EpisodeEnds:
    """
    What a step records about the episodes that end in it (allocated only when one ends or is cut).

    :param runner: the runner whose step this is
    """

    def __init__(self, runner: SeatRunner) -> None:
        B = runner.n_games
        self.seat = runner.seat
        self.runner = runner
        self.game_payoff = np.zeros(B)
        self.ext = np.zeros(B)
        self.ext_got = np.zeros(B, dtype=bool)
        self.jain = np.full(B, np.nan)
        self.feats = np.zeros((B, N_FEATURES), dtype=np.float32)
        self.windows: np.ndarray | None = None
        if runner.history is not None:
            assert runner._hist is not None
            self.windows = np.zeros((B, runner._hist.nu, N_FEATURES), dtype=np.float32)
        self.hidden: dict[int, list[float]] = {}

    def record(self, res: StepResult, rows: np.ndarray) -> None:
        """The episodes of ``rows`` end at this engine step (the seat's game over)."""
        if not _count(rows):
            return
        seat = self.seat
        ext = res.extrinsic[:, seat]
        got = rows & np.isfinite(ext)
        self.ext[got] = ext[got]
        self.ext_got |= got
        self.game_payoff[rows] = res.game_payoff[rows, seat]
        self.jain[rows] = np.where(res.game_end[rows], res.jain[rows], np.nan)
        self.feats[rows] = res.obs[rows, seat]
        if self.windows is not None:
            assert self.runner._over_windows is not None
            self.windows[rows] = self.runner._over_windows[rows]

    def hide(self, res: StepResult, rows: np.ndarray) -> None:
        """
        Game overs of ``rows`` after their episode has ended in this step (rules="original" only: the seat is
        still occupied after its first game over). Such a game has no decision of the seat, so it has no
        transition to end: it is reported in ``info["hidden_game_overs"]`` (and its payoff in
        ``info["hidden_game_payoffs"]``) and the payoffs carried towards the next episode restart from 0.
        """
        for g in np.flatnonzero(rows).tolist():
            self.hidden.setdefault(g, []).append(float(res.game_payoff[g, self.seat]))
            self.runner._carry[g] = 0.0  # _carrying stays set: adding zeros is harmless

    def write(self, infos: list[dict[str, Any]], ended: np.ndarray | None) -> None:
        """Add the episode-end keys to the infos of the games whose episode ended (not the cut ones)."""
        if ended is not None:
            for g in np.flatnonzero(ended).tolist():
                info = infos[g]
                info["game_over"] = True
                info["game_payoff"] = float(self.game_payoff[g])
                if self.ext_got[g]:
                    info["extrinsic_reward"] = float(self.ext[g])
                if not np.isnan(self.jain[g]):
                    info["jain"] = float(self.jain[g])
        for g, payoffs in self.hidden.items():
            infos[g]["hidden_game_overs"] = len(payoffs)
            infos[g]["hidden_game_payoffs"] = payoffs


class SeatViewProperties:
    """Read-only properties shared by the views built on one :class:`SeatRunner` (``self._runner``)."""

    _runner: SeatRunner

    @property
    def seat(self) -> int:
        """The seat this view exposes."""
        return self._runner.seat

    @property
    def reward_mode(self) -> str:
        """The reward mode."""
        return self._runner.reward_mode

    @property
    def history(self) -> int | None:
        """The history length ``nu`` (``None``: no history)."""
        return self._runner.history

    @property
    def action_map(self) -> ActionMap:
        """The action map (normalised action -> engine action)."""
        return self._runner.action_map

    @property
    def game(self) -> AuctionGame:
        """The underlying engine."""
        return self._runner.game

    @property
    def opponents(self) -> OpponentSet:
        """The opponents of the other seats."""
        return self._runner.opponents


class BidderEnv(SeatViewProperties, gym.Env):
    """
    A gymnasium env for one seat of the repeated auction; the other seats are played by opponents.

    One step is one decision of the seat (see the module doc): while the seat is occupied the game runs on
    and the step returns at its next decision with the payoff accumulated meanwhile. A game end of the seat
    (global end or bankruptcy) is an episode boundary with ``truncated=True`` (continuing task); the next
    ``reset()`` continues the running game, ``reset(seed=...)`` reseeds and restarts.

    :param config: the game (default: the paper's FP game); ``config_overrides`` are applied on top
    :param seat: the seat this env exposes, in ``[0, n_bidders)``
    :param opponents: the other seats' players: ``None`` (scripted defaults), one opponent for every seat, a
        list (one per other seat, in seat order) or a dict ``seat -> opponent``; an opponent is a
        ``ScriptedBidder``, a scripted bidder name, an SB3 model (``predict``) or a callable
        ``obs_batch -> actions`` (see :mod:`sb3_draco.envs.opponents`)
    :param reward_mode: ``"payoff"`` (immediate payoffs; the extrinsic signal only in ``info``),
        ``"payoff+extrinsic"`` (the signal is also added to the reward of the step that ends the game) or
        ``"extrinsic"`` (0 except the signal at game end)
    :param history: ``None`` (observation = current features) or ``nu``: a ``(nu, n_features)`` window of the
        seat's last ``nu`` decisions, zero-padded at the start of an episode
    :param action_mode: ``"absolute"`` (price in ``[min_price, max_price]``) or ``"shading"`` (textbook only:
        price proportional to the private value)
    :param backoff_action: include the backoff decision alpha in the action (default: paper yes, textbook no)
    :param seed: seed of the engine and the opponents (``reset(seed=...)`` overrides it)
    :param max_episode_steps: additionally truncate an episode after this many decisions (the game goes on)
    :param shading_max: largest shading factor (``action_mode="shading"``; see ``ActionMap``)
    :param reverse_shading: reverse-auction shading form, ``"cost"`` or ``"mirror"``
    :param render_mode: ``None``, ``"human"`` (prints one line of the seat's state per step) or ``"ansi"``
        (:meth:`render` returns that line)
    :param config_overrides: ``AuctionConfig`` field overrides, e.g. ``max_price=8.0``
    """

    metadata: dict[str, Any] = {"render_modes": list(TEXT_RENDER_MODES), "render_fps": 4}

    def __init__(
        self,
        config: AuctionConfig | None = None,
        seat: int = 0,
        opponents: Any = None,
        reward_mode: str = "payoff",
        history: int | None = None,
        action_mode: str = "absolute",
        backoff_action: bool | None = None,
        seed: int | None = None,
        max_episode_steps: int | None = None,
        shading_max: float | None = None,
        reverse_shading: str = "cost",
        render_mode: str | None = None,
        **config_overrides: Any,
    ) -> None:
        super().__init__()
        self.render_mode = check_render_mode("BidderEnv", render_mode)
        self._last_info: dict[str, Any] | None = None
        self.config = resolve_config(config, config_overrides, "BidderEnv")
        self._runner = SeatRunner(
            self.config,
            n_games=1,
            seat=seat,
            opponents=opponents,
            reward_mode=reward_mode,
            history=history,
            action_mode=action_mode,
            backoff_action=backoff_action,
            seed=seed,
            sync="decision",
            max_episode_steps=max_episode_steps,
            shading_max=shading_max,
            reverse_shading=reverse_shading,
            owner="BidderEnv",
        )
        self.observation_space = self._runner.observation_space
        self.action_space = self._runner.action_space
        self._action_shape = self.action_space.shape
        self._seed = self._runner.seed

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """
        Start an episode.

        :param seed: reseed and restart the game; without it the running game continues (the first call uses
            the constructor's seed)
        :param options: unused
        :return: observation, info (``{"opponents": seat -> label}``)
        """
        first = not self._runner._started
        if seed is not None or first:
            super().reset(seed=seed if seed is not None else self._seed)
        obs = self._runner.reset(seed=seed)
        return obs[0], {"opponents": self._runner.opponents.names}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """
        One decision of the seat.

        :param action: normalised action of shape ``action_space.shape`` (values outside ``[0, 1]`` are
            clipped and counted in ``info["clipped_action"]``; NaN/inf raise ``ValueError``)
        :return: observation, reward, terminated (always False), truncated (game end of the seat or
            ``max_episode_steps``), info
        """
        if type(action) is np.ndarray and action.dtype == np.float64:
            a = action
        else:
            try:
                a = np.asarray(action, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(
                    f"BidderEnv: action of type {type(action).__name__} is invalid: must be a numeric array"
                ) from None
        if a.shape != self._action_shape:
            raise ValueError(
                f"BidderEnv: action of shape {np.shape(action)} is invalid: expected {self._action_shape} "
                f"(components {self._runner.action_map.components})"
            )
        # One reduction detects any NaN/inf (a finite sum that overflows is sorted out by the exact check).
        if not math.isfinite(np.add.reduce(a)) and not np.isfinite(a).all():
            j = int(np.flatnonzero(~np.isfinite(a))[0])
            raise ValueError(
                f"BidderEnv: action component {self._runner.action_map.components[j]!r} is {a[j]}: actions must "
                "be finite (NaN/inf are reported, never clipped)"
            )
        obs, reward, done, infos, terminal = self._runner.step_checked(a[None])
        if self.render_mode is not None:
            self._last_info = infos[0]
            if self.render_mode == "human":
                print(self._text())
        if done[0]:
            # gymnasium: the episode's last observation is returned; reset() then starts the next episode.
            return terminal[0], float(reward[0]), False, True, infos[0]
        return obs[0], float(reward[0]), False, False, infos[0]

    def set_opponents(self, opponents: Any) -> None:
        """
        Replace the opponents (works through ``VecEnv.env_method("set_opponents", ...)``).

        :param opponents: opponent specification (see :func:`~sb3_draco.envs.opponents.make_opponents`)
        """
        self._runner.set_opponents(opponents)

    def _text(self) -> str:
        state = self._runner.game.state
        seat = self._runner.seat
        return (
            f"seat {seat} | step {int(state.step_in_game[0])}/{self.config.game_length} | reserve "
            f"{float(state.reserve[0, seat]):.4g} | {seat_text(self._last_info)}"
        )

    def render(self) -> str | None:
        """
        ``"ansi"``: the line of the seat's state after the last step; ``"human"`` prints it at every step and this
        returns None, as does ``render_mode=None``.
        """
        return self._text() if self.render_mode == "ansi" else None

    def close(self) -> None:
        """Nothing to release."""
