"""``AuctionVecEnv``: an SB3 ``VecEnv`` exposing one seat across the ``n_games`` games of one vectorised engine.

A model trains on many games at once without any Python loop over games: every ``step_wait`` makes one call
per opponent object and engine step for all games together.

What one step is (``sync``, see :class:`~sb3_draco.envs.bidder_env.SeatRunner` and ``docs/envs.md``):

* ``sync="decision"`` (default): one decision of the seat in every game, exactly the transition a
  ``BidderEnv`` on that game produces. The engine steps every game with the seat's actions, then steps only the
  games where the seat is occupied (the others do not advance) until the seat is free again in all of them;
  the seat acts in every game at every step.
* ``sync="step"``: one engine step of every game; games where the seat is occupied report a transition whose
  action had no effect (``info["acted"] = False``). Exact game dynamics, at the price of no-op transitions;
  this is the lock-step view a multi-learner runner needs.

Episode ends (the seat's game over) are SB3-style auto-resets: ``dones[i] = True``,
``infos[i]["terminal_observation"]``, ``infos[i]["TimeLimit.truncated"] = True`` (continuing task: SB3
bootstraps) and ``infos[i]["extrinsic_reward"]``; the returned observation is the first one of the next game.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_draco.envs.bidder_env import SeatRunner, SeatViewProperties, resolve_config
from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.render import check_render_mode, seat_text

__all__ = ["AuctionVecEnv"]


class AuctionVecEnv(SeatViewProperties, VecEnv):
    """
    One seat of ``n_games`` parallel games of one :class:`~sb3_draco.envs.game.AuctionGame`, as an SB3 VecEnv.

    :param config: the game (default: the paper's FP game); ``config_overrides`` are applied on top
    :param n_games: number of parallel games (= ``num_envs``)
    :param seat: the seat exposed in every game
    :param opponents: the other seats' players (see :class:`~sb3_draco.envs.bidder_env.BidderEnv`); one object
        controlling several seats is called once per engine step for all its seats of all games
    :param reward_mode: ``"payoff"``, ``"payoff+extrinsic"`` or ``"extrinsic"``
    :param history: ``None`` or ``nu`` (a ``(nu, n_features)`` window of the seat's last decisions)
    :param action_mode: ``"absolute"`` or ``"shading"`` (textbook only)
    :param backoff_action: include the backoff decision in the action (default: paper yes, textbook no)
    :param seed: seed of the engine and the opponents; ``seed(s)`` before ``reset()`` overrides it (the one
        engine takes ``s``; the list SB3's ``seed`` returns, ``s + i``, is informative only)
    :param sync: ``"decision"`` or ``"step"`` (see the module doc)
    :param max_episode_steps: additionally truncate episodes after this many steps (per game)
    :param shading_max: largest shading factor (``action_mode="shading"``)
    :param reverse_shading: reverse-auction shading form, ``"cost"`` or ``"mirror"``
    :param render_mode: ``None``, ``"human"`` (prints one line of the seat's state per game and step) or
        ``"ansi"`` (:meth:`render_text` returns those lines)
    :param config_overrides: ``AuctionConfig`` field overrides
    """

    def __init__(
        self,
        config: AuctionConfig | None = None,
        n_games: int = 8,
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
        render_mode: str | None = None,
        **config_overrides: Any,
    ) -> None:
        mode = check_render_mode("AuctionVecEnv", render_mode)
        self._last_infos: list[dict[str, Any]] = []
        self.config = resolve_config(config, config_overrides, "AuctionVecEnv")
        self._runner = SeatRunner(
            self.config,
            n_games=n_games,
            seat=seat,
            opponents=opponents,
            reward_mode=reward_mode,
            history=history,
            action_mode=action_mode,
            backoff_action=backoff_action,
            seed=seed,
            sync=sync,
            max_episode_steps=max_episode_steps,
            shading_max=shading_max,
            reverse_shading=reverse_shading,
            owner="AuctionVecEnv",
        )
        self.render_mode = mode  # VecEnv.__init__ reads it through get_attr
        self._pending_actions: np.ndarray | None = None
        super().__init__(self._runner.n_games, self._runner.observation_space, self._runner.action_space)

    # ------------------------------------------------------------------ properties
    @property
    def n_games(self) -> int:
        """Number of parallel games (``num_envs``)."""
        return self._runner.n_games

    @property
    def sync(self) -> str:
        """What one step is: ``"decision"`` (one decision of the seat per game) or ``"step"`` (one engine step)."""
        return self._runner.sync

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        """
        First call (or after ``seed()``): restart every game with the seed; later calls continue the running
        games (the engine restarts games by itself) and return the current observations.

        :return: observations ``(n_games, *observation_space.shape)``
        """
        seed = self._seeds[0]
        obs = self._runner.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        names = self._runner.opponents.names
        self.reset_infos = [{"opponents": dict(names)} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """
        Store the actions of the next step.

        :param actions: ``(n_games, action_dim)`` normalised actions
        """
        self._pending_actions = self._runner.validate_actions(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """
        Play the stored actions.

        :return: observations, rewards (float32), dones, infos
        """
        if self._pending_actions is None:
            raise RuntimeError("AuctionVecEnv: step_async() must be called before step_wait()")
        actions, self._pending_actions = self._pending_actions, None
        obs, reward, done, infos, closing = self._runner.step_checked(actions)
        if closing.size:
            for k, i in enumerate(np.flatnonzero(done).tolist()):
                info = infos[i]
                info["terminal_observation"] = closing[k]
                info["TimeLimit.truncated"] = True
        if self.render_mode is not None:
            self._last_infos = infos
            if self.render_mode == "human":
                print("\n".join(self.render_text()))
        return obs, reward.astype(np.float32), done, infos

    def render_text(self) -> list[str]:
        """One line per game: the seat's state after the last step (``render_mode`` ``"human"``/``"ansi"``)."""
        state = self._runner.game.state
        seat = self._runner.seat
        infos = self._last_infos or [{}] * self.num_envs
        return [
            f"game {g} seat {seat} | step {int(state.step_in_game[g])}/{self.config.game_length} | reserve "
            f"{float(state.reserve[g, seat]):.4g} | {seat_text(info or None)}"
            for g, info in enumerate(infos)
        ]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """
        No image: ``"human"`` prints :meth:`render_text` at every step (and here), ``"ansi"`` has
        :meth:`render_text`; the return value is None.

        :param mode: defaults to ``render_mode``
        """
        if (mode or self.render_mode) == "human":
            print("\n".join(self.render_text()))
        return None

    def close(self) -> None:
        """Nothing to release."""

    def set_opponents(self, opponents: Any) -> None:
        """
        Replace the opponents of all games (effective from the next step; call it at rollout boundaries).

        :param opponents: opponent specification (see :func:`~sb3_draco.envs.opponents.make_opponents`)
        """
        self._runner.set_opponents(opponents)

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            out = [int(indices)]
        elif isinstance(indices, Iterable):
            out = [int(i) for i in indices]
        else:
            raise TypeError(
                f"AuctionVecEnv: indices={indices!r} is invalid: must be None, an int or an iterable"
            )
        bad = [i for i in out if not 0 <= i < self.num_envs]
        if bad:
            raise ValueError(f"AuctionVecEnv: indices {bad} are invalid: must be in [0, {self.num_envs - 1}]")
        return out

    def _require_all(self, indices: VecEnvIndices, what: str) -> list[int]:
        idx = self._indices(indices)
        if sorted(set(idx)) != list(range(self.num_envs)):
            raise ValueError(
                f"AuctionVecEnv.{what}: indices={indices!r} is invalid: the {self.num_envs} games share one engine, "
                "so attributes and methods apply to all of them (use indices=None)"
            )
        return idx

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """
        An attribute of the view, once per requested game (all games share the view's attributes).

        :param attr_name: attribute name
        :param indices: games
        """
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """
        Set an attribute of the view (shared by all games, so ``indices`` must cover all games).

        :param attr_name: attribute name
        :param value: new value
        :param indices: games (all of them)
        """
        self._require_all(indices, "set_attr")
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """
        Call a method of the view once (shared by all games, so ``indices`` must cover all games), e.g.
        ``env_method("set_opponents", model)``.

        :param method_name: method name
        :param method_args: positional arguments
        :param indices: games (all of them)
        :param method_kwargs: keyword arguments
        :return: the result, repeated once per game
        """
        idx = self._require_all(indices, "env_method")
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """
        The games are not gymnasium envs, so they are never wrapped (use ``VecMonitor`` for episode statistics).

        :param wrapper_class: the wrapper class
        :param indices: games
        """
        return [False for _ in self._indices(indices)]
