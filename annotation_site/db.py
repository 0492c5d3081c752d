"""Engines, transactions and migrations for the two supported databases.

``DB`` is a SQLite file path (the default: one command, no server) or a ``postgresql://`` URL (a real crowd).

SQLite: WAL journal, a busy timeout, ``synchronous=FULL`` (a commit is on disk before the 2xx goes out) and
``BEGIN IMMEDIATE`` for every write transaction, so a lease claim takes the write lock before it reads. In a server
process the write transactions of concurrent requests (``Database.run``) go to one committer thread that runs the
waiting ones back to back, each in its own SAVEPOINT, and commits them together: one fsync for the group (group
commit), the same result as running them one after the other, and no thread polls the file lock.
PostgreSQL: READ COMMITTED with row locks (``FOR UPDATE SKIP LOCKED`` for claims, see :mod:`.queue`); each
``run`` is its own transaction.

A database that cannot take a request for a while (a full disk: SQLite ``SQLITE_FULL``, PostgreSQL ``disk_full``;
a server restarting or refusing connections; locks or the pool exhausted) is an :class:`Outage` (``outage_of``):
the site answers 503 with ``Retry-After`` for it, never a 500. ``Database.health`` keeps the outage seen last until
the database works again (a statement for a lost server, a committed write for a full disk), without a restart:
the pool drops dead connections on their first error (no pre-ping), and ``probe`` (``/healthz``, ``/admin``) looks
again.
"""
from __future__ import annotations

import queue as queue_mod
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

from sqlalchemy import create_engine, event, text
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import DBAPIError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeout
from sqlalchemy.orm import Session, sessionmaker

from ltrrie.core.disk import free_bytes, human

MIGRATIONS = Path(__file__).resolve().parent / "migrations"
SQLITE_BUSY_TIMEOUT_MS = 15000
# what a 503 asks a client to wait, by outage kind (seconds: a restart takes a few, space is freed by a person)
RETRY_AFTER_S = {"unavailable": 2, "busy": 2, "disk_full": 5}
# a SQLite database whose disk has less free than this is reported full by probe() (a few transactions' pages)
SQLITE_MIN_FREE = 1 << 20
# PostgreSQL's disk is out of the site's sight, and a full one still takes the writes that fit in pages it has:
# its full disk is reported until this long has passed without a write failing for it
PG_DISK_FULL_HOLD_S = 10.0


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


@dataclass
class Outage:
    """Why the database cannot take requests now, though it may soon: ``kind`` is ``disk_full``, ``unavailable``
    (the server gone, restarting, refusing connections) or ``busy`` (locks or connections exhausted); ``detail``
    the driver's message (for the study owner: ``/admin``); ``since`` / ``last``: UNIX times first and last seen."""

    kind: str
    detail: str
    since: float = 0.0
    last: float = 0.0

    @property
    def retry_after(self) -> int:
        return RETRY_AFTER_S[self.kind]

    @property
    def summary(self) -> str:
        """A short public reason (no host names or paths)."""
        return {"disk_full": "its disk is full", "unavailable": "it cannot be reached or is restarting",
                "busy": "it is busy"}[self.kind]


# SQLite result codes (the low byte of an extended code)
_SQLITE_FULL, _SQLITE_BUSY, _SQLITE_LOCKED, _SQLITE_IOERR, _SQLITE_CANTOPEN = 13, 5, 6, 10, 14


def outage_of(exc: Optional[BaseException]) -> Optional[Outage]:
    """The :class:`Outage` ``exc`` (or what caused it) reports, else None (a real error: a bug, bad data)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, PoolTimeout):
            return Outage("busy", str(exc).split("(Background")[0].strip())
        orig = getattr(exc, "orig", None) if isinstance(exc, DBAPIError) else exc
        kind = _driver_outage(orig) if orig is not None else None
        if kind:
            return Outage(kind, _first_line(orig))
        exc = exc.__cause__ or exc.__context__
    return None


def _driver_outage(e: BaseException) -> Optional[str]:
    import sqlite3

    if isinstance(e, sqlite3.Error):
        code = (getattr(e, "sqlite_errorcode", None) or 0) & 0xFF
        msg = str(e)
        if code == _SQLITE_FULL or "database or disk is full" in msg:
            return "disk_full"
        if code in (_SQLITE_BUSY, _SQLITE_LOCKED) or "database is locked" in msg:
            return "busy"
        if code in (_SQLITE_IOERR, _SQLITE_CANTOPEN) or "disk I/O error" in msg or "unable to open" in msg:
            return "unavailable"
        return None
    try:
        import psycopg
    except ImportError:  # pragma: no cover - the postgres extra is not installed
        return None
    if not isinstance(e, psycopg.Error):
        return None
    state = getattr(e, "sqlstate", None) or ""
    if state == "53100":  # disk_full
        return "disk_full"
    if state.startswith(("08", "57P", "53")):  # connection; shutdown / cannot connect now; out of resources
        return "unavailable"
    if state in ("40001", "40P01", "55P03", "57014"):  # serialization, deadlock, lock / statement timeouts
        return "busy"
    if not state and isinstance(e, (psycopg.OperationalError, psycopg.InterfaceError)):  # no server answered
        return "unavailable"
    return None


def _first_line(e: BaseException) -> str:
    lines = str(e).strip().splitlines()
    return (lines[0] if lines else type(e).__name__)[:300]


class Health:
    """The outage a server process saw last, until the database works again: any statement ends an
    ``unavailable`` one, a committed write a ``disk_full`` one (reads still work on a full disk) once ``hold_s``
    have passed since a write last failed for it."""

    def __init__(self, hold_s: float = 0.0):
        self.outage: Optional[Outage] = None
        self.hold_s = hold_s
        self._lock = threading.Lock()

    def failed(self, exc: BaseException) -> Optional[Outage]:
        """Record the outage ``exc`` reports (``busy`` is not recorded: the database is there); return it."""
        return self.note(outage_of(exc))

    def note(self, outage: Optional[Outage]) -> Optional[Outage]:
        if outage is not None and outage.kind != "busy":
            now = time.time()
            with self._lock:
                prev = self.outage
                outage.since = prev.since if prev is not None and prev.kind == outage.kind else now
                outage.last = now
                self.outage = outage
        return outage

    def held(self) -> bool:
        """Whether a full disk was seen less than ``hold_s`` ago (a write that worked does not end it yet)."""
        current = self.outage
        return current is not None and current.kind == "disk_full" and time.time() - current.last < self.hold_s

    def worked(self, wrote: bool) -> None:
        current = self.outage
        if current is not None and (current.kind != "disk_full" or wrote and not self.held()):
            with self._lock:
                if self.outage is current:
                    self.outage = None


class Database:
    """One engine plus a session factory; ``write()`` and ``read()`` open a transaction each. ``health``: the
    outage seen last (see :class:`Health`)."""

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
        self.health = Health(hold_s=0.0 if self.dialect == "sqlite" else PG_DISK_FULL_HOLD_S)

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
            except BaseException as e:
                session.rollback()
                self.health.failed(e)
                raise
            finally:
                session.close()
            self.health.worked(wrote=True)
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
            if session.in_transaction():  # it asked the database something, which answered
                self.health.worked(wrote=False)
        except BaseException as e:
            self.health.failed(e)
            raise
        finally:
            session.close()  # ends the transaction; loaded objects stay usable (detached, not expired)

    def probe(self) -> Optional[Outage]:
        """Look at the database now (``/healthz``, ``/admin``): a ``SELECT 1``; a SQLite database's disk under
        ``SQLITE_MIN_FREE`` free is full; while a full disk is recorded (PostgreSQL: ``PG_DISK_FULL_HOLD_S`` after
        a write last failed for it), a small committed write shows whether it takes writes again. The outage that
        holds, else None."""
        try:
            with self.read() as s:
                s.execute(text("SELECT 1"))
            if self.is_sqlite:
                folder = Path(make_url(self.url).database or ".").parent
                free = free_bytes(folder) if folder.is_dir() else None
                if free is not None and free < SQLITE_MIN_FREE:
                    return self.health.note(Outage("disk_full", f"{folder}: disk full ({human(free)} free)"))
            outage = self.health.outage
            if outage is not None and outage.kind == "disk_full" and not self.health.held():
                self.run(_probe_write)
        except Exception as e:  # noqa: BLE001 - an outage is the answer; anything else is a real error
            if outage_of(e) is None:
                raise
        return self.health.outage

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
                outages = [self.db.health.failed(job.error) for job in group if job.error is not None]
                if not any(outages):
                    self.db.health.worked(wrote=True)
                break
            except OperationalError as e:
                session.rollback()
                if "locked" in str(e) and attempt < 4:  # another process held the file lock past the timeout
                    time.sleep(0.05 * (attempt + 1))
                    continue
                for job in group:
                    job.error, job.result = e, None
                self.db.health.failed(e)
                break
            except Exception as e:  # noqa: BLE001 - the COMMIT failed: nothing of the group is stored
                session.rollback()
                for job in group:
                    job.error, job.result = e, None
                self.db.health.failed(e)
                break
            finally:
                session.close()
        for job in group:
            job.done.set()


def _probe_write(session: Session) -> None:
    """A write that needs the disk: the time of the last health probe, a row of its own in site_settings."""
    from annotation_site.models import SiteSetting

    session.merge(SiteSetting(key="health_probe", value=repr(time.time())))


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
