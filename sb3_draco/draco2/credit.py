"""Credit assignment windows of DRACO2's rollouts and the replay of past signal windows (DRA)."""

from __future__ import annotations

import numpy as np
import torch as th
from torch import nn

__all__ = ["CreditReplay", "credit_window_ends", "credit_windows"]


class CreditReplay(nn.Module):
    """
    Ring buffer of past windows that ended with an extrinsic signal: raw observations (re-featurised with the
    current shared extractor when replayed), encoded actions, scaled payoffs, validity mask and the signal.
    Kept as torch buffers so that ``model.save`` stores it through ``state_dict``.
    """

    observations: th.Tensor
    actions: th.Tensor
    payoffs: th.Tensor
    mask: th.Tensor
    extrinsic: th.Tensor
    pos: th.Tensor
    size: th.Tensor

    def __init__(self, capacity: int, nu: int, obs_shape: tuple[int, ...], action_dim: int) -> None:
        super().__init__()
        self.capacity = capacity
        self.register_buffer("observations", th.zeros((capacity, nu, *obs_shape)))
        self.register_buffer("actions", th.zeros((capacity, nu, action_dim)))
        self.register_buffer("payoffs", th.zeros((capacity, nu)))
        self.register_buffer("mask", th.zeros((capacity, nu), dtype=th.bool))
        self.register_buffer("extrinsic", th.zeros(capacity))
        self.register_buffer("pos", th.zeros((), dtype=th.long))
        self.register_buffer("size", th.zeros((), dtype=th.long))

    def add(
        self, obs: th.Tensor, actions: th.Tensor, payoffs: th.Tensor, mask: th.Tensor, extrinsic: th.Tensor
    ) -> None:
        n = obs.shape[0]
        if self.capacity == 0 or n == 0:
            return
        idx = (int(self.pos) + th.arange(n)) % self.capacity
        # With more new windows than slots the latest ones win, as sequential insertion would give.
        keep = slice(max(0, n - self.capacity), n)
        idx = idx[keep]
        self.observations[idx] = obs[keep].to(self.observations)
        self.actions[idx] = actions[keep].to(self.actions)
        self.payoffs[idx] = payoffs[keep].to(self.payoffs)
        self.mask[idx] = mask[keep].to(th.bool)
        self.extrinsic[idx] = extrinsic[keep].to(self.extrinsic)
        self.pos.fill_((int(self.pos) + n) % self.capacity)
        self.size.fill_(min(int(self.size) + n, self.capacity))


def credit_windows(
    valid: np.ndarray, episode_ends: np.ndarray, n_steps: int, nu: int
) -> tuple[np.ndarray, np.ndarray]:
    """
    Index and validity of the credit-assignment window of each step of a rollout.

    The timeline of each env is the last ``nu - 1`` steps of the previous rollout followed by the ``n_steps``
    of this one, so step ``t`` of the rollout is timeline position ``nu - 1 + t`` and its window covers the
    positions ``t ... t + nu - 1``. A position belongs to the window only if it holds a real step (``valid``)
    of the *same episode* as the newest step: windows never reach across a game boundary.

    :param valid: ``(n_envs, nu - 1 + n_steps)`` bool, the position holds a real step
    :param episode_ends: ``(n_envs, nu - 1 + n_steps)``, 1 where the step at that position ended an episode
    :param n_steps: steps of the rollout
    :param nu: window length
    :return: ``window`` ``(n_steps, nu)`` timeline positions and ``mask`` ``(n_envs, n_steps, nu)`` bool. The
        newest position of every window is always valid.
    """
    ends = np.asarray(episode_ends, dtype=np.float64)
    if ends.shape != valid.shape or ends.shape[1] != nu - 1 + n_steps:
        raise ValueError(
            f"valid and episode_ends must have shape (n_envs, nu - 1 + n_steps) = (*, {nu - 1 + n_steps}), "
            f"got {valid.shape} and {ends.shape}"
        )
    episode = np.cumsum(ends, axis=1) - ends  # number of episode ends strictly before each position
    window = np.arange(n_steps)[:, None] + np.arange(nu)[None, :]
    newest = window[:, -1]
    mask = valid[:, window] & (episode[:, window] == episode[:, newest][:, :, None])
    return window, mask


def credit_window_ends(episode_ends: np.ndarray, nu: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Where the credit-assignment windows of a rollout end, and which window gives credit to each step.

    Windows end at every episode end, at the last step of the rollout and every ``nu`` steps before it. Each
    step belongs to the first window that ends at or after it, which lies in the same episode and at most
    ``nu - 1`` steps later.

    :param episode_ends: ``(n_steps, n_envs)``, non-zero where the step ended an episode
    :param nu: window length (>= 1)
    :return: ``is_end`` ``(n_steps, n_envs)`` bool (a window ends at this step) and ``owner``
        ``(n_steps, n_envs)`` int (the step at which the window containing this step ends)
    """
    ends = np.asarray(episode_ends).astype(bool)
    n_steps, n_envs = ends.shape
    regular = ((n_steps - 1 - np.arange(n_steps)) % nu == 0)[:, None]
    is_end = ends | regular
    owner = np.empty((n_steps, n_envs), dtype=np.int64)
    following = np.full(n_envs, n_steps - 1, dtype=np.int64)
    for t in range(n_steps - 1, -1, -1):
        following = np.where(is_end[t], t, following)
        owner[t] = following
    return is_end, owner
