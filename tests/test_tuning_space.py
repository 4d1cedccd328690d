"""Search spaces: defaults for every learner, YAML overrides, conversion, and clear errors for bad spaces."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from torch import nn

from sb3_draco.envs import AuctionVecEnv
from sb3_draco.population.learners import ALGORITHMS, build_learner, check_hyperparams
from sb3_draco.population.scenarios import scenario_config
from sb3_draco.tuning.space import (
    HYPERPARAMS_CONVERTER,
    HYPERPARAMS_SAMPLER,
    NET_ARCHS,
    ZOO_ENV_KWARGS,
    convert_draco2_params,
    convert_params,
    default_space,
    load_space,
    sample_draco2_params,
    space_from_dict,
)

optuna.logging.set_verbosity(optuna.logging.WARNING)


def _sample(space, seed: int = 0) -> dict:
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed), direction="maximize")
    return space.sample(study.ask())


def test_draco2_space_covers_the_issue_parameters() -> None:
    names = set(default_space("draco2-dra").names)
    for name in (
        "backoff_threshold",
        "xi",
        "extrinsic_weight",
        "learning_rate",
        "curiosity_learning_rate",
        "credit_learning_rate",
        "nu",
        "eta_c",
        "n_steps",
        "ent_coef",
        "net_arch",
        "features_dim",
    ):
        assert name in names
    assert "xi" not in default_space("draco2-sht").names  # SHT has no curiosity
    assert "credit_learning_rate" not in default_space("draco2-cur").names
    assert default_space("draco2").algo == "draco2-dra"


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_every_default_space_builds_its_learner(algo: str) -> None:
    overrides = {"buffer_size": 500, "learning_starts": 10} if not ALGORITHMS[algo].on_policy else {}
    space = space_from_dict(algo, overrides)
    sampled = _sample(space, seed=1)
    conv = convert_params(algo, sampled, n_envs=2)
    assert 0.0 <= conv.config["backoff_threshold"] <= 0.8
    assert conv.history in (8, 16, 32)
    if "one_minus_gamma" in sampled:
        assert conv.hyperparams["gamma"] == pytest.approx(1 - sampled["one_minus_gamma"])
    pk = conv.hyperparams["policy_kwargs"]
    assert pk["net_arch"] == NET_ARCHS[sampled["net_arch"]]
    assert pk["activation_fn"] in (nn.Tanh, nn.ReLU)
    env = AuctionVecEnv(scenario_config("fp-hetero-payoff"), n_games=2, seat=0, history=conv.history, seed=0)
    model = build_learner(algo, env, conv.hyperparams, seed=0)
    assert model is not None
    if "batch_size" in conv.hyperparams and "n_steps" in conv.hyperparams:
        assert conv.hyperparams["batch_size"] <= conv.hyperparams["n_steps"] * 2


def test_sampling_is_seeded() -> None:
    space = default_space("draco2-dra")
    assert _sample(space, 3) == _sample(space, 3)
    assert _sample(space, 3) != _sample(space, 4)


def test_overrides(tmp_path: Path) -> None:
    path = tmp_path / "space.yaml"
    path.write_text(
        "\n".join(
            [
                "backoff_threshold: {low: 0.05, high: 0.3}",
                "learning_rate: {low: 1.0e-4, high: 1.0e-3}",  # keeps log from the default
                "n_steps: {choices: [32, 64]}",
                "nu: 16",
                "ent_coef: null",
                "net_arch: [48, 48]",
                "gae_lambda: {type: float, low: 0.0, high: 0.9}",
                "n_epochs: {low: 1, high: 3}",
            ]
        ),
        encoding="utf-8",
    )
    space = load_space(path, "draco2-dra")
    by = {p.name: p for p in space.params}
    assert (by["backoff_threshold"].low, by["backoff_threshold"].high) == (0.05, 0.3)
    assert by["learning_rate"].log is True
    assert by["n_steps"].choices == (32, 64)
    assert by["nu"].kind == "fixed" and "ent_coef" not in by
    assert by["n_epochs"].kind == "int"
    assert space.names[-2:] == ["gae_lambda", "n_epochs"]
    for seed in range(5):
        sampled = _sample(space, seed)
        assert 0.05 <= sampled["backoff_threshold"] <= 0.3
        assert sampled["nu"] == 16 and sampled["n_steps"] in (32, 64)
        conv = convert_params("draco2-dra", sampled)
        assert conv.hyperparams["policy_kwargs"]["net_arch"] == [48, 48]
        assert "ent_coef" not in conv.hyperparams
        assert conv.history == 16 and conv.hyperparams["nu"] == 16


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"treshold": {"low": 0, "high": 1}}, r"unknown parameter name\(s\) \['treshold'\]"),
        ({"xi": {"low": 0.5, "high": 0.5}}, "range is empty"),
        ({"xi": {"low": 0.7, "high": 0.2}}, "range is inverted"),
        ({"learning_rate": {"low": 0.0, "high": 0.1, "log": True}}, "log range needs low > 0"),
        ({"backoff_threshold": {"low": 0.0, "high": 1.5}}, r"outside the admissible range \[0.0, 1.0\]"),
        ({"backoff_threshold": 2.0}, "outside the admissible range"),
        ({"n_steps": {"choices": []}}, "must be a non-empty list"),
        ({"n_steps": [16, 32]}, "write {choices"),
        ({"xi": {"lo": 0.1, "high": 0.3}}, r"unknown key\(s\) \['lo'\]"),
        ({"net_arch": {"choices": ["huge"]}}, "net_arch choices"),
        ({"activation_fn": "swish"}, "activation_fn value"),
        ({"gae_lambda": {"high": 0.9}}, "needs a full definition"),
        ({"n_epochs": {"type": "int", "low": 1.5, "high": 3}}, "integer ends"),
        ({"xi": {"value": 0.1, "low": 0.0}}, "cannot be combined"),
        ([1, 2], "expected a mapping"),
    ],
)
def test_bad_overrides(data: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        space_from_dict("draco2-dra", data, source="'test.yaml'")


def test_bad_space_files(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        load_space(tmp_path / "none.yaml", "ppo")
    bad = tmp_path / "bad.yaml"
    bad.write_text("xi: {low: [\n", encoding="utf-8")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_space(bad, "draco2-dra")
    stock = tmp_path / "stock.yaml"
    stock.write_text("xi: {low: 0.0, high: 0.5}\n", encoding="utf-8")
    with pytest.raises(ValueError, match=r"\['xi'\] for 'ppo'"):
        load_space(stock, "ppo")  # DRACO2's curiosity weight is not a PPO parameter
    with pytest.raises(ValueError, match="algorithm 'nope' is unknown"):
        default_space("nope")


def test_zoo_style_entry_points() -> None:
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0), direction="maximize")
    trial = study.ask()
    kwargs = sample_draco2_params(trial, n_actions=3, n_envs=8, additional_args={})
    # rl-zoo3 passes the sample to the constructor: only constructor arguments, the env settings aside.
    check_hyperparams("draco2-dra", kwargs)
    assert "backoff_threshold" not in kwargs and kwargs["xi"] == trial.params["xi"]
    env_kwargs = trial.user_attrs[ZOO_ENV_KWARGS]
    assert env_kwargs["backoff_threshold"] == trial.params["backoff_threshold"]
    assert convert_draco2_params(trial.params) == kwargs  # the converter rebuilds them from trial.params
    assert set(HYPERPARAMS_SAMPLER) == set(HYPERPARAMS_CONVERTER) == set(ALGORITHMS)
    other = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0), direction="maximize")
    ppo_trial = other.ask()
    ppo = HYPERPARAMS_SAMPLER["ppo"](ppo_trial)
    check_hyperparams("ppo", ppo)
    assert "clip_range" in ppo and HYPERPARAMS_CONVERTER["ppo"](ppo_trial.params, 8) == ppo
