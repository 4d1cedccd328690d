"""rl-zoo3 with DRACO2 through ``python -m sb3_draco.zoo`` (needs the ``zoo`` extra)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rl_zoo3")
optuna = pytest.importorskip("optuna")

ENV = "sb3_draco/FirstPriceReverse-v0"


def test_the_shipped_hyperparams_cover_every_registered_id() -> None:
    import yaml

    from sb3_draco.envs import ENV_IDS
    from sb3_draco.zoo import HYPERPARAMS_FILE, _with_conf_file

    path = Path(_with_conf_file(["--algo", "draco2"])[-1])
    assert path.is_file() and path.as_posix().endswith(HYPERPARAMS_FILE)
    table = yaml.safe_load(path.read_text(encoding="utf-8"))
    assert set(table) == set(ENV_IDS)
    assert all(entry["policy"] == "DracoPolicy" for entry in table.values())
    assert _with_conf_file(["--algo", "ppo"]) == ["--algo", "ppo"]
    assert _with_conf_file(["--algo", "draco2", "-conf", "x.yml"]) == ["--algo", "draco2", "-conf", "x.yml"]


def test_an_optimize_trial_gives_its_env_settings_to_the_envs(tmp_path: Path) -> None:
    from sb3_draco import zoo
    from sb3_draco.tuning.space import ZOO_ENV_KWARGS, sample_draco2_params

    zoo.register()
    manager = zoo._experiment_manager()(argparse.Namespace(), "draco2", ENV, str(tmp_path), n_timesteps=64)
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1)).ask()
    kwargs = sample_draco2_params(trial)
    assert "backoff_threshold" not in kwargs
    manager._trial = trial
    env = manager.create_envs(1, no_log=True)
    wanted = trial.user_attrs[ZOO_ENV_KWARGS]
    assert env.envs[0].unwrapped.config.backoff_threshold == pytest.approx(wanted["backoff_threshold"])
    assert env.observation_space.shape[0] == wanted["history"]
    manager._trial = None
    assert manager.create_envs(1, no_log=True).envs[0].unwrapped.config.backoff_threshold == pytest.approx(
        0.1
    )


@pytest.mark.slow
def test_train_optimize_and_enjoy_with_rendering(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    zoo = [sys.executable, "-m", "sb3_draco.zoo"]
    train = subprocess.run(
        [*zoo, "train", "--algo", "draco2", "--env", ENV, "-n", "300", "-f", str(logs), "--eval-freq", "-1"],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert train.returncode == 0, train.stderr[-3000:]
    assert any(logs.glob("draco2/*/sb3_draco-FirstPriceReverse-v0.zip"))
    enjoy = subprocess.run(
        [*zoo, "enjoy", "--algo", "draco2", "--env", ENV, "-f", str(logs), "-n", "20"],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert enjoy.returncode == 0, enjoy.stderr[-3000:]
    assert enjoy.stdout.count("seat 0 | step ") >= 1  # render_mode="human": one text line per step
    optimize = subprocess.run(
        [
            *zoo,
            "train",
            "--algo",
            "draco2",
            "--env",
            ENV,
            "-n",
            "200",
            "-f",
            str(tmp_path / "opt"),
            "-optimize",
            "--n-trials",
            "1",
            "--n-jobs",
            "1",
            "--n-evaluations",
            "1",
            "--eval-episodes",
            "1",
            "--sampler",
            "random",
            "--pruner",
            "none",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert optimize.returncode == 0, optimize.stderr[-3000:]
    assert "Trial 0 finished with value" in optimize.stderr + optimize.stdout
