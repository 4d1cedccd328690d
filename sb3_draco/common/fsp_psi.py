"""psi, the average policy of fictitious self-play: a Gaussian behaviour-cloning network."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch as th
from torch import nn

__all__ = ["BehaviourNetwork"]


class BehaviourNetwork(nn.Module):
    """
    psi: the average policy, a Gaussian ``N(m(s), diag(sigma^2))`` with an MLP mean and a learned
    state-independent std.

    The mean is a regression from the flattened observation to the action (behaviour cloning, MSE). The std is
    fitted by maximum likelihood to the residuals (Gaussian NLL with the mean detached, so the mean's loss stays
    a plain MSE); it makes psi a proper stochastic policy, so that the density of the behaviour mixture, and
    with it importance weights, is well defined. ``log_std`` is clamped to ``log_std_bounds`` when used.

    :param obs_dim: size of the flattened observation
    :param action_dim: size of the action
    :param net_arch: hidden layer sizes of the mean network
    :param activation_fn: activation between hidden layers
    :param log_std_init: initial log std, one float for every action dimension or one per dimension
    :param learn_std: fit the std (True) or keep it at ``exp(log_std_init)``
    :param log_std_bounds: ``(low, high)`` clamp of the log std
    :param mean_init: initial mean action (the output bias of the mean network), one float or one per action
        dimension; the last layer's weights start small, so the first actions are near it
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        net_arch: Sequence[int] = (64, 64),
        activation_fn: type[nn.Module] = nn.ReLU,
        log_std_init: float | Sequence[float] = 0.0,
        learn_std: bool = True,
        log_std_bounds: tuple[float, float] = (-5.0, 2.0),
        mean_init: float | Sequence[float] = 0.0,
    ) -> None:
        super().__init__()
        for name, value in (("obs_dim", obs_dim), ("action_dim", action_dim)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        if any(isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1 for h in net_arch):
            raise ValueError(f"net_arch must be a sequence of ints >= 1, got {net_arch!r}")
        low, high = float(log_std_bounds[0]), float(log_std_bounds[1])
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f"log_std_bounds must be finite with low < high, got {log_std_bounds!r}")
        init = np.asarray(log_std_init, dtype=np.float64)
        if init.ndim > 1 or (init.ndim == 1 and init.shape[0] != action_dim):
            raise ValueError(
                f"log_std_init must be a float or one float per action dimension (length action_dim={action_dim}), "
                f"got {log_std_init!r}"
            )
        if not bool(np.all((low <= init) & (init <= high))):
            raise ValueError(
                f"log_std_init must lie in log_std_bounds={log_std_bounds}, got {log_std_init!r}"
            )
        self.obs_dim = int(obs_dim)
        self.action_dim = int(action_dim)
        self.learn_std = bool(learn_std)
        self.log_std_bounds = (low, high)
        layers: list[nn.Module] = []
        last = self.obs_dim
        for hidden in net_arch:
            layers += [nn.Linear(last, int(hidden)), activation_fn()]
            last = int(hidden)
        head = nn.Linear(last, self.action_dim)
        bias = np.asarray(mean_init, dtype=np.float64)
        if bias.ndim > 1 or (bias.ndim == 1 and bias.shape[0] != action_dim) or not np.all(np.isfinite(bias)):
            raise ValueError(
                f"mean_init must be a finite float or one per action dimension (length action_dim={action_dim}), "
                f"got {mean_init!r}"
            )
        bias = np.broadcast_to(bias, (self.action_dim,)).copy()
        with th.no_grad():
            head.weight.mul_(0.01)  # as the actor's mean head (SB3's gain 0.01): psi starts at mean_init
            head.bias.copy_(th.as_tensor(bias, dtype=th.float32))
        layers.append(head)
        self.mean_net = nn.Sequential(*layers)
        log_std = (
            th.full((self.action_dim,), float(init))
            if init.ndim == 0
            else th.as_tensor(init, dtype=th.float32).clone()
        )
        if self.learn_std:
            self.log_std = nn.Parameter(log_std)
        else:
            self.register_buffer("log_std", log_std)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """:return: the mean action ``m(s)``, shape ``(batch, action_dim)``"""
        return self.mean_net(obs.reshape(obs.shape[0], -1).float())

    def clamped_log_std(self) -> th.Tensor:
        """:return: the log std actually used, shape ``(action_dim,)``"""
        return self.log_std.clamp(*self.log_std_bounds)

    def log_prob(self, obs: th.Tensor, actions: th.Tensor, mean: th.Tensor | None = None) -> th.Tensor:
        """
        :param obs: observations ``(batch, ...)``
        :param actions: actions ``(batch, action_dim)``
        :param mean: psi's mean for ``obs`` if already computed
        :return: ``log psi(a | s)``, shape ``(batch,)``
        """
        mean = self(obs) if mean is None else mean
        log_std = self.clamped_log_std()
        z = (actions.reshape(mean.shape) - mean) / log_std.exp()
        return (-0.5 * z.pow(2) - log_std - 0.5 * math.log(2.0 * math.pi)).sum(dim=-1)

    def sample(
        self, obs: th.Tensor, generator: th.Generator | None = None, deterministic: bool = False
    ) -> th.Tensor:
        """
        :param obs: observations ``(batch, ...)``
        :param generator: CPU torch generator for the noise (None: torch's global generator)
        :param deterministic: return the mean instead of a sample
        :return: actions ``(batch, action_dim)``
        """
        mean = self(obs)
        if deterministic:
            return mean
        noise = th.randn(mean.shape, generator=generator, dtype=mean.dtype).to(mean.device)
        return mean + noise * self.clamped_log_std().exp()

    def losses(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        :return: ``(mse, nll)``: the mean's squared error (averaged over batch and action dimensions) and the
            Gaussian negative log-likelihood of the std given the detached mean (averaged over the batch)
        """
        mean = self(obs)
        actions = actions.reshape(mean.shape).to(mean.dtype)
        mse = (mean - actions).pow(2).mean()
        nll = -self.log_prob(obs, actions, mean=mean.detach()).mean()
        return mse, nll
