"""Tests of the PettingZoo view ``AuctionParallelEnv`` (all seats of one game)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from sb3_draco.envs import AuctionConfig, AuctionParallelEnv
from sb3_draco.envs.observation import FEATURE_INDEX, N_FEATURES

TIME_LEFT = FEATURE_INDEX["time_left"]
OCCUPIED = FEATURE_INDEX["occupied"]


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"history": 4, "game_length": 30},
        {"config": AuctionConfig.textbook_fp(), "action_mode": "shading"},
        {"config": AuctionConfig.original_sp(), "game_length": 40},
    ],
)
def test_parallel_api(kwargs: dict) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the API test reports protocol problems as warnings
        parallel_api_test(AuctionParallelEnv(seed=0, **kwargs), num_cycles=200)


def test_agents_and_spaces() -> None:
    env = AuctionParallelEnv(n_bidders=3, history=2)
    assert env.possible_agents == ["bidder_0", "bidder_1", "bidder_2"]
    assert env.agents == []
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(infos) == set(env.agents) == set(env.possible_agents)
    assert env.observation_space("bidder_1").shape == (2, N_FEATURES)
    assert env.action_space("bidder_0") is env.action_space("bidder_2")
    assert env.state().shape == (3 * N_FEATURES,) and env.state_space.contains(env.state())
    with pytest.raises(ValueError, match="agent='bidder_9' is invalid"):
        env.observation_space("bidder_9")


def test_occupied_seats_are_ignored() -> None:
    cfg = AuctionConfig.paper_fp(initial_reserve=1000.0)
    env = AuctionParallelEnv(cfg, seed=0)
    env.reset()
    lose = np.array([1.0, 1.0, 0.0])
    actions = dict.fromkeys(env.agents, lose)
    actions["bidder_2"] = np.array([1.0, 0.0, 0.5])  # the minimum price for 3 steps wins
    obs, rew, _, _, infos = env.step(actions)
    assert infos["bidder_2"]["won"] and obs["bidder_2"][OCCUPIED] == 1.0
    assert rew["bidder_2"] == pytest.approx(0.1 * 3 - cfg.carrying_cost)
    assert rew["bidder_0"] == pytest.approx(-(cfg.carrying_cost + cfg.joining_cost))
    for i in range(3):
        # An occupied seat may send anything (even NaN) or nothing: it is ignored.
        actions = {a: lose for a in env.agents if a != "bidder_2"}
        if i == 0:
            actions["bidder_2"] = np.array([np.nan, np.nan, np.nan])
        obs, rew, _term, _trunc, infos = env.step(actions)
        assert not infos["bidder_2"]["acted"] and not infos["bidder_2"]["won"]
        assert rew["bidder_2"] == pytest.approx(-cfg.carrying_cost)
    assert obs["bidder_2"][OCCUPIED] == 0.0  # free again after d + 1 = 4 steps
    with pytest.raises(ValueError, match="missing action for bidder_2"):
        env.step({a: lose for a in env.agents if a != "bidder_2"})
    with pytest.raises(ValueError, match="finite"):
        env.step({**dict.fromkeys(env.agents, lose), "bidder_1": np.array([np.nan, 0.5, 0.5])})
    with pytest.raises(ValueError, match="shape"):
        env.step({**dict.fromkeys(env.agents, lose), "bidder_1": np.zeros(2)})
    with pytest.raises(ValueError, match="unknown agents"):
        env.step({**dict.fromkeys(env.agents, lose), "referee": lose})


def test_truncation_at_game_end_and_reset_continues() -> None:
    cfg = AuctionConfig.paper_sp(game_length=5)
    env = AuctionParallelEnv(cfg, seed=1)
    env.reset()
    rng = np.random.default_rng(0)
    for t in range(5):
        obs, _rew, term, trunc, infos = env.step({a: rng.random(2) for a in env.agents})
        assert not any(term.values())
        assert all(trunc.values()) == (t == 4)
    assert env.agents == []
    for info in infos.values():
        assert info["game_over"] and "jain" in info
        assert info["extrinsic_reward"] == pytest.approx(info["game_payoff"])
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    obs, _ = env.reset()
    assert len(env.agents) == 6 and all(o[TIME_LEFT] == pytest.approx(1.0) for o in obs.values())
    assert int(env.game.state.global_step) == 5  # the engine continued


def test_rewards_are_payoffs_and_conserve_money() -> None:
    env = AuctionParallelEnv(game_length=20, seed=3)
    env.reset()
    rng = np.random.default_rng(1)
    for _ in range(15):
        before = np.array(env.game.state.reserve[0])
        _, rew, _, _, infos = env.step({a: rng.random(3) for a in env.agents})
        after = np.array(env.game.state.reserve[0])
        r = np.array([rew[a] for a in env.possible_agents])
        paid = np.array([infos[a]["payoff"] for a in env.possible_agents])
        np.testing.assert_allclose(r, paid)
        bankrupt = np.array([infos[a]["bankrupt"] for a in env.possible_agents])
        ok = ~bankrupt  # a bankrupt reserve is refilled; elsewhere reserve_after = before + payoff
        np.testing.assert_allclose(after[ok], before[ok] + r[ok])


def test_reward_modes_and_fairness_signal() -> None:
    cfg = AuctionConfig.paper_fp(game_length=4, extrinsic_signal="fairness")
    rng = np.random.default_rng(2)
    actions = [{f"bidder_{i}": rng.random(3) for i in range(6)} for _ in range(4)]
    out = {}
    for mode in ("payoff", "payoff+extrinsic", "extrinsic"):
        env = AuctionParallelEnv(cfg, reward_mode=mode, seed=4)
        env.reset()
        out[mode] = [env.step(a) for a in actions]
    for p, pe, e in zip(out["payoff"], out["payoff+extrinsic"], out["extrinsic"]):
        for agent, info in p[4].items():
            ext = info.get("extrinsic_reward", 0.0)
            assert pe[1][agent] == pytest.approx(p[1][agent] + ext)
            assert e[1][agent] == pytest.approx(ext)
    last = out["payoff"][-1][4]
    jain = last["bidder_0"]["jain"]
    assert all(info["extrinsic_reward"] == pytest.approx(jain) for info in last.values())


def test_history_windows_per_agent() -> None:
    env = AuctionParallelEnv(history=3, initial_reserve=1000.0, seed=0)
    obs, _ = env.reset()
    assert all(np.all(o[:2] == 0.0) for o in obs.values())
    lose = np.array([1.0, 1.0, 0.0])
    actions = dict.fromkeys(env.agents, lose)
    actions["bidder_0"] = np.array([1.0, 0.0, 1.0])  # wins for 5 steps
    obs, *_ = env.step(actions)
    assert obs["bidder_1"][1, TIME_LEFT] == pytest.approx(1.0)  # pushed: bidder_1 decides again
    # bidder_0 is occupied: its last decision and its current (occupied) features.
    assert obs["bidder_0"][1, TIME_LEFT] == pytest.approx(1.0) and obs["bidder_0"][2, OCCUPIED] == 1.0


def test_seeded_determinism_and_bad_arguments() -> None:
    def rollout(seed: int) -> list[float]:
        # Textbook mode: the private values come from the engine's seeded generator.
        env = AuctionParallelEnv(AuctionConfig.textbook_fp(), seed=seed)
        env.reset()
        rng = np.random.default_rng(0)
        out = []
        for _ in range(20):
            _, rew, *_ = env.step({a: rng.random(1) for a in env.agents})
            out.extend(rew.values())
        return out

    assert rollout(3) == rollout(3)
    assert rollout(3) != rollout(4)
    with pytest.raises(ValueError, match="history must be None or an int >= 1"):
        AuctionParallelEnv(history=-2)
    with pytest.raises(ValueError, match="action_mode='shading' is invalid with mode='paper'"):
        AuctionParallelEnv(action_mode="shading")
    with pytest.raises(ValueError, match="reward_mode='sum' is invalid"):
        AuctionParallelEnv(reward_mode="sum")
