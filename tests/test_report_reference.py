"""The reports' reference row (the scripted field in the same games) and the per-seed cells below 3 seeds."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from sb3_draco.envs import AuctionConfig
from sb3_draco.population import LearnerSpec, PopulationSpec
from sb3_draco.population.experiment import train_population
from sb3_draco.population.reference import SCRIPTED_FIELD
from sb3_draco.population.report import REFERENCE_ROW, write_report


def _summary(folder: Path) -> dict[tuple[str, str], dict[str, str]]:
    with (folder / "summary.csv").open(newline="", encoding="utf-8") as fh:
        return {(r["label"], r["metric"]): r for r in csv.DictReader(fh)}


def test_the_reference_row_is_what_the_scripted_field_earns_in_the_same_games(tmp_path: Path) -> None:
    # A population that is the scripted field itself (equal bidders share one object, as the reference does):
    # its own figures must be the reference's, seed by seed.
    assert SCRIPTED_FIELD == ("random", "random", "linear_shading:k=0.5", "linear_shading:k=0.8", "truthful")
    spec = PopulationSpec(
        config=AuctionConfig.paper_fp(game_length=20),
        learners=(
            LearnerSpec("rand", "scripted:random", (0, 1, 5)),
            LearnerSpec("ls5", "scripted:linear_shading", (2,), hyperparams={"k": 0.5}),
            LearnerSpec("ls8", "scripted:linear_shading", (3,), hyperparams={"k": 0.8}),
            LearnerSpec("tr", "scripted:truthful", (4,)),
        ),
        n_games=3,
        name="field",
    )
    out = tmp_path / "run"
    train_population(spec, seeds=(0, 1, 2), steps=60, out_dir=out, progress=False, tensorboard=False)
    text = write_report(out).read_text(encoding="utf-8")
    assert f"| *{REFERENCE_ROW}* |" in text and "random x3, linear_shading:k=0.5" in text
    rows = _summary(out)
    for metric in ("game_payoff", "jain", "welfare", "bankruptcies", "wins"):
        assert rows[(REFERENCE_ROW, metric)]["per_seed"] == rows[("all", metric)]["per_seed"]
    # The learners' figures are not the reference's: another population in the same game differs.
    ppo = {"n_steps": 8, "batch_size": 16, "policy_kwargs": {"net_arch": [8]}}
    learners = (
        LearnerSpec("ppo", "ppo", (0, 1), hyperparams=ppo),
        LearnerSpec("rand", "scripted:random", (5,)),
    )
    mixed = spec.replace(learners=learners + spec.learners[1:], name="mixed")
    other = tmp_path / "mixed"
    train_population(mixed, seeds=(0,), steps=60, out_dir=other, progress=False, tensorboard=False)
    write_report(other)
    ref = _summary(other)[(REFERENCE_ROW, "game_payoff")]
    assert np.isfinite(float(ref["per_seed"].split(":")[1]))
    assert ref["per_seed"] != _summary(other)[("all", "game_payoff")]["per_seed"]


def test_fewer_than_three_seeds_show_the_values_and_no_interval(tmp_path: Path) -> None:
    spec = PopulationSpec(
        config=AuctionConfig.paper_fp(game_length=20),
        learners=(
            LearnerSpec("rand", "scripted:random", (0, 1, 2)),
            LearnerSpec("tr", "scripted:truthful", (3, 4, 5)),
        ),
        n_games=2,
        name="two",
    )
    out = tmp_path / "run"
    train_population(spec, seeds=(0, 1), steps=40, out_dir=out, progress=False, tensorboard=False)
    text = write_report(out).read_text(encoding="utf-8")
    assert "a confidence interval needs at least 3 seeds" in text
    table = next(line for line in text.splitlines() if line.startswith("| random |"))
    assert "(seed 0)" in table and "(seed 1)" in table and "[" not in table
    row = _summary(out)[("random", "game_payoff")]
    assert row["ci_low"] == row["ci_high"] == "nan" and row["n_seeds"] == "2"
