"""Engines, transactions and migrations for the two supported databases.

``DB`` is a SQLite file path (the default: one command, no server) or a ``postgresql://`` URL (a real crowd).

SQLite: WAL journal, a busy timeout, ``synchronous=FULL`` (a commit is on disk before the 2xx goes out) and
``BEGIN IMMEDIATE`` for every write transaction, so a lease claim takes the write lock before it reads. In a server
process the write transactions of concurrent requests (``Database.run``) go to one committer thread that runs the
waiting ones back to back, each in its own SAVEPOINT, and commits them together: one fsync for the group (group
commit), the same result as running them one after the other, and no thread polls the file lock.
PostgreSQL: READ COMMITTED with row locks (``FOR UPDATE SKIP LOCKED`` for claims, see :mod:`.queue`); each
``run`` is its own transaction.
"""
from __future__ import annotations

import queue as queue_mod
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from sqlalchemy import create_engine, event
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import DBAPIError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

MIGRATIONS = Path(__file__).resolve().parent / "migrations"
SQLITE_BUSY_TIMEOUT_MS = 15000


def database_url(db: str) -> str:
    """A SQLAlchemy URL for DB: a ``postgresql://`` URL (psycopg 3 driver), a ``sqlite://`` URL or a file path."""
    db = str(db)
    if db.startswith(("postgresql://", "postgres://")):
        return "postgresql+psycopg://" + db.split("://", 1)[1]
    if "://" in db:
        return db
    return "sqlite:///" + str(Path(db).expanduser().resolve())


def redact(url: str) -> str:
    return make_url(database_url(url)).render_as_string(hide_password=True)


class Database:
    """One engine plus a session factory; ``write()`` and ``read()`` open a transaction each."""

    def __init__(self, db: str, pool_size: int = 20):
        self.url = database_url(db)
        self.dialect = make_url(self.url).get_backend_name()
        if self.dialect == "sqlite":
            self.engine = create_engine(self.url, pool_size=pool_size, max_overflow=pool_size,
                                        connect_args={"check_same_thread": False, "timeout": SQLITE_BUSY_TIMEOUT_MS / 1000})
            _sqlite_events(self.engine)
        elif self.dialect == "postgresql":
            # no pre-ping (a round trip per checkout): a connection the server dropped fails its first statement,
            # SQLAlchemy then refreshes the whole pool, and run() retries a transaction once on such a failure
            self.engine = create_engine(self.url, pool_size=pool_size, max_overflow=pool_size, pool_recycle=1800)
        else:
            raise ValueError(f"unsupported database {redact(db)!r}: give a SQLite file path or a postgresql:// URL")
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._write_lock = threading.Lock() if self.dialect == "sqlite" else None
        self._committer: GroupCommitter | None = None

    @property
    def is_sqlite(self) -> bool:
        return self.dialect == "sqlite"

    @contextmanager
    def write(self) -> Iterator[Session]:
        """A write transaction: BEGIN IMMEDIATE on SQLite. Commits on success, rolls back on error."""
        lock = self._write_lock
        if lock is not None:
            lock.acquire()
        try:
            session = self._sessions()
            if self.is_sqlite:
                session.connection(execution_options={"sqlite_immediate": True})
            try:
                yield session
                session.commit()
            except BaseException:
                session.rollback()
                raise
            finally:
                session.close()
        finally:
            if lock is not None:
                lock.release()

    def run(self, fn):
        """``fn(session)`` in a write transaction; its result once committed. Exceptions roll back what ``fn``
        did and are raised here."""
        if self.is_sqlite:
            if self._committer is None:
                with self._write_lock:
                    if self._committer is None:
                        self._committer = GroupCommitter(self)
            return self._committer.run(fn)
        for attempt in (0, 1):
            try:
                with self.write() as s:
                    return fn(s)
            except DBAPIError as e:  # the connection was gone (server restarted); every transaction here is
                # idempotent (claims return the active lease, submissions are keyed), so one retry is safe
                if not (e.connection_invalidated and attempt == 0):
                    raise

    @contextmanager
    def read(self) -> Iterator[Session]:
        session = self._sessions()
        try:
            yield session
        finally:
            session.close()  # ends the transaction; loaded objects stay usable (detached, not expired)

    def dispose(self) -> None:
        if self._committer is not None:
            self._committer.stop()
            self._committer = None
        self.engine.dispose()


class _Job:
    __slots__ = ("fn", "result", "error", "done")

    def __init__(self, fn):
        self.fn, self.result, self.error, self.done = fn, None, None, threading.Event()


class GroupCommitter:
    """One thread that runs queued write transactions on SQLite, many per COMMIT."""

    MAX_GROUP = 64

    def __init__(self, database: Database):
        self.db = database
        self._jobs: queue_mod.SimpleQueue = queue_mod.SimpleQueue()
        self._thread = threading.Thread(target=self._loop, name="sqlite-group-commit", daemon=True)
        self._thread.start()

    def run(self, fn):
        job = _Job(fn)
        self._jobs.put(job)
        job.done.wait()
        if job.error is not None:
            raise job.error
        return job.result

    def stop(self) -> None:
        self._jobs.put(None)
        self._thread.join(5)

    def _loop(self) -> None:
        while True:
            first = self._jobs.get()
            if first is None:
                return
            group = [first]
            while len(group) < self.MAX_GROUP:
                try:
                    job = self._jobs.get_nowait()
                except queue_mod.Empty:
                    break
                if job is None:
                    self._jobs.put(None)
                    break
                group.append(job)
            self._commit(group)

    def _commit(self, group: list[_Job]) -> None:
        for attempt in range(5):
            session = self.db._sessions()
            try:
                session.connection(execution_options={"sqlite_immediate": True})
                for job in group:
                    job.error = job.result = None
                    savepoint = session.begin_nested()
                    try:
                        job.result = job.fn(session)
                        session.flush()
                        savepoint.commit()
                    except Exception as e:  # noqa: BLE001 - handed to the caller
                        savepoint.rollback()
                        job.error = e
                session.commit()
                break
            except OperationalError as e:
                session.rollback()
                if "locked" in str(e) and attempt < 4:  # another process held the file lock past the timeout
                    time.sleep(0.05 * (attempt + 1))
                    continue
                for job in group:
                    job.error, job.result = e, None
                break
            except Exception as e:  # noqa: BLE001 - the COMMIT failed: nothing of the group is stored
                session.rollback()
                for job in group:
                    job.error, job.result = e, None
                break
            finally:
                session.close()
        for job in group:
            job.done.set()


def _sqlite_events(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _connect(dbapi_conn, _record):
        dbapi_conn.isolation_level = None  # SQLAlchemy emits BEGIN itself (below)
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
        cur.execute("PRAGMA synchronous=FULL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _begin(conn):
        immediate = conn.get_execution_options().get("sqlite_immediate")
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


def alembic_config(url: str):
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return cfg


def migrate(database: Database, revision: str = "head") -> None:
    """Bring the schema to ``revision`` (alembic upgrade); safe to run on an up-to-date database."""
    from alembic import command

    cfg = alembic_config(database.url)
    with database.engine.connect() as conn:
        if database.is_sqlite:
            conn = conn.execution_options(sqlite_immediate=True)
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, revision)
        conn.commit()


def current_revision(database: Database) -> str | None:
    from alembic.runtime.migration import MigrationContext

    with database.engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def head_revision() -> str:
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()
