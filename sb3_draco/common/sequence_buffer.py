"""
Small pieces shared by the curiosity and credit-assignment parts: running statistics kept as torch buffers
(so ``state_dict`` / ``model.save`` carry them), action encoding, a transition ring buffer and a per-env
rolling window of the last ``nu`` steps.
"""

from __future__ import annotations

import math

import numpy as np
import torch as th
from gymnasium import spaces
from torch import nn


def check_finite_array(name: str, value: np.ndarray, source: str) -> None:
    """
    Raise a ``ValueError`` naming ``name`` and ``source`` if ``value`` holds NaN or inf.

    :param name: what the array is ("observations", "env reward", ...)
    :param value: the array to check
    :param source: who checks (class name), for the message
    """
    array = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))
        kind = "NaN" if np.isnan(array).any() else "inf"
        raise ValueError(
            f"{source}: {name} contain {kind} (first bad index {tuple(int(i) for i in bad[0])}, "
            f"value {array[tuple(bad[0])]}); NaN/inf is never clipped silently"
        )


def check_finite_tensor(name: str, value: th.Tensor, source: str) -> None:
    """
    Torch counterpart of :func:`check_finite_array`.

    :param name: what the tensor is
    :param value: the tensor to check
    :param source: who checks, for the message
    """
    if not bool(th.isfinite(value).all()):
        kind = "NaN" if bool(th.isnan(value).any()) else "inf"
        raise ValueError(f"{source}: {name} contain {kind}; NaN/inf is never clipped silently")


def check_unit_interval(name: str, value: float) -> float:
    """
    Validate a weight in [0, 1].

    :param name: argument name for the message
    :param value: the value given
    :return: the value as a float
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number in [0, 1], got {value!r}")
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], got {value}")
    return float(value)


def check_positive(name: str, value: float, allow_zero: bool = False) -> float:
    """
    Validate a (strictly) positive finite number.

    :param name: argument name for the message
    :param value: the value given
    :param allow_zero: accept 0
    :return: the value as a float
    """
    bound = ">= 0" if allow_zero else "> 0"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{name} must be {bound}, got {value}")
    return float(value)


def check_int(name: str, value: int, low: int) -> int:
    """
    Validate an integer ``>= low``.

    :param name: argument name for the message
    :param value: the value given
    :param low: smallest allowed value
    :return: the value
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int >= {low}, got {type(value).__name__} ({value!r})")
    if value < low:
        raise ValueError(f"{name} must be an int >= {low}, got {value}")
    return int(value)


class RunningMoments(nn.Module):
    """
    Cumulative running mean of ``x`` and of ``|x|`` over every value seen, stored as float64 buffers.

    Cumulative (not exponential) on purpose: a quantity that shrinks as learning proceeds (the forward loss)
    then shrinks relative to its historical mean, which is what makes the curiosity bonus fade.

    :param floor: below this, :meth:`abs_scale` and :meth:`mean_value` fall back to 1 (no data / all zeros)
    """

    count: th.Tensor
    mean: th.Tensor
    abs_mean: th.Tensor

    def __init__(self, floor: float = 1e-8) -> None:
        super().__init__()
        self.floor = floor
        self.register_buffer("count", th.zeros((), dtype=th.float64))
        self.register_buffer("mean", th.zeros((), dtype=th.float64))
        self.register_buffer("abs_mean", th.zeros((), dtype=th.float64))

    @th.no_grad()
    def update(self, values: th.Tensor) -> None:
        """
        Add a batch of values (any shape; flattened).

        :param values: the new values (must be finite)
        """
        flat = values.detach().reshape(-1).to(self.mean.device, th.float64)
        n = flat.numel()
        if n == 0:
            return
        total = self.count + n
        self.mean.copy_(self.mean + (flat.mean() - self.mean) * n / total)
        self.abs_mean.copy_(self.abs_mean + (flat.abs().mean() - self.abs_mean) * n / total)
        self.count.copy_(total)

    def abs_scale(self) -> float:
        """:return: the running mean of ``|x|``, or 1.0 when it is below ``floor``."""
        value = float(self.abs_mean)
        return value if value > self.floor else 1.0

    def mean_value(self) -> float:
        """:return: the running mean of ``x``, or 1.0 when it is below ``floor`` (meant for positive x)."""
        value = float(self.mean)
        return value if value > self.floor else 1.0


class ActionEncoder:
    """
    Maps env actions to a float vector: a bounded ``Box`` to [-1, 1] per component (so a squared error does
    not depend on the action units), an unbounded ``Box`` unchanged, ``Discrete`` to a one-hot vector.

    :param action_space: the env's action space
    """

    def __init__(self, action_space: spaces.Space) -> None:
        if isinstance(action_space, spaces.Box):
            self.dim = int(np.prod(action_space.shape))
            low = np.asarray(action_space.low, dtype=np.float64).reshape(-1)
            high = np.asarray(action_space.high, dtype=np.float64).reshape(-1)
            bounded = np.isfinite(low) & np.isfinite(high) & (high > low)
            self._center = np.where(bounded, (high + low) / 2.0, 0.0)
            self._half = np.where(bounded, (high - low) / 2.0, 1.0)
            self.discrete = False
        elif isinstance(action_space, spaces.Discrete):
            self.dim = int(action_space.n)
            self._start = int(action_space.start)
            self.discrete = True
        else:
            raise TypeError(f"action_space must be a gymnasium Box or Discrete space, got {action_space}")

    def encode(self, actions: np.ndarray | th.Tensor) -> th.Tensor:
        """
        :param actions: ``(B, *shape)`` Box actions or ``(B,)`` / ``(B, 1)`` Discrete actions
        :return: ``(B, dim)`` float32 tensor
        """
        tensor = th.as_tensor(actions)
        if self.discrete:
            index = tensor.reshape(-1).long() - self._start
            return nn.functional.one_hot(index, self.dim).float()
        flat = tensor.reshape(tensor.shape[0], -1).to(th.float64)
        center = th.as_tensor(self._center, device=flat.device)
        half = th.as_tensor(self._half, device=flat.device)
        return ((flat - center) / half).float()


class TransitionBuffer:
    """
    Ring buffer of recent ``(obs, action, next_obs, payoff)`` transitions (raw env actions).

    :param capacity: number of transitions kept
    :param obs_shape: observation shape
    :param action_shape: shape of one env action (``()`` for ``Discrete``)
    :param action_dtype: dtype of the stored actions
    """

    def __init__(
        self,
        capacity: int,
        obs_shape: tuple[int, ...],
        action_shape: tuple[int, ...],
        action_dtype: np.dtype | type = np.float32,
    ) -> None:
        self.capacity = capacity
        self.obs = np.zeros((capacity, *obs_shape), dtype=np.float32)
        self.next_obs = np.zeros((capacity, *obs_shape), dtype=np.float32)
        self.actions = np.zeros((capacity, *action_shape), dtype=action_dtype)
        self.payoffs = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0

    def add(self, obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray, payoffs: np.ndarray) -> None:
        """Append a batch of transitions (leading axis = batch)."""
        for i in range(len(payoffs)):
            self.obs[self.pos] = obs[i]
            self.next_obs[self.pos] = next_obs[i]
            self.actions[self.pos] = actions[i]
            self.payoffs[self.pos] = payoffs[i]
            self.pos = (self.pos + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def sample(
        self, batch_size: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:return: ``(obs, actions, next_obs, payoffs)`` of ``batch_size`` uniformly drawn transitions."""
        idx = rng.integers(0, self.size, size=batch_size)
        return self.obs[idx], self.actions[idx], self.next_obs[idx], self.payoffs[idx]


class RollingWindow:
    """
    Per-env window of the last ``nu`` steps: a flat feature vector and a payoff per step, newest last.
    Fewer than ``nu`` steps leave the oldest positions invalid (``mask`` False, values 0): left padding.

    :param n_envs: number of envs
    :param nu: window length
    :param feature_dim: width of the per-step vector
    """

    def __init__(self, n_envs: int, nu: int, feature_dim: int) -> None:
        self.nu = nu
        self.features = np.zeros((n_envs, nu, feature_dim), dtype=np.float32)
        self.payoffs = np.zeros((n_envs, nu), dtype=np.float32)
        self.n_valid = np.zeros(n_envs, dtype=np.int64)

    def push(self, features: np.ndarray, payoffs: np.ndarray) -> None:
        """Append one step for every env (``features (n_envs, D)``, ``payoffs (n_envs,)``)."""
        self.features[:, :-1] = self.features[:, 1:]
        self.payoffs[:, :-1] = self.payoffs[:, 1:]
        self.features[:, -1] = features
        self.payoffs[:, -1] = payoffs
        self.n_valid = np.minimum(self.n_valid + 1, self.nu)

    def clear(self, env_index: int | None = None) -> None:
        """Forget the window of one env (or of all envs)."""
        index = slice(None) if env_index is None else env_index
        self.features[index] = 0.0
        self.payoffs[index] = 0.0
        self.n_valid[index] = 0

    @property
    def mask(self) -> np.ndarray:
        """``(n_envs, nu)`` bool, True where a position holds a real step."""
        positions = np.arange(self.nu)[None, :]
        return positions >= (self.nu - self.n_valid)[:, None]
