"""Tests of fictitious self-play mixing (sb3_draco.common.fsp)."""

from __future__ import annotations

import copy
import io
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.policies import ActorCriticPolicy

from sb3_draco.common.fsp import (
    BehaviourNetwork,
    FSPActorCriticPolicy,
    FSPCallback,
    FSPMixer,
    ReservoirBuffer,
    correct_advantages,
    make_eta_schedule,
    make_fsp_policy,
)
from sb3_draco.common.nan_guard import NonFiniteError

# ---------------------------------------------------------------------------------------------------------------
# helpers


def normal_logpdf(x: np.ndarray, loc: np.ndarray, scale: float) -> np.ndarray:
    """Independent (numpy, float64) Gaussian log-density."""
    z = (x - loc) / scale
    return -0.5 * z**2 - math.log(scale) - 0.5 * math.log(2 * math.pi)


def binomial_bounds(n: int, p: float, z: float = 5.0) -> tuple[float, float]:
    sd = math.sqrt(n * p * (1 - p))
    return n * p - z * sd, n * p + z * sd


def start_rollout(model, callback):
    """Run one rollout of ``model`` with ``callback`` (as ``learn`` does), without the update that follows."""
    _, callback = model._setup_learn(model.n_steps * model.n_envs, callback)
    callback.on_training_start(locals(), globals())
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
    return callback


def actor_parameters(policy) -> dict[str, th.Tensor]:
    named = dict(policy.named_parameters())
    return {
        k: v
        for k, v in named.items()
        if k.startswith(("mlp_extractor.policy_net", "action_net", "log_std", "tril_net"))
    }


def critic_parameters(policy) -> dict[str, th.Tensor]:
    return {
        k: v for k, v in policy.named_parameters() if k.startswith(("mlp_extractor.value_net", "value_net"))
    }


def pendulum(n_envs: int = 1, seed: int = 0):
    return make_vec_env("Pendulum-v1", n_envs=n_envs, seed=seed)


# ---------------------------------------------------------------------------------------------------------------
# schedules


def test_schedule_values() -> None:
    harmonic = make_eta_schedule("harmonic")
    assert harmonic(1) == pytest.approx(256 / 257)
    assert harmonic(256) == pytest.approx(0.5)
    assert harmonic(1000) == pytest.approx(256 / 1256)
    assert make_eta_schedule("harmonic", c=10.0)(10) == pytest.approx(0.5)
    inverse = make_eta_schedule("inverse")
    assert inverse(1) == 1.0
    assert inverse(256) == pytest.approx(1 / 256)
    assert inverse(1000) == pytest.approx(1e-3)
    constant = make_eta_schedule(0.3)
    assert [constant(t) for t in (1, 256, 1000)] == [0.3, 0.3, 0.3]
    assert make_eta_schedule(0)(5) == 0.0 and make_eta_schedule(1)(5) == 1.0
    t = np.array([1, 256, 1000])
    np.testing.assert_allclose(harmonic.values(t), [harmonic(1), harmonic(256), harmonic(1000)])
    custom = make_eta_schedule(lambda k: 2.0 / (k + 1))
    assert custom(3) == pytest.approx(0.5)
    assert make_eta_schedule(harmonic) is harmonic


@pytest.mark.parametrize(
    ("spec", "c", "error", "fragment"),
    [
        (1.5, 256.0, ValueError, "eta"),
        (-0.1, 256.0, ValueError, "eta"),
        (float("nan"), 256.0, ValueError, "eta"),
        ("harmonic", 0.0, ValueError, "c (harmonic"),
        ("harmonic", -3.0, ValueError, "c (harmonic"),
        ("harmonic", float("inf"), ValueError, "c (harmonic"),
        ("geometric", 256.0, ValueError, "'harmonic', 'inverse'"),
        (True, 256.0, TypeError, "eta"),
        ([0.5], 256.0, TypeError, "eta"),
    ],
)
def test_schedule_invalid(spec, c, error, fragment) -> None:
    with pytest.raises(error, match=None) as info:
        make_eta_schedule(spec, c=c)
    assert fragment in str(info.value)


def test_schedule_invalid_t_and_callable_output() -> None:
    with pytest.raises(ValueError, match="t="):
        make_eta_schedule("inverse")(0)
    with pytest.raises(TypeError, match="decision index"):
        make_eta_schedule("inverse")(1.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"eta=2.0 at t=4"):
        make_eta_schedule(lambda k: 2.0)(4)


# ---------------------------------------------------------------------------------------------------------------
# reservoir


def test_reservoir_uniform_retention() -> None:
    """Each of N offered items is retained with probability capacity / N (algorithm R), batch sizes varying."""
    capacity, n_items, trials = 10, 100, 2000
    rng = np.random.default_rng(123)
    counts = np.zeros(n_items, dtype=np.int64)
    for trial in range(trials):
        buffer = ReservoirBuffer(capacity, obs_shape=1, action_dim=1, seed=trial)
        start = 0
        while start < n_items:
            size = int(rng.integers(1, 31))
            items = np.arange(start, min(start + size, n_items), dtype=np.float32)
            buffer.add(items[:, None], items[:, None])
            start += size
        assert len(buffer) == capacity and buffer.n_seen == n_items
        kept = buffer.observations[:, 0].astype(np.int64)
        assert len(set(kept.tolist())) == capacity  # no item stored twice
        np.testing.assert_array_equal(buffer.actions[:, 0], buffer.observations[:, 0])  # pairs stay aligned
        counts[kept] += 1
    low, high = binomial_bounds(trials, capacity / n_items)
    assert counts.min() >= low and counts.max() <= high, (counts.min(), counts.max(), low, high)
    # The first items (the fill phase) are not favoured over the last ones.
    assert abs(counts[:50].sum() - counts[50:].sum()) < 5 * math.sqrt(trials * capacity)


def test_reservoir_state_round_trip_and_validation() -> None:
    buffer = ReservoirBuffer(50, obs_shape=(2, 3), action_dim=2, seed=7)
    rng = np.random.default_rng(0)
    for _ in range(8):
        buffer.add(rng.normal(size=(17, 2, 3)), rng.normal(size=(17, 2)))
    stream = io.BytesIO()
    th.save(buffer.state_dict(), stream)
    stream.seek(0)
    state = th.load(stream, weights_only=True)  # what SB3 uses to load a model
    restored = ReservoirBuffer(50, obs_shape=(2, 3), action_dim=2, seed=999)
    restored.load_state_dict(state)
    assert len(restored) == len(buffer) == 50 and restored.n_seen == buffer.n_seen == 136
    np.testing.assert_array_equal(restored.observations, buffer.observations)
    np.testing.assert_array_equal(restored.actions, buffer.actions)
    # Same generator state: the future is identical too.
    more_obs, more_act = rng.normal(size=(40, 2, 3)), rng.normal(size=(40, 2))
    buffer.add(more_obs, more_act)
    restored.add(more_obs, more_act)
    np.testing.assert_array_equal(restored.observations, buffer.observations)
    for a, b in zip(buffer.sample(32), restored.sample(32)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="capacity"):
        ReservoirBuffer(49, obs_shape=(2, 3), action_dim=2).load_state_dict(buffer.state_dict())
    with pytest.raises(ValueError, match="obs_batch"):
        buffer.add(np.zeros((3, 6)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="actions_batch"):
        buffer.add(np.zeros((3, 2, 3)), np.zeros((3, 3)))
    bad = np.zeros((3, 2, 3))
    bad[1, 0, 2] = np.nan
    with pytest.raises(ValueError, match="obs_batch"):
        buffer.add(bad, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="capacity"):
        ReservoirBuffer(0, 1, 1)
    with pytest.raises(RuntimeError, match="empty"):
        ReservoirBuffer(5, 1, 1).sample(2)


# ---------------------------------------------------------------------------------------------------------------
# psi


def test_behaviour_network_learns_linear_map() -> None:
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    w = rng.normal(size=(2, 4))
    b = np.array([0.5, -1.0])
    noise = 0.1
    mixer = FSPMixer(4, 2, memory_size=5000, psi_learning_rate=1e-2, seed=0)
    obs = rng.normal(size=(5000, 4)).astype(np.float32)
    actions = (obs @ w.T + b + noise * rng.normal(size=(5000, 2))).astype(np.float32)
    mixer.observe(obs, actions, np.ones(5000, dtype=bool), br_actions=actions)
    first = mixer.train(n_steps=20, batch_size=128)
    for _ in range(20):
        last = mixer.train(n_steps=20, batch_size=128)
    assert last < 0.1 * first
    test_obs = rng.normal(size=(1000, 4)).astype(np.float32)
    with th.no_grad():
        predicted = mixer.psi(th.as_tensor(test_obs)).numpy()
    mse = float(np.mean((predicted - (test_obs @ w.T + b)) ** 2))
    assert mse < 0.01, mse
    std = mixer.psi.clamped_log_std().exp().detach().numpy()
    np.testing.assert_allclose(std, noise, rtol=0.25)  # maximum-likelihood std of the residuals


def test_behaviour_network_log_prob_is_gaussian() -> None:
    th.manual_seed(1)
    psi = BehaviourNetwork(3, 2, log_std_init=-0.5)
    obs = th.randn(6, 3)
    actions = th.randn(6, 2)
    with th.no_grad():
        mean = psi(obs).numpy()
        expected = normal_logpdf(
            actions.numpy().astype(np.float64), mean.astype(np.float64), math.exp(-0.5)
        ).sum(axis=1)
        np.testing.assert_allclose(psi.log_prob(obs, actions).numpy(), expected, rtol=1e-5)


def test_sl_loss_nan_is_reported() -> None:
    mixer = FSPMixer(2, 1, seed=0)
    mixer.observe(np.zeros((4, 2)), np.zeros((4, 1)), np.ones(4, dtype=bool), br_actions=np.zeros((4, 1)))
    with th.no_grad():
        mixer.psi.mean_net[0].weight.fill_(float("nan"))
    with pytest.raises(NonFiniteError, match="behaviour network psi"):
        mixer.train(2, 4)
    with pytest.raises(RuntimeError, match="empty"):
        FSPMixer(2, 1, seed=0).train(1, 4)
    with pytest.raises(ValueError, match="played_actions"):
        mixer.observe(np.zeros((2, 2)), np.array([[np.inf], [0.0]]), np.ones(2, dtype=bool), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="br_actions"):
        mixer.observe(np.zeros((2, 2)), np.zeros((2, 1)), np.ones(2, dtype=bool))
    with pytest.raises(ValueError, match="sl_targets"):
        FSPMixer(2, 1, sl_targets="everything")


# ---------------------------------------------------------------------------------------------------------------
# choose / observe


def test_choose_frequency_and_rows() -> None:
    n = 20_000
    obs = np.random.default_rng(0).normal(size=(n, 3)).astype(np.float32)
    zeta = np.full((n, 2), 100.0, dtype=np.float32)  # far from anything psi plays
    for eta, t in ((0.3, 1), ("harmonic", 256), ("harmonic", 768), ("inverse", 4)):
        mixer = FSPMixer(3, 2, eta=eta, seed=11)
        played, is_br = mixer.choose(obs, zeta, t=t)
        p = mixer.eta_at(t)
        low, high = binomial_bounds(n, p)
        assert low <= is_br.sum() <= high, (eta, t, is_br.sum(), n * p)
        np.testing.assert_array_equal(played[is_br], zeta[is_br])
        assert np.all(np.abs(played[~is_br]) < 50)
        assert mixer.num_decisions == 0  # an explicit t does not advance the counter
    # psi's rows are samples of psi: mean and std of the standardised residuals.
    with th.no_grad():
        mean = mixer.psi(th.as_tensor(obs)).numpy()
    residual = (played[~is_br] - mean[~is_br]) / math.exp(0.0)
    assert abs(residual.mean()) < 0.05 and abs(residual.std() - 1.0) < 0.05
    # deterministic: psi plays its mean.
    played_det, is_br_det = mixer.choose(obs[:500], zeta[:500], t=2, deterministic=True)
    np.testing.assert_allclose(played_det[~is_br_det], mean[:500][~is_br_det], rtol=1e-6)


def test_choose_counter_and_seed() -> None:
    a, b = FSPMixer(2, 1, eta="inverse", seed=3), FSPMixer(2, 1, eta="inverse", seed=3)
    obs, zeta = np.zeros((5, 2)), np.zeros((5, 1))
    # One call is one step of 5 parallel games: all five rows are at game step 1.
    choice = a.choose_torch(th.as_tensor(obs), th.as_tensor(zeta))
    np.testing.assert_allclose(choice.eta.numpy(), [1.0] * 5, rtol=1e-6)
    assert bool(choice.is_best_response.all())  # eta_1 = 1
    assert (a.num_steps, a.num_decisions, a.num_best_responses) == (1, 5, 5)
    second = a.choose_torch(th.as_tensor(obs), th.as_tensor(zeta))
    np.testing.assert_allclose(second.eta.numpy(), [1 / 2] * 5, rtol=1e-6)
    b.choose_torch(th.as_tensor(obs), th.as_tensor(zeta))
    b.choose_torch(th.as_tensor(obs), th.as_tensor(zeta))
    for _ in range(3):
        pa, ba = a.choose(obs, zeta)
        pb, bb = b.choose(obs, zeta)
        np.testing.assert_array_equal(pa, pb)
        np.testing.assert_array_equal(ba, bb)
    assert (a.num_steps, a.num_decisions) == (5, 25)
    with pytest.raises(ValueError, match="br_actions"):
        a.choose(obs, np.array([[np.nan]] * 5))


@pytest.mark.parametrize(
    ("sl_targets", "expected"),
    [("best_response", [[9.0], [8.0], [7.0]]), ("played", [[1.0], [8.0], [3.0]]), ("nfsp", [[8.0]])],
)
def test_observe_stores_the_chosen_pairs(sl_targets, expected) -> None:
    mixer = FSPMixer(1, 1, sl_targets=sl_targets, seed=0)
    obs = np.array([[0.0], [1.0], [2.0]])
    played = np.array([[1.0], [8.0], [3.0]])
    zeta = np.array([[9.0], [8.0], [7.0]])
    mixer.observe(obs, played, np.array([False, True, False]), br_actions=zeta)
    np.testing.assert_array_equal(mixer.memory.actions[: len(mixer.memory)], expected)


def test_observe_both_stores_two_pairs_per_decision() -> None:
    mixer = FSPMixer(1, 1, sl_targets="both", seed=0)
    n = mixer.observe(
        np.array([[0.0], [1.0]]), np.array([[1.0], [2.0]]), np.array([False, True]), np.array([[5.0], [2.0]])
    )
    assert n == 4
    np.testing.assert_array_equal(mixer.memory.observations[:4, 0], [0, 0, 1, 1])
    np.testing.assert_array_equal(mixer.memory.actions[:4, 0], [1, 5, 2, 2])


def test_mixer_state_round_trip() -> None:
    rng = np.random.default_rng(0)
    mixer = FSPMixer(3, 2, eta="inverse", memory_size=64, seed=5)
    for _ in range(5):
        obs, zeta = rng.normal(size=(20, 3)), rng.normal(size=(20, 2))
        played, is_br = mixer.choose(obs, zeta)
        mixer.observe(obs, played, is_br, br_actions=zeta)
        mixer.train(3, 16)
    stream = io.BytesIO()
    th.save(mixer.state_dict(), stream)
    stream.seek(0)
    restored = FSPMixer(3, 2, eta="inverse", memory_size=64, seed=0)
    restored.load_state_dict(th.load(stream, weights_only=True))
    assert (restored.num_decisions, restored.num_best_responses, restored.num_sl_steps) == (
        mixer.num_decisions,
        mixer.num_best_responses,
        mixer.num_sl_steps,
    )
    np.testing.assert_array_equal(restored.memory.observations, mixer.memory.observations)
    # Identical continuation: psi, optimiser moments, memory and generators were all restored.
    obs, zeta = rng.normal(size=(20, 3)), rng.normal(size=(20, 2))
    for m in (mixer, restored):
        played, is_br = m.choose(obs, zeta)
        m.observe(obs, played, is_br, br_actions=zeta)
    assert mixer.train(4, 16) == restored.train(4, 16)
    for p, q in zip(mixer.psi.parameters(), restored.psi.parameters()):
        assert th.equal(p, q)


# ---------------------------------------------------------------------------------------------------------------
# correction


def test_correct_advantages_mask_and_importance() -> None:
    rng = np.random.default_rng(0)
    adv = rng.normal(3.0, 2.0, size=(50, 2))
    is_br = rng.random((50, 2)) < 0.3
    out = correct_advantages(adv, is_br, "mask", normalize=True, rescale=True)
    assert np.all(out[~is_br] == 0.0)
    n_br = is_br.sum()
    br = adv[is_br]
    np.testing.assert_allclose(
        out[is_br], (br - br.mean()) / (br.std(ddof=1) + 1e-8) * adv.size / n_br, rtol=1e-5
    )
    np.testing.assert_allclose(
        correct_advantages(adv, is_br, "mask", rescale=False)[is_br], adv[is_br], rtol=1e-6
    )
    log_pi, log_mu = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    weighted = correct_advantages(adv, is_br, "importance", log_pi=log_pi, log_mu=log_mu)
    np.testing.assert_allclose(weighted, adv * np.exp(log_pi - log_mu), rtol=1e-5)
    with pytest.raises(ValueError, match="correction"):
        correct_advantages(adv, is_br, "clip")
    with pytest.raises(ValueError, match="is_best_response"):
        correct_advantages(adv, is_br[:10], "mask")


@pytest.mark.parametrize("algo", [PPO, A2C])
def test_importance_log_prob_is_mixture_density(algo) -> None:
    """Option (a): the stored log-prob is log(eta pi(a) + (1 - eta) psi(a)), computed here independently."""
    env = pendulum(n_envs=2)
    kwargs = {"n_steps": 32, "batch_size": 64} if algo is PPO else {"n_steps": 32}
    model = algo(
        FSPActorCriticPolicy,
        env,
        seed=3,
        policy_kwargs={"fsp_correction": "importance", "fsp_eta": "harmonic", "fsp_eta_c": 20.0},
        **kwargs,
    )
    psi_before = copy.deepcopy(model.policy.fsp.psi)  # psi is trained at the rollout's end
    start_rollout(model, FSPCallback(sl_gradient_steps=2, sl_batch_size=16))
    buffer = model.rollout_buffer
    obs = th.as_tensor(buffer.observations.reshape(-1, 3))
    actions = th.as_tensor(buffer.actions.reshape(-1, 1))
    with th.no_grad():
        log_pi = model.policy.get_distribution(obs).log_prob(actions).numpy().astype(np.float64)
        psi_mean = psi_before(obs).numpy().astype(np.float64)
        psi_std = float(psi_before.clamped_log_std().exp())
    log_psi = normal_logpdf(actions.numpy().astype(np.float64), psi_mean, psi_std).sum(axis=1)
    t = np.repeat(
        np.arange(1, 33), 2
    )  # step-major over the 2 envs: row (step k, env e) is at game step k + 1
    eta = 20.0 / (20.0 + t)
    expected = np.log(eta * np.exp(log_pi) + (1 - eta) * np.exp(log_psi))
    np.testing.assert_allclose(buffer.log_probs.reshape(-1), expected, rtol=1e-4, atol=1e-4)
    assert 0 < model.policy.fsp.num_best_responses < 64  # both kinds of rows were checked
    returns_minus_values = buffer.returns - buffer.values
    if algo is A2C:
        # No probability ratio in A2C: the callback weighted the advantages by pi / mu.
        weights = np.exp(log_pi - buffer.log_probs.reshape(-1)).reshape(32, 2)
        assert weights.max() <= 1.0 / eta.min() + 1e-6  # w = pi / mu <= 1 / eta
        np.testing.assert_allclose(buffer.advantages, returns_minus_values * weights, rtol=1e-4, atol=1e-5)
    else:
        np.testing.assert_allclose(buffer.advantages, returns_minus_values, rtol=1e-5, atol=1e-5)


def test_mask_zero_policy_gradient_on_psi_steps() -> None:
    """Option (b): a batch of psi steps gives an exactly zero actor gradient, a batch of BR steps does not."""
    model = PPO(
        FSPActorCriticPolicy,
        pendulum(n_envs=2),
        seed=0,
        n_steps=64,
        batch_size=64,
        policy_kwargs={"fsp_eta": 0.5},
    )
    start_rollout(model, FSPCallback(sl_gradient_steps=2, sl_batch_size=16))
    assert model.normalize_advantage is False and model.fsp_normalize_advantage is True
    buffer = model.rollout_buffer
    adv = buffer.advantages.reshape(-1)
    is_br = adv != 0.0
    assert is_br.sum() == model.policy.fsp.num_best_responses and 20 < is_br.sum() < 108
    # The BR rows were normalised among themselves, then rescaled by n / n_br.
    scale = adv.size / is_br.sum()
    assert abs(adv[is_br].mean()) < 1e-4 and abs(adv[is_br].std(ddof=1) - scale) < 1e-3 * scale
    obs = th.as_tensor(buffer.observations.reshape(-1, 3))
    actions = th.as_tensor(buffer.actions.reshape(-1, 1))
    old_log_prob = th.as_tensor(buffer.log_probs.reshape(-1))
    advantages = th.as_tensor(adv)
    for rows, expect_zero in ((~is_br, True), (is_br, False)):
        model.policy.optimizer.zero_grad()
        _, log_prob, _ = model.policy.evaluate_actions(obs[rows], actions[rows])
        ratio = th.exp(log_prob - old_log_prob[rows])
        a = advantages[rows]
        loss = -th.min(a * ratio, a * th.clamp(ratio, 0.8, 1.2)).mean()  # PPO's clipped surrogate
        loss.backward()
        grads = [p.grad for p in actor_parameters(model.policy).values()]
        total = sum(float(g.abs().sum()) for g in grads if g is not None)
        assert (total == 0.0) == expect_zero, total


@pytest.mark.parametrize("algo", [PPO, A2C])
def test_mask_end_to_end_actor_untouched_by_psi_steps(algo) -> None:
    """With eta = 0 every action is psi's: the algorithm's full update leaves the actor exactly unchanged."""
    kwargs = {"n_steps": 64, "batch_size": 32, "n_epochs": 2} if algo is PPO else {"n_steps": 16}
    for eta, actor_moves in ((0.0, False), (1.0, True)):
        model = algo(FSPActorCriticPolicy, pendulum(), seed=1, policy_kwargs={"fsp_eta": eta}, **kwargs)
        actor0 = {k: v.detach().clone() for k, v in actor_parameters(model.policy).items()}
        critic0 = {k: v.detach().clone() for k, v in critic_parameters(model.policy).items()}
        model.learn(128, callback=FSPCallback(sl_gradient_steps=2, sl_batch_size=16))
        actor_changed = any(not th.equal(actor0[k], v) for k, v in actor_parameters(model.policy).items())
        critic_changed = any(not th.equal(critic0[k], v) for k, v in critic_parameters(model.policy).items())
        assert actor_changed == actor_moves and critic_changed
        assert model.policy.fsp.num_best_responses == (128 if eta == 1.0 else 0)


# ---------------------------------------------------------------------------------------------------------------
# stock SB3


@pytest.mark.parametrize("correction", ["mask", "importance"])
@pytest.mark.parametrize("algo", [PPO, A2C])
def test_learn_pendulum(algo, correction, tmp_path) -> None:
    kwargs = {"n_steps": 128, "batch_size": 64, "n_epochs": 2} if algo is PPO else {"n_steps": 32}
    model = algo(
        FSPActorCriticPolicy, "Pendulum-v1", seed=0, policy_kwargs={"fsp_correction": correction}, **kwargs
    )
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(512, callback=FSPCallback(sl_gradient_steps=4, sl_batch_size=32), log_interval=1)
    fsp = model.policy.fsp
    assert fsp.num_decisions == 512 and fsp.memory.n_seen == 512
    assert 0 < fsp.num_best_responses < 512  # harmonic eta: 256/257 ... 256/768
    assert model.normalize_advantage == (algo is PPO)  # restored after learning
    log = np.genfromtxt(tmp_path / "progress.csv", delimiter=",", names=True)
    np.testing.assert_allclose(log["traineta"][-1], 256 / (256 + 512))
    assert np.all(np.isfinite(log["trainfsp_sl_loss"]))


def test_learn_without_callback_is_refused() -> None:
    model = PPO(FSPActorCriticPolicy, "Pendulum-v1", seed=0, n_steps=64, batch_size=64)
    with pytest.raises(RuntimeError, match="FSPCallback"):
        model.learn(64)
    with pytest.raises(TypeError, match="FSPActorCriticPolicy"):
        PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64).learn(64, callback=FSPCallback())
    with pytest.raises(ValueError, match="Box"):
        PPO(FSPActorCriticPolicy, "CartPole-v1")
    with pytest.raises(ValueError, match="fsp_correction"):
        PPO(FSPActorCriticPolicy, "Pendulum-v1", policy_kwargs={"fsp_correction": "clip"})


def test_save_load_round_trip(tmp_path) -> None:
    model = PPO(FSPActorCriticPolicy, "Pendulum-v1", seed=2, n_steps=64, batch_size=64, n_epochs=1)
    callback = FSPCallback(sl_gradient_steps=3, sl_batch_size=16)
    model.learn(128, callback=callback)
    path = tmp_path / "fsp_ppo.zip"
    model.save(path)
    loaded = PPO.load(path, env=gym.make("Pendulum-v1"))
    a, b = model.policy.fsp, loaded.policy.fsp
    for p, q in zip(a.psi.parameters(), b.psi.parameters()):
        assert th.equal(p, q)
    np.testing.assert_array_equal(a.memory.observations, b.memory.observations)
    np.testing.assert_array_equal(a.memory.actions, b.memory.actions)
    assert (a.memory.n_seen, a.num_decisions, a.num_best_responses, a.num_sl_steps) == (
        b.memory.n_seen,
        b.num_decisions,
        b.num_best_responses,
        b.num_sl_steps,
    )
    sa, sb = a.psi_optimizer.state_dict()["state"], b.psi_optimizer.state_dict()["state"]
    assert all(th.equal(sa[k]["exp_avg"], sb[k]["exp_avg"]) for k in sa)
    assert a.memory.rng.bit_generator.state == b.memory.rng.bit_generator.state
    assert loaded.fsp_normalize_advantage is True and loaded.normalize_advantage is True
    # Learning goes on from the restored counter.
    loaded.learn(64, callback=FSPCallback(sl_gradient_steps=2, sl_batch_size=16), reset_num_timesteps=False)
    assert b.num_decisions == 192 and b.memory.n_seen == 192
    # Without the memory the file is smaller and a loaded model starts with an empty memory.
    lean = PPO(
        FSPActorCriticPolicy,
        "Pendulum-v1",
        n_steps=64,
        batch_size=64,
        policy_kwargs={"fsp_save_memory": False},
    )
    lean.learn(64, callback=FSPCallback(sl_gradient_steps=1, sl_batch_size=8))
    lean.save(tmp_path / "lean.zip")
    reloaded = PPO.load(tmp_path / "lean.zip")
    assert len(reloaded.policy.fsp.memory) == 0 and reloaded.policy.fsp.num_decisions == 64


def test_predict_modes() -> None:
    env = gym.make("Pendulum-v1")
    obs = np.stack([env.observation_space.sample() for _ in range(64)])
    models = {
        mode: PPO(
            FSPActorCriticPolicy, env, seed=4, n_steps=64, batch_size=64, policy_kwargs={"fsp_predict": mode}
        )
        for mode in ("best_response", "average", "mixture")
    }
    policy = models["mixture"].policy
    obs_t = th.as_tensor(obs)
    with th.no_grad():
        mode_action = policy.get_distribution(obs_t).mode().numpy()
        psi_mean = policy.fsp.psi(obs_t).numpy()
    low, high = env.action_space.low, env.action_space.high
    # Same seed: the three models have the same networks.
    br, _ = models["best_response"].predict(obs, deterministic=True)
    np.testing.assert_allclose(br, np.clip(mode_action, low, high), rtol=1e-6)
    avg, _ = models["average"].predict(obs, deterministic=True)
    np.testing.assert_allclose(avg, np.clip(psi_mean, low, high), rtol=1e-6)
    mix, _ = models["mixture"].predict(obs, deterministic=True)
    from_br = np.isclose(mix, np.clip(mode_action, low, high)).all(axis=1)
    from_psi = np.isclose(mix, np.clip(psi_mean, low, high)).all(axis=1)
    assert np.all(from_br | from_psi) and from_br.any()  # eta_1 = 256/257
    assert policy.fsp.num_decisions == 0  # predict does not advance t


def test_fsp_on_cholesky_policy(tmp_path) -> None:
    policies = pytest.importorskip("sb3_draco.common.policies")
    cls = make_fsp_policy(policies.CholeskyActorCriticPolicy)
    assert cls is make_fsp_policy(policies.CholeskyActorCriticPolicy)
    assert issubclass(cls, FSPActorCriticPolicy) and issubclass(cls, policies.CholeskyActorCriticPolicy)
    model = PPO(
        cls,
        pendulum(),
        seed=0,
        n_steps=64,
        batch_size=32,
        policy_kwargs={"fsp_correction": "importance", "fsp_eta": 0.5},
    )
    psi_before = copy.deepcopy(model.policy.fsp.psi)
    start_rollout(model, FSPCallback(sl_gradient_steps=2, sl_batch_size=16))
    buffer = model.rollout_buffer
    obs = th.as_tensor(buffer.observations.reshape(-1, 3))
    actions = th.as_tensor(buffer.actions.reshape(-1, 1))
    with th.no_grad():
        log_pi = model.policy.get_distribution(obs).log_prob(actions).numpy().astype(np.float64)
        log_psi = psi_before.log_prob(obs, actions).numpy().astype(np.float64)
    expected = np.logaddexp(np.log(0.5) + log_pi, np.log(0.5) + log_psi)
    np.testing.assert_allclose(buffer.log_probs.reshape(-1), expected, rtol=1e-4, atol=1e-4)
    model.train()
    model.save(tmp_path / "chol.zip")
    loaded = PPO.load(tmp_path / "chol.zip")
    assert type(loaded.policy) is cls and loaded.policy.fsp.num_decisions == 64


# ---------------------------------------------------------------------------------------------------------------
# B11 / G14: fictitious play on matching pennies


def test_fictitious_play_matching_pennies() -> None:
    """
    Two FSP players on matching pennies (row wins on a match, column on a mismatch). At every iteration each
    plays the FSP choice between its pure best response to the other's average policy psi (a 1-D action: the
    probability of heads) and a sample of its own psi, with the paper's eta_t = 1/t; psi is fitted to the
    reservoir of best responses (``sl_targets="best_response"``), i.e. this is the sample-based FSP averaging
    rule on top of ReservoirBuffer + BehaviourNetwork. Fictitious play converges on this zero-sum game
    (Robinson 1951), so after 500 iterations both average policies must be within +-0.1 of 1/2.
    """
    th.manual_seed(0)
    players = [
        FSPMixer(
            1, 1, eta="inverse", memory_size=1000, psi_net_arch=(16,), psi_learning_rate=2e-2, seed=10 + k
        )
        for k in range(2)
    ]
    obs = np.zeros((1, 1), dtype=np.float32)
    history = []
    for _ in range(500):
        with th.no_grad():
            heads = [float(p.psi(th.as_tensor(obs))[0, 0]) for p in players]
        best = [1.0 if heads[1] > 0.5 else 0.0, 0.0 if heads[0] > 0.5 else 1.0]
        for player, br in zip(players, best):
            zeta = np.array([[br]], dtype=np.float32)
            played, is_br = player.choose(obs, zeta)
            player.observe(obs, played, is_br, br_actions=zeta)
            player.train(n_steps=1, batch_size=256)
        history.append(heads)
    history_arr = np.array(history)
    assert np.all(np.abs(history_arr[-1] - 0.5) <= 0.1), history_arr[-1]
    # The empirical best-response frequency (what psi regresses on) is also near 1/2 ...
    for player in players:
        assert abs(player.memory.actions[: len(player.memory)].mean() - 0.5) <= 0.1
    # ... and it is a genuine fictitious-play path: early on the players cycle far from the equilibrium.
    assert np.abs(history_arr[:50] - 0.5).max() > 0.3
    assert players[0].num_decisions == 500 and players[0].num_best_responses < 30  # sum of 1/t ~ 6.8


def test_saved_fsp_models_load_in_a_fresh_process(tmp_path) -> None:
    """SB3 pickles the policy class: both the Cholesky FSP class and one made on another base must resolve."""
    policies = pytest.importorskip("sb3_draco.common.policies")

    class WidePolicy(ActorCriticPolicy):  # a local class: make_fsp_policy's result is pickled by value
        pass

    for name, base in (("chol", policies.CholeskyActorCriticPolicy), ("wide", WidePolicy)):
        model = PPO(make_fsp_policy(base), "Pendulum-v1", seed=0, n_steps=32, batch_size=32)
        model.learn(32, callback=FSPCallback(sl_gradient_steps=1, sl_batch_size=8))
        model.save(tmp_path / f"{name}.zip")
    script = (
        "from stable_baselines3 import PPO\n"
        f"for name in ('chol', 'wide'):\n"
        f"    m = PPO.load(r'{tmp_path}/' + name + '.zip')\n"
        "    print(type(m.policy).__name__, m.policy.fsp.num_decisions, len(m.policy.fsp.memory))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["FSPCholeskyActorCriticPolicy", "32", "32", "FSPWidePolicy", "32", "32"]


def test_psi_initial_std_per_dimension() -> None:
    from sb3_draco.common.fsp_psi import BehaviourNetwork

    psi = BehaviourNetwork(4, 2, log_std_init=(0.0, -1.5))
    assert psi.log_std.tolist() == [0.0, -1.5]
    assert BehaviourNetwork(4, 2, log_std_init=-1.0).log_std.tolist() == [-1.0, -1.0]
    with pytest.raises(ValueError, match=r"length action_dim=2"):
        BehaviourNetwork(4, 2, log_std_init=(0.0, -1.0, -2.0))
    with pytest.raises(ValueError, match=r"log_std_init must lie in log_std_bounds"):
        BehaviourNetwork(4, 2, log_std_init=(0.0, -9.0))
