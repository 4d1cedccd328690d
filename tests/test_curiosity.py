"""Tests of the curiosity module and its VecEnv wrapper."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from delayed_reward_env import DelayedRewardEnv, DeterministicDriftEnv
from gymnasium import spaces
from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

from sb3_draco.common.curiosity import CuriosityModule, CuriosityReward

DRIFT = DeterministicDriftEnv()


def _params(module: th.nn.Module) -> list[th.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def _same(a: list[th.Tensor], b: list[th.Tensor]) -> bool:
    return all(th.equal(x, y) for x, y in zip(a, b, strict=True))


def _transitions(n: int, rng: np.random.Generator, low: float = -1.0, high: float = 1.0):
    states = rng.uniform(low, high, size=(n, 3))
    actions = rng.uniform(-1.0, 1.0, size=(n, 2))
    next_states = DeterministicDriftEnv.dynamics(states, actions)
    payoffs = -np.sum(next_states**2, axis=1)
    return states.astype(np.float32), actions.astype(np.float32), next_states.astype(np.float32), payoffs


def _rollout_transitions(n_steps: int, seed: int):
    """Random-action transitions from the env itself (true next observation at the episode end)."""
    env = DeterministicDriftEnv(horizon=25)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    data = []
    for _ in range(n_steps):
        action = rng.uniform(-1, 1, size=2).astype(np.float32)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        data.append((obs, action, next_obs, reward))
        obs = env.reset()[0] if terminated or truncated else next_obs
    return tuple(np.array(column) for column in zip(*data, strict=True))


def _train(module: CuriosityModule, data, n_steps: int, rng: np.random.Generator, lr: float = 1e-3) -> None:
    optimizer = th.optim.Adam(module.parameters(), lr=lr)
    n = len(data[3])
    for _ in range(n_steps):
        idx = rng.integers(0, n, size=64)
        stats = module.train_step(*(column[idx] for column in data), optimizer)
        assert np.isfinite(stats["loss"])


# --- the module -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("train_features", [True, False])
def test_forward_loss_falls_on_deterministic_env(train_features: bool) -> None:
    th.manual_seed(0)
    train = _rollout_transitions(3000, seed=0)
    held_out = _rollout_transitions(500, seed=1)
    module = CuriosityModule(DRIFT.observation_space, DRIFT.action_space, train_features=train_features)
    with th.no_grad():
        initial = module.losses(*held_out)
    _train(module, train, 300, np.random.default_rng(0))
    with th.no_grad():
        final = module.losses(*held_out)
    assert final.forward.mean() < 0.5 * initial.forward.mean()
    assert final.inverse.mean() < 0.5 * initial.inverse.mean()
    # The feature part alone also falls: with fixed random features this is dynamics learning, not collapse.
    state_initial = (initial.forward - initial.payoff).mean()
    state_final = (final.forward - final.payoff).mean()
    assert state_final < 0.5 * state_initial


@pytest.mark.parametrize("train_features", [True, False])
def test_intrinsic_reward_higher_on_novel_transitions(train_features: bool) -> None:
    th.manual_seed(1)
    rng = np.random.default_rng(1)
    region_a = _transitions(4000, rng, -1.0, -0.3)
    module = CuriosityModule(DRIFT.observation_space, DRIFT.action_space, train_features=train_features)
    _train(module, region_a, 300, rng)
    seen = _transitions(500, rng, -1.0, -0.3)
    novel = _transitions(500, rng, 0.3, 1.0)
    with th.no_grad():
        r_seen = module.intrinsic_reward(module.losses(*seen).forward, seen[3], xi=1.0)
        r_novel = module.intrinsic_reward(module.losses(*novel).forward, novel[3], xi=1.0)
    assert r_novel.mean() > 3.0 * r_seen.mean()
    assert (r_novel > r_seen.median()).float().mean() > 0.9


def test_intrinsic_reward_formula_and_normalisation() -> None:
    rng = np.random.default_rng(2)
    obs, actions, next_obs, payoffs = _transitions(64, rng)
    payoffs = 50.0 * payoffs  # money units
    module = CuriosityModule(DRIFT.observation_space, DRIFT.action_space)
    with th.no_grad():
        losses = module.losses(obs, actions, next_obs, payoffs)
        module.update_statistics(losses.forward, payoffs)
        u = th.as_tensor(payoffs, dtype=th.float32)
        # xi = 0: the payoff itself; epsilon multiplies it.
        th.testing.assert_close(module.intrinsic_reward(losses.forward, payoffs, 0.0), u)
        eps = th.linspace(0.0, 2.0, 64)
        th.testing.assert_close(module.intrinsic_reward(losses.forward, payoffs, 0.0, epsilon=eps), eps * u)
        # Normalised curiosity term: L_f / mean(L_f) * mean|u|, so its batch mean is the payoff scale.
        term = module.curiosity_term(losses.forward)
        assert float(term.mean()) == pytest.approx(float(np.abs(payoffs).mean()), rel=1e-4)
        r = module.intrinsic_reward(losses.forward, payoffs, 0.3, epsilon=eps)
        th.testing.assert_close(r, 0.3 * term + 0.7 * eps * u)
    literal = CuriosityModule(DRIFT.observation_space, DRIFT.action_space, normalize_forward_loss=False)
    with th.no_grad():
        lf = literal.losses(obs, actions, next_obs, payoffs).forward
        r = literal.intrinsic_reward(lf, payoffs, 0.25)
    th.testing.assert_close(r, 0.25 * lf + 0.75 * th.as_tensor(payoffs, dtype=th.float32))
    for xi in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="xi"):
            module.intrinsic_reward(losses.forward, payoffs, xi)


def test_curiosity_term_decays_as_the_model_learns() -> None:
    """Cumulative mean of L_f: once the model beats its own history the bonus falls below the payoff scale."""
    th.manual_seed(3)
    rng = np.random.default_rng(3)
    data = _transitions(3000, rng)
    module = CuriosityModule(DRIFT.observation_space, DRIFT.action_space)
    optimizer = th.optim.Adam(module.parameters(), lr=1e-3)
    for _ in range(200):
        idx = rng.integers(0, 3000, size=64)
        module.train_step(*(c[idx] for c in data), optimizer)
    fresh = _transitions(256, rng)
    with th.no_grad():
        term = module.curiosity_term(module.losses(*fresh).forward)
    assert float(term.mean()) < 0.5 * module.payoff_moments.abs_scale()


def test_module_nan_guards() -> None:
    rng = np.random.default_rng(4)
    obs, actions, next_obs, payoffs = _transitions(8, rng)
    module = CuriosityModule(DRIFT.observation_space, DRIFT.action_space)
    bad = obs.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="observations contain NaN"):
        module.losses(bad, actions, next_obs, payoffs)
    with pytest.raises(ValueError, match="actions contain NaN"):
        module.losses(obs, np.full_like(actions, np.nan), next_obs, payoffs)
    with pytest.raises(ValueError, match="payoffs contain inf"):
        module.losses(obs, actions, next_obs, np.full(8, np.inf))
    with th.no_grad():
        module.forward_net[-1].bias.fill_(float("nan"))
    with pytest.raises(RuntimeError, match="curiosity forward loss is NaN"):
        module.losses(obs, actions, next_obs, payoffs)


def test_module_with_history_extractor_and_discrete_actions() -> None:
    torch_layers = pytest.importorskip("sb3_draco.common.torch_layers")
    obs_space = spaces.Box(-1.0, 1.0, shape=(6, 4), dtype=np.float32)
    extractor = torch_layers.HistoryCNNHighway(obs_space, features_dim=16, filter_widths=(1, 2, 3))
    module = CuriosityModule(obs_space, spaces.Discrete(3), features_extractor=extractor)
    assert module.features_dim == 16
    rng = np.random.default_rng(5)
    obs = rng.uniform(-1, 1, size=(10, 6, 4)).astype(np.float32)
    next_obs = np.roll(obs, 1, axis=1)
    actions = rng.integers(0, 3, size=10)
    optimizer = th.optim.Adam(module.parameters(), lr=1e-3)
    before = _params(extractor)
    stats = module.train_step(obs, actions, next_obs, rng.normal(size=10), optimizer)
    assert set(stats) == {"forward_loss", "inverse_loss", "payoff_loss", "loss"}
    assert not _same(before, _params(extractor))
    assert module.losses(obs, actions, next_obs, np.zeros(10)).forward.shape == (10,)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"forward_loss_weight": 2.0}, "forward_loss_weight"), ({"features_dim": 0}, "features_dim")],
)
def test_module_bad_arguments(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        CuriosityModule(DRIFT.observation_space, DRIFT.action_space, **kwargs)
    with pytest.raises(TypeError, match="observation_space"):
        CuriosityModule(spaces.Discrete(3), DRIFT.action_space)


# --- the wrapper ----------------------------------------------------------------------------------------------
def _pendulum(n_envs: int = 1, seed: int = 0) -> VecMonitor:
    venv = DummyVecEnv([lambda: gym.make("Pendulum-v1")] * n_envs)
    venv.seed(seed)
    return VecMonitor(venv)


ALGOS = [
    (PPO, {"n_steps": 64, "batch_size": 32, "n_epochs": 1}),
    (A2C, {"n_steps": 8}),
    (SAC, {"learning_starts": 50, "batch_size": 32}),
    (TD3, {"learning_starts": 50, "batch_size": 32}),
]


@pytest.mark.parametrize(("algo", "kwargs"), ALGOS, ids=lambda x: getattr(x, "__name__", ""))
def test_stock_algorithms_learn_with_curiosity(algo, kwargs) -> None:
    env = CuriosityReward(_pendulum(), seed=0, batch_size=32, train_freq=2)
    before = _params(env.curiosity)
    model = algo("MlpPolicy", env, seed=0, **kwargs)
    model.learn(256)
    assert env.n_updates > 50
    assert not _same(before, _params(env.curiosity))
    assert np.isfinite(env.last_train_stats["forward_loss"])


def test_wrapper_trains_online_and_monitor_below_keeps_env_return() -> None:
    venv = DummyVecEnv([lambda: DeterministicDriftEnv(horizon=25)] * 2)
    venv.seed(0)
    env = CuriosityReward(VecMonitor(venv), xi=0.5, seed=0, batch_size=32)
    env.reset()
    rng = np.random.default_rng(0)
    totals = np.zeros(2)
    forward_losses = []
    for _ in range(400):
        _, rewards, dones, infos = env.step(rng.uniform(-1, 1, size=(2, 2)).astype(np.float32))
        raw = np.array([info["env_reward"] for info in infos])
        np.testing.assert_allclose(env.get_original_reward(), raw)
        assert rewards.dtype == np.float32 and not np.allclose(rewards, raw)
        totals += raw
        forward_losses.append(np.mean([info["curiosity_forward_loss"] for info in infos]))
        if dones.any():
            assert all("terminal_observation" in infos[i] for i in np.flatnonzero(dones))
            np.testing.assert_allclose(
                [infos[i]["episode"]["r"] for i in np.flatnonzero(dones)], totals[dones], rtol=1e-4
            )
            totals[dones] = 0.0
    assert np.mean(forward_losses[-50:]) < 0.5 * np.mean(forward_losses[:10])


def test_wrapper_uses_terminal_observation() -> None:
    """At an episode end, S' must be the terminal observation, not the reset observation."""
    venv = DummyVecEnv([lambda: DeterministicDriftEnv(horizon=3)])
    env = CuriosityReward(venv, seed=0, training=False)
    env.reset()
    actions = np.array([[0.3, -0.2]], dtype=np.float32)
    for _ in range(2):
        env.step(actions)
    last_obs = env._last_obs.copy()
    obs, _, dones, infos = env.step(actions)
    assert dones[0]
    with th.no_grad():
        expected = env.curiosity.losses(
            last_obs, actions, infos[0]["terminal_observation"][None], env.old_reward
        )
    assert infos[0]["curiosity_forward_loss"] == pytest.approx(float(expected.forward[0]), rel=1e-5)
    assert not np.allclose(obs[0], infos[0]["terminal_observation"])


def test_extrinsic_info_untouched_and_xi_zero_passes_reward() -> None:
    venv = DummyVecEnv([DelayedRewardEnv])
    env = CuriosityReward(venv, xi=0.0, seed=0)
    env.reset()
    for _ in range(8):
        _, rewards, dones, infos = env.step(np.full((1, 1), 0.25, dtype=np.float32))
        np.testing.assert_allclose(rewards, env.get_original_reward(), rtol=1e-6)
    assert dones[0] and infos[0]["extrinsic_reward"] == pytest.approx(0.25)


def test_training_false_freezes_everything() -> None:
    env = CuriosityReward(_pendulum(), seed=0, batch_size=8, training=False)
    before = _params(env.curiosity)
    env.reset()
    for _ in range(30):
        env.step(np.zeros((1, 1), dtype=np.float32))
    assert _same(before, _params(env.curiosity))
    assert env.buffer.size == 0 and env.n_updates == 0
    assert float(env.curiosity.forward_loss_moments.count) == 0.0


def test_save_load_round_trip(tmp_path) -> None:
    env = CuriosityReward(_pendulum(seed=1), seed=0, batch_size=16)
    env.reset()
    rng = np.random.default_rng(6)
    for _ in range(60):
        env.step(rng.uniform(-2, 2, size=(1, 1)).astype(np.float32))
    path = tmp_path / "curiosity.pkl"
    env.save(str(path))
    loaded = CuriosityReward.load(str(path), _pendulum(seed=2))
    assert loaded.n_updates == env.n_updates and loaded.buffer.size == env.buffer.size
    rewards, raw = [], []
    for wrapper in (env, loaded):
        wrapper.training = False
        wrapper.venv.seed(7)
        wrapper.reset()
        actions = np.random.default_rng(8).uniform(-2, 2, size=(20, 1, 1)).astype(np.float32)
        steps = [wrapper.step(a) for a in actions]
        rewards.append(np.array([step[1] for step in steps]))
        raw.append(np.array([[info["env_reward"] for info in step[3]] for step in steps]))
    np.testing.assert_array_equal(raw[0], raw[1])
    np.testing.assert_array_equal(rewards[0], rewards[1])
    assert not np.allclose(rewards[0], raw[0])
    with pytest.raises(ValueError, match="already initialised"):
        loaded.set_venv(_pendulum())


def test_seeded_wrappers_are_reproducible() -> None:
    runs = []
    for _ in range(2):
        env = CuriosityReward(_pendulum(seed=3), seed=5, batch_size=8)
        env.reset()
        actions = np.random.default_rng(9).uniform(-2, 2, size=(40, 1, 1)).astype(np.float32)
        runs.append(np.array([env.step(a)[1] for a in actions]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_wrapper_nan_guards() -> None:
    nan_env = DummyVecEnv(
        [lambda: gym.wrappers.TransformReward(gym.make("Pendulum-v1"), lambda r: float("nan"))]
    )
    env = CuriosityReward(nan_env)
    env.reset()
    with pytest.raises(ValueError, match="env rewards contain NaN"):
        env.step(np.zeros((1, 1), dtype=np.float32))
    env = CuriosityReward(_pendulum())
    env.reset()
    with pytest.raises(ValueError, match="actions contain NaN"):
        env.step(np.full((1, 1), np.nan, dtype=np.float32))
    nan_obs = DummyVecEnv(
        [lambda: gym.wrappers.TransformObservation(DeterministicDriftEnv(), lambda o: o * np.nan, None)]
    )
    env = CuriosityReward(nan_obs)
    with pytest.raises(ValueError, match="observations contain NaN"):
        env.reset()


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"xi": 1.5}, "xi"),
        ({"xi": -0.5}, "xi"),
        ({"learning_rate": -1e-3}, "learning_rate"),
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"batch_size": 0}, "batch_size"),
        ({"train_freq": 0}, "train_freq"),
        ({"buffer_size": 0}, "buffer_size"),
    ],
)
def test_wrapper_bad_arguments(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        CuriosityReward(_pendulum(), **kwargs)


def test_discrete_actions_with_ppo() -> None:
    venv = VecMonitor(DummyVecEnv([lambda: gym.make("CartPole-v1")]))
    env = CuriosityReward(venv, seed=0, batch_size=16)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0)
    model.learn(128)
    assert env.n_updates > 0 and env.buffer.actions.dtype == np.int64
