"""Where a study lives: an embedded SQLite file by default, any Optuna RDB URL, or a journal file.

* ``sqlite:///<run dir>/tune.db`` (default): one machine, a few worker processes;
* ``postgresql+psycopg2://user:password@host:5432/db`` or ``mysql+pymysql://...``: many machines;
* ``journal:///path/to/tune.log`` (or a path ending in ``.log``): Optuna's journal file, for one machine or a
  shared filesystem with working file locks (no heartbeats, see below);
* ``redis://host:6379/0``: Optuna's journal on Redis (needs the ``redis`` package).

RDB storages get heartbeats: a running trial whose worker stops beating for ``grace_period`` seconds (a killed
or preempted worker) is marked FAIL by the next worker that starts a trial, and
:class:`optuna.storages.RetryHeartbeatStaleTrialCallback` enqueues a copy of it (same parameters and seed) that
some worker runs later. Journal storages have no heartbeats: a dead worker's trial stays RUNNING (mark it by
hand with ``study.tell(number, state=TrialState.FAIL)``).

Every URL is checked before any trial: a malformed URL, an unknown database dialect, a missing driver and an
unreachable server raise a ``ValueError`` whose message names the URL (password hidden) and the cause.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from pathlib import Path
from typing import Any

__all__ = ["StorageInfo", "default_storage_url", "make_storage", "parse_storage"]

#: Attempts at opening a database storage while another worker creates its tables.
_SCHEMA_ATTEMPTS = 5

#: Python modules of the database drivers SQLAlchemy uses by default, and the package that provides them.
_DRIVER_PACKAGES: dict[str, str] = {
    "psycopg2": "psycopg2-binary",
    "psycopg": "psycopg[binary]",
    "pymysql": "PyMySQL",
    "MySQLdb": "mysqlclient",
    "redis": "redis",
}


@dataclasses.dataclass(frozen=True)
class StorageInfo:
    """
    A parsed storage specification.

    :param url: the URL as given (``journal:`` resolved to an absolute path)
    :param kind: ``"rdb"``, ``"journal"`` or ``"redis"``
    :param display: the URL with the password hidden (for messages and logs)
    :param path: the file of SQLite and journal storages
    """

    url: str
    kind: str
    display: str
    path: Path | None = None

    @property
    def heartbeat(self) -> bool:
        """Whether the storage supports heartbeats (RDB storages)."""
        return self.kind == "rdb"


def default_storage_url(out_dir: str | Path) -> str:
    """``sqlite:///<out_dir>/tune.db`` (absolute path)."""
    return f"sqlite:///{(Path(out_dir).resolve() / 'tune.db').as_posix()}"


def parse_storage(url: str) -> StorageInfo:
    """
    Parse and check a storage specification without connecting.

    :param url: see the module doc
    :raises ValueError: malformed URL or unknown dialect
    """
    if not isinstance(url, str) or not url.strip():
        raise ValueError(f"storage={url!r} is invalid: must be a database URL such as 'sqlite:///tune.db'")
    url = url.strip()
    if url.startswith("journal:"):
        rest = url[len("journal:") :]
        if rest.startswith("//"):
            rest = rest[2:]
        if not rest:
            raise ValueError(
                f"storage={url!r} is invalid: a journal URL needs a path, e.g. journal:///tmp/tune.log"
            )
        path = Path(rest).resolve()
        return StorageInfo(f"journal://{path.as_posix()}", "journal", f"journal://{path.as_posix()}", path)
    if "://" not in url and url.endswith((".log", ".journal")):
        path = Path(url).resolve()
        return StorageInfo(f"journal://{path.as_posix()}", "journal", f"journal://{path.as_posix()}", path)
    if url.startswith(("redis://", "rediss://")):
        return StorageInfo(url, "redis", _hide_password(url))

    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError, NoSuchModuleError

    try:
        parsed = make_url(url)
    except (ArgumentError, ValueError) as exc:
        raise ValueError(
            f"storage={url!r} is not a valid database URL ({exc}); expected e.g. 'sqlite:///tune.db', "
            "'postgresql+psycopg2://user:password@host:5432/db', 'journal:///path/tune.log'"
        ) from None
    display = parsed.render_as_string(hide_password=True)
    try:
        parsed.get_dialect()
    except NoSuchModuleError:
        raise ValueError(
            f"storage {display!r}: the database dialect {parsed.drivername!r} is unknown; use sqlite, postgresql, "
            "mysql (optionally with a driver, e.g. postgresql+psycopg2), journal:// or redis://"
        ) from None
    except ImportError as exc:
        raise ValueError(_driver_message(display, exc)) from None
    db_path: Path | None = None
    if parsed.get_backend_name() == "sqlite":
        if not parsed.database or parsed.database == ":memory:":
            raise ValueError(
                f"storage {display!r}: an in-memory SQLite database cannot be shared by workers; give a file, "
                "e.g. sqlite:///runs/tune.db"
            )
        db_path = Path(parsed.database).resolve()
    elif not parsed.database:
        raise ValueError(f"storage {display!r}: the URL names no database (…/<database> at the end)")
    return StorageInfo(url, "rdb", display, db_path)


def _hide_password(url: str) -> str:
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return url.split("@", 1)[-1] if "@" in url else url


def _driver_message(display: str, exc: ImportError) -> str:
    module = getattr(exc, "name", None) or str(exc)
    package = _DRIVER_PACKAGES.get(str(module).split(".")[0], str(module))
    hint = "; the sb3-draco[tune] extra brings it" if package == "psycopg2-binary" else ""
    return (
        f"storage {display!r}: the database driver {module!r} is not installed (pip install {package}{hint})"
    )


def _connect_args(backend: str, timeout: float) -> dict[str, Any]:
    if backend == "sqlite":
        return {"timeout": max(timeout, 60.0)}  # wait for the other workers' write locks
    if backend in ("postgresql", "mysql"):
        return {"connect_timeout": int(max(1, timeout))}
    return {}


def make_storage(
    url: str,
    heartbeat_interval: int | None = 60,
    grace_period: int | None = None,
    max_retry: int | None = 2,
    connect_timeout: float = 10.0,
) -> Any:
    """
    Build the Optuna storage of a URL, after checking that it can be reached.

    :param url: see the module doc
    :param heartbeat_interval: seconds between a running trial's heartbeats (RDB storages; ``None``: none)
    :param grace_period: seconds without a heartbeat after which a running trial counts as dead (default:
        twice the interval)
    :param max_retry: how many times a dead worker's trial is re-enqueued (``None``: without limit)
    :param connect_timeout: seconds to wait for a database server
    :return: an Optuna storage
    :raises ValueError: malformed URL, unknown dialect, missing driver, unreachable server, bad heartbeat
        settings
    """
    import optuna

    info = parse_storage(url)
    for name, value in (("heartbeat_interval", heartbeat_interval), ("grace_period", grace_period)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ValueError(f"{name}={value!r} is invalid: must be an integer >= 1 (seconds) or None")
    if max_retry is not None and (
        isinstance(max_retry, bool) or not isinstance(max_retry, int) or max_retry < 0
    ):
        raise ValueError(f"max_retry={max_retry!r} is invalid: must be an integer >= 0 or None")
    if heartbeat_interval is not None and grace_period is not None and grace_period <= heartbeat_interval:
        raise ValueError(
            f"grace_period={grace_period} is invalid: must be larger than heartbeat_interval={heartbeat_interval}"
        )

    if info.kind == "journal":
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        assert info.path is not None
        try:
            info.path.parent.mkdir(parents=True, exist_ok=True)
            return JournalStorage(JournalFileBackend(str(info.path)))
        except OSError as exc:
            raise ValueError(f"storage {info.display!r}: cannot open the journal file: {exc}") from None
    if info.kind == "redis":
        from optuna.storages.journal import JournalRedisBackend, JournalStorage

        try:
            return JournalStorage(JournalRedisBackend(info.url))
        except ImportError as exc:
            raise ValueError(_driver_message(info.display, exc)) from None
        except Exception as exc:
            raise ValueError(f"storage {info.display!r}: cannot reach the Redis server: {exc}") from None

    import sqlalchemy
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import IntegrityError, SQLAlchemyError

    backend = make_url(info.url).get_backend_name()
    if info.path is not None:
        try:
            info.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(
                f"storage {info.display!r}: cannot create the folder of the database file: {exc}"
            ) from None
    connect_args = _connect_args(backend, connect_timeout)
    try:
        engine = sqlalchemy.create_engine(info.url, connect_args=connect_args)
        with engine.connect():
            pass
        engine.dispose()
    except ImportError as exc:
        raise ValueError(_driver_message(info.display, exc)) from None
    except SQLAlchemyError as exc:
        cause = str(getattr(exc, "orig", None) or exc).strip().splitlines()
        raise ValueError(
            f"storage {info.display!r}: cannot connect to the database: {cause[0] if cause else exc}"
        ) from None
    if heartbeat_interval is not None and grace_period is None:
        grace_period = 2 * heartbeat_interval
    # Workers started together on a new database create Optuna's tables at the same moment; all but one then hit
    # a unique violation in the database catalogue. The tables exist by the next attempt.
    for attempt in range(_SCHEMA_ATTEMPTS):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                callback = None
                if heartbeat_interval is not None:
                    callback = optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=max_retry)
                return optuna.storages.RDBStorage(
                    info.url,
                    engine_kwargs={"connect_args": connect_args, "pool_pre_ping": True},
                    heartbeat_interval=heartbeat_interval,
                    grace_period=grace_period if heartbeat_interval is not None else None,
                    heartbeat_stale_trial_callback=callback,
                )
        except SQLAlchemyError as exc:
            cause = str(getattr(exc, "orig", None) or exc).strip().splitlines()
            racing = isinstance(exc, IntegrityError) or "duplicate key" in str(exc)
            if racing and attempt + 1 < _SCHEMA_ATTEMPTS:
                time.sleep(0.5 * (attempt + 1))
                continue
            raise ValueError(
                f"storage {info.display!r}: the database cannot hold an Optuna study: {cause[0] if cause else exc}"
            ) from None
    raise AssertionError("unreachable: the last attempt returns or raises")
