"""The single-seat experiment, its report and the CLI, on tiny budgets."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch as th

from sb3_draco.cli import main
from sb3_draco.experiments import SingleSeatExperiment, write_report
from sb3_draco.experiments.recorder import GAME_FIELDS
from sb3_draco.experiments.stats import bootstrap_ci, iqm

th.set_num_threads(1)


def test_iqm_and_bootstrap() -> None:
    assert iqm(np.array([1.0, 2.0, 3.0])) == 2.0
    # The middle half of 1..8 is 3..6.
    assert iqm(np.arange(1.0, 9.0)) == pytest.approx(4.5)
    assert iqm(np.array([0.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0])) == 0.0
    low, high = bootstrap_ci(np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    assert 1.0 <= low < 3.0 < high <= 5.0
    assert bootstrap_ci(np.array([7.0])) == (7.0, 7.0)
    with pytest.raises(ValueError, match="level"):
        bootstrap_ci(np.array([1.0, 2.0]), level=1.5)
    with pytest.raises(ValueError, match="empty"):
        iqm(np.array([]))


def test_single_seat_run_writes_csv_plots_and_report(tmp_path) -> None:
    exp = SingleSeatExperiment(algos=("draco2-sht", "a2c"), seeds=(0,), steps=400, n_envs=2, history=4)
    out = exp.run(tmp_path / "run", progress=False)
    with (out / "games.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows, "a 400-decision run of the paper game ends several games (bankruptcies end a seat's game)"
    assert tuple(rows[0]) == GAME_FIELDS
    assert {r["algo"] for r in rows} == {"draco2-sht", "a2c"}
    for r in rows:
        assert int(r["wins"]) <= int(r["bids"]) <= int(r["decisions"])
        assert np.isfinite(float(r["game_payoff"]))
    report = write_report(out)
    text = report.read_text()
    assert "| draco2-sht |" in text and "| a2c |" in text
    assert (out / "game_payoff.png").stat().st_size > 1000
    assert (out / "config.yaml").is_file()


def test_single_seat_runs_are_reproducible(tmp_path) -> None:
    exp = SingleSeatExperiment(algos=("a2c",), seeds=(3,), steps=300, n_envs=2, history=4)
    a = (exp.run(tmp_path / "a", progress=False) / "games.csv").read_text()
    b = (exp.run(tmp_path / "b", progress=False) / "games.csv").read_text()
    assert a == b


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"algos": ("nope",)}, "unknown"),
        ({"algos": ()}, "empty"),
        ({"seeds": ()}, "seeds"),
        ({"steps": 0}, "steps"),
        ({"n_envs": 0}, "n_envs"),
    ],
)
def test_single_seat_bad_input(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        SingleSeatExperiment(**kwargs)


def test_cli_errors_are_clear(tmp_path, capsys) -> None:
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert main(["run", "--algos", "nope", "--out", str(tmp_path / "x")]) == 2
    assert "unknown" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
