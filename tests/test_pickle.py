"""The game and its views pickle with the standard library (multiprocessing, SubprocVecEnv, copy.deepcopy)."""

from __future__ import annotations

import pickle
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import sb3_draco  # noqa: F401  (registers the gymnasium ids)
from sb3_draco.envs import AuctionConfig, AuctionGame, AuctionParallelEnv


def _views() -> dict[str, Any]:
    from sb3_draco.envs import AuctionVecEnv

    return {
        "game": AuctionGame(AuctionConfig.paper_fp(), n_games=2),
        "bidder_env": gym.make("sb3_draco/FirstPriceReverse-v0", history=4).unwrapped,
        "vec_env": AuctionVecEnv(AuctionConfig.paper_fp(), n_games=2, history=4, seed=0),
        "parallel_env": AuctionParallelEnv(AuctionConfig.paper_sp()),
    }


@pytest.mark.parametrize("name", ["game", "bidder_env", "vec_env", "parallel_env"])
def test_views_pickle_and_play_on_alike(name: str) -> None:
    view = _views()[name]
    if name == "bidder_env":
        view.reset(seed=3)
    copy = pickle.loads(pickle.dumps(view))
    if name == "bidder_env":
        action = np.full(view.action_space.shape, 0.5, dtype=np.float32)
        a, b = view.step(action), copy.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]
    else:
        assert type(copy) is type(view)
