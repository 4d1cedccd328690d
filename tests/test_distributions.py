"""Tests of the full-covariance (Cholesky) Gaussian action distribution."""

import math
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.distributions import kl_divergence
from torch.distributions import MultivariateNormal

from sb3_draco.common.distributions import (
    CholeskyGaussianDistribution,
    inverse_softplus,
    validate_log_diag_init,
)

th.set_num_threads(1)


def _random_params(dist: CholeskyGaussianDistribution, batch: int, seed: int) -> tuple[th.Tensor, th.Tensor]:
    gen = th.Generator().manual_seed(seed)
    mean = th.randn(batch, dist.action_dim, generator=gen, dtype=th.float64)
    tril = th.randn(batch, dist.n_tril_params, generator=gen, dtype=th.float64)
    return mean, tril


@pytest.mark.parametrize("action_dim", [1, 2, 3, 5])
def test_log_prob_and_entropy_match_torch_covariance_form(action_dim: int) -> None:
    dist = CholeskyGaussianDistribution(action_dim)
    mean, tril = _random_params(dist, batch=64, seed=action_dim)
    dist.proba_distribution(mean, tril)
    scale_tril = dist.scale_tril
    assert scale_tril.shape == (64, action_dim, action_dim)
    reference = MultivariateNormal(mean, covariance_matrix=scale_tril @ scale_tril.transpose(-1, -2))
    actions = th.randn(64, action_dim, generator=th.Generator().manual_seed(99), dtype=th.float64) * 2.0
    log_prob = dist.log_prob(actions)
    entropy = dist.entropy()
    assert log_prob.shape == (64,)
    assert entropy.shape == (64,)
    th.testing.assert_close(log_prob, reference.log_prob(actions), atol=1e-5, rtol=0)
    th.testing.assert_close(entropy, reference.entropy(), atol=1e-5, rtol=0)


def test_float32_log_prob_matches_reference() -> None:
    # Log-densities reach several hundred here, so float32 only agrees to a relative 1e-4.
    dist = CholeskyGaussianDistribution(3)
    mean, tril = (t.float() for t in _random_params(dist, batch=32, seed=7))
    dist.proba_distribution(mean, tril)
    cov = (dist.scale_tril @ dist.scale_tril.transpose(-1, -2)).double()
    reference = MultivariateNormal(mean.double(), covariance_matrix=cov)
    actions = th.randn(32, 3, generator=th.Generator().manual_seed(3))
    th.testing.assert_close(
        dist.log_prob(actions).double(), reference.log_prob(actions.double()), atol=1e-4, rtol=1e-4
    )


def test_scale_tril_structure() -> None:
    dist = CholeskyGaussianDistribution(4, min_diag=1e-3)
    mean, tril = _random_params(dist, batch=16, seed=1)
    tril[:, :4] = -50.0  # softplus underflows towards 0: the floor must hold
    dist.proba_distribution(mean, tril)
    scale_tril = dist.scale_tril
    upper = th.triu(scale_tril, diagonal=1)
    assert th.count_nonzero(upper) == 0
    diag = th.diagonal(scale_tril, dim1=-2, dim2=-1)
    assert th.all(diag >= 1e-3)
    # Strict lower triangle: the raw parameters in row-major order, unchanged.
    rows, cols = th.tril_indices(4, 4, offset=-1)
    th.testing.assert_close(scale_tril[:, rows, cols], tril[:, 4:])


def test_log_prob_gradients_reach_mean_diagonal_and_off_diagonal() -> None:
    """The original's actor loss had exactly zero gradient w.r.t. the mean; ours must not."""
    dist = CholeskyGaussianDistribution(3)
    mean, tril = _random_params(dist, batch=8, seed=5)
    mean.requires_grad_(True)
    tril.requires_grad_(True)
    fixed_actions = th.randn(8, 3, generator=th.Generator().manual_seed(11), dtype=th.float64)
    dist.proba_distribution(mean, tril).log_prob(fixed_actions).sum().backward()
    assert mean.grad is not None and tril.grad is not None
    for name, grad in (("mean", mean.grad), ("diag", tril.grad[:, :3]), ("off-diag", tril.grad[:, 3:])):
        assert th.isfinite(grad).all(), name
        assert th.all(grad.abs() > 0), f"zero gradient for the {name} parameters"


def test_gradients_reach_the_head_weights() -> None:
    dist = CholeskyGaussianDistribution(3)
    mean_net, tril_net = dist.proba_distribution_net(latent_dim=6, log_diag_init=-0.5)
    latent = th.randn(16, 6, generator=th.Generator().manual_seed(0))
    actions = th.randn(16, 3, generator=th.Generator().manual_seed(1))
    dist.proba_distribution(mean_net(latent), tril_net(latent)).log_prob(actions).mean().backward()
    for param in (mean_net.weight, mean_net.bias, tril_net.weight, tril_net.bias):
        assert param.grad is not None
        assert th.isfinite(param.grad).all()
        assert param.grad.abs().sum() > 0
    # The weight of each head's row (diagonal and off-diagonal outputs) receives gradient.
    assert th.all(tril_net.weight.grad.abs().sum(dim=1) > 0)


def test_log_prob_of_a_fresh_rsample_has_no_mean_gradient() -> None:
    """Why the stored action matters: log pi(mu + L y) does not depend on mu (the original's bug)."""
    dist = CholeskyGaussianDistribution(2)
    mean, tril = _random_params(dist, batch=8, seed=2)
    mean.requires_grad_(True)
    dist.proba_distribution(mean, tril)
    dist.log_prob(dist.sample()).sum().backward()
    assert mean.grad is not None
    assert th.allclose(mean.grad, th.zeros_like(mean.grad), atol=1e-10)


def test_sample_statistics() -> None:
    th.manual_seed(0)
    dist = CholeskyGaussianDistribution(3)
    mean = th.tensor([[0.5, -1.0, 2.0]], dtype=th.float64).expand(20_000, 3)
    raw = th.tensor([[0.3, -0.2, 0.8, 0.7, -0.4, 0.25]], dtype=th.float64).expand(20_000, 6)
    samples = dist.proba_distribution(mean, raw).sample()
    assert samples.shape == (20_000, 3)
    scale_tril = dist.scale_tril[0]
    covariance = scale_tril @ scale_tril.T
    empirical_cov = th.cov(samples.T)
    # Standard error of a covariance entry is about sqrt((s_ii s_jj + s_ij^2) / n) < 0.02 here.
    th.testing.assert_close(empirical_cov, covariance, atol=0.05, rtol=0)
    th.testing.assert_close(samples.mean(dim=0), mean[0], atol=0.05, rtol=0)
    th.testing.assert_close(dist.covariance()[0], covariance)
    std = covariance.diagonal().sqrt()
    th.testing.assert_close(dist.stddev[0], std)
    th.testing.assert_close(dist.correlation()[0], covariance / th.outer(std, std))
    th.testing.assert_close(th.corrcoef(samples.T), dist.correlation()[0], atol=0.03, rtol=0)


def test_mode_is_mean_and_sample_is_reparameterised() -> None:
    dist = CholeskyGaussianDistribution(2)
    mean, tril = _random_params(dist, batch=5, seed=3)
    mean.requires_grad_(True)
    dist.proba_distribution(mean, tril)
    th.testing.assert_close(dist.mode(), mean)
    th.testing.assert_close(dist.get_actions(deterministic=True), mean)
    dist.sample().sum().backward()
    assert mean.grad is not None
    th.testing.assert_close(mean.grad, th.ones_like(mean))


def test_actions_from_params_and_log_prob_from_params() -> None:
    dist = CholeskyGaussianDistribution(3)
    mean, tril = _random_params(dist, batch=10, seed=4)
    th.testing.assert_close(dist.actions_from_params(mean, tril, deterministic=True), mean)
    th.manual_seed(1)
    actions = dist.actions_from_params(mean, tril)
    assert actions.shape == (10, 3)
    assert not th.allclose(actions, mean)
    th.manual_seed(2)
    actions, log_prob = dist.log_prob_from_params(mean, tril)
    assert log_prob.shape == (10,)
    th.testing.assert_close(log_prob, MultivariateNormal(mean, scale_tril=dist.scale_tril).log_prob(actions))


def test_one_dimensional_action_equals_normal() -> None:
    dist = CholeskyGaussianDistribution(1, min_diag=1e-4)
    mean, tril = _random_params(dist, batch=20, seed=6)
    assert dist.n_tril_params == 1
    dist.proba_distribution(mean, tril)
    std = th.nn.functional.softplus(tril) + 1e-4
    normal = th.distributions.Normal(mean, std)
    actions = th.randn(20, 1, generator=th.Generator().manual_seed(8), dtype=th.float64)
    th.testing.assert_close(dist.log_prob(actions), normal.log_prob(actions).sum(dim=1))
    th.testing.assert_close(dist.entropy(), normal.entropy().sum(dim=1))
    th.testing.assert_close(dist.stddev, std)
    th.testing.assert_close(dist.correlation(), th.ones(20, 1, 1, dtype=th.float64))


@pytest.mark.parametrize("log_diag_init", [-3.0, -0.5, 0.0, 1.5])
def test_initial_std_and_correlation(log_diag_init: float) -> None:
    dist = CholeskyGaussianDistribution(3, min_diag=1e-4)
    mean_net, tril_net = dist.proba_distribution_net(latent_dim=7, log_diag_init=log_diag_init)
    latent = th.randn(12, 7, generator=th.Generator().manual_seed(0)) * 3.0
    dist.proba_distribution(mean_net(latent), tril_net(latent))
    th.testing.assert_close(dist.stddev, th.full((12, 3), math.exp(log_diag_init)), rtol=1e-5, atol=1e-6)
    th.testing.assert_close(dist.correlation(), th.eye(3).expand(12, 3, 3), rtol=0, atol=1e-6)


@pytest.mark.parametrize(
    "log_diag_init", [(-3.0, -0.5, 1.5), [0.0, -2.0, -1.0], np.array([-1.0, 0.5, -4.0]), (-2, 0, 1)]
)
def test_per_dimension_initial_std_and_correlation(log_diag_init: Any) -> None:
    dist = CholeskyGaussianDistribution(3, min_diag=1e-4)
    mean_net, tril_net = dist.proba_distribution_net(latent_dim=7, log_diag_init=log_diag_init)
    latent = th.randn(12, 7, generator=th.Generator().manual_seed(0)) * 3.0
    dist.proba_distribution(mean_net(latent), tril_net(latent))
    expected = th.tensor([math.exp(float(v)) for v in log_diag_init]).expand(12, 3)
    th.testing.assert_close(dist.stddev, expected, rtol=1e-5, atol=1e-6)
    th.testing.assert_close(dist.correlation(), th.eye(3).expand(12, 3, 3), rtol=0, atol=1e-6)
    # Each dimension's raw diagonal is bit-identical to the one the float path gives for its value, so the
    # initial std of dimension i is exactly what log_diag_init=value_i gives.
    for i, value in enumerate(log_diag_init):
        _, scalar_net = CholeskyGaussianDistribution(3, min_diag=1e-4).proba_distribution_net(7, float(value))
        assert th.equal(tril_net.bias[i], scalar_net.bias[i])
    assert th.count_nonzero(tril_net.bias[3:]) == 0
    assert th.count_nonzero(tril_net.weight) == 0


def test_constant_sequence_builds_the_same_heads_as_the_float() -> None:
    heads = []
    for log_diag_init in (-0.5, (-0.5, -0.5, -0.5)):
        th.manual_seed(5)
        heads.append(CholeskyGaussianDistribution(3).proba_distribution_net(6, log_diag_init=log_diag_init))
    (mean_a, tril_a), (mean_b, tril_b) = heads
    for a, b in ((mean_a, mean_b), (tril_a, tril_b)):
        assert th.equal(a.weight, b.weight) and th.equal(a.bias, b.bias)


def test_validate_log_diag_init_returns_a_float_or_a_tuple() -> None:
    assert validate_log_diag_init(-1, 1e-4) == -1.0 and isinstance(validate_log_diag_init(-1, 1e-4), float)
    assert validate_log_diag_init([-1, 0.5], 1e-4, action_dim=2) == (-1.0, 0.5)
    assert validate_log_diag_init(np.array([-1.0, 0.5], dtype=np.float32), 1e-4, 2) == (-1.0, 0.5)
    assert validate_log_diag_init((np.float32(-2.0),), 1e-4, 1) == (-2.0,)
    checked = validate_log_diag_init((-1.0, 0.5, 2.0), 1e-4)  # no action_dim: the length is not checked
    assert checked == (-1.0, 0.5, 2.0) and all(type(v) is float for v in checked)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (
            (-1.0, -1.0),
            r"log_diag_init must have one entry per action dimension \(length action_dim=3\), got "
            r"length 2: \(-1.0, -1.0\)",
        ),
        ([0.0] * 4, r"length action_dim=3\), got length 4"),
        ((), r"non-empty 1-D sequence"),
        (np.zeros((3, 1)), r"non-empty 1-D sequence"),
        ([[0.0, 0.0, 0.0]], r"non-empty 1-D sequence"),
        (
            (0.0, -5.0, 0.0),
            r"log_diag_init\[1\] must be finite and in \(log\(min_diag\), 20.0\] = "
            r"\(-2.303, 20.0\].*got -5.0",
        ),
        ((0.0, 0.0, 25.0), r"log_diag_init\[2\] must be finite and in .*got 25.0"),
        ((float("nan"), 0.0, 0.0), r"log_diag_init\[0\] .*got nan"),
        ((0.0, float("inf"), 0.0), r"log_diag_init\[1\] .*got inf"),
        ((0.0, math.log(0.1), 0.0), r"log_diag_init\[1\]"),
    ],
)
def test_bad_per_dimension_log_diag_init_is_refused(bad: Any, match: str) -> None:
    dist = CholeskyGaussianDistribution(3, min_diag=0.1)
    with pytest.raises(ValueError, match=match):
        dist.proba_distribution_net(4, log_diag_init=bad)


@pytest.mark.parametrize(
    "bad", ["-1.0", (0.0, "x", 0.0), (0.0, None, 0.0), (True, 0.0, 0.0), [0.0, [1.0], 0.0]]
)
def test_wrong_type_per_dimension_log_diag_init_is_a_type_error(bad: Any) -> None:
    dist = CholeskyGaussianDistribution(3)
    with pytest.raises(TypeError, match="log_diag_init"):
        dist.proba_distribution_net(4, log_diag_init=bad)


def test_kl_divergence_helper_works() -> None:
    dist_p = CholeskyGaussianDistribution(2)
    dist_q = CholeskyGaussianDistribution(2)
    mean, tril = _random_params(dist_p, batch=4, seed=9)
    dist_p.proba_distribution(mean, tril)
    dist_q.proba_distribution(mean, tril)
    th.testing.assert_close(kl_divergence(dist_p, dist_q), th.zeros(4, dtype=th.float64), atol=1e-10, rtol=0)
    dist_q.proba_distribution(mean + 1.0, tril)
    assert th.all(kl_divergence(dist_p, dist_q) > 0)


def test_inverse_softplus_round_trip() -> None:
    for y in (1e-8, 1e-3, 0.5, 1.0, 7.0, 30.0):
        x = inverse_softplus(y)
        assert math.isclose(float(th.nn.functional.softplus(th.tensor(x, dtype=th.float64))), y, rel_tol=1e-9)
    with pytest.raises(ValueError, match="y > 0"):
        inverse_softplus(0.0)


def test_invalid_arguments() -> None:
    with pytest.raises(ValueError, match="action_dim"):
        CholeskyGaussianDistribution(0)
    with pytest.raises(TypeError, match="action_dim"):
        CholeskyGaussianDistribution(2.0)  # type: ignore[arg-type]
    for bad in (0.0, -1e-3, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="min_diag"):
            CholeskyGaussianDistribution(2, min_diag=bad)
    dist = CholeskyGaussianDistribution(2, min_diag=0.1)
    for bad in (float("nan"), float("inf"), -float("inf"), math.log(0.1), -5.0, 25.0):
        with pytest.raises(ValueError, match="log_diag_init"):
            dist.proba_distribution_net(4, log_diag_init=bad)
    with pytest.raises(ValueError, match="latent_dim"):
        dist.proba_distribution_net(0)


def test_wrong_shapes_and_non_finite_parameters_are_reported() -> None:
    dist = CholeskyGaussianDistribution(2)
    mean, tril = _random_params(dist, batch=3, seed=0)
    with pytest.raises(ValueError, match="tril_params"):
        dist.proba_distribution(mean, tril[:, :2])
    with pytest.raises(ValueError, match="mean_actions"):
        dist.proba_distribution(mean[:, :1], tril)
    bad_mean = mean.clone()
    bad_mean[1, 0] = float("nan")
    with pytest.raises(ValueError, match=r"mean_actions contains 1 non-finite"):
        dist.proba_distribution(bad_mean, tril)
    bad_tril = tril.clone()
    bad_tril[0, 2] = float("inf")
    with pytest.raises(ValueError, match=r"tril_params contains 1 non-finite"):
        dist.proba_distribution(mean, bad_tril)
    dist.proba_distribution(mean, tril)
    with pytest.raises(ValueError, match="actions must have last dimension"):
        dist.log_prob(th.zeros(3, 3, dtype=th.float64))
