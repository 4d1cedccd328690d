"""The ``sb3-draco`` command on a user's mistakes and on file system faults, run as a real subprocess: exit 2 and
one line (no traceback), nothing written before the input is checked; Ctrl-C exits 130 with the resume command;
``--resume RUN_DIR`` alone continues a run with the settings of its ``run.json``."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

FAST = ["--n-games", "2", "--history", "4", "--quiet", "--no-tensorboard"]


def population(
    path: Path,
    learner: str = "{name: ppo, algo: ppo, seats: [0, 1], hyperparams: {n_steps: 8, batch_size: 16}}",
) -> Path:
    path.write_text(
        "config: paper_fp\nconfig_overrides: {game_length: 20}\nn_games: 2\nhistory: 4\nlearners:\n"
        f"  - {learner}\n  - {{name: bots, algo: 'scripted:random', seats: [2, 3, 4, 5]}}\n",
        encoding="utf-8",
    )
    return path


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sb3_draco.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=600
    )


def assert_one_line_error(proc: subprocess.CompletedProcess[str], message: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert message in lines[0], lines[0]


@pytest.mark.parametrize(
    ("learner", "message"),
    [
        ("{name: p, algo: ppo, seats: [0, 1], hyperparams: {learning_rate: .nan}}", "learning_rate=nan"),
        ("{name: p, algo: ppo, seats: [0, 1], hyperparams: {gamma: 1.5}}", "gamma=1.5 is invalid: must be"),
        ("{name: p, algo: a2c, seats: [0, 1], hyperparams: {n_steps: 0}}", "n_steps=0 is invalid"),
        (
            "{name: p, algo: ppo, seats: [0, 1], hyperparams: {policy_kwargs: {net_arch: [.inf]}}}",
            "net_arch[0]=inf",
        ),
    ],
)
def test_bad_hyperparameter_values_name_file_learner_and_field(
    tmp_path: Path, learner: str, message: str
) -> None:
    pop = population(tmp_path / "pop.yaml", learner)
    proc = cli("train", "--population", str(pop), "--steps", "40", "--out", str(tmp_path / "out"), *FAST)
    assert_one_line_error(proc, message)
    assert "pop.yaml" in proc.stderr and "learner 'p'" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_bad_tuned_file_and_config_override_typo(tmp_path: Path) -> None:
    pop = population(tmp_path / "pop.yaml")
    tuned = tmp_path / "best.yaml"
    tuned.write_text("algo: ppo\nhyperparams: {gamma: 2.0}\n", encoding="utf-8")
    out = tmp_path / "out"
    proc = cli(
        "train", "--population", str(pop), "--hyperparams", str(tuned), "--steps", "40", "--out", str(out)
    )
    assert_one_line_error(proc, "best.yaml")
    assert "['ppo']" in proc.stderr and "gamma=2.0" in proc.stderr
    typo = tmp_path / "typo.yaml"
    typo.write_text(pop.read_text().replace("game_length", "game_lenght"), encoding="utf-8")
    proc = cli("train", "--population", str(typo), "--steps", "40", "--out", str(out))
    assert_one_line_error(proc, "config_overrides has unknown AuctionConfig field(s) ['game_lenght']")
    assert "typo.yaml" in proc.stderr
    assert not out.exists()


def test_budgets_that_end_no_game_are_refused_up_front(tmp_path: Path) -> None:
    pop = population(tmp_path / "pop.yaml")
    out = tmp_path / "out"
    assert_one_line_error(
        cli("train", "--population", str(pop), "--steps", "0", "--out", str(out)), "--steps 0"
    )
    proc = cli("train", "--population", str(pop), "--steps", "19", "--out", str(out))
    assert_one_line_error(proc, "--steps 19 is shorter than one game (game_length=20)")
    proc = cli("compare", "--algos", "ppo", "--steps", "100", "--out", str(out), *FAST)
    assert_one_line_error(proc, "--steps 100 is shorter than one game (game_length=150)")
    assert not out.exists()


def test_out_that_is_a_file_or_under_one(tmp_path: Path) -> None:
    pop = population(tmp_path / "pop.yaml")
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a folder", encoding="utf-8")
    for out in (blocker, blocker / "sub" / "run"):
        train = cli("train", "--population", str(pop), "--steps", "40", "--out", str(out), *FAST)
        assert_one_line_error(train, "is a file" if out == blocker else "lies under the file")
        compare = cli("compare", "--algos", "ppo", "--steps", "150", "--out", str(out), *FAST)
        assert_one_line_error(compare, str(out))
        run = cli("run", "--out", str(out), "--quiet")
        assert_one_line_error(run, str(out))
        eq = cli("equilibrium", "--check", "B6", "--algos", "ppo", "--steps", "256", "--out", str(out))
        assert_one_line_error(eq, str(out))
    assert blocker.read_text(encoding="utf-8") == "not a folder"


def test_an_os_error_while_writing_the_report_is_one_line(tmp_path: Path) -> None:
    pop = population(tmp_path / "pop.yaml")
    out = tmp_path / "run"
    assert (
        cli(
            "train", "--population", str(pop), "--steps", "40", "--seeds", "1", "--out", str(out), *FAST
        ).returncode
        == 0
    )
    (out / "report.md").unlink()
    (out / "report.md").mkdir()  # the report cannot be written where a folder stands
    proc = cli("report", str(out))
    assert_one_line_error(proc, "report.md")


def test_resume_alone_takes_run_json_and_refuses_conflicting_flags(tmp_path: Path) -> None:
    pop = population(tmp_path / "pop.yaml")
    out = tmp_path / "run"
    args = ["--population", str(pop), "--steps", "40", "--seeds", "2", "--checkpoint-every", "20", *FAST]
    assert cli("train", *args, "--out", str(out)).returncode == 0
    (out / "seed_1" / "done.json").unlink()  # seed 1 as if it had been killed after its checkpoint
    before = (out / "seed_0" / "games.csv").read_text(encoding="utf-8")
    for flag, value in (("--n-games", "7"), ("--steps", "60"), ("--seeds", "3")):
        proc = cli("train", "--resume", str(out), flag, value)
        assert_one_line_error(proc, f"{flag} {value}")
        assert "conflicts with the run's" in proc.stderr
    proc = cli("train", "--resume", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert (out / "seed_1" / "done.json").is_file()
    assert json.loads((out / "seed_1" / "done.json").read_text())["steps"] == 40
    assert (out / "seed_0" / "games.csv").read_text(encoding="utf-8") == before


def test_ctrl_c_exits_130_with_what_was_kept_and_the_resume_command(tmp_path: Path) -> None:
    pop = population(tmp_path / "pop.yaml")
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sb3_draco.cli",
            "train",
            "--population",
            str(pop),
            "--steps",
            "4000",
            "--seeds",
            "2",
            "--checkpoint-every",
            "20",
            "--out",
            str(out),
            *FAST,
        ],
        stderr=subprocess.PIPE,
        text=True,
        # A child of a non-interactive shell may inherit an ignored SIGINT: restore the default.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 300
    while not (out / "seed_0" / "checkpoint" / "meta.json").is_file():
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "seed 0 checkpoint at step" in lines[0] and "seed 1 not started" in lines[0]
    assert lines[0].endswith(f"continue with: sb3-draco train --resume {out}")


def test_tune_out_and_export_are_checked_before_the_study_starts(tmp_path: Path) -> None:
    blocker = tmp_path / "file.txt"
    blocker.write_text("x", encoding="utf-8")
    tune = ["tune", "--scenario", "fp-hetero-payoff", "--steps", "64", "--n-trials", "1", "--n-games", "2"]
    assert_one_line_error(cli(*tune, "--out", str(blocker)), "is a file")
    out = tmp_path / "study"
    assert_one_line_error(
        cli(*tune, "--out", str(out), "--export", str(blocker / "best.yaml")), "lies under the file"
    )
    assert_one_line_error(cli(*tune, "--out", str(out), "--export", str(tmp_path)), "is a folder")
    assert not out.exists()


def test_compare_resume_alone_and_ctrl_c_of_tune(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    args = ["--algos", "ppo", "--steps", "150", "--seeds", "1", "--n-games", "2", "--history", "4"]
    assert cli("compare", *args, "--out", str(out), "--quiet", "--no-tensorboard").returncode == 0
    (out / "all-ppo" / "seed_0" / "done.json").unlink()
    assert_one_line_error(
        cli("compare", "--resume", str(out), "--algos", "ppo,a2c"), "conflicts with the run's algos"
    )
    proc = cli("compare", "--resume", str(out), "--quiet", "--no-tensorboard")
    assert proc.returncode == 0, proc.stderr
    assert (out / "all-ppo" / "seed_0" / "done.json").is_file()

    study = tmp_path / "study"
    tune = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sb3_draco.cli",
            "tune",
            "--scenario",
            "fp-hetero-payoff",
            "--steps",
            "20000",
            "--n-trials",
            "5",
            "--n-games",
            "2",
            "--out",
            str(study),
            "--no-plots",
        ],
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 300
    while not (study / "tune.db").is_file():
        assert tune.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    time.sleep(2.0)
    tune.send_signal(signal.SIGINT)
    _, err = tune.communicate(timeout=120)
    assert tune.returncode == 130
    last = err.strip().splitlines()[-1]
    assert (
        "Traceback" not in err
        and "interrupted" in last
        and "same command: sb3-draco tune " in last
        and "--scenario fp-hetero-payoff" in last
    )


def test_omp_num_threads_is_the_default_thread_count(tmp_path: Path) -> None:
    import os

    pop = population(tmp_path / "pop.yaml")
    out = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    args = ["train", "--population", str(pop), "--steps", "20", "--seeds", "1", "--out", str(out), *FAST]
    proc = subprocess.run(
        [sys.executable, "-m", "sb3_draco.cli", *args], capture_output=True, text=True, env=env
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "seed_0" / "done.json").read_text())["torch_threads"] == 1


def test_the_demo_puts_draco2_and_stock_learners_in_one_game() -> None:
    from sb3_draco.cli import MAIN_JOB
    from sb3_draco.population import get_scenario, mixed_population

    spec = mixed_population(get_scenario(MAIN_JOB["scenario"]), MAIN_JOB["algos"])
    labels = {ls.label for ls in spec.learners}
    assert "DRA" in labels and {"PPO", "A2C"} <= labels
    assert MAIN_JOB["steps"] >= 2 * spec.config.game_length  # games end, so the report has figures


@pytest.mark.slow
def test_the_demo_writes_plots_and_a_report_and_says_what_to_run_next(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = cli("run", "--out", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert lines[0] == f"run folder: {out.resolve()}" and "sb3-draco train --scenario" in proc.stdout
    assert lines[-1].startswith("(docs/population.md")
    report = (out / "report.md").read_text(encoding="utf-8")
    assert (
        "| DRA |" in report
        and "| PPO |" in report
        and "| A2C |" in report
        and "reference: scripted" in report
    )
    assert any((out / "plots").glob("*.png"))


def test_tune_remembers_an_interrupt_that_a_library_swallowed() -> None:
    """Ctrl-C raises KeyboardInterrupt and is remembered: the next training step of a trial raises it again."""
    import os

    from sb3_draco.tuning.cli import _remember_interrupts
    from sb3_draco.tuning.objective import STOP_REQUESTED, TrialEvalCallback, TuneSettings

    previous = signal.getsignal(signal.SIGINT)
    restore = _remember_interrupts()
    try:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        assert STOP_REQUESTED.is_set()
        callback = TrialEvalCallback(
            None, TuneSettings(scenario="fp-hetero-payoff", algo="draco2-dra", steps=1000)
        )
        with pytest.raises(KeyboardInterrupt):
            callback._on_step()
    finally:
        restore()
        STOP_REQUESTED.clear()
    assert signal.getsignal(signal.SIGINT) is previous
