"""The average-reward (differential) estimator and the differential TD / GAE, on hand-computed numbers."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from sb3_draco.common.average_reward import AverageRewardEstimator, differential_gae, differential_td_errors


def test_ema_initialised_with_first_reward() -> None:
    est = AverageRewardEstimator(rate=0.5)
    baselines = est.update(np.array([[2.0], [4.0], [0.0]]))
    # r_bar starts at the first reward (2); before each step: 2, 2, then 2 + 0.5 (4 - 2) = 3; after: 1.5.
    np.testing.assert_allclose(baselines, [2.0, 2.0, 3.0])
    assert est.value == pytest.approx(1.5)
    assert est.initialized and est.n_steps == 3


def test_ema_with_initial_value_and_env_mean() -> None:
    est = AverageRewardEstimator(rate=0.1, initial_value=0.0)
    baselines = est.update(np.array([[1.0, 1.0], [0.0, 2.0]]))  # step means 1, 1
    np.testing.assert_allclose(baselines, [0.0, 0.1])
    assert est.value == pytest.approx(0.19)
    # A second rollout continues the same recursion.
    np.testing.assert_allclose(est.update(np.array([1.0])), [0.19])
    assert est.value == pytest.approx(0.19 + 0.1 * 0.81)


def test_ema_converges_to_mean_reward() -> None:
    rng = np.random.default_rng(0)
    est = AverageRewardEstimator(rate=0.01)
    est.update(3.0 + rng.normal(size=(20_000, 2)))
    assert est.value == pytest.approx(3.0, abs=0.1)


def test_state_dict_and_pickle_round_trip() -> None:
    est = AverageRewardEstimator(rate=0.2)
    est.update(np.array([1.0, 5.0, -2.0]))
    state = est.state_dict()
    other = AverageRewardEstimator(rate=0.7)
    other.load_state_dict(state)
    assert other.state_dict() == state
    clone = pickle.loads(pickle.dumps(est))
    assert clone.state_dict() == state
    # Both continue identically.
    np.testing.assert_allclose(other.update(np.array([3.0])), est.update(np.array([3.0])))
    with pytest.raises(KeyError):
        other.load_state_dict({"value": 1.0})


@pytest.mark.parametrize("rate", [0.0, -0.1, 1.5, float("nan")])
def test_bad_rate_raises(rate: float) -> None:
    with pytest.raises(ValueError, match="avg_reward_rate"):
        AverageRewardEstimator(rate=rate)


def test_bad_rate_type_raises() -> None:
    with pytest.raises(TypeError, match="avg_reward_rate"):
        AverageRewardEstimator(rate="0.1")  # type: ignore[arg-type]


def test_non_finite_reward_raises() -> None:
    est = AverageRewardEstimator()
    with pytest.raises(ValueError, match="step 1, env 0"):
        est.update(np.array([[1.0], [np.nan]]))


def test_td_error_hand_numbers() -> None:
    # delta = r - r_bar + V(S') - V(S) = 1 - 0.5 + 3 - 2 = 1.5; with a true terminal state V(S') = 0.
    assert differential_td_errors(np.array([1.0]), np.array([2.0]), np.array([3.0]), 0.5)[0] == pytest.approx(
        1.5
    )
    terminal = differential_td_errors(np.array([1.0]), np.array([2.0]), np.array([3.0]), 0.5, np.array([0.0]))
    assert terminal[0] == pytest.approx(-1.5)
    # Per-step baselines broadcast over envs.
    deltas = differential_td_errors(
        np.ones((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), np.array([0.25, 0.75])
    )
    np.testing.assert_allclose(deltas, [[0.75, 0.75], [0.25, 0.25]])


def test_gae_hand_numbers() -> None:
    rewards = np.array([[1.0], [2.0], [3.0]])
    values = np.array([[0.0], [1.0], [2.0]])
    next_values = np.array([[1.0], [2.0], [5.0]])
    ends = np.zeros((3, 1))
    # deltas: 1 - 1 + 1 - 0 = 1; 2 - 1 + 2 - 1 = 2; 3 - 1 + 5 - 2 = 5
    adv, ret = differential_gae(rewards, values, next_values, 1.0, 0.5, ends)
    np.testing.assert_allclose(adv[:, 0], [3.25, 4.5, 5.0])
    np.testing.assert_allclose(ret[:, 0], [3.25, 5.5, 7.0])
    # An episode end at t = 1 stops the trace (the bootstrap through the truncation stays in delta_1).
    ends[1] = 1.0
    adv, _ = differential_gae(rewards, values, next_values, 1.0, 0.5, ends)
    np.testing.assert_allclose(adv[:, 0], [2.0, 2.0, 5.0])
    # lambda = 0 is the one-step TD error; lambda = 1 sums the differential rewards.
    adv0, _ = differential_gae(rewards, values, next_values, 1.0, 0.0, np.zeros((3, 1)))
    np.testing.assert_allclose(adv0[:, 0], [1.0, 2.0, 5.0])
    adv1, _ = differential_gae(rewards, values, next_values, 1.0, 1.0, np.zeros((3, 1)))
    np.testing.assert_allclose(adv1[:, 0], [8.0, 7.0, 5.0])


def test_gae_rejects_bad_lambda() -> None:
    with pytest.raises(ValueError, match="gae_lambda"):
        differential_gae(np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((2, 1)), 0.0, 1.5, np.zeros((2, 1)))
