"""``AuctionParallelEnv``: a PettingZoo ``ParallelEnv`` over all seats of one repeated-auction game.

Agents ``"bidder_0" .. "bidder_{n-1}"`` act simultaneously, one engine step per ``step``. PettingZoo's parallel
API expects an action from every live agent at every step, but only the *free* seats decide: actions of
occupied seats (in service, backing off, or with a pending bid; the observation's ``occupied`` feature tells
them) are accepted and ignored, and may even be omitted (``infos[agent]["acted"]`` says whether an action was
used). An episode is one global game: at the game end every agent is truncated (continuing task) and
``agents`` becomes empty; ``reset()`` continues with the game the engine has already restarted
(``reset(seed=...)`` reseeds and restarts). A seat's bankruptcy ends its reserve's game but not the episode:
it is reported in that agent's info (``bankrupt``, ``game_payoff``, ``extrinsic_reward``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sb3_draco.envs.actions import ActionMap
from sb3_draco.envs.bidder_env import REWARD_MODES, _child_seeds, _choice, _seed_arg, resolve_config
from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import AuctionGame
from sb3_draco.envs.history import HistoryBuffer, history_space, validate_history
from sb3_draco.envs.observation import N_FEATURES, feature_bounds
from sb3_draco.envs.render import TEXT_RENDER_MODES, check_render_mode, seat_text

__all__ = ["AuctionParallelEnv"]


class AuctionParallelEnv(ParallelEnv):
    """
    All seats of one game as PettingZoo agents.

    :param config: the game (default: the paper's FP game); ``config_overrides`` are applied on top
    :param history: ``None`` or ``nu``: each agent observes a ``(nu, n_features)`` window of its last decisions
    :param action_mode: ``"absolute"`` or ``"shading"`` (textbook only)
    :param backoff_action: include the backoff decision in the action (default: paper yes, textbook no)
    :param seed: seed of the engine
    :param reward_mode: ``"payoff"`` (each seat's payoff this step), ``"payoff+extrinsic"`` or ``"extrinsic"``
    :param shading_max: largest shading factor (``action_mode="shading"``)
    :param reverse_shading: reverse-auction shading form, ``"cost"`` or ``"mirror"``
    :param render_mode: ``None``, ``"human"`` (prints one line of every bidder's state per step) or ``"ansi"``
        (:meth:`render` returns that line)
    :param config_overrides: ``AuctionConfig`` field overrides
    """

    metadata: dict[str, Any] = {
        "name": "sb3_draco_auction_v0",
        "render_modes": list(TEXT_RENDER_MODES),
        "render_fps": 4,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        config: AuctionConfig | None = None,
        history: int | None = None,
        action_mode: str = "absolute",
        backoff_action: bool | None = None,
        seed: int | None = None,
        reward_mode: str = "payoff",
        shading_max: float | None = None,
        reverse_shading: str = "cost",
        render_mode: str | None = None,
        **config_overrides: Any,
    ) -> None:
        owner = "AuctionParallelEnv"
        self.render_mode = check_render_mode(owner, render_mode)
        self._last_infos: dict[str, dict[str, Any]] = {}
        self.config = resolve_config(config, config_overrides, owner)
        self.reward_mode = _choice(owner, "reward_mode", reward_mode, REWARD_MODES)
        _choice(owner, "action_mode", action_mode, ("absolute", "shading"))
        if action_mode == "shading" and not self.config.textbook:
            raise ValueError(
                f"{owner}: action_mode='shading' is invalid with mode={self.config.mode!r}: must be 'absolute' "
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
        self._seed = _seed_arg(owner, seed)
        self.action_map = ActionMap(
            self.config,
            action_mode=action_mode,
            backoff=None if backoff_action is None else bool(backoff_action),
            shading_max=shading_max,
            reverse_shading=reverse_shading,
        )
        n = self.config.n_bidders
        self.n_bidders = n
        self.possible_agents: list[str] = [f"bidder_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        low, high = feature_bounds(self.config)
        feature_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self._obs_space = (
            feature_space if self.history is None else history_space(feature_space, self.history)
        )
        self._act_space = self.action_map.action_space
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, self._act_space)
        self.state_space = spaces.Box(low=np.tile(low, n), high=np.tile(high, n), dtype=np.float32)
        self.game = AuctionGame(self.config, n_games=1)
        self._hist = HistoryBuffer(n, self.history, N_FEATURES) if self.history is not None else None
        self._started = False

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Space:
        """Observation space of ``agent`` (one shared object, as PettingZoo requires a stable object per agent)."""
        if agent not in self._index:
            raise ValueError(
                f"AuctionParallelEnv: agent={agent!r} is invalid: must be one of {self.possible_agents}"
            )
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        """Action space of ``agent`` (one shared object)."""
        if agent not in self._index:
            raise ValueError(
                f"AuctionParallelEnv: agent={agent!r} is invalid: must be one of {self.possible_agents}"
            )
        return self._act_space

    # ------------------------------------------------------------------ helpers
    def _observations(self) -> dict[str, np.ndarray]:
        feats = self._obs[0]
        if self._hist is None:
            return {a: np.array(feats[i], dtype=np.float32) for i, a in enumerate(self.possible_agents)}
        assert self.history is not None
        new = self._free & ~self._pushed
        if new.any():
            self._hist.push(feats, new)
            self._pushed |= new
        win = self._hist.get()
        busy = ~self._free
        if busy.any():
            # An occupied seat sees its last nu-1 decisions and its current (occupied) features.
            win[busy] = np.concatenate([win[busy, 1:], feats[busy, None, :]], axis=1)
        return {a: win[i] for i, a in enumerate(self.possible_agents)}

    def state(self) -> np.ndarray:
        """Global state: every seat's current features, concatenated (``(n_bidders * n_features,)``)."""
        if not self._started:
            raise RuntimeError("AuctionParallelEnv: call reset() before state()")
        return np.array(self._obs[0].reshape(-1), dtype=np.float32)

    # ------------------------------------------------------------------ PettingZoo API
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """
        Start an episode (one global game).

        :param seed: reseed and restart; without it the game the engine has restarted continues (the first
            call uses the constructor's seed)
        :param options: unused
        :return: observations and infos of every agent
        """
        seed = _seed_arg("AuctionParallelEnv", seed)
        if seed is not None or not self._started:
            (engine_seed,) = _child_seeds(self._seed if seed is None else seed, 1)
            self._obs = self.game.reset(seed=engine_seed)
            if self._hist is not None:
                self._hist.reset()
            self._free = np.array(self.game.state.free[0], dtype=bool)
            self._pushed = np.zeros(self.n_bidders, dtype=bool)
            self._started = True
        self._values = np.array(self.game.state.values[0], dtype=np.float64)
        self.agents = list(self.possible_agents)
        obs = self._observations()
        return obs, {a: {"acted": False} for a in self.agents}

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """
        One engine step.

        :param actions: ``agent -> action``; required for free seats, ignored (and optional) for occupied
            ones. Values outside ``[0, 1]`` are clipped (``infos[agent]["clipped_action"]``); NaN/inf of a
            free seat raise ``ValueError``
        :return: observations, rewards, terminations (always False), truncations (True at the game end),
            infos
        """
        if not self.agents:
            raise RuntimeError("AuctionParallelEnv: the episode is over (no live agents): call reset()")
        if not isinstance(actions, dict):
            raise TypeError(
                f"AuctionParallelEnv: actions must be a dict agent -> action, got {type(actions).__name__}"
            )
        unknown = sorted(set(actions) - set(self.agents), key=str)
        if unknown:
            raise ValueError(
                f"AuctionParallelEnv: actions for unknown agents {unknown}: agents are {self.agents}"
            )
        n, k = self.n_bidders, self.action_map.size
        free = self._free
        norm = np.zeros((n, k))
        n_clipped = np.zeros(n, dtype=np.int64)
        for agent in self.agents:
            i = self._index[agent]
            if agent not in actions:
                if free[i]:
                    raise ValueError(f"AuctionParallelEnv: missing action for {agent}, whose seat is free")
                continue
            a = np.asarray(actions[agent], dtype=np.float64)
            if a.shape != (k,):
                raise ValueError(
                    f"AuctionParallelEnv: action of {agent} has shape {a.shape}: expected ({k},) "
                    f"(components {self.action_map.components})"
                )
            if not free[i]:
                continue  # occupied seat: ignored, whatever it holds
            if not np.isfinite(a).all():
                raise ValueError(
                    f"AuctionParallelEnv: action of {agent} is {a.tolist()}: actions of free seats must be finite "
                    "(NaN/inf are reported, never clipped)"
                )
            clipped = np.clip(a, 0.0, 1.0)
            n_clipped[i] = int(np.count_nonzero(clipped != a))
            norm[i] = clipped
        engine = np.zeros((1, n, 3))
        if free.any():
            engine[0, free] = self.action_map.to_engine(norm[free], self._values[free])
        res = self.game.step(engine)
        payoff = res.payoff[0]
        if not np.isfinite(payoff).all():
            i = int(np.nonzero(~np.isfinite(payoff))[0][0])
            raise FloatingPointError(
                f"AuctionParallelEnv: the engine returned the non-finite payoff {payoff[i]} for seat {i}"
            )
        self._obs = res.obs
        acted = free
        self._free = np.array(res.free[0], dtype=bool)
        if self.config.textbook:  # paper mode has no private values (NaN); game.state is not free to build
            self._values = np.array(self.game.state.values[0], dtype=np.float64)
        self._pushed = np.zeros(n, dtype=bool)
        over = res.game_over[0]
        if self._hist is not None and over.any():
            self._hist.reset(over)
        ext = res.extrinsic[0]
        got = over & np.isfinite(ext)
        ext_value = np.where(got, ext, 0.0)
        if self.reward_mode == "payoff":
            reward = payoff
        elif self.reward_mode == "payoff+extrinsic":
            reward = payoff + ext_value
        else:
            reward = ext_value
        game_end = bool(res.game_end[0])
        textbook = self.config.textbook
        agents = list(self.agents)
        obs = self._observations()
        rewards = {name: float(reward[self._index[name]]) for name in agents}
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, game_end)
        infos: dict[str, dict[str, Any]] = {}
        for name in agents:
            i = self._index[name]
            info: dict[str, Any] = {
                "won": bool(res.won[0, i]),
                "payment": float(res.payment[0, i]),
                "price": None if np.isnan(res.price[0, i]) else float(res.price[0, i]),
                "backed_off": bool(res.backed_off[0, i]),
                "bankrupt": bool(res.bankrupt[0, i]),
                "payoff": float(payoff[i]),
                "clipped_action": int(n_clipped[i]),
                "acted": bool(acted[i]),
            }
            if textbook:
                info["value"] = float(res.values[0, i])
            if over[i]:
                info["game_over"] = True
                info["game_payoff"] = float(res.game_payoff[0, i])
                if got[i]:
                    info["extrinsic_reward"] = float(ext[i])
            if game_end:
                info["jain"] = float(res.jain[0])
            infos[name] = info
        if game_end:
            self.agents = []
        if self.render_mode is not None:
            self._last_infos = infos
            if self.render_mode == "human":
                print(self._text())
        return obs, rewards, terminations, truncations, infos

    def _text(self) -> str:
        step = int(self.game.state.step_in_game[0])
        seats = " | ".join(f"{name}: {seat_text(info)}" for name, info in self._last_infos.items())
        return f"step {step}/{self.config.game_length} | {seats or 'no step yet'}"

    def render(self) -> str | None:
        """
        ``"ansi"``: the line of every bidder's state after the last step; ``"human"`` prints it at every step and
        this returns None, as does ``render_mode=None``.
        """
        return self._text() if self.render_mode == "ansi" else None

    def close(self) -> None:
        """Nothing to release."""
