"""Detect NaN/inf and report where it came from. Never clip it silently.

Non-finite numbers in reinforcement learning usually show up far from their cause: a NaN reward becomes a NaN
advantage, then a NaN gradient, then NaN weights, and then the policy emits NaN actions. Each helper here checks
one quantity at the point where it enters the learner. It raises :class:`NonFiniteError` (a ``ValueError``)
with a message that names the source (``"reward from env 1"``, ``"loss value_loss"``, ...), the position of
the first bad entry, and how many entries are bad.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch as th

__all__ = [
    "NonFiniteError",
    "check_finite",
    "check_finite_losses",
    "check_finite_parameters",
    "check_vec_step",
]


class NonFiniteError(ValueError):
    """Raised when a NaN or an infinity is found. The message names the source."""


def _describe(array: np.ndarray, source: str, context: str | None) -> str:
    bad = ~np.isfinite(array)
    n_bad = int(bad.sum())
    where = ""
    value: Any = array
    if array.ndim > 0:
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f" at index {first}"
        value = array[first]
    kinds = []
    if np.isnan(array).any():
        kinds.append("NaN")
    if np.isinf(array).any():
        kinds.append("inf")
    ctx = f" ({context})" if context else ""
    return (
        f"non-finite {'/'.join(kinds)} in {source}{ctx}: {n_bad} of {array.size} entries are not finite, "
        f"first{where} = {value}"
    )


def check_finite(value: Any, source: str, context: str | None = None) -> None:
    """
    Raise :class:`NonFiniteError` if ``value`` holds a NaN or an infinity.

    :param value: a number, a numpy array or a torch tensor. Integer and bool data always pass.
    :param source: what the value is, for the message (e.g. ``"reward from env 0"``)
    :param context: optional extra context (e.g. ``"rollout step 12"``)
    """
    if isinstance(value, th.Tensor):
        if not (value.is_floating_point() or value.is_complex()):
            return
        if bool(th.isfinite(value).all()):
            return
        array = value.detach().cpu().numpy()
    else:
        array = np.asarray(value)
        if not np.issubdtype(array.dtype, np.inexact):
            return
        if np.isfinite(array).all():
            return
    raise NonFiniteError(_describe(np.asarray(array), source, context))


def check_finite_losses(losses: Mapping[str, th.Tensor | float], context: str | None = None) -> None:
    """
    Check several scalar losses at once. The message names the first loss that is not finite.

    :param losses: mapping ``name -> scalar`` (tensor or float)
    :param context: optional extra context (e.g. ``"DRACO2.train, epoch 0, minibatch 3"``)
    """
    for name, loss in losses.items():
        check_finite(loss, f"loss {name}", context)


def check_finite_parameters(module: th.nn.Module, source: str) -> None:
    """
    Check every parameter of a module. The message names the parameter.

    :param module: the module
    :param source: name of the module, for the message
    """
    for name, param in module.named_parameters():
        check_finite(param, f"parameter {source}.{name}")


def check_vec_step(
    observations: Any,
    rewards: np.ndarray,
    infos: list[dict[str, Any]] | tuple[dict[str, Any], ...],
    context: str | None = None,
) -> None:
    """
    Check the outputs of one ``VecEnv.step``: observations, rewards, terminal observations and
    ``info["extrinsic_reward"]``. Each message names the env index.

    :param observations: the (possibly dict) batch of observations
    :param rewards: ``(n_envs,)`` rewards
    :param infos: the per-env info dicts
    :param context: optional extra context (e.g. ``"rollout step 3"``)
    """
    rewards = np.asarray(rewards)
    if not np.isfinite(rewards).all():
        env = int(np.argwhere(~np.isfinite(rewards))[0][0])
        check_finite(rewards[env], f"reward from env {env} (VecEnv.step)", context)
    _check_obs(observations, "observation", context)
    for env, info in enumerate(infos):
        terminal = info.get("terminal_observation")
        if terminal is not None:
            _check_obs(terminal, f"info['terminal_observation'] from env {env}", context)
        extrinsic = info.get("extrinsic_reward")
        if extrinsic is not None:
            check_finite(
                np.asarray(extrinsic, dtype=np.float64), f"info['extrinsic_reward'] from env {env}", context
            )


def _check_obs(observations: Any, source: str, context: str | None) -> None:
    if isinstance(observations, dict):
        for key, value in observations.items():
            _check_obs(value, f"{source}[{key!r}]", context)
        return
    array = np.asarray(observations)
    if not np.issubdtype(array.dtype, np.inexact) or np.isfinite(array).all():
        return
    if source == "observation" and array.ndim > 0:
        env = int(np.argwhere(~np.isfinite(array))[0][0])
        check_finite(array[env], f"observation from env {env} (VecEnv.step)", context)
    check_finite(array, source, context)
