"""Full-covariance Gaussian action distribution, parameterised by a state-dependent Cholesky factor.

SB3 only ships diagonal Gaussians (actions sampled independently per dimension). DRACO2 assumes the backoff
decision, the price and the duration are *correlated* (paper, "The RL Algorithm"): the actor outputs the mean
``mu`` and the entries of a lower-triangular ``L`` with ``L L^T = Sigma``, and samples ``mu + L y`` with
``y ~ N(0, I)``.
"""

import math
import numbers
from collections.abc import Sequence
from typing import TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.distributions import Distribution
from torch import nn
from torch.distributions import MultivariateNormal
from torch.nn import functional as F

SelfCholeskyGaussianDistribution = TypeVar(
    "SelfCholeskyGaussianDistribution", bound="CholeskyGaussianDistribution"
)

#: Largest accepted ``log_diag_init``: an initial std of ``exp(20) ~ 4.9e8`` already leaves float32 actions
#: with no useful precision, so anything above is certainly a mistake.
MAX_LOG_DIAG_INIT = 20.0


def validate_min_diag(min_diag: float) -> float:
    """
    Check the floor added to the diagonal of ``L``.

    :param min_diag: the floor; must be a finite float > 0
    :return: ``min_diag`` as a float
    """
    if isinstance(min_diag, bool) or not isinstance(min_diag, (int, float)):
        raise TypeError(f"min_diag must be a float, got {type(min_diag).__name__} ({min_diag!r})")
    if not math.isfinite(min_diag) or min_diag <= 0:
        raise ValueError(f"min_diag must be finite and > 0, got {min_diag!r}")
    return float(min_diag)


def validate_log_diag_init(
    log_diag_init: float | Sequence[float] | np.ndarray, min_diag: float, action_dim: int | None = None
) -> float | tuple[float, ...]:
    """
    Check the initial log standard deviation against the diagonal floor.

    :param log_diag_init: initial ``log`` of the diagonal entries of ``L``: one float for every action
        dimension, or a sequence of floats (list, tuple or 1-D array), one per action dimension; each in
        ``(log(min_diag), MAX_LOG_DIAG_INIT]``
    :param min_diag: the diagonal floor (already validated)
    :param action_dim: the action dimension a sequence must match (``None``: the length is not checked)
    :return: ``log_diag_init`` as a float, or as a tuple of floats for a sequence
    """
    if isinstance(log_diag_init, (str, bytes)) or not isinstance(log_diag_init, (Sequence, np.ndarray)):
        return _validate_one_log_diag_init(log_diag_init, min_diag)
    values = np.asarray(log_diag_init, dtype=object)
    if values.ndim != 1 or values.size == 0:
        raise ValueError(
            f"log_diag_init must be a float or a non-empty 1-D sequence of floats (one per action dimension), "
            f"got {log_diag_init!r}"
        )
    if action_dim is not None and values.size != action_dim:
        raise ValueError(
            f"log_diag_init must have one entry per action dimension (length action_dim={action_dim}), "
            f"got length {values.size}: {log_diag_init!r}"
        )
    out = []
    for i, value in enumerate(values.tolist()):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            raise TypeError(
                f"log_diag_init[{i}] must be a float, got {type(value).__name__} ({value!r}) in {log_diag_init!r}"
            )
        out.append(_validate_one_log_diag_init(float(value), min_diag, f"log_diag_init[{i}]"))
    return tuple(out)


def _validate_one_log_diag_init(log_diag_init: object, min_diag: float, name: str = "log_diag_init") -> float:
    if isinstance(log_diag_init, bool) or not isinstance(log_diag_init, (int, float)):
        raise TypeError(
            f"{name} must be a float or a sequence of floats, got {type(log_diag_init).__name__} "
            f"({log_diag_init!r})"
        )
    low = math.log(min_diag)
    if not math.isfinite(log_diag_init) or not low < log_diag_init <= MAX_LOG_DIAG_INIT:
        raise ValueError(
            f"{name} must be finite and in (log(min_diag), {MAX_LOG_DIAG_INIT}] = "
            f"({low:.4g}, {MAX_LOG_DIAG_INIT}] (the initial std exp(log_diag_init) must exceed "
            f"min_diag={min_diag!r}), got {log_diag_init!r}"
        )
    return float(log_diag_init)


def inverse_softplus(y: float) -> float:
    """
    Inverse of ``softplus(x) = log(1 + exp(x))`` for ``y > 0``, computed stably in float64.

    :param y: a positive value
    :return: ``x`` with ``softplus(x) == y``
    """
    if not y > 0:
        raise ValueError(f"inverse_softplus needs y > 0, got {y!r}")
    # x = log(exp(y) - 1) = y + log(1 - exp(-y)); expm1 keeps precision for small y
    return y + math.log(-math.expm1(-y))


def _check_finite(name: str, tensor: th.Tensor) -> None:
    if not bool(th.isfinite(tensor).all()):
        n_bad = int((~th.isfinite(tensor)).sum())
        raise ValueError(
            f"CholeskyGaussianDistribution: {name} contains {n_bad} non-finite value(s) (NaN/inf) out of "
            f"{tensor.numel()}; the policy network has diverged (lower the learning rate or check the inputs)"
        )


class CholeskyGaussianDistribution(Distribution):
    """
    Gaussian distribution with a full covariance matrix ``Sigma = L L^T`` over a continuous action vector.

    ``L`` is lower triangular with a positive diagonal and is **state dependent**: a linear head on the actor's
    latent code outputs ``action_dim * (action_dim + 1) // 2`` raw parameters, laid out as

    * ``params[..., :d]``: raw diagonal; ``L_ii = softplus(raw_i) + min_diag``,
    * ``params[..., d:]``: the strict lower triangle, free, in row-major order (``(1, 0), (2, 0), (2, 1), ...``,
      i.e. ``th.tril_indices(d, d, offset=-1)``).

    Softplus (rather than ``exp``) keeps the diagonal's growth linear in the raw output, so a state-dependent
    head cannot blow the std up exponentially; ``min_diag`` bounds ``log det L`` from below so the log-density
    stays finite.

    ``log_prob`` and ``entropy`` are those of ``th.distributions.MultivariateNormal(loc, scale_tril=L)`` and
    already have shape ``(batch,)`` (no summing over dimensions).

    **Bounded action spaces.** Like SB3's ``DiagGaussianDistribution`` the distribution is unbounded: the
    algorithm (``collect_rollouts``) clips the action sent to the env to the ``Box`` while the rollout buffer
    keeps the unclipped sample, whose log-probability is the one used in the loss; ``predict`` clips too.
    Nothing is squashed.

    :param action_dim: dimension ``d`` of the action vector (>= 1)
    :param min_diag: floor added to every diagonal entry of ``L`` (> 0)
    """

    distribution: MultivariateNormal

    def __init__(self, action_dim: int, min_diag: float = 1e-4) -> None:
        super().__init__()
        if isinstance(action_dim, bool) or not isinstance(action_dim, int):
            raise TypeError(f"action_dim must be an int, got {type(action_dim).__name__} ({action_dim!r})")
        if action_dim < 1:
            raise ValueError(f"action_dim must be >= 1, got {action_dim}")
        self.action_dim = action_dim
        self.min_diag = validate_min_diag(min_diag)
        self.n_tril_params = action_dim * (action_dim + 1) // 2
        rows, cols = th.tril_indices(action_dim, action_dim, offset=-1)
        # Map every entry of the flattened d x d matrix to a slot of [0, raw diag..., off-diag...]:
        # slot 0 is a constant zero (upper triangle), so building L is a single gather (no in-place writes).
        index = th.zeros(action_dim, action_dim, dtype=th.long)
        diag = th.arange(action_dim)
        index[diag, diag] = 1 + diag
        index[rows, cols] = 1 + action_dim + th.arange(rows.numel())
        self._gather_index = index.reshape(-1)

    def proba_distribution_net(  # type: ignore[override]
        self, latent_dim: int, log_diag_init: float | Sequence[float] | np.ndarray = 0.0
    ) -> tuple[nn.Linear, nn.Linear]:
        """
        Create the two heads of the distribution.

        The ``tril_net`` weight starts at zero and its bias at the inverse-softplus of
        ``exp(log_diag_init) - min_diag`` (diagonal) and 0 (off-diagonal), so the initial distribution has std
        exactly ``exp(log_diag_init)`` in every dimension (``exp(log_diag_init[i])`` in dimension ``i`` for a
        sequence) and zero correlation, for every state; its gradient with respect to the weight is not zero,
        so the state dependence is learned from the first update.

        A per-dimension initial std lets the dimensions explore at different scales, e.g. a wide std on a
        join/back-off decision and a narrow one on the price (``docs/draco2.md``).

        :param latent_dim: dimension of the actor's latent code
        :param log_diag_init: initial ``log`` of the diagonal of ``L`` (the initial log std): a float for every
            dimension, or a sequence of ``action_dim`` floats, one per dimension
        :return: ``(mean_net, tril_net)``: linear heads with ``action_dim`` and ``n_tril_params`` outputs
        """
        if isinstance(latent_dim, bool) or not isinstance(latent_dim, int) or latent_dim < 1:
            raise ValueError(f"latent_dim must be an int >= 1, got {latent_dim!r}")
        checked = validate_log_diag_init(log_diag_init, self.min_diag, self.action_dim)
        mean_net = nn.Linear(latent_dim, self.action_dim)
        tril_net = nn.Linear(latent_dim, self.n_tril_params)
        with th.no_grad():
            tril_net.weight.zero_()
            tril_net.bias.zero_()
            if isinstance(checked, tuple):
                # Each entry is computed exactly as the float path computes its single value.
                raw = [inverse_softplus(math.exp(value) - self.min_diag) for value in checked]
                tril_net.bias[: self.action_dim] = th.tensor(raw, dtype=th.float64).to(tril_net.bias.dtype)
            else:
                tril_net.bias[: self.action_dim] = inverse_softplus(math.exp(checked) - self.min_diag)
        return mean_net, tril_net

    def tril_from_params(self, tril_params: th.Tensor) -> th.Tensor:
        """
        Build the Cholesky factor from the raw head output.

        :param tril_params: raw parameters, shape ``(..., n_tril_params)``
        :return: ``L``, shape ``(..., d, d)``, lower triangular with diagonal ``>= min_diag``
        """
        if tril_params.shape[-1] != self.n_tril_params:
            raise ValueError(
                f"tril_params must have last dimension n_tril_params={self.n_tril_params} "
                f"(action_dim={self.action_dim}), got shape {tuple(tril_params.shape)}"
            )
        d = self.action_dim
        diag = F.softplus(tril_params[..., :d]) + self.min_diag
        slots = th.cat([th.zeros_like(tril_params[..., :1]), diag, tril_params[..., d:]], dim=-1)
        index = self._gather_index.to(tril_params.device)
        return slots[..., index].reshape(*tril_params.shape[:-1], d, d)

    def proba_distribution(
        self: SelfCholeskyGaussianDistribution, mean_actions: th.Tensor, tril_params: th.Tensor
    ) -> SelfCholeskyGaussianDistribution:
        """
        Set the parameters of the distribution.

        :param mean_actions: the mean, shape ``(batch, action_dim)``
        :param tril_params: raw parameters of ``L``, shape ``(batch, n_tril_params)``
        :return: self
        """
        if mean_actions.shape[-1] != self.action_dim:
            raise ValueError(
                f"mean_actions must have last dimension action_dim={self.action_dim}, "
                f"got shape {tuple(mean_actions.shape)}"
            )
        _check_finite("mean_actions", mean_actions)
        _check_finite("tril_params", tril_params)
        scale_tril = self.tril_from_params(tril_params)
        # The factor is valid by construction; torch's constraint check would only cost time.
        self.distribution = MultivariateNormal(mean_actions, scale_tril=scale_tril, validate_args=False)
        return self

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        """
        Log-density of the given actions.

        :param actions: shape ``(batch, action_dim)``
        :return: shape ``(batch,)``
        """
        if actions.shape[-1] != self.action_dim:
            raise ValueError(
                f"actions must have last dimension action_dim={self.action_dim}, got shape {tuple(actions.shape)}"
            )
        return self.distribution.log_prob(actions)

    def entropy(self) -> th.Tensor:
        """
        Differential entropy ``d/2 (1 + log 2 pi) + sum_i log L_ii``.

        :return: shape ``(batch,)``
        """
        return self.distribution.entropy()

    def sample(self) -> th.Tensor:
        # Reparameterised, as SB3's Gaussian distributions do.
        return self.distribution.rsample()

    def mode(self) -> th.Tensor:
        return self.distribution.mean

    def actions_from_params(
        self, mean_actions: th.Tensor, tril_params: th.Tensor, deterministic: bool = False
    ) -> th.Tensor:
        """
        Set the parameters and return actions.

        :param mean_actions: the mean, shape ``(batch, action_dim)``
        :param tril_params: raw parameters of ``L``, shape ``(batch, n_tril_params)``
        :param deterministic: return the mean instead of a sample
        :return: actions, shape ``(batch, action_dim)``
        """
        self.proba_distribution(mean_actions, tril_params)
        return self.get_actions(deterministic=deterministic)

    def log_prob_from_params(
        self, mean_actions: th.Tensor, tril_params: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        Set the parameters, sample actions and return them with their log-probability.

        :param mean_actions: the mean, shape ``(batch, action_dim)``
        :param tril_params: raw parameters of ``L``, shape ``(batch, n_tril_params)``
        :return: ``(actions, log_prob)``
        """
        actions = self.actions_from_params(mean_actions, tril_params)
        return actions, self.log_prob(actions)

    @property
    def scale_tril(self) -> th.Tensor:
        """The Cholesky factor ``L``, shape ``(batch, d, d)``."""
        return self.distribution.scale_tril

    @property
    def stddev(self) -> th.Tensor:
        """Per-dimension standard deviation ``sqrt(diag(L L^T))`` (row norms of ``L``), shape ``(batch, d)``."""
        return self.scale_tril.square().sum(dim=-1).sqrt()

    def covariance(self) -> th.Tensor:
        """
        Covariance matrix ``L L^T``.

        :return: shape ``(batch, d, d)``
        """
        scale_tril = self.scale_tril
        return scale_tril @ scale_tril.transpose(-1, -2)

    def correlation(self) -> th.Tensor:
        """
        Correlation matrix ``Sigma_ij / (s_i s_j)`` (unit diagonal).

        :return: shape ``(batch, d, d)``
        """
        std = self.stddev
        return self.covariance() / (std.unsqueeze(-1) * std.unsqueeze(-2))
