"""
:class:`CreditAssignmentReward`: DRACO2's attention credit assignment as a ``VecEnvWrapper``, so that any stock
SB3 algorithm learns from credit-weighted payoffs (the model itself is
:class:`~sb3_draco.common.credit_assignment.AttentionCreditAssigner`). See ``docs/curiosity-and-credit.md``.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvObs, VecEnvStepReturn, VecEnvWrapper
from torch import nn

from sb3_draco.common.credit_assignment import (
    AttentionCreditAssigner,
    AttentionKind,
    SignalQuery,
    ValueSource,
)
from sb3_draco.common.persistent_wrapper import PersistentVecEnvWrapper
from sb3_draco.common.sequence_buffer import (
    ActionEncoder,
    RollingWindow,
    check_finite_array,
    check_int,
    check_positive,
)

__all__ = ["CreditAssignmentReward"]


class _SignalBuffer:
    """Ring buffer of past windows that ended with a signal (replayed alongside new signals)."""

    def __init__(self, capacity: int, nu: int, dim: int) -> None:
        self.capacity = capacity
        self.features = np.zeros((capacity, nu, dim), dtype=np.float32)
        self.payoffs = np.zeros((capacity, nu), dtype=np.float32)
        self.mask = np.zeros((capacity, nu), dtype=bool)
        self.extrinsic = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0

    def add(self, features: np.ndarray, payoffs: np.ndarray, mask: np.ndarray, extrinsic: np.ndarray) -> None:
        for i in range(len(extrinsic)):
            self.features[self.pos] = features[i]
            self.payoffs[self.pos] = payoffs[i]
            self.mask[self.pos] = mask[i]
            self.extrinsic[self.pos] = extrinsic[i]
            self.pos = (self.pos + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)


class CreditAssignmentReward(PersistentVecEnvWrapper):
    """
    Returns credit-weighted payoffs to any SB3 algorithm, with an :class:`AttentionCreditAssigner` trained on
    the extrinsic signals ``info[extrinsic_key]`` (default ``"extrinsic_reward"``).

    Per env it keeps a window of the last ``nu`` steps: the post-decision observation (flattened, or through
    ``features_extractor``) followed by the encoded action (``include_actions``), and the payoff ``u`` (the
    wrapped env's reward). When a signal arrives for an env (and ``training``), the assigner trains on that
    window (plus up to ``batch_size - 1`` earlier signal windows replayed from a buffer); between signals it only
    infers.

    **Reward rule** at step ``t`` (window ending at ``t``, ``n`` valid steps, ``epsilon`` its credit weights)::

        r_t = n * epsilon_t * u_t + extrinsic_weight * r_e   (the r_e term only at a signal step)

    where ``epsilon_t`` is the weight of the newest step, the one whose payoff is being returned. It is causal:
    rewards of earlier steps were already handed to the algorithm and a wrapper cannot rewrite them, so each
    payoff gets its credit once, from the window that ends at it. ``n * epsilon`` has mean 1 over the window,
    so uniform attention (a fresh assigner is exactly uniform) returns ``u`` unchanged. ``extrinsic_weight``
    defaults to 0: as in the paper's DRA agent the long-term signal acts only through ``epsilon``; set 1 to
    also hand the sparse signal to the learner at the step it arrives.

    VecNormalize-style API: ``training``, ``save``/``load``/``set_venv``, ``get_original_reward()``,
    ``info["env_reward"]`` (set if absent), ``info["credit_weight"] = n * epsilon_t``; the signal is left in
    ``info``. Put ``VecMonitor`` below this wrapper so ``rollout/ep_rew_mean`` stays the env return.

    :param venv: the vectorized environment (``Box`` observations, ``Box``/``Discrete`` actions)
    :param nu: window length (>= 1)
    :param training: train the assigner and update its statistics at signals
    :param hidden_dim: width of the assigner
    :param learning_rate: Adam learning rate (> 0)
    :param n_updates: gradient steps per signal
    :param batch_size: windows per gradient step (new signals + replayed ones)
    :param signal_buffer_size: past signal windows kept for replay (0: train on the new windows only)
    :param include_actions: append the encoded action to each step's features
    :param extrinsic_weight: weight of the raw signal added to the reward at the signal step (>= 0)
    :param reset_window_on_done: start a new window when an episode ends
    :param attention: ``"additive"`` or ``"dot"``
    :param values: ``"input"`` or ``"encoder"`` (see :class:`AttentionCreditAssigner`)
    :param extrinsic_loss_weight: weight of the ``r_e`` term in the assigner loss
    :param signal_query: ``"learned"`` or ``"decoder"`` (see :class:`AttentionCreditAssigner`)
    :param features_extractor: optional module mapping ``(B, *obs_shape)`` to ``(B, features_dim)``, trained
        jointly with the assigner
    :param max_grad_norm: gradient clipping (None: off)
    :param extrinsic_key: the info key carrying the signal
    :param seed: seed for initialisation and replay sampling (the global torch RNG is not touched)
    :param device: torch device
    """

    def __init__(
        self,
        venv: VecEnv,
        nu: int = 32,
        training: bool = True,
        hidden_dim: int = 64,
        learning_rate: float = 1e-3,
        n_updates: int = 4,
        batch_size: int = 32,
        signal_buffer_size: int = 1000,
        include_actions: bool = True,
        extrinsic_weight: float = 0.0,
        reset_window_on_done: bool = True,
        attention: AttentionKind = "additive",
        values: ValueSource = "input",
        extrinsic_loss_weight: float = 0.5,
        signal_query: SignalQuery = "learned",
        features_extractor: nn.Module | None = None,
        max_grad_norm: float | None = 1.0,
        extrinsic_key: str = "extrinsic_reward",
        seed: int | None = None,
        device: th.device | str = "auto",
    ) -> None:
        VecEnvWrapper.__init__(self, venv)
        if not isinstance(self.observation_space, spaces.Box):
            raise TypeError(
                f"CreditAssignmentReward needs a Box observation space, got {self.observation_space}"
            )
        self.nu = check_int("nu", nu, 1)
        self.learning_rate = check_positive("learning_rate", learning_rate)
        self.n_updates = check_int("n_updates", n_updates, 1)
        self.batch_size = check_int("batch_size", batch_size, 1)
        self.signal_buffer_size = check_int("signal_buffer_size", signal_buffer_size, 0)
        self.extrinsic_weight = check_positive("extrinsic_weight", extrinsic_weight, allow_zero=True)
        if max_grad_norm is not None:
            check_positive("max_grad_norm", max_grad_norm)
        self.max_grad_norm = max_grad_norm
        self.training = training
        self.include_actions = bool(include_actions)
        self.reset_window_on_done = bool(reset_window_on_done)
        self.extrinsic_key = extrinsic_key
        self.device = get_device(device)
        self.obs_shape = tuple(int(s) for s in self.observation_space.shape)
        self.obs_dim = int(np.prod(self.obs_shape))
        self.action_encoder = ActionEncoder(self.action_space)
        act_dim = self.action_encoder.dim if self.include_actions else 0
        self.entry_dim = self.obs_dim + act_dim
        with th.random.fork_rng(devices=[]):
            if seed is not None:
                th.manual_seed(seed)
            if features_extractor is not None:
                if not isinstance(features_extractor, nn.Module):
                    raise TypeError(
                        f"features_extractor must be an nn.Module, got {type(features_extractor)}"
                    )
                feat_dim = int(getattr(features_extractor, "features_dim", 0))
                if feat_dim < 1:
                    raise ValueError("features_extractor must expose a positive `features_dim` attribute")
            else:
                feat_dim = self.obs_dim
            self.features_extractor = features_extractor
            self.assigner = AttentionCreditAssigner(
                feat_dim + act_dim,
                nu=self.nu,
                hidden_dim=hidden_dim,
                attention=attention,
                values=values,
                extrinsic_loss_weight=extrinsic_loss_weight,
                signal_query=signal_query,
            )
        self.assigner.to(self.device)
        params = list(self.assigner.parameters())
        if self.features_extractor is not None:
            self.features_extractor.to(self.device)
            params += list(self.features_extractor.parameters())
        self.optimizer = th.optim.Adam(params, lr=self.learning_rate)
        self.signal_buffer = _SignalBuffer(max(self.signal_buffer_size, 1), self.nu, self.entry_dim)
        self.rng = np.random.default_rng(seed)
        self.n_signals = 0
        self.last_loss = math.nan
        self._reset_runtime()

    _runtime_keys = ("window", "_actions")

    def _modules(self) -> list[nn.Module]:
        modules: list[nn.Module] = [self.assigner]
        if self.features_extractor is not None:
            modules.append(self.features_extractor)
        return modules

    def _reset_runtime(self) -> None:
        self.window = RollingWindow(self.num_envs, self.nu, self.entry_dim)
        self._actions: np.ndarray | None = None
        self.old_reward = np.zeros(self.num_envs, dtype=np.float64)

    def featurize(self, entries: np.ndarray | th.Tensor) -> th.Tensor:
        """
        Turn stored window entries ``(B, nu, obs_dim + action part)`` into assigner features.

        :param entries: raw window entries
        :return: ``(B, nu, assigner.input_dim)``
        """
        tensor = th.as_tensor(entries, dtype=th.float32, device=self.device)
        if self.features_extractor is None:
            return tensor
        batch, length = tensor.shape[:2]
        obs = tensor[..., : self.obs_dim].reshape(batch * length, *self.obs_shape)
        feats = self.features_extractor(obs).reshape(batch, length, -1)
        return th.cat([feats, tensor[..., self.obs_dim :]], dim=-1)

    def _entries(self, next_obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        flat = np.asarray(next_obs, dtype=np.float32).reshape(self.num_envs, -1)
        if not self.include_actions:
            return flat
        encoded = self.action_encoder.encode(actions).numpy()
        return np.concatenate([flat, encoded], axis=1)

    # --- stepping -----------------------------------------------------------------------------------------
    def get_original_reward(self) -> np.ndarray:
        """:return: the wrapped env's rewards of the most recent step."""
        return self.old_reward.copy()

    def reset(self) -> VecEnvObs:
        """Reset all envs and start empty windows."""
        obs = self.venv.reset()
        if not isinstance(obs, np.ndarray):
            raise TypeError("CreditAssignmentReward supports array observations only (no Dict spaces)")
        check_finite_array("observations", obs, "CreditAssignmentReward")
        self.window.clear()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Record the actions (part of each window step), then pass them on."""
        check_finite_array("actions", np.asarray(actions, dtype=np.float64), "CreditAssignmentReward")
        self._actions = np.array(actions, copy=True)
        self.venv.step_async(actions)

    def _signals(self, infos: list[dict[str, Any]]) -> np.ndarray:
        signals = np.full(self.num_envs, np.nan)
        for i, info in enumerate(infos):
            value = info.get(self.extrinsic_key)
            if value is None:
                continue
            value = float(value)
            if math.isinf(value):
                raise ValueError(
                    f"CreditAssignmentReward: info[{self.extrinsic_key!r}] of env {i} is {value}"
                )
            signals[i] = value
        return signals

    def step_wait(self) -> VecEnvStepReturn:
        """Step the envs; train at signals (if ``training``); return credit-weighted payoffs."""
        obs, rewards, dones, infos = self.venv.step_wait()
        if self._actions is None:
            raise RuntimeError("CreditAssignmentReward.step_wait called before step_async()")
        if not isinstance(obs, np.ndarray):
            raise TypeError("CreditAssignmentReward supports array observations only (no Dict spaces)")
        raw = np.asarray(rewards, dtype=np.float64).reshape(self.num_envs)
        check_finite_array("env rewards", raw, "CreditAssignmentReward")
        check_finite_array("observations", obs, "CreditAssignmentReward")
        next_obs = np.array(obs, dtype=np.float32, copy=True)
        for done_env in np.flatnonzero(dones):
            terminal = infos[done_env].get("terminal_observation")
            if terminal is None:
                warnings.warn(f"env {done_env} is done but info has no 'terminal_observation'", stacklevel=2)
            else:
                next_obs[done_env] = np.asarray(terminal, dtype=np.float32)
        check_finite_array("terminal observations", next_obs, "CreditAssignmentReward")
        self.window.push(self._entries(next_obs, self._actions), raw)
        signals = self._signals(infos)
        has_signal = ~np.isnan(signals)
        if self.training and has_signal.any():
            self._train(np.flatnonzero(has_signal), signals)
        credit = self.current_credit()
        new_rewards = credit * raw + self.extrinsic_weight * np.where(has_signal, signals, 0.0)
        for i, info in enumerate(infos):
            info.setdefault("env_reward", float(raw[i]))
            info["credit_weight"] = float(credit[i])
        if self.reset_window_on_done:
            for done_env in np.flatnonzero(dones):
                self.window.clear(int(done_env))
        self.old_reward = raw
        return obs, new_rewards.astype(np.float32), dones, infos

    def current_credit(self) -> np.ndarray:
        """:return: ``n_valid * epsilon_newest`` for every env's current window, ``(n_envs,)``."""
        self.assigner.eval()
        with th.no_grad():
            feats = self.featurize(self.window.features)
            epsilon = self.assigner.weights(feats, self.window.payoffs, mask=self.window.mask)
        return epsilon[:, -1].cpu().numpy().astype(np.float64) * self.window.n_valid

    def _train(self, envs: np.ndarray, signals: np.ndarray) -> None:
        features = self.window.features[envs].copy()
        payoffs = self.window.payoffs[envs].copy()
        mask = self.window.mask[envs]
        extrinsic = signals[envs].astype(np.float32)
        self.assigner.update_statistics(payoffs, extrinsic, mask)
        n_replay = min(self.batch_size - len(envs), self.signal_buffer.size) if self.signal_buffer_size else 0
        if self.features_extractor is not None:
            self.features_extractor.train()
        for _ in range(self.n_updates):
            if n_replay > 0:
                idx = self.rng.integers(0, self.signal_buffer.size, size=n_replay)
                batch_f = np.concatenate([features, self.signal_buffer.features[idx]])
                batch_p = np.concatenate([payoffs, self.signal_buffer.payoffs[idx]])
                batch_m = np.concatenate([mask, self.signal_buffer.mask[idx]])
                batch_e = np.concatenate([extrinsic, self.signal_buffer.extrinsic[idx]])
            else:
                batch_f, batch_p, batch_m, batch_e = features, payoffs, mask, extrinsic
            self.last_loss = self.assigner.train_on_signal(
                self.featurize(batch_f),
                batch_p,
                batch_e,
                self.optimizer,
                n_updates=1,
                mask=batch_m,
                update_stats=False,
                max_grad_norm=self.max_grad_norm,
            )
        if self.signal_buffer_size:
            self.signal_buffer.add(features, payoffs, mask, extrinsic)
        self.n_signals += len(envs)
