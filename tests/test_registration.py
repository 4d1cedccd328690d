"""Tests of the gymnasium ids ``sb3_draco/...-v0``."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env

import sb3_draco  # noqa: F401  (importing the package registers the ids)
from sb3_draco.envs import ENV_IDS, AuctionConfig, BidderEnv, register_envs
from sb3_draco.envs.observation import FEATURE_INDEX

EXPECTED = {
    "sb3_draco/FirstPriceReverse-v0": (AuctionConfig.paper_fp(), "absolute"),
    "sb3_draco/SecondPriceForward-v0": (AuctionConfig.paper_sp(), "absolute"),
    "sb3_draco/TextbookFirstPrice-v0": (AuctionConfig.textbook_fp(), "shading"),
    "sb3_draco/TextbookSecondPrice-v0": (AuctionConfig.textbook_sp(), "shading"),
}


def test_ids_registered_idempotently() -> None:
    assert set(ENV_IDS) == set(EXPECTED)
    specs = {i: gym.spec(i) for i in EXPECTED}
    register_envs()
    register_envs()
    for env_id, spec in specs.items():
        assert gym.spec(env_id) is spec
        assert spec.max_episode_steps is None  # no TimeLimit: episodes end at game ends


@pytest.mark.parametrize("env_id", sorted(EXPECTED))
def test_make_builds_the_preset(env_id: str) -> None:
    env = gym.make(env_id)
    inner = env.unwrapped
    assert isinstance(inner, BidderEnv)
    config, mode = EXPECTED[env_id]
    assert inner.config == config
    assert inner.action_map.action_mode == mode
    assert inner.seat == 0 and len(inner.opponents) == config.n_bidders - 1
    names = []
    e = env
    while e is not inner:
        names.append(type(e).__name__)
        e = e.env  # type: ignore[attr-defined]
    assert "TimeLimit" not in names


@pytest.mark.parametrize("env_id", sorted(EXPECTED))
def test_checkers_on_registered_ids(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # bounds warnings (constant features, unbounded reserve) are expected
        gym_check_env(gym.make(env_id).unwrapped)
        sb3_check_env(gym.make(env_id).unwrapped)
        gym_check_env(gym.make(env_id, history=4).unwrapped)


def test_kwargs_override_config_fields_and_view_options() -> None:
    env = gym.make("sb3_draco/SecondPriceForward-v0", max_price=8.0, n_bidders=3, history=5, seat=2)
    inner = env.unwrapped
    assert isinstance(inner, BidderEnv)
    assert inner.config.max_price == 8.0 and inner.config.n_bidders == 3
    assert inner.config.mechanism == "second_price"  # the preset is kept
    assert inner.observation_space.shape == (5, len(FEATURE_INDEX)) and inner.seat == 2
    obs, _ = env.reset(seed=0)
    assert obs[-1, FEATURE_INDEX["n_bidders"]] == pytest.approx(1 / 3)
    tb = gym.make("sb3_draco/TextbookFirstPrice-v0", action_mode="absolute", n_bidders=2).unwrapped
    assert isinstance(tb, BidderEnv)
    assert tb.action_map.action_mode == "absolute" and tb.config.textbook
    custom = gym.make("sb3_draco/FirstPriceReverse-v0", config=AuctionConfig.textbook_sp()).unwrapped
    assert isinstance(custom, BidderEnv) and custom.config == AuctionConfig.textbook_sp()
    with pytest.raises(ValueError, match="unknown argument"):
        gym.make("sb3_draco/FirstPriceReverse-v0", max_prize=8.0)


def test_game_length_bounds_episodes_without_time_limit() -> None:
    env = gym.make("sb3_draco/TextbookSecondPrice-v0", game_length=7)
    env.reset(seed=0)
    lengths = []
    steps = 0
    for _ in range(21):
        *_, trunc, info = env.step(env.action_space.sample())
        steps += 1
        if trunc:
            assert "extrinsic_reward" in info and info["game_over"]
            lengths.append(steps)
            steps = 0
            env.reset()
    assert lengths == [7, 7, 7]


def test_sb3_accepts_the_id_string() -> None:
    model = PPO(
        "MlpPolicy", "sb3_draco/TextbookSecondPrice-v0", n_steps=32, batch_size=32, seed=0, device="cpu"
    )
    model.learn(64)
    venv = make_vec_env("sb3_draco/FirstPriceReverse-v0", n_envs=2, seed=0, env_kwargs={"history": 3})
    obs = venv.reset()
    assert isinstance(obs, np.ndarray) and obs.shape == (2, 3, len(FEATURE_INDEX))
    venv.step(np.full((2, 3), 0.5))
