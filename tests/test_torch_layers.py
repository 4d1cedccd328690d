"""Tests of the CNN-highway history feature extractor."""

import math
import warnings
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from torch.nn import functional as F

from sb3_draco.common.policies import CholeskyActorCriticPolicy
from sb3_draco.common.torch_layers import Highway, HistoryCNNHighway

th.set_num_threads(1)

# Measured by instantiating the original trunk (reference note, section 5.1), BatchNorm layers included.
ORIGINAL_PARAMS = {6: 1_140_348, 7: 1_149_564}


class FrameHistory(gym.Wrapper):
    """Stack the last ``nu`` observations into a ``(nu, F)`` Box (zeros before the first step)."""

    def __init__(self, env: gym.Env, nu: int = 4) -> None:
        super().__init__(env)
        assert isinstance(env.observation_space, spaces.Box)
        low = np.broadcast_to(np.minimum(env.observation_space.low, 0.0), (nu, *env.observation_space.shape))
        high = np.broadcast_to(
            np.maximum(env.observation_space.high, 0.0), (nu, *env.observation_space.shape)
        )
        self.observation_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.nu = nu
        self._frames: deque[np.ndarray] = deque(maxlen=nu)

    def _stacked(self) -> np.ndarray:
        return np.stack(list(self._frames)).astype(np.float32)

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        for _ in range(self.nu):
            self._frames.append(np.zeros_like(obs))
        self._frames.append(obs)
        return self._stacked(), info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._frames.append(obs)
        return self._stacked(), reward, terminated, truncated, info


def _box(*shape: int) -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=shape, dtype=np.float32)


def _n_params(module: th.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def _expected_params(n_features: int, widths: list[int], filters: list[int], highway: int, out: int) -> int:
    channels = sum(filters)
    conv = sum(n * (n_features * w + 1) for w, n in zip(widths, filters))
    return conv + highway * 2 * (channels * channels + channels) + channels * out + out


def test_output_shape_and_relu_range() -> None:
    extractor = HistoryCNNHighway(_box(16, 11), features_dim=24)
    assert extractor.features_dim == 24
    out = extractor(th.randn(7, 16, 11, generator=th.Generator().manual_seed(0)))
    assert out.shape == (7, 24)
    assert th.all(out >= 0)
    assert (out > 0).any()


def test_default_parameter_count_is_the_documented_one() -> None:
    extractor = HistoryCNNHighway(_box(16, 11))
    expected = _expected_params(11, [1, 2, 3, 5, 8], [32] * 5, highway=1, out=128)
    assert _n_params(extractor) == expected
    assert f"{expected:,} parameters" in (HistoryCNNHighway.__doc__ or "")
    assert extractor.n_channels == 160


@pytest.mark.parametrize("n_features", [6, 7])
def test_original_sizes_parameter_count(n_features: int) -> None:
    kwargs = HistoryCNNHighway.original_sizes(nu=30)
    assert kwargs["filter_widths"] == tuple(range(1, 30, 2))
    assert kwargs["n_filters"] == (32, *([64] * 7), *([32] * 7))
    extractor = HistoryCNNHighway(_box(30, n_features), **kwargs)
    assert extractor.n_channels == 704
    n_params = _n_params(extractor)
    # Only the original's BatchNorm parameters (2 * 704 + 2 * 30) are not reproduced.
    assert n_params == ORIGINAL_PARAMS[n_features] - 2 * 704 - 2 * 30
    assert abs(n_params - ORIGINAL_PARAMS[n_features]) / ORIGINAL_PARAMS[n_features] < 0.02
    assert extractor(th.zeros(2, 30, n_features)).shape == (2, 128)


def test_original_sizes_drop_widths_longer_than_nu() -> None:
    kwargs = HistoryCNNHighway.original_sizes(nu=10)
    assert kwargs["filter_widths"] == (1, 3, 5, 7, 9)
    assert kwargs["n_filters"] == (32, 64, 64, 64, 64)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        HistoryCNNHighway(_box(10, 7), **kwargs)
    with pytest.raises(ValueError, match="nu"):
        HistoryCNNHighway.original_sizes(nu=0)


def test_matches_a_manual_computation() -> None:
    extractor = HistoryCNNHighway(
        _box(5, 3), features_dim=4, filter_widths=(2,), n_filters=3, highway_layers=0
    )
    x = th.randn(6, 5, 3, generator=th.Generator().manual_seed(1))
    conv = extractor.convs[0]
    windows = x.unfold(1, 2, 1)  # (batch, 4 positions, F=3, w=2)
    responses = th.einsum("bpfw,cfw->bpc", windows, conv.weight) + conv.bias
    pooled = F.relu(responses).amax(dim=1)
    linear = extractor.output[0]
    expected = F.relu(pooled @ linear.weight.T + linear.bias)
    th.testing.assert_close(extractor(x), expected, atol=1e-6, rtol=1e-5)


def test_gradients_flow_to_every_parameter() -> None:
    extractor = HistoryCNNHighway(_box(8, 5), features_dim=16, filter_widths=(1, 3, 8), n_filters=(4, 6, 2))
    x = th.randn(32, 8, 5, generator=th.Generator().manual_seed(2), requires_grad=True)
    extractor(x).square().sum().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    for name, param in extractor.named_parameters():
        assert param.grad is not None, name
        assert th.isfinite(param.grad).all(), name
        assert param.grad.abs().sum() > 0, name


def test_one_dimensional_observation_is_nu_one() -> None:
    with pytest.warns(UserWarning, match=r"filter widths \[2, 3, 5, 8\].*dropped"):
        extractor = HistoryCNNHighway(_box(11), features_dim=8)
    assert extractor.nu == 1
    assert extractor.filter_widths == (1,)
    assert extractor(th.randn(4, 11)).shape == (4, 8)
    # Same numbers as the equivalent (1, F) window.
    th.testing.assert_close(extractor(th.ones(2, 11)), extractor(th.ones(2, 1, 11)))


def test_widths_larger_than_nu_are_dropped_with_their_filters() -> None:
    with pytest.warns(UserWarning, match=r"\[6, 9\].*nu=5"):
        extractor = HistoryCNNHighway(_box(5, 4), filter_widths=(1, 6, 3, 9), n_filters=(2, 3, 4, 5))
    assert extractor.filter_widths == (1, 3)
    assert extractor.n_filters == (2, 4)
    assert extractor.n_channels == 6
    assert extractor(th.zeros(1, 5, 4)).shape == (1, 128)
    with pytest.raises(ValueError, match="at least one width <= nu=2"), pytest.warns(UserWarning):
        HistoryCNNHighway(_box(2, 4), filter_widths=(3, 4))


def test_highway_starts_near_identity_and_survives_ortho_init() -> None:
    layer = Highway(10, gate_bias=-3.0)
    x = th.randn(64, 10, generator=th.Generator().manual_seed(3))
    gate = th.sigmoid(F.linear(x, layer.weight_t, layer.bias_t))
    assert gate.mean() < 0.2
    assert (layer(x) - x).abs().mean() < 0.5 * x.abs().mean()

    env = FrameHistory(gym.make("Pendulum-v1"), nu=4)
    model = PPO(
        CholeskyActorCriticPolicy,
        env,
        device="cpu",
        policy_kwargs={
            "features_extractor_class": HistoryCNNHighway,
            "features_extractor_kwargs": {"features_dim": 8, "filter_widths": (1, 2)},
        },
    )
    highway = model.policy.features_extractor.highways[0]
    assert isinstance(highway, Highway)
    # SB3's init_weights zeroes nn.Linear biases; the gate bias must keep its negative value.
    assert th.all(highway.bias_t == -2.0)


def test_dropout_is_active_only_in_training_mode() -> None:
    extractor = HistoryCNNHighway(_box(6, 3), features_dim=16, filter_widths=(1, 2), dropout=0.5)
    x = th.randn(8, 6, 3, generator=th.Generator().manual_seed(4))
    extractor.eval()
    th.testing.assert_close(extractor(x), extractor(x))
    extractor.train()
    th.manual_seed(0)
    first = extractor(x)
    second = extractor(x)
    assert not th.allclose(first, second)


def test_zero_highway_layers() -> None:
    extractor = HistoryCNNHighway(_box(6, 3), highway_layers=0, filter_widths=(1, 2), n_filters=4)
    assert len(extractor.highways) == 0
    assert _n_params(extractor) == _expected_params(3, [1, 2], [4, 4], highway=0, out=128)


@pytest.mark.parametrize(
    ("space", "kwargs", "match"),
    [
        (spaces.Discrete(3), {}, "observation_space"),
        (_box(2, 3, 4), {}, "observation_space"),
        (_box(0, 3), {}, "nu >= 1 and F >= 1"),
        (_box(4, 3), {"features_dim": 0}, "features_dim"),
        (_box(4, 3), {"filter_widths": ()}, "filter_widths"),
        (_box(4, 3), {"filter_widths": (1, 0)}, r"filter_widths\[...\] must be >= 1"),
        (_box(4, 3), {"n_filters": 0}, "n_filters"),
        (_box(4, 3), {"filter_widths": (1, 2), "n_filters": (4,)}, "one per filter width"),
        (_box(4, 3), {"filter_widths": (1, 2), "n_filters": (4, 0)}, r"n_filters\[...\] must be >= 1"),
        (_box(4, 3), {"highway_layers": -1}, "highway_layers"),
        (_box(4, 3), {"dropout": 1.0}, r"dropout must be a float in \[0, 1\)"),
        (_box(4, 3), {"dropout": -0.1}, "dropout"),
        (_box(4, 3), {"highway_gate_bias": math.nan}, "highway_gate_bias"),
    ],
)
def test_invalid_arguments_raise_value_error(space: spaces.Space, kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        HistoryCNNHighway(space, **kwargs)


def test_wrong_argument_types_raise_type_error() -> None:
    with pytest.raises(TypeError, match="features_dim"):
        HistoryCNNHighway(_box(4, 3), features_dim=2.5)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="filter_widths"):
        HistoryCNNHighway(_box(4, 3), filter_widths=3)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="n_filters"):
        HistoryCNNHighway(_box(4, 3), n_filters="32")  # type: ignore[arg-type]


@pytest.mark.parametrize("policy", ["MlpPolicy", CholeskyActorCriticPolicy])
def test_as_features_extractor_in_ppo(policy: Any) -> None:
    env = FrameHistory(gym.make("Pendulum-v1"), nu=4)
    policy_kwargs = {
        "features_extractor_class": HistoryCNNHighway,
        "features_extractor_kwargs": {"features_dim": 16, "filter_widths": (1, 2, 4), "n_filters": 8},
        "net_arch": {"pi": [16], "vf": [16]},
    }
    model = PPO(
        policy, env, n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu", policy_kwargs=policy_kwargs
    )
    extractor = model.policy.features_extractor
    assert isinstance(extractor, HistoryCNNHighway)
    before = {name: p.detach().clone() for name, p in extractor.named_parameters()}
    model.learn(128)
    for name, param in extractor.named_parameters():
        assert th.isfinite(param).all(), name
        assert not th.equal(before[name], param.detach()), f"{name} was not updated"
    obs, _ = env.reset(seed=1)
    assert obs.shape == (4, 3)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1,)
