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

__all__ = ["ACTION_MODES", "REWARD_MODES", "SYNC_MODES", "BidderEnv", "SeatRunner", "resolve_config"]

REWARD_MODES: tuple[str, ...] = ("payoff", "payoff+extrinsic", "extrinsic")
ACTION_MODES: tuple[str, ...] = ("absolute", "shading")
SYNC_MODES: tuple[str, ...] = ("all_free", "step")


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


class SeatRunner:
    """
    One seat of ``n_games`` lock-step games of one :class:`~sb3_draco.envs.game.AuctionGame`, the other seats
    played by opponents. Shared engine room of :class:`BidderEnv` (``n_games=1``) and ``AuctionVecEnv``.

    ``sync`` decides what one :meth:`step` is when ``n_games > 1`` (the engine steps all games together):

    * ``"all_free"``: one decision of the seat in every game. The engine steps until the seat is free again in
      *every* game. A game whose seat is free earlier *idles* meanwhile: the seat backs off for one step at a
      time (alpha just below its threshold; a seat that cannot back off submits the least competitive price).
      Exact for ``n_games == 1``; for more games the forced idling is a bias (documented in ``docs/envs.md``).
    * ``"step"``: exactly one engine step. Games where the seat is occupied report a transition in which the
      action had no effect (``info["acted"] = False``); exact dynamics, but the learner sees no-op steps.

    :param config: the game configuration
    :param n_games: number of parallel games
    :param seat: the seat exposed
    :param opponents: opponent specification (see :func:`~sb3_draco.envs.opponents.make_opponents`)
    :param reward_mode: ``"payoff"``, ``"payoff+extrinsic"`` or ``"extrinsic"``
    :param history: ``None`` or the number ``nu`` of past decisions in the observation
    :param action_mode: ``"absolute"`` or ``"shading"`` (textbook mode only)
    :param backoff_action: include the backoff decision in the action (default: paper mode yes, textbook no)
    :param seed: seed of the engine and the opponents
    :param sync: ``"all_free"`` or ``"step"`` (see above)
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
        sync: str = "all_free",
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
        self.n_games = int(n_games)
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
        low, high = feature_bounds(config)
        self.feature_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self.observation_space: spaces.Box = (
            self.feature_space if self.history is None else history_space(self.feature_space, self.history)
        )
        self.opponent_seats = [s for s in range(n) if s != self.seat]
        self.game = AuctionGame(config, n_games=self.n_games)
        self._swap_count = 0
        self.opponents: OpponentSet = self._build_opponents(opponents, None)
        self._hold_action = self._compute_hold_action()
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

    def _compute_hold_action(self) -> np.ndarray:
        """
        Engine action of the seat while it waits for the other games (``sync="all_free"``): a one-step backoff;
        a seat that cannot back off submits the least competitive price for one step instead (like
        ``ScriptedBidder._abstain``).
        """
        cfg = self.config
        worst = cfg.min_price if cfg.forward else cfg.max_price
        if cfg.rules == "original":
            # submit iff alpha >= theta ~ TruncNormal on [0, 1]: alpha = 0 always waits exactly one step
            return np.array([0.0, worst, 1.0])
        thr = float(cfg.thresholds[self.seat])
        if thr <= 0.0:
            return np.array([1.0, worst, 1.0])
        mbd = float(cfg.max_backoff_duration)
        # The engine backs off ceil(mbd * (thr - alpha) / thr) >= 1 steps; this alpha gives exactly one.
        return np.array([thr * (mbd - 0.5) / mbd, worst, 1.0])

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
            # Episodes end only where the seat is free or will be; finish the seat's service if needed.
            self._wait_until_free()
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
        self._textbook = self.config.textbook
        self._pending = np.zeros(self.n_games)
        self._pushed = np.zeros(self.n_games, dtype=bool)
        self._hidden = np.zeros(self.n_games, dtype=np.int64)
        self._reset_windows: np.ndarray | None = None
        self._actions = np.zeros((self.n_games, self.n_bidders, 3))
        self._episode_steps = np.zeros(self.n_games, dtype=np.int64)
        if self._hist is not None:
            self._hist.reset()
            push = self._free.copy()
            push[:, self.seat] = False  # the seat's row is pushed by _observation()
            self._hist.push(self._obs.reshape(-1, N_FEATURES), push.reshape(-1))
        self._started = True

    # ------------------------------------------------------------------ engine stepping
    def _windows(self) -> np.ndarray | None:
        if self._hist is None:
            return None
        return self._hist.windows.reshape(self.n_games, self.n_bidders, self._hist.nu, N_FEATURES)

    def _engine_step(self) -> StepResult:
        """One engine step: opponents act on their free rows, the engine steps, windows are updated."""
        acts = self._actions
        deciding = self._free.copy()
        deciding[:, self.seat] = False
        self.opponents.fill_actions(acts, self._obs, self._values, deciding, self._windows())
        res = self.game.step(acts)
        payoff = res.payoff[:, self.seat]
        if not np.isfinite(payoff).all():
            g = int(np.nonzero(~np.isfinite(payoff))[0][0])
            raise FloatingPointError(
                f"{self.owner}: the engine returned the non-finite payoff {payoff[g]} for seat {self.seat} of game {g}"
            )
        self._obs = res.obs
        self._free = np.asarray(res.free, dtype=bool)
        if self._textbook:  # paper mode has no private values (NaN); game.state is not free to build
            self._values = np.asarray(self.game.state.values, dtype=np.float64)
        self._pushed[:] = False
        self._reset_windows = None
        if self._hist is not None:
            over = res.game_over.reshape(-1)
            if over.any():
                if res.game_over[:, self.seat].any():
                    # The seat's window at its last decision: the terminal observation is built from it.
                    self._reset_windows = self._hist.get(self._seat_rows)
                self._hist.reset(over)
            push = self._free.copy()
            push[:, self.seat] = False  # the seat's row is pushed when the view hands it a decision
            self._hist.push(res.obs.reshape(-1, N_FEATURES), push.reshape(-1))
        return res

    @property
    def _seat_rows(self) -> np.ndarray:
        return np.arange(self.n_games) * self.n_bidders + self.seat

    def _hold_rows(self, rows: np.ndarray) -> None:
        """Actions of the seat in the games that wait for the others (see ``_compute_hold_action``)."""
        if rows.any():
            self._actions[rows, self.seat] = self._hold_action

    def _wait_until_free(self) -> None:
        """Advance the engine (the seat idling) until the seat is free in every game; payoffs go to pending."""
        guard = 0
        while not self._free[:, self.seat].all():
            self._hold_rows(self._free[:, self.seat])
            res = self._engine_step()
            self._pending += res.payoff[:, self.seat]
            self._hidden += res.game_over[:, self.seat]
            guard += 1
            if guard > self._max_wait:
                raise RuntimeError(f"{self.owner}: seat {self.seat} was not free after {guard} engine steps")

    @property
    def _max_wait(self) -> int:
        cfg = self.config
        return 4 * (cfg.max_duration + cfg.fixed_duration + cfg.max_backoff_duration + cfg.game_length + 2)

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
        if new.any():
            mask = np.zeros(self.n_games * self.n_bidders, dtype=bool)
            mask[rows[new]] = True
            self._hist.push(self._obs.reshape(-1, N_FEATURES), mask)
            self._pushed |= new
        win = self._hist.get(rows)[:, -self.history :]
        if not free.all():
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
        shape = (self.n_games, self.action_map.size)
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"{self.owner}: action of type {type(actions).__name__} is invalid: must be a numeric array"
            ) from None
        if a.shape != shape:
            raise ValueError(
                f"{self.owner}: actions of shape {a.shape} are invalid: expected {shape} "
                f"(components {self.action_map.components})"
            )
        bad = ~np.isfinite(a)
        if bad.any():
            g, j = (int(i) for i in np.argwhere(bad)[0])
            raise ValueError(
                f"{self.owner}: action component {self.action_map.components[j]!r} of game {g} is {a[g, j]}: "
                "actions must be finite (NaN/inf are reported, never clipped)"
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
            the last observations of the ended episodes (rows where the episode did not end are zeros)
        """
        if not self._started:
            raise RuntimeError(f"{self.owner}: call reset() before step()")
        a = self.validate_actions(actions)
        clipped = np.clip(a, 0.0, 1.0)
        n_clipped = np.count_nonzero(clipped != a, axis=1)
        B, seat = self.n_games, self.seat
        acted = self._free[:, seat].copy()
        if acted.any():
            self._actions[acted, seat] = self.action_map.to_engine(clipped[acted], self._values[acted, seat])
        decision_values = self._values[:, seat].copy()

        payoff_acc = self._pending.copy()
        self._pending[:] = 0.0
        hidden = self._hidden.copy()
        self._hidden[:] = 0
        ext_acc = np.zeros(B)
        ext_got = np.zeros(B, dtype=bool)
        in_transition = np.ones(B, dtype=bool)
        ended = np.zeros(B, dtype=bool)
        game_payoff = np.zeros(B)
        jain = np.full(B, np.nan)
        won = np.zeros(B, dtype=bool)
        payment = np.zeros(B)
        bankrupt = np.zeros(B, dtype=bool)
        n_steps = np.zeros(B, dtype=np.int64)
        n_idle = np.zeros(B, dtype=np.int64)
        end_feats = np.zeros((B, N_FEATURES), dtype=np.float32)
        end_windows = None
        if self._hist is not None and self.history is not None:
            end_windows = np.zeros((B, self._hist.nu, N_FEATURES), dtype=np.float32)
        price = np.full(B, np.nan)
        backed_off = np.zeros(B, dtype=bool)
        clearing = np.full(B, np.nan)
        first = True
        any_ended = False
        guard = 0
        while True:
            if not first:
                hold = ~in_transition & self._free[:, seat]
                self._hold_rows(hold)
                n_idle += hold & ~ended
            res = self._engine_step()
            p = res.payoff[:, seat]
            if any_ended:
                live = ~ended  # games whose episode has not ended earlier in this view step
                payoff_acc[live] += p[live]
                self._pending[ended] += p[ended]
                n_steps += live
                won |= res.won[:, seat] & live
                payment[live] += res.payment[live, seat]
                bankrupt |= res.bankrupt[:, seat] & live
            else:  # the common case, without masks
                live = ~ended
                payoff_acc += p
                n_steps += 1
                won |= res.won[:, seat]
                payment += res.payment[:, seat]
                bankrupt |= res.bankrupt[:, seat]
            if first:
                price = np.where(res.participated[:, seat], res.price[:, seat], np.nan)
                backed_off = res.backed_off[:, seat].copy()
                clearing = np.where(res.won[:, seat], res.clearing_price, np.nan)
            over = res.game_over[:, seat]
            if over.any():
                new_end = over & live
                hidden += over & ended
                ext = res.extrinsic[:, seat]
                got = new_end & np.isfinite(ext)
                ext_acc[got] = ext[got]
                ext_got |= got
                game_payoff[new_end] = res.game_payoff[new_end, seat]
                jain[new_end] = np.where(res.game_end[new_end], res.jain[new_end], np.nan)
                end_feats[new_end] = res.obs[new_end, seat]
                if end_windows is not None:
                    assert self._reset_windows is not None
                    end_windows[new_end] = self._reset_windows[new_end]
                ended |= new_end
                any_ended = True
            in_transition &= ~(self._free[:, seat] | over)
            first = False
            guard += 1
            if self.sync == "step" or self._free[:, seat].all():
                break
            if guard > self._max_wait:
                raise RuntimeError(f"{self.owner}: seat {seat} was not free after {guard} engine steps")

        self._episode_steps += 1
        cut = np.zeros(B, dtype=bool)
        if self.max_episode_steps is not None:
            cut = ~ended & (self._episode_steps >= self.max_episode_steps)
        if cut.any():
            end_feats[cut] = self._obs[cut, seat]
            if end_windows is not None:
                assert self._hist is not None
                rows = self._seat_rows[cut]
                end_windows[cut] = self._hist.get(rows)
                # The cut episode's window is closed: the next episode starts zero-padded.
                mask = np.zeros(B * self.n_bidders, dtype=bool)
                mask[rows] = True
                self._hist.reset(mask)
                self._pushed[cut] = False
        done = ended | cut
        closing = np.zeros((B, *self.observation_space.shape), dtype=np.float32)
        if done.any():
            idx = np.nonzero(done)[0]
            closing[idx] = self._closing_observation(
                None if end_windows is None else end_windows[idx], end_feats[idx]
            )
            self._episode_steps[done] = 0

        obs = self._observation()
        if self.reward_mode == "payoff":
            reward = payoff_acc
        elif self.reward_mode == "payoff+extrinsic":
            reward = payoff_acc + ext_acc
        else:
            reward = ext_acc
        if not np.isfinite(reward).all():
            g = int(np.nonzero(~np.isfinite(reward))[0][0])
            raise FloatingPointError(
                f"{self.owner}: non-finite reward {reward[g]} in game {g} (payoff {payoff_acc[g]}, extrinsic "
                f"signal {ext_acc[g]})"
            )

        # Built from Python lists: per-element numpy scalar conversion dominates for thousands of games.
        prices = [None if p != p else p for p in price.tolist()]  # NaN (not submitted) -> None
        infos: list[dict[str, Any]] = [
            {
                "won": w,
                "payment": pay,
                "price": pr,
                "backed_off": bo,
                "bankrupt": bk,
                "payoff": po,
                "clipped_action": nc,
                "engine_steps": ns,
                "idle_steps": ni,
                "acted": ac,
            }
            for w, pay, pr, bo, bk, po, nc, ns, ni, ac in zip(
                won.tolist(),
                payment.tolist(),
                prices,
                backed_off.tolist(),
                bankrupt.tolist(),
                payoff_acc.tolist(),
                n_clipped.tolist(),
                n_steps.tolist(),
                n_idle.tolist(),
                acted.tolist(),
            )
        ]
        if self.config.textbook:
            for info, v in zip(infos, decision_values.tolist()):
                info["value"] = v
        for g in np.nonzero(~np.isnan(clearing))[0].tolist():
            infos[g]["clearing_price"] = float(clearing[g])
        for g in np.nonzero(ended)[0].tolist():
            info = infos[g]
            info["game_over"] = True
            info["game_payoff"] = float(game_payoff[g])
            if ext_got[g]:
                info["extrinsic_reward"] = float(ext_acc[g])
            if not np.isnan(jain[g]):
                info["jain"] = float(jain[g])
        for g in np.nonzero(hidden)[0].tolist():
            infos[g]["hidden_game_overs"] = int(hidden[g])
        return obs, reward, done, infos, closing


class BidderEnv(gym.Env):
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
    :param render_mode: only ``None`` is supported
    :param config_overrides: ``AuctionConfig`` field overrides, e.g. ``max_price=8.0``
    """

    metadata: dict[str, Any] = {"render_modes": []}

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
        if render_mode is not None:
            raise TypeError(
                # TypeError, like an unexpected keyword: SB3 retries gym.make without render_mode="rgb_array".
                f"BidderEnv: render_mode={render_mode!r} is not supported: must be None (no rendering)"
            )
        self.render_mode = None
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
            sync="all_free",
            max_episode_steps=max_episode_steps,
            shading_max=shading_max,
            reverse_shading=reverse_shading,
            owner="BidderEnv",
        )
        self.observation_space = self._runner.observation_space
        self.action_space = self._runner.action_space
        self._seed = self._runner.seed

    # ------------------------------------------------------------------ properties
    @property
    def seat(self) -> int:
        """The seat this env exposes."""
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
        """The underlying engine (one game)."""
        return self._runner.game

    @property
    def opponents(self) -> OpponentSet:
        """The opponents of the other seats."""
        return self._runner.opponents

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
        a = np.asarray(action, dtype=np.float64) if not isinstance(action, np.ndarray) else action
        if a.shape != self.action_space.shape:
            raise ValueError(
                f"BidderEnv: action of shape {np.shape(action)} is invalid: expected {self.action_space.shape} "
                f"(components {self._runner.action_map.components})"
            )
        obs, reward, done, infos, terminal = self._runner.step(a[None])
        info = infos[0]
        if done[0]:
            # gymnasium: the episode's last observation is returned; reset() then starts the next episode.
            return terminal[0], float(reward[0]), False, True, info
        return obs[0], float(reward[0]), False, False, info

    def set_opponents(self, opponents: Any) -> None:
        """
        Replace the opponents (works through ``VecEnv.env_method("set_opponents", ...)``).

        :param opponents: opponent specification (see :func:`~sb3_draco.envs.opponents.make_opponents`)
        """
        self._runner.set_opponents(opponents)

    def render(self) -> None:
        """No rendering (``render_mode`` is always ``None``)."""
        return None

    def close(self) -> None:
        """Nothing to release."""
