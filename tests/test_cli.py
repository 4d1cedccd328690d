"""Tests of the ``sb3-draco`` command: train, resume, report and bad input (clear errors, nothing overwritten)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sb3_draco.cli import main

TINY = ["--steps", "40", "--seeds", "2", "--n-games", "2", "--history", "4", "--quiet", "--no-tensorboard"]


def population_yaml(path: Path, extra: str = "") -> Path:
    path.write_text(
        "config: paper_fp\n"
        "config_overrides: {game_length: 20}\n"
        "n_games: 2\n"
        "history: 4\n"
        "learners:\n"
        "  - {name: a2c, algo: a2c, seats: [0, 1], hyperparams: {n_steps: 4, policy_kwargs: {net_arch: [8]}}}\n"
        "  - {name: ppo, algo: ppo, seats: [2], hyperparams: {n_steps: 8, batch_size: 16}}\n"
        "  - {name: bots, algo: 'scripted:random', seats: [3, 4, 5]}\n" + extra,
        encoding="utf-8",
    )
    return path


def test_train_a_population_file_then_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    pop = population_yaml(tmp_path / "pop.yaml")
    assert main(["train", "--population", str(pop), "--out", str(out), *TINY]) == 0
    printed = capsys.readouterr().out
    assert "report:" in printed and str(out.resolve()) in printed
    meta = json.loads((out / "run.json").read_text())
    assert meta["kind"] == "train" and meta["seeds"] == [0, 1] and meta["scenario"] == "pop"
    for seed in (0, 1):
        assert (out / f"seed_{seed}" / "games.csv").is_file() and (
            out / f"seed_{seed}" / "done.json"
        ).is_file()
    assert (out / "report.md").is_file() and any((out / "plots").glob("*.png"))
    assert main(["report", str(out)]) == 0
    # A finished run resumed does nothing and changes nothing.
    before = (out / "seed_0" / "games.csv").read_text()
    assert main(["train", "--resume", str(out), *TINY]) == 0
    assert (out / "seed_0" / "games.csv").read_text() == before


def test_frozen_models_play_in_a_population(tmp_path: Path) -> None:
    first = tmp_path / "first"
    assert (
        main(["train", "--population", str(population_yaml(tmp_path / "p.yaml")), "--out", str(first), *TINY])
        == 0
    )
    model = first / "seed_0" / "models" / "ppo.zip"
    assert model.is_file()
    pop = tmp_path / "frozen.yaml"
    pop.write_text(
        "config: paper_fp\nconfig_overrides: {game_length: 20}\nn_games: 2\nhistory: 4\nlearners:\n"
        "  - {name: a2c, algo: a2c, seats: [0, 1, 2, 3, 4], hyperparams: {n_steps: 4}}\n"
        f"  - {{name: old, algo: 'frozen:ppo:{model}', seats: [5]}}\n",
        encoding="utf-8",
    )
    assert main(["train", "--population", str(pop), "--out", str(tmp_path / "second"), *TINY]) == 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train", "--scenario", "fp-nobody-payoff"], "scenario 'fp-nobody-payoff' is unknown"),
        (["train"], "give --scenario NAME"),
        (["compare", "--algos", "draco2,ppo3"], "algorithm 'ppo3' is unknown"),
        (["train", "--scenario", "fp-hetero-payoff", "--seeds", "0"], "seeds=[] is invalid"),
        (["train", "--resume", "/nonexistent/run"], "is not a run folder"),
        (["train", "--scenario", "fp-hetero-payoff", "--torch-threads", "0"], "torch_threads=0 is invalid"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*args, "--out", str(tmp_path / "x")] if args[0] != "report" else args) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()  # nothing written


def test_bad_population_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("learners: [unclosed\n", encoding="utf-8")
    assert main(["train", "--population", str(bad_yaml), "--out", str(tmp_path / "o1")]) == 2
    assert "is not valid YAML" in capsys.readouterr().err
    seats = population_yaml(tmp_path / "seats.yaml").read_text().replace("seats: [3, 4, 5]", "seats: [3, 4]")
    (tmp_path / "seats.yaml").write_text(seats, encoding="utf-8")
    assert main(["train", "--population", str(tmp_path / "seats.yaml"), "--out", str(tmp_path / "o2")]) == 2
    assert "seats [5] have no owner" in capsys.readouterr().err
    unknown = population_yaml(tmp_path / "u.yaml", extra="colour: blue\n")
    assert main(["train", "--population", str(unknown), "--out", str(tmp_path / "o3")]) == 2
    assert "unknown key(s) ['colour']" in capsys.readouterr().err
    assert (
        not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists() and not (tmp_path / "o3").exists()
    )


def test_nothing_is_overwritten(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    pop = population_yaml(tmp_path / "pop.yaml")
    assert main(["train", "--population", str(pop), "--out", str(out), *TINY]) == 0
    snapshot = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    capsys.readouterr()
    # --out into an existing run folder
    assert main(["train", "--population", str(pop), "--out", str(out), *TINY]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    # --resume with another scenario
    assert main(["train", "--scenario", "sp-all-sht-payoff", "--resume", str(out), *TINY]) == 2
    assert "holds population 'pop', not 'sp-all-sht-payoff'" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == snapshot
