"""Tests of CholeskyActorCriticPolicy as a drop-in policy for stock PPO and A2C."""

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.utils import ConstantSchedule
from torch.distributions import MultivariateNormal

from sb3_draco.common.distributions import CholeskyGaussianDistribution
from sb3_draco.common.policies import CholeskyActorCriticPolicy

th.set_num_threads(1)

PPO_FAST = {"n_steps": 128, "batch_size": 64, "n_epochs": 2}


class TargetEnv(gym.Env):
    """Reach a state-dependent target in a 3-D action space; episodes of 16 steps."""

    def __init__(self, action_shape: tuple[int, ...] = (3,)) -> None:
        super().__init__()
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=action_shape, dtype=np.float32)
        self._obs = np.zeros(2, dtype=np.float32)
        self._t = 0

    def _target(self) -> np.ndarray:
        x, y = self._obs
        target = np.array([0.5 * x, 0.5 * y, 0.25 * (x + y)], dtype=np.float32)
        return np.resize(target, self.action_space.shape)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._t = 0
        self._obs = self.np_random.uniform(-1, 1, size=2).astype(np.float32)
        return self._obs.copy(), {}

    def step(self, action: np.ndarray):
        reward = -float(np.sum((np.asarray(action) - self._target()) ** 2))
        self._t += 1
        self._obs = self.np_random.uniform(-1, 1, size=2).astype(np.float32)
        return self._obs.copy(), reward, False, self._t >= 16, {}


def _make_policy(action_space: spaces.Space, **kwargs: Any) -> CholeskyActorCriticPolicy:
    observation_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    return CholeskyActorCriticPolicy(observation_space, action_space, ConstantSchedule(3e-4), **kwargs)


def _snapshot(policy: CholeskyActorCriticPolicy) -> dict[str, th.Tensor]:
    return {name: param.detach().clone() for name, param in policy.named_parameters()}


@pytest.mark.parametrize("algo_class", [PPO, A2C])
def test_learn_on_pendulum_updates_every_head(algo_class: type[PPO] | type[A2C]) -> None:
    kwargs = PPO_FAST if algo_class is PPO else {}
    model = algo_class(CholeskyActorCriticPolicy, "Pendulum-v1", seed=0, device="cpu", **kwargs)
    assert isinstance(model.policy, CholeskyActorCriticPolicy)
    assert isinstance(model.policy.action_dist, CholeskyGaussianDistribution)
    before = _snapshot(model.policy)
    model.learn(256)
    after = _snapshot(model.policy)
    for name in ("action_net.weight", "tril_net.weight", "tril_net.bias", "value_net.weight"):
        assert th.isfinite(after[name]).all(), name
        assert not th.equal(before[name], after[name]), f"{name} was not updated"
    obs = model.env.reset()
    action, _ = model.predict(obs, deterministic=False)
    assert action.shape == (1, 1)
    assert np.all(np.abs(action) <= 2.0)


def test_rollouts_store_unclipped_actions_and_predict_clips() -> None:
    """SB3's Box convention: the buffer keeps the raw sample, the env and predict() see clipped actions."""
    model = PPO(
        CholeskyActorCriticPolicy,
        "Pendulum-v1",
        seed=1,
        device="cpu",
        policy_kwargs={"log_diag_init": math.log(5.0)},
        **PPO_FAST,
    )
    model.learn(128)
    stored = model.rollout_buffer.actions
    assert np.any(np.abs(stored) > 2.0), "with std 5 some stored actions should lie outside [-2, 2]"
    obs = np.zeros((64, 3), dtype=np.float32)
    actions, _ = model.predict(obs, deterministic=False)
    assert actions.shape == (64, 1)
    assert np.all(actions >= -2.0) and np.all(actions <= 2.0)


def test_save_load_round_trip(tmp_path: Path) -> None:
    env = TargetEnv()
    policy_kwargs = {"log_diag_init": -0.7, "min_diag": 1e-3, "net_arch": {"pi": [32], "vf": [16]}}
    model = PPO(CholeskyActorCriticPolicy, env, seed=3, device="cpu", policy_kwargs=policy_kwargs, **PPO_FAST)
    model.learn(128)
    obs = np.stack([env.observation_space.sample() for _ in range(20)])
    expected, _ = model.predict(obs, deterministic=True)
    expected_stats = model.policy.distribution_stats(obs)

    model.save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip", device="cpu")
    assert isinstance(loaded.policy, CholeskyActorCriticPolicy)
    assert loaded.policy.log_diag_init == -0.7
    assert loaded.policy.min_diag == 1e-3
    assert loaded.policy.action_dist.min_diag == 1e-3
    actions, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, expected)
    for key, value in loaded.policy.distribution_stats(obs).items():
        np.testing.assert_array_equal(value, expected_stats[key])

    # Policy-only save/load goes through _get_constructor_parameters.
    model.policy.save(tmp_path / "policy.pt")
    policy = CholeskyActorCriticPolicy.load(tmp_path / "policy.pt", device="cpu")
    assert (policy.log_diag_init, policy.min_diag) == (-0.7, 1e-3)
    actions, _ = policy.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, expected)


def test_a2c_save_load_round_trip(tmp_path: Path) -> None:
    model = A2C(CholeskyActorCriticPolicy, "Pendulum-v1", seed=4, device="cpu")
    model.learn(50)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(10, 3)).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "a2c.zip")
    actions, _ = A2C.load(tmp_path / "a2c.zip", device="cpu").predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, expected)


def test_distribution_stats_keys_shapes_and_initial_values() -> None:
    policy = _make_policy(spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32), log_diag_init=-1.2)
    obs = np.random.default_rng(1).uniform(-1, 1, size=(32, 2)).astype(np.float32)
    stats = policy.distribution_stats(obs)
    assert set(stats) == {"scale_tril_diag", "std", "correlation"}
    assert stats["scale_tril_diag"].shape == (3,)
    assert stats["std"].shape == (3,)
    assert stats["correlation"].shape == (3, 3)
    assert all(isinstance(value, np.ndarray) for value in stats.values())
    # ortho_init must not disturb the Cholesky head: std exp(log_diag_init), no correlation, for any state.
    np.testing.assert_allclose(stats["scale_tril_diag"], math.exp(-1.2), rtol=1e-5)
    np.testing.assert_allclose(stats["std"], math.exp(-1.2), rtol=1e-5)
    np.testing.assert_allclose(stats["correlation"], np.eye(3), atol=1e-6)
    # A single (unbatched) observation and a tensor batch work too; the training mode is restored.
    policy.set_training_mode(True)
    assert policy.distribution_stats(obs[0])["correlation"].shape == (3, 3)
    assert policy.distribution_stats(th.as_tensor(obs))["std"].shape == (3,)
    assert policy.training


def test_distribution_stats_follow_the_state_dependent_factor() -> None:
    policy = _make_policy(spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32), net_arch=[8])
    with th.no_grad():
        policy.tril_net.weight.normal_(0.0, 1.0, generator=th.Generator().manual_seed(0))
    obs = np.random.default_rng(2).uniform(-1, 1, size=(16, 2)).astype(np.float32)
    obs_tensor, _ = policy.obs_to_tensor(obs)
    with th.no_grad():
        dist = policy.get_distribution(obs_tensor)
        scale_tril = dist.scale_tril
    assert not th.allclose(scale_tril[0], scale_tril[1]), "L must depend on the state"
    stats = policy.distribution_stats(obs)
    np.testing.assert_allclose(
        stats["scale_tril_diag"], th.diagonal(scale_tril, dim1=-2, dim2=-1).mean(0).numpy(), rtol=1e-6
    )
    np.testing.assert_allclose(stats["correlation"], dist.correlation().mean(0).numpy(), rtol=1e-6)
    assert abs(stats["correlation"][1, 0]) > 1e-3
    np.testing.assert_allclose(stats["correlation"], stats["correlation"].T, atol=1e-6)


def test_evaluate_actions_matches_multivariate_normal() -> None:
    policy = _make_policy(spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32))
    with th.no_grad():
        policy.tril_net.weight.normal_(0.0, 0.5, generator=th.Generator().manual_seed(1))
    obs = th.rand(10, 2, generator=th.Generator().manual_seed(2)) * 2 - 1
    actions = th.randn(10, 3, generator=th.Generator().manual_seed(3))
    values, log_prob, entropy = policy.evaluate_actions(obs, actions)
    assert (
        values.shape == (10, 1) and log_prob.shape == (10,) and entropy is not None and entropy.shape == (10,)
    )
    with th.no_grad():
        latent_pi = policy.mlp_extractor.forward_actor(policy.extract_features(obs))
        mean = policy.action_net(latent_pi)
        scale_tril = policy.action_dist.tril_from_params(policy.tril_net(latent_pi))
    reference = MultivariateNormal(mean, covariance_matrix=scale_tril @ scale_tril.transpose(-1, -2))
    th.testing.assert_close(log_prob.detach(), reference.log_prob(actions), atol=1e-5, rtol=1e-5)
    th.testing.assert_close(entropy.detach(), reference.entropy(), atol=1e-5, rtol=1e-5)
    sampled, sampled_values, sampled_log_prob = policy(obs)
    assert sampled.shape == (10, 3) and sampled_values.shape == (10, 1) and sampled_log_prob.shape == (10,)


def test_multi_dimensional_box_action_is_flattened() -> None:
    env = TargetEnv(action_shape=(2, 2))
    model = PPO(CholeskyActorCriticPolicy, env, seed=5, device="cpu", **PPO_FAST)
    assert model.policy.action_dist.action_dim == 4
    model.learn(128)
    action, _ = model.predict(env.observation_space.sample(), deterministic=True)
    assert action.shape == (2, 2)
    assert model.policy.distribution_stats(env.observation_space.sample()[None])["correlation"].shape == (
        4,
        4,
    )


def test_separate_feature_extractors() -> None:
    policy = _make_policy(spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32), share_features_extractor=False)
    assert policy.pi_features_extractor is not policy.vf_features_extractor
    obs = th.rand(4, 2) * 2 - 1
    values, log_prob, entropy = policy.evaluate_actions(obs, th.zeros(4, 3))
    assert values.shape == (4, 1) and log_prob.shape == (4,) and entropy is not None
    np.testing.assert_allclose(policy.distribution_stats(obs.numpy())["std"], 1.0, rtol=1e-5)


def test_seeded_runs_are_reproducible() -> None:
    def run() -> dict[str, th.Tensor]:
        model = PPO(CholeskyActorCriticPolicy, TargetEnv(), seed=7, device="cpu", **PPO_FAST)
        model.learn(256)
        return _snapshot(model.policy)

    first, second = run(), run()
    for name, value in first.items():
        assert th.equal(value, second[name]), name


@pytest.mark.parametrize(
    "action_space", [spaces.Discrete(3), spaces.MultiDiscrete([2, 3]), spaces.MultiBinary(2)]
)
def test_non_box_action_space_is_rejected(action_space: spaces.Space) -> None:
    with pytest.raises(ValueError, match=r"spaces\.Box action space"):
        _make_policy(action_space)


def test_non_box_action_space_is_rejected_by_ppo() -> None:
    with pytest.raises(ValueError, match=r"spaces\.Box action space"):
        PPO(CholeskyActorCriticPolicy, "CartPole-v1", device="cpu")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"log_diag_init": float("nan")}, "log_diag_init"),
        ({"log_diag_init": float("inf")}, "log_diag_init"),
        ({"log_diag_init": -20.0}, "log_diag_init"),
        ({"min_diag": 0.0}, "min_diag"),
        ({"min_diag": -1.0}, "min_diag"),
        ({"min_diag": float("nan")}, "min_diag"),
        ({"use_sde": True}, "use_sde"),
        ({"squash_output": True}, "squash_output"),
        ({"log_std_init": -1.0}, "log_diag_init instead"),
    ],
)
def test_invalid_kwargs_raise_value_error(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _make_policy(spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32), **kwargs)


def test_per_dimension_log_diag_init_sets_each_initial_std() -> None:
    policy = _make_policy(spaces.Box(0.0, 1.0, shape=(3,), dtype=np.float32), log_diag_init=[0.0, -3.0, -1.0])
    assert policy.log_diag_init == (0.0, -3.0, -1.0)
    assert isinstance(policy.log_diag_init, tuple)
    obs = np.random.default_rng(2).uniform(-1, 1, size=(32, 2)).astype(np.float32)
    stats = policy.distribution_stats(obs)
    # ortho_init leaves the Cholesky head alone: std exp(log_diag_init[i]) in dimension i, for every state.
    np.testing.assert_allclose(stats["std"], np.exp([0.0, -3.0, -1.0]), rtol=1e-5)
    np.testing.assert_allclose(stats["scale_tril_diag"], np.exp([0.0, -3.0, -1.0]), rtol=1e-5)
    np.testing.assert_allclose(stats["correlation"], np.eye(3), atol=1e-6)
    # The same initial std per dimension as a policy built with each value as a float.
    for i, value in enumerate((0.0, -3.0, -1.0)):
        scalar = _make_policy(spaces.Box(0.0, 1.0, shape=(3,), dtype=np.float32), log_diag_init=value)
        assert th.equal(policy.tril_net.bias[i], scalar.tril_net.bias[i])


def test_per_dimension_log_diag_init_survives_save_load(tmp_path: Path) -> None:
    env = TargetEnv()
    policy_kwargs = {"log_diag_init": [-0.5, -2.0, 0.25], "net_arch": [16]}
    model = PPO(CholeskyActorCriticPolicy, env, seed=5, device="cpu", policy_kwargs=policy_kwargs, **PPO_FAST)
    assert model.policy.log_diag_init == (-0.5, -2.0, 0.25)
    model.learn(128)
    obs = np.stack([env.observation_space.sample() for _ in range(20)])
    expected, _ = model.predict(obs, deterministic=True)
    expected_stats = model.policy.distribution_stats(obs)
    model.save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip", device="cpu")
    assert loaded.policy.log_diag_init == (-0.5, -2.0, 0.25)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], expected)
    for key, value in loaded.policy.distribution_stats(obs).items():
        np.testing.assert_array_equal(value, expected_stats[key])
    model.policy.save(tmp_path / "policy.pt")
    policy = CholeskyActorCriticPolicy.load(tmp_path / "policy.pt", device="cpu")
    assert policy.log_diag_init == (-0.5, -2.0, 0.25)
    np.testing.assert_array_equal(policy.predict(obs, deterministic=True)[0], expected)


def test_draco2_without_fsp_takes_a_per_dimension_log_diag_init(tmp_path: Path) -> None:
    from test_draco2 import tiny_kwargs, vec_env

    from sb3_draco import DRACO2

    kwargs = tiny_kwargs("DracoPolicy", fsp=False)
    kwargs["policy_kwargs"]["log_diag_init"] = (0.0, -2.5)
    model = DRACO2("DracoPolicy", vec_env(2, history=True), variant="sht", **kwargs)
    obs = model.env.reset()
    np.testing.assert_allclose(model.policy.distribution_stats(obs)["std"], np.exp([0.0, -2.5]), rtol=1e-5)
    model.learn(32)
    model.save(tmp_path / "draco2.zip")
    loaded = DRACO2.load(tmp_path / "draco2.zip", env=vec_env(2, history=True), device="cpu")
    assert loaded.policy.log_diag_init == (0.0, -2.5)
    for name, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[name]), name


@pytest.mark.parametrize(
    ("log_diag_init", "error", "match"),
    [
        (
            (-1.0,),
            ValueError,
            r"log_diag_init must have one entry per action dimension \(length action_dim=2\)",
        ),
        ((-1.0, 0.0, 1.0), ValueError, r"length action_dim=2\), got length 3"),
        ((-1.0, float("nan")), ValueError, r"log_diag_init\[1\] must be finite"),
        ((-20.0, 0.0), ValueError, r"log_diag_init\[0\] must be finite and in \(log\(min_diag\), 20.0\]"),
        ((0.0, 21.0), ValueError, r"log_diag_init\[1\] .*got 21.0"),
        ("ab", TypeError, "log_diag_init"),
        ((0.0, "1"), TypeError, r"log_diag_init\[1\] must be a float"),
    ],
)
def test_bad_per_dimension_log_diag_init_is_refused(
    log_diag_init: Any, error: type[Exception], match: str
) -> None:
    with pytest.raises(error, match=match):
        _make_policy(spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32), log_diag_init=log_diag_init)


@pytest.mark.slow
def test_ppo_learns_a_state_dependent_target() -> None:
    env = Monitor(TargetEnv())
    model = PPO(
        CholeskyActorCriticPolicy,
        env,
        seed=0,
        device="cpu",
        n_steps=512,
        batch_size=64,
        learning_rate=1e-3,
        policy_kwargs={"log_diag_init": -0.5},
    )
    before, _ = evaluate_policy(model, env, n_eval_episodes=20, deterministic=True)
    model.learn(20_000)
    after, _ = evaluate_policy(model, env, n_eval_episodes=20, deterministic=True)
    # A zero action scores about -16 * (0.25 * 2/3 + 0.0625 * 2/3) ~ -3.3; the target itself scores 0.
    assert after > -0.5
    assert after > before
    assert model.policy.distribution_stats(np.zeros((1, 2), dtype=np.float32))["std"].max() < math.exp(-0.5)
