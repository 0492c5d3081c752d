"""Engines, transactions and migrations for the two supported databases.

``DB`` is a SQLite file path (the default: one command, no server) or a ``postgresql://`` URL (a real crowd).

SQLite: WAL journal, a busy timeout, ``synchronous=FULL`` (a commit is on disk before the 2xx goes out) and
``BEGIN IMMEDIATE`` for every write transaction, so a lease claim takes the write lock before it reads. Inside one
server process writers also queue on a lock, so threads wait their turn in order instead of polling the file lock.
PostgreSQL: READ COMMITTED with row locks (``FOR UPDATE SKIP LOCKED`` for claims, see :mod:`.queue`).
"""
from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from sqlalchemy import create_engine, event, text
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
            self.engine = create_engine(self.url, pool_size=pool_size, max_overflow=pool_size, pool_pre_ping=True)
        else:
            raise ValueError(f"unsupported database {redact(db)!r}: give a SQLite file path or a postgresql:// URL")
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._write_lock = threading.Lock() if self.dialect == "sqlite" else None

    @property
    def is_sqlite(self) -> bool:
        return self.dialect == "sqlite"

    @contextmanager
    def write(self, retries: int = 5) -> Iterator[Session]:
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

    @contextmanager
    def read(self) -> Iterator[Session]:
        session = self._sessions()
        try:
            yield session
        finally:
            session.close()  # ends the transaction; loaded objects stay usable (detached, not expired)

    def dispose(self) -> None:
        self.engine.dispose()


def retrying(fn, attempts: int = 6):
    """Run ``fn()`` again after a transient error: a lock timeout on SQLite, a serialization failure or deadlock
    on PostgreSQL (SQLSTATE 40001/40P01), a unique violation raced by a concurrent claim (SQLSTATE 23505 is left
    to the caller)."""
    delay = 0.01
    for i in range(attempts):
        try:
            return fn()
        except (OperationalError, DBAPIError) as e:
            code = getattr(getattr(e, "orig", None), "sqlstate", None)
            transient = "database is locked" in str(e) or code in ("40001", "40P01")
            if not transient or i == attempts - 1:
                raise
            time.sleep(delay)
            delay *= 2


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


def ping(database: Database) -> None:
    with database.engine.connect() as conn:
        conn.execute(text("SELECT 1"))
