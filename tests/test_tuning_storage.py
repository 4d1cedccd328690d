"""Storages: URL parsing, journal files, SQLite, and clear errors for malformed or unreachable databases."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import optuna
import pytest

from sb3_draco.tuning.storage import default_storage_url, make_storage, parse_storage

HAVE_PSYCOPG2 = importlib.util.find_spec("psycopg2") is not None
HAVE_PYMYSQL = importlib.util.find_spec("pymysql") is not None


@pytest.mark.filterwarnings("ignore:Heartbeat of storage is supposed to be used with Study.optimize")
def test_default_url_is_sqlite_in_the_run_folder(tmp_path: Path) -> None:
    url = default_storage_url(tmp_path / "run")
    assert url == f"sqlite:///{(tmp_path / 'run' / 'tune.db').resolve().as_posix()}"
    storage = make_storage(url, heartbeat_interval=5)
    assert isinstance(storage, optuna.storages.RDBStorage)
    assert storage.get_heartbeat_interval() == 5
    assert (tmp_path / "run" / "tune.db").is_file()
    study = optuna.create_study(storage=storage, study_name="s", direction="maximize")
    study.tell(study.ask(), 1.0)
    assert optuna.load_study(study_name="s", storage=make_storage(url)).best_value == 1.0


@pytest.mark.parametrize("spec", ["journal:///{}/j/tune.log", "{}/j2/tune.log"])
def test_journal_storage(tmp_path: Path, spec: str) -> None:
    info = parse_storage(spec.format(tmp_path))
    assert info.kind == "journal" and not info.heartbeat
    storage = make_storage(spec.format(tmp_path))
    assert isinstance(storage, optuna.storages.JournalStorage)
    study = optuna.create_study(storage=storage, study_name="j", direction="maximize")
    study.tell(study.ask(), 2.0)
    assert info.path is not None and info.path.is_file()


@pytest.mark.parametrize(
    ("url", "match"),
    [
        ("not a url", "not a valid database URL"),
        ("", "must be a database URL"),
        ("foo://user@host/db", "dialect 'foo' is unknown"),
        ("sqlite://", "in-memory SQLite"),
        ("postgresql+psycopg2://u:secret@localhost:5432", "names no database"),
        ("journal:", "needs a path"),
    ],
)
def test_malformed_urls(url: str, match: str) -> None:
    with pytest.raises(ValueError, match=match) as info:
        make_storage(url)
    assert "secret" not in str(info.value)


def test_bad_heartbeat_settings(tmp_path: Path) -> None:
    url = default_storage_url(tmp_path)
    with pytest.raises(ValueError, match="grace_period=5 is invalid"):
        make_storage(url, heartbeat_interval=10, grace_period=5)
    with pytest.raises(ValueError, match="heartbeat_interval=0 is invalid"):
        make_storage(url, heartbeat_interval=0)
    with pytest.raises(ValueError, match="max_retry=-1 is invalid"):
        make_storage(url, max_retry=-1)


def test_sqlite_file_that_cannot_be_created(tmp_path: Path) -> None:
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a folder", encoding="utf-8")
    with pytest.raises(ValueError, match="cannot create the folder of the database file"):
        make_storage(f"sqlite:///{blocker}/sub/tune.db")


@pytest.mark.skipif(HAVE_PYMYSQL, reason="PyMySQL is installed: the missing-driver message cannot show")
def test_missing_driver_is_named() -> None:
    with pytest.raises(
        ValueError, match=r"driver 'pymysql' is not installed \(pip install PyMySQL\)"
    ) as info:
        make_storage("mysql+pymysql://u:secret@127.0.0.1:1/db")
    assert "secret" not in str(info.value)


@pytest.mark.skipif(not HAVE_PSYCOPG2, reason="the PostgreSQL driver psycopg2 is not installed")
def test_unreachable_postgres_server() -> None:
    # Port 1 on localhost: nothing listens there, so the connection is refused at once.
    with pytest.raises(ValueError, match="cannot connect to the database") as info:
        make_storage("postgresql+psycopg2://u:secret@127.0.0.1:1/db", connect_timeout=3)
    assert "secret" not in str(info.value) and "***" in str(info.value)


@pytest.mark.skipif(
    not os.environ.get("SB3_DRACO_TEST_POSTGRES_URL"), reason="SB3_DRACO_TEST_POSTGRES_URL is not set"
)
def test_wrong_password_on_a_real_server() -> None:
    from sqlalchemy.engine import make_url

    url = make_url(os.environ["SB3_DRACO_TEST_POSTGRES_URL"]).set(password="definitely-wrong")
    with pytest.raises(ValueError, match="cannot connect to the database"):
        make_storage(url.render_as_string(hide_password=False))
