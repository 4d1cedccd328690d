"""Tests of the attention credit assigner and its VecEnv wrapper."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from delayed_reward_env import DelayedRewardEnv, random_delayed_episodes
from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

from sb3_draco.common.credit_assignment import AttentionCreditAssigner
from sb3_draco.common.credit_reward import CreditAssignmentReward
from sb3_draco.common.curiosity import CuriosityReward

NU, K = 8, 3


def _params(module: th.nn.Module) -> list[th.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def _same(a: list[th.Tensor], b: list[th.Tensor]) -> bool:
    return all(th.equal(x, y) for x, y in zip(a, b, strict=True))


def _delayed_venv(n_envs: int = 2, seed: int = 0, **kwargs) -> VecMonitor:
    venv = DummyVecEnv([lambda: DelayedRewardEnv(nu=NU, decisive_step=K, **kwargs)] * n_envs)
    venv.seed(seed)
    return VecMonitor(venv)


@pytest.fixture(scope="module")
def trained_assigner() -> tuple[AttentionCreditAssigner, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """An assigner trained on windows of random-action episodes, plus held-out windows."""
    rng = np.random.default_rng(0)
    features, payoffs, extrinsic = random_delayed_episodes(2000, rng, nu=NU, decisive_step=K)
    held_out = random_delayed_episodes(300, rng, nu=NU, decisive_step=K)
    th.manual_seed(0)
    assigner = AttentionCreditAssigner(features.shape[2], nu=NU, hidden_dim=32)
    optimizer = th.optim.Adam(assigner.parameters(), lr=3e-3)
    for _ in range(300):
        idx = rng.integers(0, len(extrinsic), size=64)
        assigner.train_on_signal(features[idx], payoffs[idx], extrinsic[idx], optimizer)
    return assigner, held_out


# --- the assigner ---------------------------------------------------------------------------------------------
def test_credit_goes_to_the_decisive_step(trained_assigner) -> None:
    """Only the action at step K decides the signal; payoffs are noise: the credit must land on step K."""
    assigner, (features, payoffs, extrinsic) = trained_assigner
    with th.no_grad():
        epsilon = assigner.weights(features, payoffs).numpy()
        outputs, _ = assigner(features, payoffs)
    mean = epsilon.mean(axis=0)
    assert int(np.argmax(mean)) == K
    assert mean[K] > 2.0 / NU
    assert mean[K] > 3 * np.delete(mean, K).max()
    # The r_e prediction is informative too (the weights are not a by-product of a failed fit).
    predicted = outputs[:, -1].numpy() * assigner.extrinsic_moments.abs_scale()
    assert np.corrcoef(predicted, extrinsic)[0, 1] > 0.8
    entropy = AttentionCreditAssigner.attention_entropy(th.as_tensor(epsilon)).mean().item()
    assert entropy < 0.5 * math.log(NU)


def test_fresh_assigner_is_uniform_and_rows_sum_to_one() -> None:
    rng = np.random.default_rng(1)
    features = rng.normal(size=(5, NU, 4)).astype(np.float32)
    payoffs = rng.normal(size=(5, NU)).astype(np.float32)
    mask = np.ones((5, NU), dtype=bool)
    mask[1, :3] = False  # left padding (the wrapper's layout)
    mask[2, 6:] = False  # right padding
    options = [
        ("additive", "input", "learned"),
        ("dot", "input", "learned"),
        ("additive", "encoder", "decoder"),
    ]
    for attention, values, signal_query in options:
        assigner = AttentionCreditAssigner(
            4, nu=NU, hidden_dim=16, attention=attention, values=values, signal_query=signal_query
        )
        with th.no_grad():
            eps = assigner.weights(features, payoffs, mask=mask).numpy()
        np.testing.assert_allclose(eps.sum(axis=1), 1.0, rtol=1e-6)
        assert np.all(eps[~mask] == 0.0)
        n_valid = mask.sum(axis=1, keepdims=True)
        np.testing.assert_allclose(eps[mask], np.broadcast_to(1.0 / n_valid, mask.shape)[mask], rtol=1e-6)
        with th.no_grad():
            entropy = AttentionCreditAssigner.attention_entropy(th.as_tensor(eps)).numpy()
        np.testing.assert_allclose(entropy, np.log(n_valid[:, 0]), rtol=1e-5)


def test_rows_sum_to_one_after_training(trained_assigner) -> None:
    assigner, (features, payoffs, _) = trained_assigner
    mask = np.ones(payoffs.shape, dtype=bool)
    mask[::2, :2] = False
    with th.no_grad():
        eps = assigner.weights(features, payoffs, mask=mask).numpy()
        _, attention = assigner(features, payoffs, mask=mask)
    np.testing.assert_allclose(eps.sum(axis=1), 1.0, rtol=1e-5)
    assert np.all(eps[~mask] == 0.0)
    rows = attention.sum(dim=-1).numpy()
    np.testing.assert_allclose(rows[:, -1], 1.0, rtol=1e-5)
    np.testing.assert_allclose(rows[:, :-1][mask], 1.0, rtol=1e-5)


def test_padding_side_and_content_do_not_matter(trained_assigner) -> None:
    """A window of n steps gives the same weights and outputs whatever the padding side or padding values."""
    assigner, (features, payoffs, _) = trained_assigner
    n = 5
    left_f = np.full_like(features[:10], 7.0)  # garbage in the padding
    left_p = np.full_like(payoffs[:10], -3.0)
    left_f[:, NU - n :] = features[:10, :n]
    left_p[:, NU - n :] = payoffs[:10, :n]
    left_mask = np.zeros(left_p.shape, dtype=bool)
    left_mask[:, NU - n :] = True
    right_f = np.zeros_like(features[:10])
    right_p = np.zeros_like(payoffs[:10])
    right_f[:, :n] = features[:10, :n]
    right_p[:, :n] = payoffs[:10, :n]
    with th.no_grad():
        out_l, att_l = assigner(left_f, left_p, mask=left_mask)
        out_r, att_r = assigner(right_f, right_p, mask=np.roll(left_mask, -(NU - n), axis=1))
    np.testing.assert_allclose(out_l[:, NU - n : NU].numpy(), out_r[:, :n].numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(out_l[:, -1].numpy(), out_r[:, -1].numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(att_l[:, -1, NU - n :].numpy(), att_r[:, -1, :n].numpy(), rtol=1e-5, atol=1e-7)
    assert np.all(out_l[:, : NU - n].numpy() == 0.0)


@pytest.mark.parametrize("attention", ["additive", "dot"])
@pytest.mark.parametrize("signal_query", ["learned", "decoder"])
def test_weights_equal_the_last_attention_row_of_the_full_model(attention: str, signal_query: str) -> None:
    """``weights`` and ``credit_multipliers`` run only what the r_e output needs; that is the last attention row
    of the whole model, for padded windows on either side, with actions."""
    th.manual_seed(3)
    assigner = AttentionCreditAssigner(5, nu=6, hidden_dim=16, action_dim=2, attention=attention)
    assigner.signal_query = signal_query
    with th.no_grad():  # a fresh assigner is uniform: move the scores off zero first
        for p in assigner.parameters():
            p.add_(0.3 * th.randn_like(p))
    feats, pays, acts = th.randn(9, 6, 5), th.randn(9, 6), th.randn(9, 6, 2)
    mask = th.ones(9, 6, dtype=th.bool)
    mask[1, :2] = False  # padding before
    mask[2, 4:] = False  # padding after
    mask[3, :5] = False  # one valid step
    with th.no_grad():
        full = assigner(feats, pays, acts, mask)[1][:, -1, :]
        weights = assigner.weights(feats, pays, acts, mask)
        multipliers = assigner.credit_multipliers(feats, pays, acts, mask)
    assert float(full[0].std()) > 1e-3  # not uniform
    th.testing.assert_close(weights, full, rtol=1e-5, atol=1e-7)
    th.testing.assert_close(multipliers, full * mask.sum(dim=1, keepdim=True), rtol=1e-5, atol=1e-6)


def test_no_signal_changes_nothing() -> None:
    rng = np.random.default_rng(2)
    assigner = AttentionCreditAssigner(3, nu=4, hidden_dim=8)
    optimizer = th.optim.Adam(assigner.parameters(), lr=1e-2)
    before = _params(assigner)
    state = {k: v.clone() for k, v in assigner.state_dict().items()}
    loss = assigner.train_on_signal(
        rng.normal(size=(6, 4, 3)), rng.normal(size=(6, 4)), np.full(6, np.nan), optimizer, n_updates=3
    )
    assert math.isnan(loss)
    assert _same(before, _params(assigner))
    assert all(th.equal(state[k], v) for k, v in assigner.state_dict().items())
    # With a signal on one row, parameters move.
    extrinsic = np.full(6, np.nan)
    extrinsic[2] = 1.5
    loss = assigner.train_on_signal(rng.normal(size=(6, 4, 3)), rng.normal(size=(6, 4)), extrinsic, optimizer)
    assert math.isfinite(loss)
    assert not _same(before, _params(assigner))
    assert float(assigner.extrinsic_moments.count) == 1.0


def test_actions_input_and_shape_errors() -> None:
    assigner = AttentionCreditAssigner(3, nu=4, hidden_dim=8, action_dim=2)
    feats, pay = th.zeros(2, 4, 3), th.zeros(2, 4)
    assert assigner.weights(feats, pay, actions=th.ones(2, 4, 2)).shape == (2, 4)
    with pytest.raises(ValueError, match="actions"):
        assigner.weights(feats, pay)
    with pytest.raises(ValueError, match="features must have shape"):
        assigner.weights(th.zeros(2, 5, 3), th.zeros(2, 5), actions=th.ones(2, 5, 2))
    with pytest.raises(ValueError, match="contiguous"):
        mask = th.tensor([[True, False, True, True]] * 2)
        assigner.weights(feats, pay, actions=th.ones(2, 4, 2), mask=mask)
    with pytest.raises(ValueError, match="at least one valid"):
        assigner.weights(feats, pay, actions=th.ones(2, 4, 2), mask=th.zeros(2, 4, dtype=th.bool))


def test_assigner_nan_guards() -> None:
    assigner = AttentionCreditAssigner(3, nu=4, hidden_dim=8)
    optimizer = th.optim.SGD(assigner.parameters(), lr=0.1)
    feats, pay = th.zeros(2, 4, 3), th.ones(2, 4)
    with pytest.raises(ValueError, match="features contain NaN"):
        assigner.weights(th.full((2, 4, 3), float("nan")), pay)
    with pytest.raises(ValueError, match="payoffs contain NaN"):
        assigner.weights(feats, th.full((2, 4), float("nan")))
    with pytest.raises(ValueError, match="extrinsic rewards contain inf"):
        assigner.train_on_signal(feats, pay, th.tensor([1.0, float("inf")]), optimizer)
    with th.no_grad():
        assigner.head[-1].bias.fill_(float("nan"))
    with pytest.raises(RuntimeError, match="credit assignment loss is NaN"):
        assigner.train_on_signal(feats, pay, th.tensor([1.0, 2.0]), optimizer)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"nu": 0}, "nu"),
        ({"extrinsic_loss_weight": 1.5}, "extrinsic_loss_weight"),
        ({"input_dim": 0}, "input_dim"),
    ],
)
def test_assigner_bad_arguments(kwargs: dict, name: str) -> None:
    args = {"input_dim": 3, **kwargs}
    with pytest.raises(ValueError, match=name):
        AttentionCreditAssigner(**args)


# --- the wrapper ----------------------------------------------------------------------------------------------
def test_fresh_wrapper_returns_the_payoffs() -> None:
    """A fresh assigner is exactly uniform (zero-initialised score vector), so n * epsilon_t = 1."""
    env = CreditAssignmentReward(_delayed_venv(), nu=NU, seed=0, training=False)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(3 * NU):
        _, rewards, _, infos = env.step(rng.uniform(-1, 1, size=(2, 1)).astype(np.float32))
        raw = np.array([info["env_reward"] for info in infos])
        np.testing.assert_allclose(rewards, raw, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(env.get_original_reward(), raw)


def test_wrapper_learns_credit_and_follows_the_reward_rule() -> None:
    env = CreditAssignmentReward(
        _delayed_venv(n_envs=4), nu=NU, seed=0, hidden_dim=32, learning_rate=3e-3, n_updates=6
    )
    env.reset()
    rng = np.random.default_rng(1)
    credit = np.zeros(NU)
    n_episodes = 80
    for episode in range(n_episodes):
        for t in range(NU):
            actions = rng.uniform(-1, 1, size=(4, 1)).astype(np.float32)
            _, rewards, dones, infos = env.step(actions)
            raw = np.array([info["env_reward"] for info in infos])
            weights = np.array([info["credit_weight"] for info in infos])
            np.testing.assert_allclose(rewards, weights * raw, rtol=1e-5, atol=1e-6)
            if not dones.any() and (episode < 3 or episode >= n_episodes - 10):
                # The documented rule, recomputed from the window: n_valid * epsilon of the newest step.
                with th.no_grad():
                    eps = env.assigner.weights(
                        env.featurize(env.window.features), env.window.payoffs, mask=env.window.mask
                    ).numpy()
                np.testing.assert_allclose(weights, env.window.n_valid * eps[:, -1], rtol=1e-5)
                assert np.all(env.window.n_valid == t + 1)
            if episode >= n_episodes - 20:
                credit[t] += weights.mean() / 20
    assert env.n_signals == 4 * n_episodes
    # Causal credit: the decisive step's payoff is amplified (at most n_valid = K + 1 is possible), the steps
    # after it are damped. Steps before it are inflated too: a partial window's weights must sum to 1 over
    # the steps seen so far (documented limitation of the causal rule).
    assert credit[K] > 2.0
    assert credit[K] > 2.0 * credit[K + 1 :].max()
    held_out = random_delayed_episodes(200, np.random.default_rng(5), nu=NU, decisive_step=K)
    with th.no_grad():
        eps = env.assigner.weights(held_out[0], held_out[1]).numpy().mean(axis=0)
    assert int(np.argmax(eps)) == K
    assert eps[K] > 2.0 / NU


def test_extrinsic_weight_adds_signal_and_info_untouched() -> None:
    env = CreditAssignmentReward(_delayed_venv(), nu=NU, seed=0, training=False, extrinsic_weight=1.0)
    env.reset()
    for t in range(NU):
        _, rewards, dones, infos = env.step(np.full((2, 1), 0.5, dtype=np.float32))
        raw = np.array([info["env_reward"] for info in infos])
        if t < NU - 1:
            np.testing.assert_allclose(rewards, raw, rtol=1e-5, atol=1e-6)
    assert dones.all()
    for i, info in enumerate(infos):
        assert info["extrinsic_reward"] == pytest.approx(0.5)
        assert rewards[i] == pytest.approx(raw[i] + 0.5, rel=1e-5)


def test_monitor_below_keeps_env_return() -> None:
    env = CreditAssignmentReward(_delayed_venv(), nu=NU, seed=0, extrinsic_weight=1.0)
    env.reset()
    total = np.zeros(2)
    rng = np.random.default_rng(3)
    for _ in range(NU):
        _, _, dones, infos = env.step(rng.uniform(-1, 1, size=(2, 1)).astype(np.float32))
        total += [info["env_reward"] for info in infos]
    assert dones.all()
    np.testing.assert_allclose([info["episode"]["r"] for info in infos], total, rtol=1e-4)


def test_no_signal_no_training_and_training_false_freezes() -> None:
    venv = DummyVecEnv([lambda: gym.make("Pendulum-v1")])
    env = CreditAssignmentReward(venv, nu=4, seed=0)
    before = _params(env.assigner)
    env.reset()
    for _ in range(20):
        env.step(np.zeros((1, 1), dtype=np.float32))
    assert _same(before, _params(env.assigner))
    assert env.n_signals == 0
    frozen = CreditAssignmentReward(_delayed_venv(), nu=NU, seed=0, training=False)
    before = _params(frozen.assigner)
    frozen.reset()
    for _ in range(2 * NU):
        frozen.step(np.zeros((2, 1), dtype=np.float32))
    assert _same(before, _params(frozen.assigner))
    assert frozen.n_signals == 0 and float(frozen.assigner.extrinsic_moments.count) == 0.0


def test_save_load_round_trip(tmp_path) -> None:
    env = CreditAssignmentReward(_delayed_venv(seed=4), nu=NU, seed=0)
    env.reset()
    rng = np.random.default_rng(4)
    for _ in range(4 * NU):
        env.step(rng.uniform(-1, 1, size=(2, 1)).astype(np.float32))
    assert env.n_signals > 0
    path = tmp_path / "credit.pkl"
    env.save(str(path))
    loaded = CreditAssignmentReward.load(str(path), _delayed_venv(seed=9))
    assert loaded.n_signals == env.n_signals
    rewards = []
    for wrapper in (env, loaded):
        wrapper.training = False
        wrapper.venv.seed(11)
        wrapper.reset()
        actions = np.random.default_rng(12).uniform(-1, 1, size=(2 * NU, 2, 1)).astype(np.float32)
        rewards.append(np.array([wrapper.step(a)[1] for a in actions]))
    np.testing.assert_array_equal(rewards[0], rewards[1])
    with pytest.raises(ValueError, match="already initialised"):
        loaded.set_venv(_delayed_venv())


def test_seeded_wrappers_are_reproducible() -> None:
    runs = []
    for _ in range(2):
        env = CreditAssignmentReward(_delayed_venv(seed=3), nu=NU, seed=5, n_updates=2, batch_size=4)
        env.reset()
        actions = np.random.default_rng(9).uniform(-1, 1, size=(3 * NU, 2, 1)).astype(np.float32)
        runs.append(np.array([env.step(a)[1] for a in actions]))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0][-NU:], 0.0)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"nu": 0}, "nu"),
        ({"learning_rate": -1e-3}, "learning_rate"),
        ({"extrinsic_weight": -1.0}, "extrinsic_weight"),
        ({"batch_size": 0}, "batch_size"),
        ({"n_updates": 0}, "n_updates"),
    ],
)
def test_wrapper_bad_arguments(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        CreditAssignmentReward(_delayed_venv(), **kwargs)


def test_wrapper_nan_guards() -> None:
    nan_env = DummyVecEnv([lambda: gym.wrappers.TransformReward(DelayedRewardEnv(), lambda r: float("nan"))])
    env = CreditAssignmentReward(nan_env, nu=NU)
    env.reset()
    with pytest.raises(ValueError, match="env rewards contain NaN"):
        env.step(np.zeros((1, 1), dtype=np.float32))
    env = CreditAssignmentReward(_delayed_venv(), nu=NU)
    env.reset()
    with pytest.raises(ValueError, match="actions contain NaN"):
        env.step(np.full((2, 1), np.nan, dtype=np.float32))
    inf_env = DummyVecEnv([lambda: DelayedRewardEnv(nu=2, decisive_step=0, signal_scale=float("inf"))])
    env = CreditAssignmentReward(inf_env, nu=2)
    env.reset()
    env.step(np.ones((1, 1), dtype=np.float32))
    with pytest.raises(ValueError, match="extrinsic_reward"):
        env.step(np.ones((1, 1), dtype=np.float32))


ALGOS = [
    (PPO, {"n_steps": 32, "batch_size": 32, "n_epochs": 1}),
    (A2C, {"n_steps": 8}),
    (SAC, {"learning_starts": 32, "batch_size": 32}),
    (TD3, {"learning_starts": 32, "batch_size": 32}),
]


@pytest.mark.parametrize(("algo", "kwargs"), ALGOS, ids=lambda x: getattr(x, "__name__", ""))
def test_stock_algorithms_learn_with_credit_wrapper(algo, kwargs) -> None:
    env = CreditAssignmentReward(_delayed_venv(), nu=NU, seed=0, n_updates=1, batch_size=8)
    model = algo("MlpPolicy", env, seed=0, **kwargs)
    before = _params(env.assigner)
    model.learn(160)
    assert env.n_signals >= 2 * (160 // (2 * NU)) - 2
    assert not _same(before, _params(env.assigner))
    assert len(model.ep_info_buffer) > 0


def test_stacked_with_curiosity_keeps_raw_env_reward() -> None:
    """CuriosityReward(CreditAssignmentReward(VecMonitor(env))): u seen by curiosity is the credited payoff."""
    credit = CreditAssignmentReward(_delayed_venv(), nu=NU, seed=0)
    env = CuriosityReward(credit, xi=0.0, seed=0, batch_size=8)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0)
    model.learn(64)
    env.reset()
    _, rewards, _, infos = env.step(np.zeros((2, 1), dtype=np.float32))
    raw = np.array([info["env_reward"] for info in infos])
    np.testing.assert_allclose(credit.get_original_reward(), raw)
    # xi = 0: the outer reward is exactly the credited payoff coming from below.
    credited = np.array([info["credit_weight"] for info in infos]) * raw
    np.testing.assert_allclose(rewards, credited, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(env.get_original_reward(), credited, rtol=1e-5, atol=1e-6)


def test_history_extractor_features(tmp_path) -> None:
    torch_layers = pytest.importorskip("sb3_draco.common.torch_layers")

    def history_env() -> DelayedRewardEnv:
        return DelayedRewardEnv(nu=NU, decisive_step=K, history=3)

    venv = DummyVecEnv([history_env])
    extractor = torch_layers.HistoryCNNHighway(venv.observation_space, features_dim=16, filter_widths=(1, 2))
    env = CreditAssignmentReward(venv, nu=NU, seed=0, features_extractor=extractor)
    before = _params(extractor)
    env.reset()
    for _ in range(2 * NU):
        env.step(np.ones((1, 1), dtype=np.float32))
    assert env.n_signals == 2
    assert not _same(before, _params(extractor))
    env.save(str(tmp_path / "c.pkl"))
    loaded = CreditAssignmentReward.load(str(tmp_path / "c.pkl"), DummyVecEnv([history_env]))
    assert loaded.assigner.input_dim == 16 + 1
