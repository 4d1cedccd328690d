"""Synthetic gymnasium envs for the curiosity and credit-assignment tests."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class DelayedRewardEnv(gym.Env):
    """
    Episodes of ``nu`` steps. Only the action at step ``decisive_step`` (0-based) decides the end-of-episode
    signal ``info["extrinsic_reward"] = signal_scale * a_k``, delivered at the last step. The immediate
    payoffs (the env reward) are pure noise ``N(0, payoff_noise^2)``, uninformative about the signal.

    Observation after step ``t``: ``[a_t, one_hot(t + 1, nu + 1), noise_dim Gaussian noise]``: it reveals the
    action just taken (so the post-decision observation of step ``t`` carries ``a_t``) and the position.

    :param nu: episode length
    :param decisive_step: the step whose action decides the signal
    :param payoff_noise: standard deviation of the immediate payoffs
    :param signal_scale: scale of the end signal
    :param noise_dim: number of pure-noise observation components
    :param history: if > 0, observations are ``(history, dim)`` windows of the last flat observations (zeros
        before the episode start), the layout of the auction's history observations
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        nu: int = 8,
        decisive_step: int = 3,
        payoff_noise: float = 1.0,
        signal_scale: float = 1.0,
        noise_dim: int = 2,
        history: int = 0,
    ) -> None:
        super().__init__()
        if not 0 <= decisive_step < nu:
            raise ValueError(f"decisive_step must be in [0, {nu - 1}], got {decisive_step}")
        self.nu = nu
        self.decisive_step = decisive_step
        self.payoff_noise = payoff_noise
        self.signal_scale = signal_scale
        self.noise_dim = noise_dim
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.dim = 1 + (nu + 1) + noise_dim
        self.history = history
        shape = (history, self.dim) if history > 0 else (self.dim,)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)
        self._t = 0
        self._decisive_action = 0.0
        self._window = np.zeros((max(history, 1), self.dim), dtype=np.float32)

    def _obs(self, last_action: float) -> np.ndarray:
        obs = np.zeros(self.dim, dtype=np.float32)
        obs[0] = last_action
        obs[1 + self._t] = 1.0
        obs[2 + self.nu :] = self.np_random.normal(size=self.noise_dim)
        if self.history == 0:
            return obs
        self._window = np.concatenate([self._window[1:], obs[None]])
        return self._window.copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._t = 0
        self._decisive_action = 0.0
        self._window = np.zeros((max(self.history, 1), self.dim), dtype=np.float32)
        return self._obs(0.0), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        if self._t == self.decisive_step:
            self._decisive_action = a
        payoff = float(self.np_random.normal() * self.payoff_noise)
        self._t += 1
        terminated = self._t == self.nu
        info: dict[str, Any] = {}
        if terminated:
            info["extrinsic_reward"] = self.signal_scale * self._decisive_action
        return self._obs(a), payoff, terminated, False, info


class DeterministicDriftEnv(gym.Env):
    """
    Deterministic dynamics ``s' = tanh(A s + B a)`` on a 3-d state with fixed matrices, reward ``-|s'|^2``,
    episodes of ``horizon`` steps from a random start. ``region`` sets where starts are drawn.

    :param horizon: episode length
    :param region: ``(low, high)`` of the uniform start state
    """

    metadata: dict[str, Any] = {"render_modes": []}
    A = np.array([[0.9, -0.6, 0.2], [0.5, 0.8, -0.4], [-0.3, 0.4, 1.1]])
    B = np.array([[0.7, 0.0], [0.0, -0.8], [0.5, 0.5]])

    def __init__(self, horizon: int = 50, region: tuple[float, float] = (-1.0, 1.0)) -> None:
        super().__init__()
        self.horizon = horizon
        self.region = region
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._state = np.zeros(3)
        self._t = 0

    @classmethod
    def dynamics(cls, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Vectorised ``tanh(A s + B a)`` for ``states (N, 3)`` and ``actions (N, 2)``."""
        return np.tanh(states @ cls.A.T + np.clip(actions, -1.0, 1.0) @ cls.B.T)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._state = self.np_random.uniform(*self.region, size=3)
        self._t = 0
        return self._state.astype(np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._state = self.dynamics(self._state[None], np.asarray(action, dtype=np.float64)[None])[0]
        self._t += 1
        reward = -float(np.sum(self._state**2))
        return self._state.astype(np.float32), reward, False, self._t >= self.horizon, {}


def random_delayed_episodes(
    n_episodes: int, rng: np.random.Generator, nu: int = 8, decisive_step: int = 3, noise_dim: int = 2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Roll out random-action episodes of :class:`DelayedRewardEnv` and return the credit windows the
    ``CreditAssignmentReward`` wrapper would build: per step the post-decision observation followed by the
    action, the payoff, and the end signal.

    :return: ``features (n, nu, D)``, ``payoffs (n, nu)``, ``extrinsic (n,)``
    """
    env = DelayedRewardEnv(nu=nu, decisive_step=decisive_step, noise_dim=noise_dim)
    dim = env.observation_space.shape[0] + 1
    features = np.zeros((n_episodes, nu, dim), dtype=np.float32)
    payoffs = np.zeros((n_episodes, nu), dtype=np.float32)
    extrinsic = np.zeros(n_episodes, dtype=np.float32)
    env.reset(seed=int(rng.integers(2**31)))
    for e in range(n_episodes):
        env.reset()
        for t in range(nu):
            action = rng.uniform(-1.0, 1.0, size=1).astype(np.float32)
            obs, payoff, terminated, _, info = env.step(action)
            features[e, t, :-1] = obs
            features[e, t, -1] = action[0]
            payoffs[e, t] = payoff
            if terminated:
                extrinsic[e] = info["extrinsic_reward"]
    return features, payoffs, extrinsic
