"""Tests of ``AuctionVecEnv``: one seat across the games of one vectorised engine, as an SB3 VecEnv."""

from __future__ import annotations

import math

import numpy as np
import pytest
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor, VecNormalize

from sb3_draco.envs import AuctionConfig, AuctionVecEnv, BidderEnv, ConstantBidder, TruthfulBidder
from sb3_draco.envs.observation import FEATURE_INDEX, N_FEATURES

TIME_LEFT = FEATURE_INDEX["time_left"]
MAX_ASK = np.array([1.0, 1.0, 0.0])  # paper FP: the maximum price for one step (loses against 5.0)


def win(d: int) -> np.ndarray:
    return np.array([1.0, 0.0, (d - 1) / 4])


class CountingModel:
    """A deterministic policy with an SB3-style predict that records its batch sizes (a real opponent)."""

    def __init__(self, action: np.ndarray) -> None:
        self.action = np.asarray(action, dtype=np.float32)
        self.batches: list[int] = []

    def predict(self, obs: np.ndarray, state=None, episode_start=None, deterministic: bool = False):
        self.batches.append(obs.shape[0])
        return np.tile(self.action, (obs.shape[0], 1)), None


def test_spaces_and_shapes() -> None:
    venv = AuctionVecEnv(n_games=4, history=3, seed=0)
    assert venv.num_envs == 4 and venv.observation_space.shape == (3, N_FEATURES)
    obs = venv.reset()
    assert obs.shape == (4, 3, N_FEATURES) and obs.dtype == np.float32
    obs, rew, done, infos = venv.step(np.random.default_rng(0).random((4, 3)))
    assert obs.shape == (4, 3, N_FEATURES) and rew.shape == (4,) and rew.dtype == np.float32
    assert done.shape == (4,) and done.dtype == bool and len(infos) == 4
    assert all(venv.observation_space.contains(o) for o in obs)
    for key in ("won", "payment", "price", "backed_off", "bankrupt", "clipped_action", "engine_steps"):
        assert all(key in i for i in infos)


def test_equivalent_to_bidder_env_for_one_game() -> None:
    cfg = AuctionConfig.paper_fp(game_length=15)
    rng = np.random.default_rng(3)
    actions = [rng.random(3) for _ in range(80)]
    env = BidderEnv(cfg, history=2, seed=9)
    venv = AuctionVecEnv(cfg, n_games=1, history=2, seed=9)
    obs_e, _ = env.reset()
    obs_v = venv.reset()
    np.testing.assert_array_equal(obs_e, obs_v[0])
    n_done = 0
    for a in actions:
        obs_e, r_e, _, trunc, info_e = env.step(a)
        obs_v, r_v, done_v, infos_v = venv.step(a[None])
        info_v = dict(infos_v[0])
        assert done_v[0] == trunc
        assert np.float32(r_e) == r_v[0]
        if trunc:
            n_done += 1
            np.testing.assert_array_equal(info_v.pop("terminal_observation"), obs_e)
            assert info_v.pop("TimeLimit.truncated")
            obs_e, _ = env.reset()
        assert info_v == info_e
        np.testing.assert_array_equal(obs_e, obs_v[0])
    assert n_done >= 3


def test_auto_reset_and_terminal_observation() -> None:
    cfg = AuctionConfig.paper_fp(game_length=6, initial_reserve=1000.0)
    venv = AuctionVecEnv(cfg, n_games=3, opponents=ConstantBidder(price=5.0, duration=1), seed=0)
    venv.reset()
    for _ in range(6):
        obs, _rew, done, infos = venv.step(np.tile(MAX_ASK, (3, 1)))  # lose every auction: one step each
        if done.any():
            break
    assert done.all()  # the global game end reaches every game at once
    for i in range(3):
        info = infos[i]
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == (N_FEATURES,)
        assert info["extrinsic_reward"] == pytest.approx(info["game_payoff"]) == pytest.approx(-36.0)
        assert info["terminal_observation"][TIME_LEFT] == pytest.approx(1.0)  # the engine restarted the game
        assert obs[i, TIME_LEFT] == pytest.approx(1.0)
        assert 0.0 <= info["jain"] <= 1.0


def test_terminal_observation_with_history() -> None:
    cfg = AuctionConfig.textbook_sp(game_length=4)
    venv = AuctionVecEnv(cfg, n_games=2, history=3, action_mode="shading", seed=0)
    venv.reset()
    for _ in range(4):
        obs, _, done, infos = venv.step(np.full((2, 1), 0.6))
    assert done.all()
    term = infos[0]["terminal_observation"]
    assert term.shape == (3, N_FEATURES)
    # The last two decisions of the ended game, then the features after its end (the restarted game).
    np.testing.assert_allclose(term[:, TIME_LEFT], [0.5, 0.25, 1.0])
    assert np.all(obs[:, :2] == 0.0)  # the new episode starts zero-padded


def test_decision_sync_advances_only_the_waiting_games() -> None:
    cfg = AuctionConfig.paper_fp(initial_reserve=1000.0)
    venv = AuctionVecEnv(cfg, n_games=3, opponents=ConstantBidder(price=5.0, duration=1), seed=0)
    venv.reset()
    _, rew, _, infos = venv.step(np.stack([win(3), MAX_ASK, win(1)]))
    # Each game's transition is exactly its own: the winner of game 0 is away d + 1 = 4 engine steps, the loser
    # of game 1 decides again after one, the winner of game 2 after two; nobody idles meanwhile.
    assert [i["engine_steps"] for i in infos] == [4, 1, 2]
    assert [i["won"] for i in infos] == [True, False, True]
    assert rew[0] == pytest.approx(0.1 * 3 - 4 * cfg.carrying_cost)
    assert rew[1] == pytest.approx(-(cfg.carrying_cost + cfg.joining_cost))
    assert rew[2] == pytest.approx(0.1 * 1 - 2 * cfg.carrying_cost)
    # Games do not advance while they wait for the others: each game's clock counts its own steps only.
    np.testing.assert_array_equal(venv.game.state.step_in_game, [4, 1, 2])
    assert venv.game.state.free[:, 0].all()  # every game is back at a decision of the seat
    _, _, _, infos = venv.step(np.stack([MAX_ASK, MAX_ASK, MAX_ASK]))
    assert [i["engine_steps"] for i in infos] == [1, 1, 1]
    np.testing.assert_array_equal(venv.game.state.step_in_game, [5, 2, 3])


def expected_engine_steps(cfg: AuctionConfig, action: np.ndarray, info: dict) -> int:
    """Paper rules: engine steps from a decision to the next one, from the seat's own action and outcome."""
    if info["won"]:
        return 1 + round(action[2] * (cfg.max_duration - 1)) + 1  # duration d, back after d + 1 steps
    if info["backed_off"]:
        thr, mbd = float(cfg.thresholds[0]), cfg.max_backoff_duration
        return max(1, math.ceil(mbd * (thr - action[0]) / thr))
    return 1


@pytest.mark.parametrize("n_games", [1, 8])
def test_the_seat_acts_in_every_game_at_every_step(n_games: int) -> None:
    # No idling, no forced backoff: every transition of every game is the seat's own decision followed by
    # exactly the engine steps its outcome occupies it (d + 1 after a win, the backoff length, 1 after a loss).
    cfg = AuctionConfig.paper_fp(game_length=40)
    venv = AuctionVecEnv(cfg, n_games=n_games, seed=1)
    venv.reset()
    rng = np.random.default_rng(0)
    thr = float(cfg.thresholds[0])
    checked = {"won": 0, "backed_off": 0, "lost": 0}
    for _ in range(120):
        actions = rng.random((n_games, 3))
        _, _, _, infos = venv.step(actions)
        assert venv.game.state.free[:, 0].all()
        for a, info in zip(actions, infos):
            assert info["acted"]
            assert info["backed_off"] == (a[0] < thr)
            assert (info["price"] is None) == (a[0] < thr)  # submitted exactly when the seat chose to
            if "game_over" not in info:
                assert info["engine_steps"] == expected_engine_steps(cfg, a, info)
                checked["won" if info["won"] else "backed_off" if info["backed_off"] else "lost"] += 1
    assert min(checked.values()) >= 5


def deterministic_field() -> list:
    """Deterministic opponents with distinct scores (duration / price): the paper engine draws nothing then."""
    return [
        ConstantBidder(price=0.5, duration=2),
        ConstantBidder(price=0.8, duration=3),
        ConstantBidder(price=1.1, alpha=0.05, duration=2),  # alpha below its threshold: always backs off
        ConstantBidder(price=1.4, duration=1),
        ConstantBidder(price=1.7, duration=4),
    ]


def test_every_game_is_exactly_a_bidder_env() -> None:
    # The transitions of game i of AuctionVecEnv(n_games=k) are those of a BidderEnv fed game i's actions:
    # observations (with history windows), rewards, episode ends (global ends and bankruptcies, at different
    # times in different games), infos.
    # Small costs keep the opponents' reserves above their asks (a price capped at the reserve could tie); the
    # seat backs off half of the time (threshold 0.5) at a cost of 2, which bankrupts it now and then.
    cfg = AuctionConfig.paper_fp(
        game_length=20,
        initial_reserve=10.0,
        carrying_cost=0.1,
        joining_cost=0.2,
        backoff_cost=2.0,
        backoff_threshold=(0.5, 0.1, 0.1, 0.1, 0.1, 0.1),
    )
    k, steps = 4, 90
    rng = np.random.default_rng(7)
    actions = rng.random((steps, k, 3))
    venv = AuctionVecEnv(cfg, n_games=k, opponents=deterministic_field(), history=3, seed=0)
    envs = [BidderEnv(cfg, opponents=deterministic_field(), history=3, seed=0) for _ in range(k)]
    obs_v = venv.reset()
    for i, env in enumerate(envs):
        np.testing.assert_array_equal(env.reset()[0], obs_v[i])
    ends = {"jain": 0, "bankrupt": 0, "won": 0}
    for t in range(steps):
        obs_v, rew_v, done_v, infos_v = venv.step(actions[t])
        for i, env in enumerate(envs):
            obs_e, r_e, _, trunc, info_e = env.step(actions[t, i])
            info_v = dict(infos_v[i])
            assert done_v[i] == trunc and np.float32(r_e) == rew_v[i]
            ends["won"] += info_e["won"]
            if trunc:
                np.testing.assert_array_equal(info_v.pop("terminal_observation"), obs_e)
                assert info_v.pop("TimeLimit.truncated")
                ends["jain" if "jain" in info_e else "bankrupt"] += 1
                obs_e, _ = env.reset()
            assert info_v == info_e
            np.testing.assert_array_equal(obs_e, obs_v[i])
    assert ends["jain"] >= k and ends["bankrupt"] >= 2 and ends["won"] >= 10
    clocks = np.asarray(venv.game.state.step_in_game)
    assert len(set(clocks.tolist())) > 1  # the games are no longer in lock-step


def rollout_stats(results: list[tuple[float, dict]]) -> dict[str, np.ndarray]:
    return {
        "engine_steps": np.array([i["engine_steps"] for _, i in results], dtype=float),
        "won": np.array([i["won"] for _, i in results], dtype=float),
        "reward": np.array([r for r, _ in results], dtype=float),
    }


def test_decision_sync_matches_bidder_env_in_distribution() -> None:
    # Random opponents (the default field) and random actions: per-decision statistics of 8 games of one
    # engine agree with those of BidderEnv. The forced idling of the former lock-step rule (46% of the seat's
    # steps idle) moved the mean engine steps per decision by 45 and the mean reward by 11 standard errors.
    cfg = AuctionConfig.paper_fp()
    rng = np.random.default_rng(3)
    vec: list[tuple[float, dict]] = []
    venv = AuctionVecEnv(cfg, n_games=8, seed=11)
    venv.reset()
    for _ in range(250):
        _, rew, _, infos = venv.step(rng.random((8, 3)))
        vec += list(zip(rew.tolist(), infos))
    single: list[tuple[float, dict]] = []
    for seed in range(2):
        env = BidderEnv(cfg, seed=100 + seed)
        env.reset()
        for _ in range(1000):
            _, r, _, trunc, info = env.step(rng.random(3))
            single.append((r, info))
            if trunc:
                env.reset()
    a, b = rollout_stats(vec), rollout_stats(single)
    for key in a:
        se = np.sqrt(a[key].var() / a[key].size + b[key].var() / b[key].size)
        z = (a[key].mean() - b[key].mean()) / se
        assert abs(z) < 4.0, (key, a[key].mean(), b[key].mean(), z)


def test_hidden_game_overs_original_rules() -> None:
    # rules="original": service and pending bids survive a game over, so the seat may still be occupied after
    # its episode ends; the game then runs on until the seat decides again. A game over in that stretch has no
    # decision of the seat: it is reported, and every reported episode's rewards still sum to its game payoff.
    cfg = AuctionConfig.original_fp(initial_reserve=1.5, game_length=12)
    venv = AuctionVecEnv(cfg, n_games=4, seed=0)
    venv.reset()
    rng = np.random.default_rng(0)
    total = np.zeros(4)
    hidden = episodes = 0
    for _ in range(150):
        _, rew, done, infos = venv.step(rng.random((4, venv.action_space.shape[0])))
        assert venv.game.state.free[:, 0].all()
        total += rew
        for i, info in enumerate(infos):
            if "hidden_game_overs" in info:
                assert info["game_over"] and done[i]  # hidden games follow an episode end in the same step
                assert len(info["hidden_game_payoffs"]) == info["hidden_game_overs"]
                hidden += info["hidden_game_overs"]
            if done[i]:
                episodes += 1
                assert info["game_payoff"] == pytest.approx(total[i], abs=1e-4)  # float32 rewards
                total[i] = 0.0
    assert hidden >= 3 and episodes >= 50


def test_step_sync_reports_no_op_transitions() -> None:
    cfg = AuctionConfig.paper_fp(initial_reserve=1000.0)
    venv = AuctionVecEnv(cfg, n_games=2, opponents=ConstantBidder(price=5.0, duration=1), sync="step", seed=0)
    venv.reset()
    _, _, _, infos = venv.step(np.stack([win(2), MAX_ASK]))
    assert [i["acted"] for i in infos] == [True, True] and infos[0]["won"]
    for _ in range(2):  # the winner of game 0 is in service for 2 steps: its actions have no effect
        _, rew, _, infos = venv.step(np.stack([win(5), MAX_ASK]))
        assert [i["acted"] for i in infos] == [False, True]
        assert not infos[0]["won"] and rew[0] == pytest.approx(-cfg.carrying_cost)
        assert all(i["engine_steps"] == 1 for i in infos)
    _, _, _, infos = venv.step(np.stack([win(5), MAX_ASK]))
    assert infos[0]["acted"] and infos[0]["won"]


def test_one_batched_opponent_call_per_engine_step() -> None:
    model = CountingModel(np.array([1.0, 1.0, 0.0]))
    venv = AuctionVecEnv(n_games=16, opponents=model, sync="step", seed=0)
    venv.reset()
    for _ in range(5):
        venv.step(np.tile(np.array([1.0, 0.0, 0.0]), (16, 1)))  # the learner wins every auction (d = 1)
    assert len(model.batches) == 5  # one predict per engine step for 16 games x 5 seats
    assert model.batches[0] == 16 * 5


def test_opponents_swap_through_env_method_and_attributes() -> None:
    cfg = AuctionConfig.paper_fp(initial_reserve=1000.0)
    venv = AuctionVecEnv(cfg, n_games=3, opponents=TruthfulBidder(), seed=0)
    venv.reset()
    half = np.tile(np.array([1.0, 0.5, 0.0]), (3, 1))
    _, _, _, infos = venv.step(half)
    assert not any(i["won"] for i in infos)
    venv.env_method("set_opponents", "always_backoff")
    _, _, _, infos = venv.step(half)
    assert all(i["won"] for i in infos)
    assert venv.get_attr("seat") == [0, 0, 0]
    assert venv.get_attr("reward_mode", indices=[1]) == ["payoff"]
    assert venv.env_is_wrapped(Monitor) == [False, False, False]
    venv.set_attr("custom_flag", 3)
    assert venv.get_attr("custom_flag") == [3, 3, 3]
    with pytest.raises(ValueError, match="share one engine"):
        venv.env_method("set_opponents", "random", indices=[0])
    with pytest.raises(ValueError, match="share one engine"):
        venv.set_attr("custom_flag", 4, indices=0)
    with pytest.raises(ValueError, match="indices"):
        venv.get_attr("seat", indices=[7])


def test_seed_and_determinism() -> None:
    rng = np.random.default_rng(1)
    actions = [rng.random((4, 3)) for _ in range(30)]

    def rollout(seed_call: int | None, ctor_seed: int | None) -> list:
        venv = AuctionVecEnv(n_games=4, seed=ctor_seed)
        if seed_call is not None:
            venv.seed(seed_call)
        out = [venv.reset()]
        for a in actions:
            obs, rew, done, _ = venv.step(a)
            out += [obs, rew, done]
        return out

    a, b, c = rollout(None, 5), rollout(None, 5), rollout(5, 1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert all(np.array_equal(x, y) for x, y in zip(a, c))  # seed() overrides the constructor seed
    d = rollout(6, 5)
    assert not all(np.array_equal(x, y) for x, y in zip(a, d))


def test_bad_input() -> None:
    venv = AuctionVecEnv(n_games=2, seed=0)
    venv.reset()
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.array([[0.5, np.nan, 0.5], [0.5, 0.5, 0.5]]))
    _, _, _, infos = venv.step(np.array([[1.5, 0.5, 0.5], [0.5, 0.5, -2.0]]))
    assert [i["clipped_action"] for i in infos] == [1, 1]
    with pytest.raises(ValueError, match="n_games=0 is invalid"):
        AuctionVecEnv(n_games=0)
    with pytest.raises(ValueError, match="sync='later' is invalid: must be one of 'decision', 'step'"):
        AuctionVecEnv(sync="later")
    with pytest.raises(ValueError, match="reward_mode"):
        AuctionVecEnv(reward_mode="x")
    with pytest.raises(ValueError, match="unknown argument"):
        AuctionVecEnv(gamma=0.9)


def test_sb3_wrappers() -> None:
    venv = VecNormalize(
        VecMonitor(VecCheckNan(AuctionVecEnv(AuctionConfig.paper_sp(game_length=5), n_games=4, seed=0)))
    )
    venv.reset()
    episodes = 0
    for _ in range(12):
        _, _, _done, infos = venv.step(np.random.default_rng(0).random((4, 2)))
        episodes += sum("episode" in i for i in infos)
    assert episodes >= 4


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_games": 8},
        {"n_games": 4, "history": 4, "reward_mode": "payoff+extrinsic"},
        {"config": AuctionConfig.textbook_fp(), "n_games": 8, "action_mode": "shading"},
    ],
)
def test_ppo_learns_512_steps(kwargs: dict) -> None:
    venv = AuctionVecEnv(seed=0, **kwargs)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(512)
    assert model.num_timesteps >= 512
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (venv.num_envs, venv.action_space.shape[0])


def test_a2c_on_step_sync() -> None:
    venv = AuctionVecEnv(n_games=4, sync="step", seed=0)
    A2C("MlpPolicy", venv, n_steps=8, seed=0, device="cpu").learn(128)


def test_envs_package_imports_without_torch_and_exports_resolve() -> None:
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import sb3_draco.envs as E\n"
        "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules\n"
        "missing = [n for n in E.__all__ if n != 'AuctionVecEnv' and not hasattr(E, n)]\n"
        "assert not missing, missing\n"
        "assert E.AuctionVecEnv.__name__ == 'AuctionVecEnv'  # lazy: now stable_baselines3 is loaded\n"
        "assert 'stable_baselines3' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.slow
def test_ppo_approaches_truthful_bidding_in_second_price() -> None:
    # G1: truthful bidding is weakly dominant in SP. From a policy that starts at bid 0 (shading action 0),
    # PPO on the shading view raises the bid/value slope towards 1 (0.95 after 100k steps, measured).
    import torch as th

    th.set_num_threads(1)
    venv = AuctionVecEnv(AuctionConfig.textbook_sp(), n_games=16, action_mode="shading", seed=0)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=64,
        batch_size=256,
        gamma=0.0,
        learning_rate=3e-3,
        policy_kwargs={"log_std_init": -1.5, "net_arch": [32, 32]},
        seed=0,
        device="cpu",
    )
    model.learn(100_000)
    obs = venv.reset()
    values, bids = [], []
    for _ in range(20):
        action, _ = model.predict(obs, deterministic=True)
        values.append(obs[:, FEATURE_INDEX["private_value"]])
        bids.append(np.clip(action[:, 0], 0, 1) * venv.action_map.shading_max * values[-1])
        obs, *_ = venv.step(action)
    v, b = np.concatenate(values), np.concatenate(bids)
    slope = float(np.sum(b * v) / np.sum(v * v))
    assert 0.85 <= slope <= 1.15


def test_history_buffer_push_and_reset_per_row() -> None:
    from sb3_draco.envs import HistoryBuffer

    buf = HistoryBuffer(n_rows=3, nu=2, n_features=1)
    buf.push(np.array([[1.0], [2.0], [3.0]]))
    buf.push(np.array([[4.0], [5.0], [6.0]]), mask=np.array([True, False, True]))
    np.testing.assert_array_equal(buf.get()[..., 0], [[1, 4], [0, 2], [3, 6]])
    buf.reset(np.array([False, False, True]))
    np.testing.assert_array_equal(buf.get()[..., 0], [[1, 4], [0, 2], [0, 0]])
    buf.push(np.array([[7.0], [8.0], [9.0]]))
    np.testing.assert_array_equal(buf.get(np.array([0, 2]))[..., 0], [[4, 7], [0, 9]])
    assert not buf.windows.flags.writeable
    with pytest.raises(ValueError, match="shape"):
        buf.push(np.zeros((2, 1)))
