"""Named settings of DRACO2: ``DRACO2(policy, env, preset=NAME)``.

A preset sets the arguments it names, except those the caller gave with a value other than their default; a
keyword dict of the preset (``curiosity_kwargs``) is merged under the caller's.
``docs/draco2.md`` ("Defaults and the paper's settings") says what each preset is and why the defaults differ.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["PRESETS", "preset_settings"]

#: Preset name -> the constructor arguments it sets.
PRESETS: Mapping[str, Mapping[str, Any]] = {
    # The paper's FSP schedule as the original code runs it (eta = 256 / (256 + t), t in game steps), the
    # paper's curiosity term (L_f itself, no error baseline) and one update per 64 steps of every game.
    "paper": {
        "n_steps": 64,
        "eta_schedule": "harmonic",
        "eta_c": 256.0,
        "curiosity_kwargs": {"error_baseline": False},
    },
}


def preset_settings(name: str) -> dict[str, Any]:
    """
    The arguments a preset sets.

    :param name: a key of :data:`PRESETS`
    :raises ValueError: for an unknown name (the message lists the valid ones)
    """
    if not isinstance(name, str) or name not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)} (or None for the defaults), got {name!r}")
    return dict(PRESETS[name])
