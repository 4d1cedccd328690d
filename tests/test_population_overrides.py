"""Tuned hyperparameter files applied to a population (``sb3-draco train --hyperparams FILE``)."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from sb3_draco.common.hyperparams import save_hyperparams
from sb3_draco.population import get_scenario
from sb3_draco.population.overrides import apply_hyperparams_file


def test_tuned_values_reach_the_tuned_learners_only(tmp_path: Path) -> None:
    path = save_hyperparams(
        tmp_path / "best.yaml",
        "draco2-dra",
        {"learning_rate": 0.002, "n_steps": 32, "xi": 0.4},
        config={"backoff_threshold": 0.25, "game_length": 120},
    )
    spec = apply_hyperparams_file(get_scenario("fp-hetero-payoff"), path)
    by_name = {ls.name: ls for ls in spec.learners}
    for name in ("dra0", "dra1"):
        assert dict(by_name[name].hyperparams) == {"learning_rate": 0.002, "n_steps": 32, "xi": 0.4}
    for name in ("sht0", "cur1"):
        assert dict(by_name[name].hyperparams) == {}
    # The threshold is the DRA bidders' own (seats 4 and 5); other config fields apply to the game.
    assert spec.config.backoff_threshold == (0.1, 0.1, 0.1, 0.1, 0.25, 0.25)
    assert spec.config.game_length == 120


def test_a_file_for_an_absent_learner_is_refused(tmp_path: Path) -> None:
    path = save_hyperparams(tmp_path / "ppo.yaml", "ppo", {"n_steps": 64})
    with pytest.raises(ValueError, match="tunes 'ppo' but population 'fp-hetero-payoff' has no such learner"):
        apply_hyperparams_file(get_scenario("fp-hetero-payoff"), path)


def test_a_different_tuned_history_is_reported_not_applied(tmp_path: Path) -> None:
    path = save_hyperparams(tmp_path / "best.yaml", "draco2-dra", {"xi": 0.4}, meta={"history": 8})
    base = get_scenario("fp-hetero-payoff", history=16)
    with pytest.warns(
        UserWarning, match="tuned with history=8, population 'fp-hetero-payoff' uses history=16"
    ):
        spec = apply_hyperparams_file(base, path)
    assert spec.history == 16
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # same history: no warning
        apply_hyperparams_file(get_scenario("fp-hetero-payoff", history=8), path)
