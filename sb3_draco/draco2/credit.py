"""Credit assignment of DRACO2's rollouts (DRA): the windows, the replay of past signal windows, and the
per-step credit multipliers."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch as th
from torch import nn

from sb3_draco.common.credit_assignment import AttentionCreditAssigner
from sb3_draco.common.nan_guard import check_finite
from sb3_draco.common.sequence_buffer import ActionEncoder
from sb3_draco.draco2.buffers import DracoRolloutBuffer

__all__ = ["CreditReplay", "RolloutCredit", "RolloutCreditResult", "credit_window_ends", "credit_windows"]

#: The last ``nu - 1`` steps of each env, carried from one rollout to the next (see ``RolloutCredit``).
CreditCarry = dict[str, np.ndarray]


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


class RolloutCreditResult(NamedTuple):
    """What :meth:`RolloutCredit.multipliers` returns."""

    multipliers: np.ndarray  # (n_steps, n_envs) n_valid * epsilon of every step
    carry: CreditCarry  # the rollout's last nu - 1 steps, for the next rollout
    loss: float  # the assigner's last training loss (NaN if no window ended with a signal)
    attention_entropy: float  # mean entropy of the windows' credit, in nats


class RolloutCredit:
    """
    Per-step credit multipliers ``n_valid * epsilon`` of a DRACO2 rollout.

    The rollout of each env is cut into windows of at most ``nu`` decisions that end at every game end, at the
    end of the rollout and every ``nu`` steps before it (:func:`credit_window_ends`). Each step gets the
    attention weight of its position in the window that contains it, times the number of valid steps, so the
    multipliers of a window average 1 (1 everywhere under uniform attention). A window also shows the assigner
    the earlier decisions of the same game (from the previous rollout too, the ``carry``), masked at game
    boundaries. First, the assigner trains on the windows that end with an extrinsic signal, plus replayed ones.

    It holds references to the model's parts and no state of its own: the carry goes in and out of
    :meth:`multipliers`, so that the algorithm pickles it with its other running statistics.

    :param assigner: the attention credit assigner
    :param optimizer: its optimiser
    :param replay: past signal windows
    :param extractor: the shared features extractor ``phi``, to featurise carried and replayed observations
    :param action_encoder: encodes env actions as the assigner's action inputs
    :param nu: window length
    """

    def __init__(
        self,
        assigner: AttentionCreditAssigner,
        optimizer: th.optim.Optimizer,
        replay: CreditReplay,
        extractor: nn.Module,
        action_encoder: ActionEncoder,
        nu: int,
    ) -> None:
        self.assigner = assigner
        self.optimizer = optimizer
        self.replay = replay
        self.extractor = extractor
        self.action_encoder = action_encoder
        self.nu = nu
        self.device = assigner.device

    def _tensor(self, array: np.ndarray) -> th.Tensor:
        return th.as_tensor(np.asarray(array), dtype=th.float32, device=self.device)

    def empty_carry(self, n_envs: int, obs_shape: tuple[int, ...], action_dim: int) -> CreditCarry:
        """The carry of envs that have no earlier steps."""
        k = self.nu - 1
        return {
            "obs": np.zeros((n_envs, k, *obs_shape), dtype=np.float32),
            "actions": np.zeros((n_envs, k, action_dim), dtype=np.float32),
            "payoffs": np.zeros((n_envs, k), dtype=np.float32),
            "valid": np.zeros((n_envs, k), dtype=bool),
            "ends": np.zeros((n_envs, k), dtype=np.float32),
        }

    def multipliers(
        self,
        buffer: DracoRolloutBuffer,
        scaled: np.ndarray,
        phi_rollout: th.Tensor,
        carry: CreditCarry | None,
        n_updates: int,
        batch_size: int,
        max_grad_norm: float,
    ) -> RolloutCreditResult:
        """
        :param buffer: the rollout
        :param scaled: ``(n_steps, n_envs)`` scaled payoffs
        :param phi_rollout: ``(n_steps, n_envs, D)`` features of the rollout's observations
        :param carry: the previous rollout's carry (None: the envs just started)
        :param n_updates: gradient steps of the assigner, if a window ended with a signal
        :param batch_size: windows per gradient step: the new signal windows plus replayed ones
        :param max_grad_norm: gradient clipping of the assigner
        """
        n_steps, n_envs, nu = buffer.buffer_size, buffer.n_envs, self.nu
        obs_shape = buffer.obs_shape
        if carry is None or carry["obs"].shape[0] != n_envs:
            carry = self.empty_carry(n_envs, obs_shape, buffer.action_dim)
        encoded = self.action_encoder.encode(buffer.env_actions.reshape(n_steps * n_envs, -1)).numpy()
        # Env-major timelines of length L = (nu - 1) + n_steps.
        obs_line = np.concatenate([carry["obs"], buffer.observations.swapaxes(0, 1)], axis=1)
        act_line = np.concatenate(
            [carry["actions"], encoded.reshape(n_steps, n_envs, -1).swapaxes(0, 1)], axis=1
        )
        pay_line = np.concatenate([carry["payoffs"], scaled.astype(np.float32).T], axis=1)
        valid_line = np.concatenate([carry["valid"], np.ones((n_envs, n_steps), dtype=bool)], axis=1)
        ends_line = np.concatenate([carry["ends"], buffer.episode_ends.T], axis=1)
        length = obs_line.shape[1]
        window, mask = credit_windows(valid_line, ends_line, n_steps, nu)
        is_end, owner = credit_window_ends(buffer.episode_ends, nu)
        end_t, end_e = np.nonzero(is_end)  # time-major order
        # Timeline positions of each selected window: (R, nu), and its env.
        positions = window[end_t]
        # The rollout's own steps come featurised; the carried steps of the previous rollout that some window
        # reaches are featurised again, with the current extractor (the others stay 0 and are never read).
        first = int(positions.min())
        phi_carry = phi_rollout.new_zeros((n_envs, nu - 1, phi_rollout.shape[-1]))
        if first < nu - 1:
            with th.no_grad():
                reached = self._tensor(carry["obs"][:, first:].reshape(-1, *obs_shape))
                phi_carry[:, first:] = self.extractor(reached).reshape(n_envs, nu - 1 - first, -1)
        phi = th.cat([phi_carry, phi_rollout.transpose(0, 1)], dim=1)
        env_t = th.as_tensor(end_e, device=self.device)[:, None]
        feats = phi[env_t, th.as_tensor(positions, device=self.device)]  # (R, nu, D)
        acts = self._tensor(act_line[end_e[:, None], positions])
        pays = self._tensor(pay_line[end_e[:, None], positions])
        masks = th.as_tensor(mask[end_e, end_t], device=self.device)

        extrinsic = buffer.extrinsic[end_t, end_e]
        signal = ~np.isnan(extrinsic)
        loss = math.nan
        if signal.any():
            rows = th.as_tensor(np.flatnonzero(signal), device=self.device)
            obs_windows = th.as_tensor(obs_line[end_e[signal][:, None], positions[signal]])
            loss = self._train(
                feats[rows],
                pays[rows],
                acts[rows],
                masks[rows],
                self._tensor(extrinsic[signal]),
                obs_windows,
                n_updates=n_updates,
                batch_size=batch_size,
                max_grad_norm=max_grad_norm,
            )
        self.assigner.eval()
        with th.no_grad():
            multipliers = self.assigner.credit_multipliers(feats, pays, acts, masks)
            epsilon = multipliers / masks.sum(dim=1, keepdim=True)
            entropy = float(AttentionCreditAssigner.attention_entropy(epsilon).mean())
        keep = nu - 1
        next_carry = {
            "obs": obs_line[:, length - keep :].copy(),
            "actions": act_line[:, length - keep :].copy(),
            "payoffs": pay_line[:, length - keep :].copy(),
            "valid": valid_line[:, length - keep :].copy(),
            "ends": ends_line[:, length - keep :].copy(),
        }
        # Map every step to (its window's row, its position in that window).
        row_of = np.full((n_steps, n_envs), -1, dtype=np.int64)
        row_of[end_t, end_e] = np.arange(end_t.size)
        steps = np.arange(n_steps)[:, None]
        rows_np = row_of[owner, np.arange(n_envs)[None, :]]
        pos = nu - 1 - (owner - steps)
        return RolloutCreditResult(multipliers.cpu().numpy()[rows_np, pos], next_carry, loss, entropy)

    def _train(
        self,
        feats: th.Tensor,
        pays: th.Tensor,
        acts: th.Tensor,
        masks: th.Tensor,
        extrinsic: th.Tensor,
        obs_windows: th.Tensor,
        n_updates: int,
        batch_size: int,
        max_grad_norm: float,
    ) -> float:
        """Train the assigner on new signal windows and replayed ones. :return: the last loss."""
        replay = self.replay
        self.assigner.update_statistics(pays.cpu(), extrinsic.cpu(), masks.cpu())
        n_replay = min(max(batch_size - feats.shape[0], 0), int(replay.size))
        if n_replay > 0:
            # Re-featurise the replayed windows once per rollout with the current shared extractor.
            idx = th.randint(0, int(replay.size), (n_replay,), device=self.device)
            r_obs = replay.observations[idx]
            with th.no_grad():
                r_feats = self.extractor(r_obs.reshape(-1, *r_obs.shape[2:])).reshape(n_replay, self.nu, -1)
            feats = th.cat([feats, r_feats])
            pays = th.cat([pays, replay.payoffs[idx]])
            acts = th.cat([acts, replay.actions[idx]])
            masks = th.cat([masks, replay.mask[idx]])
            extrinsic_all = th.cat([extrinsic, replay.extrinsic[idx]])
        else:
            extrinsic_all = extrinsic
        loss = self.assigner.train_on_signal(
            feats,
            pays,
            extrinsic_all,
            self.optimizer,
            n_updates=n_updates,
            actions=acts,
            mask=masks,
            update_stats=False,
            max_grad_norm=max_grad_norm,
        )
        n_new = extrinsic.shape[0]
        replay.add(obs_windows.to(self.device), acts[:n_new], pays[:n_new], masks[:n_new], extrinsic)
        check_finite(loss, "loss credit_loss (attention credit assigner)")
        return loss
