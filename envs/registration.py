"""Gymnasium ids of the auction views: ``gymnasium.make("sb3_draco/<Name>-v0", **kwargs)``.

Every id builds a :class:`~sb3_draco.envs.bidder_env.BidderEnv` (one learning seat, scripted opponents by
default) on a preset of :class:`~sb3_draco.envs.config.AuctionConfig`. ``kwargs`` are ``BidderEnv`` options
(``seat``, ``opponents``, ``reward_mode``, ``history``, ``action_mode``, ...) or ``AuctionConfig`` fields
(``n_bidders=3``, ``max_price=8.0``, ...), applied on top of the preset; ``config=`` replaces the preset.
No ``TimeLimit`` is added: episodes end at the seat's game ends by themselves.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from sb3_draco.envs.bidder_env import BidderEnv
from sb3_draco.envs.config import AuctionConfig

__all__ = ["ENV_IDS", "make_registered_env", "register_envs"]

#: id -> (AuctionConfig preset, default view options)
ENV_IDS: dict[str, tuple[str, dict[str, Any]]] = {
    "sb3_draco/FirstPriceReverse-v0": ("paper_fp", {}),
    "sb3_draco/SecondPriceForward-v0": ("paper_sp", {}),
    "sb3_draco/TextbookFirstPrice-v0": ("textbook_fp", {"action_mode": "shading"}),
    "sb3_draco/TextbookSecondPrice-v0": ("textbook_sp", {"action_mode": "shading"}),
}


def make_registered_env(preset: str, config: AuctionConfig | None = None, **kwargs: Any) -> BidderEnv:
    """
    Entry point of the registered ids: a ``BidderEnv`` on an ``AuctionConfig`` preset.

    :param preset: name of an ``AuctionConfig`` preset classmethod (``"paper_fp"``, ``"textbook_sp"``, ...)
    :param config: a configuration replacing the preset
    :param kwargs: ``BidderEnv`` options and ``AuctionConfig`` field overrides
    """
    if config is None:
        factory = getattr(AuctionConfig, preset, None)
        if factory is None or not callable(factory):
            raise ValueError(
                f"make_registered_env: preset={preset!r} is invalid: must be an AuctionConfig preset"
            )
        config = factory()
    return BidderEnv(config=config, **kwargs)


def register_envs() -> None:
    """Register the ids of :data:`ENV_IDS` with gymnasium (idempotent)."""
    for env_id, (preset, options) in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="sb3_draco.envs.registration:make_registered_env",
            kwargs={"preset": preset, **options},
            max_episode_steps=None,
            nondeterministic=False,
        )
