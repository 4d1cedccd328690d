"""Argument checks of DRACO2: every error names the argument, the value given and the allowed range."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from sb3_draco.draco2.presets import preset_settings

__all__ = [
    "apply_preset",
    "check_budget",
    "check_int",
    "check_net_arch",
    "check_number",
    "validate_hyperparameters",
]


def check_number(
    name: str, value: Any, low: float | None = None, high: float | None = None, low_open: bool = False
) -> float:
    """:return: ``value`` as a float, if it is a finite number in ``[low, high]`` (``(low, high]`` if
    ``low_open``); else a ``ValueError`` naming ``name`` and the interval."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r} of type {type(value).__name__}")
    value = float(value)
    lo = "-inf" if low is None else f"{low}"
    hi = "inf" if high is None else f"{high}"
    interval = f"{'(' if low_open else '['}{lo}, {hi}]"
    if not math.isfinite(value) or (low is not None and (value < low or (low_open and value == low))):
        raise ValueError(f"{name} must be in {interval}, got {value}")
    if high is not None and value > high:
        raise ValueError(f"{name} must be in {interval}, got {value}")
    return value


def check_net_arch(net_arch: Any) -> None:
    """``policy_kwargs["net_arch"]``: None, a list of layer sizes, or ``dict(pi=[...], vf=[...])``."""

    def sizes_ok(value: Any) -> bool:
        return isinstance(value, (list, tuple)) and all(
            isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1 for n in value
        )

    if net_arch is None or sizes_ok(net_arch):
        return
    if isinstance(net_arch, dict) and set(net_arch) <= {"pi", "vf"} and all(map(sizes_ok, net_arch.values())):
        return
    raise ValueError(
        "policy_kwargs['net_arch'] must be a list of layer sizes (ints >= 1, e.g. [64, 64]) or a dict "
        f"{{'pi': [...], 'vf': [...]}} of such lists, got {net_arch!r}"
    )


def check_int(name: str, value: Any, low: int) -> int:
    """:return: ``value``, if it is an int >= ``low``; else a ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an int >= {low}, got {value!r} of type {type(value).__name__}")
    if value < low:
        raise ValueError(f"{name} must be an int >= {low}, got {value}")
    return int(value)


def validate_hyperparameters(**kw: Any) -> None:
    """Check DRACO2's numeric constructor arguments; each error names the argument and its allowed range."""
    check_int("n_steps", kw["n_steps"], 1)
    if kw["batch_size"] is not None:
        check_int("batch_size", kw["batch_size"], 1)
    check_int("n_epochs", kw["n_epochs"], 1)
    check_number("gae_lambda", kw["gae_lambda"], 0.0, 1.0)
    check_number("avg_reward_rate", kw["avg_reward_rate"], 0.0, 1.0, low_open=True)
    check_number("ent_coef", kw["ent_coef"], low=0.0)
    check_number("vf_coef", kw["vf_coef"], low=0.0)
    check_number("max_grad_norm", kw["max_grad_norm"], low=0.0, low_open=True)
    if kw["clip_range"] is not None:
        check_number("clip_range", kw["clip_range"], 0.0, 1.0, low_open=True)
    check_number("xi", kw["xi"], 0.0, 1.0)
    if kw["extrinsic_weight"] is not None:
        check_number("extrinsic_weight", kw["extrinsic_weight"], low=0.0)
    check_number("curiosity_coef", kw["curiosity_coef"], low=0.0)
    check_number("curiosity_learning_rate", kw["curiosity_learning_rate"], low=0.0)
    check_number("credit_learning_rate", kw["credit_learning_rate"], low=0.0)
    check_int("nu", kw["nu"], 1)
    check_int("credit_n_updates", kw["credit_n_updates"], 1)
    check_int("credit_batch_size", kw["credit_batch_size"], 1)
    check_int("credit_buffer_size", kw["credit_buffer_size"], 0)
    check_number("eta_c", kw["eta_c"], low=0.0, low_open=True)
    check_int("fsp_buffer_size", kw["fsp_buffer_size"], 1)
    check_int("fsp_batch_size", kw["fsp_batch_size"], 1)
    check_int("fsp_gradient_steps", kw["fsp_gradient_steps"], 1)
    check_number("fsp_learning_rate", kw["fsp_learning_rate"], low=0.0, low_open=True)


def apply_preset(name: str, given: dict[str, Any], defaults: Mapping[str, Any]) -> dict[str, Any]:
    """``given`` (the constructor's values of the preset's arguments) with the preset's values wherever the
    caller left the default; a preset's keyword dict (``curiosity_kwargs``) goes under the caller's."""
    settings = preset_settings(name)
    if set(settings) != set(given):
        raise AssertionError(
            f"preset {name!r} sets {sorted(settings)}, the constructor passes {sorted(given)}"
        )
    out = {}
    for key, value in given.items():
        if isinstance(settings[key], dict):
            out[key] = {**settings[key], **(value or {})}
        else:
            out[key] = settings[key] if value == defaults[key] else value
    return out


def check_budget(total_timesteps: Any) -> None:
    """``learn(total_timesteps)``: a finite number of env steps >= 1."""
    if (
        isinstance(total_timesteps, bool)
        or not isinstance(total_timesteps, (int, np.integer, float, np.floating))
        or not math.isfinite(total_timesteps)
        or total_timesteps < 1
    ):
        raise ValueError(f"total_timesteps must be a number >= 1 (env steps), got {total_timesteps!r}")
