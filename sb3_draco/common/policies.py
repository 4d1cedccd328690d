"""Actor-critic policy whose action distribution is the full-covariance (Cholesky) Gaussian."""

from collections.abc import Sequence
from functools import partial
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_draco.common.distributions import (
    CholeskyGaussianDistribution,
    validate_log_diag_init,
    validate_min_diag,
)


class CholeskyActorCriticPolicy(ActorCriticPolicy):
    """
    ``ActorCriticPolicy`` with a state-dependent full-covariance Gaussian over ``Box`` actions.

    A drop-in for stock ``PPO``/``A2C`` (``PPO(CholeskyActorCriticPolicy, env)``): the actor's latent code
    feeds two linear heads, ``action_net`` (the mean) and ``tril_net`` (the raw entries of the Cholesky factor
    ``L``, see :class:`~sb3_draco.common.distributions.CholeskyGaussianDistribution`), so the covariance, and
    thus the correlation between e.g. the backoff decision, the price and the duration, depends on the state.

    Bounded actions follow SB3's convention: sampled actions are unbounded, the algorithm clips what it sends
    to the env and computes log-probabilities on the unclipped stored action; ``predict`` clips to the ``Box``.
    gSDE (``use_sde``) and ``squash_output`` are not supported.

    PPO logs ``train/std`` only for policies with a ``log_std`` attribute; this one has none, so log
    :meth:`distribution_stats` instead.

    :param observation_space: Observation space
    :param action_space: Action space; must be a ``spaces.Box``
    :param lr_schedule: Learning rate schedule (could be constant)
    :param net_arch: The specification of the policy and value networks.
    :param activation_fn: Activation function
    :param ortho_init: Whether to use or not orthogonal initialization (the ``tril_net`` keeps its own
        initialisation so that the initial std is exactly ``exp(log_diag_init)``)
    :param use_sde: Must be False (gSDE is a diagonal-noise scheme)
    :param log_std_init: Must be 0.0 (kept for signature compatibility); use ``log_diag_init``
    :param full_std: Unused (gSDE only)
    :param use_expln: Unused (gSDE only)
    :param squash_output: Must be False
    :param features_extractor_class: Features extractor to use.
    :param features_extractor_kwargs: Keyword arguments to pass to the features extractor.
    :param share_features_extractor: If True, the features extractor is shared between the policy and value
        networks.
    :param normalize_images: Whether to normalize images or not, dividing by 255.0 (True by default)
    :param optimizer_class: The optimizer to use, ``th.optim.Adam`` by default
    :param optimizer_kwargs: Additional keyword arguments, excluding the learning rate, to pass to the optimizer
    :param log_diag_init: Initial log of the diagonal of ``L``: a float, the initial std of every action
        dimension is ``exp(log_diag_init)``; or a sequence of floats, one per action dimension (in the order of
        the action vector), the initial std of dimension ``i`` is ``exp(log_diag_init[i])``. The initial
        correlation is 0. Each value in ``(log(min_diag), 20]``; a sequence is stored as a tuple
    :param min_diag: Floor added to the diagonal of ``L`` (> 0)
    """

    action_dist: CholeskyGaussianDistribution  # type: ignore[assignment]

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.Tanh,
        ortho_init: bool = True,
        use_sde: bool = False,
        log_std_init: float = 0.0,
        full_std: bool = True,
        use_expln: bool = False,
        squash_output: bool = False,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = True,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        log_diag_init: float | Sequence[float] = 0.0,
        min_diag: float = 1e-4,
    ) -> None:
        if not isinstance(action_space, spaces.Box):
            raise ValueError(
                f"CholeskyActorCriticPolicy needs a spaces.Box action space (continuous actions), got "
                f"action_space={action_space!r}; use SB3's ActorCriticPolicy for discrete actions"
            )
        if use_sde:
            raise ValueError(
                "CholeskyActorCriticPolicy does not support use_sde=True (gSDE); got use_sde=True"
            )
        if squash_output:
            raise ValueError(
                "CholeskyActorCriticPolicy does not support squash_output=True: actions are clipped to the Box "
                "by the algorithm, as for SB3's diagonal Gaussian"
            )
        if log_std_init != 0.0:
            raise ValueError(
                f"log_std_init has no effect on CholeskyActorCriticPolicy (got {log_std_init!r}); "
                "set the initial log std with log_diag_init instead"
            )
        # Set before super().__init__(), which calls self._build().
        self.min_diag = validate_min_diag(min_diag)
        self.log_diag_init: float | tuple[float, ...] = validate_log_diag_init(
            log_diag_init, self.min_diag, get_action_dim(action_space)
        )
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            ortho_init=ortho_init,
            use_sde=False,
            log_std_init=log_std_init,
            full_std=full_std,
            use_expln=use_expln,
            squash_output=False,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            share_features_extractor=share_features_extractor,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update({"log_diag_init": self.log_diag_init, "min_diag": self.min_diag})
        return data

    def _build(self, lr_schedule: Schedule) -> None:
        """
        Create the networks and the optimizer (as ``ActorCriticPolicy._build``, with the Cholesky heads).

        :param lr_schedule: Learning rate schedule; ``lr_schedule(1)`` is the initial learning rate
        """
        # ActorCriticPolicy.__init__ made a diagonal Gaussian; replace it before building the heads.
        self.action_dist = CholeskyGaussianDistribution(
            get_action_dim(self.action_space), min_diag=self.min_diag
        )
        self._build_mlp_extractor()
        latent_dim_pi = self.mlp_extractor.latent_dim_pi
        self.action_net, self.tril_net = self.action_dist.proba_distribution_net(
            latent_dim=latent_dim_pi, log_diag_init=self.log_diag_init
        )
        self.value_net = nn.Linear(self.mlp_extractor.latent_dim_vf, 1)
        if self.ortho_init:
            # Same gains as SB3; tril_net is left out on purpose (zero weight, bias = the initial std).
            module_gains: dict[nn.Module, float] = {
                self.features_extractor: np.sqrt(2),
                self.mlp_extractor: np.sqrt(2),
                self.action_net: 0.01,
                self.value_net: 1,
            }
            if not self.share_features_extractor:
                # Keep SB3's initialisation order when the extractors are separate (see SB3 GH#1148).
                del module_gains[self.features_extractor]
                module_gains[self.pi_features_extractor] = np.sqrt(2)
                module_gains[self.vf_features_extractor] = np.sqrt(2)
            for module, gain in module_gains.items():
                module.apply(partial(self.init_weights, gain=gain))
        self.optimizer = self.optimizer_class(  # type: ignore[call-arg]
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> CholeskyGaussianDistribution:
        """
        Retrieve the action distribution given the actor's latent code.

        :param latent_pi: Latent code for the actor
        :return: Action distribution
        """
        return self.action_dist.proba_distribution(self.action_net(latent_pi), self.tril_net(latent_pi))

    def get_distribution(self, obs: PyTorchObs) -> CholeskyGaussianDistribution:
        """
        Get the current policy distribution given the observations.

        :param obs: Observation (tensor)
        :return: the action distribution
        """
        distribution = super().get_distribution(obs)
        assert isinstance(distribution, CholeskyGaussianDistribution)
        return distribution

    def distribution_stats(
        self, obs: np.ndarray | dict[str, np.ndarray] | th.Tensor
    ) -> dict[str, np.ndarray]:
        """
        Summary of the action distribution over a batch of observations, for logging (e.g. TensorBoard).

        Runs in evaluation mode without gradients and restores the previous mode.

        :param obs: a batch of observations (numpy, as for ``predict``, or an already preprocessed tensor)
        :return: ``"scale_tril_diag"``: mean diagonal of ``L`` per action dimension, shape ``(d,)``;
            ``"std"``: mean per-dimension std ``sqrt(diag(L L^T))``, shape ``(d,)``;
            ``"correlation"``: mean correlation matrix, shape ``(d, d)``
        """
        was_training = self.training
        self.set_training_mode(False)
        try:
            if isinstance(obs, th.Tensor):
                obs_tensor: PyTorchObs = obs.to(self.device)
            else:
                obs_tensor, _ = self.obs_to_tensor(obs)
            with th.no_grad():
                distribution = self.get_distribution(obs_tensor)
                diag = th.diagonal(distribution.scale_tril, dim1=-2, dim2=-1)
                stats = {
                    "scale_tril_diag": diag.reshape(-1, self.action_dist.action_dim).mean(dim=0),
                    "std": distribution.stddev.reshape(-1, self.action_dist.action_dim).mean(dim=0),
                    "correlation": distribution.correlation()
                    .reshape(-1, self.action_dist.action_dim, self.action_dist.action_dim)
                    .mean(dim=0),
                }
        finally:
            self.set_training_mode(was_training)
        return {key: value.cpu().numpy() for key, value in stats.items()}
