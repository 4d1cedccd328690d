"""Rollout buffer of DRACO2: SB3's ``RolloutBuffer`` plus what curiosity, credit assignment, FSP and the
average-reward critic need (true successor observations, the played env action, raw payoffs, extrinsic
signals, game ends, the FSP choice)."""

from __future__ import annotations

from collections.abc import Generator
from typing import NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.vec_env import VecNormalize

from sb3_draco.common.average_reward import differential_gae

__all__ = ["DracoRolloutBuffer", "DracoRolloutBufferSamples"]


class DracoRolloutBufferSamples(NamedTuple):
    """One minibatch of a :class:`DracoRolloutBuffer`."""

    observations: th.Tensor
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    next_observations: th.Tensor
    env_actions: th.Tensor
    payoffs: th.Tensor
    #: position in this minibatch of the row whose observation is this row's successor, -1 if none is
    next_in_batch: th.Tensor


class DracoRolloutBuffer(RolloutBuffer):
    """
    ``RolloutBuffer`` for DRACO2 (Box observations only).

    Extra per-step arrays, all ``(n_steps, n_envs, ...)``:

    * ``next_observations``: the true successor :math:`S_{t+1}`. At a game end this is
      ``info["terminal_observation"]``, not the reset observation.
    * ``env_actions``: the action sent to the env (the FSP-played one, clipped to the Box).
    * ``br_actions``: the RL best response :math:`\\zeta` clipped to the Box, whether it was played or not
      (the FSP supervised target).
    * ``payoffs``: the raw env reward :math:`u`. ``scaled_payoffs``: the same after the running payoff scale.
    * ``extrinsic``: ``info["extrinsic_reward"]`` where one arrived, NaN elsewhere.
    * ``episode_ends`` (terminated or truncated) and ``terminated`` (a true terminal state).
    * ``br_mask``: True where :math:`\\zeta` was played, False where the FSP behaviour strategy :math:`\\psi` was.

    A minibatch also tells, for each row, which of its rows holds the successor observation (``next_in_batch``),
    so that the features of ``S_{t+1}`` can be taken from those of ``S_t`` rather than computed again.

    ``actions`` holds the played action as the actor's log-probability sees it: the unclipped sample of
    :math:`\\zeta`, or the sample of :math:`\\psi`. ``rewards`` holds the reward the critic learns from (SHT:
    the scaled payoff; CUR/DRA: the intrinsic reward :math:`r_i`). The algorithm writes it after the rollout,
    before :meth:`compute_differential_returns`.

    :param buffer_size: steps per env
    :param observation_space: Box observation space
    :param action_space: Box action space
    :param device: torch device
    :param gae_lambda: trace parameter of the differential GAE
    :param gamma: unused. Kept for the ``RolloutBuffer`` signature: the average-reward critic has no discount.
    :param n_envs: number of envs
    """

    next_observations: np.ndarray
    env_actions: np.ndarray
    br_actions: np.ndarray
    payoffs: np.ndarray
    scaled_payoffs: np.ndarray
    extrinsic: np.ndarray
    episode_ends: np.ndarray
    terminated: np.ndarray
    br_mask: np.ndarray

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        gae_lambda: float = 1.0,
        gamma: float = 1.0,
        n_envs: int = 1,
    ) -> None:
        if not isinstance(observation_space, spaces.Box):
            raise ValueError(
                f"DracoRolloutBuffer supports spaces.Box observations only, got observation_space={observation_space!r}"
            )
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            gae_lambda=gae_lambda,
            gamma=gamma,
            n_envs=n_envs,
        )

    def reset(self) -> None:
        shape = (self.buffer_size, self.n_envs)
        self.next_observations = np.zeros((*shape, *self.obs_shape), dtype=self.observation_space.dtype)
        self.env_actions = np.zeros((*shape, self.action_dim), dtype=np.float32)
        self.br_actions = np.zeros((*shape, self.action_dim), dtype=np.float32)
        self.payoffs = np.zeros(shape, dtype=np.float32)
        self.scaled_payoffs = np.zeros(shape, dtype=np.float32)
        self.extrinsic = np.full(shape, np.nan, dtype=np.float32)
        self.episode_ends = np.zeros(shape, dtype=np.float32)
        self.terminated = np.zeros(shape, dtype=np.float32)
        self.br_mask = np.ones(shape, dtype=bool)
        super().reset()

    def add_transition(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        payoff: np.ndarray,
        episode_start: np.ndarray,
        value: th.Tensor,
        log_prob: th.Tensor,
        next_obs: np.ndarray,
        env_action: np.ndarray,
        br_action: np.ndarray,
        episode_end: np.ndarray,
        terminated: np.ndarray,
        extrinsic: np.ndarray,
        br_mask: np.ndarray,
    ) -> None:
        """
        Store one step of all envs.

        :param obs: :math:`S_t`, ``(n_envs, *obs_shape)``
        :param action: the played action for the actor loss, ``(n_envs, action_dim)``
        :param payoff: the env reward :math:`u_t`, ``(n_envs,)``
        :param episode_start: whether :math:`S_t` starts an episode, ``(n_envs,)``
        :param value: :math:`V(S_t)` at collection time
        :param log_prob: :math:`\\log \\pi` of the best-response sample at collection time
        :param next_obs: the true successor :math:`S_{t+1}`
        :param env_action: the action sent to the env (clipped)
        :param br_action: :math:`\\zeta` clipped to the Box
        :param episode_end: the step ended an episode (terminated or truncated)
        :param terminated: :math:`S_{t+1}` is a true terminal state
        :param extrinsic: extrinsic signal (NaN where none arrived)
        :param br_mask: True where the best response was played
        """
        pos = self.pos
        self.next_observations[pos] = np.asarray(next_obs).reshape((self.n_envs, *self.obs_shape))
        self.env_actions[pos] = np.asarray(env_action).reshape((self.n_envs, self.action_dim))
        self.br_actions[pos] = np.asarray(br_action).reshape((self.n_envs, self.action_dim))
        self.payoffs[pos] = payoff
        self.episode_ends[pos] = episode_end
        self.terminated[pos] = terminated
        self.extrinsic[pos] = extrinsic
        self.br_mask[pos] = br_mask
        # ``rewards`` gets the learning reward after the rollout; hold the payoff meanwhile.
        super().add(obs, action, payoff, episode_start, value, log_prob)

    def compute_differential_returns(self, next_values: np.ndarray, avg_reward: np.ndarray) -> None:
        """
        Differential GAE over the stored ``rewards``: :math:`\\delta = r - \\bar r + V(S') - V(S)`. The trace
        stops at episode ends. The bootstrap goes *through* truncations (``next_values`` are the values of the
        true successors) and stops at true terminal states.

        :param next_values: ``(n_steps, n_envs)`` :math:`V(S_{t+1})`
        :param avg_reward: ``(n_steps,)`` baseline :math:`\\bar r` of each step
        """
        self.advantages, self.returns = differential_gae(
            self.rewards,
            self.values,
            next_values,
            avg_reward,
            gae_lambda=self.gae_lambda,
            episode_ends=self.episode_ends,
            next_non_terminal=1.0 - self.terminated,
        )

    def successor_not_stored(self) -> np.ndarray:
        """``(n_steps, n_envs)`` bool: the steps whose successor ``S'`` is not the next stored observation of
        their env (game ends and the rollout's last step); it is then only in ``next_observations``."""
        outside = self.episode_ends.astype(bool)
        outside[-1] = True
        return outside

    def get(self, batch_size: int | None = None) -> Generator[DracoRolloutBufferSamples, None, None]:  # type: ignore[override]
        assert self.full, "the rollout buffer is not full"
        # The global numpy generator, as SB3's RolloutBuffer: seeded by ``set_random_seed``.
        indices = np.random.permutation(self.buffer_size * self.n_envs)  # noqa: NPY002
        if not self.generator_ready:
            for name in (
                "observations",
                "actions",
                "values",
                "log_probs",
                "advantages",
                "returns",
                "next_observations",
                "env_actions",
                "scaled_payoffs",
            ):
                self.__dict__[name] = self.swap_and_flatten(self.__dict__[name])
            # Flat (env-major) index of the row holding each row's successor observation; -1 where the
            # successor is only in next_observations.
            following = np.arange(self.buffer_size * self.n_envs) + 1
            self._successor = np.where(self.successor_not_stored().T.reshape(-1), -1, following)
            self.generator_ready = True
        if batch_size is None:
            batch_size = self.buffer_size * self.n_envs
        start = 0
        while start < self.buffer_size * self.n_envs:
            yield self._get_samples(indices[start : start + batch_size])
            start += batch_size

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> DracoRolloutBufferSamples:
        data = (
            self.observations[batch_inds],
            self.actions[batch_inds].astype(np.float32, copy=False),
            self.values[batch_inds].flatten(),
            self.log_probs[batch_inds].flatten(),
            self.advantages[batch_inds].flatten(),
            self.returns[batch_inds].flatten(),
            self.next_observations[batch_inds],
            self.env_actions[batch_inds],
            self.scaled_payoffs[batch_inds].flatten(),
            self._positions_in_batch(batch_inds),
        )
        return DracoRolloutBufferSamples(*tuple(map(self.to_torch, data)))

    def _positions_in_batch(self, batch_inds: np.ndarray) -> np.ndarray:
        position = np.full(self.buffer_size * self.n_envs, -1, dtype=np.int64)
        position[batch_inds] = np.arange(batch_inds.size)
        successor = self._successor[batch_inds]
        return np.where(successor >= 0, position[np.maximum(successor, 0)], -1)
