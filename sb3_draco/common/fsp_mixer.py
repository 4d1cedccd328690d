"""Fictitious self-play mixing: the choice psi / zeta, psi's memory and its supervised step.

The RL best response is called zeta (the paper's notation), the average ("behavioural") policy psi
(:class:`~sb3_draco.common.fsp_psi.BehaviourNetwork`). At each of its decisions ``t`` the learner plays zeta
with probability ``eta_t`` and a sample of psi otherwise (the stochastic choice of the original code, D11); psi
is fitted by supervised learning to a reservoir of past (observation, action) pairs; the RL update is corrected
for the actions psi played (:func:`~sb3_draco.common.fsp_correction.correct_advantages`). See ``docs/fsp.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
import torch as th
from torch import nn

from sb3_draco.common.fsp_correction import check_choice
from sb3_draco.common.fsp_memory import ReservoirBuffer
from sb3_draco.common.fsp_psi import BehaviourNetwork
from sb3_draco.common.fsp_schedules import EtaSchedule, make_eta_schedule
from sb3_draco.common.nan_guard import NonFiniteError, check_finite

__all__ = ["FSP_SL_TARGETS", "FSPChoice", "FSPMixer", "FSPModule"]

#: Which (observation, action) pairs go to the supervised memory, see :class:`FSPMixer`.
FSP_SL_TARGETS = ("best_response", "played", "both", "nfsp")


class FSPChoice(NamedTuple):
    """Result of :meth:`FSPMixer.choose_torch` (all tensors on psi's device)."""

    played: th.Tensor
    """actions played, ``(batch, action_dim)``"""
    is_best_response: th.Tensor
    """bool ``(batch,)``: the row played zeta"""
    eta: th.Tensor
    """float32 ``(batch,)``: the mixing probability each row used"""


class FSPMixer:
    """
    Fictitious self-play: psi (average policy), its optimiser and reservoir memory, and the schedule eta_t.

    ``state_dict()`` holds psi's parameters, the optimiser state, the memory (unless ``save_memory=False``),
    the counters and the generator state, all in a form ``torch.load(weights_only=True)`` accepts.
    :meth:`as_module` wraps the mixer into an ``nn.Module`` (psi as submodule, the rest as extra state) so
    that an SB3 policy saves and loads it with its own ``state_dict``.

    Which pairs are stored (``sl_targets``):

    * ``"best_response"`` (default): ``(s, zeta)`` at *every* decision, whether zeta was played or not. The
      reservoir is then a uniform sample over time of the best responses, so psi is fictitious play's average
      ``(1/t) sum_k BR_k`` whatever eta is;
    * ``"played"``: ``(s, a)`` with the played action ``a`` (the paper's Alg. 1). With a decaying eta this
      averages past *mixtures*; psi's effective step towards a new best response is ``eta_t / t``, which sums
      to a finite value for ``1/t`` and ``c/(c+t)``, so psi can freeze before fictitious play converges;
    * ``"both"``: ``(s, a)`` and ``(s, zeta)``, two pairs per decision (the original code, D12);
    * ``"nfsp"``: ``(s, zeta)`` only where zeta was played (NFSP's rule; exact for a constant eta).

    :param obs_shape: shape of one observation (flattened for psi)
    :param action_dim: size of the (flat) action
    :param eta: the schedule, see :func:`~sb3_draco.common.fsp_schedules.make_eta_schedule`
    :param eta_c: constant of the harmonic schedule
    :param sl_targets: which pairs go to the memory (see above)
    :param memory_size: reservoir capacity
    :param psi_net_arch: hidden layers of psi's mean network
    :param psi_activation_fn: activation of psi's mean network
    :param psi_learning_rate: learning rate of psi's optimiser
    :param psi_optimizer_class: optimiser of psi
    :param psi_optimizer_kwargs: extra optimiser arguments
    :param psi_log_std_init: initial log std of psi (one float, or one per action dimension)
    :param psi_mean_init: psi's initial mean action (one float, or one per action dimension), e.g. the centre of
        the action Box, where the RL policy starts too
    :param learn_psi_std: fit psi's std (else it stays at ``exp(psi_log_std_init)``)
    :param save_memory: include the reservoir in ``state_dict()``
    :param seed: seed of psi's initial weights, the choice / psi-noise generator and the memory. None: psi's
        initialisation, the choice and psi's noise use torch's global generator and the memory's seed is drawn
        from it, so ``torch.manual_seed`` (SB3's ``set_random_seed``) makes a run reproducible
    """

    def __init__(
        self,
        obs_shape: int | Sequence[int],
        action_dim: int,
        eta: str | float | EtaSchedule | Callable[[int], float] = "harmonic",
        eta_c: float = 256.0,
        sl_targets: str = "best_response",
        memory_size: int = 20_000,
        psi_net_arch: Sequence[int] = (64, 64),
        psi_activation_fn: type[nn.Module] = nn.ReLU,
        psi_learning_rate: float = 1e-3,
        psi_optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        psi_optimizer_kwargs: dict[str, Any] | None = None,
        psi_log_std_init: float | Sequence[float] = 0.0,
        psi_mean_init: float | Sequence[float] = 0.0,
        learn_psi_std: bool = True,
        save_memory: bool = True,
        seed: int | None = None,
    ) -> None:
        shape = (obs_shape,) if isinstance(obs_shape, (int, np.integer)) else tuple(obs_shape)
        self.obs_shape: tuple[int, ...] = tuple(int(s) for s in shape)
        self.obs_dim = int(np.prod(self.obs_shape))
        self.action_dim = int(action_dim)
        self.schedule = make_eta_schedule(eta, c=eta_c)
        self.sl_targets = check_choice(sl_targets, FSP_SL_TARGETS, "sl_targets")
        if isinstance(psi_learning_rate, bool) or not (
            isinstance(psi_learning_rate, (int, float))
            and math.isfinite(psi_learning_rate)
            and psi_learning_rate > 0
        ):
            raise ValueError(f"psi_learning_rate must be a finite number > 0, got {psi_learning_rate!r}")
        with th.random.fork_rng(devices=[], enabled=seed is not None):
            # With a seed, psi's initial weights come from it too (without touching the global generator).
            if seed is not None:
                th.manual_seed(int(seed))
            self.psi = BehaviourNetwork(
                self.obs_dim,
                self.action_dim,
                net_arch=psi_net_arch,
                activation_fn=psi_activation_fn,
                log_std_init=psi_log_std_init,
                learn_std=learn_psi_std,
                mean_init=psi_mean_init,
            )
        # Adam as one fused kernel per step: psi is small, so stepping it tensor by tensor costs more.
        self.psi_optimizer = psi_optimizer_class(
            self.psi.parameters(),
            lr=psi_learning_rate,
            **(psi_optimizer_kwargs or ({"fused": True} if psi_optimizer_class is th.optim.Adam else {})),
        )  # type: ignore[call-arg]
        self.save_memory = bool(save_memory)
        if seed is None:
            self._generator: th.Generator | None = None
            memory_seed = int(th.randint(0, 2**62, (1,)).item())
        else:
            self._generator = th.Generator().manual_seed(int(seed))
            memory_seed = int(seed)
        self.memory = ReservoirBuffer(memory_size, (self.obs_dim,), self.action_dim, seed=memory_seed)
        # choose() with t=None is one step of every game in its batch: t counts those steps (game time), so
        # that eta at game step t is the same for one game as for many parallel games.
        self.num_steps = 0
        self.num_decisions = 0  # rows decided by those calls, summed over the games
        self.num_best_responses = 0  # how many of them played zeta
        self.num_sl_steps = 0  # supervised gradient steps of psi

    # -- helpers ---------------------------------------------------------------------------------------------
    @property
    def device(self) -> th.device:
        return self.psi.log_std.device

    def _as_tensor(self, value: Any, name: str) -> th.Tensor:
        tensor = value if isinstance(value, th.Tensor) else th.as_tensor(np.asarray(value, dtype=np.float32))
        tensor = tensor.to(self.device, dtype=th.float32)
        check_finite(tensor, name)
        return tensor

    def _flat_obs(self, obs: Any) -> th.Tensor:
        tensor = self._as_tensor(obs, "FSP observations")
        if tensor.ndim == 0 or int(np.prod(tensor.shape[1:])) != self.obs_dim:
            raise ValueError(
                f"obs must be a batch of observations of shape {self.obs_shape} (or flattened {self.obs_dim}), "
                f"got shape {tuple(tensor.shape)}"
            )
        return tensor.reshape(tensor.shape[0], self.obs_dim)

    def _flat_actions(self, actions: Any, batch: int, name: str) -> th.Tensor:
        tensor = self._as_tensor(actions, name)
        if tensor.numel() != batch * self.action_dim:
            raise ValueError(
                f"{name} must have shape ({batch}, {self.action_dim}), got {tuple(tensor.shape)}"
            )
        return tensor.reshape(batch, self.action_dim)

    @property
    def generator(self) -> th.Generator | None:
        """The mixer's own CPU generator (None: torch's global generator is used)."""
        return self._generator

    def eta_at(self, t: int) -> float:
        """:return: ``eta_t``, the probability of playing zeta at decision ``t >= 1``"""
        return self.schedule(t)

    @property
    def current_eta(self) -> float:
        """eta of the latest game step (of the first one before any step)."""
        return self.schedule(max(self.num_steps, 1))

    # -- acting ----------------------------------------------------------------------------------------------
    def choose_torch(
        self,
        obs: th.Tensor,
        br_actions: th.Tensor,
        t: int | np.ndarray | None = None,
        deterministic: bool = False,
    ) -> FSPChoice:
        """
        Torch version of :meth:`choose` (no gradient flows through the choice).

        :param obs: observations ``(batch, *obs_shape)``
        :param br_actions: zeta, the RL best response, ``(batch, action_dim)``
        :param t: decision index per row (int or ``(batch,)`` array, >= 1). None: the rows are one step of
            ``batch`` parallel games, all at game step ``num_steps + 1``, and the counters advance; otherwise
            they do not
        :param deterministic: psi plays its mean instead of a sample (the choice itself stays random)
        :return: played actions, the bool mask of zeta rows and the eta of each row
        """
        with th.no_grad():
            obs_flat = self._flat_obs(obs)
            batch = obs_flat.shape[0]
            zeta = self._flat_actions(br_actions, batch, "br_actions (RL best response zeta)")
            if t is None:
                t_rows = np.full(batch, self.num_steps + 1, dtype=np.int64)
            else:
                t_rows = np.broadcast_to(np.asarray(t), (batch,))
            eta = self.schedule.values(t_rows)
            coin = th.rand(batch, generator=self._generator, dtype=th.float64).numpy()
            is_br_np = coin < eta
            is_br = th.as_tensor(is_br_np, device=self.device)
            played = zeta.clone()
            # psi runs only on the rows it plays (with eta near 1, a few of them).
            psi_rows = th.as_tensor(np.flatnonzero(~is_br_np), device=self.device)
            if psi_rows.numel():
                psi_actions = self.psi.sample(
                    obs_flat[psi_rows], generator=self._generator, deterministic=deterministic
                )
                check_finite(psi_actions, "FSP behaviour network psi output")
                played[psi_rows] = psi_actions.to(played.dtype)
            if t is None:
                self.num_steps += 1
                self.num_decisions += batch
                self.num_best_responses += int(is_br_np.sum())
        return FSPChoice(played, is_br, th.as_tensor(eta, dtype=th.float32, device=self.device))

    def choose(
        self,
        obs: np.ndarray,
        br_actions: np.ndarray,
        t: int | np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """
        Play zeta with probability ``eta_t``, a sample of psi otherwise, independently per row.

        :param obs: observations ``(batch, *obs_shape)``
        :param br_actions: zeta, ``(batch, action_dim)``
        :param t: decision index per row (>= 1); None: the mixer's own game-step counter (advanced by one)
        :param deterministic: psi plays its mean
        :return: ``(played_actions (batch, action_dim) float32, is_best_response (batch,) bool)``
        """
        choice = self.choose_torch(obs, br_actions, t=t, deterministic=deterministic)  # type: ignore[arg-type]
        return choice.played.cpu().numpy(), choice.is_best_response.cpu().numpy()

    def psi_log_prob(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """:return: ``log psi(a | s)``, shape ``(batch,)``"""
        obs_flat = self._flat_obs(obs)
        return self.psi.log_prob(obs_flat, self._flat_actions(actions, obs_flat.shape[0], "actions"))

    def mixture_log_prob(
        self, log_pi: th.Tensor, obs: th.Tensor, actions: th.Tensor, eta: th.Tensor | float
    ) -> th.Tensor:
        """
        Log-density of the behaviour mixture ``mu(a|s) = eta pi(a|s) + (1 - eta) psi(a|s)``.

        :param log_pi: ``log pi(a | s)`` of the RL policy, ``(batch,)``
        :param obs: observations
        :param actions: the actions ``a``
        :param eta: mixing probability, scalar or ``(batch,)``
        :return: ``log mu(a | s)``, ``(batch,)``
        """
        log_psi = self.psi_log_prob(obs, actions).to(log_pi.dtype)
        eta_t = th.as_tensor(eta, dtype=th.float64, device=log_pi.device)
        log_eta = th.log(eta_t).to(log_pi.dtype)
        log_one_minus = th.log1p(-eta_t).to(log_pi.dtype)
        return th.logaddexp(log_eta + log_pi, log_one_minus + log_psi)

    # -- learning --------------------------------------------------------------------------------------------
    def observe(
        self,
        obs: np.ndarray,
        played_actions: np.ndarray,
        is_best_response: np.ndarray,
        br_actions: np.ndarray | None = None,
    ) -> int:
        """
        Offer the decisions of one batch to the supervised memory, according to ``sl_targets``.

        :param obs: observations ``(batch, *obs_shape)``
        :param played_actions: the actions played ``(batch, action_dim)``
        :param is_best_response: bool ``(batch,)``, the row played zeta
        :param br_actions: zeta for every row (required by ``"best_response"`` and ``"both"``)
        :return: the number of pairs offered to the reservoir
        """
        obs_np = self._flat_obs(obs).cpu().numpy()
        batch = obs_np.shape[0]
        played = self._flat_actions(played_actions, batch, "played_actions").cpu().numpy()
        is_br = np.asarray(is_best_response)
        if is_br.dtype != np.bool_ or is_br.shape != (batch,):
            raise ValueError(
                f"is_best_response must be a bool array of shape ({batch},), got dtype {is_br.dtype} shape {is_br.shape}"
            )
        zeta: np.ndarray | None = None
        if self.sl_targets in ("best_response", "both"):
            if br_actions is None:
                raise ValueError(
                    f"br_actions (zeta of every row) is required with sl_targets={self.sl_targets!r}"
                )
            zeta = self._flat_actions(br_actions, batch, "br_actions").cpu().numpy()
        if self.sl_targets == "best_response":
            assert zeta is not None
            obs_in, act_in = obs_np, zeta
        elif self.sl_targets == "played":
            obs_in, act_in = obs_np, played
        elif self.sl_targets == "both":
            assert zeta is not None
            # Interleave so that each decision's two pairs are offered together.
            obs_in = np.repeat(obs_np, 2, axis=0)
            act_in = np.stack([played, zeta], axis=1).reshape(2 * batch, self.action_dim)
        else:
            obs_in, act_in = obs_np[is_br], played[is_br]
        self.memory.add(obs_in, act_in)
        return int(obs_in.shape[0])

    def train(self, n_steps: int = 32, batch_size: int = 128) -> float:
        """
        Supervised steps of psi on minibatches drawn uniformly (with replacement) from the memory.

        :param n_steps: number of gradient steps (>= 1)
        :param batch_size: minibatch size (>= 1)
        :return: mean squared error of psi's mean over the steps (before each step)
        :raises RuntimeError: if the memory is empty
        :raises NonFiniteError: if a loss is NaN/inf
        """
        for name, value in (("n_steps", n_steps), ("batch_size", batch_size)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        if len(self.memory) == 0:
            raise RuntimeError("FSPMixer.train: the supervised memory is empty; call observe() first")
        total = 0.0
        for step in range(int(n_steps)):
            obs_np, act_np = self.memory.sample(int(batch_size))
            obs = th.as_tensor(obs_np, device=self.device)
            actions = th.as_tensor(act_np, device=self.device)
            mse, nll = self.psi.losses(obs, actions)
            loss = mse + nll if self.psi.learn_std else mse
            if not bool(th.isfinite(loss)):
                raise NonFiniteError(
                    f"non-finite FSP supervised loss of the behaviour network psi (mse={mse.item()}, "
                    f"nll={nll.item()}) at SL step {step} of this call ({self.num_sl_steps} earlier steps); "
                    "check the observations/actions stored in the memory and psi_learning_rate"
                )
            self.psi_optimizer.zero_grad()
            loss.backward()
            self.psi_optimizer.step()
            total += float(mse.item())
            self.num_sl_steps += 1
        # Drop psi's gradients: psi is a submodule of the SB3 policy, whose clip_grad_norm_ would count them.
        self.psi_optimizer.zero_grad(set_to_none=True)
        return total / int(n_steps)

    # -- state -----------------------------------------------------------------------------------------------
    def to(self, device: th.device | str) -> FSPMixer:
        """Move psi (and with it its optimiser's future state) to ``device``; returns self."""
        self.psi.to(device)
        return self

    def extra_state(self) -> dict[str, Any]:
        """Everything but psi's parameters: counters, optimiser, memory, generator."""
        return {
            "version": 1,
            "num_steps": self.num_steps,
            "num_decisions": self.num_decisions,
            "num_best_responses": self.num_best_responses,
            "num_sl_steps": self.num_sl_steps,
            "psi_optimizer": self.psi_optimizer.state_dict(),
            "memory": self.memory.state_dict() if self.save_memory else None,
            "generator": None if self._generator is None else self._generator.get_state(),
        }

    def load_extra_state(self, state: Any) -> None:
        """Restore what :meth:`extra_state` returned."""
        if not isinstance(state, dict) or state.get("version") != 1:
            raise ValueError("FSPMixer: unrecognised saved state (expected a dict with version 1)")
        # A state without the step counter came from one game per step, where steps and decisions agree.
        self.num_steps = int(state["num_steps"] if "num_steps" in state else state["num_decisions"])
        self.num_decisions = int(state["num_decisions"])
        self.num_best_responses = int(state["num_best_responses"])
        self.num_sl_steps = int(state["num_sl_steps"])
        self.psi_optimizer.load_state_dict(state["psi_optimizer"])
        if state["memory"] is not None:
            self.memory.load_state_dict(state["memory"])
        if state["generator"] is not None and self._generator is not None:
            self._generator.set_state(state["generator"].cpu())

    def state_dict(self) -> dict[str, Any]:
        """:return: ``{"psi": psi's state dict, "extra": extra_state()}``"""
        return {"psi": self.psi.state_dict(), "extra": self.extra_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (psi's architecture and the memory size must match)."""
        self.psi.load_state_dict(state["psi"])
        self.load_extra_state(state["extra"])

    def as_module(self) -> FSPModule:
        """:return: an ``nn.Module`` view of the mixer, to be registered as a submodule of a policy"""
        return FSPModule(self)


class FSPModule(nn.Module):
    """
    An ``nn.Module`` carrying an :class:`FSPMixer`: psi is its submodule, the rest of the mixer's state is its
    extra state (``get_extra_state``), so ``state_dict``/``load_state_dict``/``.to(device)`` of a parent module
    (an SB3 policy) cover the whole mixer. The mixer itself is a plain attribute, ``module.mixer``.

    :param mixer: the mixer
    """

    def __init__(self, mixer: FSPMixer) -> None:
        super().__init__()
        self.psi = mixer.psi
        self.mixer = mixer

    def get_extra_state(self) -> dict[str, Any]:
        return self.mixer.extra_state()

    def set_extra_state(self, state: Any) -> None:
        self.mixer.load_extra_state(state)
