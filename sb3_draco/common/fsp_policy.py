"""Fictitious self-play for stock SB3 on-policy algorithms: ``FSPActorCriticPolicy`` + ``FSPCallback``.

The policy plays the FSP mixture during rollouts (its ``forward`` returns the *played* action and the
log-probability the chosen correction needs), the callback feeds psi's memory, trains psi and applies the
correction to the rollout buffer before the algorithm's update. ``PPO(FSPActorCriticPolicy, env).learn(n,
callback=FSPCallback())``; ``make_fsp_policy(base)`` builds the same on top of another ``ActorCriticPolicy``
subclass, e.g. ``CholeskyActorCriticPolicy``.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import get_action_dim, get_flattened_obs_dim, preprocess_obs
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule

from sb3_draco.common.fsp_correction import FSP_CORRECTIONS, check_choice, correct_advantages
from sb3_draco.common.fsp_mixer import FSPMixer
from sb3_draco.common.nan_guard import check_finite

__all__ = ["FSP_PREDICT_MODES", "FSPActorCriticPolicy", "FSPCallback", "FSPStep", "make_fsp_policy"]

#: What ``predict`` plays: the mixture (as in training), the RL best response only, or psi only.
FSP_PREDICT_MODES = ("mixture", "best_response", "average")


class FSPStep(NamedTuple):
    """What the FSP policy did at its latest ``forward`` call (numpy, one row per env)."""

    obs: np.ndarray
    """flattened preprocessed observations ``(n_envs, obs_dim)``"""
    br_actions: np.ndarray
    """zeta sampled from the RL policy ``(n_envs, action_dim)``"""
    played: np.ndarray
    """the actions returned (and stored in the rollout buffer) ``(n_envs, action_dim)``"""
    is_best_response: np.ndarray
    """bool ``(n_envs,)``"""
    eta: np.ndarray
    """mixing probability of each row ``(n_envs,)``"""
    log_pi: np.ndarray
    """``log pi(played | s)`` under the RL policy at collection time ``(n_envs,)``"""
    log_prob: np.ndarray
    """the log-probability returned: ``log pi`` (mask) or ``log mu`` (importance) ``(n_envs,)``"""


class FSPActorCriticPolicy(ActorCriticPolicy):
    """
    Actor-critic policy that plays the fictitious-self-play mixture of its RL policy (zeta) and an average
    policy psi (:class:`~sb3_draco.common.fsp_mixer.FSPMixer`).

    ``forward`` (used by ``collect_rollouts``) samples zeta from the RL policy, plays it with probability
    ``eta_t`` and a sample of psi otherwise, and returns the played action with

    * ``fsp_correction="mask"`` (default): ``log pi(a|s)``; :class:`FSPCallback` zeroes the advantages of psi's
      steps, so only best-response steps move the actor (exact on-policy gradient for PPO and A2C);
    * ``fsp_correction="importance"``: ``log mu(a|s)`` with ``mu = eta pi + (1 - eta) psi``, so PPO's ratio is
      the (clipped) importance ratio ``pi_new / mu``; for A2C the callback multiplies the advantages by
      ``pi / mu``.

    psi is a submodule (``self.fsp_module.psi``), so it is saved in the policy's state dict; the memory,
    counters and psi's optimiser are saved as that submodule's extra state (``fsp_save_memory=False`` leaves
    the memory out). The mixer itself is ``self.fsp``. ``Box`` action spaces only; no gSDE.

    :param observation_space: Observation space (flattened for psi; not ``Dict``)
    :param action_space: Action space (``spaces.Box``)
    :param lr_schedule: Learning rate schedule of the actor-critic
    :param fsp_eta: eta schedule (``"harmonic"``, ``"inverse"``, a constant in ``[0, 1]`` or a callable)
    :param fsp_eta_c: constant of the harmonic schedule
    :param fsp_correction: ``"mask"`` or ``"importance"``
    :param fsp_sl_targets: pairs stored in psi's memory (``"best_response"``, ``"played"``, ``"both"``,
        ``"nfsp"``), see :class:`~sb3_draco.common.fsp_mixer.FSPMixer`
    :param fsp_memory_size: reservoir capacity
    :param fsp_psi_net_arch: hidden layers of psi
    :param fsp_psi_learning_rate: learning rate of psi (Adam)
    :param fsp_psi_log_std_init: initial log std of psi
    :param fsp_learn_psi_std: fit psi's std by maximum likelihood
    :param fsp_predict: what ``predict`` plays: ``"mixture"`` (default: the agent's actual behaviour, at the
        current eta, without advancing t; ``deterministic=True`` takes each component's mean but the choice
        stays random), ``"best_response"`` (the RL policy, as a stock policy) or ``"average"`` (psi)
    :param fsp_save_memory: save the reservoir with the model
    :param fsp_require_callback: ``evaluate_actions`` raises if a rollout was collected but no
        :class:`FSPCallback` processed it (the correction would be missing)
    :param fsp_seed: seed of the mixer (None: torch's global generator, seeded by SB3)
    :param kwargs: the base policy's arguments
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        fsp_eta: Any = "harmonic",
        fsp_eta_c: float = 256.0,
        fsp_correction: str = "mask",
        fsp_sl_targets: str = "best_response",
        fsp_memory_size: int = 20_000,
        fsp_psi_net_arch: Sequence[int] = (64, 64),
        fsp_psi_learning_rate: float = 1e-3,
        fsp_psi_log_std_init: float = 0.0,
        fsp_learn_psi_std: bool = True,
        fsp_predict: str = "mixture",
        fsp_save_memory: bool = True,
        fsp_require_callback: bool = True,
        fsp_seed: int | None = None,
        **kwargs: Any,
    ) -> None:
        if not isinstance(action_space, spaces.Box):
            raise ValueError(
                f"FSP policies need a spaces.Box action space, got action_space={action_space!r}"
            )
        if isinstance(observation_space, spaces.Dict):
            raise ValueError(
                "FSP policies do not support Dict observation spaces (psi takes a flat observation)"
            )
        if kwargs.get("use_sde", False):
            raise ValueError(
                "FSP policies do not support use_sde=True (psi's density is defined on raw actions)"
            )
        self.fsp_correction = check_choice(fsp_correction, FSP_CORRECTIONS, "fsp_correction")
        self.fsp_predict = check_choice(fsp_predict, FSP_PREDICT_MODES, "fsp_predict")
        self.fsp_require_callback = bool(fsp_require_callback)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)
        # Built after super().__init__() so that psi is not in the actor-critic's optimiser.
        self._fsp_kwargs = {
            "fsp_eta": fsp_eta,
            "fsp_eta_c": fsp_eta_c,
            "fsp_correction": fsp_correction,
            "fsp_sl_targets": fsp_sl_targets,
            "fsp_memory_size": fsp_memory_size,
            "fsp_psi_net_arch": tuple(fsp_psi_net_arch),
            "fsp_psi_learning_rate": fsp_psi_learning_rate,
            "fsp_psi_log_std_init": fsp_psi_log_std_init,
            "fsp_learn_psi_std": fsp_learn_psi_std,
            "fsp_predict": fsp_predict,
            "fsp_save_memory": fsp_save_memory,
            "fsp_require_callback": fsp_require_callback,
            "fsp_seed": fsp_seed,
        }
        self.fsp = FSPMixer(
            obs_shape=get_flattened_obs_dim(observation_space),
            action_dim=get_action_dim(action_space),
            eta=fsp_eta,
            eta_c=fsp_eta_c,
            sl_targets=fsp_sl_targets,
            memory_size=fsp_memory_size,
            psi_net_arch=fsp_psi_net_arch,
            psi_learning_rate=fsp_psi_learning_rate,
            psi_log_std_init=fsp_psi_log_std_init,
            learn_psi_std=fsp_learn_psi_std,
            save_memory=fsp_save_memory,
            seed=fsp_seed,
        )
        self.fsp_module = self.fsp.as_module()
        self.fsp_last_step: FSPStep | None = None
        self.fsp_rollout_pending = False

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self._fsp_kwargs)
        return data

    def _fsp_flat_obs(self, obs: PyTorchObs) -> th.Tensor:
        processed = preprocess_obs(obs, self.observation_space, normalize_images=self.normalize_images)
        assert isinstance(processed, th.Tensor)
        return processed.reshape(processed.shape[0], -1).float()

    def _fsp_distribution_and_values(self, obs: PyTorchObs) -> tuple[Distribution, th.Tensor]:
        """The RL policy's distribution and the critic's values in one pass (as ``ActorCriticPolicy.forward``)."""
        features = self.extract_features(obs)
        if self.share_features_extractor:
            latent_pi, latent_vf = self.mlp_extractor(features)
        else:
            pi_features, vf_features = features
            latent_pi = self.mlp_extractor.forward_actor(pi_features)
            latent_vf = self.mlp_extractor.forward_critic(vf_features)
        return self._get_action_dist_from_latent(latent_pi), self.value_net(latent_vf)

    def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        Act with the FSP mixture (this is what ``collect_rollouts`` calls).

        :param obs: Observation
        :param deterministic: zeta is the RL policy's mode and psi plays its mean (the choice stays random)
        :return: the played action, the value and the log-probability required by ``fsp_correction``
        """
        distribution, values = self._fsp_distribution_and_values(obs)
        zeta = distribution.get_actions(deterministic=deterministic)
        batch = zeta.shape[0]
        zeta = zeta.reshape(batch, -1)
        check_finite(zeta, "RL best response zeta (actor output)")
        obs_flat = self._fsp_flat_obs(obs)
        choice = self.fsp.choose_torch(obs_flat, zeta, deterministic=deterministic)
        played = choice.played.to(zeta.dtype)
        log_pi = distribution.log_prob(played)
        if self.fsp_correction == "importance":
            log_prob = self.fsp.mixture_log_prob(log_pi, obs_flat, played, choice.eta)
        else:
            log_prob = log_pi
        self.fsp_last_step = FSPStep(
            obs=obs_flat.detach().cpu().numpy(),
            br_actions=zeta.detach().cpu().numpy(),
            played=played.detach().cpu().numpy(),
            is_best_response=choice.is_best_response.cpu().numpy(),
            eta=choice.eta.cpu().numpy(),
            log_pi=log_pi.detach().cpu().numpy(),
            log_prob=log_prob.detach().cpu().numpy(),
        )
        self.fsp_rollout_pending = True
        return played.reshape((-1, *self.action_space.shape)), values, log_prob  # type: ignore[misc]

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """
        The action ``predict`` returns, according to ``fsp_predict`` (the mixture does not advance t).

        :param observation: Observation
        :param deterministic: use the modes/means of the components
        """
        if self.fsp_predict == "best_response":
            return super()._predict(observation, deterministic=deterministic)
        obs_flat = self._fsp_flat_obs(observation)
        if self.fsp_predict == "average":
            return self.fsp.psi.sample(obs_flat, generator=self.fsp.generator, deterministic=deterministic)
        zeta = self.get_distribution(observation).get_actions(deterministic=deterministic)
        zeta = zeta.reshape(zeta.shape[0], -1)
        t = self.fsp.num_steps + 1
        return self.fsp.choose_torch(obs_flat, zeta, t=t, deterministic=deterministic).played

    def evaluate_actions(
        self, obs: PyTorchObs, actions: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        if self.fsp_require_callback and self.fsp_rollout_pending:
            raise RuntimeError(
                "FSP policy: a rollout was collected with the FSP mixture but no FSPCallback processed it, so the "
                "update would treat psi's actions as the RL policy's; pass callback=FSPCallback() to learn() "
                "(or fsp_require_callback=False if you apply the correction yourself)"
            )
        return super().evaluate_actions(obs, actions)


_FSP_CLASSES: dict[type[ActorCriticPolicy], type[FSPActorCriticPolicy]] = {
    ActorCriticPolicy: FSPActorCriticPolicy
}
# Classes made on demand by the module's __getattr__, so that a saved model finds them in a fresh process.
_KNOWN_BASES = {"FSPCholeskyActorCriticPolicy": ("sb3_draco.common.policies", "CholeskyActorCriticPolicy")}


def make_fsp_policy(base_policy_class: type[ActorCriticPolicy]) -> type[FSPActorCriticPolicy]:
    """
    The FSP policy on top of another ``ActorCriticPolicy`` subclass (e.g. ``CholeskyActorCriticPolicy``).

    The class ``FSP<Base>(FSPActorCriticPolicy, Base)`` is built once per base. For
    ``CholeskyActorCriticPolicy`` it is also this module's attribute ``FSPCholeskyActorCriticPolicy`` (so SB3
    pickles it by reference); a class made on another base is pickled by value by SB3's cloudpickle, so a saved
    model loads in a fresh process either way.

    :param base_policy_class: a subclass of ``ActorCriticPolicy`` using its ``mlp_extractor`` /
        ``_get_action_dist_from_latent`` structure
    :return: the FSP policy class
    """
    if not (isinstance(base_policy_class, type) and issubclass(base_policy_class, ActorCriticPolicy)):
        raise TypeError(
            f"base_policy_class must be a subclass of ActorCriticPolicy, got {base_policy_class!r}"
        )
    if issubclass(base_policy_class, FSPActorCriticPolicy):
        return base_policy_class
    if base_policy_class not in _FSP_CLASSES:
        name = f"FSP{base_policy_class.__name__}"
        cls = type(
            name, (FSPActorCriticPolicy, base_policy_class), {"__module__": __name__, "__qualname__": name}
        )
        known = _KNOWN_BASES.get(name)
        if known is not None and (base_policy_class.__module__, base_policy_class.__qualname__) == known:
            setattr(sys.modules[__name__], name, cls)
        _FSP_CLASSES[base_policy_class] = cls
    return _FSP_CLASSES[base_policy_class]


def __getattr__(name: str) -> Any:
    if name in _KNOWN_BASES:
        module_name, class_name = _KNOWN_BASES[name]
        return make_fsp_policy(getattr(importlib.import_module(module_name), class_name))
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class FSPCallback(BaseCallback):
    """
    The callback half of FSP for stock ``PPO``/``A2C`` with an :class:`FSPActorCriticPolicy`.

    * every step: offers the policy's latest decisions (observations, played actions, zeta) to psi's memory;
    * every ``train_freq`` steps (None: at each rollout end): ``sl_gradient_steps`` supervised steps of psi;
    * at each rollout end (after GAE, before the algorithm's update): corrects the rollout buffer's advantages
      (:func:`~sb3_draco.common.fsp_mixer.correct_advantages`; nothing to do for PPO with importance weights,
      whose stored ``log mu`` already does it), and logs ``train/eta``, ``train/fsp_sl_loss``,
      ``train/fsp_br_fraction``, ``train/fsp_psi_std``, ``train/fsp_memory_size`` and ``train/fsp_t``.

    The algorithm's own advantage normalisation would break the correction, so while learning the callback
    sets ``model.normalize_advantage = False`` and normalises itself (over the rollout, best-response rows
    only for the mask); the user's setting is kept in ``model.fsp_normalize_advantage`` and restored at the
    end of training. ``t`` (the decision counter) lives in the policy's mixer and is saved with the model.

    :param sl_gradient_steps: supervised steps of psi per training call
    :param sl_batch_size: minibatch size of psi
    :param train_freq: train psi every ``train_freq`` env steps (None: once per rollout, at its end)
    :param rescale_masked_advantages: (mask) rescale best-response advantages by ``n / n_best_response``
    :param ratio_based: whether the algorithm uses the stored log-probabilities as PPO does (None: detect PPO
        (True) / A2C (False), error for other algorithms)
    :param verbose: verbosity
    """

    def __init__(
        self,
        sl_gradient_steps: int = 32,
        sl_batch_size: int = 128,
        train_freq: int | None = None,
        rescale_masked_advantages: bool = True,
        ratio_based: bool | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        for name, value in (("sl_gradient_steps", sl_gradient_steps), ("sl_batch_size", sl_batch_size)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        if train_freq is not None and (
            isinstance(train_freq, bool) or not isinstance(train_freq, int) or train_freq < 1
        ):
            raise ValueError(f"train_freq must be None or an int >= 1, got {train_freq!r}")
        self.sl_gradient_steps = sl_gradient_steps
        self.sl_batch_size = sl_batch_size
        self.train_freq = train_freq
        self.rescale_masked_advantages = rescale_masked_advantages
        self.ratio_based = ratio_based
        self._steps: list[FSPStep] = []
        self._sl_losses: list[float] = []

    @property
    def policy(self) -> FSPActorCriticPolicy:
        policy = self.model.policy
        assert isinstance(policy, FSPActorCriticPolicy)
        return policy

    def _init_callback(self) -> None:
        if not isinstance(self.model.policy, FSPActorCriticPolicy):
            raise TypeError(
                f"FSPCallback needs an FSPActorCriticPolicy (or make_fsp_policy(...)), got {type(self.model.policy).__name__}"
            )
        if self.ratio_based is None:
            if isinstance(self.model, PPO):
                self.ratio_based = True
            elif isinstance(self.model, A2C):
                self.ratio_based = False
            else:
                raise ValueError(
                    f"FSPCallback: cannot tell whether {type(self.model).__name__} uses PPO's probability ratio; "
                    "pass ratio_based=True (PPO-like) or False (A2C-like)"
                )

    def _needs_own_normalisation(self) -> bool:
        return self.policy.fsp_correction == "mask" or not self.ratio_based

    def _on_training_start(self) -> None:
        if not hasattr(self.model, "normalize_advantage"):
            return
        if not hasattr(self.model, "fsp_normalize_advantage"):
            self.model.fsp_normalize_advantage = bool(self.model.normalize_advantage)  # type: ignore[attr-defined]
        if self._needs_own_normalisation():
            self.model.normalize_advantage = False  # type: ignore[attr-defined]

    def _on_training_end(self) -> None:
        if hasattr(self.model, "fsp_normalize_advantage"):
            self.model.normalize_advantage = self.model.fsp_normalize_advantage  # type: ignore[attr-defined]

    def _on_rollout_start(self) -> None:
        self._steps = []

    def _train_psi(self) -> None:
        if len(self.policy.fsp.memory) > 0:
            self._sl_losses.append(self.policy.fsp.train(self.sl_gradient_steps, self.sl_batch_size))

    def _on_step(self) -> bool:
        step = self.policy.fsp_last_step
        if step is None:
            raise RuntimeError("FSPCallback: the policy has not acted yet (no FSP step recorded)")
        actions = np.asarray(self.locals["actions"]).reshape(step.played.shape)
        if not np.array_equal(actions, step.played):
            raise RuntimeError(
                "FSPCallback: the actions of this step are not the FSP policy's latest played actions; was the "
                "policy's forward() called by something else during the rollout?"
            )
        self.policy.fsp.observe(step.obs, step.played, step.is_best_response, br_actions=step.br_actions)
        self._steps.append(step)
        if self.train_freq is not None and self.n_calls % self.train_freq == 0:
            self._train_psi()
        return True

    def _on_rollout_end(self) -> None:
        buffer = self.model.rollout_buffer  # type: ignore[attr-defined]
        policy = self.policy
        if len(self._steps) != buffer.buffer_size:
            raise RuntimeError(
                f"FSPCallback: recorded {len(self._steps)} FSP steps but the rollout buffer holds "
                f"{buffer.buffer_size}; the callback must see every step of the rollout"
            )
        played = np.stack([s.played for s in self._steps])
        if not np.array_equal(played, buffer.actions.reshape(played.shape)):
            raise RuntimeError(
                "FSPCallback: the rollout buffer's actions differ from the FSP policy's played actions"
            )
        is_br = np.stack([s.is_best_response for s in self._steps])
        normalize = bool(getattr(self.model, "fsp_normalize_advantage", False))
        if policy.fsp_correction == "mask":
            buffer.advantages = correct_advantages(
                buffer.advantages, is_br, "mask", normalize=normalize, rescale=self.rescale_masked_advantages
            )
        elif not self.ratio_based:
            log_pi = np.stack([s.log_pi for s in self._steps])
            log_mu = np.stack([s.log_prob for s in self._steps])
            weights = np.exp(log_pi - log_mu)
            buffer.advantages = correct_advantages(
                buffer.advantages, is_br, "importance", normalize=normalize, log_pi=log_pi, log_mu=log_mu
            )
            self.logger.record("train/fsp_importance_weight_mean", float(weights.mean()))
            self.logger.record("train/fsp_importance_weight_max", float(weights.max()))
        policy.fsp_rollout_pending = False
        if self.train_freq is None:
            self._train_psi()
        self.logger.record("train/eta", policy.fsp.current_eta)
        self.logger.record("train/fsp_t", policy.fsp.num_steps)
        self.logger.record("train/fsp_br_fraction", float(is_br.mean()))
        self.logger.record("train/fsp_memory_size", len(policy.fsp.memory))
        self.logger.record("train/fsp_psi_std", float(policy.fsp.psi.clamped_log_std().exp().mean().item()))
        if self._sl_losses:
            self.logger.record("train/fsp_sl_loss", float(np.mean(self._sl_losses)))
            self._sl_losses = []
