"""Worker processes sharing a study: a worker killed mid-trial, and two workers on a real PostgreSQL server.

The PostgreSQL test needs a server: ``.ci/postgres.sh`` installs and starts one (as root on Debian) and CI exports
``SB3_DRACO_TEST_POSTGRES_URL=postgresql+psycopg2://sb3draco:sb3draco@localhost:5432/sb3draco_test``; without
the variable the test is skipped.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from sb3_draco.tuning.storage import make_storage

optuna.logging.set_verbosity(optuna.logging.WARNING)

POSTGRES_URL = os.environ.get("SB3_DRACO_TEST_POSTGRES_URL")
needs_postgres = pytest.mark.skipif(
    not POSTGRES_URL,
    reason="SB3_DRACO_TEST_POSTGRES_URL is not set (run .ci/postgres.sh as root and export "
    "SB3_DRACO_TEST_POSTGRES_URL=postgresql+psycopg2://sb3draco:sb3draco@localhost:5432/sb3draco_test)",
)

#: Small trials: 2 games, evaluations on 2 games.
TRIAL = ["--scenario", "fp-hetero-payoff", "--n-games", "2", "--eval-games", "2", "--no-plots"]


def _worker(tmp: Path, url: str, study: str, index: int, *extra: str) -> subprocess.Popen[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    cmd = [sys.executable, "-m", "sb3_draco.tuning", "tune", *TRIAL, "--storage", url, "--study", study]
    cmd += ["--out", str(tmp / f"w{index}"), "--worker-index", str(index), *extra]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait(proc: subprocess.Popen[str], timeout: float = 600) -> str:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, f"worker failed ({proc.returncode}):\n{err[-3000:]}"
    return out


def _trial_in_training(url: str, study: str, proc: subprocess.Popen[str], deadline: float = 300) -> int:
    """
    Poll the storage until a RUNNING trial has beaten its heart and reported a first intermediate value (it is
    mid-training: parameters sampled, seed recorded); return its number.
    """
    import sqlalchemy

    engine = sqlalchemy.create_engine(url)
    start = time.monotonic()
    query = sqlalchemy.text(
        "SELECT t.number FROM trials t JOIN studies s ON s.study_id = t.study_id "
        "JOIN trial_heartbeats h ON h.trial_id = t.trial_id "
        "JOIN trial_intermediate_values v ON v.trial_id = t.trial_id "
        "WHERE s.study_name = :name AND t.state = 'RUNNING'"
    )
    try:
        while time.monotonic() - start < deadline:
            assert proc.poll() is None, f"the worker exited early:\n{proc.communicate()[1][-3000:]}"
            try:
                with engine.connect() as conn:
                    row = conn.execute(query, {"name": study}).first()
            except sqlalchemy.exc.DBAPIError:  # tables not created yet, or a write lock
                row = None
            if row is not None:
                return int(row[0])
            time.sleep(0.05)
    finally:
        engine.dispose()
    raise AssertionError("no trial started within the deadline")


# The PostgreSQL variant repeats the same path on the distributed backend: slow suite only.
@pytest.mark.parametrize(
    "backend", ["sqlite", pytest.param("postgres", marks=[needs_postgres, pytest.mark.slow])]
)
def test_killed_worker_trial_fails_and_is_retried(tmp_path: Path, backend: str) -> None:
    url = f"sqlite:///{tmp_path / 'kill.db'}" if backend == "sqlite" else str(POSTGRES_URL)
    study = f"kill-{uuid.uuid4().hex[:8]}"
    # Long enough that the kill lands mid-trial; 1 s heartbeats, dead after 3 s of silence.
    settings = ["--steps", "1024", "--eval-every", "512", "--n-trials", "2"]
    beat = ["--heartbeat-interval", "1", "--grace-period", "3"]
    a = _worker(tmp_path, url, study, 0, *settings, *beat)
    try:
        number = _trial_in_training(url, study, a)
        os.kill(a.pid, signal.SIGKILL)
        a.wait(timeout=60)
    finally:
        if a.poll() is None:
            a.kill()
        a.communicate()
    assert a.returncode == -signal.SIGKILL
    storage = make_storage(url, heartbeat_interval=1, grace_period=3)
    killed = optuna.load_study(study_name=study, storage=storage).trials[number]
    assert killed.state == TrialState.RUNNING  # nobody has noticed yet
    assert killed.params and sorted(killed.intermediate_values) == [512]
    time.sleep(4)  # past the grace period

    b = _worker(tmp_path, url, study, 1, *settings, *beat)
    _wait(b)
    trials = optuna.load_study(study_name=study, storage=storage).trials
    states = {t.number: t.state for t in trials}
    assert states[number] == TrialState.FAIL
    retries = [t for t in trials if t.system_attrs.get("failed_trial") == number]
    assert len(retries) == 1
    retry = retries[0]
    assert retry.state == TrialState.COMPLETE
    assert retry.params == killed.params and retry.user_attrs["seed"] == killed.user_attrs["seed"]
    assert retry.user_attrs["worker"]["index"] == 1
    assert sum(s == TrialState.COMPLETE for s in states.values()) == 2  # the budget: FAIL does not count
    assert (tmp_path / "w1" / "best.yaml").is_file()
    if backend == "postgres":
        optuna.delete_study(study_name=study, storage=storage)


@needs_postgres
def test_two_workers_share_one_postgres_study(tmp_path: Path) -> None:
    url = str(POSTGRES_URL)
    study = f"pair-{uuid.uuid4().hex[:8]}"
    # A global budget of 4 and at most 2 per worker: both workers must contribute.
    args = ["--steps", "256", "--eval-every", "128", "--n-trials", "4", "--max-worker-trials", "2"]
    workers = [_worker(tmp_path, url, study, i, *args) for i in (0, 1)]
    try:
        for w in workers:
            _wait(w)
    finally:
        for w in workers:
            if w.poll() is None:
                w.kill()
    storage = make_storage(url)
    loaded = optuna.load_study(study_name=study, storage=storage)
    trials = loaded.get_trials(states=(TrialState.COMPLETE,))
    assert len(trials) == 4 == len(loaded.trials)
    by_worker = sorted(t.user_attrs["worker"]["index"] for t in trials)
    assert by_worker == [0, 0, 1, 1]
    assert len({t.user_attrs["worker"]["pid"] for t in trials}) == 2
    assert len({tuple(sorted(t.params.items())) for t in trials}) == 4  # distinct sampler streams
    assert loaded.user_attrs["settings"]["scenario"] == "fp-hetero-payoff"
    from sqlalchemy.engine import make_url

    password = make_url(url).password
    for t in trials:  # the recorded command names the storage without its password
        assert "--storage postgresql" in t.user_attrs["command"]
        assert not password or f":{password}@" not in t.user_attrs["command"]
    optuna.delete_study(study_name=study, storage=storage)
