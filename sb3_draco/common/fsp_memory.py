"""Reservoir memory for fictitious self-play: a uniform sample of every (state, action) pair ever offered.

Fictitious play needs the *average* of a player's past behaviour, not its recent behaviour, so the supervised
memory of FSP is a reservoir (Vitter's algorithm R, as in Heinrich & Silver's NFSP) rather than a FIFO window:
after ``n`` pairs were offered, each of them is in the memory with probability ``capacity / n``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch as th

from sb3_draco.common.nan_guard import check_finite

__all__ = ["ReservoirBuffer"]


def _positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {value!r} ({type(value).__name__})")
    if value < 1:
        raise ValueError(f"{name} must be >= 1, got {value}")
    return int(value)


class ReservoirBuffer:
    """
    Uniform reservoir sample (algorithm R) of (observation, action) pairs over the whole past.

    The first ``capacity`` pairs fill the memory; pair number ``n`` (0-based) after that replaces a uniformly
    chosen slot with probability ``capacity / (n + 1)``. Data is kept as float32 numpy arrays on the CPU.

    :param capacity: maximum number of pairs kept (>= 1)
    :param obs_shape: shape of one observation (an int is read as ``(obs_shape,)``)
    :param action_dim: size of one (flat) action (>= 1)
    :param seed: seed of the buffer's numpy ``Generator`` (replacement draws and minibatch sampling)
    """

    def __init__(
        self,
        capacity: int,
        obs_shape: int | Sequence[int],
        action_dim: int,
        seed: int | None = None,
    ) -> None:
        self.capacity = _positive_int(capacity, "capacity")
        shape = (obs_shape,) if isinstance(obs_shape, (int, np.integer)) else tuple(obs_shape)
        self.obs_shape: tuple[int, ...] = tuple(_positive_int(s, "obs_shape entry") for s in shape)
        self.action_dim = _positive_int(action_dim, "action_dim")
        self.rng = np.random.default_rng(seed)
        self.observations = np.zeros((self.capacity, *self.obs_shape), dtype=np.float32)
        self.actions = np.zeros((self.capacity, self.action_dim), dtype=np.float32)
        self.n_seen = 0

    def __len__(self) -> int:
        return min(self.n_seen, self.capacity)

    def __repr__(self) -> str:
        return (
            f"ReservoirBuffer(capacity={self.capacity}, obs_shape={self.obs_shape}, "
            f"action_dim={self.action_dim}, len={len(self)}, n_seen={self.n_seen})"
        )

    def _validated(self, obs_batch: Any, actions_batch: Any) -> tuple[np.ndarray, np.ndarray]:
        obs = np.asarray(obs_batch, dtype=np.float32)
        actions = np.asarray(actions_batch, dtype=np.float32)
        if obs.shape[1:] != self.obs_shape:
            raise ValueError(
                f"obs_batch must have shape (batch, *{self.obs_shape}), got {obs.shape}"
                if obs.ndim > 0
                else f"obs_batch must be a batch of observations of shape {self.obs_shape}, got a scalar"
            )
        if actions.ndim == 1 and self.action_dim == 1:
            actions = actions[:, None]
        if actions.ndim != 2 or actions.shape[1] != self.action_dim:
            raise ValueError(f"actions_batch must have shape (batch, {self.action_dim}), got {actions.shape}")
        if actions.shape[0] != obs.shape[0]:
            raise ValueError(
                f"obs_batch and actions_batch must have the same batch size, got {obs.shape[0]} and "
                f"{actions.shape[0]}"
            )
        check_finite(obs, "ReservoirBuffer.add obs_batch")
        check_finite(actions, "ReservoirBuffer.add actions_batch")
        return obs, actions

    def add(self, obs_batch: np.ndarray, actions_batch: np.ndarray) -> None:
        """
        Offer a batch of pairs, in row order (row ``i`` is offered before row ``i + 1``).

        :param obs_batch: observations, shape ``(batch, *obs_shape)``
        :param actions_batch: actions, shape ``(batch, action_dim)``
        :raises ValueError: on a shape mismatch or a NaN/inf entry
        """
        obs, actions = self._validated(obs_batch, actions_batch)
        batch = obs.shape[0]
        if batch == 0:
            return
        # 0-based global index of every offered row.
        index = self.n_seen + np.arange(batch, dtype=np.int64)
        slots = np.full(batch, -1, dtype=np.int64)
        filling = index < self.capacity
        slots[filling] = index[filling]
        late = ~filling
        if late.any():
            # Algorithm R: row n draws j uniformly in [0, n]; it enters slot j iff j < capacity. The draw does
            # not depend on the buffer's contents, so drawing all of them at once is the sequential algorithm.
            draws = self.rng.integers(0, index[late] + 1)
            slots[late] = np.where(draws < self.capacity, draws, -1)
        keep = slots >= 0
        rows = np.flatnonzero(keep)
        # A slot hit twice in one batch keeps the later row, as the sequential algorithm would.
        reversed_slots = slots[rows][::-1]
        _, first_in_reversed = np.unique(reversed_slots, return_index=True)
        winners = rows[::-1][first_in_reversed]
        self.observations[slots[winners]] = obs[winners]
        self.actions[slots[winners]] = actions[winners]
        self.n_seen += batch

    def sample(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """
        Draw a minibatch uniformly, with replacement, from the stored pairs.

        :param batch_size: number of pairs (>= 1)
        :return: ``(obs, actions)`` copies, shapes ``(batch_size, *obs_shape)`` and ``(batch_size, action_dim)``
        :raises RuntimeError: if the buffer is empty
        """
        batch_size = _positive_int(batch_size, "batch_size")
        if len(self) == 0:
            raise RuntimeError("ReservoirBuffer.sample: the buffer is empty; add pairs before sampling")
        idx = self.rng.integers(0, len(self), size=batch_size)
        return self.observations[idx].copy(), self.actions[idx].copy()

    def state_dict(self) -> dict[str, Any]:
        """
        Everything needed to restore the buffer exactly, including its random generator.

        Only torch tensors and Python primitives are used, so the result can go through
        ``torch.load(..., weights_only=True)`` (which SB3 uses to load a saved model).
        """
        size = len(self)
        return {
            "capacity": self.capacity,
            "obs_shape": list(self.obs_shape),
            "action_dim": self.action_dim,
            "n_seen": self.n_seen,
            "observations": th.from_numpy(self.observations[:size].copy()),
            "actions": th.from_numpy(self.actions[:size].copy()),
            "rng_state": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """
        Restore a state produced by :meth:`state_dict` (the capacity and shapes must match).

        :param state: the saved state
        :raises ValueError: if the saved capacity or shapes differ from this buffer's
        """
        for key, mine in (
            ("capacity", self.capacity),
            ("obs_shape", list(self.obs_shape)),
            ("action_dim", self.action_dim),
        ):
            theirs = list(state[key]) if key == "obs_shape" else int(state[key])
            if theirs != mine:
                raise ValueError(
                    f"ReservoirBuffer.load_state_dict: saved {key}={theirs} but this buffer has {mine}"
                )
        observations = np.asarray(
            state["observations"].cpu().numpy()
            if isinstance(state["observations"], th.Tensor)
            else state["observations"],
            dtype=np.float32,
        )
        actions = np.asarray(
            state["actions"].cpu().numpy() if isinstance(state["actions"], th.Tensor) else state["actions"],
            dtype=np.float32,
        )
        n_seen = int(state["n_seen"])
        size = min(n_seen, self.capacity)
        if observations.shape != (size, *self.obs_shape) or actions.shape != (size, self.action_dim):
            raise ValueError(
                f"ReservoirBuffer.load_state_dict: n_seen={n_seen} implies {size} stored pairs, but the saved "
                f"arrays have shapes {observations.shape} and {actions.shape}"
            )
        self.observations[:] = 0.0
        self.actions[:] = 0.0
        self.observations[:size] = observations
        self.actions[:size] = actions
        self.n_seen = n_seen
        self.rng.bit_generator.state = dict(state["rng_state"])
