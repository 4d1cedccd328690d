"""Tests of the single-seat gymnasium view ``BidderEnv`` and of the opponents it hosts."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_draco.envs import (
    AlwaysBackoffBidder,
    AuctionConfig,
    BidderEnv,
    CallableOpponent,
    ConstantBidder,
    PolicyOpponent,
    RandomBidder,
    TruthfulBidder,
    make_opponents,
)
from sb3_draco.envs.observation import FEATURE_INDEX, N_FEATURES

TIME_LEFT = FEATURE_INDEX["time_left"]
OCCUPIED = FEATURE_INDEX["occupied"]
LAST_PAYOFF = FEATURE_INDEX["last_payoff"]


def win_action(d: int, max_duration: int = 5) -> np.ndarray:
    """Paper FP: submit at the minimum price with duration d (beats opponents asking the maximum price)."""
    return np.array([1.0, 0.0, (d - 1) / (max_duration - 1)])


LOSE = np.array([1.0, 1.0, 0.0])  # maximum price, duration 1


def losing_field() -> ConstantBidder:
    """Opponents that ask 5.0 for one step: they beat an ask of 10 and lose against the minimum price."""
    return ConstantBidder(price=5.0, duration=1)


def run(env: BidderEnv, actions: list[np.ndarray]) -> list[tuple]:
    env.reset()
    out = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs.copy(), r, term, trunc, info))
        if trunc:
            env.reset()
    return out


# --------------------------------------------------------------------------- API checkers
@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"history": 5},
        {"config": AuctionConfig.paper_sp(), "history": 3, "reward_mode": "payoff+extrinsic"},
        {"config": AuctionConfig.textbook_fp(), "action_mode": "shading"},
        {"config": AuctionConfig.original_fp(), "history": 2},
    ],
)
def test_checkers(kwargs: dict) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # bounds warnings (constant features, unbounded reserve) are expected
        gym_check_env(BidderEnv(seed=0, **kwargs))
        sb3_check_env(BidderEnv(seed=0, **kwargs))


def test_spaces() -> None:
    env = BidderEnv()
    assert env.observation_space.shape == (N_FEATURES,)
    assert env.action_space.shape == (3,)  # alpha, price, duration in the paper FP game
    assert env.action_map.components == ("alpha", "price", "duration")
    hist = BidderEnv(history=7)
    assert hist.observation_space.shape == (7, N_FEATURES)
    assert np.all(hist.observation_space.low <= 0) and np.all(hist.observation_space.high >= 0)
    sp = BidderEnv(AuctionConfig.paper_sp())
    assert sp.action_map.components == ("alpha", "price")  # fixed duration
    tb = BidderEnv(AuctionConfig.textbook_sp(), action_mode="shading")
    assert tb.action_map.components == ("price",)
    assert BidderEnv(AuctionConfig.textbook_sp(), backoff_action=True).action_map.components == (
        "alpha",
        "price",
    )


# --------------------------------------------------------------------------- occupied-seat semantics
@pytest.mark.parametrize("d", [1, 3, 5])
def test_winner_returns_after_d_plus_one_steps_with_summed_payoff(d: int) -> None:
    calls: list[int] = []

    def field(obs: np.ndarray) -> np.ndarray:
        calls.append(obs.shape[0])
        return np.array([1.0, 1.0, 0.0])  # the maximum ask, duration 1

    cfg = AuctionConfig.paper_fp()
    env = BidderEnv(cfg, opponents=field, seed=0)
    obs0, _ = env.reset()
    t0 = int(env.game.state.step_in_game[0])
    obs, reward, term, trunc, info = env.step(win_action(d))
    assert info["won"] and not term and not trunc
    assert info["engine_steps"] == d + 1
    assert int(env.game.state.step_in_game[0]) - t0 == d + 1  # the game advanced d + 1 steps
    # The opponents kept acting, one batched call per engine step for their free seats (a seat that wins
    # during the learner's service is away for the next step).
    assert len(calls) == d + 1 and calls[0] == 5 and all(4 <= k <= 5 for k in calls)
    # Win step: paid price * d minus the carrying cost; then d steps of carrying cost while in service.
    price = cfg.min_price
    expected = price * d - cfg.carrying_cost - d * cfg.carrying_cost
    assert reward == pytest.approx(expected)
    assert info["payoff"] == pytest.approx(expected)
    assert info["payment"] == pytest.approx(price * d)
    assert obs[OCCUPIED] == 0.0  # back at a decision
    assert obs[TIME_LEFT] == pytest.approx(obs0[TIME_LEFT] - (d + 1) / cfg.game_length)
    assert obs[LAST_PAYOFF] == pytest.approx(expected / cfg.payoff_scale)


def test_loser_returns_next_step() -> None:
    cfg = AuctionConfig.paper_fp()
    env = BidderEnv(cfg, opponents=losing_field(), seed=0)
    env.reset()
    _, reward, _, _, info = env.step(LOSE)
    assert not info["won"] and info["engine_steps"] == 1
    assert reward == pytest.approx(-(cfg.carrying_cost + cfg.joining_cost))
    assert info["price"] == pytest.approx(cfg.max_price)


def test_backoff_occupies_the_seat() -> None:
    cfg = AuctionConfig.paper_fp()
    env = BidderEnv(cfg, opponents=losing_field(), seed=0)
    env.reset()
    _, reward, _, _, info = env.step(np.array([0.0, 0.5, 0.5]))  # alpha 0: the longest backoff
    assert info["backed_off"] and info["price"] is None and not info["won"]
    assert info["engine_steps"] == cfg.max_backoff_duration
    assert reward == pytest.approx(-cfg.carrying_cost * cfg.max_backoff_duration)


def test_game_end_while_occupied_ends_the_episode() -> None:
    cfg = AuctionConfig.paper_fp(game_length=3)
    env = BidderEnv(cfg, opponents=losing_field(), seed=0)
    env.reset()
    _obs, reward, term, trunc, info = env.step(win_action(5))  # service of 5 steps, the game ends after 3
    assert trunc and not term
    assert info["engine_steps"] == 3 and info["game_over"]
    assert reward == pytest.approx(cfg.min_price * 5 - 3 * cfg.carrying_cost)
    assert info["game_payoff"] == pytest.approx(reward)
    assert info["extrinsic_reward"] == pytest.approx(info["game_payoff"])  # payoff signal
    obs2, _ = env.reset()  # continues the restarted game
    assert obs2[TIME_LEFT] == pytest.approx(1.0) and obs2[OCCUPIED] == 0.0
    assert int(env.game.state.step_in_game[0]) == 0


# --------------------------------------------------------------------------- episodes and extrinsic signal
def test_episode_sums_to_game_payoff_and_continues() -> None:
    cfg = AuctionConfig.paper_fp(game_length=12, initial_reserve=1000.0)
    env = BidderEnv(cfg, seed=3)
    env.reset()
    rng = np.random.default_rng(0)
    total, n_ends, steps = 0.0, 0, 0
    while n_ends < 3:
        _, r, term, trunc, info = env.step(rng.random(3))
        total += r
        steps += 1
        assert not term
        if trunc:
            n_ends += 1
            assert info["game_payoff"] == pytest.approx(total)
            assert info["extrinsic_reward"] == pytest.approx(total)
            assert "jain" in info and 0.0 <= info["jain"] <= 1.0
            total = 0.0
            obs, _ = env.reset()
            assert obs[TIME_LEFT] == pytest.approx(1.0)
        assert steps < 200


def test_fairness_signal_at_game_end_only() -> None:
    cfg = AuctionConfig.paper_fp(game_length=10, extrinsic_signal="fairness")
    env = BidderEnv(cfg, seed=1)
    env.reset()
    rng = np.random.default_rng(1)
    seen = {"end": 0, "bankrupt_end": 0}
    for _ in range(150):
        _, _, _, trunc, info = env.step(rng.random(3))
        if trunc:
            if "jain" in info:  # global game end: the Jain index is the signal
                assert info["extrinsic_reward"] == pytest.approx(info["jain"])
                seen["end"] += 1
            else:  # own bankruptcy: the episode ends without a fairness signal
                assert info["bankrupt"] and "extrinsic_reward" not in info
                seen["bankrupt_end"] += 1
            env.reset()
    assert seen["end"] >= 3


def test_reward_modes() -> None:
    cfg = AuctionConfig.paper_fp(game_length=6)
    rng = np.random.default_rng(2)
    actions = [rng.random(3) for _ in range(40)]
    results = {}
    for mode in ("payoff", "payoff+extrinsic", "extrinsic"):
        results[mode] = run(BidderEnv(cfg, reward_mode=mode, seed=5), actions)
    n_ends = 0
    for p, pe, e in zip(results["payoff"], results["payoff+extrinsic"], results["extrinsic"]):
        info = p[4]
        ext = info.get("extrinsic_reward", 0.0)
        assert pe[1] == pytest.approx(p[1] + ext)
        assert e[1] == pytest.approx(ext)
        n_ends += p[3]
        if not p[3]:
            assert e[1] == 0.0 and "extrinsic_reward" not in info
        assert p[4] == pe[4] == e[4]  # the game itself does not depend on the reward mode
    assert n_ends >= 3


def test_max_episode_steps_truncates_and_game_goes_on() -> None:
    env = BidderEnv(AuctionConfig.textbook_sp(), max_episode_steps=1, history=3, seed=0)
    obs, _ = env.reset()
    assert np.all(obs[:-1] == 0)
    for _ in range(3):
        obs, _, _, trunc, info = env.step(env.action_space.sample())
        assert trunc and "game_over" not in info
        start, _ = env.reset()
        assert np.all(start[:-1] == 0)  # the next episode starts zero-padded
    assert int(env.game.state.step_in_game[0]) == 3


# --------------------------------------------------------------------------- history
def test_history_window() -> None:
    cfg = AuctionConfig.paper_fp(game_length=8, initial_reserve=1000.0)
    env = BidderEnv(cfg, history=3, opponents=losing_field(), seed=0)
    obs, _ = env.reset()
    assert obs.shape == (3, N_FEATURES)
    assert np.all(obs[:2] == 0.0) and obs[2, TIME_LEFT] == pytest.approx(1.0)
    first = obs[2].copy()
    obs, *_ = env.step(LOSE)
    np.testing.assert_array_equal(obs[1], first)  # shifted by one decision
    assert obs[2, TIME_LEFT] == pytest.approx(7 / 8)
    obs, *_ = env.step(win_action(2))  # away for 3 steps: the window advances by one decision only
    np.testing.assert_array_equal(obs[0], first)
    assert obs[2, TIME_LEFT] == pytest.approx(4 / 8)
    last = None
    for _ in range(8):
        obs, _, _, trunc, _ = env.step(LOSE)
        if trunc:
            last = obs
            break
    assert last is not None
    # The last observation of the episode is the old window shifted by the current features.
    assert last[2, TIME_LEFT] == pytest.approx(1.0) and np.any(last[:2] != 0)
    start, _ = env.reset()
    assert np.all(start[:2] == 0.0)
    np.testing.assert_array_equal(start[2], last[2])


# --------------------------------------------------------------------------- opponents
def test_default_opponents() -> None:
    _, info = BidderEnv(seed=0).reset()
    assert set(info["opponents"]) == {1, 2, 3, 4, 5}
    assert all("RandomBidder" in v for v in info["opponents"].values())
    _, info = BidderEnv(AuctionConfig.textbook_fp(n_bidders=3), seat=1, seed=0).reset()
    assert set(info["opponents"]) == {0, 2}
    assert all("BNEBidder" in v for v in info["opponents"].values())


def test_textbook_learner_vs_bne_field_pays_clearing_price() -> None:
    cfg = AuctionConfig.textbook_sp(n_bidders=4)
    env = BidderEnv(cfg, action_mode="shading", seed=0)
    env.reset()
    wins = 0
    for _ in range(60):
        _, r, _, _, info = env.step(np.array([2 / 3]))  # truthful with shading_max 1.5
        assert info["price"] == pytest.approx(info["value"])
        if info["won"]:
            wins += 1
            assert r == pytest.approx(info["value"] - info["clearing_price"])
            assert info["clearing_price"] <= info["value"] + 1e-12
        else:
            assert r == 0.0
    assert 5 <= wins <= 30  # about one in four


def test_opponent_specs() -> None:
    cfg = AuctionConfig.paper_fp()
    seats = [1, 2, 3, 4, 5]
    one = make_opponents(TruthfulBidder(), cfg, seats=seats)
    assert len(one.groups) == 1 and one.groups[0][1].tolist() == seats
    lst = make_opponents(["random", TruthfulBidder(), "random", "bne", ConstantBidder()], cfg, seats=seats)
    # The same object (or name) on several seats is one opponent: its seats are batched into one call.
    assert len(lst.groups) == 4
    assert next(g[1].tolist() for g in lst.groups) == [1, 3]
    dct = make_opponents({3: ConstantBidder(price=2.0)}, cfg, seats=seats)
    names = dct.names
    assert "ConstantBidder" in names[3] and all("RandomBidder" in names[s] for s in (1, 2, 4, 5))
    assert len(dct.groups) == 2  # the defaults share one object: one batched call
    with pytest.raises(ValueError, match="one entry per opponent seat"):
        make_opponents([TruthfulBidder()] * 3, cfg, seats=seats)
    with pytest.raises(ValueError, match="dict keys"):
        make_opponents({0: TruthfulBidder()}, cfg, seats=seats)
    with pytest.raises(TypeError, match="opponent of type int"):
        make_opponents(3, cfg, seats=seats)
    with pytest.raises(ValueError, match="opponent name"):
        make_opponents("nobody", cfg, seats=seats)


def test_dict_opponents_in_env() -> None:
    env = BidderEnv(seat=2, opponents={0: AlwaysBackoffBidder(), 5: "truthful"}, seed=0)
    _, info = env.reset()
    assert "AlwaysBackoffBidder" in info["opponents"][0] and "TruthfulBidder" in info["opponents"][5]
    assert "RandomBidder" in info["opponents"][1]


def test_callable_opponent_batched_and_checked() -> None:
    sizes: list[int] = []

    def half(obs: np.ndarray) -> np.ndarray:
        sizes.append(obs.shape[0])
        return np.full((obs.shape[0], 3), 0.5)

    env = BidderEnv(opponents=half, seed=0)
    env.reset()
    env.step(LOSE)
    assert sizes[0] == 5  # one call for the five seats

    env = BidderEnv(opponents=lambda obs: np.full((obs.shape[0], 3), np.nan), seed=0)
    env.reset()
    with pytest.raises(ValueError, match=r"opponent .* non-finite"):
        env.step(LOSE)
    env = BidderEnv(opponents=lambda obs: np.zeros((obs.shape[0], 7)), seed=0)
    env.reset()
    with pytest.raises(ValueError, match="expected \\(5, 3\\)"):
        env.step(LOSE)


def test_sb3_model_as_opponent_with_and_without_history() -> None:
    cfg = AuctionConfig.paper_fp(game_length=20)
    model = PPO("MlpPolicy", BidderEnv(cfg), n_steps=32, batch_size=32, seed=0, device="cpu")
    env = BidderEnv(cfg, opponents=model, seed=0)
    env.reset()
    for _ in range(5):
        env.step(env.action_space.sample())
    # A model trained with history gets its windows even when the host view has none.
    hmodel = PPO("MlpPolicy", BidderEnv(cfg, history=4), n_steps=32, batch_size=32, seed=0, device="cpu")
    env = BidderEnv(cfg, opponents=[hmodel, "random", hmodel, "random", model], seed=0)
    _, info = env.reset()
    assert info["opponents"][1] == "PPO"
    assert env.opponents.max_history == 4
    for _ in range(25):
        _, _, _, trunc, _ = env.step(env.action_space.sample())
        if trunc:
            env.reset()
    # Deterministic model opponents: seeded runs are reproducible.
    a = run(BidderEnv(cfg, opponents=hmodel, seed=4), [np.full(3, 0.3)] * 10)
    b = run(BidderEnv(cfg, opponents=hmodel, seed=4), [np.full(3, 0.3)] * 10)
    assert [x[1] for x in a] == [x[1] for x in b]


def test_model_opponent_with_foreign_spaces_is_rejected() -> None:
    sp_model = PPO("MlpPolicy", BidderEnv(AuctionConfig.paper_sp()), n_steps=32, batch_size=32, device="cpu")
    with pytest.raises(ValueError, match="action_space"):
        BidderEnv(AuctionConfig.paper_fp(), opponents=sp_model)
    # ... unless the action map of the view it was trained on is given.
    from sb3_draco.envs import ActionMap

    sp_map = ActionMap(AuctionConfig.paper_sp())
    env = BidderEnv(AuctionConfig.paper_fp(), opponents=PolicyOpponent(sp_model, action_map=sp_map), seed=0)
    env.reset()
    env.step(LOSE)


def test_set_opponents_through_dummy_vec_env() -> None:
    cfg = AuctionConfig.paper_fp(game_length=50)
    venv = DummyVecEnv([lambda: BidderEnv(cfg, opponents=TruthfulBidder(), seed=0) for _ in range(2)])
    venv.reset()
    ask = np.array([[1.0, 0.5, 0.0]] * 2)  # ask about half the maximum price for one step
    _, _, _, infos = venv.step(ask)
    assert not any(i["won"] for i in infos)  # truthful opponents ask the carrying cost: they win
    venv.env_method("set_opponents", AlwaysBackoffBidder())
    names = venv.get_attr("opponents")[0].names
    assert all("AlwaysBackoffBidder" in v for v in names.values())
    for _ in range(3):
        _, _, _, infos = venv.step(ask)
        assert all(i["won"] for i in infos)  # nobody else bids


def test_set_opponents_rejects_longer_history() -> None:
    cfg = AuctionConfig.paper_fp()
    hmodel = PPO("MlpPolicy", BidderEnv(cfg, history=6), n_steps=32, batch_size=32, device="cpu")
    env = BidderEnv(cfg, history=2, seed=0)
    env.reset()
    with pytest.raises(ValueError, match="history"):
        env.set_opponents(hmodel)
    env.set_opponents(CallableOpponent(lambda o: np.full(3, 0.2), history=None))
    env.step(LOSE)


# --------------------------------------------------------------------------- determinism and seeding
def test_seeded_determinism() -> None:
    rng = np.random.default_rng(0)
    actions = [rng.random(3) for _ in range(60)]
    a = run(BidderEnv(seed=11, history=2), actions)
    b = run(BidderEnv(seed=11, history=2), actions)
    c = run(BidderEnv(seed=12, history=2), actions)
    assert all(np.array_equal(x[0], y[0]) and x[1] == y[1] and x[4] == y[4] for x, y in zip(a, b))
    assert [x[1] for x in a] != [x[1] for x in c]


def test_reset_with_seed_restarts_and_reset_without_continues() -> None:
    env = BidderEnv(AuctionConfig.textbook_fp(), seed=0)
    first, _ = env.reset(seed=7)
    for _ in range(5):
        env.step(env.action_space.sample())
    cont, _ = env.reset()
    assert cont[TIME_LEFT] == pytest.approx(1 - 5 / 100)  # the game continued
    again, _ = env.reset(seed=7)
    np.testing.assert_array_equal(first, again)
    assert int(env.game.state.step_in_game[0]) == 0


# --------------------------------------------------------------------------- bad input
def test_action_validation_and_clipping() -> None:
    env = BidderEnv(opponents=losing_field(), seed=0)
    env.reset()
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([1.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.inf, 0.5, 0.0]))
    _, _reward, _, _, info = env.step(np.array([1.0, 1.7, -0.2]))  # price and duration out of [0, 1]
    assert info["clipped_action"] == 2
    assert info["price"] == pytest.approx(10.0)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        (
            {"reward_mode": "gain"},
            r"reward_mode='gain' is invalid: must be one of 'payoff', 'payoff\+extrinsic'",
        ),
        (
            {"action_mode": "relative"},
            "action_mode='relative' is invalid: must be one of 'absolute', 'shading'",
        ),
        ({"action_mode": "shading"}, "action_mode='shading' is invalid with mode='paper'"),
        ({"history": 0}, "history must be None or an int >= 1, got 0"),
        ({"history": "long"}, "history must be None or an int >= 1"),
        ({"seat": 6}, r"seat=6 is invalid: must be an integer in \[0, n_bidders - 1 = 5\]"),
        ({"seat": -1}, "seat=-1 is invalid"),
        ({"backoff_action": "yes"}, "backoff_action='yes' is invalid"),
        ({"seed": -3}, "seed=-3 is invalid"),
        ({"max_episode_steps": 0}, "max_episode_steps=0 is invalid"),
        ({"max_prize": 3.0}, r"unknown argument\(s\) \['max_prize'\]"),
        ({"max_price": -1.0}, "max_price"),
    ],
)
def test_bad_arguments(kwargs: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        BidderEnv(**kwargs)


def test_render_mode_is_a_type_error() -> None:
    # A TypeError (like an unexpected keyword) lets SB3 retry gym.make without render_mode="rgb_array".
    with pytest.raises(TypeError, match="render_mode='rgb_array' is not supported: must be None"):
        BidderEnv(render_mode="rgb_array")


def test_config_overrides_and_gym_wrappers() -> None:
    env = BidderEnv(AuctionConfig.paper_sp(), max_price=8.0, n_bidders=3)
    assert env.config.max_price == 8.0 and env.config.n_bidders == 3
    assert len(env.opponents) == 2
    wrapped = gym.wrappers.RecordEpisodeStatistics(
        BidderEnv(AuctionConfig.textbook_sp(game_length=5), seed=0)
    )
    wrapped.reset()
    for _ in range(5):
        *_, trunc, info = wrapped.step(wrapped.action_space.sample())
    assert trunc and info["episode"]["l"] == 5


def test_scripted_bidder_instances_are_not_shared_between_envs() -> None:
    bidder = RandomBidder()
    a = BidderEnv(AuctionConfig.paper_fp(), opponents=bidder, seed=0)
    b = BidderEnv(AuctionConfig.textbook_fp(), opponents=bidder, seed=0)
    a.reset()
    b.reset()
    copy_a = a.opponents.groups[0][0].bidder  # type: ignore[attr-defined]
    copy_b = b.opponents.groups[0][0].bidder  # type: ignore[attr-defined]
    assert copy_a is not bidder and copy_b is not bidder
    assert copy_a.config.mode == "paper" and copy_b.config.mode == "textbook"


# --------------------------------------------------------------------------- fast paths
@pytest.mark.parametrize(
    ("config", "kwargs"),
    [
        (AuctionConfig.paper_fp(), {}),
        (AuctionConfig.paper_sp(), {}),
        (AuctionConfig.original_fp(), {}),
        (AuctionConfig.original_sp(), {"backoff": False}),
        (AuctionConfig.textbook_fp(), {"action_mode": "shading"}),
        (AuctionConfig.textbook_sp(), {"backoff": True}),
        (AuctionConfig.textbook_fp_reverse(), {"action_mode": "shading"}),
        (AuctionConfig.textbook_fp_reverse(), {"action_mode": "shading", "reverse_shading": "mirror"}),
        (AuctionConfig.textbook_sp_reverse(), {"action_mode": "shading", "shading_max": 1.2}),
        (AuctionConfig.paper_fp(max_duration=4), {}),
    ],
)
def test_engine_action_writer_matches_action_map(config: AuctionConfig, kwargs: dict) -> None:
    # The view maps its checked actions without ActionMap.to_engine's per-call validation: same numbers.
    from sb3_draco.envs import ActionMap
    from sb3_draco.envs.bidder_env import _EngineActionWriter

    amap = ActionMap(config, **kwargs)
    writer = _EngineActionWriter(amap)
    rng = np.random.default_rng(0)
    a = rng.random((500, amap.size))
    a[:20] = np.round(a[:20] * 8) / 8  # grid points: half-way durations round like to_engine's
    values = rng.uniform(config.value_low, config.value_high, 500)
    rows = np.full((500, 3), np.nan)
    writer.init_rows(rows)
    writer.write(rows, a, values)
    np.testing.assert_array_equal(rows, amap.to_engine(a, values if amap.needs_values else None))


def test_hidden_game_overs_keep_the_episode_accounting() -> None:
    # rules="original": a seat's service and pending bid survive its game over, so after an episode end the
    # game runs on until the seat decides again; a game over in that stretch (an episode without a decision of
    # the seat) is reported in info, and every reported episode's rewards sum to its game payoff.
    cfg = AuctionConfig.original_fp(initial_reserve=1.5, game_length=12)
    env = BidderEnv(cfg, seed=3)
    env.reset()
    rng = np.random.default_rng(1)
    total, hidden, episodes = 0.0, 0, 0
    for _ in range(400):
        _, r, _, trunc, info = env.step(rng.random(env.action_space.shape))
        total += r
        assert env.game.state.free[0, 0]  # every step ends at a decision of the seat
        if "hidden_game_overs" in info:
            assert trunc and len(info["hidden_game_payoffs"]) == info["hidden_game_overs"]
            hidden += info["hidden_game_overs"]
        if trunc:
            episodes += 1
            assert info["game_payoff"] == pytest.approx(total)
            total = 0.0
            env.reset()
    assert hidden >= 3 and episodes >= 50
