"""``SeatGroupVecEnv``: the VecEnv one learner of a population trains on (its seats in every game).

The learner's own, unmodified ``learn()`` loop runs on it in its own thread. ``step_wait`` hands the actions to
the :class:`~sb3_draco.population.hub.LockstepHub` and returns when the shared games have advanced one step.
Sub-env ``i`` is seat ``seats[i % m]`` of game ``i // m`` (``m = len(seats)``).

What a step returns is the lock-step view (see :mod:`sb3_draco.envs.lockstep`): one engine step; while a seat is
occupied its action has no effect (``info["acted"] = False``). Game overs are SB3 auto-resets:
``dones[i] = True``, ``infos[i]["terminal_observation"]``, ``infos[i]["TimeLimit.truncated"] = True`` (a
continuing task, SB3 bootstraps) and ``infos[i]["extrinsic_reward"]``, ``["game_payoff"]``, ``["jain"]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_draco.envs.lockstep import LockstepStep

if TYPE_CHECKING:
    from sb3_draco.population.hub import LockstepHub

__all__ = ["SeatGroupVecEnv"]


class SeatGroupVecEnv(VecEnv):
    """
    One learner's seats of a lock-step population, as an SB3 VecEnv.

    :param hub: the population's hub
    :param learner: index of the learner in the hub
    :param seats: the learner's seats
    :param n_games: parallel games
    :param observation_space: per-seat observation space
    :param action_space: per-seat action space
    :param reward_mode: ``"payoff"``, ``"payoff+extrinsic"`` or ``"extrinsic"``
    """

    def __init__(
        self,
        hub: LockstepHub,
        learner: int,
        seats: Sequence[int],
        n_games: int,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        reward_mode: str = "payoff",
    ) -> None:
        self.hub = hub
        self.learner = learner
        self.seats = [int(s) for s in seats]
        self.n_games = n_games
        self.reward_mode = reward_mode
        self.render_mode = None
        self._pending: np.ndarray | None = None
        self._result: VecEnvStepReturn | None = None
        self._action_shape: tuple[int, ...] = tuple(action_space.shape)
        super().__init__(n_games * len(self.seats), observation_space, action_space)

    # ------------------------------------------------------------------ hub side
    def split(self, obs: np.ndarray) -> np.ndarray:
        """This learner's rows ``(n_games * m, *obs_shape)`` of an all-seat ``(B, n, *obs_shape)`` array."""
        part = obs[:, self.seats]
        return np.ascontiguousarray(part.reshape(self.num_envs, *part.shape[2:]))

    def pending_actions(self) -> np.ndarray:
        """The submitted actions as ``(B, m, action_dim)``."""
        assert self._pending is not None
        return self._pending.reshape(self.n_games, len(self.seats), -1)

    def deliver(self, step: LockstepStep) -> None:
        """Build this learner's step return from the all-seat result (called by the hub)."""
        seats = self.seats
        eng = step.engine
        obs = self.split(step.obs)
        payoff = step.payoff[:, seats].reshape(-1)
        ext = step.extrinsic[:, seats].reshape(-1)
        done = step.game_over[:, seats].reshape(-1)
        has_ext = np.isfinite(ext)
        if self.reward_mode == "payoff":
            reward = payoff
        elif self.reward_mode == "payoff+extrinsic":
            reward = payoff + np.where(has_ext, ext, 0.0)
        else:
            reward = np.where(has_ext, ext, 0.0)
        flat = (slice(None), seats)
        won = eng.won[flat].reshape(-1).tolist()
        price = eng.price[flat].reshape(-1).tolist()
        infos: list[dict[str, Any]] = [
            {
                "acted": ac,
                "won": w,
                "payment": pay,
                "price": None if pr != pr else pr,  # NaN: no bid
                "backed_off": bo,
                "bankrupt": bk,
                "payoff": po,
                "clipped_action": nc,
            }
            for ac, w, pay, pr, bo, bk, po, nc in zip(
                step.acted[flat].reshape(-1).tolist(),
                won,
                eng.payment[flat].reshape(-1).tolist(),
                price,
                eng.backed_off[flat].reshape(-1).tolist(),
                eng.bankrupt[flat].reshape(-1).tolist(),
                payoff.tolist(),
                step.clipped[flat].reshape(-1).tolist(),
            )
        ]
        if np.count_nonzero(done):
            closing = self.split(step.closing_obs)
            game_payoff = eng.game_payoff[flat].reshape(-1)
            jain = np.repeat(np.asarray(eng.jain), len(seats))
            for i in np.flatnonzero(done).tolist():
                info = infos[i]
                info["terminal_observation"] = closing[i]
                info["TimeLimit.truncated"] = True
                info["game_over"] = True
                info["game_payoff"] = float(game_payoff[i])
                if has_ext[i]:
                    info["extrinsic_reward"] = float(ext[i])
                if jain[i] == jain[i]:
                    info["jain"] = float(jain[i])
        self._result = (obs, reward.astype(np.float32), done, infos)

    # ------------------------------------------------------------------ VecEnv API (learner side)
    def reset(self) -> VecEnvObs:
        """
        The current observations of the learner's seats: the shared games are not restarted by one learner
        (they restart by themselves at game end), so a ``learn()`` that resets joins the running games.
        """
        self._reset_seeds()
        self._reset_options()
        return self.split(self.hub.current_observation())

    def step_async(self, actions: np.ndarray) -> None:
        """
        Store the actions of the next step.

        :param actions: ``(num_envs, action_dim)``
        """
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, *self._action_shape):
            raise ValueError(
                f"SeatGroupVecEnv ({self.hub.names[self.learner]}): actions of shape {a.shape} are invalid: "
                f"expected {(self.num_envs, *self._action_shape)}"
            )
        self._pending = a

    def step_wait(self) -> VecEnvStepReturn:
        """Wait for the shared games to advance with every learner's actions, and return this learner's part."""
        if self._pending is None:
            raise RuntimeError("SeatGroupVecEnv: step_async() must be called before step_wait()")
        self.hub.submit(self.learner)
        result, self._result, self._pending = self._result, None, None
        assert result is not None
        return result

    def close(self) -> None:
        """Nothing to release (the hub owns the games)."""

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """An attribute of this view, once per requested sub-env."""
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of this view (shared by all sub-envs)."""
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of this view once; the result is repeated per requested sub-env."""
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """The sub-envs are seats of shared games, never gymnasium wrappers."""
        return [False for _ in self._indices(indices)]
