"""Text rendering of the views: ``render_mode="human"`` prints one line per step, ``"ansi"`` returns it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sb3_draco  # noqa: F401  (registers the gymnasium ids)
from sb3_draco.envs import AuctionConfig, AuctionParallelEnv, BidderEnv


def test_bidder_env_prints_one_line_per_step(capsys: pytest.CaptureFixture[str]) -> None:
    env = gym.make("sb3_draco/FirstPriceReverse-v0", render_mode="human")
    assert env.unwrapped.render_mode == "human"
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.full(env.action_space.shape, 0.5, dtype=np.float32))
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3 and all(line.startswith("seat 0 | step ") for line in lines)
    assert all("payoff" in line and "reserve" in line for line in lines)
    assert env.render() is None  # human: printed at every step already


def test_ansi_returns_the_line_and_none_renders_nothing(capsys: pytest.CaptureFixture[str]) -> None:
    env = BidderEnv(AuctionConfig.paper_fp(), render_mode="ansi", seed=0)
    env.reset(seed=0)
    assert env.render() == "seat 0 | step 0/150 | reserve 20 | no step yet"
    env.step(np.full(env.action_space.shape, 0.5, dtype=np.float32))
    line = env.render()
    assert isinstance(line, str) and line.startswith("seat 0 | step 1/150 | reserve ") and "bid " in line
    quiet = BidderEnv(AuctionConfig.paper_fp(), seed=0)
    quiet.reset(seed=0)
    quiet.step(np.zeros(quiet.action_space.shape, dtype=np.float32))
    assert quiet.render() is None and capsys.readouterr().out == ""


def test_vec_env_and_parallel_env(capsys: pytest.CaptureFixture[str]) -> None:
    from sb3_draco.envs import AuctionVecEnv

    vec = AuctionVecEnv(AuctionConfig.paper_fp(), n_games=3, render_mode="human", seed=0)
    vec.reset()
    vec.step(np.full((3, vec.action_space.shape[0]), 0.5, dtype=np.float32))
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split(" |")[0] for line in lines] == ["game 0 seat 0", "game 1 seat 0", "game 2 seat 0"]
    assert vec.render_text() == lines
    par = AuctionParallelEnv(AuctionConfig.paper_sp(), render_mode="ansi", seed=0)
    par.reset(seed=0)
    par.step({a: par.action_space(a).sample() for a in par.agents})
    line = par.render()
    assert isinstance(line, str) and line.startswith("step 1/150 | ") and line.count("payoff") == 6


@pytest.mark.parametrize("make", [BidderEnv, AuctionParallelEnv])
def test_image_rendering_is_refused_as_an_unexpected_keyword(make: type) -> None:
    # A TypeError, so that SB3 retries gym.make without render_mode="rgb_array".
    with pytest.raises(TypeError, match="render_mode='rgb_array' is not supported: must be None, 'human'"):
        make(AuctionConfig.paper_fp(), render_mode="rgb_array")
