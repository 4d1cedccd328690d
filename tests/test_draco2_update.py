"""DRACO2's update by hand numbers: the clipped surrogate, the payoff scale, the credit's scale invariance,
game-time FSP schedules and per-module gradient clipping."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_draco import DRACO2
from sb3_draco.common.credit_assignment import AttentionCreditAssigner
from sb3_draco.common.fsp import FSPMixer
from sb3_draco.draco2.draco2 import clipped_surrogate_loss


class PayoffEnv(gym.Env):
    """Payoffs of a few hundred money units (``100 + 50 a_0 + noise``), a game of 8 steps with its sum as signal."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.action_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self._t = 0
        self._sum = 0.0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._t, self._sum = 0, 0.0
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        payoff = 100.0 + 50.0 * float(action[0]) + float(self.np_random.normal(0, 20))
        self._t += 1
        self._sum += payoff
        truncated = self._t >= 8
        info = {"extrinsic_reward": self._sum} if truncated else {}
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), payoff, False, truncated, info


def _venv(n_envs: int) -> DummyVecEnv:
    venv = DummyVecEnv([PayoffEnv for _ in range(n_envs)])
    venv.seed(0)
    return venv


def _small(**overrides: Any) -> dict[str, Any]:
    kwargs: dict[str, Any] = {
        "n_steps": 8,
        "policy_kwargs": {"net_arch": [16]},
        "fsp_kwargs": {"psi_net_arch": (16,)},
        "curiosity_kwargs": {"hidden_dim": 16},
        "credit_kwargs": {"hidden_dim": 16},
        "nu": 4,
        "seed": 0,
        "device": "cpu",
    }
    kwargs.update(overrides)
    return kwargs


class _Rewards(BaseCallback):
    """The payoffs and learning rewards of every processed rollout, with the payoff scale used."""

    def __init__(self) -> None:
        super().__init__()
        self.rollouts: list[tuple[np.ndarray, np.ndarray, float]] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        model = self.model
        assert isinstance(model, DRACO2)
        buffer = model.rollout_buffer
        self.rollouts.append((buffer.payoffs.copy(), buffer.rewards.copy(), model.payoff_scale.scale))


# --- the clipped surrogate -------------------------------------------------------------------------------------
def test_clipped_row_gets_no_policy_gradient() -> None:
    """By hand: eps = 0.2. Row 0 has rho = 1.5 with A = +2 (clipped: no gradient); row 1 has rho = 0.9 with
    A = +1 (inside: d loss / d log pi = -rho A / n); row 2 has rho = 0.5 with A = -1 (clipped); row 3 has
    rho = 1.5 with A = -1 (the unclipped term is the smaller, so it keeps its gradient -rho A / n)."""
    old = th.zeros(4)
    ratios = th.tensor([1.5, 0.9, 0.5, 1.5])
    log_prob = th.log(ratios).requires_grad_(True)
    advantages = th.tensor([2.0, 1.0, -1.0, -1.0])
    loss, log_ratio = clipped_surrogate_loss(log_prob, old, advantages, 0.2)
    loss.backward()
    assert log_prob.grad is not None
    expected_grad = th.tensor([0.0, -0.9 * 1.0 / 4, 0.0, 1.5 * 1.0 / 4])
    th.testing.assert_close(log_prob.grad, expected_grad)
    # loss = -mean(min(rho A, clip(rho) A)) = -(1.2 * 2 + 0.9 - 0.8 - 1.5) / 4
    assert float(loss.detach()) == pytest.approx(-(2.4 + 0.9 - 0.8 - 1.5) / 4)
    th.testing.assert_close(log_ratio, th.log(ratios))


def test_clipped_surrogate_bounds_the_log_ratio() -> None:
    loss, log_ratio = clipped_surrogate_loss(th.tensor([500.0]), th.tensor([0.0]), th.tensor([0.0]), 0.2)
    assert float(log_ratio) == 20.0 and float(loss) == 0.0


# --- payoff scale ------------------------------------------------------------------------------------------------
def test_payoffs_are_divided_by_their_running_rms() -> None:
    """SHT without FSP learns from ``u / RMS(u)``, the RMS over every payoff seen so far."""
    callback = _Rewards()
    model = DRACO2("MlpPolicy", _venv(2), variant="sht", **_small(fsp=False, normalize_payoff=True))
    model.learn(48, callback=callback)
    seen = []
    for payoffs, rewards, scale in callback.rollouts:
        seen.append(payoffs.astype(np.float64))
        rms = float(np.sqrt(np.mean(np.concatenate(seen) ** 2)))
        assert scale == pytest.approx(rms, rel=1e-6)
        assert rms > 50.0  # money units: the division matters
        np.testing.assert_allclose(rewards, payoffs / rms, rtol=1e-5)


def test_without_normalisation_the_reward_is_the_payoff() -> None:
    callback = _Rewards()
    model = DRACO2("MlpPolicy", _venv(1), variant="sht", **_small(fsp=False, normalize_payoff=False))
    model.learn(16, callback=callback)
    for payoffs, rewards, _ in callback.rollouts:
        np.testing.assert_allclose(rewards, payoffs, rtol=1e-6)


# --- the credit assigner does not depend on the payoff unit --------------------------------------------------
def _trained_multipliers(unit: float) -> th.Tensor:
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(32, 6, 5)).astype(np.float32)
    pays = rng.normal(1.0, 1.0, size=(32, 6)).astype(np.float32)
    extrinsic = (pays[:, 2] * 3.0 + pays.sum(axis=1)).astype(np.float32)
    th.manual_seed(0)
    assigner = AttentionCreditAssigner(5, nu=6, hidden_dim=8)
    optimizer = th.optim.Adam(assigner.parameters(), lr=2e-2)
    for _ in range(60):
        assigner.train_on_signal(feats, pays * unit, extrinsic * unit, optimizer)
    with th.no_grad():
        return assigner.credit_multipliers(feats, pays * unit)


def test_credit_is_the_same_for_payoffs_in_another_unit() -> None:
    """Payoffs and signals multiplied by 1000 (another currency) give the same trained credit."""
    base = _trained_multipliers(1.0)
    assert float((base - 1.0).abs().max()) > 0.1  # trained: not uniform any more
    # float32 rounding of the scaled inputs accumulates over the Adam steps to well under 1 %.
    th.testing.assert_close(_trained_multipliers(1000.0), base, rtol=1e-2, atol=1e-2)


# --- FSP counts game time ---------------------------------------------------------------------------------------
def test_mixer_counts_one_step_per_call_whatever_the_batch() -> None:
    obs, zeta = np.zeros((5, 3), np.float32), np.zeros((5, 2), np.float32)
    mixer = FSPMixer(3, 2, eta="harmonic", eta_c=4.0, seed=0)
    choice = mixer.choose_torch(th.as_tensor(obs), th.as_tensor(zeta))
    np.testing.assert_allclose(choice.eta.numpy(), [4 / 5] * 5, rtol=1e-6)
    mixer.choose(obs, zeta)
    assert (mixer.num_steps, mixer.num_decisions) == (2, 10)
    assert mixer.current_eta == pytest.approx(4 / 6)


@pytest.mark.parametrize("n_envs", [1, 4])
def test_eta_at_game_step_t_does_not_depend_on_the_number_of_games(n_envs: int) -> None:
    model = DRACO2("MlpPolicy", _venv(n_envs), variant="sht", **_small(eta_schedule="harmonic", eta_c=16.0))
    model.learn(24 * n_envs)
    assert model.fsp_mixer is not None
    assert model.fsp_mixer.num_steps == 24
    assert model.fsp_mixer.current_eta == pytest.approx(16 / (16 + 24))


def test_importance_weights_use_the_eta_of_their_game_step() -> None:
    model = DRACO2(
        "MlpPolicy",
        _venv(4),
        variant="sht",
        **_small(eta_schedule="harmonic", eta_c=2.0, fsp_correction="importance"),
    )
    model.learn(32)  # one rollout of 8 steps: eta from 2/3 down to 1/5, never below
    values = model.logger.name_to_value
    assert values["train/fsp_importance_weight_max"] <= 1.0 / (2.0 / (2.0 + 8)) + 1e-5


# --- per-module gradient clipping -------------------------------------------------------------------------------
def test_every_module_is_clipped_on_its_own() -> None:
    model = DRACO2("DracoPolicy", _venv(2), variant="cur", **_small(max_grad_norm=1e-3, learning_rate=0.0))
    model.set_logger(configure(None, []))
    model.learn(16)
    groups = model._clip_groups
    assert set(groups) == {"features", "actor", "critic", "curiosity"}
    ids = [id(p) for params in groups.values() for p in params]
    assert len(ids) == len(set(ids))  # no parameter is in two groups
    everything = {id(p) for p in model.policy.parameters()}
    everything |= {id(p) for p in model.curiosity.parameters()}  # type: ignore[union-attr]
    assert set(ids) == everything
    for name, params in groups.items():
        norm = th.linalg.vector_norm(
            th.stack([th.linalg.vector_norm(p.grad) for p in params if p.grad is not None])
        )
        assert float(norm) <= 1e-3 * (1 + 1e-4), name
        assert model.logger.name_to_value[f"train/grad_norm_{name}"] > 1e-3


# --- presets -----------------------------------------------------------------------------------------------------
def test_paper_preset_sets_what_the_caller_left_at_its_default() -> None:
    model = DRACO2("MlpPolicy", _venv(1), variant="cur", preset="paper", **_small(n_steps=16))
    assert model.n_steps == 16  # given explicitly: kept
    assert (model.eta_schedule, model.eta_c) == ("harmonic", 256.0)
    assert model.curiosity is not None and model.curiosity.baseline_net is None
    default = DRACO2("MlpPolicy", _venv(1), variant="cur", **_small())
    assert default.eta_schedule == 0.9 and default.preset is None
    assert default.curiosity is not None and default.curiosity.baseline_net is not None


def test_unknown_preset_lists_the_valid_names() -> None:
    with pytest.raises(ValueError, match=r"preset must be one of \['paper'\].*'papr'"):
        DRACO2("MlpPolicy", _venv(1), preset="papr")


def test_psi_starts_at_the_centre_of_the_action_box() -> None:
    model = DRACO2("MlpPolicy", _venv(1), variant="sht", **_small())
    assert model.fsp_mixer is not None
    with th.no_grad():
        mean = model.fsp_mixer.psi(th.zeros(4, 3))
    th.testing.assert_close(mean, th.full((4, 2), 0.5), atol=0.02, rtol=0.0)


# --- features of the successors ------------------------------------------------------------------------------
@pytest.mark.parametrize("batch_size", [None, 7])
def test_successor_features_taken_from_the_batch_equal_a_second_pass(batch_size: int | None) -> None:
    """A row's ``phi(S_{t+1})`` read from the batch row that holds ``S_{t+1}`` is the pass over
    ``next_observations`` itself: also at game ends (8-step games, 12-step rollouts) and the rollout's end."""
    model = DRACO2("MlpPolicy", _venv(3), variant="cur", **_small(n_steps=12, batch_size=batch_size))
    model.learn(36)
    assert model.rollout_buffer.episode_ends.any()
    n_taken = 0
    with th.no_grad():
        for data in model.rollout_buffer.get(batch_size):
            phi = model.phi(data.observations)
            expected = model.curiosity.features(data.next_observations)
            th.testing.assert_close(model._batch_next_features(phi, data), expected)
            n_taken += int((data.next_in_batch >= 0).sum())
    assert n_taken > 0


# --- one forward pass for acting and evaluating ---------------------------------------------------------------
@pytest.mark.parametrize("share", [True, False])
def test_the_shared_forward_pass_is_the_policy_s_own(share: bool) -> None:
    """``_evaluate_actions`` and ``_act`` give what ``ActorCriticPolicy`` gives, and ``phi(obs)`` besides, with a
    shared extractor and with separate actor and critic extractors."""
    model = DRACO2(
        "MlpPolicy", _venv(2), variant="cur", **_small(policy_kwargs={"share_features_extractor": share})
    )
    obs, actions = th.rand(5, 3) * 2 - 1, th.rand(5, 2)
    with th.no_grad():
        values, log_prob, entropy, phi = model._evaluate_actions(obs, actions)
        expected = model.policy.evaluate_actions(obs, actions)
        th.testing.assert_close(values, expected[0])
        th.testing.assert_close(log_prob, expected[1])
        th.testing.assert_close(entropy, expected[2])
        th.testing.assert_close(phi, model.phi(obs))
        sampled, act_values, act_log_prob, act_phi = model._act(obs)
        th.testing.assert_close(act_values, expected[0])
        th.testing.assert_close(act_log_prob, model.policy.evaluate_actions(obs, sampled)[1])
        th.testing.assert_close(act_phi, model.phi(obs))
