"""DRACO2: the paper's long-term learning bidder as a Stable-Baselines3 on-policy algorithm.

Tan, Khalili, Karl, "Learning to Bid Long-Term: Multi-Agent Reinforcement Learning with Long-Term and Sparse
Reward in Repeated Auction Games" (AAAI-22 RL4Games workshop, arXiv 2204.02268), section "Proposed Solution".
See ``docs/draco2.md`` for the design decisions and for where this implementation follows the paper, follows
the original code, or differs from both.
"""

from __future__ import annotations

import inspect
import io
import math
import pathlib
import warnings
from collections.abc import Callable, Iterable
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule, TensorDict
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from torch import nn
from torch.nn import functional as F

from sb3_draco.common.average_reward import AverageRewardEstimator
from sb3_draco.common.credit_assignment import AttentionCreditAssigner
from sb3_draco.common.curiosity import CuriosityModule
from sb3_draco.common.fsp import FSP_CORRECTIONS, FSPMixer, FSPModule, correct_advantages, make_eta_schedule
from sb3_draco.common.nan_guard import check_finite, check_finite_losses, check_vec_step
from sb3_draco.common.sequence_buffer import ActionEncoder
from sb3_draco.draco2.buffers import DracoRolloutBuffer, DracoRolloutBufferSamples
from sb3_draco.draco2.checks import (
    apply_preset,
    check_budget,
    check_net_arch,
    check_number,
    validate_hyperparameters,
)
from sb3_draco.draco2.credit import CreditReplay, RolloutCredit
from sb3_draco.draco2.losses import RunningScale, clipped_surrogate_loss
from sb3_draco.draco2.policies import DracoPolicy, MlpPolicy
from sb3_draco.draco2.saving import check_saved_model

__all__ = [
    "DRACO2",
    "VARIANTS",
    "RunningScale",
    "clipped_surrogate_loss",
]

SelfDRACO2 = TypeVar("SelfDRACO2", bound="DRACO2")

#: The paper's three learners.
VARIANTS = ("sht", "cur", "dra")
#: ``extrinsic_weight=None`` resolves to these (see docs/draco2.md, "Extrinsic signal").
DEFAULT_EXTRINSIC_WEIGHT = {"sht": 0.0, "cur": 1.0, "dra": 0.0}


class DRACO2(OnPolicyAlgorithm):
    """
    DRACO2: fictitious self-play + average-reward actor-critic + curiosity + attention credit assignment.

    Three learners of the paper, selected by ``variant``:

    * ``"sht"``: FSP over an average-reward actor-critic whose reward is the immediate payoff ``u``
      (paper Alg. 1 + 2);
    * ``"cur"``: SHT + curiosity. The reward is ``r_i = xi * L_f + (1 - xi) * u``, and ``L_i + L_f`` enter the
      objective with weight ``curiosity_coef``. The curiosity features ``phi`` are the policy's features
      extractor (shared by actor, critic and curiosity, as in the paper); Alg. 3;
    * ``"dra"``: CUR + attention credit assignment, ``r_i = xi * L_f + (1 - xi) * epsilon * u``. The assigner is
      trained only on windows that end with an ``info["extrinsic_reward"]`` signal (Alg. 4).

    At each decision the RL best response ``zeta`` (a sample of the full-covariance Gaussian policy) is played
    with probability ``eta_t``, the average policy ``psi`` otherwise (``fsp=True``). The actor update is
    corrected for psi's actions as in :mod:`sb3_draco.common.fsp` (``fsp_correction``, see ``docs/fsp.md``). The
    critic learns the differential value: ``delta = r - r_bar + V(S') - V(S)``, with ``r_bar`` an exponential
    moving average of the rewards (``avg_reward_rate``). Games are truncations, so values bootstrap through
    them from ``info["terminal_observation"]``. Training is A2C-like: ``n_epochs`` passes (default one) over
    the rollout in minibatches of ``batch_size`` (default: the whole rollout), with no ratio clipping unless
    ``clip_range`` is set (off by default; not the paper).
    Curiosity and credit-assignment inference run once per rollout, batched.

    :param policy: ``"DracoPolicy"`` (CNN-highway history extractor), ``"MlpPolicy"`` or a policy class
        (a ``CholeskyActorCriticPolicy`` or any ``ActorCriticPolicy`` over Box actions)
    :param env: the environment (Box observations and actions) or its registered id
    :param variant: ``"sht"``, ``"cur"`` or ``"dra"``
    :param preset: ``None`` (the defaults, chosen by measurement) or ``"paper"`` (the paper's FSP schedule and
        the original update size, see :data:`~sb3_draco.draco2.presets.PRESETS`); sets the arguments it names
        wherever they were left at their default
    :param learning_rate: actor-critic learning rate (>= 0), or a schedule of the remaining progress
    :param n_steps: steps per env per rollout (>= 1); the default 8 gives one update per 8 game steps
    :param batch_size: minibatch size (>= 1); ``None`` means the whole rollout (A2C-style, one step per epoch)
    :param n_epochs: passes over each rollout (>= 1)
    :param gae_lambda: trace parameter of the differential GAE in [0, 1]; the default 0 is the paper's one-step TD
        error (larger values propagate sparse rewards faster, with more variance)
    :param avg_reward_rate: EMA rate of the average reward ``r_bar`` in (0, 1] (the paper's lambda)
    :param ent_coef: entropy coefficient (>= 0)
    :param vf_coef: value loss coefficient (>= 0)
    :param max_grad_norm: gradient clipping norm (> 0), over the actor-critic and curiosity parameters
    :param clip_range: ``None`` (default, the paper's update): the actor loss is ``-A log pi``. A float in
        ``(0, 1]``: PPO's clipped surrogate ``-min(rho A, clip(rho, 1 - clip_range, 1 + clip_range) A)`` with
        ``rho = pi / pi_old`` and ``pi_old`` the policy at the start of :meth:`train`, so that ``n_epochs > 1``
        passes over a rollout stay within a trust region (a departure from the paper, see docs/draco2.md,
        "clip_range"). Its first gradient step on a rollout is the same as without clipping.
    :param normalize_advantage: normalise the advantages of each rollout (done before the FSP correction
        for the best-response rows only with ``fsp_correction="mask"``)
    :param xi: weight of the curiosity term in the intrinsic reward, in [0, 1] (CUR/DRA)
    :param extrinsic_weight: weight (>= 0) of the scaled extrinsic signal added to the reward at the step it
        arrives. ``None``: 0 for SHT and DRA, 1 for CUR (see docs/draco2.md)
    :param curiosity_coef: weight (>= 0) of ``L_i + L_f`` in the loss (CUR/DRA)
    :param curiosity_learning_rate: Adam learning rate (>= 0) of the forward and inverse models (the shared
        extractor is stepped by the actor-critic optimiser only)
    :param credit_learning_rate: Adam learning rate (>= 0) of the credit assigner (DRA)
    :param nu: credit-assignment window length in decisions (>= 1) (DRA)
    :param credit_n_updates: gradient steps of the assigner per rollout that brought signals (>= 1)
    :param credit_batch_size: windows per assigner step: the new signal windows plus replayed ones (>= 1)
    :param credit_buffer_size: past signal windows kept for replay (>= 0)
    :param fsp: play the FSP mixture of zeta and psi (False: plain actor-critic, zeta always)
    :param eta_schedule: ``"harmonic"`` (``eta_c / (eta_c + t)``), ``"inverse"`` (``1 / t``), a constant in
        [0, 1] or a callable ``t -> eta``; ``t`` counts game steps (one per env step, whatever ``n_envs``). The
        default 0.9 plays zeta in 9 of 10 decisions (NFSP's constant mixing; see docs/draco2.md)
    :param eta_c: the harmonic constant (> 0)
    :param fsp_buffer_size: capacity of psi's reservoir memory (>= 1)
    :param fsp_batch_size: minibatch size of psi's supervised steps (>= 1)
    :param fsp_gradient_steps: supervised steps of psi per rollout (>= 1)
    :param fsp_learning_rate: learning rate of psi (> 0)
    :param fsp_correction: ``"mask"`` (actor learns from zeta's rows only) or ``"importance"`` (all rows
        weighted by ``pi / mu``), see :func:`sb3_draco.common.fsp.correct_advantages`
    :param normalize_payoff: divide payoffs (and, separately, extrinsic signals) by their running RMS
    :param extrinsic_key: the info key of the extrinsic signal
    :param curiosity_kwargs: extra arguments of :class:`~sb3_draco.common.curiosity.CuriosityModule`
    :param credit_kwargs: extra arguments of :class:`~sb3_draco.common.credit_assignment.AttentionCreditAssigner`
    :param fsp_kwargs: extra arguments of :class:`~sb3_draco.common.fsp.FSPMixer`
    :param stats_window_size: window of the rollout logging (episodes)
    :param tensorboard_log: TensorBoard log folder (None: no logging)
    :param policy_kwargs: arguments of the policy
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: seed of the random generators
    :param device: torch device ("auto": cuda if available)
    :param _init_setup_model: build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {  # type: ignore[misc]
        "DracoPolicy": DracoPolicy,
        "MlpPolicy": MlpPolicy,
    }
    rollout_buffer: DracoRolloutBuffer
    policy: ActorCriticPolicy

    def __init__(
        self,
        policy: str | type[ActorCriticPolicy],
        env: GymEnv | str,
        variant: str = "dra",
        preset: str | None = None,
        learning_rate: float | Schedule = 3e-4,
        n_steps: int = 8,
        batch_size: int | None = None,
        n_epochs: int = 1,
        gae_lambda: float = 0.0,
        avg_reward_rate: float = 0.01,
        ent_coef: float = 0.0,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        clip_range: float | None = None,
        normalize_advantage: bool = False,
        xi: float = 0.2,
        extrinsic_weight: float | None = None,
        curiosity_coef: float = 1.0,
        curiosity_learning_rate: float = 1e-3,
        credit_learning_rate: float = 1e-3,
        nu: int = 16,
        credit_n_updates: int = 2,
        credit_batch_size: int = 32,
        credit_buffer_size: int = 256,
        fsp: bool = True,
        eta_schedule: str | float | Callable[[int], float] = 0.9,
        eta_c: float = 256.0,
        fsp_buffer_size: int = 20_000,
        fsp_batch_size: int = 128,
        fsp_gradient_steps: int = 4,
        fsp_learning_rate: float = 1e-3,
        fsp_correction: str = "mask",
        normalize_payoff: bool = True,
        extrinsic_key: str = "extrinsic_reward",
        curiosity_kwargs: dict[str, Any] | None = None,
        credit_kwargs: dict[str, Any] | None = None,
        fsp_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        # Validate everything before the env is touched, so that a bad argument never costs an env build.
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        if preset is not None:
            given = {
                "n_steps": n_steps,
                "eta_schedule": eta_schedule,
                "eta_c": eta_c,
                "curiosity_kwargs": curiosity_kwargs,
            }
            defaults = {k: v.default for k, v in inspect.signature(DRACO2.__init__).parameters.items()}
            chosen = apply_preset(preset, given, defaults)
            n_steps, eta_schedule, eta_c = chosen["n_steps"], chosen["eta_schedule"], chosen["eta_c"]
            curiosity_kwargs = chosen["curiosity_kwargs"]
        self.preset = preset
        if not callable(learning_rate):
            check_number("learning_rate", learning_rate, low=0.0)
        validate_hyperparameters(
            n_steps=n_steps,
            batch_size=batch_size,
            n_epochs=n_epochs,
            gae_lambda=gae_lambda,
            avg_reward_rate=avg_reward_rate,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            clip_range=clip_range,
            xi=xi,
            extrinsic_weight=extrinsic_weight,
            curiosity_coef=curiosity_coef,
            curiosity_learning_rate=curiosity_learning_rate,
            credit_learning_rate=credit_learning_rate,
            nu=nu,
            credit_n_updates=credit_n_updates,
            credit_batch_size=credit_batch_size,
            credit_buffer_size=credit_buffer_size,
            eta_c=eta_c,
            fsp_buffer_size=fsp_buffer_size,
            fsp_batch_size=fsp_batch_size,
            fsp_gradient_steps=fsp_gradient_steps,
            fsp_learning_rate=fsp_learning_rate,
        )
        if fsp_correction not in FSP_CORRECTIONS:
            raise ValueError(f"fsp_correction must be one of {FSP_CORRECTIONS}, got {fsp_correction!r}")
        # Fails here, with the schedule module's ValueError (eta outside [0, 1], unknown name, c <= 0).
        make_eta_schedule(eta_schedule, c=eta_c)

        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            gamma=1.0,  # average-reward criterion: no discount
            gae_lambda=gae_lambda,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=False,
            sde_sample_freq=-1,
            rollout_buffer_class=DracoRolloutBuffer,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            device=device,
            seed=seed,
            _init_setup_model=False,
            supported_action_spaces=None,
        )
        # Without an env (``load(path)`` with no env) the spaces come later, from the saved data.
        if self.env is not None and not isinstance(self.action_space, spaces.Box):
            raise ValueError(
                f"DRACO2 supports only spaces.Box action spaces (continuous actions, full-covariance Gaussian), "
                f"got action_space={self.action_space!r}"
            )
        if self.env is not None and not isinstance(self.observation_space, spaces.Box):
            raise ValueError(
                f"DRACO2 supports only spaces.Box observation spaces (flat or a (nu, F) history), "
                f"got observation_space={self.observation_space!r}"
            )
        if self.env is not None and batch_size is not None and batch_size > n_steps * self.n_envs:
            raise ValueError(
                f"batch_size must be at most the rollout size n_steps * n_envs = {n_steps} * {self.n_envs} = "
                f"{n_steps * self.n_envs}, got {batch_size}"
            )
        check_net_arch(self.policy_kwargs.get("net_arch"))
        if self.policy_kwargs.get("optimizer_class", th.optim.Adam) is th.optim.Adam:
            # SB3's Adam (eps 1e-5) as one fused kernel: stepping tensor by tensor is a large share of an update
            # of these small networks on the CPU.
            self.policy_kwargs = {"optimizer_kwargs": {"eps": 1e-5, "fused": True}, **self.policy_kwargs}
        self.variant = variant
        self.batch_size = batch_size
        self.n_epochs = n_epochs
        self.avg_reward_rate = float(avg_reward_rate)
        self.clip_range = None if clip_range is None else float(clip_range)
        self.normalize_advantage = normalize_advantage
        self.xi = float(xi)
        self.extrinsic_weight = float(
            DEFAULT_EXTRINSIC_WEIGHT[variant] if extrinsic_weight is None else extrinsic_weight
        )
        self.curiosity_coef = float(curiosity_coef)
        self.curiosity_learning_rate = float(curiosity_learning_rate)
        self.credit_learning_rate = float(credit_learning_rate)
        self.nu = nu
        self.credit_n_updates = credit_n_updates
        self.credit_batch_size = credit_batch_size
        self.credit_buffer_size = credit_buffer_size
        self.fsp = fsp
        self.eta_schedule = eta_schedule
        self.eta_c = float(eta_c)
        self.fsp_buffer_size = fsp_buffer_size
        self.fsp_batch_size = fsp_batch_size
        self.fsp_gradient_steps = fsp_gradient_steps
        self.fsp_learning_rate = float(fsp_learning_rate)
        self.fsp_correction = fsp_correction
        self.normalize_payoff = normalize_payoff
        self.extrinsic_key = extrinsic_key
        self.curiosity_kwargs = dict(curiosity_kwargs or {})
        self.credit_kwargs = dict(credit_kwargs or {})
        self.fsp_kwargs = dict(fsp_kwargs or {})
        # Running statistics are plain attributes: they are pickled with the model (and ``load`` restores them
        # before ``_setup_model`` runs, which must therefore not recreate them).
        self.avg_reward = AverageRewardEstimator(self.avg_reward_rate)
        self.payoff_scale = RunningScale()
        self.extrinsic_scale = RunningScale()
        self._credit_carry: dict[str, np.ndarray] | None = None
        self._rollout_stats: dict[str, float] = {}
        # Signals are sparse: keep the last credit loss so that every dump shows one once training started.
        self._last_credit_loss = math.nan

        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------------------------------------------
    # Model
    # ------------------------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        super()._setup_model()  # lr schedule, seeding, DracoRolloutBuffer, policy
        if not isinstance(self.policy, ActorCriticPolicy):
            raise ValueError(f"DRACO2 needs an ActorCriticPolicy, got {type(self.policy).__name__}")
        self._init_action_mean()
        obs_shape = tuple(int(s) for s in self.observation_space.shape)  # type: ignore[union-attr]
        action_dim = int(np.prod(self.action_space.shape))  # type: ignore[arg-type]
        self.action_encoder = ActionEncoder(self.action_space)
        policy_params = {id(p) for p in self.policy.parameters()}
        # phi, the features the paper feeds to actor, critic, curiosity and credit assignment.
        self.phi = self.policy.pi_features_extractor
        features_dim = int(self.phi.features_dim)

        self.curiosity: CuriosityModule | None = None
        self.curiosity_optimizer: th.optim.Optimizer | None = None
        if self.variant in ("cur", "dra"):
            curiosity_kwargs = {"hidden_dim": 128, **self.curiosity_kwargs}
            self.curiosity = CuriosityModule(
                self.observation_space,
                self.action_space,
                features_extractor=self.phi,
                features_dim=features_dim,
                **curiosity_kwargs,
            ).to(self.device)
            # The shared extractor is stepped once, by the policy optimiser, with the joint gradient.
            head_params = [p for p in self.curiosity.parameters() if id(p) not in policy_params]
            self.curiosity_optimizer = th.optim.Adam(
                head_params, lr=self.curiosity_learning_rate, eps=1e-5, fused=True
            )

        self.credit_assigner: AttentionCreditAssigner | None = None
        self.credit_optimizer: th.optim.Optimizer | None = None
        self.credit_replay: CreditReplay | None = None
        self.rollout_credit: RolloutCredit | None = None
        if self.variant == "dra":
            credit_kwargs = {"hidden_dim": 64, **self.credit_kwargs}
            self.credit_assigner = AttentionCreditAssigner(
                features_dim, nu=self.nu, action_dim=action_dim, **credit_kwargs
            ).to(self.device)
            self.credit_optimizer = th.optim.Adam(
                self.credit_assigner.parameters(), lr=self.credit_learning_rate, fused=True
            )
            self.credit_replay = CreditReplay(self.credit_buffer_size, self.nu, obs_shape, action_dim).to(
                self.device
            )
            self.rollout_credit = RolloutCredit(
                self.credit_assigner,
                self.credit_optimizer,
                self.credit_replay,
                self.phi,
                self.action_encoder,
                self.nu,
            )

        self.fsp_mixer: FSPMixer | None = None
        self.fsp_module: FSPModule | None = None
        if self.fsp:
            fsp_kwargs = dict(self.fsp_kwargs)
            # psi starts with the actor's initial spread, so early psi samples do not explode out of the Box.
            if "psi_log_std_init" not in fsp_kwargs:
                init = np.clip(
                    np.asarray(getattr(self.policy, "log_diag_init", 0.0), dtype=np.float64), -5, 2
                )
                fsp_kwargs["psi_log_std_init"] = float(init) if init.ndim == 0 else tuple(init.tolist())
            if "psi_mean_init" not in fsp_kwargs:
                # psi starts where the actor's mean starts (_init_action_mean): the centre of the Box.
                fsp_kwargs["psi_mean_init"] = tuple(float(c) for c in self._action_box_centre())
            self.fsp_mixer = FSPMixer(
                obs_shape,
                action_dim,
                eta=self.eta_schedule,
                eta_c=self.eta_c,
                memory_size=self.fsp_buffer_size,
                psi_learning_rate=self.fsp_learning_rate,
                seed=self.seed,
                **fsp_kwargs,
            ).to(self.device)
            self.fsp_module = self.fsp_mixer.as_module()

        self._clip_groups = self._gradient_groups(policy_params)

    def _gradient_groups(self, policy_params: set[int]) -> dict[str, list[nn.Parameter]]:
        """
        The parameters the joint loss steps, by module, each clipped to ``max_grad_norm`` on its own, so that
        a large gradient of one module (the critic's squared error, the curiosity losses, the mask-corrected
        actor) does not shrink the steps of the others.
        """
        extractors = {self.policy.pi_features_extractor, self.policy.vf_features_extractor}
        features = {id(p): p for module in extractors for p in module.parameters()}
        critic_modules = [self.policy.value_net, getattr(self.policy.mlp_extractor, "value_net", None)]
        critic = {
            id(p): p
            for module in critic_modules
            if module is not None
            for p in module.parameters()
            if id(p) not in features
        }
        actor = [p for p in self.policy.parameters() if id(p) not in features and id(p) not in critic]
        groups = {"features": list(features.values()), "actor": actor, "critic": list(critic.values())}
        if self.curiosity is not None:
            groups["curiosity"] = [p for p in self.curiosity.parameters() if id(p) not in policy_params]
        return {name: params for name, params in groups.items() if params}

    def _init_action_mean(self) -> None:
        """Start the mean of the actor at the centre of the action Box (SB3 starts it at 0, which is the edge
        of a [0, 1] Box: half of the first actions would be clipped to the bound)."""
        action_net = getattr(self.policy, "action_net", None)
        centre = self._action_box_centre()
        if (
            isinstance(action_net, nn.Linear)
            and action_net.bias is not None
            and action_net.bias.numel() == centre.size
        ):
            with th.no_grad():
                action_net.bias.copy_(th.as_tensor(centre, dtype=action_net.bias.dtype))

    def _action_box_centre(self) -> np.ndarray:
        """The centre of the action Box per dimension (0 along an unbounded dimension)."""
        assert isinstance(self.action_space, spaces.Box)
        low, high = self.action_space.low.reshape(-1), self.action_space.high.reshape(-1)
        with np.errstate(invalid="ignore"):
            centre = (low.astype(np.float64) + high) / 2.0
        return np.where(np.isfinite(centre), centre, 0.0)

    def _tensor(self, array: Any) -> th.Tensor:
        """A float32 tensor on the model's device (Box observations and actions only)."""
        return th.as_tensor(np.asarray(array), dtype=th.float32, device=self.device)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "policy.optimizer"]
        if self.variant in ("cur", "dra"):
            state_dicts += ["curiosity", "curiosity_optimizer"]
        if self.variant == "dra":
            state_dicts += ["credit_assigner", "credit_optimizer"]
            if not getattr(self, "_saving_light", False):
                state_dicts.append("credit_replay")
        if self.fsp:
            state_dicts += ["fsp_module"]
        return state_dicts, []

    def _excluded_save_params(self) -> list[str]:
        # The modules above are saved through their state dicts; these are rebuilt by ``_setup_model``.
        excluded = ["phi", "fsp_mixer", "action_encoder", "rollout_credit", "_clip_groups", "_saving_light"]
        if getattr(self, "_saving_light", False):
            excluded.append("credit_replay")  # neither a state dict nor pickled: a light save has none
        return [*super()._excluded_save_params(), *excluded]

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
        light: bool = False,
    ) -> None:
        """
        Save everything ``load`` needs to continue training (default), or a light form for sharing a trained
        bidder.

        :param path: the file (``.zip`` is added if missing)
        :param exclude: attributes not to save (as SB3's ``save``)
        :param include: attributes to save that would be excluded (as SB3's ``save``)
        :param light: leave out psi's reservoir memory and the credit replay (the bulk of the file: with the
            defaults about 14 MB and 3 MB for a history-16 auction seat). A light model predicts and plays
            exactly like the full one; when it trains on, psi's memory and the credit replay start empty
        """
        self._saving_light = bool(light)
        mixer_saves = None if self.fsp_mixer is None else self.fsp_mixer.save_memory
        try:
            if self.fsp_mixer is not None and light:
                self.fsp_mixer.save_memory = False
            super().save(path, exclude=exclude, include=include)
        finally:
            self._saving_light = False
            if self.fsp_mixer is not None and mixer_saves is not None:
                self.fsp_mixer.save_memory = mixer_saves

    def set_parameters(
        self,
        load_path_or_dict: str | TensorDict,
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """SB3's ``set_parameters``; a light save (``save(light=True)``) has no credit replay, which then starts
        empty."""
        if isinstance(load_path_or_dict, dict) and self.credit_replay is not None:
            empty: TensorDict = self.credit_replay.state_dict()  # type: ignore[assignment]
            load_path_or_dict = {"credit_replay": empty, **load_path_or_dict}  # type: ignore[dict-item]
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfDRACO2],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfDRACO2:
        """
        SB3's ``load``, after checking that ``path`` holds a DRACO2 model: a missing, corrupt or foreign file
        raises one error that names it (``FileNotFoundError`` or ``ValueError``).
        """
        check_saved_model(path)
        return super().load(
            path,
            env=env,
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )

    # ------------------------------------------------------------------------------------------------------
    # Rollouts
    # ------------------------------------------------------------------------------------------------------
    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        will_reset = reset_num_timesteps or self._last_obs is None
        out = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if will_reset:
            # The env restarted: the credit windows of the previous episodes are gone.
            self._credit_carry = None
        vec_normalize = self.get_vec_normalize_env()
        if self.normalize_payoff and isinstance(vec_normalize, VecNormalize) and vec_normalize.norm_reward:
            warnings.warn(
                "DRACO2: the env is wrapped in VecNormalize(norm_reward=True) and normalize_payoff=True, so payoffs "
                "are normalised twice; set one of them off (see docs/draco2.md, 'normalize_payoff')",
                UserWarning,
                stacklevel=2,
            )
        return out

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        """
        Collect ``n_rollout_steps`` steps per env with the FSP mixture, then compute the learning rewards
        (payoff scale, curiosity, credit assignment, extrinsic signals), the average reward and the
        differential advantages, and feed psi's memory.

        :param env: the training environment
        :param callback: called at every step (and at the start and end of the rollout)
        :param rollout_buffer: a :class:`DracoRolloutBuffer`
        :param n_rollout_steps: steps per env
        :return: False if a callback stopped the rollout
        """
        assert self._last_obs is not None, "No previous observation was provided"
        assert isinstance(rollout_buffer, DracoRolloutBuffer)
        assert isinstance(self.action_space, spaces.Box)
        self.policy.set_training_mode(False)
        n_steps = 0
        rollout_buffer.reset()
        callback.on_rollout_start()
        low, high = self.action_space.low, self.action_space.high
        low_t = th.as_tensor(low, device=self.device).reshape(1, -1)
        high_t = th.as_tensor(high, device=self.device).reshape(1, -1)
        n_envs = env.num_envs
        # phi of every step as the actor computed it, for the curiosity model and the credit assigner.
        phi_steps: list[th.Tensor] | None = [] if self.curiosity is not None else None

        while n_steps < n_rollout_steps:
            with th.no_grad():
                obs_tensor = self._tensor(self._last_obs)  # a Box observation (checked at construction)
                zeta, values, log_probs, phi = self._act(obs_tensor)
                if phi_steps is not None:
                    phi_steps.append(phi)
                zeta = zeta.reshape(n_envs, -1)
                zeta_env = th.maximum(th.minimum(zeta, high_t), low_t)
                if self.fsp_mixer is not None:
                    choice = self.fsp_mixer.choose_torch(obs_tensor, zeta)
                    played = choice.played
                    is_br = choice.is_best_response.cpu().numpy()
                else:
                    played = zeta
                    is_br = np.ones(n_envs, dtype=bool)
            actions = played.cpu().numpy()
            check_finite(actions, "actions (policy / FSP mixture)", f"rollout step {n_steps}")
            clipped_actions = np.clip(actions, low, high)
            new_obs, rewards, dones, infos = env.step(
                clipped_actions.reshape((n_envs, *self.action_space.shape))
            )
            check_vec_step(
                new_obs, rewards, infos, context=f"rollout step {n_steps}, num_timesteps {self.num_timesteps}"
            )
            self.num_timesteps += n_envs

            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1

            next_obs: np.ndarray = new_obs  # type: ignore[assignment]
            truncated = np.zeros(n_envs, dtype=bool)
            if np.any(dones):
                next_obs = np.array(new_obs, copy=True)
                for idx in np.flatnonzero(dones):
                    terminal = infos[idx].get("terminal_observation")
                    if terminal is not None:
                        next_obs[idx] = terminal
                    truncated[idx] = bool(infos[idx].get("TimeLimit.truncated", False))
            extrinsic = np.full(n_envs, np.nan, dtype=np.float32)
            for env_idx, info in enumerate(infos):
                value = info.get(self.extrinsic_key)
                if value is not None:
                    extrinsic[env_idx] = float(value)
            terminated = np.asarray(dones, dtype=bool) & ~truncated
            rollout_buffer.add_transition(
                self._last_obs,  # type: ignore[arg-type]
                actions,
                rewards,
                self._last_episode_starts,  # type: ignore[arg-type]
                values,
                log_probs,
                next_obs=next_obs,  # type: ignore[arg-type]
                env_action=clipped_actions,
                br_action=zeta_env.cpu().numpy(),
                episode_end=dones,
                terminated=terminated,
                extrinsic=extrinsic,
                br_mask=is_br,
            )
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones

        self._process_rollout(rollout_buffer, None if phi_steps is None else th.cat(phi_steps))
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _forward(self, obs: th.Tensor) -> tuple[Distribution, th.Tensor, th.Tensor]:
        """``ActorCriticPolicy``'s forward pass up to the action distribution, keeping ``phi(obs)``: the actor,
        the critic and the curiosity and credit models all read the extractor (shared, as in the paper), so it
        runs once.

        :return: the action distribution, the values and the features ``phi(obs)``
        """
        policy = self.policy
        features = policy.extract_features(obs)
        if policy.share_features_extractor:
            assert isinstance(features, th.Tensor)
            phi = features
            latent_pi, latent_vf = policy.mlp_extractor(features)
        else:
            phi, vf_features = features
            latent_pi = policy.mlp_extractor.forward_actor(phi)
            latent_vf = policy.mlp_extractor.forward_critic(vf_features)
        return policy._get_action_dist_from_latent(latent_pi), policy.value_net(latent_vf), phi

    def _act(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """The policy's forward pass (sampled action, value, log-probability) that also returns ``phi(obs)``."""
        distribution, values, phi = self._forward(obs)
        actions = distribution.get_actions()
        return actions, values, distribution.log_prob(actions), phi

    def _process_rollout(self, buffer: DracoRolloutBuffer, phi: th.Tensor | None = None) -> None:
        """Learning rewards, average reward, differential advantages and the FSP side of one rollout.

        :param buffer: the full rollout
        :param phi: ``(n_steps * n_envs, D)`` features of its observations, step-major (None: computed here)
        """
        n_steps, n_envs = buffer.buffer_size, buffer.n_envs
        payoffs = buffer.payoffs.astype(np.float64)
        if self.normalize_payoff:
            self.payoff_scale.update(payoffs)
            scaled = payoffs / self.payoff_scale.scale
        else:
            scaled = payoffs
        buffer.scaled_payoffs[:] = scaled
        has_signal = ~np.isnan(buffer.extrinsic)
        extrinsic = np.where(has_signal, buffer.extrinsic, 0.0).astype(np.float64)
        if self.normalize_payoff and has_signal.any():
            self.extrinsic_scale.update(extrinsic[has_signal])
            extrinsic = extrinsic / self.extrinsic_scale.scale
        stats: dict[str, float] = {"n_extrinsic": float(has_signal.sum())}

        if self.curiosity is not None:
            env_actions = th.as_tensor(buffer.env_actions.reshape(n_steps * n_envs, -1), device=self.device)
            u = th.as_tensor(scaled.reshape(-1), dtype=th.float32, device=self.device)
            with th.no_grad():
                self.curiosity.eval()
                if phi is None:
                    phi = self.curiosity.features(
                        buffer.observations.reshape(n_steps * n_envs, *buffer.obs_shape)
                    )
                losses = self.curiosity.losses_from_features(
                    phi, self._next_features(buffer, phi), env_actions, u
                )
                self.curiosity.update_statistics(losses.forward, u)
            epsilon = None
            if self.credit_assigner is not None:
                # Outside no_grad: the assigner may train on this rollout's signals first.
                epsilon_np = self._credit_multipliers(buffer, scaled, stats, phi.reshape(n_steps, n_envs, -1))
                epsilon = th.as_tensor(epsilon_np.reshape(-1), dtype=th.float32, device=self.device)
            intrinsic = self.curiosity.intrinsic_reward(losses.forward, u, self.xi, epsilon, losses.expected)
            rewards = intrinsic.cpu().numpy().astype(np.float64).reshape(n_steps, n_envs)
            stats["rollout_forward_loss"] = float(losses.forward.mean())
        else:
            rewards = scaled.copy()
        rewards = rewards + self.extrinsic_weight * extrinsic
        check_finite(rewards, "DRACO2 learning rewards (payoff scale, curiosity, credit, extrinsic)")
        buffer.rewards[:] = rewards
        stats["intrinsic_reward"] = float(rewards.mean())

        baselines = self.avg_reward.update(rewards)
        next_values = self._next_values(buffer)
        check_finite(buffer.values, "critic values V(S_t) of the rollout (the value network diverged)")
        check_finite(next_values, "critic values V(S_t+1) of the rollout (the value network diverged)")
        buffer.compute_differential_returns(next_values, baselines)
        self._correct_advantages(buffer, stats)
        if self.fsp_mixer is not None:
            self.fsp_mixer.observe(
                buffer.observations.reshape(n_steps * n_envs, *buffer.obs_shape),
                buffer.actions.reshape(n_steps * n_envs, -1),
                buffer.br_mask.reshape(-1),
                br_actions=buffer.br_actions.reshape(n_steps * n_envs, -1),
            )
            stats["fsp_best_response_fraction"] = float(buffer.br_mask.mean())
        self._rollout_stats = stats

    def _next_features(self, buffer: DracoRolloutBuffer, phi: th.Tensor) -> th.Tensor:
        """``phi(S_{t+1})`` of every step from ``phi(S_t)`` of the rollout (flat, step-major): the next step's
        features, or (see :meth:`DracoRolloutBuffer.successor_not_stored`) those of the true successor, computed in
        one batch."""
        n_steps, n_envs = buffer.buffer_size, buffer.n_envs
        by_step = phi.reshape(n_steps, n_envs, -1)
        following = th.empty_like(by_step)
        following[:-1] = by_step[1:]
        steps, envs = np.nonzero(buffer.successor_not_stored())
        assert self.curiosity is not None
        following[steps, envs] = self.curiosity.features(self._tensor(buffer.next_observations[steps, envs]))
        return following.reshape(phi.shape)

    def _next_values(self, buffer: DracoRolloutBuffer) -> np.ndarray:
        """:math:`V(S_{t+1})` of every step: the next stored value, or (at episode ends and at the end of the
        rollout) the value of the true successor, evaluated in one batch."""
        next_values = np.empty_like(buffer.values)
        next_values[:-1] = buffer.values[1:]
        steps, envs = np.nonzero(buffer.successor_not_stored())
        with th.no_grad():
            obs = self._tensor(buffer.next_observations[steps, envs])
            next_values[steps, envs] = self.policy.predict_values(obs).cpu().numpy().reshape(-1)
        return next_values

    def _correct_advantages(self, buffer: DracoRolloutBuffer, stats: dict[str, float]) -> None:
        """The FSP correction of the actor's advantages (or plain normalisation without FSP)."""
        if self.fsp_mixer is None:
            if self.normalize_advantage and buffer.advantages.size > 1:
                adv = buffer.advantages
                buffer.advantages = ((adv - adv.mean()) / (adv.std(ddof=1) + 1e-8)).astype(np.float32)
            return
        if self.fsp_correction == "mask":
            buffer.advantages = correct_advantages(
                buffer.advantages, buffer.br_mask, "mask", normalize=self.normalize_advantage, rescale=True
            )
            return
        # Row (step k, env e) was decided at game step t_k: eta depends on game time, not on the env.
        t_steps = self.fsp_mixer.num_steps - buffer.buffer_size + 1 + np.arange(buffer.buffer_size)
        eta = np.repeat(self.fsp_mixer.schedule.values(np.maximum(t_steps, 1)), buffer.n_envs)
        obs, actions, log_pi = self._stored_action_log_probs()
        with th.no_grad():
            log_mu = self.fsp_mixer.mixture_log_prob(
                log_pi, obs, actions, th.as_tensor(eta, device=self.device)
            )
        shape = buffer.advantages.shape
        log_pi_np = log_pi.cpu().numpy().reshape(shape)
        log_mu_np = log_mu.cpu().numpy().reshape(shape)
        buffer.log_probs = log_pi_np.astype(np.float32)
        buffer.advantages = correct_advantages(
            buffer.advantages,
            buffer.br_mask,
            "importance",
            normalize=self.normalize_advantage,
            log_pi=log_pi_np,
            log_mu=log_mu_np,
        )
        weights = np.exp(log_pi_np - log_mu_np)
        stats["fsp_importance_weight_mean"] = float(weights.mean())
        stats["fsp_importance_weight_max"] = float(weights.max())

    # ------------------------------------------------------------------------------------------------------
    # Credit assignment (DRA)
    # ------------------------------------------------------------------------------------------------------
    def _credit_multipliers(
        self, buffer: DracoRolloutBuffer, scaled: np.ndarray, stats: dict[str, float], phi_rollout: th.Tensor
    ) -> np.ndarray:
        """
        Per-step credit multipliers ``n_valid * epsilon`` of the rollout (:class:`RolloutCredit`), after the
        assigner trained on the windows that end with an extrinsic signal.

        :param buffer: the rollout
        :param scaled: ``(n_steps, n_envs)`` scaled payoffs
        :param stats: rollout statistics to add to
        :param phi_rollout: ``(n_steps, n_envs, D)`` features of the rollout's observations
        :return: ``(n_steps, n_envs)`` multipliers
        """
        assert self.rollout_credit is not None
        result = self.rollout_credit.multipliers(
            buffer,
            scaled,
            phi_rollout,
            self._credit_carry,
            n_updates=self.credit_n_updates,
            batch_size=self.credit_batch_size,
            max_grad_norm=self.max_grad_norm,
        )
        self._credit_carry = result.carry
        if not math.isnan(result.loss):
            stats["credit_loss"] = self._last_credit_loss = result.loss
        stats["attention_entropy"] = result.attention_entropy
        return result.multipliers

    # ------------------------------------------------------------------------------------------------------
    # Training
    # ------------------------------------------------------------------------------------------------------
    def train(self) -> None:
        """One update of actor, critic and curiosity models on the rollout; supervised steps of psi."""
        self.policy.set_training_mode(True)
        if self.curiosity is not None:
            self.curiosity.train()
        self._update_learning_rate(self.policy.optimizer)
        logs: dict[str, list[float]] = {
            k: []
            for k in (
                "policy_loss",
                "value_loss",
                "entropy",
                "forward_loss",
                "inverse_loss",
                "loss",
                "approx_kl",
                "clip_fraction",
                *(f"grad_norm_{group}" for group in self._clip_groups),
            )
        }
        # The importance correction already stored log pi_old of the stored actions (same policy, same rows).
        if self.clip_range is not None and not (
            self.fsp_mixer is not None and self.fsp_correction == "importance"
        ):
            self._store_old_log_probs()
        for epoch in range(self.n_epochs):
            for batch, data in enumerate(self.rollout_buffer.get(self.batch_size)):
                values, log_prob, entropy, phi = self._evaluate_actions(data.observations, data.actions)
                values = values.flatten()
                if self.clip_range is None:
                    policy_loss = -(data.advantages * log_prob).mean()
                else:
                    policy_loss, log_ratio = clipped_surrogate_loss(
                        log_prob, data.old_log_prob, data.advantages, self.clip_range
                    )
                    with th.no_grad():
                        ratio = th.exp(log_ratio)
                        logs["approx_kl"].append(float(((ratio - 1.0) - log_ratio).mean()))
                        logs["clip_fraction"].append(
                            float(((ratio - 1.0).abs() > self.clip_range).float().mean())
                        )
                value_loss = F.mse_loss(data.returns, values)
                entropy_mean = entropy.mean() if entropy is not None else -log_prob.mean()
                loss = policy_loss - self.ent_coef * entropy_mean + self.vf_coef * value_loss
                named: dict[str, th.Tensor] = {"policy_loss": policy_loss, "value_loss": value_loss}
                if self.curiosity is not None:
                    phi = phi if self.curiosity.train_features else phi.detach()
                    c_losses = self.curiosity.losses_from_features(
                        phi, self._batch_next_features(phi, data), data.env_actions, data.payoffs
                    )
                    forward_loss, inverse_loss = c_losses.forward.mean(), c_losses.inverse.mean()
                    # The paper's objective: maximise E[sum r_i] - L_i - L_f.
                    loss = loss + self.curiosity_coef * (forward_loss + inverse_loss)
                    if c_losses.baseline is not None:
                        loss = loss + c_losses.baseline.mean()
                    named.update(forward_loss=forward_loss, inverse_loss=inverse_loss)
                    logs["forward_loss"].append(forward_loss.item())
                    logs["inverse_loss"].append(inverse_loss.item())
                named["loss"] = loss
                check_finite_losses(named, context=f"DRACO2.train, epoch {epoch}, minibatch {batch}")
                self.policy.optimizer.zero_grad()
                if self.curiosity_optimizer is not None:
                    self.curiosity_optimizer.zero_grad()
                loss.backward()
                for group, params in self._clip_groups.items():
                    norm = th.nn.utils.clip_grad_norm_(params, self.max_grad_norm)
                    logs[f"grad_norm_{group}"].append(float(norm))
                self.policy.optimizer.step()
                if self.curiosity_optimizer is not None:
                    self.curiosity_optimizer.step()
                logs["policy_loss"].append(policy_loss.item())
                logs["value_loss"].append(value_loss.item())
                logs["entropy"].append(entropy_mean.item())
                logs["loss"].append(loss.item())
            self._n_updates += 1

        sl_loss = math.nan
        if self.fsp_mixer is not None and len(self.fsp_mixer.memory) > 0:
            sl_loss = self.fsp_mixer.train(n_steps=self.fsp_gradient_steps, batch_size=self.fsp_batch_size)
        self._log_train(logs, sl_loss)

    def _evaluate_actions(
        self, obs: th.Tensor, actions: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor | None, th.Tensor]:
        """``ActorCriticPolicy.evaluate_actions`` that also returns ``phi(obs)`` (see :meth:`_forward`).

        :return: values, log-probabilities of ``actions``, entropy and the features
        """
        distribution, values, phi = self._forward(obs)
        return values, distribution.log_prob(actions), distribution.entropy(), phi

    def _batch_next_features(self, phi: th.Tensor, data: DracoRolloutBufferSamples) -> th.Tensor:
        """``phi(S_{t+1})`` of a minibatch: the features of the row that holds the successor where the batch has
        it (the same value and gradient as a second pass), a pass over the true successors elsewhere."""
        assert self.curiosity is not None
        following = phi[data.next_in_batch.clamp_min(0)]
        missing = th.nonzero(data.next_in_batch < 0).squeeze(1)
        if missing.numel() == 0:
            return following
        return following.index_put((missing,), self.curiosity.features(data.next_observations[missing]))

    def _stored_action_log_probs(self) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """The rollout's observations and stored actions as flat tensors, and ``log pi`` of those actions under
        the current policy (no gradient)."""
        buffer = self.rollout_buffer
        n = buffer.buffer_size * buffer.n_envs
        obs = self._tensor(buffer.observations.reshape(n, *buffer.obs_shape))
        actions = self._tensor(buffer.actions.reshape(n, -1))
        with th.no_grad():
            _, log_pi, _ = self.policy.evaluate_actions(obs, actions)
        return obs, actions, log_pi

    def _store_old_log_probs(self) -> None:
        """``log pi_old`` of every stored action under the policy as it is now, before the update (for
        ``clip_range``). The rollout's own ``log_probs`` are those of zeta's sample, which is not the stored
        action where psi played."""
        buffer = self.rollout_buffer
        log_pi = self._stored_action_log_probs()[2].cpu().numpy()
        check_finite(log_pi, "log-probabilities of the rollout's actions (clip_range)")
        buffer.log_probs = log_pi.reshape(buffer.buffer_size, buffer.n_envs).astype(np.float32)

    def _log_train(self, logs: dict[str, list[float]], sl_loss: float) -> None:
        buffer = self.rollout_buffer
        record = self.logger.record
        for key, values in logs.items():
            if values:
                record(f"train/{key}", float(np.mean(values)))
        record(
            "train/explained_variance",
            float(explained_variance(buffer.values.flatten(), buffer.returns.flatten())),
        )
        record("train/avg_reward", self.avg_reward.value)
        record("train/n_updates", self._n_updates, exclude="tensorboard")
        if self.normalize_payoff:
            record("train/payoff_scale", self.payoff_scale.scale)
        if not math.isnan(self._last_credit_loss):
            record("train/credit_loss", self._last_credit_loss)
        for key in ("intrinsic_reward", "attention_entropy", "fsp_best_response_fraction"):
            if key in self._rollout_stats:
                record(f"train/{key}", self._rollout_stats[key])
        for key in ("fsp_importance_weight_mean", "fsp_importance_weight_max", "n_extrinsic"):
            if key in self._rollout_stats:
                record(f"train/{key}", self._rollout_stats[key])
        if self.fsp_mixer is not None:
            record("train/eta", self.fsp_mixer.current_eta)
            if not math.isnan(sl_loss):
                record("train/fsp_sl_loss", sl_loss)
        else:
            record("train/eta", 1.0)
        stats_fn = getattr(self.policy, "distribution_stats", None)
        if callable(stats_fn):
            # A small sample of the rollout's observations: the stats are a summary, not worth a pass over all.
            stats = stats_fn(buffer.observations.reshape(-1, *buffer.obs_shape)[:64])
            for i, value in enumerate(np.asarray(stats["scale_tril_diag"]).reshape(-1)):
                record(f"train/l_diag_{i}", float(value))
            corr = np.asarray(stats["correlation"])
            if corr.shape[-1] > 1:
                off = corr[~np.eye(corr.shape[-1], dtype=bool)]
                record("train/correlation", float(off.mean()))

    def learn(
        self: SelfDRACO2,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 100,
        tb_log_name: str = "DRACO2",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDRACO2:
        """
        Train the learner.

        :param total_timesteps: number of env steps (summed over envs) to train for
        :param callback: callback(s) called at every step
        :param log_interval: log every ``log_interval`` rollouts (as A2C: 100, i.e. every 800 steps per env with
            the default ``n_steps``)
        :param tb_log_name: TensorBoard run name
        :param reset_num_timesteps: reset the step counter (and the env) first
        :param progress_bar: show a progress bar (tqdm + rich)
        :return: the trained model
        """
        check_budget(total_timesteps)
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
