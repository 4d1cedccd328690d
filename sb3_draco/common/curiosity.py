"""
Curiosity model of DRACO2 (paper, "Curiosity Model"; ICM of Pathak et al., 2017, adapted):

* a feature model ``phi`` over the observation (a history window ``(nu, F)`` or a flat vector),
* a forward model predicting ``phi(S')`` **and the immediate payoff** ``u`` from ``(phi(S), a)``,
* an inverse model predicting ``a`` from ``(phi(S), phi(S'))``,

and the intrinsic reward ``r_i = xi * L_f + (1 - xi) * epsilon * u``.

Two ways to use it: :class:`CuriosityModule` (a torch module that the DRACO2 algorithm trains inside its own
loop) and :class:`CuriosityReward` (a ``VecEnvWrapper`` that trains the module online and replaces the env
reward by ``r_i``, for any stock SB3 algorithm). See ``docs/curiosity-and-credit.md``.
"""

from __future__ import annotations

import warnings
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvObs, VecEnvStepReturn, VecEnvWrapper
from torch import nn

from sb3_draco.common.persistent_wrapper import PersistentVecEnvWrapper
from sb3_draco.common.sequence_buffer import (
    ActionEncoder,
    RunningMoments,
    TransitionBuffer,
    check_finite_array,
    check_finite_tensor,
    check_int,
    check_positive,
    check_unit_interval,
)

__all__ = ["CuriosityLosses", "CuriosityModule", "CuriosityReward"]


class CuriosityLosses(NamedTuple):
    """
    Per-sample curiosity losses, each of shape ``(batch,)``.

    :param forward: ``L_f``: mean squared error on ``phi(S')`` (target detached) plus ``payoff``
    :param inverse: ``L_i``: mean squared error on the encoded action
    :param payoff: squared error of the payoff prediction in normalised units (zeros without a payoff head)
    :param expected: the error baseline's prediction of ``L_f`` from ``(phi(S), a)`` (``None`` without one)
    :param baseline: the baseline's squared error on the detached ``L_f`` (zeros without one)
    """

    forward: th.Tensor
    inverse: th.Tensor
    payoff: th.Tensor
    expected: th.Tensor | None = None
    baseline: th.Tensor | None = None


def _mlp(in_dim: int, hidden_dim: int, out_dim: int, n_hidden: int = 1) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = in_dim
    for _ in range(n_hidden):
        layers += [nn.Linear(width, hidden_dim), nn.ReLU()]
        width = hidden_dim
    layers.append(nn.Linear(width, out_dim))
    return nn.Sequential(*layers)


class CuriosityModule(nn.Module):
    """
    Feature, forward and inverse models of the DRACO2 curiosity model.

    The forward model outputs ``features_dim`` feature predictions plus (``predict_payoff``) one payoff
    prediction. The payoff target is ``u / s_u`` where ``s_u`` is the running mean of ``|u|``
    (``payoff_moments``), so that the payoff term of ``L_f`` is unit-free and comparable with the feature term.

    **Normalisation of the intrinsic reward** (``normalize_forward_loss=True``, the default): ``L_f`` is a small
    unit-free number while ``u`` is in money units, so ``xi`` would not mean "share of the reward" if they were
    added raw. The curiosity term is therefore ``L_f / m_f * s_u``, with ``m_f`` the cumulative running mean of
    ``L_f`` (``forward_loss_moments``) and ``s_u`` the running mean of ``|u|``: on average it is as large as a
    typical payoff, and it decays as the forward model gets better than its own history (more exploration early,
    as the paper intends). With ``normalize_forward_loss=False`` the paper's formula is applied literally.

    **Error baseline** (``error_baseline=True``, the default). ``L_f`` has an irreducible part where the next
    state is random given ``(S, a)``: an auction joined is won or lost, a back-off's outcome is known. Rewarding
    ``L_f`` itself pays for that risk forever, and the learner joins too often (docs/equilibrium.md, B9). A small
    head ``b(phi(S), a)`` is fitted to the detached ``L_f``, and the curiosity term uses ``L_f - b``: its mean is 0
    for every state and action once ``b`` has caught up, so no action is preferred for being unpredictable, while
    a transition the forward model has not learnt yet still earns a bonus (``L_f`` above what is usual there).
    ``b`` reads ``phi`` detached, so it does not shape the features.

    :param observation_space: a ``Box`` observation space (flat or ``(nu, F)``)
    :param action_space: a ``Box`` or ``Discrete`` action space
    :param features_extractor: the feature model ``phi``; any module mapping ``(B, *obs_shape)`` to
        ``(B, features_dim)`` (e.g. ``HistoryCNNHighway``; its ``features_dim`` attribute is used if present).
        Default: a one-hidden-layer MLP on the flattened observation.
    :param features_dim: width of ``phi`` when the default MLP is built (or when the given module has no
        ``features_dim`` attribute)
    :param hidden_dim: hidden width of the default feature MLP and of the forward and inverse models
    :param predict_payoff: add a payoff head to the forward model and its error to ``L_f``
    :param normalize_forward_loss: scale the curiosity term as described above
    :param forward_loss_weight: ``beta`` in the training loss ``(1 - beta) * L_i + beta * L_f`` (ICM uses 0.2;
        the paper's objective weighs both equally, hence 0.5)
    :param train_features: if False, ``phi`` gets no gradient (fixed random features, Burda et al. 2018)
    :param error_baseline: learn the ``L_f`` expected for ``(phi(S), a)`` and reward only the surprise above it
        (see "Error baseline" above); False: the paper's ``L_f`` itself
    """

    forward_loss_moments: RunningMoments
    payoff_moments: RunningMoments

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        features_extractor: nn.Module | None = None,
        features_dim: int = 64,
        hidden_dim: int = 128,
        predict_payoff: bool = True,
        normalize_forward_loss: bool = True,
        forward_loss_weight: float = 0.5,
        train_features: bool = True,
        error_baseline: bool = True,
    ) -> None:
        super().__init__()
        if not isinstance(observation_space, spaces.Box):
            raise TypeError(f"observation_space must be a gymnasium Box, got {observation_space}")
        check_int("features_dim", features_dim, 1)
        check_int("hidden_dim", hidden_dim, 1)
        self.observation_space = observation_space
        self.action_space = action_space
        self.action_encoder = ActionEncoder(action_space)
        self.action_dim = self.action_encoder.dim
        self.obs_shape = tuple(int(s) for s in observation_space.shape)
        obs_dim = int(np.prod(self.obs_shape))
        if features_extractor is None:
            self.feature_net: nn.Module = nn.Sequential(nn.Flatten(), _mlp(obs_dim, hidden_dim, features_dim))
            self.features_dim = features_dim
        else:
            if not isinstance(features_extractor, nn.Module):
                raise TypeError(
                    f"features_extractor must be a torch nn.Module, got {type(features_extractor)}"
                )
            self.feature_net = features_extractor
            self.features_dim = int(getattr(features_extractor, "features_dim", features_dim))
        self.predict_payoff = bool(predict_payoff)
        self.normalize_forward_loss = bool(normalize_forward_loss)
        self.forward_loss_weight = check_unit_interval("forward_loss_weight", forward_loss_weight)
        self.train_features = bool(train_features)
        self.forward_net = _mlp(
            self.features_dim + self.action_dim, hidden_dim, self.features_dim + int(self.predict_payoff), 2
        )
        self.inverse_net = _mlp(2 * self.features_dim, hidden_dim, self.action_dim, 1)
        self.error_baseline = bool(error_baseline)
        self.baseline_net = (
            _mlp(self.features_dim + self.action_dim, hidden_dim, 1, 1) if self.error_baseline else None
        )
        self.forward_loss_moments = RunningMoments()
        self.payoff_moments = RunningMoments()

    @property
    def device(self) -> th.device:
        """The device of the parameters."""
        return next(self.parameters()).device

    def _as_obs(self, obs: np.ndarray | th.Tensor, name: str) -> th.Tensor:
        tensor = th.as_tensor(obs, dtype=th.float32, device=self.device)
        if tuple(tensor.shape[1:]) != self.obs_shape:
            raise ValueError(f"{name} must have shape (batch, {self.obs_shape}), got {tuple(tensor.shape)}")
        check_finite_tensor(name, tensor, "CuriosityModule")
        return tensor

    def features(self, obs: np.ndarray | th.Tensor) -> th.Tensor:
        """
        :param obs: ``(B, *obs_shape)`` observations
        :return: ``phi(obs)``, ``(B, features_dim)``
        """
        tensor = self._as_obs(obs, "observations")
        if self.train_features:
            return self.feature_net(tensor)
        with th.no_grad():
            return self.feature_net(tensor)

    def encode_actions(self, actions: np.ndarray | th.Tensor) -> th.Tensor:
        """
        :param actions: env actions (``(B, *action_shape)`` Box, ``(B,)`` Discrete)
        :return: ``(B, action_dim)`` float tensor (Box scaled to [-1, 1], Discrete one-hot)
        """
        tensor = th.as_tensor(actions)
        check_finite_tensor("actions", tensor.float(), "CuriosityModule")
        return self.action_encoder.encode(tensor.cpu()).to(self.device)

    def losses(
        self,
        obs: np.ndarray | th.Tensor,
        actions: np.ndarray | th.Tensor,
        next_obs: np.ndarray | th.Tensor,
        payoffs: np.ndarray | th.Tensor,
    ) -> CuriosityLosses:
        """
        Per-sample forward and inverse losses.

        :param obs: ``(B, *obs_shape)`` observations ``S``
        :param actions: ``(B, ...)`` actions ``a`` taken in ``S``
        :param next_obs: ``(B, *obs_shape)`` true next observations ``S'`` (the terminal one at an episode end)
        :param payoffs: ``(B,)`` immediate payoffs ``u``
        :return: :class:`CuriosityLosses`
        """
        phi = self.features(obs)
        return self.losses_from_features(phi, self.features(next_obs).reshape(phi.shape), actions, payoffs)

    def losses_from_features(
        self,
        phi: th.Tensor,
        phi_next: th.Tensor,
        actions: np.ndarray | th.Tensor,
        payoffs: np.ndarray | th.Tensor,
    ) -> CuriosityLosses:
        """
        :meth:`losses` from features already computed by ``feature_net``, for a caller that shares them.

        :param phi: ``(B, features_dim)`` features of ``S``
        :param phi_next: ``(B, features_dim)`` features of ``S'``
        :param actions: ``(B, ...)`` actions ``a`` taken in ``S``
        :param payoffs: ``(B,)`` immediate payoffs ``u``
        :return: :class:`CuriosityLosses`
        """
        action = self.encode_actions(actions)
        payoff = th.as_tensor(payoffs, dtype=th.float32, device=self.device).reshape(-1)
        check_finite_tensor("payoffs", payoff, "CuriosityModule")
        if not (action.shape[0] == phi.shape[0] == payoff.shape[0]):
            raise ValueError(
                f"batch sizes differ: observations {phi.shape[0]}, actions {action.shape[0]}, "
                f"payoffs {payoff.shape[0]}"
            )
        prediction = self.forward_net(th.cat([phi, action], dim=1))
        state_error = (prediction[:, : self.features_dim] - phi_next.detach()).pow(2).mean(dim=1)
        if self.predict_payoff:
            target = payoff / self.payoff_moments.abs_scale()
            payoff_error = (prediction[:, self.features_dim] - target).pow(2)
        else:
            payoff_error = th.zeros_like(state_error)
        forward = state_error + payoff_error
        predicted_action = self.inverse_net(th.cat([phi, phi_next], dim=1))
        if self.action_encoder.discrete:
            predicted_action = th.softmax(predicted_action, dim=1)
        inverse = (predicted_action - action).pow(2).mean(dim=1)
        expected = baseline = None
        named = {"forward": forward, "inverse": inverse}
        if self.baseline_net is not None:
            expected = self.baseline_net(th.cat([phi.detach(), action], dim=1)).squeeze(-1)
            baseline = (expected - forward.detach()).pow(2)
            named["error baseline"] = baseline
        for name, value in named.items():
            if not bool(th.isfinite(value).all()):
                kind = "NaN" if bool(th.isnan(value).any()) else "inf"
                raise RuntimeError(
                    f"curiosity {name} loss is {kind} (check the learning rate and input scales)"
                )
        return CuriosityLosses(
            forward=forward, inverse=inverse, payoff=payoff_error, expected=expected, baseline=baseline
        )

    def total_loss(self, losses: CuriosityLosses) -> th.Tensor:
        """
        :param losses: per-sample losses
        :return: the scalar training loss ``(1 - beta) * mean(L_i) + beta * mean(L_f)``, plus the error
            baseline's squared error where there is one
        """
        beta = self.forward_loss_weight
        loss = (1.0 - beta) * losses.inverse.mean() + beta * losses.forward.mean()
        return loss if losses.baseline is None else loss + losses.baseline.mean()

    @th.no_grad()
    def update_statistics(self, forward_loss: th.Tensor, payoffs: np.ndarray | th.Tensor) -> None:
        """
        Add fresh values to the running statistics used by :meth:`intrinsic_reward` and the payoff target.

        :param forward_loss: ``(B,)`` per-sample ``L_f``
        :param payoffs: ``(B,)`` payoffs
        """
        payoff = th.as_tensor(payoffs, dtype=th.float64)
        check_finite_tensor("payoffs", payoff, "CuriosityModule")
        self.forward_loss_moments.update(forward_loss.detach())
        self.payoff_moments.update(payoff)

    def curiosity_term(self, forward_loss: th.Tensor, expected: th.Tensor | None = None) -> th.Tensor:
        """
        :param forward_loss: ``(B,)`` per-sample ``L_f``
        :param expected: ``(B,)`` the error baseline's ``b`` (:attr:`CuriosityLosses.expected`); None: no baseline
        :return: ``L_f - b`` (or ``L_f``) scaled as the intrinsic reward uses it (see the class docstring)
        """
        loss = forward_loss.detach()
        surprise = loss if expected is None else loss - expected.detach().reshape(loss.shape)
        if not self.normalize_forward_loss:
            return surprise
        if float(self.forward_loss_moments.count) > 0:
            reference = self.forward_loss_moments.mean_value()
        else:
            # No statistics yet (frozen module, first call): the batch itself is the reference.
            batch_mean = float(loss.mean())
            reference = batch_mean if batch_mean > 1e-8 else 1.0
        return surprise / reference * self.payoff_moments.abs_scale()

    def intrinsic_reward(
        self,
        forward_loss: th.Tensor,
        payoffs: np.ndarray | th.Tensor,
        xi: float,
        epsilon: np.ndarray | th.Tensor | float | None = None,
        expected: th.Tensor | None = None,
    ) -> th.Tensor:
        """
        ``r_i = xi * L_f + (1 - xi) * epsilon * u`` (``L_f``, less its baseline, scaled by :meth:`curiosity_term`).

        :param forward_loss: ``(B,)`` per-sample ``L_f`` (from :meth:`losses`)
        :param payoffs: ``(B,)`` immediate payoffs ``u``
        :param xi: weight of the curiosity term, in [0, 1]
        :param epsilon: per-sample credit multiplier (``(B,)`` or scalar); ``None`` means 1 (no credit
            assigner). With the attention assigner pass ``n_valid * eps`` so that uniform attention gives 1.
        :param expected: the error baseline's prediction (:attr:`CuriosityLosses.expected`), if any
        :return: ``(B,)`` intrinsic rewards (no gradient)
        """
        xi = check_unit_interval("xi", xi)
        curiosity = self.curiosity_term(forward_loss, expected)
        payoff = th.as_tensor(payoffs, dtype=curiosity.dtype, device=curiosity.device).reshape(-1)
        check_finite_tensor("payoffs", payoff, "CuriosityModule")
        if epsilon is None:
            weight: th.Tensor | float = 1.0
        else:
            weight = th.as_tensor(epsilon, dtype=curiosity.dtype, device=curiosity.device)
            check_finite_tensor("epsilon", weight, "CuriosityModule")
        return xi * curiosity + (1.0 - xi) * weight * payoff

    def train_step(
        self,
        obs: np.ndarray | th.Tensor,
        actions: np.ndarray | th.Tensor,
        next_obs: np.ndarray | th.Tensor,
        payoffs: np.ndarray | th.Tensor,
        optimizer: th.optim.Optimizer,
        max_grad_norm: float | None = None,
        update_stats: bool = True,
    ) -> dict[str, float]:
        """
        One gradient step on ``(1 - beta) * L_i + beta * L_f`` over a batch of transitions.

        :param obs: ``(B, *obs_shape)`` observations
        :param actions: actions taken
        :param next_obs: true next observations
        :param payoffs: immediate payoffs
        :param optimizer: optimiser over (at least) this module's parameters
        :param max_grad_norm: clip the gradient norm of this module's parameters (None: no clipping)
        :param update_stats: add the batch's payoffs and (pre-update) ``L_f`` to the running statistics
        :return: ``forward_loss``, ``inverse_loss``, ``payoff_loss`` (batch means before the step) and ``loss``
        """
        self.train()
        if update_stats:
            payoff = th.as_tensor(payoffs, dtype=th.float64)
            check_finite_tensor("payoffs", payoff, "CuriosityModule")
            self.payoff_moments.update(payoff)
        losses = self.losses(obs, actions, next_obs, payoffs)
        if update_stats:
            self.forward_loss_moments.update(losses.forward.detach())
        loss = self.total_loss(losses)
        optimizer.zero_grad()
        loss.backward()
        if max_grad_norm is not None:
            nn.utils.clip_grad_norm_(self.parameters(), max_grad_norm)
        optimizer.step()
        return {
            "forward_loss": float(losses.forward.detach().mean()),
            "inverse_loss": float(losses.inverse.detach().mean()),
            "payoff_loss": float(losses.payoff.detach().mean()),
            "loss": float(loss.detach()),
        }


class CuriosityReward(PersistentVecEnvWrapper):
    """
    Replaces the env reward by the DRACO2 intrinsic reward ``r_i = xi * L_f + (1 - xi) * u`` for any SB3
    algorithm (``u`` = the reward of the wrapped env, ``L_f`` scaled as in :class:`CuriosityModule`).

    Designed like ``VecNormalize``: models train and statistics update only while ``training`` is set; the
    reward of the wrapped env is kept (``get_original_reward()``, ``info["env_reward"]``, set only if absent so
    that the innermost wrapper's raw value survives stacking); ``info["extrinsic_reward"]`` is passed untouched;
    ``save``/``load``/``set_venv`` persist the module, optimiser, statistics and transition buffer.

    Order: put ``VecMonitor`` *below* this wrapper (``CuriosityReward(VecMonitor(venv))``) so that
    ``rollout/ep_rew_mean`` stays the env return. Stacking on a :class:`CreditAssignmentReward`
    (``CuriosityReward(CreditAssignmentReward(VecMonitor(venv)))``) makes ``u`` the credit-weighted payoff,
    which is the full ``r_i = xi * L_f + (1 - xi) * epsilon * u`` of the paper.

    The intrinsic reward of a step is computed with the model *before* it trains on that step, so a novel
    transition is rewarded for being novel.

    :param venv: the vectorized environment to wrap (``Box`` observations, ``Box``/``Discrete`` actions)
    :param xi: weight of the curiosity term, in [0, 1]
    :param training: train the models and update the statistics
    :param learning_rate: Adam learning rate (> 0)
    :param batch_size: transitions per gradient step
    :param train_freq: train every ``train_freq`` calls to ``step_wait``
    :param gradient_steps: gradient steps per training
    :param buffer_size: number of recent transitions kept for training
    :param learning_starts: transitions stored before the first training (default: ``batch_size``)
    :param features_extractor: feature model ``phi`` (see :class:`CuriosityModule`)
    :param features_dim: width of ``phi`` for the default MLP
    :param hidden_dim: hidden width of the models
    :param predict_payoff: forward model also predicts the payoff
    :param normalize_forward_loss: scale ``L_f`` to the payoff scale (see :class:`CuriosityModule`)
    :param forward_loss_weight: ``beta`` in ``(1 - beta) * L_i + beta * L_f``
    :param train_features: give ``phi`` gradients
    :param max_grad_norm: gradient clipping (None: off)
    :param curiosity_module: use this module instead of building one (the architecture arguments are ignored)
    :param seed: seed for the initialisation and the buffer sampling (the global torch RNG is not touched)
    :param device: torch device ("auto": cuda if available)
    """

    def __init__(
        self,
        venv: VecEnv,
        xi: float = 0.5,
        training: bool = True,
        learning_rate: float = 1e-3,
        batch_size: int = 64,
        train_freq: int = 1,
        gradient_steps: int = 1,
        buffer_size: int = 10_000,
        learning_starts: int | None = None,
        features_extractor: nn.Module | None = None,
        features_dim: int = 64,
        hidden_dim: int = 128,
        predict_payoff: bool = True,
        normalize_forward_loss: bool = True,
        forward_loss_weight: float = 0.5,
        train_features: bool = True,
        max_grad_norm: float | None = 10.0,
        curiosity_module: CuriosityModule | None = None,
        seed: int | None = None,
        device: th.device | str = "auto",
    ) -> None:
        VecEnvWrapper.__init__(self, venv)
        if not isinstance(self.observation_space, spaces.Box):
            raise TypeError(f"CuriosityReward needs a Box observation space, got {self.observation_space}")
        self.xi = check_unit_interval("xi", xi)
        self.learning_rate = check_positive("learning_rate", learning_rate)
        self.batch_size = check_int("batch_size", batch_size, 1)
        self.train_freq = check_int("train_freq", train_freq, 1)
        self.gradient_steps = check_int("gradient_steps", gradient_steps, 0)
        self.buffer_size = check_int("buffer_size", buffer_size, 1)
        self.learning_starts = check_int(
            "learning_starts", self.batch_size if learning_starts is None else learning_starts, 1
        )
        if max_grad_norm is not None:
            check_positive("max_grad_norm", max_grad_norm)
        self.max_grad_norm = max_grad_norm
        self.training = training
        self.seed_value = seed
        self.device = get_device(device)
        with th.random.fork_rng(devices=[]):
            if seed is not None:
                th.manual_seed(seed)
            if curiosity_module is None:
                curiosity_module = CuriosityModule(
                    self.observation_space,
                    self.action_space,
                    features_extractor=features_extractor,
                    features_dim=features_dim,
                    hidden_dim=hidden_dim,
                    predict_payoff=predict_payoff,
                    normalize_forward_loss=normalize_forward_loss,
                    forward_loss_weight=forward_loss_weight,
                    train_features=train_features,
                )
            elif not isinstance(curiosity_module, CuriosityModule):
                raise TypeError(f"curiosity_module must be a CuriosityModule, got {type(curiosity_module)}")
        self.curiosity = curiosity_module.to(self.device)
        self.optimizer = th.optim.Adam(self.curiosity.parameters(), lr=self.learning_rate)
        action_shape = tuple(int(d) for d in (self.action_space.shape or ()))
        action_dtype = np.float32 if isinstance(self.action_space, spaces.Box) else np.int64
        self.buffer = TransitionBuffer(self.buffer_size, self.curiosity.obs_shape, action_shape, action_dtype)
        self.rng = np.random.default_rng(seed)
        self.n_calls = 0
        self.n_updates = 0
        self.last_train_stats: dict[str, float] = {}
        self._reset_runtime()

    _runtime_keys = ("_last_obs", "_actions")

    def _modules(self) -> list[nn.Module]:
        return [self.curiosity]

    def _reset_runtime(self) -> None:
        self._last_obs: np.ndarray | None = None
        self._actions: np.ndarray | None = None
        self.old_reward = np.zeros(self.num_envs, dtype=np.float64)

    def get_original_reward(self) -> np.ndarray:
        """:return: the wrapped env's rewards of the most recent step."""
        return self.old_reward.copy()

    def reset(self) -> VecEnvObs:
        """Reset all envs; the returned observation becomes ``S`` of the next transition."""
        obs = self.venv.reset()
        if not isinstance(obs, np.ndarray):
            raise TypeError("CuriosityReward supports array observations only (no Dict spaces)")
        check_finite_array("observations", obs, "CuriosityReward")
        self._last_obs = np.array(obs, dtype=np.float32, copy=True)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Record the actions (needed by the forward and inverse models), then pass them on."""
        check_finite_array("actions", np.asarray(actions, dtype=np.float64), "CuriosityReward")
        self._actions = np.array(actions, copy=True)
        self.venv.step_async(actions)

    def _true_next_obs(self, obs: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
        next_obs = np.array(obs, dtype=np.float32, copy=True)
        for i in np.flatnonzero(dones):
            terminal = infos[i].get("terminal_observation")
            if terminal is None:
                warnings.warn(
                    f"env {i} is done but info has no 'terminal_observation'; using the reset observation as S'",
                    stacklevel=3,
                )
                continue
            next_obs[i] = np.asarray(terminal, dtype=np.float32)
        return next_obs

    def step_wait(self) -> VecEnvStepReturn:
        """Step the envs and return the intrinsic rewards (training the models if ``training``)."""
        obs, rewards, dones, infos = self.venv.step_wait()
        if self._last_obs is None or self._actions is None:
            raise RuntimeError("CuriosityReward.step_wait called before reset() / step_async()")
        if not isinstance(obs, np.ndarray):
            raise TypeError("CuriosityReward supports array observations only (no Dict spaces)")
        raw = np.asarray(rewards, dtype=np.float64).reshape(self.num_envs)
        check_finite_array("env rewards", raw, "CuriosityReward")
        check_finite_array("observations", obs, "CuriosityReward")
        next_obs = self._true_next_obs(obs, dones, infos)
        check_finite_array("terminal observations", next_obs, "CuriosityReward")
        self.curiosity.eval()
        with th.no_grad():
            losses = self.curiosity.losses(self._last_obs, self._actions, next_obs, raw)
            if self.training:
                self.curiosity.update_statistics(losses.forward, raw)
            intrinsic = (
                self.curiosity.intrinsic_reward(losses.forward, raw, self.xi, expected=losses.expected)
                .cpu()
                .numpy()
            )
        if self.training:
            actions = self._actions.reshape((self.num_envs, *self.buffer.actions.shape[1:]))
            self.buffer.add(self._last_obs, actions, next_obs, raw)
            self.n_calls += 1
            if self.n_calls % self.train_freq == 0 and self.buffer.size >= self.learning_starts:
                self._train()
        forward = losses.forward.cpu().numpy()
        for i, info in enumerate(infos):
            info.setdefault("env_reward", float(raw[i]))
            info["curiosity_forward_loss"] = float(forward[i])
        self.old_reward = raw
        self._last_obs = np.array(obs, dtype=np.float32, copy=True)
        return obs, intrinsic.astype(np.float32), dones, infos

    def _train(self) -> None:
        for _ in range(self.gradient_steps):
            obs, actions, next_obs, payoffs = self.buffer.sample(self.batch_size, self.rng)
            # Statistics were already updated from the fresh transitions in step_wait: do not count twice.
            self.last_train_stats = self.curiosity.train_step(
                obs, actions, next_obs, payoffs, self.optimizer, self.max_grad_norm, update_stats=False
            )
            self.n_updates += 1
