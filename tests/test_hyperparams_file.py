"""The hyperparameters file (sb3_draco.common.hyperparams): round trip, class names, validation errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from torch import nn

from sb3_draco.common.hyperparams import HyperparamsFile, load_hyperparams, save_hyperparams
from sb3_draco.draco2 import DRACO2
from sb3_draco.envs import AuctionConfig, AuctionVecEnv
from sb3_draco.population.learners import build_learner


def _write(path: Path, data: object) -> Path:
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def test_round_trip_with_classes_and_numpy(tmp_path: Path) -> None:
    hp = {
        "learning_rate": np.float64(3e-4),
        "n_steps": np.int64(32),
        "xi": 0.25,
        "policy_kwargs": {
            "net_arch": (64, 64),
            "activation_fn": nn.ReLU,
            "features_extractor_kwargs": {"features_dim": 32},
        },
    }
    path = save_hyperparams(
        tmp_path / "sub" / "best.yaml",
        "draco2",
        hp,
        config={"backoff_threshold": 0.3},
        meta={"study": "s", "values": {"payoff": np.float32(1.5)}, "when": object()},
    )
    text = path.read_text(encoding="utf-8")
    assert "activation_fn: relu" in text
    assert "algo: draco2-dra" in text  # alias resolved
    loaded = load_hyperparams(path)
    assert isinstance(loaded, HyperparamsFile)
    assert loaded.algo == "draco2-dra"
    assert loaded.hyperparams["learning_rate"] == pytest.approx(3e-4)
    assert loaded.hyperparams["n_steps"] == 32 and isinstance(loaded.hyperparams["n_steps"], int)
    assert loaded.hyperparams["policy_kwargs"]["activation_fn"] is nn.ReLU
    assert loaded.hyperparams["policy_kwargs"]["net_arch"] == [64, 64]
    assert loaded.config == {"backoff_threshold": 0.3}
    assert loaded.meta["values"]["payoff"] == pytest.approx(1.5)
    assert isinstance(loaded.meta["when"], str)  # meta is informative: non-YAML values become strings


def test_loaded_file_builds_and_trains_the_learner(tmp_path: Path) -> None:
    path = save_hyperparams(
        tmp_path / "h.yaml",
        "draco2-dra",
        {"n_steps": 16, "nu": 8, "policy_kwargs": {"net_arch": [32], "activation_fn": nn.Tanh}},
        config={"backoff_threshold": 0.25},
    )
    hf = load_hyperparams(path)
    base = AuctionConfig.paper_fp()
    thresholds = list(base.thresholds)
    thresholds[0] = hf.config["backoff_threshold"]
    env = AuctionVecEnv(
        base.replace(backoff_threshold=tuple(thresholds)), n_games=2, seat=0, history=8, seed=0
    )
    model = build_learner(hf.algo, env, hf.hyperparams, seed=0)
    assert isinstance(model, DRACO2)
    assert model.n_steps == 16 and model.nu == 8
    assert model.policy.activation_fn is nn.Tanh
    assert env.config.thresholds[0] == pytest.approx(0.25)
    model.learn(32)


def test_stock_algorithm_file(tmp_path: Path) -> None:
    path = save_hyperparams(
        tmp_path / "ppo.yaml", "ppo", {"gamma": 0.95, "policy_kwargs": {"optimizer_class": "adamw"}}
    )
    hf = load_hyperparams(path)
    import torch as th

    assert hf.algo == "ppo" and hf.hyperparams["policy_kwargs"]["optimizer_class"] is th.optim.AdamW
    assert hf.config == {} and hf.meta == {}


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ([1, 2], "expected a mapping"),
        ({"hyperparams": {}}, "'algo' is missing"),
        ({"algo": "draco2-dra", "extra": 1}, r"unknown key\(s\) \['extra'\]"),
        ({"algo": "nope"}, "algorithm 'nope' is unknown"),
        ({"algo": "draco2-dra", "hyperparams": {"learning_rat": 0.1}}, r"\['learning_rat'\] are unknown"),
        ({"algo": "ppo", "hyperparams": {"xi": 0.1}}, r"\['xi'\] are unknown for 'ppo'"),
        ({"algo": "draco2-dra", "hyperparams": [1]}, "hyperparams must be a mapping"),
        (
            {"algo": "draco2-dra", "config": {"threshold": 0.1}},
            r"config key\(s\) \['threshold'\] are not AuctionConfig",
        ),
        ({"algo": "draco2-dra", "config": {"backoff_threshold": 2.0}}, "backoff_threshold"),
        (
            {"algo": "draco2-dra", "hyperparams": {"policy_kwargs": {"activation_fn": "swish"}}},
            r"activation_fn='swish' is invalid",
        ),
        ({"algo": "draco2-dra", "hyperparams": {"learning_rate": float("nan")}}, "must be a finite number"),
    ],
)
def test_bad_files(tmp_path: Path, data: object, match: str) -> None:
    path = _write(tmp_path / "bad.yaml", data)
    with pytest.raises(ValueError, match=match) as info:
        load_hyperparams(path)
    assert "bad.yaml" in str(info.value)


def test_missing_and_malformed_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        load_hyperparams(tmp_path / "none.yaml")
    bad = tmp_path / "broken.yaml"
    bad.write_text("algo: [unclosed\n", encoding="utf-8")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_hyperparams(bad)


def test_save_refuses_what_cannot_be_stored(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"activation_fn=.*only these classes"):
        save_hyperparams(tmp_path / "x.yaml", "ppo", {"policy_kwargs": {"activation_fn": nn.Softplus}})
    with pytest.raises(ValueError, match=r"hyperparams.learning_rate=.*YAML values only"):
        save_hyperparams(tmp_path / "x.yaml", "ppo", {"learning_rate": lambda p: p})
    with pytest.raises(ValueError, match="unknown for 'ppo'"):
        save_hyperparams(tmp_path / "x.yaml", "ppo", {"nu": 3})
    assert not (tmp_path / "x.yaml").exists()
