"""Policies of DRACO2: full-covariance (Cholesky) Gaussian actor-critics.

``MlpPolicy`` is :class:`~sb3_draco.common.policies.CholeskyActorCriticPolicy` with SB3's flatten extractor.
``DracoPolicy`` is the same policy on the paper's CNN-highway history extractor
(:class:`~sb3_draco.common.torch_layers.HistoryCNNHighway`). It expects a ``(nu, F)`` history observation
(a 1-D ``(F,)`` observation is read as ``nu = 1``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_draco.common.policies import CholeskyActorCriticPolicy
from sb3_draco.common.torch_layers import HistoryCNNHighway

__all__ = ["DracoPolicy", "MlpPolicy"]

MlpPolicy = CholeskyActorCriticPolicy


class DracoPolicy(CholeskyActorCriticPolicy):
    """
    Cholesky-Gaussian actor-critic on the CNN-highway history extractor (the paper's actor and critic input).

    It takes every argument of :class:`~sb3_draco.common.policies.CholeskyActorCriticPolicy`. Only the default
    ``features_extractor_class`` differs (:class:`~sb3_draco.common.torch_layers.HistoryCNNHighway`). The
    extractor is shared by the actor, the critic and (in DRACO2's CUR/DRA variants) the curiosity and
    credit-assignment models, as in the paper: :math:`\\phi = \\text{feature}(S)` is the input of all of them.

    :param observation_space: Observation space, a ``(nu, F)`` or ``(F,)`` Box
    :param action_space: Action space, a Box
    :param lr_schedule: Learning rate schedule
    :param net_arch: Actor/critic MLP sizes on top of the extractor
    :param activation_fn: Activation function of the MLPs
    :param ortho_init: Orthogonal initialisation (SB3's)
    :param use_sde: Must be False
    :param log_std_init: Must be 0.0 (use ``log_diag_init``)
    :param full_std: Unused (gSDE only)
    :param use_expln: Unused (gSDE only)
    :param squash_output: Must be False
    :param features_extractor_class: Features extractor, ``HistoryCNNHighway`` by default
    :param features_extractor_kwargs: Its keyword arguments (e.g. ``HistoryCNNHighway.original_sizes(nu)``)
    :param share_features_extractor: Share the extractor between actor and critic (default True, as the paper)
    :param normalize_images: Unused for non-image observations
    :param optimizer_class: Optimizer class (Adam by default)
    :param optimizer_kwargs: Optimizer keyword arguments
    :param log_diag_init: Initial log std of every action dimension (one float) or of each (one per dimension)
    :param min_diag: Floor of the diagonal of ``L``
    """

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
        features_extractor_class: type[BaseFeaturesExtractor] = HistoryCNNHighway,
        features_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = True,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        log_diag_init: float | Sequence[float] = 0.0,
        min_diag: float = 1e-4,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            ortho_init=ortho_init,
            use_sde=use_sde,
            log_std_init=log_std_init,
            full_std=full_std,
            use_expln=use_expln,
            squash_output=squash_output,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            share_features_extractor=share_features_extractor,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            log_diag_init=log_diag_init,
            min_diag=min_diag,
        )
